"""The one trajectory format: CSV (or NumPy ``.npz``) columns in SI units.

Required: ``t`` [s], ``x``, ``y`` [m] of the vehicle's centre, ``x`` along the road, ``y`` to the
left (a right-handed frame; leaders drive towards ``+x`` on straight roads with lanes).
Optional:

* ``id``: one trajectory per id (first appearance order); without it, the file is one trajectory.
* ``heading`` [rad, counter-clockwise from ``+x``] and ``speed`` [m/s]: the heading replaces the
  direction of motion derived from the positions; a speed is checked against the positions.
* ``length`` [m]: the vehicle's length (constant per trajectory).
* ``lanes``, ``lane_width`` [m], ``right_edge`` [m]: straight lanes along ``+x``, ``right_edge``
  the ``y`` of the road's right edge (constant per trajectory).
* ``follower_x``, ``follower_y`` (and ``follower_heading``, ``follower_speed``,
  ``follower_length``): a recorded follower behind the leader on the same rows (a human driver in
  highD and NGSIM, the simulator's car-following model in SUMO), the "recorded driver" baseline.

A CSV has one header row; errors name the file, the row (as a spreadsheet numbers it: the header
is row 1) and the column. In an ``.npz`` each column is an array of equal length; its "rows" are
the array indices.
"""

from __future__ import annotations

import csv
import math
import zipfile
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from carfollow.errors import ConfigError

__all__ = ["COLUMNS", "FOLLOWER", "LANES", "REQUIRED", "read", "read_columns", "write"]

REQUIRED = ("t", "x", "y")
FOLLOWER = ("follower_x", "follower_y", "follower_heading", "follower_speed", "follower_length")
LANES = ("lanes", "lane_width", "right_edge")
COLUMNS = ("id", *REQUIRED, "heading", "speed", "length", *LANES, *FOLLOWER)

#: A trajectory as the core reads it (``carfollow._core.TrajectorySet``).
Track = dict[str, Any]


def _fail(path: Path, what: str) -> ConfigError:
    return ConfigError(f"{path}: {what}")


def _columns_csv(path: Path) -> tuple[dict[str, list[str]], list[int]]:
    with path.open(newline="") as f:
        reader = csv.reader(f)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise _fail(path, "empty file: no header row") from None
        cols: dict[str, list[str]] = {h: [] for h in header}
        rows: list[int] = []
        for row in reader:
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != len(header):
                raise _fail(path, f"row {reader.line_num} has {len(row)} cells, the header {len(header)}")
            for h, c in zip(header, row, strict=True):
                cols[h].append(c.strip())
            rows.append(reader.line_num)
    return cols, rows


def _columns_npz(path: Path) -> dict[str, np.ndarray]:
    """The columns of an ``.npz`` file, each a one-dimensional array of numbers (or of strings, for
    ``id``), with errors naming the file and the column."""
    if not zipfile.is_zipfile(path):
        raise _fail(path, "is not an .npz archive (a zip file of named NumPy arrays, one per column): write it with "
                    "numpy.savez or carfollow.trajectories.write")  # fmt: skip
    try:
        z = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as e:
        raise _fail(path, f"is a damaged .npz archive ({e})") from None
    out: dict[str, np.ndarray] = {}
    with z:
        for k in z.files:
            try:
                v = z[k]
            except (ValueError, OSError, EOFError, zipfile.BadZipFile) as e:
                raise _fail(path, f"column {k} cannot be read without unpickling Python objects ({e})") from None
            if v.ndim != 1:
                raise _fail(path, f"column {k} has shape {v.shape}; every column is one-dimensional, a value per row")
            if v.dtype.kind not in ("fiub" if k != "id" else "fiubUS"):
                raise _fail(path, f"column {k} holds values of dtype {v.dtype}, not numbers")
            out[k] = v
    return out


def _numbers(path: Path, name: str, cells: Sequence[Any], rows: Sequence[int]) -> np.ndarray:
    try:
        return np.asarray(cells, dtype=np.float64)
    except ValueError:
        for cell, row in zip(cells, rows, strict=True):
            try:
                float(cell)
            except ValueError:
                raise _fail(path, f"row {row}, column {name}: {cell!r} is not a number") from None
        raise


def read_columns(
    path: str | Path, numbers: Sequence[str], text: Sequence[str] = ()
) -> tuple[dict[str, Any], list[int]]:
    """The ``numbers`` and ``text`` columns of a CSV file (all required) and the row of each
    entry, with errors naming the file, the row and the column."""
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"no file at {path}")
    raw, rows = _columns_csv(path)
    missing = [c for c in (*numbers, *text) if c not in raw]
    if missing:
        raise _fail(path, f"missing columns {missing}")
    out: dict[str, Any] = {k: _numbers(path, k, raw[k], rows) for k in numbers}
    out.update({k: raw[k] for k in text})
    return out, rows


