"""The oracle (the privileged sampling planner): it beats the reference it plans residuals on,
the same episode gives the same numbers in the single env and anywhere in a batch, every policy
spec takes it, and bad input is refused naming the field."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import carfollow
from carfollow.evaluation import agent_kwargs, rollouts
from carfollow.metrics import score
from carfollow.policies import ORACLE_ENV_KWARGS

#: A small budget: the same code paths, a fraction of the cost.
SMALL = {"samples": 6, "horizon": 8, "tail": 150}


def _single(env_id: str, seed: int, params: dict[str, Any]) -> tuple[float, list[np.ndarray]]:
    env = gym.make(env_id, **ORACLE_ENV_KWARGS)
    oracle = carfollow.OraclePolicy(env, params)
    obs, _ = env.reset(seed=seed)
    total, actions = 0.0, []
    while True:
        action, _ = oracle.predict(obs)
        actions.append(action)
        obs, reward, terminated, truncated, _ = env.step(action)
        total += float(reward)
        if terminated or truncated:
            return total, actions


def test_the_oracle_beats_the_reference_on_the_held_out_episodes() -> None:
    scenarios, seeds = ["random", "random", "lane_change"], [10000, 10001, 0]
    reference = [score(m) for m in rollouts("smc", scenarios, seeds)]
    oracle = [
        score(m) for m in rollouts("oracle", scenarios, seeds, policy=lambda env: carfollow.OraclePolicy(env, SMALL))
    ]
    assert all(o > r + 1.0 for o, r in zip(oracle, reference, strict=True)), (oracle, reference)


def test_the_same_episode_gives_the_same_numbers_wherever_it_runs() -> None:
    # The planner's draws depend on the seed and the env's time, not on the env's place.
    total, actions = _single("carfollow/LaneChange-v0", 0, SMALL)
    assert _single("carfollow/LaneChange-v0", 0, SMALL)[0] == total
    vec = carfollow.CarFollowVectorEnv(3, scenario=["random", "lane_change", "lane_change"], **ORACLE_ENV_KWARGS)
    oracle = carfollow.OraclePolicy(vec, SMALL)
    obs, _ = vec.reset(seed=[10003, 0, 0])
    returns, alive = np.zeros(3), np.ones(3, bool)
    for k in range(len(actions)):
        a, _ = oracle.predict(obs)
        np.testing.assert_array_equal(a[1], actions[k])
        np.testing.assert_array_equal(a[2], actions[k])
        obs, reward, terminated, truncated, _ = vec.step(a)
        returns += np.where(alive, reward, 0.0)
        alive &= ~(terminated | truncated)
    assert returns[1] == returns[2] == pytest.approx(total, rel=1e-12)
    # Its value is what it predicts over the horizon and tail: a return, finite.
    assert np.isfinite(oracle.values).all()


def test_every_policy_spec_takes_the_oracle() -> None:
    assert agent_kwargs("oracle") == ORACLE_ENV_KWARGS
    env = carfollow.make("carfollow/LaneChange-v0", **carfollow.policies.model_env_kwargs("oracle"))
    policy = carfollow.make_policy("oracle", env)
    assert isinstance(policy, carfollow.OraclePolicy)
    assert policy.params["samples"] == 16 and policy.params["tail"] == 300
    # Behind the filter, a residual agent is filtered inside the step, on the command it forms.
    kwargs = carfollow.policies.model_env_kwargs("oracle+safety")
    assert kwargs == {**ORACLE_ENV_KWARGS, "safety": {}} and agent_kwargs("oracle+safety") == kwargs
    filtered_env = carfollow.make("carfollow/LaneChange-v0", **kwargs)
    filtered = carfollow.make_policy("oracle+safety", filtered_env)
    assert isinstance(filtered, carfollow.OraclePolicy)
    with pytest.raises(carfollow.ConfigError, match=r"filtered inside the step: make its env with safety=\{\}"):
        carfollow.make_policy("oracle+safety", env)


def test_bad_input_is_refused() -> None:
    env = gym.make("carfollow/LaneChange-v0", **ORACLE_ENV_KWARGS)
    with pytest.raises(carfollow.ConfigError, match=r"oracle\.samples = 1 is out of range; allowed: \[2, 4096\]"):
        carfollow.OraclePolicy(env, {"samples": 1})
    with pytest.raises(carfollow.ConfigError, match="sample"):
        carfollow.OraclePolicy(env, {"sample": 8})
    with pytest.raises(carfollow.ConfigError, match=r"oracle\.noise_torque = NaN"):
        carfollow.OraclePolicy(env, {"noise_torque": float("nan")})
    with pytest.raises(carfollow.ConfigError, match="needs a carfollow env"):
        carfollow.OraclePolicy(gym.make("CartPole-v1"))
    platoon = gym.make("carfollow/Platoon-v0")
    platoon.reset(seed=0)
    with pytest.raises(carfollow.ConfigError, match="plans for a pair, not a platoon of"):
        carfollow.OraclePolicy(platoon).predict(None)
