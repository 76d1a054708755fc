"""Recorded leaders: the trajectory format, the importers of highD, NGSIM and SUMO's FCD output,
and the loading of trajectory sets for the trajectory scenario (cached, shared by every env made
with the same files)."""

from __future__ import annotations

import functools
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

from carfollow import _core
from carfollow.errors import ConfigError
from carfollow.trajectories.format import COLUMNS, Track, read, write
from carfollow.trajectories.report import ImportReport

__all__ = ["COLUMNS", "DATASETS", "ImportReport", "Track", "dataset_files", "load", "read", "write"]

#: Trajectory sets shipped with the package: name -> files (``carfollow/Traffic-v0``'s data).
DATASETS = {
    "traffic": ("traffic_sumo.npz", "traffic_highway_env.npz"),
    "traffic-sumo": ("traffic_sumo.npz",),
    "traffic-highway-env": ("traffic_highway_env.npz",),
}


def dataset_files(spec: str | Sequence[str]) -> list[Path]:
    """The files of ``trajectory.file``: a path, a list of paths, or a shipped dataset's name."""
    if isinstance(spec, str) and spec in DATASETS:
        root = resources.files("carfollow.traffic") / "data"
        return [Path(str(root / name)) for name in DATASETS[spec]]
    paths = [spec] if isinstance(spec, (str, Path)) else list(spec)
    if not paths:
        raise ConfigError(
            "trajectory.file is an empty list; allowed: a path, a list of paths, or one of " + ", ".join(DATASETS)
        )
    out = []
    for p in paths:
        if not isinstance(p, (str, Path)):
            raise ConfigError(
                f"trajectory.file = {p!r}; allowed: a path, a list of paths, or one of " + ", ".join(DATASETS)
            )
        path = Path(p).expanduser()
        if not path.exists():
            raise ConfigError(f"trajectory.file: no trajectory file at {p} (shipped datasets: {', '.join(DATASETS)})")
        out.append(path.resolve())
    return out


def load(
    spec: str | Sequence[str], smoothing: float = 0.0, vehicle: dict[str, Any] | None = None
) -> _core.TrajectorySet:
    """The trajectory set of ``spec`` (see :func:`dataset_files`), smoothed by ``smoothing``
    seconds for a car of ``vehicle``'s geometry. Sets are cached by file, modification time,
    smoothing and geometry, so a vector env of any size reads its files once."""
    files = dataset_files(spec)
    geometry = tuple(sorted((k, float(v)) for k, v in (vehicle or {}).items() if k in ("lf", "lr")))
    return _load(tuple((str(f), f.stat().st_mtime_ns) for f in files), float(smoothing), geometry)


@functools.lru_cache(maxsize=8)
def _load(
    files: tuple[tuple[str, int], ...], smoothing: float, geometry: tuple[tuple[str, float], ...]
) -> _core.TrajectorySet:
    tracks: list[Track] = []
    for name, _ in files:
        for tr in read(name):
            if len(files) > 1:
                tr["id"] = f"{Path(name).stem}/{tr['id']}"
            tracks.append(tr)
    return _core.TrajectorySet(tracks, smoothing, dict(geometry) or None)
