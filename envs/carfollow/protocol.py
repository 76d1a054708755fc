"""The field's test protocols as a grid of tests per protocol (``carfollow protocol``): Euro NCAP's
car-to-car rear tests (CCRs at every speed from 10 to 80 km/h in 5 km/h steps, CCRm from 30 to
80 km/h, CCRb at both gaps and both decelerations) and the ACC cut-in and cut-out, each test one
episode of the core's protocol scenario per policy and seed.

Per test: whether the cars' bodies touched (the bumper gap, the axle gap less both overhangs,
reached 0: the protocols' collision, stricter than the env's termination at an axle gap of 0),
the impact speed (the closing speed then) and the speed reduction before it, the minimum bumper
gap and time to collision, the peak deceleration and the largest 2-s average one, the largest
1-s average rate of deceleration, the peak acceleration, the peak jerk, the smallest steady time
gap, and each ISO 15622 limit (:data:`ISO_15622`) the test broke."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from carfollow import _core
from carfollow.conditions import ALL_CONDITIONS
from carfollow.env import merge_sections
from carfollow.episode import Episode
from carfollow.errors import ConfigError

__all__ = [
    "ISO_15622",
    "PROTOCOLS",
    "VALIDATION_PROTOCOLS",
    "Grid",
    "collides_from",
    "collision_onset",
    "describe",
    "markdown",
    "outcome",
    "plot",
    "run",
    "touched",
    "write",
]

#: ISO 15622's limits on an ACC, as commonly cited: name -> (metric, bound, the metric must be <=
#: (True) or >= (False) it).
ISO_15622 = {
    "decel_2s > 3.5": ("decel_2s", 3.5, True),
    "decel_rate > 2.5": ("decel_rate", 2.5, True),
    "accel > 2.0": ("peak_accel", 2.0, True),
    "time_gap < 0.8": ("steady_time_gap", 0.8, False),
}

#: Steady following, where the time gap is read: closing speed and acceleration this small [m/s,
#: m/s^2], above this speed [m/s].
_STEADY = (0.3, 0.2, 5.0)


@dataclass(frozen=True)
class Grid:
    """One protocol's tests: the ``protocol`` section of each, and what varies along the grid."""

    scenario: str
    sweep: str
    tests: tuple[dict[str, float], ...]


def describe(test: Mapping[str, float]) -> str:
    """A test's parameters as the report names it (``"gap 12, decel 6"``)."""
    return ", ".join(f"{k} {v:g}" for k, v in test.items())


#: The protocols' grids.
PROTOCOLS = {
    "ccrs": Grid("ccrs", "speed [km/h]", tuple({"speed": float(v)} for v in range(10, 81, 5))),
    "ccrm": Grid("ccrm", "speed [km/h]", tuple({"speed": float(v)} for v in range(30, 81, 5))),
    "ccrb": Grid(
        "ccrb", "gap [m], decel [m/s²]", tuple({"gap": g, "decel": d} for g in (12.0, 40.0) for d in (2.0, 6.0))
    ),
    # At 100 km/h, a car 10-30 km/h slower cuts in 5-30 m ahead.
    "cut_in": Grid(
        "cut_in",
        "gap [m] at the cut-in",
        tuple({"target_speed": 100.0 - dv, "gap": g} for dv in (10.0, 20.0, 30.0) for g in (5.0, 10.0, 20.0, 30.0)),
    ),
    # A stopped car revealed 40 m ahead of the car in front (farther when it needs more to leave).
    "cut_out": Grid(
        "cut_out", "speed [km/h]", tuple({"speed": float(v), "target_speed": 0.0} for v in range(30, 121, 10))
    ),
}

#: The same protocols at parameters between the report's, none of them a test of ``PROTOCOLS``:
#: what a choice of policies may play (``baselines/select_checkpoint.py --protocols``) without
#: choosing on the tests it is reported on.
VALIDATION_PROTOCOLS = {
    "ccrs": Grid("ccrs", "speed [km/h]", tuple({"speed": v + 2.5} for v in range(10, 80, 5))),
    "ccrm": Grid("ccrm", "speed [km/h]", tuple({"speed": v + 2.5} for v in range(30, 80, 5))),
    "ccrb": Grid(
        "ccrb", "gap [m], decel [m/s²]", tuple({"gap": g, "decel": d} for g in (20.0, 30.0) for d in (3.0, 5.0))
    ),
    "cut_in": Grid(
        "cut_in",
        "gap [m] at the cut-in",
        tuple({"target_speed": 100.0 - dv, "gap": g} for dv in (15.0, 25.0) for g in (7.5, 15.0, 25.0)),
    ),
    "cut_out": Grid(
        "cut_out", "speed [km/h]", tuple({"speed": float(v), "target_speed": 0.0} for v in range(35, 116, 10))
    ),
}

