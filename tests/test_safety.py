"""The safety filter and the safety cost: full drive behind the filter never collides on the
held-out nominal episodes (and does without it), the filter only ever lowers the torque, the
cost follows its definition, and bad input is refused naming the field."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import carfollow
from carfollow.wrappers import SafetyCost, SafetyFilter, safety_cost

#: The benchmark's held-out Random-v0 seeds (the first five) and the paper's two maneuvers.
EPISODES = [("carfollow/Random-v0", s) for s in range(10000, 10005)] + [
    ("carfollow/LaneChange-v0", 0),
    ("carfollow/StopAndGo-v0", 0),
]


def _full_drive(env: gym.Env[Any, Any], seed: int) -> tuple[str | None, list[dict[str, Any]]]:
    """Full torque at every step, steering as the reference steers; the end and every info."""
    steer = carfollow.SlidingModePolicy(env)
    obs, _ = env.reset(seed=seed)
    infos = []
    while True:
        action = np.array([1.0, steer.predict(obs)[0][1]], np.float32)
        obs, _, terminated, truncated, info = env.step(action)
        infos.append(info)
        if terminated or truncated:
            return info["termination_reason"], infos


def test_full_drive_behind_the_filter_never_collides() -> None:
    unfiltered = [_full_drive(gym.make(env_id), seed)[0] for env_id, seed in EPISODES]
    assert unfiltered.count("collision") == len(EPISODES), unfiltered
    for env_id, seed in EPISODES:
        reason, infos = _full_drive(SafetyFilter(gym.make(env_id)), seed)
        assert reason is None, (env_id, seed, reason)
        assert any(i["filter_active"] for i in infos)
        assert min(i["gap"] for i in infos) > 0.5


def test_the_filter_lowers_only_the_torque_and_reports_it() -> None:
    env = SafetyFilter(gym.make("carfollow/Random-v0"))
    _, infos = _full_drive(env, 10000)
    for i in infos:
        c = i["correction"]
        assert c[0] <= 0.0 and c[1] == 0.0
        assert (c[0] < 0.0) == i["filter_active"]
        assert i["cost"] == safety_cost(i) and i["cost"] in (0.0, 1.0)


def test_the_cost_wrapper_counts_violated_margins() -> None:
    env = SafetyCost(gym.make("carfollow/StopAndGo-v0"), min_gap=30.0, ttc=0.0)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(2, np.float32))
    assert info["cost"] == float(info["gap"] < 30.0)
    with pytest.raises(carfollow.ConfigError, match=r"cost\.ttc"):
        SafetyCost(gym.make("carfollow/Random-v0"), ttc=float("nan"))


def test_bad_input_is_refused() -> None:
    with pytest.raises(carfollow.ConfigError, match=r"safety\.gamma = 0"):
        SafetyFilter(gym.make("carfollow/Random-v0"), {"gamma": 0.0})
    with pytest.raises(carfollow.ConfigError, match="gama"):
        SafetyFilter(gym.make("carfollow/Random-v0"), {"gama": 1.0})
    env = SafetyFilter(gym.make("carfollow/Random-v0"))
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(2, np.float32))
    env.reset(seed=0)
    with pytest.raises(carfollow.ActionError, match=r"actions\[0, 0\]"):
        env.step(np.array([np.nan, 0.0], np.float32))


# -- the filter inside the step (the `safety` section) ---------------------------------------


def test_the_filter_in_the_step_keeps_full_drive_from_colliding() -> None:
    # The same barrier as the wrapper, run in Rust inside the step on the follower's own sensors.
    for env_id, seed in EPISODES:
        env = gym.make(env_id, safety={})
        reason, infos = _full_drive(env, seed)
        assert reason is None, (env_id, seed, reason)
        active = [i for i in infos if i["filter_active"]]
        assert active and min(i["gap"] for i in infos) > 0.5
        # It only ever lowers the torque, and says by how much.
        assert all(i["filter_correction"] < 0.0 for i in active)
        assert all(i["filter_correction"] == 0.0 for i in infos if not i["filter_active"])


def test_the_agent_observes_the_filtered_action_and_the_default_has_no_filter() -> None:
    env = gym.make("carfollow/StopAndGo-v0", safety={"min_gap": 30.0})
    obs, _ = env.reset(seed=0)
    names = [f[0] for f in env.unwrapped.features]
    for _ in range(200):
        obs, _, _, _, info = env.step(np.array([1.0, 0.0], np.float32))
        # The previous action the observation holds is what the car was sent.
        assert obs[names.index("last_torque")] == pytest.approx(1.0 + info["filter_correction"], abs=1e-6)
    assert info["filter_active"] == 1.0
    plain = gym.make("carfollow/StopAndGo-v0")
    plain.reset(seed=0)
    for _ in range(200):
        _, _, _, _, info = plain.step(np.array([1.0, 0.0], np.float32))
        assert info["filter_active"] == 0.0 and info["filter_correction"] == 0.0


def test_the_filter_in_the_step_runs_in_the_vector_env_and_platoons() -> None:
    # The held-out Random-v0 seeds in one native batch: full drive never collides behind it.
    seeds = list(range(10000, 10020))
    vec = carfollow.CarFollowVectorEnv(len(seeds), scenario="random", safety={})
    steer = carfollow.SlidingModePolicy(vec)
    obs, _ = vec.reset(seed=seeds)
    ended = np.zeros(len(seeds), bool)
    reasons: list[Any] = [None] * len(seeds)
    while not ended.all():
        actions = np.column_stack([np.ones(len(seeds)), steer.predict(obs)[0][:, 1]]).astype(np.float32)
        obs, _, terminated, truncated, info = vec.step(actions)
        for k in np.flatnonzero((terminated | truncated) & ~ended):
            reasons[k] = info["termination_reason"][k]
        ended |= terminated | truncated
    assert "collision" not in reasons, reasons
    # In a platoon it filters the agent's follower only.
    env = gym.make("carfollow/Platoon-v0", safety={"min_gap": 40.0})
    env.reset(seed=0)
    for _ in range(100):
        _, _, _, _, info = env.step(np.array([1.0, 0.0], np.float32))
    assert info["filter_active"] == 1.0


def test_bad_safety_sections_are_refused() -> None:
    with pytest.raises(carfollow.ConfigError, match=r"safety\.gamma = 0 is out of range; allowed: \(0, 100\]"):
        gym.make("carfollow/Random-v0", safety={"gamma": 0.0})
    with pytest.raises(carfollow.ConfigError, match="gama"):
        gym.make("carfollow/Random-v0", safety={"gama": 1.0})
    with pytest.raises(carfollow.ConfigError, match=r"platoon\.agent_index.*safety filter"):
        gym.make("carfollow/Random-v0", safety={}, platoon={"followers": 3, "agent_index": 0})


# -- the lane barrier (`safety.lane`) ---------------------------------------------------------


def _play(env: gym.Env[Any, Any], seed: int, full_drive: bool) -> str | None:
    """Uniform random actions from the action space (seeded), or full drive with uniform random
    steering; the end."""
    env.reset(seed=seed)
    env.action_space.seed(seed)
    while True:
        action = env.action_space.sample()
        if full_drive:
            action[0] = 1.0
        _, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return info["termination_reason"]


def test_random_policies_with_both_barriers_never_collide_nor_leave_the_road() -> None:
    # Refereed on the exact position across the road (`termination.exact_road`): the default's
    # first-order one can call a car off the road where the leader changes lanes at a long gap.
    exact = {"exact_road": True}
    for full_drive in (False, True):
        gap_only = [_play(gym.make(e, safety={}, termination=exact), s, full_drive) for e, s in EPISODES]
        # Random actions leave the road in 4 of the 7, full drive with random steering in all.
        assert gap_only.count("off_road") >= (len(EPISODES) if full_drive else 4), gap_only
        for env_id, seed in EPISODES:
            env = gym.make(env_id, safety={"lane": {}}, termination=exact)
            reason = _play(env, seed, full_drive)
            # Random torque averages to coasting: the leader may be lost, never hit or left.
            assert reason in (None, "lost_leader") and (reason is None or not full_drive), (env_id, seed, reason)


def test_the_lane_barrier_changes_only_the_steering_and_runs_in_the_batch() -> None:
    seeds = list(range(10000, 10008))
    vec = carfollow.CarFollowVectorEnv(
        len(seeds), scenario="random", safety={"lane": {"camera": {"offset_noise": 0.1}}}
    )
    vec.reset(seed=seeds)
    hard_left = np.tile(np.array([0.5, 1.0], np.float32), (len(seeds), 1))
    steered = []
    for _ in range(300):
        _, _, terminated, _, info = vec.step(hard_left)
        assert not terminated.any(), info["termination_reason"]
        assert np.all(info["filter_correction"] <= 0.0)
        steered.append(info["steering"])
    # The barrier steers back from the left edge well before full lock holds the car there.
    assert np.max(steered[-1]) < 0.05 and info["filter_active"].all()
    one = gym.make("carfollow/Random-v0", safety={"lane": {"camera": {"offset_noise": 0.1}}})
    one.reset(seed=seeds[3])
    for _ in range(300):
        _, _, _, _, single = one.step(hard_left[0])
    assert single["steering"] == info["steering"][3] and single["road_lateral"] == info["road_lateral"][3]


def test_bad_lane_barrier_sections_are_refused() -> None:
    with pytest.raises(carfollow.ConfigError, match=r"safety\.lane\.margin = -1 is out of range; allowed: \[0, 5\]"):
        gym.make("carfollow/Random-v0", safety={"lane": {"margin": -1.0}})
    with pytest.raises(carfollow.ConfigError, match=r"safety\.lane\.camera\.offset_noise"):
        gym.make("carfollow/Random-v0", safety={"lane": {"camera": {"offset_noise": float("nan")}}})
    with pytest.raises(carfollow.ConfigError, match="margn"):
        gym.make("carfollow/Random-v0", safety={"lane": {"margn": 1.0}})
    # The wrapper reads the observation, which holds no lane camera: it says where the barrier is.
    with pytest.raises(carfollow.ConfigError, match=r"safety\.lane: .*pass safety=\{'lane'"):
        SafetyFilter(gym.make("carfollow/Random-v0"), {"lane": {}})
