"""A Ray Tune sweep of stable-baselines3's PPO over training seeds and hyperparameters, with
ASHA early stopping, on this machine or a Ray cluster.

    python baselines/sweep.py --seeds 0 1 --grid learning_rate=1e-4,3e-4 --grid n_epochs=5,10 \
        --timesteps 500000 --reports 10 --address local --out runs/sweep

Every combination of ``--seeds`` and the ``--grid`` values (``KEY=V1,V2,...``, any of
``baselines/train.py``'s PPO hyperparameters, values read as YAML) is a trial: ``train.py``'s
run (its env, defaults and batch of ``--n-envs`` envs) trained for ``--timesteps`` environment
steps in ``--reports`` equal chunks. After each chunk the policy plays ``train.py``'s fixed
evaluation episodes (reset seeds 20000, 20001, ...; deterministic), and the mean return is the
trial's metric. ASHA (asynchronous successive halving) stops a trial that is in the worse half
(``--reduction-factor`` 2) of the trials at one of its rungs (after ``--grace`` reports, then
twice as many, ...); the survivors run to the end. Trials take one CPU each and run as many at
once as the cluster has CPUs.

Writes into ``--out``: ``sweep.md`` and ``sweep.csv`` (one row per trial: its seed and
hyperparameters, reports made, last and best evaluation return, stopped early or not; and per
hyperparameter setting the mean over seeds of the trials that ran to the end), ``sweep.json``,
``best/model.zip`` with its ``model.json`` (the best evaluation of any trial; ``carfollow
simulate``, ``baselines/evaluate.py`` and the benchmark take it), and Tune's own records in
``tune/`` (``Tuner.restore`` continues an interrupted sweep from them).
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
from ray import tune
from ray.tune.schedulers import ASHAScheduler

from carfollow import cluster
from carfollow.env import merge_sections
from carfollow.training import TUNE_METRIC as METRIC
from carfollow.training import defaults, parse_value, tune_trial


def parse_grid(items: list[str]) -> dict[str, list[Any]]:
    grid: dict[str, list[Any]] = {}
    for item in items:
        key, sep, values = item.partition("=")
        if not key or not sep or not values:
            raise SystemExit(f"--grid takes KEY=V1,V2,..., got {item!r}")
        grid[key] = [parse_value(v) for v in values.split(",")]
    return grid


def sweep(
    grid: dict[str, list[Any]],
    seeds: list[int],
    timesteps: int,
    reports: int,
    out: Path,
    env_id: str = "carfollow/Random-v0",
    n_envs: int = 16,
    eval_episodes: int = 8,
    grace: int = 1,
    reduction_factor: int = 2,
) -> dict[str, Any]:
    """Runs the sweep (Ray must be up: ``carfollow.cluster.connect``); writes and returns its
    table."""
    if reports < 1 or timesteps < reports:
        raise SystemExit(f"--reports must be in [1, --timesteps]; got {reports} reports of {timesteps} steps")
    out.mkdir(parents=True, exist_ok=True)
    settings = merge_sections(defaults("ppo", env_id), {"n_envs": n_envs})
    space = {
        "settings": settings,
        "seed": tune.grid_search(seeds),
        "hp": {k: tune.grid_search(v) for k, v in grid.items()},
        "chunk": timesteps // reports,
        "reports": reports,
        "eval_episodes": eval_episodes,
    }
    scheduler = ASHAScheduler(max_t=reports, grace_period=grace, reduction_factor=reduction_factor)
    tuner = tune.Tuner(
        tune.with_resources(tune_trial, {"cpu": 1}),
        param_space=space,
        tune_config=tune.TuneConfig(metric=METRIC, mode="max", scheduler=scheduler),
        run_config=tune.RunConfig(name="tune", storage_path=str(out.resolve()), verbose=0),
    )
    t0 = time.time()
    grid_results = tuner.fit()
    rows = []
    for r in grid_results:
        if r.error:
            raise SystemExit(f"trial {r.path} failed: {r.error}")
        history = r.metrics_dataframe[METRIC].to_numpy()
        rows.append({
            "seed": r.config["seed"], **r.config["hp"], "reports": len(history),
            "timesteps": int(r.metrics["timesteps"]), "last_return": float(history[-1]),
            "best_return": float(history.max()), "stopped_early": len(history) < reports,
            "history": [float(h) for h in history],
        })  # fmt: skip
    rows.sort(key=lambda row: [row[k] for k in grid] + [row["seed"]])
    settings_summary = []
    for values, group in itertools.groupby(rows, key=lambda row: tuple(row[k] for k in grid)):
        done = [row["last_return"] for row in group if not row["stopped_early"]]
        settings_summary.append({**dict(zip(grid, values, strict=True)), "completed": len(done),
                                 "mean_last_return": float(np.mean(done)) if done else None})  # fmt: skip
    best = grid_results.get_best_result(metric=METRIC, mode="max", scope="all")
    checkpoint = best.get_best_checkpoint(METRIC, "max")
    (out / "best").mkdir(exist_ok=True)
    for name in ("model.zip", "model.json"):
        shutil.copy(Path(checkpoint.path) / name, out / "best" / name)
    data = {
        "env": env_id,
        "seeds": seeds,
        "grid": grid,
        "timesteps": timesteps,
        "reports": reports,
        "asha": {"grace_period": grace, "reduction_factor": reduction_factor},
        "trials": rows,
        "settings": settings_summary,
        "best": {"seed": best.config["seed"], **best.config["hp"], METRIC: float(best.metrics_dataframe[METRIC].max())},
        "seconds": round(time.time() - t0, 1),
    }
    write(data, out)
    return data


def write(data: dict[str, Any], out: Path) -> None:
    (out / "sweep.json").write_text(json.dumps(data, indent=2))
    # The tables: every trial's settings and outcome (its evaluation history is in the JSON).
    rows = [{k: v for k, v in row.items() if k != "history"} for row in data["trials"]]
    with (out / "sweep.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    keys = list(rows[0])
    lines = [
        f"# PPO sweep on {data['env']}: {len(rows)} trials, {data['timesteps']} steps each in {data['reports']} "
        f"reports, ASHA (grace {data['asha']['grace_period']}, reduction factor {data['asha']['reduction_factor']})",
        "",
        "| " + " | ".join(keys) + " |",
        "|" + "---:|" * len(keys),
        *("| " + " | ".join(_fmt(row[k]) for k in keys) + " |" for row in rows),
        "",
        "Per setting, over the seeds that ran to the end:",
        "",
    ]
    skeys = list(data["settings"][0])
    lines += ["| " + " | ".join(skeys) + " |", "|" + "---:|" * len(skeys)]
    lines += ["| " + " | ".join(_fmt(row[k]) for k in skeys) + " |" for row in data["settings"]]
    best = ", ".join(f"{k} {_fmt(v)}" for k, v in data["best"].items())
    lines += ["", f"Best evaluation: {best} (saved as best/model.zip). {data['seconds']} s.", ""]
    (out / "sweep.md").write_text("\n".join(lines))


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument(
        "--grid", action="append", metavar="KEY=V1,V2", help="hyperparameter values (default: learning_rate)"
    )
    p.add_argument("--timesteps", type=int, default=500_000, help="environment steps per trial (default 500000)")
    p.add_argument("--reports", type=int, default=10, help="evaluations per trial, ASHA's time unit (default 10)")
    p.add_argument("--grace", type=int, default=2, help="reports before ASHA may stop a trial (default 2)")
    p.add_argument("--reduction-factor", type=int, default=2, help="ASHA keeps 1/this at each rung (default 2)")
    p.add_argument("--env", default="carfollow/Random-v0")
    p.add_argument("--n-envs", type=int, default=16, help="envs in each trial's batch (default 16)")
    p.add_argument("--eval-episodes", type=int, default=8)
    p.add_argument("--address", default="local", help="local, auto, or ray://HOST:PORT (default local)")
    p.add_argument("--out", type=Path, default=Path("runs/sweep"))
    args = p.parse_args()
    grid = parse_grid(args.grid or ["learning_rate=1e-4,3e-4,1e-3"])
    cluster.connect(args.address)
    data = sweep(grid, args.seeds, args.timesteps, args.reports, args.out, args.env, args.n_envs, args.eval_episodes,
                 args.grace, args.reduction_factor)  # fmt: skip
    print((args.out / "sweep.md").read_text())
    print(f"{len(data['trials'])} trials in {data['seconds']} s; wrote its table and best/ to {args.out}")


if __name__ == "__main__":
    main()
