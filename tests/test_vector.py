"""The native vector envs give the numbers of N single envs seeded alike."""

from __future__ import annotations

import threading
import time

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

import carfollow
from carfollow.sb3 import CarFollowSB3VecEnv

KW = {"sensors": {"lidar": {"noise_std": 0.05, "rate_hz": 20}}}


def _actions(rng: np.random.Generator, n: int) -> np.ndarray:
    # Mostly gentle (episodes run), sometimes hard (episodes end and autoreset).
    a = rng.uniform(-1, 1, (n, 2)).astype(np.float32) * 0.3
    a[rng.uniform(size=n) < 0.02] = [1.0, 1.0]
    return a


@pytest.mark.parametrize("env_id", ["carfollow/LaneChange-v0", "carfollow/Random-v0"])
def test_native_vector_env_matches_single_envs(env_id: str) -> None:
    n, steps, seed = 4, 400, 7
    vec = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **KW)
    singles = [gym.make(env_id, **KW) for _ in range(n)]
    obs, info = vec.reset(seed=seed)
    ref = [e.reset(seed=seed + i) for i, e in enumerate(singles)]
    assert np.array_equal(obs, np.stack([o for o, _ in ref]))
    assert np.array_equal(info["gap"], [i["gap"] for _, i in ref])
    rng = np.random.default_rng(0)
    done = np.zeros(n, bool)
    resets = 0
    for _ in range(steps):
        a = _actions(rng, n)
        obs, rew, term, trunc, info = vec.step(a)
        for i, e in enumerate(singles):
            if done[i]:  # next-step autoreset: the single env resets instead of stepping
                o, inf = e.reset()
                r, te, tr = 0.0, False, False
                resets += 1
            else:
                o, r, te, tr, inf = e.step(a[i])
            assert np.array_equal(obs[i], o) and rew[i] == r and (term[i], trunc[i]) == (te, tr)
            assert info["gap"][i] == inf["gap"] and info["termination_reason"][i] == inf["termination_reason"]
            assert info["reward_terms"]["spacing"][i] == inf["reward_terms"]["spacing"]
        done = term | trunc
    assert resets > 0
    assert vec.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP


def test_native_vector_env_truncates_at_max_episode_steps_like_time_limit() -> None:
    vec = gym.make_vec("carfollow/LaneChange-v0", num_envs=2, max_episode_steps=5)
    vec.reset(seed=0)
    for _ in range(5):
        _, _, term, trunc, _ = vec.step(np.zeros((2, 2), np.float32))
    assert trunc.all() and not term.any()
    obs, rew, _, trunc, info = vec.step(np.zeros((2, 2), np.float32))
    assert (rew == 0).all() and not trunc.any() and (info["t"] == 0).all()


def test_vector_env_rejects_bad_input_and_stays_usable() -> None:
    vec = carfollow.CarFollowVectorEnv(num_envs=3)
    with pytest.raises(gym.error.ResetNeeded):
        vec.step(np.zeros((3, 2)))
    vec.reset(seed=1)
    for bad, err in [(np.zeros((2, 2)), carfollow.ShapeError), (np.full((3, 2), np.nan), carfollow.ActionError),
                     (np.zeros((3, 2), dtype=complex), TypeError)]:  # fmt: skip
        with pytest.raises(err):
            vec.step(bad)
    obs, *_ = vec.step(np.zeros((3, 2)))
    assert obs.shape == (3, 17) and np.isfinite(obs).all()
    with pytest.raises(carfollow.ConfigError, match="num_envs"):
        carfollow.CarFollowVectorEnv(num_envs=0)
    with pytest.raises(TypeError, match="vehicl"):
        carfollow.CarFollowVectorEnv(num_envs=1, vehicl={})


def test_batch_releases_the_gil() -> None:
    vec = carfollow.CarFollowVectorEnv(num_envs=512, scenario="random")
    vec.reset(seed=0)
    ticks = 0
    stop = False

    def count() -> None:
        nonlocal ticks
        while not stop:
            ticks += 1
            time.sleep(0)

    t = threading.Thread(target=count)
    t.start()
    a = np.zeros((512, 2))
    before = ticks
    for _ in range(20):
        vec.step(a)
    progressed = ticks - before
    stop = True
    t.join()
    assert progressed > 0, "another Python thread ran while the batch was stepping"


@pytest.mark.parametrize("env_id", ["carfollow/Random-v0", "carfollow/Platoon-v0"])
def test_sb3_vec_env_matches_dummy_vec_env(env_id: str) -> None:
    # Platoon-v0: the agent drives one of four followers, so the restarted envs' rows are picked
    # out of each platoon's.
    n, seed = 3, 2
    native = CarFollowSB3VecEnv.from_id(env_id, n, **KW)
    dummy = DummyVecEnv([lambda: gym.make(env_id, **KW) for _ in range(n)])
    native.seed(seed)
    dummy.seed(seed)
    assert np.array_equal(native.reset(), dummy.reset())
    rng = np.random.default_rng(1)
    ended = 0
    for _ in range(400):
        a = _actions(rng, n)
        o1, r1, d1, i1 = native.step(a)
        o2, r2, d2, i2 = dummy.step(a)
        assert np.array_equal(o1, o2) and np.array_equal(d1, d2)
        np.testing.assert_array_equal(r1, r2.astype(np.float32))
        for i in np.flatnonzero(d1):
            ended += 1
            assert np.array_equal(i1[i]["terminal_observation"], i2[i]["terminal_observation"])
            assert i1[i]["TimeLimit.truncated"] == i2[i]["TimeLimit.truncated"]
    assert ended > 0


def test_sb3_vec_env_info_keywords_and_state_methods() -> None:
    env = CarFollowSB3VecEnv(2, info_keywords=("gap", "spacing_error"))
    env.seed(0)
    env.reset()
    _, _, _, infos = env.step(np.zeros((2, 2), np.float32))
    assert set(infos[0]) == {"gap", "spacing_error"}
    state = env.env_method("get_state", indices=[1])[0]
    after = env.step(np.ones((2, 2), np.float32) * 0.1)[0]
    env.env_method("set_state", state, indices=[1])
    env.env_method("set_state", env.env_method("get_state", indices=[0])[0], indices=[0])
    assert np.array_equal(env.step(np.ones((2, 2), np.float32) * 0.1)[0][1], after[1])
    with pytest.raises(carfollow.ConfigError, match="info_keywords"):
        CarFollowSB3VecEnv(1, info_keywords=("speed",))
