"""Learning curves of several training runs per policy, with their spread across seeds.

    python baselines/learning_curves.py 'PPO=runs/ppo/seed*' 'PPO + DR=runs/ppo_dr/seed*' --out docs/learning_curves.png

    python baselines/learning_curves.py --time 'defaults=runs/ppo_default/seed*' 'fast=runs/ppo/seed*' \
        --out docs/training_speed.png

Each ``LABEL=GLOB`` names the run directories of one policy (written by ``baselines/train.py``:
``evaluations.npz`` and ``model.json``). One panel per policy: the median over seeds of the
periodic evaluation's mean return, the band between the lowest and the highest seed, each seed
thin, and the sliding-mode reference's return on the same evaluation episodes (dashed). Writes
the figure and, beside it, a CSV of the median, minimum and maximum at every evaluation.

``--time`` draws every policy in one pair of panels instead, against environment steps and
against wall-clock seconds of training (the runs' ``eval_times.csv``), to compare training
configurations by the time they take.
"""

from __future__ import annotations

import argparse
import csv
import glob
import json
from pathlib import Path

import numpy as np


def run_dirs(pattern: str) -> list[Path]:
    """The run directories matching ``pattern`` that hold an evaluation, sorted."""
    return sorted(Path(p) for p in glob.glob(pattern) if (Path(p) / "evaluations.npz").exists())


def load(pattern: str) -> tuple[np.ndarray, np.ndarray, float | None]:
    """Evaluation steps, the (seeds x evaluations) mean returns, and the reference's return."""
    runs = run_dirs(pattern)
    if not runs:
        raise SystemExit(f"no run directory with evaluations.npz matches {pattern!r}")
    curves = [np.load(r / "evaluations.npz") for r in runs]
    n = min(len(c["timesteps"]) for c in curves)
    steps = curves[0]["timesteps"][:n]
    returns = np.stack([c["results"][:n].mean(axis=1) for c in curves])
    meta = runs[0] / "model.json"
    reference = json.loads(meta.read_text()).get("reference_return_on_eval_episodes") if meta.exists() else None
    return steps, returns, reference


def seconds(pattern: str, n: int) -> np.ndarray:
    """The (seeds x evaluations) wall-clock seconds of the runs' first ``n`` evaluations."""
    out = []
    for r in run_dirs(pattern):
        path = r / "eval_times.csv"
        if not path.exists():
            raise SystemExit(f"{r} has no eval_times.csv (trained before it was written): --time needs it")
        out.append(np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)[:n, 1])
    return np.stack(out)


def overlay(
    groups: dict[str, tuple[np.ndarray, np.ndarray, float | None]], patterns: dict[str, str], out: Path
) -> None:
    """Every policy in two panels: return against env-steps and against seconds."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 3.8), layout="constrained")
    ax_steps, ax_time = fig.subplots(1, 2, sharey=True)
    rows = []
    for k, (label, (steps, returns, reference)) in enumerate(groups.items()):
        color = f"C{k}"
        t = seconds(patterns[label], len(steps))
        med, lo, hi = np.median(returns, axis=0), returns.min(axis=0), returns.max(axis=0)
        t_med = np.median(t, axis=0)
        for ax, x in ((ax_steps, steps), (ax_time, t_med)):
            ax.fill_between(x, lo, hi, color=color, alpha=0.15)
            ax.plot(x, med, color=color, lw=1.8, label=f"{label} (median, min-max of {len(returns)} seeds)")
        rows += [[label, int(s), float(ts), m, a, b] for s, ts, m, a, b in zip(steps, t_med, med, lo, hi, strict=True)]
        if reference is not None and k == 0:
            for ax in (ax_steps, ax_time):
                ax.axhline(reference, color="tab:red", ls="--", lw=1, label=f"sliding-mode reference ({reference:.1f})")
    ax_steps.set(xlabel="environment steps", ylabel="evaluation return (s of good driving)")
    ax_time.set(xlabel="wall-clock seconds of training (median over seeds)")
    ax_time.set_xscale("log")
    ax_steps.legend(loc="lower right", fontsize=8)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    with out.with_suffix(".csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["policy", "timesteps", "median_seconds", "median_return", "min_return", "max_return"])
        w.writerows(rows)
    print(f"wrote {out} and {out.with_suffix('.csv')}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", metavar="LABEL=GLOB", help="a policy's run directories")
    p.add_argument("--out", type=Path, default=Path("results/learning_curves.png"))
    p.add_argument("--time", action="store_true", help="one pair of panels: against env-steps and against seconds")
    args = p.parse_args()
    groups, patterns = {}, {}
    for spec in args.runs:
        label, sep, pattern = spec.partition("=")
        if not sep:
            raise SystemExit(f"expected LABEL=GLOB, got {spec!r}")
        groups[label] = load(pattern)
        patterns[label] = pattern
    if args.time:
        overlay(groups, patterns, args.out)
        return

    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.5 * len(groups), 3.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(groups), sharey=True))
    rows = []
    for ax, (label, (steps, returns, reference)) in zip(axes, groups.items(), strict=True):
        med, lo, hi = np.median(returns, axis=0), returns.min(axis=0), returns.max(axis=0)
        for r in returns:
            ax.plot(steps, r, color="tab:blue", lw=0.5, alpha=0.4)
        ax.fill_between(steps, lo, hi, color="tab:blue", alpha=0.15, label=f"min-max of {len(returns)} seeds")
        ax.plot(steps, med, color="tab:blue", lw=1.8, label="median")
        if reference is not None:
            ax.axhline(reference, color="tab:red", ls="--", label=f"sliding-mode reference ({reference:.1f})")
        ax.set(xlabel="environment steps", title=label)
        ax.legend(loc="lower right", fontsize=8)
        rows += [[label, int(s), m, a, b] for s, m, a, b in zip(steps, med, lo, hi, strict=True)]
    axes[0].set_ylabel("evaluation return (s of good driving)")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    with args.out.with_suffix(".csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["policy", "timesteps", "median_return", "min_return", "max_return"])
        w.writerows(rows)
    print(f"wrote {args.out} and {args.out.with_suffix('.csv')}")


if __name__ == "__main__":
    main()
