"""highD (Krajewski et al., ITSC 2018): ``XX_tracks.csv`` with ``XX_tracksMeta.csv`` and
``XX_recordingMeta.csv`` beside it, to leader-follower pairs in the trajectory format.

Quirks handled here:

* ``x, y`` are the bounding box's upper-left corner in the image frame (``y`` down); ``width``
  is the vehicle's length and ``height`` its width: the centre is ``(x + width/2, y + height/2)``.
* ``drivingDirection`` (tracksMeta) 1 drives towards ``-x`` (the upper half of the image), 2
  towards ``+x``. Both are turned into the format's frame, driving towards ``+x`` with ``y`` to
  the left: direction 2 flips ``y``, direction 1 turns the image by 180 degrees.
* Lane markings (recordingMeta ``upperLaneMarkings`` for direction 1, ``lowerLaneMarkings``
  for 2, ``;``-separated image ``y``) give the lanes.
* ``precedingId`` 0 means no vehicle ahead; a pair is a run of frames with the same preceding
  vehicle (in highD always in the same lane), kept when it lasts ``min_duration`` seconds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from carfollow.errors import ConfigError
from carfollow.trajectories.format import Track, read_columns
from carfollow.trajectories.pairs import Vehicle, extract_pairs
from carfollow.trajectories.report import ImportReport

__all__ = ["import_highd"]

TRACKS = ("frame", "id", "x", "y", "width", "height", "xVelocity", "yVelocity", "precedingId", "laneId")


def _meta_path(tracks: Path, kind: str) -> Path:
    name = tracks.name.replace("_tracks.csv", f"_{kind}.csv")
    path = tracks.with_name(name)
    if not tracks.name.endswith("_tracks.csv") or not path.exists():
        raise ConfigError(f"{tracks}: highD needs XX_tracks.csv with {name} beside it")
    return path


def _markings(path: Path, text: str) -> list[float]:
    try:
        return sorted(float(v) for v in text.split(";") if v.strip())
    except ValueError:
        raise ConfigError(f"{path}: lane markings {text!r} are not ';'-separated numbers") from None


def import_highd(tracks_csv: str | Path, min_duration: float = 10.0) -> tuple[list[Track], ImportReport]:
    """The leader-follower pairs of one highD recording, and what was kept and dropped."""
    path = Path(tracks_csv)
    meta_path, rec_path = _meta_path(path, "tracksMeta"), _meta_path(path, "recordingMeta")
    rec, _ = read_columns(rec_path, ["frameRate"], ["upperLaneMarkings", "lowerLaneMarkings"])
    rate = float(rec["frameRate"][0])
    meta, _ = read_columns(meta_path, ["id", "width", "drivingDirection"])
    direction = {int(i): int(d) for i, d in zip(meta["id"], meta["drivingDirection"], strict=True)}
    length = {int(i): float(w) for i, w in zip(meta["id"], meta["width"], strict=True)}
    cols, rows = read_columns(path, TRACKS)
    report = ImportReport(f"highD {path.name}")
    lanes = {}
    for d, key in ((1, "upperLaneMarkings"), (2, "lowerLaneMarkings")):
        m = _markings(rec_path, rec[key][0])
        ys = [v if d == 1 else -v for v in m]  # direction 1: y' = y; direction 2: y' = -y
        if len(m) >= 2:
            lanes[d] = {"count": len(m) - 1, "width": (max(ys) - min(ys)) / (len(m) - 1), "right_edge": min(ys)}
    ids = cols["id"].astype(np.int64)
    per_direction: dict[int, dict[str, Vehicle]] = {1: {}, 2: {}}
    for vid in np.unique(ids):
        k = np.flatnonzero(ids == vid)
        if int(vid) not in direction:
            raise ConfigError(f"{path}: row {rows[k[0]]}, column id: vehicle {vid} is not in {meta_path.name}")
        d = direction[int(vid)]
        if d not in (1, 2):
            raise ConfigError(f"{meta_path}: vehicle {vid} has drivingDirection {d}; allowed: 1, 2")
        report.vehicles += 1
        order = k[np.argsort(cols["frame"][k])]
        cx = cols["x"][order] + 0.5 * cols["width"][order]
        cy = cols["y"][order] + 0.5 * cols["height"][order]
        vx, vy = cols["xVelocity"][order], cols["yVelocity"][order]
        sign = -1.0 if d == 1 else 1.0  # direction 1: turn by 180 degrees (x' = -x, y' = y)
        x, y, ux, uy = sign * cx, -sign * cy, sign * vx, -sign * vy
        preceding = cols["precedingId"][order].astype(np.int64)
        per_direction[d][str(int(vid))] = Vehicle(
            key=str(int(vid)),
            frames=cols["frame"][order].astype(np.int64),
            x=x,
            y=y,
            length=length[int(vid)],
            leader=[None if p == 0 else str(int(p)) for p in preceding],
            heading=np.arctan2(uy, ux),
            speed=np.hypot(ux, uy),
        )
    out: list[Track] = []
    stem = path.name.removesuffix("_tracks.csv")
    for d, vehicles in per_direction.items():
        out += extract_pairs(vehicles, rate, min_duration, report, lanes.get(d), prefix=f"highd{stem}/dir{d}/")
    return out, report
