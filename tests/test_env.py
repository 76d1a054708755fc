"""The single environment: Gymnasium and SB3 conformance, the API's contracts, rendering,
copying and pickling, registration."""

from __future__ import annotations

import copy
import pathlib
import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import carfollow


def test_gymnasium_and_sb3_checkers_pass_without_warnings(env_id: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(env_id).unwrapped)
        sb3_check_env(gym.make(env_id), warn=True)
        for mode in ("measured", "full"):
            check_env(gym.make(env_id, observation=mode).unwrapped)


def test_step_returns_python_types_and_documented_info(env_id: str) -> None:
    env = gym.make(env_id)
    obs, info = env.reset(seed=1)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    for key in ["gap", "desired_gap", "spacing_error", "time_headway", "ttc", "accel", "jerk", "lateral_offset",
                "relative_heading", "torque", "steering", "dxr_dot_true", "dxr_dot_est", "dyr_dot_true", "dyr_dot_est",
                "psi_r_dot_true", "psi_r_dot_est", "yaw_rate_leader_true", "yaw_rate_leader_est", "dxr_dot_error",
                "dyr_dot_error", "psi_r_dot_error", "yaw_rate_leader_error"]:  # fmt: skip
        assert isinstance(info[key], float), key
    assert info["dxr_dot_error"] == pytest.approx(info["dxr_dot_est"] - info["dxr_dot_true"])
    assert set(info["reward_terms"]) == set(carfollow.REWARD_TERMS)
    assert sum(info["reward_terms"].values()) == pytest.approx(reward)
    assert info["termination_reason"] is None


def test_info_reports_the_leaders_acceleration_of_its_speed_profile() -> None:
    # Stop and go: 36 to 60 km/h in the first 10 s, 60 to 0 km/h from 14 s to 22.33 s.
    env = gym.make("carfollow/StopAndGo-v0")
    policy = carfollow.SlidingModePolicy(env)
    obs, _ = env.reset(seed=0)
    seen = {}
    for _ in range(1800):
        obs, _, _, _, info = env.step(policy.predict(obs)[0])
        seen[round(info["t"], 2)] = info["accel_leader"]
    assert seen[5.0] == pytest.approx((60 - 36) / 3.6 / 10, rel=1e-12)
    assert seen[12.0] == 0.0
    assert seen[17.0] == pytest.approx(-60 / 3.6 / 8.33, rel=1e-12)


def test_same_seed_same_numbers(env_id: str) -> None:
    def rollout(seed: int) -> list[np.ndarray]:
        env = gym.make(env_id, sensors={"lidar": {"noise_std": 0.05}})
        env.action_space.seed(seed)
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for _ in range(300):
            obs, *_ = env.step(env.action_space.sample() * 0.2)
            out.append(obs)
        return out

    a, b = rollout(3), rollout(3)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(a, rollout(4), strict=True))


def test_random_scenario_changes_every_reset_and_follows_the_seed() -> None:
    env = gym.make("carfollow/Random-v0")
    gaps = [env.reset(seed=5)[1]["gap"], env.reset()[1]["gap"], env.reset()[1]["gap"]]
    assert len(set(gaps)) == 3
    assert [env.reset(seed=5)[1]["gap"], env.reset()[1]["gap"], env.reset()[1]["gap"]] == gaps


def test_actions_are_clipped_and_bad_actions_change_nothing() -> None:
    env = gym.make("carfollow/LaneChange-v0")
    env.reset(seed=0)
    before = env.unwrapped.get_state()
    for bad, err in [
        ([np.nan, 0.0], carfollow.ActionError),
        ([0.0, np.inf], carfollow.ActionError),
        ([0.0], carfollow.ShapeError),
        ([[0.0, 0.0]], carfollow.ShapeError),
        (np.array(["a", "b"]), TypeError),
        (np.array([True, False]), TypeError),
    ]:
        with pytest.raises(err):
            env.step(bad)
    assert env.unwrapped.get_state() == before
    with pytest.raises(ValueError, match=r"action\[0\] \(torque\) must be finite, got NaN"):
        env.step([np.nan, 0.0])
    # Clipping: 5 acts as 1.
    a = gym.make("carfollow/LaneChange-v0")
    b = gym.make("carfollow/LaneChange-v0")
    a.reset(seed=0), b.reset(seed=0)
    assert np.array_equal(a.step([5.0, -7.0])[0], b.step([1.0, -1.0])[0])


def test_terminations_carry_their_reason() -> None:
    env = gym.make("carfollow/LaneChange-v0")
    env.reset(seed=0)
    for _ in range(2000):
        _, reward, terminated, truncated, info = env.step([1.0, 0.0])
        if terminated:
            break
    assert terminated and info["termination_reason"] == "collision" and info["gap"] <= 0
    assert info["reward_terms"]["penalty"] == -20.0
    env.reset(seed=0)
    for _ in range(2000):
        _, _, terminated, _, info = env.step([0.0, 1.0])
        if terminated:
            break
    assert info["termination_reason"] in {"off_road", "spin_out"}


