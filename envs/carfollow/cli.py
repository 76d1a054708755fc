"""The ``carfollow`` command.

carfollow reproduce --out DIR
    Runs the paper's two maneuvers with the sliding-mode reference through the public env
    API; writes the paper's Fig. 3-5 as PNG, metrics.md / metrics.json (every bound of the
    paper, the measured value, pass/fail) and the time series as CSV. Exits 1 if a bound
    fails.

carfollow simulate --env ID --policy smc|idm|pd|random|PATH.zip --seed N --out FILE
    Runs one episode of a policy and writes its time series as CSV.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import carfollow
from carfollow import _core
from carfollow.policies import TRACE_FIELDS, SlidingModePolicy, make_policy, model_env_kwargs

__all__ = ["Episode", "main", "reproduce", "run_episode"]

MANEUVERS = {"lane_change": "carfollow/LaneChange-v0", "stop_and_go": "carfollow/StopAndGo-v0"}


@dataclass
class Episode:
    """One episode: a row of ``INFO_FIELDS`` per control step (the first is the reset state),
    the action and reward that led to each row (the first row has none: NaN), and, for the
    reference controller, its internal signals at each row."""

    rows: list[list[float]] = field(default_factory=list)
    actions: list[list[float]] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    traces: list[list[float]] = field(default_factory=list)
    termination_reason: str | None = None

    def array(self) -> np.ndarray:
        return np.asarray(self.rows, dtype=np.float64)

    def column(self, name: str) -> np.ndarray:
        return self.array()[:, _core.INFO_FIELDS.index(name)]

    @property
    def episode_return(self) -> float:
        return float(np.nansum(self.rewards))

    def write_csv(self, path: Path) -> None:
        with path.open("w", newline="") as f:
            w = csv.writer(f)
            trace_cols = list(TRACE_FIELDS) if self.traces else []
            w.writerow([*_core.INFO_FIELDS, "reward", "action_torque", "action_steering", *trace_cols])
            for k, row in enumerate(self.rows):
                trace = self.traces[k] if self.traces else []
                w.writerow([*row, self.rewards[k], *self.actions[k], *trace])


def _row(info: dict[str, Any]) -> list[float]:
    return [float(info[k]) for k in _core.INFO_FIELDS]


def run_episode(env: gym.Env[Any, Any], policy: Any, seed: int, progress: str | None = None) -> Episode:
    """Runs ``policy`` on ``env`` from ``reset(seed=seed)`` to the end of the episode."""
    ep = Episode()
    obs, info = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset()
    ep.rows.append(_row(info))
    ep.actions.append([np.nan, np.nan])
    ep.rewards.append(np.nan)
    total = env.spec.max_episode_steps if env.spec is not None else None
    traced = isinstance(policy, SlidingModePolicy)
    with tqdm(total=total, desc=progress, unit="step", disable=progress is None, leave=False) as bar:
        while True:
            action, _ = policy.predict(obs, deterministic=True)
            if traced:
                ep.traces.append(list(policy.last_trace[0]))
            obs, reward, terminated, truncated, info = env.step(action)
            ep.rows.append(_row(info))
            ep.actions.append([float(a) for a in np.asarray(action).reshape(2)])
            ep.rewards.append(float(reward))
            bar.update()
            if terminated or truncated:
                break
    if traced:  # the controller's signals at the final state, for plots
        policy.predict(obs)
        ep.traces.append(list(policy.last_trace[0]))
    ep.termination_reason = info["termination_reason"]
    return ep


def _rms_after(ep: Episode, est: str, true: str, t0: float = 3.0) -> float:
    t = ep.column("t")
    err = (ep.column(est) - ep.column(true))[t >= t0]
    return float(np.sqrt(np.mean(err**2)))


OBSERVERS = [
    ("dxr'", "dxr_dot_est", "dxr_dot_true", "m/s"),
    ("dyr'", "dyr_dot_est", "dyr_dot_true", "m/s"),
    ("psi_r'", "psi_r_dot_est", "psi_r_dot_true", "rad/s"),
    ("leader yaw rate", "yaw_rate_leader_est", "yaw_rate_leader_true", "rad/s"),
]


def reproduce(out: Path, progress: bool = True) -> dict[str, Any]:
    """Runs both maneuvers with the reference controller; writes figures, metrics and CSV into
    ``out``; returns the metrics."""
    from carfollow import figures

    out.mkdir(parents=True, exist_ok=True)
    metrics: dict[str, Any] = {}
    episodes: dict[str, Episode] = {}
    for scenario, env_id in MANEUVERS.items():
        env = gym.make(env_id)
        ep = run_episode(env, SlidingModePolicy(env), seed=0, progress=scenario if progress else None)
        episodes[scenario] = ep
        ep.write_csv(out / f"{scenario}.csv")
        metrics[scenario] = {
            "checks": _core.paper_check(scenario, ep.array()),
            "observer_rms_after_3s": {name: _rms_after(ep, e, t) for name, e, t, _ in OBSERVERS},
            "return": ep.episode_return,
            "termination_reason": ep.termination_reason,
        }
    figures.paper_figures(episodes, out)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    (out / "metrics.md").write_text(metrics_markdown(metrics))
    return metrics


def metrics_markdown(metrics: dict[str, Any]) -> str:
    lines = ["# Reproduction of Chaibet et al. (2009), sec. V", ""]
    for scenario, m in metrics.items():
        lines += [
            f"## {scenario.replace('_', ' ')}",
            "",
            "| bound | allowed | measured | result |",
            "|---|---|---:|---|",
        ]
        for c in m["checks"]:
            name = c["name"].replace("|", "\\|")
            lines.append(f"| {name} | {c['bound']} | {c['value']:.4g} | {'pass' if c['pass'] else '**FAIL**'} |")
        lines += ["", "| observer (rms error after 3 s) | value |", "|---|---:|"]
        units = {name: unit for name, _, _, unit in OBSERVERS}
        for name, v in m["observer_rms_after_3s"].items():
            lines.append(f"| {name} | {v:.3g} {units[name]} |")
        lines += ["", f"Return: {m['return']:.2f}; ended by: {m['termination_reason'] or 'the scenario end'}.", ""]
    return "\n".join(lines)


def _cmd_reproduce(args: argparse.Namespace) -> int:
    metrics = reproduce(args.out, progress=not args.quiet)
    failed = [(s, c["name"]) for s, m in metrics.items() for c in m["checks"] if not c["pass"]]
    print((args.out / "metrics.md").read_text())
    print(f"wrote figures, metrics.md, metrics.json and CSV to {args.out}")
    if failed:
        print(f"FAILED bounds: {failed}", file=sys.stderr)
        return 1
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    env = carfollow.make(args.env, **model_env_kwargs(args.policy))
    policy = make_policy(args.policy, env, seed=args.seed)
    ep = run_episode(env, policy, seed=args.seed, progress=None if args.quiet else args.env)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    ep.write_csv(args.out)
    steps = len(ep.rows) - 1
    print(
        f"{args.env} seed {args.seed} policy {args.policy}: return {ep.episode_return:.3f} over {steps} steps, "
        f"ended by {ep.termination_reason or 'the scenario end'}; wrote {args.out}"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="carfollow", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--version", action="version", version=f"carfollow {carfollow.__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("reproduce", help="reproduce the paper's maneuvers: figures, metrics, CSV")
    p.add_argument("--out", type=Path, default=Path("results"), help="output directory (default: results)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=_cmd_reproduce)
    s = sub.add_parser("simulate", help="run one episode of a policy and write its time series")
    s.add_argument("--env", default="carfollow/Random-v0", choices=list(carfollow.ENV_IDS), help="environment id")
    s.add_argument("--policy", default="smc", help="smc, idm, pd, random, or a saved model PATH.zip")
    s.add_argument("--seed", type=int, default=0, help="reset seed (default 0)")
    s.add_argument("--out", type=Path, required=True, help="CSV file to write")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(run=_cmd_simulate)
    args = parser.parse_args(argv)
    try:
        return int(args.run(args))
    except carfollow.CarfollowError as e:
        print(f"carfollow: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
