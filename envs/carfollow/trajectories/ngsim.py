"""NGSIM US-101 / I-80 vehicle trajectories (the column layout of the FHWA release) to
leader-follower pairs in the trajectory format.

Quirks handled here:

* Units are feet (positions, lengths, speeds): converted to metres; 10 Hz frames.
* ``Local_X`` is lateral (from the left edge, growing to the right), ``Local_Y`` longitudinal, of
  the vehicle's front centre: the centre is ``v_length / 2`` behind it; the format's ``y`` (to the
  left) is ``-Local_X``.
* ``Vehicle_ID`` values are reused by different vehicles over a recording: a track is split
  where its ``Frame_ID`` jumps, each piece a vehicle of its own (``ID#2``, ``ID#3``, ...), and a
  ``Preceding`` id refers to the piece present at that frame.
* ``Preceding`` 0 means no vehicle ahead.
* Positions come from video and are noisy (and the given speeds and accelerations are
  differentiated from them): no speed is exported, and a set of NGSIM pairs wants
  ``trajectory.smoothing`` (about 0.5 s) before the leader is differentiated again.
* Lane geometry is not exported (ramps and auxiliary lanes vary along the section): the road is a
  corridor around the leader's path.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from carfollow.trajectories.format import Track, read_columns
from carfollow.trajectories.pairs import Vehicle, extract_pairs
from carfollow.trajectories.report import ImportReport

__all__ = ["import_ngsim"]

FT = 0.3048
COLUMNS = ("Vehicle_ID", "Frame_ID", "Local_X", "Local_Y", "v_length", "Preceding")


def import_ngsim(path: str | Path, min_duration: float = 10.0) -> tuple[list[Track], ImportReport]:
    """The leader-follower pairs of one NGSIM trajectory file, and what was kept and dropped."""
    path = Path(path)
    cols, _ = read_columns(path, COLUMNS)
    report = ImportReport(f"NGSIM {path.name}")
    ids = cols["Vehicle_ID"].astype(np.int64)
    frames = cols["Frame_ID"].astype(np.int64)
    # Split each id on frame gaps: (id, frame) -> the key of the vehicle present.
    pieces: dict[str, np.ndarray] = {}
    present: dict[tuple[int, int], str] = {}
    for vid in np.unique(ids):
        k = np.flatnonzero(ids == vid)
        k = k[np.argsort(frames[k])]
        splits = np.flatnonzero(np.diff(frames[k]) != 1) + 1
        for n, part in enumerate(np.split(k, splits)):
            key = str(int(vid)) if n == 0 else f"{int(vid)}#{n + 1}"
            pieces[key] = part
            present.update({(int(vid), int(f)): key for f in frames[part]})
    if len(pieces) > len(np.unique(ids)):
        report.drop("reused vehicle ids split into separate vehicles (not dropped)", len(pieces) - len(np.unique(ids)))
    vehicles: dict[str, Vehicle] = {}
    for key, part in pieces.items():
        report.vehicles += 1
        length = float(cols["v_length"][part[0]]) * FT
        prec = cols["Preceding"][part].astype(np.int64)
        leader = [None if p == 0 else present.get((int(p), int(f))) for p, f in zip(prec, frames[part], strict=True)]
        vehicles[key] = Vehicle(
            key=key,
            frames=frames[part],
            x=cols["Local_Y"][part] * FT - 0.5 * length,
            y=-cols["Local_X"][part] * FT,
            length=length,
            leader=leader,
        )
    return extract_pairs(vehicles, 10.0, min_duration, report, None, prefix=f"ngsim/{path.stem}/"), report