#: The report's columns: metric -> header.
_COLUMNS = {
    "collision": "collision",
    "impact_speed": "impact [km/h]",
    "speed_reduction": "reduction [km/h]",
    "min_gap": "min gap [m]",
    "min_ttc": "min TTC [s]",
    "peak_decel": "peak decel [m/s²]",
    "decel_2s": "2-s decel [m/s²]",
    "decel_rate": "decel rate [m/s³]",
    "peak_accel": "peak accel [m/s²]",
    "peak_jerk": "peak jerk [m/s³]",
    "steady_time_gap": "steady time gap [s]",
}

#: The diagnostics a test reads.
SERIES = ("t", "gap", "vx_follower", "vx_leader", "accel", "jerk", "target")

_BODY = _core.FRONT_OVERHANG + _core.REAR_OVERHANG


def _window_mean(x: np.ndarray, n: int) -> np.ndarray:
    """Means of every ``n`` consecutive samples (the whole series if shorter)."""
    n = max(1, min(n, len(x)))
    c = np.concatenate([[0.0], np.cumsum(x)])
    means: np.ndarray = (c[n:] - c[:-n]) / n
    return means


def collision_onset(ep: Episode) -> int | None:
    """The first step at which the bodies touch, if they do."""
    hit = np.flatnonzero(ep.series["gap"] - _BODY <= 0.0)
    return int(hit[0]) if hit.size else None


def outcome(ep: Episode, dt: float) -> dict[str, Any]:
    """The outcome of one test (module docstring), from its episode at control period ``dt``."""
    s = ep.series
    bumper = s["gap"] - _BODY
    closing = s["vx_follower"] - s["vx_leader"]
    hit = collision_onset(ep)
    end = len(bumper) if hit is None else hit + 1
    accel, jerk = s["accel"][:end], s["jerk"][1:end]
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc = np.where(closing[:end] > 0.1, np.maximum(bumper[:end], 0.0) / closing[:end], np.inf)
        time_gap = bumper[:end] / s["vx_follower"][:end]
    closing_tol, accel_tol, v_min = _STEADY
    steady = (np.abs(closing[:end]) < closing_tol) & (np.abs(accel) < accel_tol) & (s["vx_follower"][:end] > v_min)
    steady[: int(round(2.0 / dt))] = False  # not the start, before any controller has acted
    second = int(round(1.0 / dt))
    decel_rate = -np.diff(accel[::second]) / 1.0 if len(accel) > second else np.zeros(1)
    v0 = s["vx_follower"][0]
    at = hit if hit is not None else int(np.argmin(bumper))
    out: dict[str, Any] = {
        "collision": hit is not None,
        "impact_speed": float(3.6 * closing[hit]) if hit is not None else 0.0,
        "speed_reduction": float(3.6 * (v0 - s["vx_follower"][at])),
        "min_gap": float(bumper[:end].min()),
        "min_ttc": float(ttc.min()),
        "peak_decel": float(max(0.0, -accel.min())),
        "decel_2s": float(max(0.0, -_window_mean(accel, int(round(2.0 / dt))).min())),
        "decel_rate": float(max(0.0, decel_rate.max(initial=0.0))),
        "peak_accel": float(max(0.0, accel.max())),
        "peak_jerk": float(np.abs(jerk).max(initial=0.0)),
        "steady_time_gap": float(time_gap[steady].min()) if steady.any() else float("nan"),
        "switches": int(np.count_nonzero(np.diff(s["target"][:end]))),
        "ended_by": ep.termination_reason,
    }
    out["iso_violations"] = [
        name
        for name, (key, bound, upper) in ISO_15622.items()
        if np.isfinite(out[key]) and (out[key] > bound if upper else out[key] < bound)
    ]
    return out


