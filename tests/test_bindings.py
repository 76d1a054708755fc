"""The extension module: configuration, validation and the error tree."""

from __future__ import annotations

import math

import numpy as np
import pytest

import carfollow
from carfollow import _core
from carfollow.env import CarFollowEnv


def test_default_config_round_trips_and_names_every_section() -> None:
    cfg = carfollow.default_config()
    assert set(cfg) == {
        "scenario", "random", "trajectory", "excitation", "protocol", "target", "timing", "vehicle", "road",
        "sensors", "actuators", "observer", "spacing", "controller", "reward", "termination", "randomize",
        "platoon", "v2v", "observation", "action", "residual", "safety",
    }  # fmt: skip
    assert carfollow.validate_config(cfg) == cfg
    assert cfg["vehicle"]["mass"] == 1500.0 and cfg["timing"] == {"physics_hz": 1000.0, "control_hz": 100.0}
    assert cfg["observer"]["dxr"]["initial_error"] == 10.0 and cfg["spacing"]["time_headway"] == 2.0


@pytest.mark.parametrize(
    ("config", "message"),
    [
        ({"vehicle": {"mass": -5}}, "vehicle.mass = -5 is out of range; allowed: [50, 100000]"),
        ({"vehicle": {"mass": math.nan}}, "vehicle.mass = NaN is out of range"),
        ({"vehicle": {"mass": math.inf}}, "vehicle.mass = inf is out of range"),
        ({"timing": {"physics_hz": 1000, "control_hz": 300}}, "timing.physics_hz: must be a whole multiple"),
        ({"timing": {"control_hz": 0}}, "timing.control_hz = 0 is out of range"),
        ({"vehicle": {"mas": 1}}, "unknown field `mas`, expected one of"),
        ({"vehcle": {}}, "unknown field `vehcle`"),
        ({"scenario": "highway"}, "invalid configuration at scenario: unknown variant `highway`, expected one of"),
        ({"observation": "pixels"}, "unknown variant `pixels`"),
        ({"vehicle": {"mass": "heavy"}}, "vehicle.mass"),
        ({"sensors": {"lidar": {"rate_hz": 5000}}}, "sensors.lidar.rate_hz = 5000 is out of range; allowed: [0, 1000]"),
        ({"random": {"initial_gap": [50, 10]}}, "random.initial_gap: lower bound 50 exceeds upper bound 10"),
        ({"controller": {"long_gain_max": 0.1}}, "controller.long_gain_max: must exceed long_gain_min"),
        ({"road": {"lanes": 1}}, "the lane change needs at least 2 lanes"),
        # Robustness options: every value out of its range, named with its allowed range.
        (
            {"vehicle": {"tire_model": "pacejka"}, "road": {"friction": 0}},
            "road.friction = 0 is out of range; allowed: (0, 1.5]",
        ),
        ({"vehicle": {"tire_model": "fiala"}, "road": {"friction": 1.6}}, "road.friction = 1.6 is out of range"),
        ({"road": {"surface": "mud"}}, "unknown variant `mud`, expected one of `dry`, `wet`, `snow`, `ice`"),
        ({"vehicle": {"tire_model": "brush"}}, "unknown variant `brush`, expected one of `linear`, `fiala`, `pacejka`"),
        ({"road": {"surface": "ice"}}, 'road.surface: has no effect with vehicle.tire_model = "linear"'),
        ({"vehicle": {"cg_height": 0.5}}, "vehicle.cg_height: has no effect with vehicle.tire_model"),
        ({"actuators": {"torque_lag": -0.2}}, "actuators.torque_lag = -0.2 is out of range; allowed: [0, 5]"),
        ({"actuators": {"dead_time": 1.5}}, "actuators.dead_time = 1.5 is out of range; allowed: [0, 1]"),
        ({"actuators": {"steering_rate_max": 0}}, "actuators.steering_rate_max = 0 is out of range"),
        ({"sensors": {"camera": {"delay": -0.01}}}, "sensors.camera.delay = -0.01 is out of range; allowed: [0, 1]"),
        ({"sensors": {"lidar": {"delay": 1.2}}}, "sensors.lidar.delay = 1.2 is out of range; allowed: [0, 1]"),
        ({"sensors": {"lidar": {"dropout": 1.0}}}, "sensors.lidar.dropout = 1 is out of range; allowed: [0, 1)"),
        ({"randomize": {"mass": [2000, 1000]}}, "randomize.mass: low 2000 exceeds high 1000"),
        ({"randomize": {"mass": [10, 1000]}}, "randomize.mass[0] = 10 is out of range; allowed: [50, 100000]"),
        (
            {"vehicle": {"tire_model": "fiala"}, "randomize": {"friction": [0.2, 2.0]}},
            "randomize.friction[1] = 2 is out of range; allowed: (0, 1.5]",
        ),
        ({"randomize": {"surfaces": ["wet"]}}, "randomize.surfaces: has no effect with vehicle.tire_model"),
        ({"randomize": {"surfaces": ["slush"]}}, "unknown variant `slush`"),
        ({"randomize": {"sensor_delay": [0, 1.5]}}, "randomize.sensor_delay[1] = 1.5 is out of range; allowed: [0, 1]"),
        ({"randomize": {"torque_lag": [-1, 0.2]}}, "randomize.torque_lag[0] = -1 is out of range"),
        (
            {"randomize": {"cornering_front": [40000, 900000]}, "timing": {"physics_hz": 200, "control_hz": 20}},
            "timing.physics_hz: 200 Hz is too slow for the stiffest tires that randomize draws",
        ),
        ({"controller": {"model": {"mass": -1}}}, "controller.model.mass = -1 is out of range"),
        ({"controller": {"model": {"weight": 1}}}, "unknown field `weight`"),
    ],
)
def test_bad_configurations_raise_config_errors_naming_the_field(config: dict, message: str) -> None:
    with pytest.raises(carfollow.ConfigError) as err:
        _core.CoreEnv(config)
    assert message in str(err.value)
    assert isinstance(err.value, ValueError) and isinstance(err.value, carfollow.CarfollowError)


