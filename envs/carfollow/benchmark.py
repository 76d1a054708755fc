"""The benchmark across conditions: a fixed, versioned suite of named conditions (the paper's
nominal case and the ways the world departs from it), each played on the same held-out
episodes by every policy, ranked in a leaderboard.

Each condition (:mod:`carfollow.conditions`) is a set of configuration sections over the
defaults. Every policy plays, in every condition, the held-out ``Random-v0`` episodes (seeds
``SEED0 ...``) and the paper's two maneuvers, over the native vector env. A saved model acts at
its trained control rate and on its trained observation; everything else is the condition's. The
built-in controllers believe the nominal car (``controller.model``), whatever the condition does
to the plant.

Scores: ``score`` is the return per second of episode in percent (100: every second driven
without cost; a failure's penalty can make it negative), averaged over the episodes. Several
runs of one policy (training seeds, ``label=glob`` on the command line) are aggregated with
rliable: the mean and the interquartile mean (IQM) of the per-episode scores of all runs, with
95% stratified-bootstrap confidence intervals over runs; failures are counted over all runs'
episodes.
"""

from __future__ import annotations

import glob
import json
import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from carfollow import cluster
from carfollow.conditions import ALL_CONDITIONS, CONDITIONS, DOMAIN_RANDOMIZATION, HELD_OUT, Condition
from carfollow.env import merge_sections
from carfollow.errors import ConfigError
from carfollow.evaluation import RECORDED, SEED0
from carfollow.metrics import iqm, score, summarize
from carfollow.policies import POLICIES, PRETRAINED_PREFIX, SAFETY_SUFFIX, is_model, resolve
from carfollow.registration import env_sections

__all__ = [
    "CONDITIONS",
    "DOMAIN_RANDOMIZATION",
    "SUITE_VERSION",
    "Condition",
    "episodes",
    "parse_policies",
    "run",
    "write",
]

#: Bumped whenever a condition or the episode set changes: results of different versions do not
#: compare.
SUITE_VERSION = 1


#: The paper's maneuvers played in every condition beside the random episodes.
MANEUVERS = ("lane_change", "stop_and_go")
#: The env whose episodes the suite plays unless told otherwise.
DEFAULT_ENV = "carfollow/Random-v0"


def episodes(n: int, env_id: str = DEFAULT_ENV) -> tuple[list[str], list[int], dict[str, Any]]:
    """The held-out episode set and the configuration sections it runs in: ``n`` Random-v0
    seeds from ``SEED0`` and both maneuvers; for another env id, ``n`` of its episodes from
    ``SEED0``."""
    if n < 1:
        raise ConfigError(f"episodes = {n}; allowed: an integer >= 1")
    seeds = [SEED0 + i for i in range(n)]
    if env_id == DEFAULT_ENV:
        return ["random"] * n + list(MANEUVERS), seeds + [0] * len(MANEUVERS), {}
    scenario, sections = env_sections(env_id)
    return [scenario] * n, seeds, sections


def parse_policies(specs: Sequence[str]) -> dict[str, list[str]]:
    """Command-line policies as ``label -> runs``: ``smc``, ``idm``, ``pd``, ``mpc``, ``mpc_lag``,
    ``random``, ``oracle`` (privileged: it plans on the simulator), ``recorded`` (the trajectory
    file's own follower, on recorded leaders), a saved model
    (SB3's ``PATH.zip``, RLlib's ``PATH.rllib``; labelled by its directory), or ``LABEL=GLOB``
    for several runs of one policy (e.g. ``'ppo=runs/ppo/seed*/model.zip'``, quoted so that the
    shell leaves the glob to us); any of them with ``+safety`` appended, behind the safety filter."""
    out: dict[str, list[str]] = {}
    for given in specs:
        # SPEC+safety: that policy behind the safety filter, labelled so.
        spec, filtered = given.removesuffix(SAFETY_SUFFIX), given.endswith(SAFETY_SUFFIX)
        label, sep, pattern = spec.partition("=")
        if sep:
            runs = sorted(glob.glob(pattern))
            if not runs:
                raise ConfigError(f"policy {label!r}: no model matches {pattern!r}")
        elif spec in POLICIES or spec == RECORDED:
            runs = [spec]
        elif spec.startswith(PRETRAINED_PREFIX):
            runs = [resolve(spec)]
        elif is_model(spec):
            path = Path(spec.rstrip("/"))
            label, runs = path.parent.name or path.stem, [spec]
        else:
            raise ConfigError(
                f"policy = {spec!r}; allowed: {', '.join(POLICIES)}, {RECORDED}, pretrained:NAME, "
                "a path to a saved model (.zip or .rllib), or LABEL=GLOB"
            )
        if filtered:
            label, runs = label + SAFETY_SUFFIX, [r + SAFETY_SUFFIX for r in runs]
        if label in out:
            raise ConfigError(f"policy label {label!r} given twice")
        out[label] = runs
    return out


