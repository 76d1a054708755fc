"""The model predictive controller through the public API: it drives the paper's lane change to
its end and scores above the reference there, the rows of a batch are the single rows, its state
round-trips through predict, and bad parameters name their field."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import carfollow
from carfollow.policies import make_policy


def _return(policy_spec: str, env_id: str) -> tuple[float, dict[str, object], np.ndarray]:
    env = gym.make(env_id)
    policy = make_policy(policy_spec, env)
    obs, info = env.reset(seed=0)
    total, stats = 0.0, []
    while True:
        action, _ = policy.predict(obs)
        if isinstance(policy, carfollow.MPCPolicy):
            assert policy.last_stats is not None
            stats.append(policy.last_stats[0])
        obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        if terminated or truncated:
            return total, info, np.array(stats)


def test_mpc_drives_the_lane_change_to_its_end_above_the_reference() -> None:
    ret, info, stats = _return("mpc", "carfollow/LaneChange-v0")
    assert info["termination_reason"] is None
    reference, _, _ = _return("smc", "carfollow/LaneChange-v0")
    assert ret > reference, (ret, reference)
    # Every QP was solved, with the gap constraints met (no slack).
    assert stats[:, 1].all() and (stats[:, 2] < 1e-6).all() and (stats[:, 0] > 0).all()


def test_batched_rows_equal_single_rows() -> None:
    n = 3
    vec = carfollow.CarFollowVectorEnv(num_envs=n, scenario="random")
    obs, _ = vec.reset(seed=2)
    batched = carfollow.MPCPolicy(vec)
    singles = [carfollow.MPCPolicy(vec) for _ in range(n)]
    for _ in range(40):
        a, _ = batched.predict(obs)
        for i in range(n):
            assert np.array_equal(a[i], singles[i].predict(obs[i])[0])
        obs, *_ = vec.step(a)


def test_state_round_trips_and_the_lag_spec_models_the_lag() -> None:
    env = gym.make("carfollow/Random-v0")
    obs, _ = env.reset(seed=1)
    lagged = make_policy("mpc_lag", env)
    assert lagged.params["model_lag"] is True and make_policy("mpc", env).params["model_lag"] is False
    stateful, explicit = carfollow.MPCPolicy(env), carfollow.MPCPolicy(env)
    state = None
    for _ in range(30):
        a1, _ = stateful.predict(obs)
        a2, state = explicit.predict(obs, state=state)
        assert np.array_equal(a1, a2)
        obs, *_ = env.step(a1)
    # The lag in the model changes the plan once the commands have moved.
    assert not np.array_equal(lagged.predict(obs, state=state)[0], explicit.predict(obs, state=state)[0])


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"horizon": 1}, "mpc.horizon = 1"),
        ({"step": float("nan")}, "mpc.step"),
        ({"w_accel": 0.0}, "mpc.w_accel"),
        ({"horizon": 200, "step": 1.0}, "mpc.horizon"),
        ({"horizn": 10}, "horizn"),
    ],
)
def test_bad_parameters_name_the_field(params: dict[str, float], message: str) -> None:
    env = gym.make("carfollow/Random-v0")
    with pytest.raises(carfollow.ConfigError, match=message.replace(".", r"\.")):
        carfollow.MPCPolicy(env, params)


def test_it_refuses_an_observation_without_the_estimates() -> None:
    env = gym.make("carfollow/Random-v0", observation="measured")
    with pytest.raises(carfollow.ConfigError, match="estimated"):
        carfollow.MPCPolicy(env)


def test_a_state_that_is_not_finite_is_refused() -> None:
    env = gym.make("carfollow/Random-v0")
    obs, _ = env.reset(seed=0)
    policy = carfollow.MPCPolicy(env)
    with pytest.raises(ValueError, match="state"):
        policy.predict(obs, state=np.full((1, carfollow._core.MPC_STATE_LEN), np.nan))
