"""The reference policy through the public API: it meets every bound of the paper, runs under
stable-baselines3's evaluate_policy, and the default reward ranks it far above random."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from conftest import ENV_IDS
from stable_baselines3.common.evaluation import evaluate_policy

import carfollow
from carfollow import _core


def _episode(env_id: str) -> np.ndarray:
    env = gym.make(env_id)
    policy = carfollow.SlidingModePolicy(env)
    obs, info = env.reset(seed=0)
    rows = [[info[k] for k in carfollow.INFO_FIELDS]]
    while True:
        action, _ = policy.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        rows.append([info[k] for k in carfollow.INFO_FIELDS])
        if terminated or truncated:
            assert not terminated, info["termination_reason"]
            return np.array(rows)


@pytest.mark.parametrize(("env_id", "scenario"), [("carfollow/LaneChange-v0", "lane_change"),
                                                  ("carfollow/StopAndGo-v0", "stop_and_go")])  # fmt: skip
def test_reference_policy_meets_every_bound_of_the_paper(env_id: str, scenario: str) -> None:
    checks = _core.paper_check(scenario, _episode(env_id))
    assert len(checks) >= 7
    failed = [c for c in checks if not c["pass"]]
    assert not failed, failed


def test_batched_predict_equals_single_predicts() -> None:
    n = 3
    vec = carfollow.CarFollowVectorEnv(num_envs=n, scenario="random")
    obs, _ = vec.reset(seed=4)
    batched = carfollow.SlidingModePolicy(vec)
    singles = [carfollow.SlidingModePolicy(vec) for _ in range(n)]
    for _ in range(200):
        a, _ = batched.predict(obs)
        for i in range(n):
            assert np.array_equal(a[i], singles[i].predict(obs[i])[0])
        obs, *_ = vec.step(a)


def test_state_round_trips_through_predict() -> None:
    env = gym.make("carfollow/LaneChange-v0")
    policy = carfollow.SlidingModePolicy(env)
    obs, _ = env.reset(seed=0)
    state = None
    stateful = carfollow.SlidingModePolicy(env)
    for _ in range(50):
        a1, state = policy.predict(obs, state=state)
        a2, _ = stateful.predict(obs)
        assert np.array_equal(a1, a2)
        obs, *_ = env.step(a1)
    assert state is not None and state.shape == (1, carfollow._core.CONTROLLER_STATE_LEN)


def test_policy_requires_the_estimated_observation() -> None:
    with pytest.raises(carfollow.ConfigError, match="estimated"):
        carfollow.SlidingModePolicy(gym.make("carfollow/LaneChange-v0", observation="measured"))
    with pytest.raises(carfollow.ConfigError, match="not a carfollow environment"):
        carfollow.SlidingModePolicy(object())
    policy = carfollow.SlidingModePolicy(gym.make("carfollow/LaneChange-v0"))
    with pytest.raises(carfollow.ShapeError):
        policy.predict(np.zeros((2, 3, 17), np.float32))
    with pytest.raises(carfollow.ShapeError):
        policy.predict(np.zeros(5, np.float32))
    with pytest.raises(carfollow.ActionError):
        policy.predict(np.full(17, np.nan, np.float32))


class RandomPolicy:
    """Uniform random actions with SB3's predict signature."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):  # type: ignore[no-untyped-def]
        return self.rng.uniform(-1, 1, (len(obs), 2)).astype(np.float32), None


def test_evaluate_policy_ranks_the_reference_far_above_random() -> None:
    from stable_baselines3.common.env_util import make_vec_env

    for env_id in ENV_IDS:
        venv = make_vec_env(env_id, n_envs=2, seed=0)
        smc, _ = evaluate_policy(carfollow.SlidingModePolicy(venv), venv, n_eval_episodes=2)
        rand, _ = evaluate_policy(RandomPolicy(0), venv, n_eval_episodes=4)  # type: ignore[arg-type]
        duration = venv.envs[0].unwrapped._core.scenario["duration"]
        assert smc > 0.6 * duration, (env_id, smc)
        assert smc > rand + 0.5 * duration, (env_id, smc, rand)
