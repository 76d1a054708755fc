"""Leader-follower pairs from vehicles' tracks: what every importer does once its dataset's
quirks are handled. A pair is a run of consecutive frames in which one vehicle follows the same
leader; it becomes one trajectory of the format (the leader), with the follower recorded behind
it."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from carfollow.trajectories.format import Track
from carfollow.trajectories.report import ImportReport

__all__ = ["Vehicle", "extract_pairs"]


@dataclass
class Vehicle:
    """One vehicle's track in the format's frame (centre positions, ``y`` to the left), its
    frames consecutive integers, and its leader's key at each frame (None: no leader)."""

    key: str
    frames: np.ndarray
    x: np.ndarray
    y: np.ndarray
    length: float | None
    leader: Sequence[str | None]
    heading: np.ndarray | None = None
    speed: np.ndarray | None = None


def _samples(v: Vehicle, idx: np.ndarray) -> dict[str, object]:
    """Vehicle ``v`` at its samples ``idx``: positions, and heading, speed and length where it
    has them."""
    out: dict[str, object] = {"x": v.x[idx].tolist(), "y": v.y[idx].tolist()}
    if v.heading is not None:
        out["heading"] = v.heading[idx].tolist()
    if v.speed is not None:
        out["speed"] = v.speed[idx].tolist()
    if v.length is not None:
        out["length"] = float(v.length)
    return out


def _runs(leaders: Sequence[str | None]) -> list[tuple[int, int, str]]:
    """``(start, stop, leader)`` of each run of the same leader."""
    out: list[tuple[int, int, str]] = []
    start = 0
    for k in range(1, len(leaders) + 1):
        if k == len(leaders) or leaders[k] != leaders[start]:
            lead = leaders[start]
            if lead is not None:
                out.append((start, k, lead))
            start = k
    return out


#: Above this median time gap [s] a vehicle is not following its leader (it drives freely).
MAX_TIME_GAP = 4.0


def extract_pairs(
    vehicles: Mapping[str, Vehicle],
    frame_rate: float,
    min_duration: float,
    report: ImportReport,
    lanes: dict[str, float] | None = None,
    prefix: str = "",
) -> list[Track]:
    """Every run of at least ``min_duration`` seconds in which a vehicle follows one leader
    (within a median time gap of ``MAX_TIME_GAP``), as a trajectory of the leader with the
    follower recorded; ``report`` counts what was dropped and why."""
    tracks: list[Track] = []
    for v in vehicles.values():
        for a, b, lead in _runs(v.leader):
            report.pairs += 1
            leader = vehicles.get(lead)
            if leader is None:
                report.drop("with a leader that has no track")
                continue
            frames = v.frames[a:b]
            common = np.intersect1d(frames, leader.frames)
            # The longest stretch of consecutive frames that both vehicles recorded.
            if len(common) == 0:
                report.drop("with a leader recorded at other times")
                continue
            breaks = np.flatnonzero(np.diff(common) != 1)
            pieces = np.split(common, breaks + 1)
            span = max(pieces, key=len)
            if (len(span) - 1) / frame_rate < min_duration:
                report.drop(f"following for less than {min_duration:g} s")
                continue
            fi = np.searchsorted(v.frames, span)
            li = np.searchsorted(leader.frames, span)
            distance = np.hypot(leader.x[li] - v.x[fi], leader.y[li] - v.y[fi])
            speed = np.hypot(*np.gradient(np.stack([v.x[fi], v.y[fi]]), 1.0 / frame_rate, axis=1))
            if np.median(distance / np.maximum(speed, 1.0)) > MAX_TIME_GAP:
                report.drop(f"not following (median time gap above {MAX_TIME_GAP:g} s)")
                continue
            tr: Track = {"id": f"{prefix}{v.key}<{lead}@{int(span[0])}", "t": (span / frame_rate).tolist()}
            tr.update(_samples(leader, li))
            if lanes is not None:
                tr["lanes"] = dict(lanes)
            tr["follower"] = _samples(v, fi)
            tracks.append(tr)
            report.kept += 1
    return tracks
