"""The policies shipped in the package: loadable by name wherever a policy spec is taken, small,
with the command that trained them, and the docs' table of them reproduced exactly from the
files (deterministic inference on the benchmark's episodes)."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from packaging.requirements import Requirement
from test_docs import commands

import carfollow
from carfollow import benchmark
from carfollow.errors import ConfigError
from carfollow.evaluation import VALIDATION_SEED0, agent_kwargs
from carfollow.policies import model_env_kwargs, pretrained_path, resolve

ROOT = Path(__file__).resolve().parent.parent
NAMES = ["ppo", "ppo_dr", "residual_dr", "residual_obs"]
BEGIN, END = "<!-- pretrained:begin -->", "<!-- pretrained:end -->"


def test_each_kind_ships_small_with_its_training_command() -> None:
    assert carfollow.pretrained_names() == NAMES
    for name in NAMES:
        path = pretrained_path(name)
        assert path.stat().st_size <= 1_000_000, f"{name}: {path.stat().st_size} bytes"
        meta = json.loads(path.with_suffix(".json").read_text())
        assert meta["command"].startswith("python baselines/train.py --preset fast")
        assert meta["algo"] == "ppo" and meta["hyperparameters"]["n_epochs"] == 5
    assert model_env_kwargs("pretrained:residual_dr")["residual"] == {"base": "smc", "scale": 0.5}
    obs = model_env_kwargs("pretrained:residual_obs")
    assert obs["residual"] == {"base": "smc", "scale": 0.5} and obs["observer"] == {"observed": True}
    assert obs["reward"] == {"steering_rate": 0.2} and obs["randomize"]["sensor_noise_scale"] == [0.0, 2.5]
    # Chosen among its kind's runs on validation episodes only: the choice's record ships with it.
    across = json.loads(pretrained_path("residual_obs").with_suffix(".json").read_text())["across"]
    assert len(across["runs"]) == 10 and across["episodes"][0] == VALIDATION_SEED0
    assert resolve("pretrained:ppo+safety").endswith("ppo.zip+safety")


def test_a_pretrained_policy_acts_through_predict() -> None:
    for name in NAMES:
        model = carfollow.pretrained(name)
        env = carfollow.make("carfollow/Random-v0", **agent_kwargs(f"pretrained:{name}"))
        obs, _ = env.reset(seed=3)
        assert model.observation_space.shape == obs.shape
        for _ in range(20):
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, _, _ = env.step(action)
            assert not terminated
        assert np.isfinite(obs).all()


def test_unknown_names_list_the_shipped_ones() -> None:
    allowed = "allowed: ppo, ppo_dr, residual_dr, residual_obs"
    with pytest.raises(ConfigError, match=f"pretrained policy 'sac' does not exist; {allowed}"):
        carfollow.pretrained("sac")
    with pytest.raises(ConfigError, match="pretrained policy 'x'"):
        carfollow.make_policy("pretrained:x", carfollow.make("carfollow/Random-v0"))


def test_the_simulate_command_takes_a_pretrained_spec(tmp_path: Path) -> None:
    out = tmp_path / "run.csv"
    cmd = [sys.executable, "-m", "carfollow.cli", "simulate", "--env", "carfollow/LaneChange-v0"]
    args = [*cmd, "--policy", "pretrained:residual_dr", "--out", str(out), "--quiet"]
    r = subprocess.run(args, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert out.read_text().count("\n") > 100


#: The docs page that shows them.
PAGE = ROOT / "docs" / "learned.md"


#: The page's tables: the machine's that trained the first three (an older torch), and torch 2.15's
#: on AVX2 and AVX-512 CPUs alike, which has every file. A brittle policy's closed-loop episodes
#: part ways where float32 kernels round differently.
TABLES = {
    "the training machine": (BEGIN, END),
    "torch 2.15": ("<!-- pretrained-torch-2.15:begin -->", "<!-- pretrained-torch-2.15:end -->"),
}


def table_rows(text: str, specs: list[str]) -> dict[str, list[str]]:
    """The rows of a markdown table (the score row and the failures row) of each spec."""
    rows: dict[str, list[str]] = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells and cells[0] in specs:
            rows.setdefault(cells[0], []).append(" | ".join(cells[1:]))
    return {spec: r[:2] for spec, r in rows.items()}


def docs_rows(table: str, specs: list[str]) -> dict[str, list[str]]:
    begin, end = TABLES[table]
    text = PAGE.read_text()
    return table_rows(text[text.index(begin) + len(begin) : text.index(end)], specs)


def test_the_docs_table_of_pretrained_policies_is_reproduced_from_the_files() -> None:
    # The documented command, run in-process: every score and failure count, exactly as one of
    # the page's tables gives them, on a CPU whose kernels the page has seen.
    import torch

    # The kernels of the release the `rl` extra pins (another release's may round differently).
    rl = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]["rl"]
    pin = next(r for r in map(Requirement, rl) if r.name == "torch").specifier
    release = torch.__version__.split("+")[0]
    assert pin.contains(release), f"the tables are for torch{pin} (the rl extra's pin), not {release}"
    capability = torch.backends.cpu.get_cpu_capability()
    if capability not in ("AVX2", "AVX512"):
        pytest.skip(f"the page has no table for torch's {capability} kernels")
    specs = [f"pretrained:{n}" for n in NAMES]
    data = benchmark.run(benchmark.parse_policies(specs), n_episodes=20, progress=False)
    got = table_rows(benchmark.markdown(data), specs)
    tables = {table: docs_rows(table, specs) for table in TABLES}
    assert set(tables["torch 2.15"]) == set(specs) and set(tables["the training machine"]) == set(specs[:3])
    assert tables["the training machine"] != {s: tables["torch 2.15"][s] for s in specs[:3]}
    matched = [t for t, rows in tables.items() if all(got[s] == r for s, r in rows.items())]
    assert matched, "\n".join(f"{spec}: {got[spec]}" for spec in specs)
    command = (
        "carfollow benchmark --policies smc pretrained:ppo pretrained:ppo_dr pretrained:residual_dr "
        "pretrained:residual_obs --episodes 20"
    )
    assert any(c.startswith(command) for c in commands([PAGE]))


def test_a_pretrained_policy_plays_behind_the_safety_filter_in_the_benchmark() -> None:
    # The filter wraps the model for the vector env each job plays in (the model loaded once).
    data = benchmark.run(
        {"ppo_dr": ["pretrained:ppo_dr"], "ppo_dr+safety": ["pretrained:ppo_dr+safety"]},
        conditions=["nominal"],
        n_episodes=1,
        progress=False,
    )
    plain, filtered = (data["results"][k]["nominal"] for k in ("ppo_dr", "ppo_dr+safety"))
    assert plain["episodes"] == filtered["episodes"] == 3
    assert np.isfinite(filtered["score"])


def test_a_residual_policy_behind_the_filter_is_filtered_inside_the_step() -> None:
    # The wrapper would clip the residual, not the command: the env's own filter runs instead.
    kwargs = agent_kwargs("pretrained:residual_dr+safety")
    assert kwargs["safety"] == {} and kwargs["residual"] == agent_kwargs("pretrained:residual_dr")["residual"]
    eps = {k: benchmark.run({k: [k]}, conditions=["nominal"], n_episodes=1, progress=False)["results"][k]["nominal"]
           for k in ("pretrained:residual_dr", "pretrained:residual_dr+safety")}  # fmt: skip
    assert all(e["episodes"] == 3 for e in eps.values())
