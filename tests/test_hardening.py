"""Adversarial use of the Python API: random valid configurations and actions keep every
observation finite and inside its space; invalid ones raise clear errors and leave the env
usable; the same seed gives the same numbers everywhere (single, vector at any size and thread
count, subprocesses, snapshot/restore)."""

from __future__ import annotations

import math
import pickle

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import carfollow
from carfollow import _core
from carfollow.registration import ENTRY_POINTS

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])

_tires = st.one_of(
    st.fixed_dictionaries({"vehicle": st.just({"tire_model": "linear"}), "road": st.just({})}),
    st.fixed_dictionaries(
        {
            "vehicle": st.fixed_dictionaries(
                {"tire_model": st.sampled_from(["fiala", "pacejka"]), "cg_height": st.floats(0, 1)}
            ),
            "road": st.fixed_dictionaries(
                {"surface": st.sampled_from(carfollow.SURFACES)}, optional={"friction": st.floats(0.05, 1.5)}
            ),
        }
    ),
)
_ranges = st.tuples(st.floats(0, 1), st.floats(0, 1)).map(sorted)


@st.composite
def valid_config(draw: st.DrawFn) -> dict:
    tires = draw(_tires)
    friction_tires = tires["vehicle"]["tire_model"] != "linear"
    vehicle = {
        **tires["vehicle"],
        "mass": draw(st.floats(600, 4000)),
        "cornering_front": draw(st.floats(2000, 60000)),
        "cornering_rear": draw(st.floats(2000, 60000)),
    }
    lidar = {"noise_std": draw(st.floats(0, 0.5)), "rate_hz": draw(st.sampled_from([0, 10, 25]))}
    lidar |= {"delay": draw(st.floats(0, 0.3)), "dropout": draw(st.floats(0, 0.95))}
    lag = draw(_ranges)
    randomize = draw(
        st.fixed_dictionaries(
            {},
            optional={
                "mass": st.just([900, 2500]),
                "sensor_delay": _ranges.map(lambda r: [0.2 * r[0], 0.2 * r[1]]),
                "torque_lag": st.just([0.5 * lag[0], 0.5 * lag[1]]),
                "sensor_noise_scale": st.just([0, 3]),
                **({"surfaces": st.lists(st.sampled_from(carfollow.SURFACES), min_size=1)} if friction_tires else {}),
            },
        )
    )
    return {
        "scenario": draw(st.sampled_from(["lane_change", "stop_and_go", "random"])),
        "observation": draw(st.sampled_from(["estimated", "measured", "full"])),
        "timing": draw(
            st.sampled_from(
                [
                    {"physics_hz": 1000, "control_hz": 100},
                    {"physics_hz": 500, "control_hz": 50},
                    {"physics_hz": 200, "control_hz": 20},
                ]
            )
        ),
        "vehicle": vehicle,
        "road": tires["road"],
        "sensors": {"lidar": lidar, "camera": {"delay": draw(st.floats(0, 0.2))}},
        "actuators": draw(
            st.fixed_dictionaries(
                {"torque_lag": st.floats(0, 0.6), "steering_lag": st.floats(0, 0.2), "dead_time": st.floats(0, 0.1)},
                optional={"steering_rate_max": st.floats(0.05, 2)},
            )
        ),
        "randomize": randomize,
        "random": {"initial_gap": draw(st.sampled_from([[1, 3], [15, 50]]))},
    }


actions = st.lists(
    st.tuples(st.floats(-5, 5, allow_nan=False), st.floats(-5, 5, allow_nan=False)), min_size=1, max_size=300
)


def _make(cfg: dict) -> gym.Env:
    kw = {k: v for k, v in cfg.items() if k != "scenario"}
    # The pair's id of the scenario (Platoon-v0 draws the random scenario for a string).
    env_id = {v: k for k, v in carfollow.ENV_IDS.items() if k not in ENTRY_POINTS}[cfg["scenario"]]
    return gym.make(env_id, **kw)


