"""Evaluates policies on a fixed, documented set of held-out episodes, the same for every policy.

    python baselines/evaluate.py --policies smc idm pd random runs/sac/model.zip --out results/eval

Episodes: ``carfollow/Random-v0`` reset with seeds ``SEED0 .. SEED0 + N - 1`` (SEED0 = 10000,
N = ``--episodes``, default 50; training never resets with these seeds), plus the paper's two
maneuvers, ``carfollow/LaneChange-v0`` and ``carfollow/StopAndGo-v0`` (seed 0). A saved model
runs on the env configuration it was trained with (its ``model.json``), the others on the
defaults; the scenarios are the same either way, and returns are per second of driving, so
they compare across control rates.

Metrics per policy and task (mean over episodes): return; spacing-error rms [m]; max |accel|
[m/s^2]; jerk rms [m/s^3]; min time-to-collision over all episodes [s] (0 if any collided);
collisions and other failures (counts);
lateral-offset rms [m]; steering total variation per second [rad/s] (chattering); the dxr'
observer's rms error after 3 s [m/s]. Writes ``evaluation.md``, ``evaluation.json`` and
``evaluation.png`` into ``--out``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

import carfollow
from carfollow import _core
from carfollow.policies import make_policy, model_env_kwargs

SEED0 = 10_000
TASKS = {
    "Random-v0 (held out)": "carfollow/Random-v0",
    "LaneChange-v0": "carfollow/LaneChange-v0",
    "StopAndGo-v0": "carfollow/StopAndGo-v0",
}
METRICS = {
    "return": "return",
    "spacing_rms": "spacing err rms [m]",
    "max_abs_accel": "max abs accel [m/s²]",
    "jerk_rms": "jerk rms [m/s³]",
    "min_ttc": "min TTC [s]",
    "collisions": "collisions",
    "failures": "other failures",
    "lateral_rms": "lateral rms [m]",
    "steering_tv": "steering TV [rad/s]",
    "observer_rms": "dxr' obs. err [m/s]",
}
_F = {name: i for i, name in enumerate(_core.INFO_FIELDS)}


def run(spec: str, env_id: str, seeds: list[int]) -> dict[str, float]:
    """Runs one episode per seed, in parallel in the native vector env; the metrics' means."""
    n = len(seeds)
    vec = carfollow.CarFollowVectorEnv(
        num_envs=n, scenario=gym.spec(env_id).kwargs["scenario"], **model_env_kwargs(spec)
    )
    policy = make_policy(spec, vec)
    obs, info = vec.reset(seed=seeds)
    dt = 1.0 / vec.config["timing"]["control_hz"]
    active = np.ones(n, bool)
    acc = {k: np.zeros(n) for k in ("ret", "e2", "jerk2", "lat2", "tv", "obs2", "steps", "obs_steps")}
    max_accel, min_ttc = np.zeros(n), np.full(n, np.inf)
    reason = np.full(n, None, dtype=object)
    prev_steer = info["steering"].copy()
    state = None
    while active.any():
        action, state = policy.predict(obs, state=state, deterministic=True)
        obs, reward, terminated, truncated, info = vec.step(action)
        a = active
        acc["ret"][a] += reward[a]
        acc["e2"][a] += info["spacing_error"][a] ** 2
        acc["jerk2"][a] += info["jerk"][a] ** 2
        acc["lat2"][a] += info["lateral_offset"][a] ** 2
        acc["tv"][a] += np.abs(info["steering"] - prev_steer)[a]
        late = a & (info["t"] >= 3.0)
        acc["obs2"][late] += info["dxr_dot_error"][late] ** 2
        acc["obs_steps"][late] += 1
        acc["steps"][a] += 1
        max_accel[a] = np.maximum(max_accel[a], np.abs(info["accel"][a]))
        min_ttc[a] = np.minimum(min_ttc[a], info["ttc"][a])
        prev_steer = info["steering"].copy()
        ended = a & (terminated | truncated)
        reason[ended] = info["termination_reason"][ended]
        active = active & ~ended
    steps = acc["steps"]
    return {
        "return": float(np.mean(acc["ret"])),
        "return_std": float(np.std(acc["ret"])),
        "spacing_rms": float(np.mean(np.sqrt(acc["e2"] / steps))),
        "max_abs_accel": float(np.mean(max_accel)),
        "jerk_rms": float(np.mean(np.sqrt(acc["jerk2"] / steps))),
        "min_ttc": float(max(0.0, np.min(min_ttc))),  # 0: a collision
        "collisions": int(np.sum(reason == "collision")),
        "failures": int(np.sum([r not in (None, "collision") for r in reason])),
        "lateral_rms": float(np.mean(np.sqrt(acc["lat2"] / steps))),
        "steering_tv": float(np.mean(acc["tv"] / (steps * dt))),
        "observer_rms": float(np.mean(np.sqrt(acc["obs2"] / np.maximum(acc["obs_steps"], 1)))),
        "episodes": n,
    }


