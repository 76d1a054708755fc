"""The commands and scripts end to end, with tiny budgets: the reproduction passes the paper's
bounds, every algorithm trains and saves a model that the evaluation loads, and a CI-sized PPO
run learns to follow clearly better than a random policy."""

from __future__ import annotations

import argparse
import csv
import importlib.util
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import carfollow
from carfollow.cli import json_sections, main
from carfollow.episode import run_episode
from carfollow.evaluation import VALIDATION_SEED0
from carfollow.policies import RandomPolicy, load_model

ROOT = Path(__file__).resolve().parent.parent
PY = [sys.executable]


def _script(name: str, *args: str, timeout: int = 600) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([*PY, str(ROOT / "baselines" / name), *args], capture_output=True, text=True,
                          timeout=timeout, env=env, check=False)  # fmt: skip


def test_reproduce_writes_figures_metrics_and_series_and_passes(tmp_path: Path) -> None:
    assert main(["reproduce", "--out", str(tmp_path), "--quiet"]) == 0
    for name in ["fig3_lane_change_observers.png", "fig4_lane_change_control.png", "fig5_stop_and_go.png",
                 "metrics.md", "metrics.json", "lane_change.csv", "stop_and_go.csv"]:  # fmt: skip
        assert (tmp_path / name).stat().st_size > 500, name
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert all(c["pass"] for m in metrics.values() for c in m["checks"])
    assert metrics["lane_change"]["observer_rms_after_3s"]["dxr'"] < 0.03
    with (tmp_path / "stop_and_go.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 8001 and {"t", "gap", "dxr_dot_est", "s_lat", "reward"} <= set(rows[0])
    assert "| final spacing error |" in (tmp_path / "metrics.md").read_text()


def test_simulate_every_policy(tmp_path: Path) -> None:
    for policy in ["smc", "idm", "pd", "random"]:
        out = tmp_path / f"{policy}.csv"
        assert main(["simulate", "--env", "carfollow/LaneChange-v0", "--policy", policy, "--seed", "3", "--out",
                     str(out), "--quiet"]) == 0  # fmt: skip
        with out.open() as f:
            rows = list(csv.DictReader(f))
        assert len(rows) > 10 and float(rows[1]["t"]) == pytest.approx(0.01)
    assert main(["simulate", "--policy", "nonsense", "--out", str(tmp_path / "x.csv"), "--quiet"]) == 2


def test_simulate_writes_the_rendered_episode_as_a_gif(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from PIL import Image

    gif, out = tmp_path / "ep.gif", tmp_path / "ep.csv"
    args = ["simulate", "--env", "carfollow/LaneChange-v0", "--policy", "smc", "--out", str(out), "--quiet"]
    assert main([*args, "--gif", str(gif), "--fps", "2"]) == 0
    with Image.open(gif) as im:
        # 20 s at 2 frames per simulated second, the reset's frame included, played in real time.
        assert im.n_frames == 41 and im.size == (720, 256)
        assert im.info["duration"] == 500 and im.info["loop"] == 0
    # The episode is the one without rendering, bit for bit.
    plain = tmp_path / "plain.csv"
    assert (
        main(["simulate", "--env", "carfollow/LaneChange-v0", "--policy", "smc", "--out", str(plain), "--quiet"]) == 0
    )
    assert plain.read_text() == out.read_text()
    capsys.readouterr()
    for fps in ("0", "nan", "1000"):
        assert main([*args, "--gif", str(gif), "--fps", fps]) == 2
        assert "--fps" in capsys.readouterr().err


def test_help_explains_both_commands() -> None:
    out = subprocess.run([*PY, "-m", "carfollow.cli", "--help"], capture_output=True, text=True, check=True)
    assert "reproduce" in out.stdout and "simulate" in out.stdout
    out = subprocess.run(["carfollow", "simulate", "--help"], capture_output=True, text=True, check=True)
    assert "--policy" in out.stdout


def test_every_algorithm_trains_and_the_evaluation_loads_the_models(tmp_path: Path) -> None:
    models = []
    for algo in ["ppo", "sac", "td3"]:
        out = tmp_path / algo
        extra = ["--set", "learning_starts=500"] if algo != "ppo" else ["--set", "n_steps=64"]
        r = _script("train.py", "--algo", algo, "--env", "carfollow/LaneChange-v0", "--timesteps", "2000",
                    "--eval-every", "1000", "--eval-episodes", "1", "--checkpoint-every", "1000", "--out", str(out),
                    "--no-progress", *extra)  # fmt: skip
        assert r.returncode == 0, r.stderr[-2000:]
        meta = json.loads((out / "model.json").read_text())
        assert meta["algo"] == algo and meta["env_kwargs"]["timing"]["control_hz"] == 20
        assert (out / "learning_curve.csv").exists() and list((out / "checkpoints").glob("*.zip"))
        models.append(str(out / "model.zip"))
    r = _script("evaluate.py", "--policies", "smc", "idm", *models, "--episodes", "2", "--out", str(tmp_path / "eval"))
    assert r.returncode == 0, r.stderr[-2000:]
    table = (tmp_path / "eval" / "evaluation.md").read_text()
    assert "| smc |" in table and "| ppo |" in table and "| td3 |" in table
    assert (tmp_path / "eval" / "evaluation.png").exists()
    results = json.loads((tmp_path / "eval" / "evaluation.json").read_text())
    assert results["smc"]["LaneChange-v0"]["collisions"] == 0
    # A platoon id: the agent's follower is scored, the reference drives the others.
    r = _script("evaluate.py", "--env", "carfollow/Platoon-v0", "--policies", "smc", models[0], "--episodes", "1",
                "--out", str(tmp_path / "platoon"))  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    platoon = json.loads((tmp_path / "platoon" / "evaluation.json").read_text())
    assert platoon["smc"]["Platoon-v0 (held out)"]["episodes"] == 1 and "ppo" in platoon
    # A saved model also runs through `carfollow simulate`, on the env it was trained with (20 Hz).
    csv_out = tmp_path / "ppo.csv"
    assert (
        main(["simulate", "--env", "carfollow/LaneChange-v0", "--policy", models[0], "--out", str(csv_out), "--quiet"])
        == 0
    )
    with csv_out.open() as f:
        rows = list(csv.DictReader(f))
    assert float(rows[1]["t"]) == pytest.approx(0.05)


def _select_module() -> Any:
    spec = importlib.util.spec_from_file_location("select_checkpoint", ROOT / "baselines" / "select_checkpoint.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_checkpoint_choice_puts_failures_first_then_the_worst_margin_then_training() -> None:
    choose = _select_module().choose

    def s(score: float, failed: int = 0) -> dict[str, Any]:
        return {"score": score, "collisions": failed, "failures": 0}

    ref = {"a": s(80.0), "b": s(50.0, 2)}
    # Failing more than the reference loses to any margin; failing where it fails costs nothing.
    assert choose([{"a": s(99.0, 1), "b": s(90.0)}, {"a": s(79.0), "b": s(40.0, 2)}], ref) == 1
    # The worst condition decides, not the mean: +5 and +5 beats +30 and -1.
    assert choose([{"a": s(85.0), "b": s(55.0)}, {"a": s(79.0), "b": s(80.0)}], ref) == 0
    # Ties go to the most trained (the last).
    same = {"a": s(85.0), "b": s(55.0)}
    assert choose([same, same, same], ref) == 2
    # A protocol test touched where the reference does not is one more failure; where it does too,
    # none.
    best, good = {"a": s(99.0), "b": s(90.0)}, {"a": s(81.0), "b": s(51.0)}
    assert choose([best, good], ref, [["ccrs: speed 72.5"], []], []) == 1
    assert choose([best, good], ref, [["ccrs: speed 72.5"], []], ["ccrs: speed 72.5"]) == 0
    assert choose([best, good], ref, [["ccrs: speed 72.5"], []], ["cut_out: speed 45"]) == 1


def test_select_checkpoint_writes_the_chosen_candidate_as_a_policy(tmp_path: Path) -> None:
    run = tmp_path / "ppo"
    r = _script("train.py", "--env", "carfollow/LaneChange-v0", "--timesteps", "2048", "--eval-every", "100000",
                "--checkpoint-every", "1024", "--set", "n_steps=64", "--out", str(run), "--no-progress")  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    select = ["--last", "2", "--episodes", "1", "--conditions", "nominal", "lag_0.2s"]
    r = _script("select_checkpoint.py", str(run), *select)
    assert r.returncode == 0, r.stderr[-2000:]
    meta = json.loads((run / "selected" / "model.json").read_text())
    sel = meta["selection"]
    labels = list(sel["candidates"])
    assert len(labels) == 3 and labels[-1].endswith("(final)") and sel["conditions"] == ["nominal", "lag_0.2s"]
    chosen = _select_module().choose(list(sel["candidates"].values()), sel["reference"])
    assert sel["chosen"] == labels[chosen] and f"**{labels[chosen]}** (chosen)" in r.stdout
    # The file is the chosen candidate's, and it plays as a policy in the env it was trained for.
    steps = sorted(run.glob("checkpoints/*_steps.zip"))
    files = [*sorted(steps, key=lambda p: int(p.stem.split("_")[-2])), run / "model.zip"]
    assert (run / "selected" / "model.zip").read_bytes() == files[chosen].read_bytes()
    assert meta["env_kwargs"]["timing"]["control_hz"] == 20
    assert main(["benchmark", "--policies", str(run / "selected" / "model.zip"), "--conditions", "nominal",
                 "--episodes", "1", "--out", str(tmp_path / "bench"), "--quiet"]) == 0  # fmt: skip
    # What is not a run is named.
    r = _script("select_checkpoint.py", str(tmp_path / "bench"), "--episodes", "1", "--conditions", "nominal")
    assert r.returncode == 2 and "holds no model.json" in r.stderr
    # One of a kind's runs: their chosen candidates on more validation episodes, ties to the last.
    twin = tmp_path / "ppo_twin"
    shutil.copytree(run, twin)
    across = ["--across", str(tmp_path / "one"), "--episodes", "2", "--conditions", "nominal"]
    r = _script("select_checkpoint.py", str(run), str(twin), *across)
    assert r.returncode == 0, r.stderr[-2000:]
    one = json.loads((tmp_path / "one" / "model.json").read_text())
    assert one["across"]["chosen"] == str(twin) and list(one["across"]["runs"]) == [str(run), str(twin)]
    assert one["across"]["episodes"] == [VALIDATION_SEED0, VALIDATION_SEED0 + 1]
    assert one["timesteps"] == meta["timesteps"]
    assert (tmp_path / "one" / "model.zip").read_bytes() == (twin / "selected" / "model.zip").read_bytes()
    assert f"**{twin}** (chosen)" in r.stdout and "protocols" not in one["across"]
    # With the protocols between the report's: the reference's and each run's tests touched.
    r = _script("select_checkpoint.py", str(run), str(twin), *across, "--protocols", "ccrb")
    assert r.returncode == 0, r.stderr[-2000:]
    played = json.loads((tmp_path / "one" / "model.json").read_text())["across"]["protocols"]
    assert played["played"] == ["ccrb"] and list(played["touched"]) == [str(run), str(twin)]
    assert played["touched"][str(run)] == played["touched"][str(twin)]
    assert all(t.startswith("ccrb: gap ") for t in played["touched"][str(run)] + played["reference"])
    assert "| protocol tests touched |" in r.stdout
    shutil.rmtree(twin / "selected")
    r = _script("select_checkpoint.py", str(run), str(twin), *across)
    assert r.returncode == 2 and f"{twin} holds no selected/model.zip: choose each run's candidate first" in r.stderr


def test_ppo_learns_to_follow_better_than_random(tmp_path: Path) -> None:
    out = tmp_path / "ppo"
    budget = ["--timesteps", "60000", "--eval-every", "20000", "--eval-episodes", "1", "--seed", "1"]
    r = _script(
        "train.py", "--algo", "ppo", "--env", "carfollow/LaneChange-v0", *budget, "--out", str(out), "--no-progress"
    )
    assert r.returncode == 0, r.stderr[-2000:]
    kwargs = json.loads((out / "model.json").read_text())["env_kwargs"]
    env = carfollow.make("carfollow/LaneChange-v0", **kwargs)
    learned = run_episode(env, load_model(str(out / "model.zip")), seed=0).episode_return
    randoms = [run_episode(env, RandomPolicy(env, seed=s), seed=s).episode_return for s in range(3)]
    assert learned > max(randoms) + 10.0, (learned, randoms)
    curve = np.loadtxt(out / "learning_curve.csv", delimiter=",", skiprows=1)
    assert curve.shape[0] == 3


def test_benchmark_script_runs() -> None:
    r = _script("benchmark.py", "--seconds", "0.2")
    assert r.returncode == 0, r.stderr[-2000:]
    assert "native vector env, 1024 envs" in r.stdout and "highway-fast-v0" in r.stdout


@pytest.mark.parametrize("script", ["train.py", "evaluate.py", "train_rllib.py"])
def test_scripts_name_a_bad_env_kwargs_option(script: str) -> None:
    r = _script(script, "--env-kwargs", "{observation: 1}")
    assert r.returncode == 2 and not r.stdout, r.stderr[-2000:]
    assert "error: argument --env-kwargs: not JSON (Expecting property name" in r.stderr
    assert "Traceback" not in r.stderr


def test_env_kwargs_are_a_json_object() -> None:
    with pytest.raises(argparse.ArgumentTypeError, match="expected a JSON object of configuration sections, got '.1.'"):
        json_sections("[1]")
    assert json_sections('{"observation": "full"}') == {"observation": "full"}


def test_make_policy_rejects_unknown_names_and_missing_models() -> None:
    env = gym.make("carfollow/LaneChange-v0")
    with pytest.raises(carfollow.ConfigError, match="allowed: smc, idm, pd, mpc, mpc_lag, random"):
        carfollow.make_policy("lqr", env)
    with pytest.raises(carfollow.ConfigError, match="'lqr'"):
        carfollow.make_policy("lqr+safety", env)
    with pytest.raises(carfollow.ConfigError, match="no model"):
        carfollow.make_policy("missing.zip", env)
