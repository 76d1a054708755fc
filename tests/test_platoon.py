"""Platoons through the public API: the PettingZoo parallel env (its API and seed tests, the
pair as a platoon of one), ``carfollow/Platoon-v0`` (checkers, vector parity, snapshots,
failures named by follower), the SB3 vector env with a row per follower, string stability
of the shipped controllers, and the errors of bad platoon arguments."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test, parallel_seed_test

import carfollow
from carfollow.sb3 import CarFollowSB3VecEnv

# A straight road with a leader that brakes and accelerates: the string-stability test case.
EXCITATION = dict(scenario="excitation")


def _drive(env: carfollow.PlatoonParallelEnv, seed: int, steps: int, rng_seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(rng_seed)
    obs, _ = env.reset(seed=seed)
    out = [np.stack([obs[a] for a in env.possible_agents])]
    for _ in range(steps):
        if not env.agents:
            break
        actions = {a: rng.uniform(-0.3, 0.3, 2).astype(np.float32) for a in env.agents}
        obs, rewards, *_ = env.step(actions)
        step = [obs[a] for a in env.possible_agents] + [np.array([rewards[a] for a in env.possible_agents])]
        out.append(np.concatenate([np.ravel(x) for x in step]))
    return out


def test_parallel_env_passes_pettingzoo_api_test() -> None:
    parallel_api_test(carfollow.platoon_env(followers=3, **EXCITATION), num_cycles=300)


def test_parallel_env_passes_pettingzoo_seed_test() -> None:
    parallel_seed_test(lambda: carfollow.platoon_env(followers=3, scenario="random"), num_cycles=200)


def test_parallel_env_is_deterministic_and_seeds_episodes() -> None:
    a = _drive(carfollow.platoon_env(followers=4), seed=3, steps=400)
    b = _drive(carfollow.platoon_env(followers=4), seed=3, steps=400)
    c = _drive(carfollow.platoon_env(followers=4), seed=4, steps=400)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0], c[0])


def test_a_platoon_of_one_is_the_pair_bit_for_bit() -> None:
    pair = gym.make("carfollow/Random-v0").unwrapped
    one = carfollow.platoon_env(followers=1, scenario="random")
    obs_p, info_p = pair.reset(seed=11)
    obs_o, info_o = one.reset(seed=11)
    assert np.array_equal(obs_p, obs_o["follower_1"])
    rng = np.random.default_rng(0)
    for _ in range(500):
        a = rng.uniform(-0.5, 0.5, 2).astype(np.float32)
        obs_p, r_p, term_p, _, info_p = pair.step(a)
        obs_o, r_o, term_o, _, info_o = one.step({"follower_1": a})
        assert np.array_equal(obs_p, obs_o["follower_1"])
        assert r_p == r_o["follower_1"]
        assert info_p["gap"] == info_o["follower_1"]["gap"]
        if term_p:
            assert term_o["follower_1"]
            break


def test_parallel_env_state_is_every_followers_privileged_observation() -> None:
    env = carfollow.platoon_env(followers=3, **EXCITATION)
    env.reset(seed=0)
    n_full = len(carfollow.features("full"))
    assert env.state().shape == env.state_space.shape == (3 * n_full,)
    # Each follower's true gap to its predecessor is in its block.
    gaps = env.state().reshape(3, n_full)[:, [f[0] for f in carfollow.features("full")].index("gap")]
    _, infos = env.reset(seed=0)
    scale = carfollow.features("full")[[f[0] for f in carfollow.features("full")].index("gap")][2]
    np.testing.assert_allclose(gaps * scale, [infos[a]["gap"] for a in env.possible_agents], rtol=1e-5)


def test_parallel_env_snapshot_continues_bit_for_bit() -> None:
    env = carfollow.platoon_env(followers=3)
    env.reset(seed=5)
    act = {a: np.array([0.2, 0.0], np.float32) for a in env.possible_agents}
    for _ in range(50):
        env.step(act)
    snap = env.get_state()
    first = [env.step(act)[0]["follower_3"] for _ in range(30)]
    env.set_state(snap)
    again = [env.step(act)[0]["follower_3"] for _ in range(30)]
    assert all(np.array_equal(x, y) for x, y in zip(first, again, strict=True))


def test_platoon_env_passes_gymnasium_checker_and_pickles() -> None:
    env = gym.make("carfollow/Platoon-v0")
    check_env(env.unwrapped, skip_render_check=True)
    env.reset(seed=2)
    for _ in range(20):
        env.step(np.array([0.1, 0.0], np.float32))
    clone = pickle.loads(pickle.dumps(env.unwrapped))
    a, b = env.unwrapped.step(np.zeros(2, np.float32)), clone.step(np.zeros(2, np.float32))
    assert np.array_equal(a[0], b[0]) and a[1] == b[1]
    assert clone.config["platoon"] == env.unwrapped.config["platoon"]


def test_platoon_env_agent_drives_its_follower_and_the_string_reward_counts() -> None:
    env = carfollow.make("carfollow/Platoon-v0", followers=4, agent_index=2, string_weight=1.0, **EXCITATION)
    env.reset(seed=0)
    for _ in range(200):
        _, _, _, _, info = env.step(np.array([0.0, 0.0], np.float32))
    # The primary row is follower 2: its predecessor is follower 1, not the leader.
    assert info["reward_terms"]["string"] != 0.0
    plain = carfollow.make("carfollow/Platoon-v0", followers=4, agent_index=2, string_weight=0.0, **EXCITATION)
    plain.reset(seed=0)
    for _ in range(200):
        _, _, _, _, info0 = plain.step(np.array([0.0, 0.0], np.float32))
    assert info0["reward_terms"]["string"] == 0.0
    assert info["gap"] == info0["gap"]  # the weight changes the reward, not the dynamics


def test_platoon_failure_names_the_follower() -> None:
    # Full throttle into follower 1 from follower 2: a collision, and it is follower 2's.
    env = carfollow.make("carfollow/Platoon-v0", followers=3, agent_index=2, **EXCITATION)
    env.reset(seed=0)
    for _ in range(6000):
        _, _, terminated, truncated, info = env.step(np.array([1.0, 0.0], np.float32))
        if terminated or truncated:
            break
    assert terminated
    assert info["failures"] == {"follower_2": "collision"}
    assert info["termination_reason"] == "collision"


def test_termination_reason_is_the_rows_own_in_the_single_and_the_vector_env() -> None:
    # Follower 3 (the agent) brakes hard; the headway PD behind at 0.3 s runs into it. The episode
    # ends for everyone; the agent's own termination_reason is None in both envs, and failures
    # names the follower whose failure it was.
    kwargs = dict(followers=4, agent_index=3, platoon={"controller": "pd"}, spacing={"time_headway": 0.3})
    env = carfollow.make("carfollow/Platoon-v0", **kwargs)
    venv = carfollow.env.make_vec("carfollow/Platoon-v0", 1, **kwargs)
    env.reset(seed=3)
    venv.reset(seed=3)
    brake = np.array([-1.0, 0.0], np.float32)
    for _ in range(6000):
        _, _, terminated, truncated, info = env.step(brake)
        _, _, v_terminated, v_truncated, v_info = venv.step(brake[None])
        assert (terminated, truncated) == (v_terminated[0], v_truncated[0])
        assert info["termination_reason"] == v_info["termination_reason"][0]
        if terminated or truncated:
            break
    assert terminated and info["termination_reason"] is None
    assert info["failures"] == {"follower_4": "collision"}


def test_platoon_vector_env_matches_single_envs() -> None:
    kwargs = dict(followers=3, agent_index=3)
    venv = gym.make_vec("carfollow/Platoon-v0", num_envs=3, vectorization_mode="vector_entry_point", **kwargs)
    singles = [gym.make("carfollow/Platoon-v0", **kwargs) for _ in range(3)]
    obs_v, _ = venv.reset(seed=20)
    obs_s = [e.reset(seed=20 + i)[0] for i, e in enumerate(singles)]
    np.testing.assert_array_equal(obs_v, np.stack(obs_s))
    rng = np.random.default_rng(1)
    for _ in range(300):
        a = rng.uniform(-0.4, 0.4, (3, 2)).astype(np.float32)
        obs_v, r_v, *_ = venv.step(a)
        outs = [e.step(a[i]) for i, e in enumerate(singles)]
        np.testing.assert_array_equal(obs_v, np.stack([o[0] for o in outs]))
        np.testing.assert_array_equal(r_v, np.array([o[1] for o in outs]))


def test_sb3_vec_env_has_a_row_per_follower_matching_the_parallel_env() -> None:
    venv = CarFollowSB3VecEnv.platoons("carfollow/Random-v0", platoons=2, followers=3)
    assert venv.num_envs == 6
    venv.seed(7)
    obs = venv.reset()
    par = [carfollow.platoon_env(followers=3, scenario="random") for _ in range(2)]
    # SB3 seeds row r with 7 + r; a platoon takes the seed of its first row.
    first = [p.reset(seed=7 + 3 * j)[0] for j, p in enumerate(par)]
    np.testing.assert_array_equal(obs, np.concatenate([np.stack(list(f.values())) for f in first]))
    rng = np.random.default_rng(2)
    for _ in range(200):
        a = rng.uniform(-0.3, 0.3, (6, 2)).astype(np.float32)
        obs, rewards, dones, _ = venv.step(a)
        outs = [p.step({ag: a[3 * j + i] for i, ag in enumerate(p.possible_agents)}) for j, p in enumerate(par)]
        np.testing.assert_array_equal(obs, np.concatenate([np.stack(list(o[0].values())) for o in outs]))
        # SB3 keeps rewards in float32.
        np.testing.assert_array_equal(
            rewards, np.concatenate([np.array(list(o[1].values()), np.float32) for o in outs])
        )
        if dones.any():
            break


def test_sb3_from_platoon_id_is_one_row_per_platoon() -> None:
    venv = CarFollowSB3VecEnv.from_id("carfollow/Platoon-v0", 2)
    assert venv.num_envs == 2
    assert venv.config["platoon"]["followers"] == 4 and venv.config["platoon"]["agent_index"] == 2
    all_rows = CarFollowSB3VecEnv.platoons("carfollow/Platoon-v0", platoons=2, followers=5)
    assert all_rows.num_envs == 10 and all_rows.config["platoon"]["agent_index"] is None


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(followers=0), r"platoon\.followers = 0 is out of range; allowed: \[1, 64\]"),
        (dict(followers=65), r"platoon\.followers = 65 is out of range; allowed: \[1, 64\]"),
        (dict(followers=3, agent_index=4), r"platoon\.agent_index = 4 is out of range; allowed: \[1, followers = 3\]"),
        (dict(followers=3, string_weight=-1.0), r"platoon\.string_weight"),
        (dict(followers=3, platoon={"controller": "mpc"}), r"controller"),
        (dict(followers=3, platoon={"gap": 1.0}), r"platoon\.gap"),
    ],
)
def test_bad_platoon_arguments_name_the_field(kwargs: dict, message: str) -> None:
    with pytest.raises(carfollow.ConfigError, match=message):
        carfollow.make("carfollow/Platoon-v0", **kwargs)


def test_multi_agent_core_rejects_a_single_action() -> None:
    env = carfollow.CarFollowEnv(scenario="excitation", platoon={"followers": 3})
    env.reset(seed=0)
    with pytest.raises(carfollow.StateError, match="one action per follower"):
        env.step(np.zeros(2, np.float32))


def test_parallel_env_rejects_non_finite_actions_naming_the_agent_row() -> None:
    env = carfollow.platoon_env(followers=3, **EXCITATION)
    env.reset(seed=0)
    with pytest.raises(carfollow.ActionError, match=r"action\[1, 0\] \(torque\)"):
        env.step({"follower_2": np.array([np.nan, 0.0])})


# -- string stability ------------------------------------------------------------------------

from carfollow import string_stability  # noqa: E402
from carfollow.cli import main as cli_main  # noqa: E402
from carfollow.cli import parse_set  # noqa: E402


def test_sweep_measures_the_ideal_acc_cascade() -> None:
    # With ideal actuators the sliding-mode controller holds d_i = r + h v_i exactly, so
    # h a_i = v_{i-1} - v_i: each car is the low-pass V_i / V_{i-1} = 1 / (1 + h s).
    h, freqs = 2.0, (0.02, 0.05, 0.2)
    s = string_stability.sweep(3, {"spacing": {"time_headway": h}}, freqs)
    want = [1.0 / abs(1.0 + 2j * np.pi * f * h) for f in freqs]
    for row, w in zip(s["gain"], want, strict=True):
        measured = [g for g in row if g is not None]
        assert measured, "the first follower is always above the floor"
        np.testing.assert_allclose(measured, w, rtol=0.01)
    assert s["string_stable"] and s["sup_gain"] <= 1.0


@pytest.mark.parametrize(
    ("controller", "lag", "headway", "stable"),
    [
        ("smc", 0.0, 0.6, True),  # the ideal cascade is stable at any headway
        ("smc", 0.2, 0.6, False),  # ACC with a lagging powertrain at a short headway amplifies
        ("cacc", 0.2, 0.6, True),  # the predecessor's acceleration over V2V restores it
        ("smc", 0.5, 0.6, False),
    ],
)
def test_string_stability_verdicts_of_the_shipped_controllers(
    controller: str, lag: float, headway: float, stable: bool
) -> None:
    sections = {
        "platoon": {"controller": controller},
        "spacing": {"time_headway": headway},
        "actuators": {"torque_lag": lag},
        "excitation": {"kind": "brake"},
    }
    run, m = string_stability.study(5, sections)
    assert m["time_domain"]["failure"] is None
    assert m["sweep"]["string_stable"] is stable, m["sweep"]["sup_gain"]
    # The time-domain test agrees with the sweep on these clear-cut cases.
    assert m["time_domain"]["string_stable"] is stable, m["time_domain"]["worst_ratio"]


def test_time_domain_metrics_are_the_norms_of_the_run() -> None:
    run = string_stability.simulate(3, {"actuators": {"torque_lag": 0.3}, "spacing": {"time_headway": 1.0},
                                        "excitation": {"kind": "brake"}})  # fmt: skip
    m = string_stability.analyse(run)
    keep = run.t >= 10.0
    dt = run.t[1] - run.t[0]
    e = run.rows("spacing_error")[:, keep]
    np.testing.assert_allclose(m["spacing_error_l2"], np.sqrt((e**2).sum(axis=1) * dt))
    np.testing.assert_allclose(m["spacing_error_linf"], np.abs(e).max(axis=1))
    assert m["ratios"]["spacing_error_l2"][0] == pytest.approx(m["spacing_error_l2"][1] / m["spacing_error_l2"][0])
    # The leader's acceleration is its speed profile's (info's accel_leader): the brake at 3 m/s^2.
    assert m["accel_linf"][0] == pytest.approx(3.0, rel=1e-12)


def test_platoon_command_writes_its_report(tmp_path) -> None:
    out = tmp_path / "smc"
    argv = [
        "platoon",
        "--followers",
        "3",
        "--headway",
        "1.5",
        "--set",
        "actuators.torque_lag=0.1",
        "--no-sweep",
        "--out",
        str(out),
    ]
    assert cli_main(argv) == 0
    m = __import__("json").loads((out / "metrics.json").read_text())
    assert m["setup"]["time_headway"] == 1.5 and m["setup"]["actuators"]["torque_lag"] == 0.1
    assert len(m["time_domain"]["spacing_error_l2"]) == 3
    assert (out / "platoon.png").stat().st_size > 10_000
    table = np.loadtxt(out / "platoon.csv", delimiter=",", skiprows=1)
    assert set(table[:, 0]) == {1.0, 2.0, 3.0}
    assert "String stability: 3 followers, smc, h = 1.5 s" in (out / "metrics.md").read_text()


def test_platoon_command_rejects_bad_settings(tmp_path, capsys) -> None:
    assert cli_main(["platoon", "--set", "actuators.torque_lag=-1", "--no-sweep", "--out", str(tmp_path)]) == 2
    assert "actuators.torque_lag" in capsys.readouterr().err
    with pytest.raises(carfollow.ConfigError, match="expected SECTION.FIELD=VALUE"):
        parse_set(["torque_lag=0.5"])
    assert parse_set(["v2v.delay=0.1", "platoon.controller=cacc"]) == {
        "v2v": {"delay": 0.1},
        "platoon": {"controller": "cacc"},
    }