def test_the_env_takes_every_configuration_section_by_name() -> None:
    import inspect

    from carfollow.env import SECTIONS

    params = inspect.signature(CarFollowEnv.__init__).parameters
    assert set(SECTIONS) | {"scenario", "observation"} == set(carfollow.default_config())
    assert set(SECTIONS) <= set(params), set(SECTIONS) - set(params)


def test_error_tree() -> None:
    assert issubclass(carfollow.ActionError, ValueError)
    assert issubclass(carfollow.ShapeError, ValueError)
    assert issubclass(carfollow.StateError, RuntimeError)
    for cls in (carfollow.ConfigError, carfollow.ActionError, carfollow.ShapeError, carfollow.StateError):
        assert issubclass(cls, carfollow.CarfollowError)


def test_core_step_after_the_end_is_a_state_error() -> None:
    core = _core.CoreEnv({"scenario": "lane_change"})
    core.reset(0)
    while True:
        *_, terminated, truncated, _ = core.step(1.0, 0.0)  # floor it into the leader
        if terminated or truncated:
            break
    with pytest.raises(carfollow.StateError, match="reset"):
        core.step(0.0, 0.0)


def test_the_docstring_observation_table_matches_the_core() -> None:
    doc = CarFollowEnv.__doc__ or ""
    table = doc[doc.index("## Observation Space") : doc.index("## Rewards")].splitlines()
    for i, (name, unit, scale, _) in enumerate(_core.features("estimated")):
        row = next(line for line in table if line.strip().startswith(f"| {i} "))
        cells = [c.strip() for c in row.strip().strip("|").split("|")]
        assert cells[1] == name and cells[2] == unit and float(cells[3]) == scale, row
    assert len(_core.features("measured")) == 10 and len(_core.features("full")) == 16


def test_paper_check_rejects_bad_shapes_and_names() -> None:
    with pytest.raises(carfollow.ShapeError):
        _core.paper_check("lane_change", np.zeros((3, 5)))
    with pytest.raises(carfollow.ConfigError, match="unknown scenario"):
        _core.paper_check("motorway", np.zeros((3, len(carfollow.INFO_FIELDS))))
