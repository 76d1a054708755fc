"""Traffic from highway-env: its IDM car-following and MOBIL lane changes (``IDMVehicle``, with
randomised behaviour) on a straight road built directly (``Road(RoadNetwork.
straight_road_network(lanes))``; the full env renders and is far slower), recorded at 10 Hz as
leader-follower pairs, highway-env's own follower recorded.

highway-env's frame has ``y`` to the right (lane ``i``'s centre at ``y = 4 i``, lane 0 the
leftmost); the format's ``y`` is to the left, so ``y`` and the heading change sign.

highway-env's lateral controller (``TAU_LATERAL`` 0.6 s, ``TAU_HEADING`` 0.2 s) turns a lane change
into about 40 m/s^2 of lateral acceleration, which no car reaches; the generator's vehicles use
2.0 s and 0.8 s, for lane changes of about 6 s as drivers make them. IDM and MOBIL are
highway-env's own.
"""

from __future__ import annotations

import numpy as np

from carfollow.errors import ConfigError
from carfollow.trajectories.format import Track
from carfollow.trajectories.pairs import Vehicle, extract_pairs
from carfollow.trajectories.report import ImportReport

__all__ = ["generate"]


def generate(
    seed: int = 0,
    duration: float = 600.0,
    lanes: int = 3,
    vehicles: int = 45,
    min_duration: float = 60.0,
    step: float = 0.1,
) -> tuple[list[Track], ImportReport]:
    """``duration`` seconds of ``vehicles`` IDM/MOBIL cars on ``lanes`` lanes, seeded with
    ``seed``; the pairs following for at least ``min_duration`` seconds."""
    try:
        from highway_env.road.road import Road, RoadNetwork
        from highway_env.vehicle.behavior import IDMVehicle
    except ImportError:
        raise ConfigError("the highway-env traffic source needs highway-env: pip install 'carfollow[bench]'") from None

    class Driver(IDMVehicle):  # type: ignore[misc]
        TAU_LATERAL, TAU_HEADING = 2.0, 0.8
        KP_LATERAL, KP_HEADING, TAU_PURSUIT = 1 / TAU_LATERAL, 1 / TAU_HEADING, 0.5 * TAU_HEADING

    rng = np.random.RandomState(seed)
    road = Road(network=RoadNetwork.straight_road_network(lanes, length=1e6), np_random=rng)
    for _ in range(vehicles):
        v = Driver.create_random(road, spacing=1.5)
        v.randomize_behavior()
        road.vehicles.append(v)
    n = int(round(duration / step))
    rec: dict[int, tuple[list[int], list[float], list[float], list[float], list[float], list[int | None]]] = {
        id(v): ([], [], [], [], [], []) for v in road.vehicles
    }
    for k in range(n + 1):
        by_lane: dict[int, list[tuple[float, int]]] = {}
        for v in road.vehicles:
            by_lane.setdefault(v.lane_index[2], []).append((float(v.position[0]), id(v)))
        ahead: dict[int, int] = {}
        for on_lane in by_lane.values():
            on_lane.sort()
            ahead.update({behind: front for (_, behind), (_, front) in zip(on_lane, on_lane[1:], strict=False)})
        for v in road.vehicles:
            f, x, y, h, s, lead = rec[id(v)]
            f.append(k)
            x.append(float(v.position[0]))
            y.append(-float(v.position[1]))
            h.append(-float(v.heading))
            s.append(float(v.speed))
            lead.append(ahead.get(id(v)))
        road.act()
        road.step(step)
    width = 4.0
    report = ImportReport(f"highway-env (seed {seed}, {duration:g} s, {vehicles} vehicles on {lanes} lanes)")
    keys = {id(v): str(i) for i, v in enumerate(road.vehicles)}
    tracks = {
        keys[vid]: Vehicle(
            key=keys[vid],
            frames=np.asarray(f),
            x=np.asarray(x),
            y=np.asarray(y),
            length=5.0,  # highway-env's Vehicle.LENGTH
            leader=[None if lead is None else keys[lead] for lead in leads],
            heading=np.unwrap(np.asarray(h)),
            speed=np.asarray(s),
        )
        for vid, (f, x, y, h, s, leads) in rec.items()
    }
    report.vehicles = len(tracks)
    geometry = {"count": lanes, "width": width, "right_edge": -(lanes - 1) * width - 0.5 * width}
    return extract_pairs(tracks, 1.0 / step, min_duration, report, geometry, prefix="highway-env/"), report
