"""Traffic from SUMO: a straight highway generated with ``netgenerate``, random traffic (a flow
of passenger cars with SUMO's Krauss car-following model and its driver imperfection, a spread of
desired speeds, and the LC2013 lane-change model with lane changes that take 3 s), run headless
in-process through ``libsumo``, written as floating-car data and imported as leader-follower pairs
(:func:`carfollow.trajectories.sumo.import_sumo_fcd`), SUMO's own follower recorded.

Drivers decide every 0.5 s (``--default.action-step-length``, a reaction time) and move with
the ballistic update, so their accelerations are held between decisions rather than redrawn at
every 0.1 s step, which would make the recorded followers' jerk no human's. FCD is written with 6
decimals: SUMO's default 2 (1 cm) alone puts about 1 m/s^2 of noise into accelerations
differentiated at 10 Hz."""

from __future__ import annotations

import os
import subprocess
import tempfile
from pathlib import Path
from typing import Any

from carfollow.errors import ConfigError
from carfollow.trajectories.format import Track
from carfollow.trajectories.report import ImportReport
from carfollow.trajectories.sumo import import_sumo_fcd

__all__ = ["generate"]

LENGTH = 4.6  # the vehicles' length: this project's car

ROUTES = """<routes>
    <vType id="car" vClass="passenger" length="{length}" minGap="2.5" accel="2.0" decel="4.5" sigma="0.5"
           tau="1.2" speedFactor="normc(1.0,0.12,0.6,1.4)" carFollowModel="Krauss" laneChangeModel="LC2013"/>
    <route id="r" edges="A0B0"/>
    <flow id="f" type="car" route="r" begin="0" end="{end}" vehsPerHour="{flow}"
          departLane="random" departSpeed="random" departPos="base"/>
</routes>
"""


def _sumo() -> tuple[Any, str]:
    try:
        import libsumo
        import sumo
    except ImportError:
        raise ConfigError("the SUMO traffic source needs SUMO: pip install 'carfollow[sumo]'") from None
    return libsumo, os.path.join(sumo.SUMO_HOME, "bin")


def generate(
    seed: int = 0,
    duration: float = 900.0,
    lanes: int = 3,
    length: float = 6000.0,
    flow: float = 4200.0,
    min_duration: float = 60.0,
    step: float = 0.1,
) -> tuple[list[Track], ImportReport]:
    """``duration`` seconds of traffic (``flow`` vehicles per hour over ``lanes`` lanes of a
    ``length`` metre highway at 120 km/h), SUMO seeded with ``seed``; the pairs following for
    at least ``min_duration`` seconds."""
    libsumo, bin_dir = _sumo()
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        net, routes, fcd = work / "highway.net.xml", work / "traffic.rou.xml", work / "fcd.xml"
        subprocess.run(
            [os.path.join(bin_dir, "netgenerate"), "--grid", "--grid.x-number", "2", "--grid.y-number", "1",
             "--grid.x-length", str(length), "-L", str(lanes), "--default.speed", "33.33", "--no-turnarounds",
             "--seed", str(seed), "-o", str(net)],
            check=True, capture_output=True,
        )  # fmt: skip
        routes.write_text(ROUTES.format(length=LENGTH, end=duration, flow=flow))
        libsumo.start(
            ["sumo", "-n", str(net), "-r", str(routes), "--step-length", str(step), "--seed", str(seed),
             "--lanechange.duration", "3", "--step-method.ballistic", "true", "--default.action-step-length", "0.5",
             "--fcd-output", str(fcd), "--precision", "6", "--end", str(duration),
             "--no-step-log", "true", "--no-warnings", "true", "--collision.action", "warn"],
        )  # fmt: skip
        try:
            shapes = [libsumo.lane.getShape(f"A0B0_{i}") for i in range(lanes)]
            width = float(libsumo.lane.getWidth("A0B0_0"))
            while libsumo.simulation.getTime() < duration:
                libsumo.simulationStep()
        finally:
            libsumo.close()
        centres = sorted(s[0][1] for s in shapes)
        geometry = {"count": lanes, "width": width, "right_edge": centres[0] - 0.5 * width}
        tracks, report = import_sumo_fcd(fcd, min_duration, {"car": LENGTH}, geometry)
    report.source = f"SUMO (seed {seed}, {duration:g} s, {flow:g} veh/h on {lanes} lanes)"
    return tracks, report