def _scores(eps: Sequence[Mapping[str, Any]]) -> np.ndarray:
    return np.array([score(e) for e in eps])


def _interval(scores: np.ndarray) -> dict[str, Any]:
    """Mean and IQM of a (runs x episodes) score matrix with rliable's 95% stratified-bootstrap
    intervals over runs."""
    from rliable import library as rly
    from rliable import metrics

    def agg(x: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_mean(x), metrics.aggregate_iqm(x)])

    point, ci = rly.get_interval_estimates({"p": scores}, agg, reps=2000)
    (mean, iqm), ((mean_lo, iqm_lo), (mean_hi, iqm_hi)) = point["p"], ci["p"]
    return {"mean": float(mean), "mean_ci": [float(mean_lo), float(mean_hi)],
            "iqm": float(iqm), "iqm_ci": [float(iqm_lo), float(iqm_hi)]}  # fmt: skip


def _aggregate(runs: Sequence[Sequence[Mapping[str, Any]]]) -> dict[str, Any]:
    """One policy in one condition: the summary of all runs' episodes, and the interval
    estimates of the score when there are several runs."""
    flat = [e for r in runs for e in r]
    out = summarize(flat)
    scores = np.stack([_scores(r) for r in runs])
    out["runs"] = len(runs)
    out["score_per_run"] = [float(s.mean()) for s in scores]
    out["iqm"] = iqm(scores)
    if len(runs) > 1:
        out["interval"] = _interval(scores)
    return out


def conditions_named(conditions: Sequence[str] | None) -> list[str]:
    """The conditions to play: the suite's (None), or the names given, a held-out group's name
    (``"unseen"``, ``"shifted"``: ``carfollow.conditions.HELD_OUT``) standing for its conditions."""
    if conditions is None:
        return list(CONDITIONS)
    names = [n for c in conditions for n in HELD_OUT.get(c, [c])]
    unknown = [c for c in names if c not in ALL_CONDITIONS]
    if unknown:
        groups = ", ".join(repr(g) for g in HELD_OUT)
        allowed = ", ".join(ALL_CONDITIONS)
        raise ConfigError(f"unknown conditions {unknown}; allowed: {allowed} or a held-out group: {groups}")
    return names


def run(
    policies: Mapping[str, Sequence[str]],
    conditions: Sequence[str] | None = None,
    n_episodes: int = 20,
    progress: bool = True,
    env_id: str = DEFAULT_ENV,
    address: str | None = None,
) -> dict[str, Any]:
    """Plays every run of every policy in every condition on the held-out episodes (of
    ``env_id``: Random-v0's and the maneuvers by default; a platoon id scores its agent's
    follower); returns the leaderboard's data (``write`` renders it). With ``address``, the
    (run, condition) jobs are Ray tasks on that cluster (``carfollow.cluster``): the same
    numbers."""
    names = conditions_named(conditions)
    scenarios, seeds, base = episodes(n_episodes, env_id)
    t0 = time.perf_counter()
    cells = [(label, spec, c) for label, runs in policies.items() for spec in runs for c in names]
    jobs = [(spec, scenarios, seeds, merge_sections(base, dict(ALL_CONDITIONS[c].sections))) for _, spec, c in cells]
    with tqdm(total=len(jobs), desc="benchmark", unit="run", disable=not progress) as bar:

        def done(i: int) -> None:
            bar.set_postfix_str(f"{cells[i][0]} / {cells[i][2]}")
            bar.update()

        played = cluster.play(jobs, address, done)
    per_condition: dict[str, dict[str, list[list[dict[str, Any]]]]] = {
        label: {c: [] for c in names} for label in policies
    }
    for (label, _, c), eps in zip(cells, played, strict=True):
        per_condition[label][c].append(eps)
    results = {label: {c: _aggregate(r) for c, r in by_c.items()} for label, by_c in per_condition.items()}
    return {
        "suite_version": SUITE_VERSION,
        "episodes": {
            "env": env_id,
            "seeds": [SEED0, SEED0 + n_episodes - 1],
            "maneuvers": list(MANEUVERS) if env_id == DEFAULT_ENV else [],
        },
        "conditions": {
            c: {"description": ALL_CONDITIONS[c].description, "sections": ALL_CONDITIONS[c].sections} for c in names
        },
        "policies": {label: list(runs) for label, runs in policies.items()},
        "results": results,
        "seconds": round(time.perf_counter() - t0, 1),
    }