def run(
    policies: Mapping[str, Sequence[str]],
    protocols: Sequence[str] | None = None,
    seeds: Sequence[int] = (0,),
    condition: str = "nominal",
    sections: Mapping[str, Any] | None = None,
    progress: bool = True,
    validation: bool = False,
) -> dict[str, Any]:
    """Plays every test of every protocol (``PROTOCOLS``, or with ``validation``
    ``VALIDATION_PROTOCOLS``; all by default) with every run of every policy
    (``carfollow.benchmark.parse_policies``'s labels) for every seed, in ``condition`` (a
    benchmark condition's sections, then ``sections`` over them); returns the report's data."""
    from tqdm import tqdm

    from carfollow.evaluation import agent_kwargs, episodes
    from carfollow.policies import make_policy
    from carfollow.vector import CarFollowVectorEnv

    grids = VALIDATION_PROTOCOLS if validation else PROTOCOLS
    names = list(protocols or grids)
    for n in names:
        if n not in grids:
            raise ConfigError(f"protocol = {n!r}; allowed: {', '.join(grids)}")
    if condition not in ALL_CONDITIONS:
        raise ConfigError(f"condition = {condition!r}; allowed: {', '.join(ALL_CONDITIONS)}")
    if not seeds:
        raise ConfigError("seeds: give at least one")
    world = merge_sections(dict(ALL_CONDITIONS[condition].sections), dict(sections or {}))
    dt = 1.0 / _core.default_config()["timing"]["control_hz"]
    jobs = [(p, label, spec) for p in names for label, runs in policies.items() for spec in runs]
    results: dict[str, dict[str, list[list[list[dict[str, Any]]]]]] = {
        p: {label: [] for label in policies} for p in names
    }
    with tqdm(total=len(jobs), desc="protocol", unit="run", disable=not progress) as bar:
        for p, label, spec in jobs:
            grid, policy = grids[p], None
            per_test: list[list[dict[str, Any]]] = []
            for test in grid.tests:
                cell = merge_sections(world, {"protocol": test})
                if policy is None:
                    probe = CarFollowVectorEnv(1, grid.scenario, **merge_sections(agent_kwargs(spec), cell))
                    policy = make_policy(spec, probe)
                eps = episodes(spec, [grid.scenario] * len(seeds), list(seeds), cell, policy, series=SERIES)
                per_test.append([outcome(e, dt) for e in eps])
            results[p][label].append(per_test)
            bar.set_postfix_str(f"{label} / {p}")
            bar.update()
    return {
        "protocols": {
            p: {"scenario": grids[p].scenario, "sweep": grids[p].sweep, "tests": list(grids[p].tests)} for p in names
        },
        "policies": {label: list(runs) for label, runs in policies.items()},
        "seeds": list(seeds),
        "validation": validation,
        "condition": condition,
        "sections": dict(sections or {}),
        "iso_15622": {k: {"metric": m, "bound": b} for k, (m, b, _) in ISO_15622.items()},
        "results": {p: {label: _summaries(r) for label, r in by.items()} for p, by in results.items()},
    }


def _summaries(runs: list[list[list[dict[str, Any]]]]) -> list[dict[str, Any]]:
    """Each test's outcome over every run and seed: the collision rate, the other metrics' means
    (and their spread over runs and seeds), the ISO limits any of them broke."""
    out = []
    for k in range(len(runs[0])):
        tests = [seed for run in runs for seed in run[k]]
        row: dict[str, Any] = {"n": len(tests), "collision": float(np.mean([t["collision"] for t in tests]))}
        for key in tests[0]:
            if key in ("collision", "iso_violations", "ended_by"):
                continue
            v = np.array([t[key] for t in tests], dtype=np.float64)
            row[key] = float(np.mean(v))
            if len(v) > 1 and np.isfinite(v).all():
                row[key + "_std"] = float(np.std(v, ddof=1))
        row["iso_violations"] = sorted({name for t in tests for name in t["iso_violations"]})
        row["ended_by"] = sorted({t["ended_by"] for t in tests if t["ended_by"]})
        out.append(row)
    return out


def touched(data: Mapping[str, Any], protocol: str, label: str) -> list[bool]:
    """Per test of ``protocol``, whether ``label``'s car touched the one it follows (in any run or
    seed)."""
    return [r["collision"] > 0.0 for r in data["results"][protocol][label]]


def collides_from(data: Mapping[str, Any], protocol: str, label: str) -> str:
    """Where ``label`` collides (in any run or seed): on a grid of speeds the lowest speed, and
    whether it collides at every speed above it; on another grid, in how many of its tests; and
    the highest mean impact speed (``"none"``, ``"55 km/h, ≤ 9.5 km/h"``, ``"55 km/h (not all
    above), ≤ 3.1 km/h"``, ``"3 of 12, ≤ 12.1 km/h"``)."""
    rows = data["results"][protocol][label]
    tests = data["protocols"][protocol]["tests"]
    hit = touched(data, protocol, label)
    if not any(hit):
        return "none"
    worst = f"≤ {max(r['impact_speed'] for r in rows):.1f} km/h"
    if not _by_speed(tests):
        return f"{sum(hit)} of {len(hit)}, {worst}"
    i = hit.index(True)
    return f"{tests[i]['speed']:g} km/h" + ("" if all(hit[i:]) else " (not all above)") + f", {worst}"


