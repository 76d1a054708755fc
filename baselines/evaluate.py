"""Evaluates policies on a fixed, documented set of held-out episodes, the same for every policy.

    python baselines/evaluate.py --policies smc idm pd random runs/sac/model.zip --out results/eval
    python baselines/evaluate.py --env carfollow/Traffic-v0 --policies smc idm pd recorded \
        'ppo=runs/ppo/seed*/model.zip' --out results/traffic

Episodes: ``carfollow/Random-v0`` reset with seeds ``SEED0 .. SEED0 + N - 1`` (SEED0 = 10000,
N = ``--episodes``, default 50; training never resets with these seeds), plus the paper's two
maneuvers, ``carfollow/LaneChange-v0`` and ``carfollow/StopAndGo-v0`` (seed 0). A saved model
runs on the env configuration it was trained with (its ``model.json``), the others on the
defaults; the scenarios are the same either way, and returns are per second of driving, so
they compare across control rates. With ``--env ID`` (e.g. ``carfollow/Traffic-v0``) the episodes are
that env's, reset with the same seeds; ``recorded`` then scores the follower that the trajectory
file recorded behind each leader (a human driver, or the traffic simulator's own model) on the
same episodes.

Metrics per policy and task (mean over episodes; ``carfollow.evaluation``): return; spacing-error
rms [m]; max |accel| [m/s^2]; jerk rms [m/s^3]; min time-to-collision over all episodes [s] (0 if
any collided); collisions and other failures (counts); lateral-offset rms [m]; steering total
variation per second [rad/s] (chattering); the dxr' observer's rms error after 3 s [m/s] and the
fraction of that time with all observers converged. ``--ray ADDRESS`` plays each (run, task) as
a Ray task on that cluster (``local`` starts one on this machine): the same numbers. Writes
``evaluation.md``, ``evaluation.json`` and ``evaluation.png`` into ``--out``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from carfollow import cluster
from carfollow.benchmark import parse_policies
from carfollow.cli import json_sections
from carfollow.env import merge_sections
from carfollow.evaluation import SEED0, TASKS
from carfollow.metrics import METRICS, summarize
from carfollow.registration import env_sections


def evaluate(
    policies: dict[str, list[str]], todo: dict[str, tuple[str, list[int], dict[str, Any]]], address: str | None = None
) -> dict[str, dict[str, dict[str, Any]]]:
    """label -> task -> the summary over the label's runs' episodes; with ``address``, every
    (run, task) a Ray task on that cluster (``carfollow.cluster``), giving the same numbers."""
    cells = [(label, spec, task) for label, runs in policies.items() for spec in runs for task in todo]
    jobs = [(spec, [todo[t][0]] * len(todo[t][1]), todo[t][1], todo[t][2]) for _, spec, t in cells]
    played = cluster.play(jobs, address)
    out: dict[str, dict[str, list[dict[str, Any]]]] = {label: {t: [] for t in todo} for label in policies}
    for (label, _, task), eps in zip(cells, played, strict=True):
        out[label][task] += eps
    return {label: {t: summarize(eps) for t, eps in by_task.items()} for label, by_task in out.items()}


def tasks(
    env_id: str | None, env_kwargs: dict[str, Any], episodes: int
) -> dict[str, tuple[str, list[int], dict[str, Any]]]:
    """The evaluation tasks: label -> (scenario, seeds, configuration sections)."""
    seeds = list(range(SEED0, SEED0 + episodes))
    if env_id is None:
        return {label: (sc, seeds if sc == "random" else [0], env_kwargs) for label, sc in TASKS.items()}
    scenario, registered = env_sections(env_id)
    return {f"{env_id.split('/')[-1]} (held out)": (scenario, seeds, merge_sections(registered, env_kwargs))}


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
    p.add_argument("--policies", nargs="+", default=["smc", "idm", "pd", "random"],
                   help="smc, idm, pd, random, recorded, PATH.zip, or 'LABEL=GLOB' (runs pooled)")  # fmt: skip
    p.add_argument("--episodes", type=int, default=50, help="held-out episodes (default 50)")
    p.add_argument("--env", help="play this id's episodes (seeds from 10000) instead of Random-v0 and the maneuvers")
    p.add_argument(
        "--env-kwargs", type=json_sections, default="{}", help="JSON configuration sections merged over the env's"
    )
    p.add_argument("--out", type=Path, default=Path("results/eval"))
    p.add_argument("--ray", metavar="ADDRESS", help="play the episodes as Ray tasks: local, auto or ray://HOST:PORT")
    args = p.parse_args()
    todo = tasks(args.env, args.env_kwargs, args.episodes)
    policies = parse_policies(args.policies)
    results = evaluate(policies, todo, args.ray)
    for name, runs in policies.items():
        print(f"evaluated {name} ({len(runs)} run{'s' if len(runs) > 1 else ''})")
    args.out.mkdir(parents=True, exist_ok=True)
    md = markdown(results)
    (args.out / "evaluation.md").write_text(md)
    (args.out / "evaluation.json").write_text(
        json.dumps({"seeds": [SEED0, SEED0 + args.episodes - 1], "env": args.env, **results}, indent=2)
    )
    plot(results, args.out / "evaluation.png")
    print(md)


if __name__ == "__main__":
    main()