def test_truncation_at_the_scenario_end_through_the_registration() -> None:
    env = gym.make("carfollow/LaneChange-v0")
    assert env.spec is not None and env.spec.max_episode_steps == 2000
    assert gym.spec("carfollow/StopAndGo-v0").max_episode_steps == 8000
    assert gym.spec("carfollow/Random-v0").max_episode_steps == 6000
    policy = carfollow.SlidingModePolicy(env)
    obs, _ = env.reset(seed=0)
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(policy.predict(obs)[0])
        steps += 1
    assert (steps, terminated, truncated) == (2000, False, True) and info["t"] == pytest.approx(20.0)


def test_carfollow_make_sets_the_time_limit_of_the_configured_episode() -> None:
    env = carfollow.make("carfollow/LaneChange-v0", timing={"control_hz": 200, "physics_hz": 1000})
    assert env.spec is not None and env.spec.max_episode_steps == 4000
    env = carfollow.make("carfollow/Random-v0", random={"duration": 90})
    assert env.spec is not None and env.spec.max_episode_steps == 9000
    env = carfollow.make("carfollow/Random-v0", max_episode_steps=10)
    assert env.spec is not None and env.spec.max_episode_steps == 10


def test_config_is_effective_and_kwargs_reach_the_core() -> None:
    env = gym.make("carfollow/Random-v0", vehicle={"mass": 1800}, timing={"control_hz": 50}, observation="measured")
    cfg = env.unwrapped.config
    assert cfg["vehicle"]["mass"] == 1800 and cfg["timing"]["control_hz"] == 50 and cfg["scenario"] == "random"
    assert env.observation_space.shape == (10,) and env.metadata["render_fps"] == 50
    with pytest.raises(carfollow.ConfigError, match="vehicle.mass"):
        gym.make("carfollow/Random-v0", vehicle={"mass": 0})
    with pytest.raises(TypeError, match="vehicl"):
        gym.make("carfollow/Random-v0", vehicl={"mass": 1})
    with pytest.raises(carfollow.ConfigError, match="render_mode"), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gymnasium's own notice about the unknown mode
        gym.make("carfollow/Random-v0", render_mode="ascii")


def test_rgb_array_rendering_and_record_video(tmp_path: pathlib.Path) -> None:
    env = gym.make("carfollow/LaneChange-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 4, "the frame shows something"
    env.step([0.0, 0.0])
    for _ in range(100):
        env.step([0.0, 0.0])
    assert not np.array_equal(frame, env.render()), "the view follows the cars"
    folder = tmp_path / "videos"
    video = gym.wrappers.RecordVideo(
        gym.make("carfollow/LaneChange-v0", render_mode="rgb_array"), str(folder), episode_trigger=lambda e: True
    )
    video.reset(seed=0)
    for _ in range(30):
        video.step([0.0, 0.0])
    video.close()
    files = list(folder.glob("*.mp4"))
    assert files and files[0].stat().st_size > 1000


def test_human_rendering_returns_none_headless() -> None:
    env = gym.make("carfollow/LaneChange-v0", render_mode="human")
    env.reset(seed=0)
    assert env.render() is None
    env.close()


def test_deepcopy_and_pickle_continue_bit_for_bit() -> None:
    env = gym.make("carfollow/Random-v0", sensors={"camera": {"noise_std": 0.02}}).unwrapped
    env.reset(seed=11)
    for _ in range(50):
        env.step([0.1, 0.0])
    clones = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    ref = [env.step([0.05, 0.01]) for _ in range(100)]
    for c in clones:
        got = [c.step([0.05, 0.01]) for _ in range(100)]
        assert all(np.array_equal(x[0], y[0]) and x[1] == y[1] for x, y in zip(ref, got, strict=True))
    # And the next episodes draw the same scenarios: np_random travelled too.
    assert env.reset()[1]["gap"] == clones[0].reset()[1]["gap"]


def test_subproc_and_async_vector_envs_work() -> None:
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    # Workers are fresh interpreters: "module:id" imports carfollow (and its registrations) there.
    sub = make_vec_env("carfollow:carfollow/LaneChange-v0", n_envs=2, vec_env_cls=SubprocVecEnv, seed=0)
    obs = sub.reset()
    obs, rewards, dones, _ = sub.step(np.zeros((2, 2), np.float32))
    assert obs.shape == (2, 17) and rewards.shape == (2,)
    sub.close()
    av = gym.make_vec("carfollow:carfollow/StopAndGo-v0", num_envs=2, vectorization_mode="async")
    obs, _ = av.reset(seed=0)
    obs, *_ = av.step(np.zeros((2, 2), np.float32))
    assert obs.shape == (2, 17)
    av.close()


def test_registration_is_idempotent_and_works_in_a_fresh_process() -> None:
    carfollow.register_envs()
    carfollow.register_envs()
    code = "import gymnasium as gym; e = gym.make('carfollow:carfollow/Random-v0'); print(e.reset(seed=0)[0].shape)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "(17,)"