def _ended(data: Mapping[str, Any], label: str) -> str:
    """How many of ``label``'s tests ended early (in any run or seed), per reason."""
    counts: dict[str, int] = {}
    for p in data["protocols"]:
        for row in data["results"][p][label]:
            for reason in row["ended_by"]:
                counts[reason] = counts.get(reason, 0) + 1
    n = sum(len(data["results"][p][label]) for p in data["protocols"])
    return ", ".join(f"{reason} {k}/{n}" for reason, k in sorted(counts.items())) or "-"


def _by_speed(tests: Sequence[Mapping[str, float]]) -> bool:
    """Whether a grid varies the speed only."""
    return all(set(t) <= {"speed", "target_speed"} for t in tests)


def _over(data: Mapping[str, Any]) -> str:
    return f" with {json.dumps(data['sections'])}" if data.get("sections") else ""


def _fmt(v: float, std: float | None = None) -> str:
    s = "-" if not np.isfinite(v) else f"{v:.2f}" if abs(v) < 100 else f"{v:.0f}"
    return s if std is None else f"{s} ± {std:.2f}"


def markdown(data: Mapping[str, Any]) -> str:
    """The report: per protocol, a table of every test per policy, and the onset of collisions."""
    seeds = data["seeds"]
    lines = [
        "# Test protocols" + (" (validation)" if data.get("validation") else ""),
        "",
        *(
            ["The tests between the report's (`VALIDATION_PROTOCOLS`), which a choice of policies plays.", ""]
            if data.get("validation")
            else []
        ),
        f"Condition `{data['condition']}`{_over(data)}; {len(seeds)} seed(s) per test and run; a policy's cells are "
        "means over its runs and seeds (collision: the share of them that collided). Distances bumper to bumper; "
        "speeds in km/h.",
        "",
        "## Collisions from",
        "",
        "Where each policy's bodies first touch the car in front (on the speed grids, the lowest speed; elsewhere, "
        "in how many tests), and the highest impact speed of its tests.",
        "",
        "| policy | " + " | ".join(data["protocols"]) + " | ended early |",
        "|---|" + "---|" * (len(data["protocols"]) + 1),
    ]
    for label in data["policies"]:
        ended = _ended(data, label)
        lines.append(
            f"| {label} | " + " | ".join(collides_from(data, p, label) for p in data["protocols"]) + f" | {ended} |"
        )
    head = " | ".join(_COLUMNS.values())
    for p, spec in data["protocols"].items():
        lines += ["", f"## {p}", "", f"| policy | test | {head} | ISO 15622 broken |"]
        lines.append("|---|---|" + "---|" * (len(_COLUMNS) + 1))
        for label in data["policies"]:
            for test, row in zip(spec["tests"], data["results"][p][label], strict=True):
                cells = [_fmt(row[c], None if c == "collision" else row.get(c + "_std")) for c in _COLUMNS]
                broken = ", ".join(row["iso_violations"]) or "-"
                lines.append(f"| {label} | {describe(test)} | " + " | ".join(cells) + f" | {broken} |")
    return "\n".join(lines) + "\n"


def plot(data: Mapping[str, Any], path: Path) -> None:
    """Outcome against the grid per policy: the impact speed (0 without a collision) and the
    minimum bumper gap, one column per protocol."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(data["protocols"])
    fig, axes = plt.subplots(2, len(names), figsize=(3.6 * len(names), 5.4), squeeze=False)
    for c, p in enumerate(names):
        tests = data["protocols"][p]["tests"]
        numeric = _by_speed(tests)
        x = np.array([t["speed"] for t in tests]) if numeric else np.arange(len(tests))
        for label in data["policies"]:
            rows = data["results"][p][label]
            axes[0, c].plot(x, [r["impact_speed"] for r in rows], marker="o", ms=3, label=label)
            axes[1, c].plot(x, [r["min_gap"] for r in rows], marker="o", ms=3, label=label)
        axes[0, c].set_title(p)
        axes[1, c].axhline(0.0, color="k", lw=0.8)
        axes[1, c].set_xlabel(data["protocols"][p]["sweep"] if numeric else "test")
        if not numeric:
            for ax in axes[:, c]:
                ax.set_xticks(x, [describe(t) for t in tests], rotation=70, fontsize=6)
    axes[0, 0].set_ylabel("impact speed [km/h]")
    axes[1, 0].set_ylabel("min bumper gap [m]")
    axes[0, -1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write(data: Mapping[str, Any], out: Path) -> list[Path]:
    """Writes protocol.json, protocol.md and protocol.png into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "protocol.json", out / "protocol.md", out / "protocol.png"]
    paths[0].write_text(json.dumps(data, indent=1))
    paths[1].write_text(markdown(data))
    plot(data, paths[2])
    return paths
