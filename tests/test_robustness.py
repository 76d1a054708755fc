"""The conditions beyond the paper through the public API: friction tires, actuators, sensor
delay and dropout, model mismatch and per-episode randomisation, each doing what it says, and
randomisation deterministic in the single env, the native vector env and across snapshots."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import carfollow

G = 9.81
RANGES = {
    "mass": [1300, 2400],
    "yaw_inertia": [2000, 3500],
    "surfaces": ["dry", "wet", "snow"],
    "friction": [0.3, 1.0],
    "sensor_noise_scale": [0.5, 2.0],
    "sensor_delay": [0.0, 0.1],
    "torque_lag": [0.0, 0.4],
    "steering_lag": [0.0, 0.1],
}
RANDOMIZED = {
    "vehicle": {"tire_model": "pacejka"},
    "sensors": {"lidar": {"noise_std": 0.05}},
    "randomize": RANGES,
}


def _params(info: dict) -> dict:
    return {k: info[k] for k in carfollow.PARAM_FIELDS}


def test_on_ice_full_braking_is_limited_by_the_road() -> None:
    env = gym.make("carfollow/Random-v0", vehicle={"tire_model": "pacejka"}, road={"surface": "ice"})
    _, info = env.reset(seed=1)
    assert info["param_friction"] == pytest.approx(0.1) and carfollow.SURFACES[int(info["param_surface"])] == "ice"
    for _ in range(100):
        *_, info = env.step([-1.0, 0.0])
        # mu g plus rolling resistance and drag, far from the 9 m/s^2 that the brakes ask for.
        resistance = 60 / 500 + 0.4 * info["vx_follower"] ** 2 / 1500
        assert -info["accel"] == pytest.approx(0.1 * G + resistance, rel=1e-6)
    dry = gym.make("carfollow/Random-v0")
    dry.reset(seed=1)
    assert -dry.step([-1.0, 0.0])[4]["accel"] > 8.5


def test_actuator_lag_and_dead_time_delay_the_torque() -> None:
    env = gym.make("carfollow/LaneChange-v0", actuators={"torque_lag": 0.3, "dead_time": 0.05})
    env.reset(seed=0)
    torques = [env.step([0.5, 0.0])[4]["torque"] for _ in range(100)]  # 1 s of half drive
    assert torques[3] == 0.0, "nothing arrives within the 50 ms dead time"
    full = 0.5 * 2000.0
    # 0.3 s after the dead time: 1 - 1/e of the command.
    assert torques[34] == pytest.approx(full * (1 - np.exp(-1)), rel=0.02)
    ideal = gym.make("carfollow/LaneChange-v0")
    ideal.reset(seed=0)
    assert ideal.step([0.5, 0.0])[4]["torque"] == full


def test_sensor_delay_shifts_the_observed_gap() -> None:
    delay = 0.1
    env = gym.make("carfollow/Random-v0", observation="measured", sensors={"lidar": {"delay": delay}})
    _, info = env.reset(seed=4)
    true_gaps, seen = [info["gap"]], []
    for _ in range(60):
        obs, *_, info = env.step([0.3, 0.0])
        true_gaps.append(info["gap"])
        seen.append(obs[0] * 50.0)  # obs[0] is the gap over its scale, 50 m
    lag = round(delay * 100)  # control steps
    np.testing.assert_allclose(seen[lag:], true_gaps[1 : len(seen) - lag + 1], rtol=1e-6)


def test_dropout_holds_readings() -> None:
    env = gym.make("carfollow/Random-v0", observation="measured", sensors={"lidar": {"dropout": 0.9}})
    env.reset(seed=2)
    gaps = [env.step([0.3, 0.0])[0][0] for _ in range(200)]
    held = np.mean(np.diff(gaps) == 0.0)
    # A sample is due every physics step (10 per control step); a control step sees no new one
    # only if all ten are lost.
    assert 0.2 < held < 0.6, held


def test_model_mismatch_changes_the_reference_controllers_actions_only() -> None:
    nominal = gym.make("carfollow/StopAndGo-v0")
    wrong = gym.make("carfollow/StopAndGo-v0", controller={"model": {"mass": 1300, "effective_inertia": 433}})
    obs, _ = nominal.reset(seed=0)
    obs2, _ = wrong.reset(seed=0)
    np.testing.assert_array_equal(obs, obs2)  # the same plant
    a = carfollow.SlidingModePolicy(nominal).predict(obs)[0]
    policy = carfollow.SlidingModePolicy(wrong)
    b = policy.predict(obs2)[0]
    assert a[0] != b[0], "a lighter believed car asks for less torque"
    # The torque of the believed model: (accel - f0) * Ieff with f0 = -Trr/Ieff - Cx v|v|/m + vy r.
    accel = policy.last_trace[0][carfollow.policies.TRACE_FIELDS.index("accel_cmd")]
    v, vy, r = obs2[5] * 30.0, obs2[6] * 2.0, obs2[7] * 0.5
    torque = (accel + 60 / 433 + 0.4 * v * v / 1300 - vy * r) * 433
    assert b[0] == pytest.approx(torque / (4500.0 if torque < 0 else 2000.0), rel=1e-5)


def test_randomised_parameters_are_reported_within_their_ranges() -> None:
    env = gym.make("carfollow/Random-v0", **RANDOMIZED)
    seen = []
    for seed in range(30):
        _, info = env.reset(seed=seed)
        p = _params(info)
        seen.append(p)
        assert RANGES["mass"][0] <= p["param_mass"] <= RANGES["mass"][1]
        assert carfollow.SURFACES[int(p["param_surface"])] in RANGES["surfaces"]
        assert 0.3 <= p["param_friction"] <= 1.0 and 0.0 <= p["param_torque_lag"] <= 0.4
        cfg = env.unwrapped._core.episode_config
        assert cfg["vehicle"]["mass"] == p["param_mass"] and cfg["actuators"]["torque_lag"] == p["param_torque_lag"]
        assert cfg["sensors"]["lidar"]["noise_std"] == pytest.approx(0.05 * p["param_sensor_noise_scale"])
        assert env.unwrapped.config["vehicle"]["mass"] == 1500.0, "the configuration as given is unchanged"
    assert len({p["param_mass"] for p in seen}) == 30
    # Without randomize, the params are the configured values.
    _, info = gym.make("carfollow/Random-v0").reset(seed=0)
    assert info["param_mass"] == 1500.0 and info["param_sensor_noise_scale"] == 1.0 and info["param_friction"] == 1.0


def test_randomisation_is_the_same_in_the_single_and_the_vector_env() -> None:
    n, steps = 3, 400
    vec = carfollow.CarFollowVectorEnv(num_envs=n, scenario="random", **RANDOMIZED)
    obs, infos = vec.reset(seed=7)
    assert infos["_param_mass"].all()
    actions = np.random.default_rng(0).uniform(-0.4, 0.6, (steps, n, 2))
    got, params, ended = [obs], [_params(infos)], np.zeros(n, bool)
    for t in range(steps):
        obs, _, term, trunc, infos = vec.step(actions[t])
        got.append(obs)
        if "param_mass" in infos:  # autoreset rows only
            assert np.array_equal(infos["_param_mass"], ended)
        ended = term | trunc
    for i in range(n):
        env = gym.make("carfollow/Random-v0", **RANDOMIZED)
        o, info = env.reset(seed=7 + i)
        assert all(info[k] == params[0][k][i] for k in carfollow.PARAM_FIELDS)
        for t in range(steps):
            o, _, term, trunc, _ = env.step(actions[t, i])
            if term or trunc:
                break
            assert np.array_equal(o, got[t + 1][i]), (i, t)


def test_a_snapshot_restores_the_episodes_draws() -> None:
    env = gym.make("carfollow/Random-v0", **RANDOMIZED).unwrapped
    env.reset(seed=11)
    for _ in range(50):
        env.step([0.2, 0.0])
    snap = env.get_state()
    branch = [env.step([0.2, 0.01])[0] for _ in range(100)]
    _, info = env.reset(seed=99)  # another episode, other draws
    env.set_state(snap)
    again = [env.step([0.2, 0.01])[0] for _ in range(100)]
    assert all(np.array_equal(a, b) for a, b in zip(branch, again, strict=True))
    other = gym.make("carfollow/Random-v0", **RANDOMIZED).unwrapped
    other.set_state(snap)
    assert np.array_equal(other.step([0.2, 0.01])[0], branch[0])
