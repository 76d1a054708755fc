"""SUMO's floating-car-data output (``sumo --fcd-output FILE``) to leader-follower pairs in the
trajectory format.

Quirks handled here:

* ``x, y`` are the vehicle's front bumper; the centre is half a length behind it along the
  heading (``length``: SUMO's default passenger car is 5 m, unless given per vehicle type).
* ``angle`` is in degrees clockwise from north (travel along ``+x`` is 90): the heading is
  ``radians(90 - angle)``.
* FCD holds no leader: at each time step, a vehicle's leader is the next vehicle ahead on the
  same lane (by ``pos`` along the lane); a vehicle on a lane of its own has none.
* SUMO writes 2 decimals by default: positions rounded to 1 cm put about 1 m/s^2 of noise into
  accelerations differentiated at 10 Hz. Run SUMO with ``--precision 6``, or smooth
  (``trajectory.smoothing``).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections import defaultdict
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from carfollow.errors import ConfigError
from carfollow.trajectories.format import Track
from carfollow.trajectories.pairs import Vehicle, extract_pairs
from carfollow.trajectories.report import ImportReport

__all__ = ["import_sumo_fcd"]

DEFAULT_LENGTH = 5.0


def import_sumo_fcd(
    path: str | Path,
    min_duration: float = 10.0,
    lengths: Mapping[str, float] | None = None,
    lanes: dict[str, float] | None = None,
) -> tuple[list[Track], ImportReport]:
    """The leader-follower pairs of a SUMO FCD file, and what was kept and dropped. ``lengths``
    maps vehicle types to lengths [m] (default 5 m); ``lanes`` is the road's lane geometry, if
    known (``count``, ``width``, ``right_edge`` in the FCD's frame)."""
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"no FCD file at {path}")
    samples: dict[str, list[tuple[int, float, float, float, float, str]]] = defaultdict(list)
    step_of: dict[float, int] = {}
    by_lane: dict[int, dict[str, list[tuple[float, str]]]] = defaultdict(lambda: defaultdict(list))
    try:
        for _, el in ET.iterparse(path, events=("end",)):
            if el.tag != "timestep":
                continue
            time = float(el.get("time", "nan"))
            k = step_of.setdefault(time, len(step_of))
            for v in el.iter("vehicle"):
                try:
                    vid, lane, vtype = v.get("id"), v.get("lane", ""), v.get("type", "")
                    x, y = float(v.get("x", "")), float(v.get("y", ""))
                    angle, speed, pos = float(v.get("angle", "")), float(v.get("speed", "")), float(v.get("pos", "nan"))
                except (TypeError, ValueError):
                    raise ConfigError(
                        f"{path}: timestep {time}: vehicle {v.get('id')!r} lacks x, y, angle or speed"
                    ) from None
                if vid is None:
                    raise ConfigError(f"{path}: timestep {time}: a vehicle without an id")
                samples[vid].append((k, x, y, angle, speed, vtype))
                by_lane[k][lane].append((pos, vid))
            el.clear()
    except ET.ParseError as e:
        raise ConfigError(f"{path}: not FCD XML ({e})") from None
    times = sorted(step_of)
    if len(times) < 2:
        raise ConfigError(f"{path}: fewer than two time steps")
    dt = times[1] - times[0]
    if any(abs((b - a) - dt) > 1e-6 for a, b in zip(times, times[1:], strict=False)):
        raise ConfigError(f"{path}: time steps are not evenly spaced (the first is {dt} s)")
    leader_at: dict[tuple[int, str], str] = {}
    for k, lanes_k in by_lane.items():
        for on_lane in lanes_k.values():
            on_lane.sort()
            for (_, behind), (_, ahead) in zip(on_lane, on_lane[1:], strict=False):
                leader_at[(k, behind)] = ahead
    report = ImportReport(f"SUMO FCD {path.name}")
    vehicles: dict[str, Vehicle] = {}
    for vid, rows in samples.items():
        report.vehicles += 1
        a = np.array([r[:5] for r in rows], dtype=np.float64)
        frames = a[:, 0].astype(np.int64)
        heading = np.radians(90.0 - a[:, 3])
        length = (lengths or {}).get(rows[0][5], DEFAULT_LENGTH)
        vehicles[vid] = Vehicle(
            key=vid,
            frames=frames,
            x=a[:, 1] - 0.5 * length * np.cos(heading),
            y=a[:, 2] - 0.5 * length * np.sin(heading),
            length=length,
            leader=[leader_at.get((int(f), vid)) for f in frames],
            heading=np.unwrap(heading),
            speed=a[:, 4],
        )
    rate = 1.0 / dt if dt > 0 else math.inf
    return extract_pairs(vehicles, rate, min_duration, report, lanes, prefix=f"sumo/{path.stem}/"), report