def read(path: str | Path) -> list[Track]:
    """The trajectories of a file of the documented format (``.csv`` or ``.npz``)."""
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"no trajectory file at {path}")
    if path.suffix == ".npz":
        raw: dict[str, Any] = _columns_npz(path)
        lengths = {k: len(v) for k, v in raw.items()}
        if len(set(lengths.values())) > 1:
            raise _fail(path, f"columns of different lengths: {lengths}")
        rows = list(range(next(iter(lengths.values()), 0)))
    elif path.suffix == ".csv":
        raw, rows = _columns_csv(path)
    else:
        raise ConfigError(f"{path}: unknown trajectory format {path.suffix!r}; allowed: .csv, .npz")
    unknown = sorted(set(raw) - set(COLUMNS))
    if unknown:
        raise _fail(path, f"unknown columns {unknown}; allowed: {', '.join(COLUMNS)}")
    missing = [c for c in REQUIRED if c not in raw]
    if missing:
        raise _fail(path, f"missing columns {missing}: a trajectory needs t, x and y")
    if not rows:
        raise _fail(path, "holds no rows: the set of trajectories is empty")
    if "follower_x" in raw and "follower_y" not in raw or "follower_y" in raw and "follower_x" not in raw:
        raise _fail(path, "a recorded follower needs both follower_x and follower_y")
    if any(c in raw for c in LANES) and not all(c in raw for c in LANES):
        raise _fail(path, f"lane geometry needs all of {', '.join(LANES)}")
    num = {k: _numbers(path, k, v, rows) for k, v in raw.items() if k != "id"}
    ids = [str(i) for i in raw["id"]] if "id" in raw else ["0"] * len(rows)
    order: dict[str, list[int]] = {}
    for k, i in enumerate(ids):
        order.setdefault(i, []).append(k)
    return [_track(path, i, np.asarray(ks), num, rows) for i, ks in order.items()]


def _constant(path: Path, name: str, values: np.ndarray, rows: Sequence[int], track: str) -> float:
    if not np.all(values == values[0]):
        k = int(np.flatnonzero(values != values[0])[0])
        raise _fail(path, f'trajectory "{track}", row {rows[k]}, column {name}: must be constant per trajectory')
    return float(values[0])


def _track(path: Path, tid: str, ks: np.ndarray, num: Mapping[str, np.ndarray], all_rows: Sequence[int]) -> Track:
    rows = [all_rows[k] for k in ks]
    col = {k: v[ks] for k, v in num.items()}
    track: Track = {"file": str(path), "id": tid, "rows": rows, **{k: col[k].tolist() for k in REQUIRED}}
    for k in ("heading", "speed"):
        if k in col:
            track[k] = col[k].tolist()
    if "length" in col:
        track["length"] = _constant(path, "length", col["length"], rows, tid)
    if "lanes" in col:
        count = _constant(path, "lanes", col["lanes"], rows, tid)
        if not float(count).is_integer():
            raise _fail(path, f'trajectory "{tid}", row {rows[0]}, column lanes: {count} is not a whole number')
        track["lanes"] = {
            "count": int(count),
            "width": _constant(path, "lane_width", col["lane_width"], rows, tid),
            "right_edge": _constant(path, "right_edge", col["right_edge"], rows, tid),
        }
    if "follower_x" in col:
        f: dict[str, Any] = {"x": col["follower_x"].tolist(), "y": col["follower_y"].tolist()}
        for k in ("heading", "speed"):
            if f"follower_{k}" in col:
                f[k] = col[f"follower_{k}"].tolist()
        if "follower_length" in col:
            f["length"] = _constant(path, "follower_length", col["follower_length"], rows, tid)
        track["follower"] = f
    return track


def _flat(tracks: Iterable[Track]) -> dict[str, list[Any]]:
    tracks = list(tracks)
    out: dict[str, list[Any]] = {c: [] for c in COLUMNS}
    used: set[str] = {"id", *REQUIRED}
    for tr in tracks:
        n = len(tr["t"])
        out["id"] += [tr["id"]] * n
        for k in ("t", "x", "y", "heading", "speed"):
            if k in tr:
                out[k] += list(tr[k])
                used.add(k)
        if "length" in tr:
            out["length"] += [tr["length"]] * n
            used.add("length")
        if "lanes" in tr:
            lanes = tr["lanes"]
            for c, k in zip(LANES, ("count", "width", "right_edge"), strict=True):
                out[c] += [lanes[k]] * n
            used |= set(LANES)
        if "follower" in tr:
            f = tr["follower"]
            for k in ("x", "y", "heading", "speed"):
                if k in f:
                    out[f"follower_{k}"] += list(f[k])
                    used.add(f"follower_{k}")
            if "length" in f:
                out["follower_length"] += [f["length"]] * n
                used.add("follower_length")
    total = sum(len(tr["t"]) for tr in tracks)
    ragged = [c for c in used if len(out[c]) != total]
    if ragged:
        raise ConfigError(f"columns {sorted(ragged)} are given for some trajectories only; give them for all or none")
    return {c: out[c] for c in COLUMNS if c in used}


def write(tracks: Iterable[Track], path: str | Path) -> Path:
    """Writes trajectories (dicts as :func:`read` returns them) in the documented format; the
    suffix (``.csv`` or ``.npz``) chooses the container."""
    path = Path(path)
    cols = _flat(tracks)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".npz":
        arrays = {k: np.asarray(v, dtype=np.str_ if k == "id" else np.float64) for k, v in cols.items()}
        np.savez_compressed(path, **arrays)  # type: ignore[arg-type]
    elif path.suffix == ".csv":
        with path.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(cols)
            for row in zip(*cols.values(), strict=True):
                w.writerow([_cell(v) for v in row])
    else:
        raise ConfigError(f"{path}: unknown trajectory format {path.suffix!r}; allowed: .csv, .npz")
    return path


def _cell(v: Any) -> str:
    if isinstance(v, str):
        return v
    if isinstance(v, float) and v.is_integer() and abs(v) < 1e15:
        return str(int(v))
    return repr(float(v)) if isinstance(v, float) and math.isfinite(v) else str(v)
