"""The test protocols through the Python API: the env ids, the target switch in ``info``, the
render of every car, the protocol report's metrics and command, the errors on bad protocol
parameters, and the vector env's parity with the single env."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import carfollow
from carfollow import _core, protocol
from carfollow.cli import main
from carfollow.episode import Episode
from carfollow.policies import SlidingModePolicy

IDS = {
    "carfollow/CCRs-v0": "ccrs",
    "carfollow/CCRm-v0": "ccrm",
    "carfollow/CCRb-v0": "ccrb",
    "carfollow/CutIn-v0": "cut_in",
    "carfollow/CutOut-v0": "cut_out",
}


def drive(env: gym.Env, steps: int, seed: int = 0) -> list[dict]:
    obs, info = env.reset(seed=seed)
    policy = SlidingModePolicy(env)
    infos = [info]
    for _ in range(steps):
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        infos.append(info)
        if terminated or truncated:
            break
    return infos


@pytest.mark.parametrize("env_id", list(IDS))
def test_every_protocol_id_makes_its_scenario(env_id: str) -> None:
    env = gym.make(env_id)
    assert env.unwrapped.config["scenario"] == IDS[env_id]
    assert env.spec is not None and env.spec.max_episode_steps == 2000  # 20 s at 100 Hz
    infos = drive(env, 300)
    assert len(infos) == 301 and all(np.isfinite(i["gap"]) for i in infos)
    # The follower starts at the test's speed.
    speed = {"ccrs": 50, "ccrm": 50, "ccrb": 50, "cut_in": 100, "cut_out": 80}[IDS[env_id]]
    assert infos[0]["vx_follower"] == pytest.approx(speed / 3.6)


def test_a_cut_in_switches_the_target_in_info_and_the_render_draws_every_car() -> None:
    env = gym.make("carfollow/CutIn-v0", render_mode="rgb_array", protocol={"gap": 12.0})
    infos = drive(env, 600)
    target = np.array([i["target"] for i in infos])
    switched = np.array([i["target_switched"] for i in infos])
    k = int(np.argmax(target == 1))
    assert k > 0 and (target[:k] == 0).all() and (target[k:] == 1).all()
    assert np.flatnonzero(switched).tolist() == [k]
    assert infos[k]["gap"] < infos[k - 1]["gap"] - 30.0, "the measured gap jumps to the cut-in car"
    assert infos[k]["vx_leader"] == pytest.approx(80 / 3.6), "the leader's fields are the target's"
    cars = env.unwrapped._core.cars_ahead()
    assert len(cars) == 2 and cars[1][0] == pytest.approx(infos[-1]["x_leader"])
    frame = env.render()
    # The car left behind as the target switched is drawn grey beside the blue target.
    grey = (np.abs(frame.astype(int) - [176, 176, 176]).sum(axis=2) < 10).sum()
    blue = (np.abs(frame.astype(int) - [31, 119, 255]).sum(axis=2) < 10).sum()
    assert grey > 20 and blue > 20


def test_vector_env_matches_single_envs_across_the_switch() -> None:
    kwargs = {"scenario": "cut_out", "protocol": {"speed": 60.0}}
    vec = carfollow.CarFollowVectorEnv(num_envs=2, **kwargs)
    obs, _ = vec.reset(seed=[4, 5])
    singles = [gym.make("carfollow/CutOut-v0", protocol={"speed": 60.0}) for _ in range(2)]
    sobs = [e.reset(seed=s)[0] for e, s in zip(singles, [4, 5], strict=True)]
    np.testing.assert_array_equal(obs, np.stack(sobs))
    rng = np.random.default_rng(0)
    for _ in range(500):
        a = rng.uniform(-0.1, 0.1, (2, 2)).astype(np.float32)
        obs, _, _, _, info = vec.step(a)
        for j, e in enumerate(singles):
            o, _, _, _, i = e.step(a[j])
            np.testing.assert_array_equal(obs[j], o)
            assert info["target"][j] == i["target"]
    assert (info["target"] == 1).all(), "both switched to the revealed car"


@pytest.mark.parametrize(
    ("scenario", "protocol_", "match"),
    [
        ("ccrs", {"speed": 90}, r"protocol\.speed = 90 is out of range; allowed: \[10, 80\]"),
        ("ccrm", {"speed": 20}, r"protocol\.speed = 20 is out of range; allowed: \[30, 80\]"),
        ("ccrb", {"gap": 50}, r"protocol\.gap = 50 is out of range; allowed: \[12, 40\]"),
        ("ccrs", {"overlap": 0.1}, r"protocol\.overlap = 0\.1 .*\[0\.5, 1\]"),
        ("cut_in", {"gap": -3}, r"protocol\.gap = -3 .*overlap the follower"),
        ("cut_out", {"gap": -40}, r"protocol\.gap = -40 .*revealed car behind"),
        ("cut_out", {"target_speed": 90}, r"protocol\.target_speed = 90 .*\[0, 80\)"),
        ("cut_in", {"lane_change_time": 0.2}, r"protocol\.lane_change_time = 0\.2"),
    ],
)
def test_bad_protocol_parameters_name_the_field_and_range(scenario: str, protocol_: dict, match: str) -> None:
    with pytest.raises(carfollow.ConfigError, match=match):
        gym.make("carfollow/LaneChange-v0", scenario=scenario, protocol=protocol_)


def _episode(gap: np.ndarray, vf: np.ndarray, vl: np.ndarray, accel: np.ndarray) -> Episode:
    n = len(gap)
    series = {"t": np.arange(n) * 0.01, "gap": gap, "vx_follower": vf, "vx_leader": vl, "accel": accel}
    series["jerk"] = np.concatenate([[0.0], np.diff(accel) / 0.01])
    series["target"] = np.zeros(n)
    return Episode(series, np.zeros(n - 1))


def test_outcome_measures_the_impact_and_the_iso_limits() -> None:
    body = _core.FRONT_OVERHANG + _core.REAR_OVERHANG
    # Braking at 5 m/s^2 from 20 m/s toward a stopped car 30 m ahead: the bodies touch at 2 s, 10 m/s.
    t = np.arange(0, 3.0, 0.01)
    vf = 20.0 - 5.0 * t
    gap = body + 30.0 - (20.0 * t - 2.5 * t * t)
    ep = _episode(gap, vf, np.zeros_like(t), -5.0 * np.ones_like(t))
    out = protocol.outcome(ep, 0.01)
    assert out["collision"]
    hit = protocol.collision_onset(ep)
    assert hit is not None and t[hit] == pytest.approx(2.0, abs=0.011)
    assert out["impact_speed"] == pytest.approx(3.6 * vf[hit])
    assert out["speed_reduction"] == pytest.approx(3.6 * (20.0 - vf[hit]))
    assert out["decel_2s"] == pytest.approx(5.0) and out["peak_decel"] == pytest.approx(5.0)
    assert "decel_2s > 3.5" in out["iso_violations"] and "accel > 2.0" not in out["iso_violations"]
    # Steady following 1 s behind at 25 m/s: no limit broken, the time gap read.
    n = 1000
    steady = _episode(np.full(n, body + 25.0), np.full(n, 25.0), np.full(n, 25.0), np.zeros(n))
    out = protocol.outcome(steady, 0.01)
    assert not out["collision"] and out["iso_violations"] == []
    assert out["steady_time_gap"] == pytest.approx(1.0)
    close = _episode(np.full(n, body + 12.5), np.full(n, 25.0), np.full(n, 25.0), np.zeros(n))
    assert protocol.outcome(close, 0.01)["iso_violations"] == ["time_gap < 0.8"]


def test_the_validation_protocols_build_between_the_reports_tests() -> None:
    grids = protocol.VALIDATION_PROTOCOLS
    assert list(grids) == list(protocol.PROTOCOLS)
    for name, grid in grids.items():
        report = protocol.PROTOCOLS[name]
        assert (grid.scenario, grid.sweep) == (report.scenario, report.sweep)
        # A choice that plays them never plays a test it is reported on.
        assert {protocol.describe(t) for t in grid.tests}.isdisjoint(protocol.describe(t) for t in report.tests)
        for test in grid.tests:  # each is within the protocol's ranges
            gym.make("carfollow/LaneChange-v0", scenario=grid.scenario, protocol=test).reset(seed=0)
    data = protocol.run({"smc": ["smc"]}, ["ccrb"], progress=False, validation=True)
    assert data["protocols"]["ccrb"]["tests"] == list(grids["ccrb"].tests)
    assert len(data["results"]["ccrb"]["smc"]) == 4
    with pytest.raises(carfollow.ConfigError, match="protocol = 'ccrx'; allowed: ccrs, ccrm, ccrb, cut_in, cut_out"):
        protocol.run({"smc": ["smc"]}, ["ccrx"], progress=False, validation=True)


def test_the_protocol_command_reports_every_test(tmp_path, capsys) -> None:
    out = tmp_path / "protocol"
    code = main(["protocol", "--policies", "smc", "pd", "--protocols", "ccrb", "cut_out", "--out", str(out), "--quiet"])
    assert code == 0
    data = json.loads((out / "protocol.json").read_text())
    assert set(data["results"]) == {"ccrb", "cut_out"}
    for label in ("smc", "pd"):
        assert len(data["results"]["ccrb"][label]) == 4 and len(data["results"]["cut_out"][label]) == 10
    md = (out / "protocol.md").read_text()
    assert "## Collisions from" in md and "| smc |" in md and "ISO 15622" in md
    assert (out / "protocol.png").stat().st_size > 10_000
    printed = capsys.readouterr().out
    assert "Collisions from" in printed and "protocol.png" in printed
    assert data["validation"] is False and md.startswith("# Test protocols\n")
    # --validation plays the tests between the report's, and says so.
    val = tmp_path / "validation"
    assert (
        main(["protocol", "--policies", "smc", "--protocols", "ccrb", "--validation", "--out", str(val), "--quiet"])
        == 0
    )
    data = json.loads((val / "protocol.json").read_text())
    assert data["validation"] is True and data["protocols"]["ccrb"]["tests"] == list(
        protocol.VALIDATION_PROTOCOLS["ccrb"].tests
    )
    assert (val / "protocol.md").read_text().startswith("# Test protocols (validation)\n")
    capsys.readouterr()
    # A bad protocol name or seed count is a usage error naming it.
    assert main(["protocol", "--seeds", "0", "--out", str(out)]) == 2
    assert "--seeds = 0" in capsys.readouterr().err
