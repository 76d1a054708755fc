"""The ``carfollow`` command.

carfollow reproduce --out DIR
    Runs the paper's two maneuvers with the sliding-mode reference through the public env
    API; writes the paper's Fig. 3-5 as PNG, metrics.md / metrics.json (every bound of the
    paper, the measured value, pass/fail) and the time series as CSV. Exits 1 if a bound
    fails.

carfollow simulate --env ID --policy smc|idm|pd|random|PATH.zip|PATH.rllib --seed N --out FILE
                   [--gif FILE.gif [--fps N]]
    Runs one episode of a policy and writes its time series as CSV; --gif also writes the
    rendered episode (render_mode="rgb_array"), N frames per simulated second, played in real time.

carfollow benchmark --policies smc idm pd random PATH.zip PATH.rllib 'LABEL=GLOB' ... [--episodes N]
                    [--conditions NAME ...] [--ray ADDRESS] --out DIR
    Plays every policy in every condition of the benchmark suite (nominal, noisy_sensors,
    sensor_delay, actuator_lag, heavy_vehicle, model_mismatch, wet, snow, ice, all_combined)
    on the same held-out episodes; writes leaderboard.md, leaderboard.json and heat maps of
    the score and of the failure rate. --ray spreads the runs over a Ray cluster's CPUs.

carfollow protocol --policies smc idm pd ... [--protocols ccrs ccrm ccrb cut_in cut_out] [--seeds N]
                   [--condition NAME] [--set SECTION.FIELD=VALUE ...] [--validation] --out DIR
    The field's test protocols: every test of Euro NCAP's CCRs (10-80 km/h), CCRm (30-80 km/h)
    and CCRb (12/40 m, 2/6 m/s^2) grids and of the ACC cut-in and cut-out grids per policy;
    writes protocol.md (per test: collision, impact speed, speed reduction, minimum gap and TTC,
    decelerations, jerk, the ISO 15622 limits broken; the speed from which each policy collides),
    protocol.json and protocol.png. --validation plays the tests between those instead (CCRs at
    12.5-77.5 km/h, ...: what baselines/select_checkpoint.py --protocols chooses on).

carfollow import-trajectories --format highd|ngsim|sumo-fcd IN ... --out FILE [--min-duration S]
    Converts highD recordings (XX_tracks.csv beside its meta files), NGSIM trajectory files or
    SUMO FCD output into the trajectory format (.csv or .npz): one trajectory per
    leader-follower pair, the recorded follower kept; reports what it kept and dropped.

carfollow traffic --source sumo|highway-env --out FILE [--seed N] [--duration S]
    Simulates traffic on a straight highway with SUMO or highway-env and records it as a
    trajectory set (the simulator's own follower kept).

carfollow platoon --out DIR [--followers N] [--controller smc|cacc|idm|pd] [--headway H]
                  [--excitation brake|sine|stop_and_go|random] [--set SECTION.FIELD=VALUE ...]
    String stability of a platoon: norms of spacing errors and accelerations down the string
    under the excitation, a frequency sweep of |Gamma(f)| from 0.01 to 1 Hz, a verdict;
    writes metrics.md, metrics.json, platoon.png and the time series.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import carfollow
from carfollow import _core
from carfollow.env import merge_sections
from carfollow.episode import Episode, run_episode
from carfollow.metrics import OBSERVERS, observer_rms
from carfollow.policies import SlidingModePolicy, make_policy, model_env_kwargs

__all__ = ["main", "reproduce"]

MANEUVERS = {"lane_change": "carfollow/LaneChange-v0", "stop_and_go": "carfollow/StopAndGo-v0"}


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
            "observer_rms_after_3s": observer_rms(ep, 3.0),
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
        for name, v in m["observer_rms_after_3s"].items():
            lines.append(f"| {name} | {v:.3g} {OBSERVERS[name][1]} |")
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
    if args.fps <= 0 or not np.isfinite(args.fps):
        raise carfollow.ConfigError(f"--fps = {args.fps}; allowed: (0, the control rate]")
    render = {"render_mode": "rgb_array"} if args.gif else {}
    env = carfollow.make(args.env, **render, **model_env_kwargs(args.policy))
    policy = make_policy(args.policy, env, seed=args.seed)
    frames: list[np.ndarray] = []
    on_step = None
    if args.gif:
        from carfollow.render import write_gif

        control_hz = float(env.metadata["render_fps"])  # the control rate: frames in real time
        if args.fps > control_hz:
            raise carfollow.ConfigError(f"--fps = {args.fps}; allowed: (0, {control_hz:g}] (the control rate)")
        every = max(1, round(control_hz / args.fps))

        def on_step(k: int) -> None:
            if k % every == 0:
                frames.append(np.asarray(env.render()))

    ep = run_episode(env, policy, seed=args.seed, progress=None if args.quiet else args.env, on_step=on_step)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    ep.write_csv(args.out)
    if args.gif:
        write_gif(frames, args.gif, fps=control_hz / every)
    steps = ep.steps
    print(
        f"{args.env} seed {args.seed} policy {args.policy}: return {ep.episode_return:.3f} over {steps} steps, "
        f"ended by {ep.termination_reason or 'the scenario end'}; wrote {args.out}"
        + (f" and {args.gif} ({len(frames)} frames)" if args.gif else "")
    )
    return 0


def _cmd_benchmark(args: argparse.Namespace) -> int:
    from carfollow import benchmark
    from carfollow.conditions import HELD_OUT

    if args.list:
        about = {
            "unseen": "outside the suite and the training randomisation's ranges",
            "shifted": "other episodes, sensor faults and tires than any training's; off_road refereed exactly",
        }
        for name, c in benchmark.CONDITIONS.items():
            print(f"{name:16s} {c.description}")
        for group, conditions in HELD_OUT.items():
            print(f"\nheld out (--conditions {group}): {about[group]}")
            for name, c in conditions.items():
                print(f"{name:16s} {c.description}")
        return 0
    if args.out is None:
        raise carfollow.ConfigError("--out is required (the directory for the leaderboard)")
    policies = benchmark.parse_policies(args.policies)
    data = benchmark.run(policies, args.conditions, args.episodes, not args.quiet, args.env, args.ray)
    paths = benchmark.write(data, args.out)
    md = paths[1].read_text()
    print(md[: md.index("## Failures")].rstrip())
    print(f"\n{len(data['results'])} policies x {len(data['conditions'])} conditions in {data['seconds']} s; wrote "
          f"{', '.join(p.name for p in paths)} to {args.out}")  # fmt: skip
    return 0


def _cmd_protocol(args: argparse.Namespace) -> int:
    from carfollow import benchmark, protocol

    policies = benchmark.parse_policies(args.policies)
    if args.seeds < 1:
        raise carfollow.ConfigError(f"--seeds = {args.seeds}; allowed: an integer >= 1")
    over = parse_set(args.set or [])
    seeds = list(range(args.seeds))
    data = protocol.run(policies, args.protocols, seeds, args.condition, over, not args.quiet, args.validation)
    paths = protocol.write(data, args.out)
    md = paths[1].read_text()
    print(md[: md.index("\n## ", md.index("## Collisions from") + 5)].rstrip())
    print(f"\nwrote {', '.join(p.name for p in paths)} to {args.out}")
    return 0


def _cmd_import(args: argparse.Namespace) -> int:
    from carfollow.trajectories import highd, ngsim, sumo, write

    importers = {"highd": highd.import_highd, "ngsim": ngsim.import_ngsim, "sumo-fcd": sumo.import_sumo_fcd}
    tracks = []
    for path in args.inputs:
        found, report = importers[args.format](path, min_duration=args.min_duration)
        print(report)
        tracks += found
    if not tracks:
        raise carfollow.ConfigError(f"no leader-follower pair of at least {args.min_duration:g} s: nothing to write")
    write(tracks, args.out)
    print(f"wrote {len(tracks)} trajectories to {args.out}")
    return 0


def _cmd_traffic(args: argparse.Namespace) -> int:
    import importlib

    from carfollow.traffic import SOURCES
    from carfollow.trajectories import write

    gen = importlib.import_module(SOURCES[args.source]).generate
    tracks, report = gen(seed=args.seed, duration=args.duration, min_duration=args.min_duration)
    print(report)
    if args.max_pairs is not None and len(tracks) > args.max_pairs:
        # Spread over the run (pairs are found vehicle by vehicle, in order of departure).
        tracks = [tracks[i] for i in np.linspace(0, len(tracks) - 1, args.max_pairs).round().astype(int)]
    write(tracks, args.out)
    print(f"wrote {len(tracks)} trajectories to {args.out}")
    return 0


def json_sections(raw: str) -> dict[str, Any]:
    """An ``--env-kwargs`` value: a JSON object of configuration sections (an argparse ``type``,
    so that bad JSON is a usage error naming the option, not a traceback)."""
    try:
        value = json.loads(raw)
    except json.JSONDecodeError as e:
        raise argparse.ArgumentTypeError(
            f'not JSON ({e}); expected an object of configuration sections, e.g. \'{{"observation": "full"}}\''
        ) from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object of configuration sections, got {raw!r}")
    return value


def parse_set(items: list[str]) -> dict[str, Any]:
    """``["spacing.time_headway=0.6", "v2v.delay=0.1"]`` as configuration sections (values read
    as JSON, else as strings)."""
    sections: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        path = key.split(".")
        if not sep or len(path) < 2 or not all(path):
            raise carfollow.ConfigError(f"--set {item!r}: expected SECTION.FIELD=VALUE, e.g. actuators.torque_lag=0.5")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        node = sections
        for part in path[:-1]:
            node = node.setdefault(part, {})
        node[path[-1]] = value
    return sections


def _cmd_platoon(args: argparse.Namespace) -> int:
    from carfollow import string_stability

    sections = parse_set(args.set or [])
    over: dict[str, Any] = {"platoon": {"controller": args.controller}, "excitation": {"kind": args.excitation}}
    if args.headway is not None:
        over["spacing"] = {"time_headway": args.headway}
    sections = merge_sections(sections, over)
    run, metrics = string_stability.study(args.followers, sections, with_sweep=not args.no_sweep)
    paths = string_stability.write(run, metrics, args.out)
    print((args.out / "metrics.md").read_text())
    print(f"wrote {', '.join(p.name for p in paths)} to {args.out}")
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
    s.add_argument(
        "--policy",
        default="smc",
        help="smc, idm, pd, mpc, mpc_lag, random, oracle, pretrained:NAME, or a saved model (PATH.zip of SB3, "
        "PATH.rllib of RLlib)",
    )
    s.add_argument("--seed", type=int, default=0, help="reset seed (default 0)")
    s.add_argument("--out", type=Path, required=True, help="CSV file to write")
    s.add_argument("--gif", type=Path, help="also write the episode as an animated GIF (render_mode='rgb_array')")
    s.add_argument("--fps", type=float, default=5.0, help="frames per second of simulated time in the GIF (default 5)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(run=_cmd_simulate)
    b = sub.add_parser("benchmark", help="rank policies across the robustness conditions: leaderboard and heat maps")
    b.add_argument("--policies", nargs="+", default=["smc", "idm", "pd", "random"],
                   help="smc, idm, pd, mpc, mpc_lag, random, oracle, pretrained:NAME, PATH.zip, PATH.rllib, or "
                        "'LABEL=GLOB' for several runs of one policy")  # fmt: skip
    b.add_argument("--episodes", type=int, default=20, help="held-out Random-v0 episodes per condition (default 20)")
    b.add_argument("--env", default="carfollow/Random-v0", choices=list(carfollow.ENV_IDS),
                   help="play this id's episodes (Random-v0's also plays both maneuvers; a platoon id scores "
                        "the agent's follower)")  # fmt: skip
    b.add_argument("--conditions", nargs="+", metavar="NAME",
                   help="a subset of the suite (default: all), held-out conditions, or a held-out group: "
                        "'unseen', 'shifted'")  # fmt: skip
    b.add_argument("--out", type=Path, help="output directory")
    b.add_argument("--ray", metavar="ADDRESS",
                   help="play the runs as Ray tasks on a cluster: local, auto or ray://HOST:PORT (the same "
                        "numbers)")  # fmt: skip
    b.add_argument("--list", action="store_true", help="list the conditions and exit")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    b.set_defaults(run=_cmd_benchmark)
    r = sub.add_parser("protocol", help="Euro NCAP car-to-car rear and ACC cut-in/cut-out test grids per policy")
    r.add_argument("--policies", nargs="+", default=["smc", "idm", "pd"],
                   help="as for benchmark: smc, idm, pd, mpc, pretrained:NAME, PATH.zip, 'LABEL=GLOB'")  # fmt: skip
    r.add_argument("--protocols", nargs="+", choices=["ccrs", "ccrm", "ccrb", "cut_in", "cut_out"],
                   help="a subset (default: all)")  # fmt: skip
    r.add_argument("--validation", action="store_true",
                   help="play the tests between the report's instead (what a choice of policies plays)")  # fmt: skip
    r.add_argument("--seeds", type=int, default=1, help="seeds per test (sensor noise; default 1)")
    r.add_argument("--condition", default="nominal", help="a benchmark condition to run the tests in (default nominal)")
    r.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE",
                   help="any configuration field over the condition's, e.g. spacing.standstill_gap=4 "
                        "(repeatable)")  # fmt: skip
    r.add_argument("--out", type=Path, required=True, help="output directory")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(run=_cmd_protocol)
    m = sub.add_parser("import-trajectories", help="convert highD, NGSIM or SUMO FCD files to the trajectory format")
    m.add_argument("--format", required=True, choices=["highd", "ngsim", "sumo-fcd"])
    m.add_argument("inputs", nargs="+", metavar="IN", help="highD XX_tracks.csv, NGSIM .csv/.txt, or SUMO FCD .xml")
    m.add_argument("--out", type=Path, required=True, help="the trajectory file to write (.csv or .npz)")
    m.add_argument("--min-duration", type=float, default=10.0, help="shortest pair kept [s] (default 10)")
    m.set_defaults(run=_cmd_import)
    t = sub.add_parser("traffic", help="simulate traffic with SUMO or highway-env and record it as trajectories")
    t.add_argument("--source", required=True, choices=["sumo", "highway-env"])
    t.add_argument("--out", type=Path, required=True, help="the trajectory file to write (.csv or .npz)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--duration", type=float, default=600.0, help="simulated time [s] (default 600)")
    t.add_argument("--min-duration", type=float, default=60.0, help="shortest pair kept [s] (default 60)")
    t.add_argument("--max-pairs", type=int, help="keep at most this many pairs, spread over the run")
    t.set_defaults(run=_cmd_traffic)
    q = sub.add_parser("platoon", help="string stability of a platoon: norms down the string, a frequency sweep, plots")
    q.add_argument("--followers", type=int, default=8, help="followers behind the leader (default 8)")
    q.add_argument("--controller", default="smc", choices=list(_core.AUTOPILOTS),
                   help="every follower's controller (default smc; cacc: with V2V)")  # fmt: skip
    q.add_argument("--headway", type=float, help="time headway h of the spacing policy [s] (default: the paper's 2 s)")
    q.add_argument("--excitation", default="brake", choices=["brake", "sine", "stop_and_go", "random"],
                   help="the leader's drive for the time-domain test (default brake)")  # fmt: skip
    q.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE",
                   help="any configuration field, e.g. actuators.torque_lag=0.5 (repeatable)")  # fmt: skip
    q.add_argument("--no-sweep", action="store_true", help="skip the frequency sweep")
    q.add_argument("--out", type=Path, required=True, help="output directory")
    q.set_defaults(run=_cmd_platoon)
    args = parser.parse_args(argv)
    try:
        return int(args.run(args))
    except carfollow.CarfollowError as e:
        print(f"carfollow: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
