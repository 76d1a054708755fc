"""The metrics, the evaluation runner and the benchmark across conditions: metrics by hand,
the suite as documented, the command end to end, and the aggregate over training seeds."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

import carfollow
from carfollow import benchmark
from carfollow.episode import Episode
from carfollow.evaluation import ANOTHER_VEHICLE, rollouts
from carfollow.metrics import SERIES, episode_metrics, summarize

REQUIRED = ["nominal", "noisy_sensors", "sensor_delay", "actuator_lag", "heavy_vehicle", "model_mismatch",
            "wet", "snow", "ice", "all_combined"]  # fmt: skip


def test_episode_metrics_by_hand() -> None:
    t = np.array([0.0, 0.1, 0.2, 0.3, 3.1, 3.2])
    series = {k: np.zeros(6) for k in SERIES}
    series["t"] = t
    series["spacing_error"] = np.array([9.0, 3.0, -4.0, 0.0, 0.0, 0.0])  # the reset row does not count
    series["accel"] = np.array([0.0, 1.0, -2.5, 0.5, 0.0, 0.0])
    series["steering"] = np.array([0.0, 0.1, -0.1, -0.1, 0.0, 0.0])
    series["ttc"] = np.array([np.inf, 5.0, 2.0, np.inf, np.inf, np.inf])
    series["dxr_dot_error"] = np.array([9.0, 9.0, 9.0, 9.0, 0.3, 0.4])
    series["observers_converged"] = np.array([0, 0, 0, 0, 3, 2])
    m = episode_metrics(Episode(series, np.full(5, 0.05), termination_reason="collision"))
    assert m["return"] == pytest.approx(0.25) and m["duration"] == pytest.approx(3.2)
    assert m["spacing_rms"] == pytest.approx(np.sqrt(25 / 5))
    assert m["max_abs_accel"] == 2.5 and m["min_ttc"] == 2.0
    assert m["steering_tv"] == pytest.approx(0.4 / (5 * 0.1))
    assert m["observer_rms"] == pytest.approx(np.sqrt((0.09 + 0.16) / 2)) and m["observer_health"] == 0.5
    s = summarize([m, {**m, "termination_reason": None, "return": 1.85}])
    assert s["collisions"] == 1 and s["failures"] == 0 and s["failures_by_reason"] == {"collision": 1}
    assert s["min_ttc"] == 2.0 and s["score"] == pytest.approx(100 * (0.25 + 1.85) / 2 / 3.2)
    with pytest.raises(ValueError, match=r"T \+ 1 rows"):
        episode_metrics(Episode(series, np.zeros(3)))


def test_the_suite_names_every_condition_and_is_versioned() -> None:
    assert list(benchmark.CONDITIONS) == REQUIRED and benchmark.SUITE_VERSION >= 1
    for name, c in benchmark.CONDITIONS.items():
        carfollow.validate_config(dict(c.sections))  # every condition is a valid configuration
        assert c.description, name
    scenarios, seeds, base = benchmark.episodes(3)
    assert scenarios == ["random"] * 3 + ["lane_change", "stop_and_go"] and seeds == [10000, 10001, 10002, 0, 0]
    assert base == {}
    with pytest.raises(carfollow.ConfigError, match="allowed: carfollow/LaneChange-v0"):
        benchmark.episodes(3, "carfollow/Ring-v0")
    with pytest.raises(carfollow.ConfigError, match="unknown conditions"):
        benchmark.run({"smc": ["smc"]}, ["nominal", "fog"], 1, progress=False)
    with pytest.raises(carfollow.ConfigError, match="allowed: smc, idm, pd, mpc, mpc_lag, random"):
        benchmark.parse_policies(["lqr"])
    assert benchmark.parse_policies(["mpc", "smc+safety"]) == {"mpc": ["mpc"], "smc+safety": ["smc+safety"]}
    with pytest.raises(carfollow.ConfigError, match="no model matches"):
        benchmark.parse_policies(["ppo=nowhere/*/model.zip"])


def test_conditions_change_the_world_the_policies_play_in() -> None:
    scenarios, seeds, _ = benchmark.episodes(2)
    nominal = summarize(rollouts("smc", scenarios, seeds, benchmark.CONDITIONS["nominal"].sections))
    ice = rollouts("smc", scenarios, seeds, benchmark.CONDITIONS["ice"].sections)
    # On ice nothing brakes or accelerates beyond the road's grip plus rolling resistance and drag.
    assert max(e["max_abs_accel"] for e in ice) < 0.1 * 9.81 + 0.4 < nominal["max_abs_accel"]
    noisy = summarize(rollouts("smc", scenarios, seeds, benchmark.CONDITIONS["noisy_sensors"].sections))
    assert noisy["observer_health"] < nominal["observer_health"]


def test_benchmark_command_writes_the_leaderboard(tmp_path: Path) -> None:
    out = tmp_path / "bench"
    cmd = ["carfollow", "benchmark", "--policies", "smc", "pd", "random", "--episodes", "2",
           "--conditions", "nominal", "snow", "--out", str(out)]  # fmt: skip
    r = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "| smc |" in r.stdout and "benchmark" in r.stderr  # the table, and the progress bar
    data = json.loads((out / "leaderboard.json").read_text())
    assert data["suite_version"] == benchmark.SUITE_VERSION and list(data["conditions"]) == ["nominal", "snow"]
    for policy in ("smc", "pd", "random"):
        for cond in ("nominal", "snow"):
            m = data["results"][policy][cond]
            for key in ("return", "score", "failures_by_reason", "spacing_rms", "max_abs_accel", "jerk_rms",
                        "min_ttc", "observer_health"):  # fmt: skip
                assert key in m, (policy, cond, key)
            assert m["episodes"] == 4
    assert data["results"]["smc"]["nominal"]["score"] > data["results"]["random"]["nominal"]["score"] + 50
    md = (out / "leaderboard.md").read_text()
    assert "## Score" in md and "## Failures" in md and "## snow" in md
    for png in ("score.png", "failures.png"):
        assert (out / png).stat().st_size > 5000
    listed = subprocess.run(["carfollow", "benchmark", "--list"], capture_output=True, text=True, check=True)
    assert all(name in listed.stdout for name in REQUIRED)
    from carfollow.conditions import HELD_OUT

    for group, conditions in HELD_OUT.items():  # each held-out group under its --conditions name
        below = listed.stdout.split(f"(--conditions {group})")[1]
        assert all(f"\n{name} " in below for name in conditions), group


def test_several_runs_of_a_policy_aggregate_with_confidence_intervals(tmp_path: Path) -> None:
    from stable_baselines3 import PPO

    env = carfollow.CarFollowSB3VecEnv.from_id("carfollow/Random-v0", 2, timing={"control_hz": 20})
    for seed in (0, 1):
        run = tmp_path / f"seed{seed}"
        run.mkdir()
        PPO("MlpPolicy", env, seed=seed, n_steps=64, device="cpu").save(run / "model.zip")
        (run / "model.json").write_text(json.dumps({"algo": "ppo", "env_kwargs": {"timing": {"control_hz": 20}}}))
    policies = benchmark.parse_policies(["smc", f"untrained={tmp_path}/seed*/model.zip"])
    assert policies == {"smc": ["smc"], "untrained": [f"{tmp_path}/seed0/model.zip", f"{tmp_path}/seed1/model.zip"]}
    data = benchmark.run(policies, ["nominal"], 2, progress=False)
    m = data["results"]["untrained"]["nominal"]
    assert m["runs"] == 2 and m["episodes"] == 8
    iv = m["interval"]
    assert iv["mean_ci"][0] <= iv["mean"] <= iv["mean_ci"][1] and iv["iqm_ci"][0] <= iv["iqm"] <= iv["iqm_ci"][1]
    assert iv["mean"] == pytest.approx(m["score"]) and len(m["score_per_run"]) == 2
    assert "interval" not in data["results"]["smc"]["nominal"]
    assert "IQM" in benchmark.markdown(data)


def test_the_benchmark_scores_the_agent_of_a_platoon_in_every_condition() -> None:
    # Platoon-v0's episodes: the agent's follower (2nd of 4) is scored, the reference
    # controllers drive the others, and the condition's world applies to every car.
    scenarios, seeds, base = benchmark.episodes(2, "carfollow/Platoon-v0")
    assert scenarios == ["random"] * 2 and seeds == [10000, 10001]
    assert base == {"platoon": {"followers": 4, "agent_index": 2, "string_weight": 0.5}}
    data = benchmark.run({"smc": ["smc"]}, ["nominal", "ice"], 2, progress=False, env_id="carfollow/Platoon-v0")
    nominal, ice = (data["results"]["smc"][c] for c in ("nominal", "ice"))
    assert nominal["episodes"] == ice["episodes"] == 2
    assert ice["max_abs_accel"] < 0.1 * 9.81 + 0.4 < nominal["max_abs_accel"]
    # The same episodes as the env a user makes, stepped by the same controller.
    env = carfollow.make("carfollow/Platoon-v0")
    policy = carfollow.SlidingModePolicy(env)
    obs, _ = env.reset(seed=10000)
    total, done, state = 0.0, False, None
    while not done:
        action, state = policy.predict(obs, state=state, deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(action)
        total, done = total + float(reward), terminated or truncated
    first = rollouts("smc", ["random"], [10000], base)[0]
    assert first["return"] == pytest.approx(total, abs=1e-9)
    assert "Platoon-v0 seeds 10000-10001." in benchmark.markdown(data)


class _FullBrake:
    def predict(self, obs: np.ndarray, state: object = None, deterministic: bool = True) -> tuple[np.ndarray, None]:
        return np.tile(np.array([-1.0, 0.0], np.float32), (len(obs), 1)), None


def test_a_failure_the_agent_causes_behind_it_counts_against_it() -> None:
    # The agent leads the string and stops dead; the headway PD behind it, at 0.3 s, runs into
    # it. The agent's own car never fails, but its episode is a failure.
    scenario, sections = carfollow.registration.env_sections("carfollow/Platoon-v0")
    sections["platoon"].update(followers=2, agent_index=1, controller="pd")
    sections["spacing"] = {"time_headway": 0.3}
    (episode,) = rollouts("smc", [scenario], [10000], sections, policy=_FullBrake())
    assert episode["termination_reason"] == ANOTHER_VEHICLE
    assert summarize([episode])["failures"] == 1
