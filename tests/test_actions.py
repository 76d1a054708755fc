"""The agent's action and observation options through every Python interface: residual policies on
a base controller that runs in Rust, the rate mode, observed actuators and observers; the training
presets and the split of a model's env kwargs into the agent's and the world's."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import carfollow
from carfollow.errors import ConfigError
from carfollow.evaluation import split_agent
from carfollow.sb3 import CarFollowSB3VecEnv
from carfollow.training import activation, defaults, make_model, parse_value, schedule

RESIDUAL = {"base": "smc", "scale": 0.4}
LAGS = {"torque_lag": 0.3, "dead_time": 0.05, "observed": True}
EXTRAS = ["applied_torque", "applied_steering", "dead_time_torque", "dead_time_steering"]
RESIDUAL_EXTRAS = ["base_torque", "base_steering", "residual_torque", "residual_steering"]
OBSERVER_EXTRAS = ["lateral_offset_est", "relative_heading_est"]
OBSERVED = {"observed": True}


def names(env: object) -> list[str]:
    return [f[0] for f in env.unwrapped.features]  # type: ignore[attr-defined]


def test_extras_extend_the_observation_in_a_documented_order() -> None:
    env = gym.make("carfollow/Random-v0", residual=RESIDUAL, actuators=LAGS)
    assert names(env)[17:] == EXTRAS + RESIDUAL_EXTRAS
    assert env.observation_space.shape == (25,)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (25,) and env.observation_space.contains(obs)
    assert [f[0] for f in carfollow.features({"observation": "measured", "residual": RESIDUAL})][10:] == RESIDUAL_EXTRAS
    # The observers' signal estimates come last.
    env = gym.make("carfollow/Random-v0", residual=RESIDUAL, actuators=LAGS, observer=OBSERVED)
    assert names(env)[17:] == EXTRAS + RESIDUAL_EXTRAS + OBSERVER_EXTRAS
    obs, _ = env.reset(seed=0)
    assert obs.shape == (27,) and env.observation_space.contains(obs)
    assert [f[0] for f in carfollow.features({"observer": OBSERVED})][17:] == OBSERVER_EXTRAS
    # The default observation is unchanged.
    assert len(carfollow.features("estimated")) == 17
    assert gym.make("carfollow/Random-v0").observation_space.shape == (17,)


def test_a_zero_residual_drives_like_its_base_and_reports_it() -> None:
    env = gym.make("carfollow/StopAndGo-v0", residual=RESIDUAL)
    ref = gym.make("carfollow/StopAndGo-v0")
    policy = carfollow.SlidingModePolicy(ref)
    obs, _ = env.reset(seed=1)
    r_obs, _ = ref.reset(seed=1)
    for _ in range(400):
        preview = obs[17:19].copy()
        obs, r, term, trunc, info = env.step(np.zeros(2, np.float32))
        action, _ = policy.predict(r_obs)
        r_obs, r_ref, *_ = ref.step(action)
        # The base's action, previewed in the observation, is the one applied.
        np.testing.assert_allclose([info["base_torque"], info["base_steering"]], preview, atol=1e-6)
        # The reference in Python reads float32 observations; the base in Rust the exact input.
        assert abs(info["gap"] - ref.unwrapped._core.info()["gap"]) < 0.05
        assert not term
    assert "base_torque" in carfollow.INFO_FIELDS


@pytest.mark.parametrize(
    ("residual", "observer"),
    [({"base": "pd", "scale": 0.3}, {}), ({"base": "smc", "scale": 0.5, "steering_scale": 0.1}, OBSERVED)],
)
def test_vector_and_sb3_envs_match_the_single_env(residual: dict[str, object], observer: dict[str, bool]) -> None:
    kwargs = {"residual": residual, "action": {"mode": "rate"}, "actuators": LAGS, "observer": observer}
    single = carfollow.make("carfollow/Random-v0", **kwargs)
    vec = gym.make_vec("carfollow/Random-v0", num_envs=3, vectorization_mode="vector_entry_point", **kwargs)
    sb3 = CarFollowSB3VecEnv.from_id("carfollow/Random-v0", 3, **kwargs)
    n = 27 if observer else 25
    assert vec.single_observation_space.shape == (n,) and sb3.observation_space.shape == (n,)
    obs, _ = single.reset(seed=5)
    v_obs, _ = vec.reset(seed=5)
    sb3.seed(5)
    s_obs = sb3.reset()
    np.testing.assert_array_equal(obs, v_obs[0])
    np.testing.assert_array_equal(obs, s_obs[0])
    rng = np.random.default_rng(0)
    for _ in range(200):
        a = rng.uniform(-1, 1, (3, 2)).astype(np.float32)
        obs, r, _, _, info = single.step(a[0])
        v_obs, v_r, _, _, v_info = vec.step(a)
        s_obs, s_r, _, _ = sb3.step(a)
        np.testing.assert_array_equal(obs, v_obs[0])
        np.testing.assert_array_equal(obs, s_obs[0])
        assert r == v_r[0] and np.float32(r) == s_r[0]  # SB3's rewards are float32
        assert info["base_torque"] == v_info["base_torque"][0]


def test_a_zero_steering_scale_leaves_the_steering_to_the_base_in_the_batch() -> None:
    # Torque-only residual: two envs of one native batch on the same seed, one agent steering at
    # random and one not, drive the same car; only the observed own action tells them apart.
    kwargs = {"residual": {"base": "smc", "scale": 0.5, "steering_scale": 0.0}, "actuators": LAGS}
    vec = gym.make_vec("carfollow/Random-v0", num_envs=2, vectorization_mode="vector_entry_point", **kwargs)
    obs, _ = vec.reset(seed=[7, 7])
    own = names(vec)
    keep = [i for i, n in enumerate(own) if n != "residual_steering"]
    rng = np.random.default_rng(1)
    for _ in range(150):
        torque = rng.uniform(-1, 1)
        a = np.array([[torque, rng.choice([-1.0, 1.0])], [torque, 0.0]], np.float32)
        obs, _, _, _, info = vec.step(a)
        np.testing.assert_array_equal(obs[0, keep], obs[1, keep])
        assert info["steering"][0] == info["steering"][1] and info["torque"][0] == info["torque"][1]
    assert obs[0, own.index("residual_steering")] != 0.0


def test_platoon_agents_act_on_a_residual() -> None:
    env = carfollow.make("carfollow/Platoon-v0", residual=RESIDUAL, actuators=LAGS)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (25,)
    for _ in range(50):
        obs, *_ = env.step(np.zeros(2, np.float32))
    assert np.isfinite(obs).all()
    par = carfollow.platoon_env(3, residual=RESIDUAL, observer=OBSERVED)
    obs, _ = par.reset(seed=0)
    assert all(o.shape == (23,) for o in obs.values())
    out = par.step({a: np.zeros(2, np.float32) for a in par.agents})
    assert all(np.isfinite(o).all() for o in out[0].values())


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"residual": {"base": "smc", "scale": 3}}, "residual.scale = 3 is out of range; allowed: (0, 2]"),
        ({"residual": {"base": "mpc"}}, "residual.base"),
        (
            {"residual": {"base": "smc", "steering_scale": 2.5}},
            "residual.steering_scale = 2.5 is out of range; allowed: [0, 2]",
        ),
        ({"residual": {"scale": 0.5}}, "residual"),
        (
            {"action": {"mode": "rate", "steering_rate": 0}},
            "action.steering_rate = 0 is out of range; allowed: (0, 1000]",
        ),
        ({"action": {"mode": "jerk"}}, "action.mode"),
        ({"actuators": {"observed": "yes"}}, "actuators.observed"),
        ({"observer": {"observed": 1}}, "observer.observed"),
    ],
)
def test_bad_action_options_name_the_field(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
        gym.make("carfollow/Random-v0", **kwargs)


def test_a_platoon_without_an_agent_refuses_a_residual() -> None:
    with pytest.raises(ConfigError, match="residual.base: a residual adds to an agent's action, and no agent drives"):
        carfollow.features({"platoon": {"followers": 3, "agent_index": 0}, "residual": RESIDUAL})


def test_a_models_env_kwargs_split_into_the_agents_and_the_worlds() -> None:
    trained = {
        "timing": {"control_hz": 20},
        "residual": RESIDUAL,
        "action": {"mode": "rate"},
        "actuators": {"torque_lag": 0.2, "observed": True},
        "observer": {"observed": True, "dyr": {"gain": 6.0}},
        "randomize": {"mass": [1300, 2000]},
    }
    agent, world = split_agent(trained)
    assert agent == {
        "timing": {"control_hz": 20},
        "residual": RESIDUAL,
        "action": {"mode": "rate"},
        "actuators": {"observed": True},
        "observer": {"observed": True},
    }
    assert world == {
        "actuators": {"torque_lag": 0.2},
        "observer": {"dyr": {"gain": 6.0}},
        "randomize": {"mass": [1300, 2000]},
    }


def test_the_fast_presets_and_their_errors() -> None:
    s = defaults("ppo", preset="fast")
    assert s["n_envs"] == 128 and s["hyperparameters"]["batch_size"] == 2048
    assert s["hyperparameters"]["policy_kwargs"]["net_arch"] == {"pi": [64, 64], "vf": [64, 64]}
    assert s["hyperparameters"]["gamma"] == defaults("ppo")["hyperparameters"]["gamma"]
    # The variants change the networks only, and keep the rest of the policy's arguments.
    for name, arch in (
        ("fast_wide", {"pi": [128, 128], "vf": [128, 128]}),
        ("fast_critic", {"pi": [64, 64], "vf": [128, 128]}),
    ):
        hp = defaults("ppo", preset=name)["hyperparameters"]
        assert hp["policy_kwargs"] == {**s["hyperparameters"]["policy_kwargs"], "net_arch": arch}, name
        assert {k: v for k, v in hp.items() if k != "policy_kwargs"} == {
            k: v for k, v in s["hyperparameters"].items() if k != "policy_kwargs"
        }, name
    with pytest.raises(ConfigError, match="preset = 'turbo' for ppo; allowed: fast, fast_wide, fast_critic"):
        defaults("ppo", preset="turbo")


def test_learning_rate_schedules_decay_linearly_and_bad_ones_are_refused() -> None:
    s = defaults("ppo", preset="fast")
    s["n_envs"], s["hyperparameters"]["learning_rate"] = 2, parse_value("lin_1e-3")
    model = make_model(s, CarFollowSB3VecEnv.from_id(s["env"], 2, **s["env_kwargs"]), seed=0, tensorboard=None)
    assert [model.lr_schedule(p) for p in (1.0, 0.5, 0.0)] == pytest.approx([1e-3, 5e-4, 0.0])
    assert schedule("clip_range", 0.2) == 0.2
    for bad in ("lin_fast", "lin_-1e-3", "lin_nan", "cosine"):
        with pytest.raises(ConfigError, match=rf"learning_rate = '{bad}'; allowed: a number > 0, or 'lin_X'"):
            schedule("learning_rate", bad)


def test_activations_are_taken_by_name_and_unknown_ones_are_refused() -> None:
    import torch.nn as nn

    s = defaults("ppo", preset="fast")
    s["n_envs"] = 2
    s["hyperparameters"]["policy_kwargs"] = parse_value("{net_arch: [8], activation_fn: relu}")
    model = make_model(s, CarFollowSB3VecEnv.from_id(s["env"], 2, **s["env_kwargs"]), seed=0, tensorboard=None)
    assert model.policy.activation_fn is nn.ReLU
    assert any(isinstance(m, nn.ReLU) for m in model.policy.mlp_extractor.modules())
    assert s["hyperparameters"]["policy_kwargs"]["activation_fn"] == "relu"  # the run's record keeps the name
    assert activation(nn.Tanh) is nn.Tanh
    with pytest.raises(ConfigError, match="policy_kwargs.activation_fn = 'sigmoid'; allowed: tanh, relu, elu"):
        activation("sigmoid")


def test_learning_leaves_nothing_in_the_temporary_directory(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import tempfile

    # torch 2.15 makes its compile cache's folder in the temporary directory when torch._dynamo
    # is first imported, which building the first Adam optimizer does: imported here, so that
    # only what the training itself leaves is in tmp_path, whatever ran before in this process.
    import torch._dynamo  # noqa: F401

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    s = defaults("ppo", preset="fast")
    s["hyperparameters"].update(n_steps=16, batch_size=32, n_epochs=1, policy_kwargs={"net_arch": [8]})
    model = make_model(s, CarFollowSB3VecEnv.from_id(s["env"], 2, **s["env_kwargs"]), seed=0, tensorboard=None)
    model.learn(total_timesteps=64)
    model.learn(total_timesteps=32, reset_num_timesteps=False)
    assert model.num_timesteps == 96
    assert "train/policy_gradient_loss" in model.logger.name_to_value  # still recorded
    assert list(tmp_path.iterdir()) == []  # SB3's own logger makes a folder here


def test_held_out_conditions_lie_outside_the_suite_and_the_randomisation() -> None:
    from carfollow.benchmark import conditions_named
    from carfollow.conditions import CONDITIONS, DOMAIN_RANDOMIZATION, UNSEEN

    assert not set(UNSEEN) & set(CONDITIONS)
    assert conditions_named(["unseen"]) == list(UNSEEN)
    assert conditions_named(None) == list(CONDITIONS)
    with pytest.raises(ConfigError, match="unknown conditions \\['moon'\\].*'unseen'"):
        conditions_named(["moon"])
    dr = DOMAIN_RANDOMIZATION["randomize"]
    s = {name: c.sections for name, c in UNSEEN.items()}
    assert s["lag_0.5s"]["actuators"]["torque_lag"] > dr["torque_lag"][1]
    assert s["lag_0.5s"]["actuators"]["dead_time"] > dr["dead_time"][1]
    assert s["heavy_2400kg"]["vehicle"]["mass"] > dr["mass"][1] and s["light_1100kg"]["vehicle"]["mass"] < dr["mass"][0]
    assert s["delay_150ms"]["sensors"]["lidar"]["delay"] > dr["sensor_delay"][1]
    assert s["slow_steering"]["actuators"]["steering_rate_max"] < dr["steering_rate_max"][0]
    noisy = DOMAIN_RANDOMIZATION["sensors"]["lidar"]["noise_std"] * dr["sensor_noise_scale"][1]
    assert s["noise_x2"]["sensors"]["lidar"]["noise_std"] > noisy
    for c in UNSEEN.values():  # each is a valid world
        carfollow.make("carfollow/Random-v0", **dict(c.sections)).reset(seed=0)


def test_shifted_conditions_play_other_episodes_and_sensors_than_any_training() -> None:
    from carfollow._core import default_config
    from carfollow.benchmark import conditions_named
    from carfollow.conditions import CONDITIONS, DOMAIN_RANDOMIZATION, HELD_OUT, NOISY_SENSORS, SHIFTED, UNSEEN

    assert not set(SHIFTED) & (set(CONDITIONS) | set(UNSEEN))
    assert conditions_named(["shifted"]) == list(SHIFTED)
    assert conditions_named(["unseen", "shifted", "nominal"]) == [*UNSEEN, *SHIFTED, "nominal"]
    assert list(HELD_OUT) == ["unseen", "shifted"]
    with pytest.raises(ConfigError, match="held-out group: 'unseen', 'shifted'"):
        conditions_named(["shifted_a_bit"])
    # The episodes: every changed bound of the generator leaves the training's (its defaults).
    trained = default_config()["random"]
    s = {name: c.sections for name, c in SHIFTED.items()}
    fast = s["highway_36ms"]["random"]
    assert fast["initial_speed"][1] > trained["initial_speed"][1] and fast["speed"][1] > trained["speed"][1]
    assert s["hard_brakes"]["random"]["hard_brake"][0] > trained["hard_brake"][1]
    assert s["hard_brakes"]["random"]["speed_event_weights"][2] > trained["speed_event_weights"][2]
    curves = s["tight_curves"]["random"]
    assert curves["curve_heading_max"] > trained["curve_heading_max"]
    assert curves["lateral_accel_max"] > trained["lateral_accel_max"]
    # The sensors: no randomisation loses readings or slows a channel.
    assert DOMAIN_RANDOMIZATION["sensors"] == NOISY_SENSORS and not any("dropout" in v for v in NOISY_SENSORS.values())
    sensor_draws = {k for k in DOMAIN_RANDOMIZATION["randomize"] if "sensor" in k}
    assert sensor_draws == {"sensor_noise_scale", "sensor_delay", "ideal_sensors"}
    for ch, v in NOISY_SENSORS.items():
        assert s["dropout_20pct"]["sensors"][ch] == {**v, "dropout": 0.2}
        assert s["slow_sensors"]["sensors"][ch]["rate_hz"] == v["rate_hz"] / 2
    worn = s["worn_tires"]
    assert worn["vehicle"]["cornering_front"] < DOMAIN_RANDOMIZATION["randomize"]["cornering_front"][0]
    assert worn["controller"]["model"]["cornering_front"] == default_config()["vehicle"]["cornering_front"]
    # Refereed on the exact position across the road, where the suite keeps its version's referee.
    assert all(c.sections["termination"] == {"exact_road": True} for c in SHIFTED.values())
    assert not any("termination" in c.sections for c in (*CONDITIONS.values(), *UNSEEN.values()))
    nominal = carfollow.make("carfollow/Random-v0").reset(seed=10_000)[0]
    for name, c in SHIFTED.items():  # each is a valid world, and it changes the episode or the world
        shifted = carfollow.make("carfollow/Random-v0", **dict(c.sections)).reset(seed=10_000)[0]
        assert name == "worn_tires" or not np.array_equal(shifted, nominal), name


def test_validation_conditions_are_neither_the_suites_nor_the_held_out_ones() -> None:
    from carfollow.conditions import ALL_CONDITIONS, CONDITIONS, DOMAIN_RANDOMIZATION, VALIDATION
    from carfollow.evaluation import SEED0, VALIDATION_SEED0
    from carfollow.training import EVAL_SEED

    # The nominal world is the one condition shared; every other world is a new one.
    others = {name: c.sections for name, c in ALL_CONDITIONS.items() if name != "nominal"}
    assert VALIDATION["nominal"] is CONDITIONS["nominal"]
    for name, c in VALIDATION.items():
        assert name == "nominal" or dict(c.sections) not in others.values(), name
    # Their magnitudes lie inside the randomisation's ranges (which the held-out ones leave).
    dr = DOMAIN_RANDOMIZATION["randomize"]
    s = {name: c.sections for name, c in VALIDATION.items()}
    assert dr["torque_lag"][0] < s["lag_0.2s"]["actuators"]["torque_lag"] < dr["torque_lag"][1]
    assert dr["mass"][0] < s["mass_1800kg"]["vehicle"]["mass"] < dr["mass"][1]
    assert dr["sensor_delay"][0] < s["delay_50ms"]["sensors"]["lidar"]["delay"] < dr["sensor_delay"][1]
    noisy = DOMAIN_RANDOMIZATION["sensors"]["lidar"]["noise_std"]
    assert s["noise_1.25x"]["sensors"]["lidar"]["noise_std"] == pytest.approx(1.25 * noisy)
    # Their episodes are neither the benchmark's nor the training's periodic evaluation's.
    assert VALIDATION_SEED0 >= max(SEED0, EVAL_SEED) + 10_000
    for c in VALIDATION.values():  # each is a valid world
        carfollow.make("carfollow/Random-v0", **dict(c.sections)).reset(seed=VALIDATION_SEED0)