def _cell(m: Mapping[str, Any]) -> str:
    if "interval" in m:
        iv = m["interval"]
        return f"{iv['mean']:.1f} (IQM {iv['iqm']:.1f} [{iv['iqm_ci'][0]:.1f}, {iv['iqm_ci'][1]:.1f}])"
    return f"{m['score']:.1f}"


def markdown(data: Mapping[str, Any]) -> str:
    """The leaderboard: score and failures per policy and condition, then each condition's
    metrics."""
    res, conds, eps = data["results"], list(data["conditions"]), data["episodes"]
    maneuvers = " and both of the paper's maneuvers" if eps["maneuvers"] else ""
    n_eps = next(iter(next(iter(res.values())).values()))["episodes"]
    head = "| policy | " + " | ".join(conds) + " |\n|---|" + "---:|" * len(conds)
    lines = [
        f"# carfollow benchmark, suite v{data['suite_version']}",
        "",
        f"Episodes per condition and run: {eps['env'].split('/')[-1]} seeds {eps['seeds'][0]}-{eps['seeds'][1]}"
        f"{maneuvers}. Score: return per second of "
        "episode in percent (100: every second driven without cost), mean over episodes; for several runs, the "
        "mean (IQM [95% bootstrap CI over runs]).",
        "",
        "## Score",
        "",
        head,
    ]
    lines += [f"| {p} | " + " | ".join(_cell(res[p][c]) for c in conds) + " |" for p in res]
    lines += ["", "## Failures (all runs' episodes)", "", head]
    for p in res:
        cells = [f"{res[p][c]['collisions'] + res[p][c]['failures']}/{res[p][c]['episodes']}" for c in conds]
        lines.append(f"| {p} | " + " | ".join(cells) + " |")
    cols = ["score", "return", "collisions", "failures", "spacing_rms", "max_abs_accel", "jerk_rms", "min_ttc",
            "observer_health"]  # fmt: skip
    names = ["score", "return", "collisions", "other failures", "spacing err rms [m]", "max abs accel [m/s²]",
             "jerk rms [m/s³]", "min TTC [s]", "observers converged"]  # fmt: skip
    for c in conds:
        lines += ["", f"## {c}", "", f"{data['conditions'][c]['description']}.", ""]
        lines += ["| policy | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
        for p in res:
            m = res[p][c]
            lines.append(f"| {p} | " + " | ".join(_fmt(m[k]) for k in cols) + " |")
    lines += ["", f"{len(res)} policies x {len(conds)} conditions x {n_eps} episodes in {data['seconds']} s.", ""]
    return "\n".join(lines)


def _fmt(v: float) -> str:
    if isinstance(v, int):
        return str(v)
    return "inf" if math.isinf(v) else f"{v:.3g}"


def heatmap(data: Mapping[str, Any], key: str, path: Path, title: str, cmap: str) -> None:
    """A policy x condition heat map of ``key`` (``score`` or ``failure_rate``), annotated."""
    from matplotlib.figure import Figure

    res, conds = data["results"], list(data["conditions"])
    pols = list(res)

    def value(m: Mapping[str, Any]) -> float:
        if key == "failure_rate":
            return 100.0 * float(m["collisions"] + m["failures"]) / float(m["episodes"])
        return float(m["interval"]["mean"] if "interval" in m else m[key])

    z = np.array([[value(res[p][c]) for c in conds] for p in pols])
    fig = Figure(figsize=(1.1 * len(conds) + 2.5, 0.55 * len(pols) + 1.8), layout="constrained")
    ax = fig.subplots()
    lo, hi = (0.0, 100.0) if key == "failure_rate" else (min(0.0, float(z.min())), 100.0)
    im = ax.imshow(z, cmap=cmap, vmin=lo, vmax=hi, aspect="auto")
    ax.set_xticks(range(len(conds)), conds, rotation=35, ha="right")
    ax.set_yticks(range(len(pols)), pols)
    for i in range(len(pols)):
        for j in range(len(conds)):
            ax.text(j, i, f"{z[i, j]:.0f}", ha="center", va="center", fontsize=8,
                    color="white" if (z[i, j] - lo) / (hi - lo + 1e-9) < 0.35 else "black")  # fmt: skip
    fig.colorbar(im, ax=ax, shrink=0.8)
    ax.set_title(title)
    fig.savefig(path, dpi=110)


def write(data: Mapping[str, Any], out: Path) -> list[Path]:
    """Writes ``leaderboard.json``, ``leaderboard.md``, ``score.png`` and ``failures.png``."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "leaderboard.json", out / "leaderboard.md", out / "score.png", out / "failures.png"]
    paths[0].write_text(json.dumps(data, indent=2))
    paths[1].write_text(markdown(data))
    heatmap(data, "score", paths[2], "score (% of the episode driven well)", "RdYlGn")
    heatmap(data, "failure_rate", paths[3], "failed episodes (%)", "Reds")
    return paths
