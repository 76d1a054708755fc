"""Every metric of an episode, computed once (on :class:`carfollow.episode.Episode`): the
evaluation's and the benchmark's per-episode metrics and their summaries, the observers' rms
errors that ``carfollow reproduce`` reports, the score, and the signal norms of the
string-stability analysis."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from carfollow.episode import Episode

__all__ = [
    "METRICS",
    "OBSERVERS",
    "OBSERVER_WARMUP",
    "SERIES",
    "episode_metrics",
    "iqm",
    "l2",
    "linf",
    "observer_rms",
    "score",
    "summarize",
]

#: Per-episode metrics: key -> label (unit).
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
    "observer_health": "observers converged",
}

#: The observers: name -> (the error's diagnostic, its unit).
OBSERVERS = {
    "dxr'": ("dxr_dot_error", "m/s"),
    "dyr'": ("dyr_dot_error", "m/s"),
    "psi_r'": ("psi_r_dot_error", "rad/s"),
    "leader yaw rate": ("yaw_rate_leader_error", "rad/s"),
}

#: The diagnostics (``carfollow.INFO_FIELDS``) the metrics read.
SERIES = (
    "t",
    "spacing_error",
    "accel",
    "jerk",
    "lateral_offset",
    "steering",
    "ttc",
    "observers_converged",
    *(error for error, _ in OBSERVERS.values()),
)

#: Time after which the observers are expected to have converged [s] (the paper's ~3 s).
OBSERVER_WARMUP = 3.0


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2))) if len(x) else 0.0


def observer_rms(ep: Episode, t0: float = OBSERVER_WARMUP) -> dict[str, float]:
    """Each observer's rms error (estimate minus truth) over the steps at ``t >= t0``."""
    late = ep.t >= t0
    return {name: _rms(ep.column(error)[late]) for name, (error, _) in OBSERVERS.items()}


def score(ep: Episode | Mapping[str, Any]) -> float:
    """Return per second of episode, in percent (100: every second driven without cost; a
    failure's penalty can make it negative)."""
    if isinstance(ep, Episode):
        return 100.0 * ep.episode_return / ep.duration
    return 100.0 * float(ep["return"]) / float(ep["duration"])


def episode_metrics(ep: Episode) -> dict[str, Any]:
    """The metrics of one episode. Means and rms are over its ``T`` steps (the rows after the
    reset state); the steering's total variation is per second; the observer error (of ``dxr'``)
    and health (the fraction of steps with all three observers converged) count the steps after
    ``OBSERVER_WARMUP``."""
    steps = ep.steps
    if steps < 1 or len(ep.t) != steps + 1:
        raise ValueError(f"an episode needs T >= 1 steps and T + 1 rows; got {len(ep.t)} rows and {steps} rewards")
    dt = float(ep.t[1] - ep.t[0])
    after = {k: ep.column(k)[1:] for k in SERIES}
    late = after["t"] >= OBSERVER_WARMUP
    return {
        "return": ep.episode_return,
        "duration": ep.duration,
        "spacing_rms": _rms(after["spacing_error"]),
        "max_abs_accel": float(np.max(np.abs(after["accel"]))),
        "jerk_rms": _rms(after["jerk"]),
        "min_ttc": float(np.min(after["ttc"])),
        "lateral_rms": _rms(after["lateral_offset"]),
        "steering_tv": float(np.sum(np.abs(np.diff(ep.column("steering")))) / (steps * dt)),
        "observer_rms": observer_rms(ep)["dxr'"],
        "observer_health": float(np.mean(after["observers_converged"][late] == 3)) if late.any() else 0.0,
        "termination_reason": ep.termination_reason,
        "steps": steps,
    }


def summarize(episodes: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Means over episodes' metrics (return with its spread), the smallest time to collision (0
    if any collided), failures by reason, and ``score``: the mean of :func:`score`."""
    if not episodes:
        raise ValueError("no episodes to summarize")
    reasons = [e["termination_reason"] for e in episodes]

    def mean(k: str) -> float:
        return float(np.mean([e[k] for e in episodes]))

    by_reason: dict[str, int] = {}
    for r in reasons:
        if r is not None:
            by_reason[r] = by_reason.get(r, 0) + 1
    returns = np.array([e["return"] for e in episodes])
    return {
        "return": float(np.mean(returns)),
        "return_std": float(np.std(returns)),
        "score": float(np.mean([score(e) for e in episodes])),
        **{k: mean(k) for k in ("spacing_rms", "max_abs_accel", "jerk_rms", "lateral_rms", "steering_tv")},
        "observer_rms": mean("observer_rms"),
        "observer_health": mean("observer_health"),
        "min_ttc": float(max(0.0, min(e["min_ttc"] for e in episodes))),
        "collisions": by_reason.get("collision", 0),
        "failures": sum(n for r, n in by_reason.items() if r != "collision"),
        "failures_by_reason": by_reason,
        "episodes": len(episodes),
    }


def iqm(x: np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50%, cut as scipy's ``trim_mean(x, 0.25)``
    (which rliable uses) cuts it."""
    x = np.sort(np.ravel(x))
    cut = int(0.25 * len(x))
    return float(np.mean(x[cut : len(x) - cut]))


def l2(x: np.ndarray, dt: float) -> float:
    """The L2 norm of a signal sampled every ``dt`` seconds, ``sqrt(sum x^2 dt)``."""
    return float(np.sqrt(np.sum(np.asarray(x) ** 2) * dt))


def linf(x: np.ndarray) -> float:
    """The L-infinity norm of a signal, ``max |x|``."""
    return float(np.max(np.abs(x)))