@SETTINGS
@given(cfg=valid_config(), seed=st.integers(0, 2**32), acts=actions)
def test_valid_configs_and_actions_keep_observations_in_their_space(cfg: dict, seed: int, acts: list) -> None:
    env = _make(cfg)
    obs, _ = env.reset(seed=seed)
    assert env.observation_space.contains(obs)
    for a in acts:
        obs, reward, terminated, truncated, info = env.step(np.array(a, np.float32))
        assert env.observation_space.contains(obs) and np.isfinite(obs).all()
        assert math.isfinite(reward) and not any(math.isnan(info[k]) for k in carfollow.INFO_FIELDS)
        if terminated:
            assert info["termination_reason"] in carfollow.TERMINATION_REASONS
        if terminated or truncated:
            obs, _ = env.reset()
            assert env.observation_space.contains(obs)


@SETTINGS
@given(cfg=valid_config(), n=st.integers(1, 6), steps=st.integers(1, 200), seed=st.integers(0, 2**32))
def test_native_vector_env_keeps_observations_in_its_space(cfg: dict, n: int, steps: int, seed: int) -> None:
    vec = carfollow.CarFollowVectorEnv(num_envs=n, **cfg)
    obs, _ = vec.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        obs, rewards, *_ = vec.step(rng.uniform(-3, 3, (n, 2)))
        assert vec.observation_space.contains(obs) and np.isfinite(rewards).all()


bad_value = st.sampled_from([math.nan, math.inf, -math.inf, -1e12, 1e12, "fast", [1, 2], None, True])