def label(spec: str) -> str:
    return spec if spec in carfollow.policies.POLICIES else Path(spec).parent.name or Path(spec).stem


def markdown(results: dict[str, dict[str, dict[str, float]]]) -> str:
    lines = []
    for task, by_policy in _by_task(results).items():
        lines += [f"### {task}", "", "| policy | " + " | ".join(METRICS.values()) + " |"]
        lines.append("|---|" + "---:|" * len(METRICS))
        for policy, m in by_policy.items():
            cells = []
            for k in METRICS:
                v = m[k]
                cells.append(f"{v:.2f} ± {m['return_std']:.2f}" if k == "return" else f"{v:.3g}")
            lines.append(f"| {policy} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def _by_task(results: dict[str, dict[str, dict[str, float]]]) -> dict[str, dict[str, dict[str, float]]]:
    out: dict[str, dict[str, dict[str, float]]] = {}
    for policy, by_task in results.items():
        for task, m in by_task.items():
            out.setdefault(task, {})[policy] = m
    return out


def plot(results: dict[str, dict[str, dict[str, float]]], path: Path) -> None:
    from matplotlib.figure import Figure

    by_task = _by_task(results)
    keys = ["return", "spacing_rms", "jerk_rms", "lateral_rms", "steering_tv", "max_abs_accel"]
    fig = Figure(figsize=(13, 7), layout="constrained")
    axes = fig.subplots(2, 3).ravel()
    policies = list(results)
    width = 0.8 / max(1, len(policies))
    for ax, k in zip(axes, keys, strict=True):
        for j, p in enumerate(policies):
            vals = [by_task[t][p][k] for t in by_task]
            ax.bar(np.arange(len(by_task)) + j * width, vals, width, label=p)
        ax.set_xticks(np.arange(len(by_task)) + width * (len(policies) - 1) / 2, [t.split()[0] for t in by_task])
        ax.set_title(METRICS[k])
        if k != "return":
            ax.set_yscale("log")  # the random policy is orders of magnitude off
    axes[0].legend(fontsize=8)
    fig.savefig(path, dpi=110)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policies", nargs="+", default=["smc", "idm", "pd", "random"], help="names or model paths")
    p.add_argument("--episodes", type=int, default=50, help="held-out Random-v0 episodes (default 50)")
    p.add_argument("--out", type=Path, default=Path("results/eval"))
    args = p.parse_args()
    seeds = list(range(SEED0, SEED0 + args.episodes))
    results: dict[str, dict[str, dict[str, float]]] = {}
    for spec in args.policies:
        results[label(spec)] = {
            task: run(spec, env_id, seeds if "Random" in env_id else [0]) for task, env_id in TASKS.items()
        }
        print(f"evaluated {label(spec)}")
    args.out.mkdir(parents=True, exist_ok=True)
    md = markdown(results)
    (args.out / "evaluation.md").write_text(md)
    (args.out / "evaluation.json").write_text(
        json.dumps({"seeds": [SEED0, SEED0 + args.episodes - 1], **results}, indent=2)
    )
    plot(results, args.out / "evaluation.png")
    print(md)


if __name__ == "__main__":
    main()
