"""The conditions of the benchmark suite: the paper's nominal world and the ways the world
departs from it (noisy and delayed sensors, lagging actuators, a heavier or mismatched car, wet,
snow and ice, everything at once), each a set of configuration sections over the defaults; and
the domain randomisation over ranges that span them, for training. What the benchmark plays
(:mod:`carfollow.benchmark`) and what training randomises (:mod:`carfollow.training`) share one
definition here."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from carfollow.env import merge_sections

__all__ = [
    "ALL_CONDITIONS",
    "CONDITIONS",
    "DOMAIN_RANDOMIZATION",
    "HELD_OUT",
    "SHIFTED",
    "UNSEEN",
    "VALIDATION",
    "Condition",
]


@dataclass(frozen=True)
class Condition:
    """A named departure from the nominal world."""

    description: str
    sections: Mapping[str, Any]


#: Automotive sensors at their usual rates with noise (1 sigma): radar-like gap and leader speed
#: at 20 Hz, camera and stereo vision at 30 Hz, odometry and IMU at 100 Hz.
NOISY_SENSORS = {
    "leader_speed": {"noise_std": 0.1, "rate_hz": 20},
    "follower_speed": {"noise_std": 0.02, "rate_hz": 100},
    "heading": {"noise_std": 0.002, "rate_hz": 100},
    "yaw_rate": {"noise_std": 0.002, "rate_hz": 100},
    "lateral_speed": {"noise_std": 0.02, "rate_hz": 100},
    "lidar": {"noise_std": 0.1, "rate_hz": 20},
    "camera": {"noise_std": 0.05, "rate_hz": 30},
    "stereo": {"noise_std": 0.005, "rate_hz": 30},
}
#: Perception latency: radar-like 80 ms, camera pipelines 100 ms.
SENSOR_DELAYS = {
    "leader_speed": {"delay": 0.08},
    "lidar": {"delay": 0.08},
    "camera": {"delay": 0.1},
    "stereo": {"delay": 0.1},
}
#: A production ACC's powertrain and an electric power steering.
ACTUATOR_LAGS = {"torque_lag": 0.3, "steering_lag": 0.1, "steering_rate_max": 0.5, "dead_time": 0.05}
NOMINAL_MODEL = {"mass": 1500.0, "yaw_inertia": 2500.0, "effective_inertia": 500.0}
HEAVY = {"mass": 2000.0, "yaw_inertia": 3300.0, "effective_inertia": 2000.0 / 1500.0 * 500.0}
MISMATCHED_MODEL = {
    "mass": 1300.0,
    "effective_inertia": 1300.0 / 1500.0 * 500.0,
    "cornering_front": 52_000.0,
    "cornering_rear": 52_000.0,
}


def _surface(name: str) -> dict[str, Any]:
    return {"vehicle": {"tire_model": "pacejka"}, "road": {"surface": name}}


def _combined(*parts: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for p in parts:
        out = merge_sections(out, dict(p))
    return out


_base: dict[str, Condition] = {
    "nominal": Condition("the paper's world: linear tires, ideal sensors and actuators", {}),
    "noisy_sensors": Condition(
        "sensor noise at automotive rates (gap 0.1 m and leader speed 0.1 m/s at 20 Hz, camera 5 cm and "
        "stereo 5 mrad at 30 Hz, odometry and IMU at 100 Hz)",
        {"sensors": NOISY_SENSORS},
    ),
    "sensor_delay": Condition(
        "perception latency: gap and leader speed 80 ms, camera and stereo 100 ms", {"sensors": SENSOR_DELAYS}
    ),
    "actuator_lag": Condition(
        "torque lag 0.3 s, steering lag 0.1 s, steering rate <= 0.5 rad/s, 50 ms dead time",
        {"actuators": ACTUATOR_LAGS},
    ),
    "heavy_vehicle": Condition(
        "a 2000 kg car (Iz 3300 kg m^2, inertia scaled) with the same brakes and engine; the controllers "
        "believe the nominal 1500 kg",
        {"vehicle": HEAVY, "controller": {"model": NOMINAL_MODEL}},
    ),
    "model_mismatch": Condition(
        "the controllers believe a car 200 kg lighter with tires 30% stiffer than the plant",
        {"controller": {"model": MISMATCHED_MODEL}},
    ),
    "wet": Condition("Magic Formula tires on a wet road (peak mu 0.82)", _surface("wet")),
    "snow": Condition("Magic Formula tires on packed snow (peak mu 0.3)", _surface("snow")),
    "ice": Condition("Magic Formula tires on ice (peak mu 0.1)", _surface("ice")),
}

#: The suite: name -> condition, in leaderboard order.
CONDITIONS: dict[str, Condition] = {
    **_base,
    "all_combined": Condition(
        "noisy and delayed sensors, lagging actuators, the heavy car, the mismatched model and a wet road",
        _combined(
            *(_base[k].sections for k in ("noisy_sensors", "sensor_delay", "actuator_lag")),
            {"vehicle": HEAVY, "controller": {"model": MISMATCHED_MODEL}},
            _surface("wet"),
        ),  # fmt: skip
    ),
}

#: Domain randomisation over ranges that span the suite's conditions, for training
#: (``baselines/train.py --domain-randomization``): friction tires on any of the four surfaces,
#: the noisy sensors' rates with their noise scaled by 0 to 1.5 (and in a quarter of the
#: episodes the paper's ideal sensors), perception delays up to 120 ms, torque and steering
#: lags, dead time and steering rate limits, and the car's mass, yaw inertia and tires.
DOMAIN_RANDOMIZATION: dict[str, Any] = {
    "vehicle": {"tire_model": "pacejka"},
    "sensors": NOISY_SENSORS,
    "randomize": {
        "mass": [1300.0, 2100.0],
        "yaw_inertia": [2200.0, 3500.0],
        "cornering_front": [32_000.0, 52_000.0],
        "cornering_rear": [32_000.0, 52_000.0],
        "surfaces": ["dry", "wet", "snow", "ice"],
        "sensor_noise_scale": [0.0, 1.5],
        "sensor_delay": [0.0, 0.12],
        "torque_lag": [0.0, 0.4],
        "steering_lag": [0.0, 0.15],
        "dead_time": [0.0, 0.08],
        "steering_rate_max": [0.4, 3.0],
        "ideal_sensors": 0.25,
    },
}


def _noisy(noise: float = 1, rate: float = 1, **fields: float) -> dict[str, Any]:
    """The noisy sensors with their noise scaled by ``noise`` and their rates by ``rate``, and
    ``fields`` set on every channel (the integer defaults keep the rates' integers as written)."""
    return {
        ch: {**v, "noise_std": v["noise_std"] * noise, "rate_hz": v["rate_hz"] * rate, **fields}
        for ch, v in NOISY_SENSORS.items()
    }


def _delays(d: float) -> dict[str, Any]:
    return {ch: {"delay": d} for ch in ("leader_speed", "lidar", "camera", "stereo")}


def _believed_nominal(mass: float, yaw_inertia: float) -> dict[str, Any]:
    """A car of ``mass`` (inertia scaled with it) that the controllers believe is the nominal one."""
    vehicle = {"mass": mass, "yaw_inertia": yaw_inertia, "effective_inertia": mass / 1500.0 * 500.0}
    return {"vehicle": vehicle, "controller": {"model": NOMINAL_MODEL}}


def _friction(mu: float) -> dict[str, Any]:
    return {"vehicle": {"tire_model": "pacejka"}, "road": {"friction": mu}}


#: Held-out conditions for claims about robustness: each outside the suite and outside
#: ``DOMAIN_RANDOMIZATION``'s ranges (a slower powertrain, heavier and lighter cars, twice the
#: noise, longer latency, another tire model, a slower steering, a friction between snow and ice
#: on another road), so a policy tuned to the ten names or to the training ranges shows it here.
#: ``carfollow benchmark --conditions unseen`` plays them.
UNSEEN: dict[str, Condition] = {
    "lag_0.5s": Condition(
        "torque lag 0.5 s, steering lag 0.2 s, 100 ms dead time (randomisation: up to 0.4, 0.15, 0.08)",
        {"actuators": {"torque_lag": 0.5, "steering_lag": 0.2, "dead_time": 0.1}},
    ),
    "heavy_2400kg": Condition(
        "a 2400 kg car (Iz 3900 kg m^2) the controllers believe is the nominal 1500 kg (randomisation: up to 2100)",
        _believed_nominal(2400.0, 3900.0),
    ),
    "light_1100kg": Condition(
        "an 1100 kg car (Iz 1800 kg m^2) believed nominal (randomisation: from 1300)",
        _believed_nominal(1100.0, 1800.0),
    ),
    "noise_x2": Condition(
        "the noisy sensors' noise doubled (randomisation: up to 1.5x)", {"sensors": _noisy(noise=2.0)}
    ),
    "delay_150ms": Condition(
        "150 ms perception latency on every ranging and vision channel (randomisation: up to 120 ms)",
        {"sensors": _delays(0.15)},
    ),
    "fiala_wet": Condition(
        "Fiala brush tires on a wet road (randomisation: Magic Formula tires only)",
        {"vehicle": {"tire_model": "fiala"}, "road": {"surface": "wet"}},
    ),
    "mu_0.2": Condition(
        "Magic Formula tires at a peak friction of 0.2, between snow and ice (randomisation: the four surfaces)",
        _friction(0.2),
    ),
    "slow_steering": Condition(
        "steering rate limited to 0.25 rad/s with a 0.15 s steering lag (randomisation: from 0.4 rad/s)",
        {"actuators": {"steering_rate_max": 0.25, "steering_lag": 0.15}},
    ),
}


def _random(**fields: Any) -> dict[str, Any]:
    """The random scenario generator's bounds (``random.*``) changed: other episodes."""
    return {"random": fields}


#: The referee of ``off_road`` on the exact position across the road, not the first-order one.
EXACT_ROAD: dict[str, Any] = {"termination": {"exact_road": True}}


# The shifted worlds, before their referee (SHIFTED, below).
_shifted: dict[str, Condition] = {
    "highway_36ms": Condition(
        "the leader starting at 25-36 m/s and cruising at 25-38 m/s (training: 8-28 and 5-30)",
        _random(initial_speed=[25.0, 36.0], speed=[25.0, 38.0]),
    ),
    "hard_brakes": Condition(
        "the leader braking to standstill at 6-7.5 m/s² in 40 % of its speed events (training: 3-5 m/s², 15 %)",
        _random(hard_brake=[6.0, 7.5], speed_event_weights=[0.3, 0.3, 0.4]),
    ),
    "tight_curves": Condition(
        "curves turning up to 1 rad at up to 3.5 m/s² lateral acceleration, 60 % of the path events "
        "(training: 0.5 rad, 2 m/s², 30 %)",
        _random(curve_heading_max=1.0, lateral_accel_max=3.5, path_event_weights=[0.1, 0.3, 0.6]),
    ),
    "dropout_20pct": Condition(
        "the noisy sensors losing 20 % of their readings, the last one held (training: none lost)",
        {"sensors": _noisy(dropout=0.2)},
    ),
    "slow_sensors": Condition(
        "the noisy sensors at half their rates: gap and leader speed 10 Hz, camera and stereo 15 Hz, "
        "odometry and IMU 50 Hz (training: the full rates)",
        {"sensors": _noisy(rate=0.5)},
    ),
    "worn_tires": Condition(
        "cornering stiffness 22 kN/rad front and rear, the controllers believing the nominal 40 "
        "(randomisation: from 32)",
        {
            "vehicle": {"cornering_front": 22_000.0, "cornering_rear": 22_000.0},
            "controller": {"model": {"cornering_front": 40_000.0, "cornering_rear": 40_000.0}},
        },
    ),
}

#: Held-out conditions of another kind: other episodes (the random generator's bounds,
#: ``random.*``, outside the ones every training script draws from: faster roads, harder
#: braking, tighter curves), sensors failing in ways the training never shows (lost readings,
#: slower rates), and tires worn where neither the randomisation nor the controllers' belief
#: goes; each on the paper's car otherwise. ``carfollow benchmark --conditions shifted``
#: plays them. The generator's bounds change the ``Random-v0`` episodes only: the two maneuvers
#: played beside them stay the paper's. They referee ``off_road`` on the car's exact position
#: across the road (``termination.exact_road``), where the suite keeps the pair's first-order
#: position so that its version's numbers stand: on tight curves at long gaps the first-order
#: position is metres off, and it ended episodes of every policy whose car stayed on the road.
SHIFTED: dict[str, Condition] = {
    name: Condition(c.description, merge_sections(dict(c.sections), EXACT_ROAD)) for name, c in _shifted.items()
}

#: The held-out groups by their ``--conditions`` name.
HELD_OUT: dict[str, dict[str, Condition]] = {"unseen": UNSEEN, "shifted": SHIFTED}

#: Every named condition: the suite's, then the held-out ones.
ALL_CONDITIONS: dict[str, Condition] = {**CONDITIONS, **UNSEEN, **SHIFTED}


#: Validation conditions, for choosing among a run's checkpoints (``baselines/select_checkpoint.py``),
#: never for reporting: the nominal world and one-factor departures like the suite's, at
#: magnitudes that neither the suite nor the held-out conditions use (all inside
#: ``DOMAIN_RANDOMIZATION``'s ranges), and a milder everything-at-once. Played on their own
#: episodes (``carfollow.evaluation.VALIDATION_SEED0``), so a selection sees neither the suite's
#: conditions nor its episodes.
VALIDATION: dict[str, Condition] = {
    "nominal": _base["nominal"],
    "noise_0.5x": Condition("the noisy sensors at half their noise", {"sensors": _noisy(noise=0.5)}),
    "noise_1.25x": Condition("the noisy sensors at 1.25 times their noise", {"sensors": _noisy(noise=1.25)}),
    "delay_50ms": Condition("50 ms perception latency on every ranging and vision channel", {"sensors": _delays(0.05)}),
    "lag_0.2s": Condition(
        "torque lag 0.2 s, steering lag 0.05 s, 30 ms dead time",
        {"actuators": {"torque_lag": 0.2, "steering_lag": 0.05, "dead_time": 0.03}},
    ),
    "mass_1800kg": Condition(
        "an 1800 kg car (Iz 3000 kg m^2) the controllers believe is the nominal 1500 kg",
        _believed_nominal(1800.0, 3000.0),
    ),
    "stiffer_model": Condition(
        "the controllers believe tires 15% stiffer than the plant's",
        {"controller": {"model": {"cornering_front": 46_000.0, "cornering_rear": 46_000.0}}},
    ),
    "mu_0.6": Condition("Magic Formula tires at a peak friction of 0.6", _friction(0.6)),
    "mu_0.15": Condition("Magic Formula tires at a peak friction of 0.15", _friction(0.15)),
}
VALIDATION["mild_combined"] = Condition(
    "the noisy sensors at 0.75 times their noise, 50 ms latency, torque lag 0.2 s, an 1800 kg car and a "
    "peak friction of 0.6",
    _combined(
        {"sensors": _noisy(noise=0.75)},
        *(VALIDATION[k].sections for k in ("delay_50ms", "lag_0.2s", "mass_1800kg", "mu_0.6")),
    ),
)