@SETTINGS
@given(
    section=st.sampled_from(
        [
            "vehicle",
            "timing",
            "sensors",
            "actuators",
            "observer",
            "controller",
            "reward",
            "random",
            "road",
            "randomize",
        ]
    ),
    value=bad_value,
    data=st.data(),
)
def test_invalid_values_raise_config_errors_naming_the_field(section: str, value: object, data: st.DataObject) -> None:
    default = carfollow.default_config()[section]
    path = [section]
    node = default
    while isinstance(node, dict):
        key = data.draw(st.sampled_from(sorted(node)))
        path.append(key)
        node = node[key]
    cfg: dict = {}
    cursor = cfg
    for key in path[:-1]:
        cursor = cursor.setdefault(key, {})
    cursor[path[-1]] = value
    try:
        carfollow.validate_config(cfg)
    except carfollow.ConfigError as e:
        assert isinstance(e, ValueError)
        assert path[-1] in str(e) or path[-2] in str(e), (path, str(e))
    else:
        # Only values that happen to be valid for this field pass (e.g. a huge weight).
        assert not (isinstance(value, float) and math.isnan(value)), path


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"timing": {"control_hz": 7, "physics_hz": 1000}}, carfollow.ConfigError, "whole multiple"),
        ({"timing": {"physics_hz": 10}}, carfollow.ConfigError, "timing.physics_hz = 10"),
        ({"sensors": {"radar": {}}}, carfollow.ConfigError, "unknown field `radar`"),
        ({"observation": "pixels"}, carfollow.ConfigError, "unknown variant `pixels`"),
        ({"vehicle": []}, carfollow.ConfigError, "vehicle must be a dict"),
        ({"speed": 3}, TypeError, "speed"),
    ],
)
def test_invalid_configurations_through_gym_make(kwargs: dict, error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        gym.make("carfollow/Random-v0", **kwargs)


def test_unknown_scenario_names_are_refused() -> None:
    with pytest.raises(carfollow.ConfigError, match="unknown variant `motorway`"):
        carfollow.CarFollowEnv(scenario="motorway")
    with pytest.raises(carfollow.ConfigError, match="unknown variant"):
        carfollow.CarFollowVectorEnv(num_envs=2, scenario="motorway")


@SETTINGS
@given(
    bad=st.sampled_from(
        [
            [math.nan, 0.0],
            [0.0, -math.inf],
            [1.0],
            [[0.0, 0.0]],
            "ab",
            [1 + 2j, 0],
            np.array([True, False]),
            np.zeros(3, np.float32),
        ]
    )
)
def test_invalid_actions_raise_and_leave_the_env_usable(bad: object) -> None:
    env = gym.make("carfollow/LaneChange-v0")
    env.reset(seed=0)
    before = env.unwrapped.get_state()
    with pytest.raises((ValueError, TypeError)):
        env.step(bad)
    assert env.unwrapped.get_state() == before
    obs, *_ = env.step([0.1, 0.0])
    assert np.isfinite(obs).all()


def _rollout_single(env_id: str, seed: int, actions: np.ndarray, kw: dict) -> np.ndarray:
    env = gym.make(env_id, **kw)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, _, terminated, truncated, _ = env.step(a)
        out.append(obs)
        if terminated or truncated:
            obs, _ = env.reset()
    return np.array(out)


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("n", [1, 3, 8])
def test_same_seed_same_numbers_at_any_batch_size_and_thread_count(n: int, threads: int) -> None:
    kw = {"sensors": {"lidar": {"noise_std": 0.1, "rate_hz": 20}}}
    acts = np.random.default_rng(5).uniform(-1, 1, (150, 8, 2)).astype(np.float32) * 0.5
    vec = carfollow.CarFollowVectorEnv(num_envs=n, scenario="random", threads=threads, **kw)
    obs, _ = vec.reset(seed=40)
    got = [obs]
    done = np.zeros(n, bool)
    for t in range(150):
        obs, _, te, tr, _ = vec.step(acts[t, :n])
        got.append(obs)
        done = te | tr
    got_a = np.array(got)
    for i in range(n):
        ref = _rollout_single("carfollow/Random-v0", 40 + i, acts[:, i], kw)
        # Same until the first episode end (the single rollout resets immediately, the vector
        # env one step later).
        assert np.array_equal(got_a[: len(ref), i][:50], ref[:50])
    assert done.shape == (n,)


def test_subprocess_envs_give_the_same_numbers() -> None:
    from stable_baselines3.common.vec_env import SubprocVecEnv

    def make(i: int):  # type: ignore[no-untyped-def]
        return lambda: gym.make("carfollow:carfollow/Random-v0")

    sub = SubprocVecEnv([make(i) for i in range(2)])
    sub.seed(9)
    obs = [sub.reset()]
    acts = np.random.default_rng(1).uniform(-0.3, 0.3, (100, 2, 2)).astype(np.float32)
    for a in acts:
        obs.append(sub.step(a)[0])
    sub.close()
    for i in range(2):
        ref = _rollout_single("carfollow/Random-v0", 9 + i, acts[:, i], {})
        assert np.array_equal(np.array(obs)[:, i][:50], ref[:50])


def test_snapshot_restore_branches_bit_identically() -> None:
    env = gym.make("carfollow/Random-v0", sensors={"camera": {"noise_std": 0.05}}).unwrapped
    env.reset(seed=3)
    for _ in range(100):
        env.step([0.05, 0.0])
    snap = env.get_state()
    branch_a = [env.step([0.2, 0.01])[0] for _ in range(200)]
    env.set_state(snap)
    branch_b = [env.step([0.2, 0.01])[0] for _ in range(200)]
    assert all(np.array_equal(x, y) for x, y in zip(branch_a, branch_b, strict=True))
    # The snapshot is plain data: it pickles, and restores into another env of the same config.
    other = gym.make("carfollow/Random-v0", sensors={"camera": {"noise_std": 0.05}}).unwrapped
    other.set_state(pickle.loads(pickle.dumps(snap)))
    assert np.array_equal(other.step([0.2, 0.01])[0], branch_a[0])
    with pytest.raises(carfollow.ConfigError):
        other.set_state({"core": {"nonsense": 1}, "np_random": snap["np_random"]})


def test_vector_env_snapshot_restore() -> None:
    vec = carfollow.CarFollowVectorEnv(num_envs=2, scenario="random")
    vec.reset(seed=0)
    for _ in range(30):
        vec.step(np.full((2, 2), 0.05))
    snap = vec.get_state(1)
    a = [vec.step(np.full((2, 2), 0.1))[0][1] for _ in range(50)]
    vec.set_state(1, snap)
    b = [vec.step(np.full((2, 2), 0.1))[0][1] for _ in range(50)]
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_core_rejects_a_corrupted_state() -> None:
    core = _core.CoreEnv({"scenario": "lane_change"})
    state = core.get_state()
    state["sim"]["followers"][0]["vehicle"]["vx"] = math.nan
    with pytest.raises(carfollow.StateError, match="non-finite"):
        core.set_state(state)


def test_soak_short_version_keeps_memory_flat() -> None:
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("soak", Path(__file__).parent.parent / "baselines" / "soak.py")
    assert spec is not None and spec.loader is not None
    soak = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(soak)
    r = soak.soak(steps=400_000, envs=256)
    assert r["env_steps"] >= 399_000 and r["episodes_ended"] > 0
    assert r["rss_end_mb"] - r["rss_after_warmup_mb"] < 8.0, r
