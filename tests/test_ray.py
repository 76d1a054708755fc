"""Ray: RLlib's env creators (in a process that never imported carfollow, on the native batch,
validated as gym.make is), training one iteration of PPO, SAC and the platoon's shared policy on
a local Ray instance started here, the saved policy where SB3 models go, a two-trial Tune sweep,
and evaluation over Ray tasks equal to the local one."""

from __future__ import annotations

import json
import pickle
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

ray = pytest.importorskip("ray")
#: On the worker of the docs' Ray commands, whose `ray stop` ends every Ray process on the machine.
pytestmark = pytest.mark.xdist_group("ray")

import carfollow  # noqa: E402
from carfollow import benchmark, rllib  # noqa: E402
from carfollow.cli import main  # noqa: E402
from carfollow.env import make  # noqa: E402
from carfollow.policies import load_model  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "baselines"))
import evaluate  # noqa: E402
import sweep  # noqa: E402
import train_rllib  # noqa: E402

KWARGS = {"timing": {"control_hz": 20, "physics_hz": 1000}}
#: A PPO iteration small enough for CI: 512 transitions, one epoch.
SMALL = {"train_batch_size_per_learner": 512, "minibatch_size": 256, "num_epochs": 1}


@pytest.fixture(scope="module")
def local_ray() -> Iterator[None]:
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


# -- env creators ------------------------------------------------------------------------------


def test_a_pickled_creator_builds_its_env_where_carfollow_was_never_imported() -> None:
    # The pitfall: RLlib's runners are other processes; a lambda around gym.make("carfollow/...")
    # finds no carfollow namespace there. Unpickling the creator imports the package.
    blob = pickle.dumps(rllib.EnvCreator("carfollow/StopAndGo-v0"))
    code = (
        "import pickle, sys\n"
        "assert 'carfollow' not in sys.modules\n"
        "env = pickle.loads(sys.stdin.buffer.read())({'observation': 'full'})\n"
        "obs, _ = env.reset(seed=3)\n"
        "print(obs.shape[0], env.spec.id)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], input=blob, capture_output=True, check=True)
    assert out.stdout.decode().split() == [str(len(carfollow.features("full"))), "carfollow/StopAndGo-v0"]


def test_the_vector_creator_is_the_native_batch_with_the_single_envs_numbers() -> None:
    creator = rllib.EnvCreator("carfollow/Random-v0")
    venv = creator({**KWARGS, "num_envs": 3, "info_keys": None})
    assert isinstance(venv.unwrapped, carfollow.CarFollowVectorEnv)
    singles = [creator({**KWARGS, "info_keys": None}) for _ in range(3)]
    obs, _ = venv.reset(seed=5)
    single_obs = [e.reset(seed=5 + i)[0] for i, e in enumerate(singles)]
    np.testing.assert_array_equal(obs, np.stack(single_obs))
    actions = np.random.default_rng(0).uniform(-1, 1, (40, 3, 2)).astype(np.float32)
    for a in actions:
        obs, reward, *_ = venv.step(a)
        steps = [e.step(a[i]) for i, e in enumerate(singles)]
        np.testing.assert_array_equal(obs, np.stack([s[0] for s in steps]))
        np.testing.assert_array_equal(reward, [s[1] for s in steps])
    # The registered time limit follows the configured rate, as carfollow.make sets it.
    assert singles[0].spec.max_episode_steps == make("carfollow/Random-v0", **KWARGS).spec.max_episode_steps


def test_runners_keep_only_the_info_keys_asked_for() -> None:
    creator = rllib.EnvCreator("carfollow/Random-v0")
    _, info = creator({"num_envs": 2}).reset(seed=0)
    assert set(info) == {"termination_reason", "_termination_reason"}
    _, info = creator({"info_keys": ["gap", "reward_terms"]}).reset(seed=0)
    assert set(info) == {"gap", "reward_terms"}
    _, info = creator({"info_keys": None}).reset(seed=0)
    assert "param_mass" in info and "dxr_dot_est" in info
    with pytest.raises(carfollow.ConfigError, match=r"info_keys: unknown \['gapp'\]; allowed: .*gap"):
        creator({"info_keys": ["gapp"]})


def test_bad_env_config_is_refused_on_the_driver_naming_the_field() -> None:
    from ray.rllib.algorithms.ppo import PPOConfig

    with pytest.raises(carfollow.ConfigError, match="timing.control_hz"):
        rllib.configure(PPOConfig(), "carfollow/Random-v0", {"timing": {"control_hz": -5}})
    with pytest.raises(TypeError, match="vehicel"):
        rllib.configure(PPOConfig(), "carfollow/Random-v0", {"vehicel": {}})
    with pytest.raises(carfollow.ConfigError, match="env = 'carfollow/Nope-v0'; allowed"):
        rllib.configure(PPOConfig(), "carfollow/Nope-v0")
    with pytest.raises(carfollow.ConfigError, match="platoon.followers"):
        rllib.configure_platoon(PPOConfig(), {"followers": 0})


def test_runners_wait_for_their_samples_however_loaded_the_machine() -> None:
    # RLlib's 60 s default drops a slow iteration's samples and its result's env_runners metrics.
    from ray.rllib.algorithms.ppo import PPOConfig

    assert PPOConfig().sample_timeout_s == 60.0
    assert rllib.configure(PPOConfig(), "carfollow/Random-v0").sample_timeout_s is None
    assert rllib.configure_platoon(PPOConfig()).sample_timeout_s is None
    config = rllib.algorithm_config("ppo", "carfollow/Platoon-v0", KWARGS, 1, 1, 0, {}, multi_agent=True)
    assert config.sample_timeout_s is None


def test_native_and_python_loop_runners_sample_the_same_episodes() -> None:
    from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner

    def sample(native: bool) -> list[Any]:
        config = rllib.algorithm_config("ppo", "carfollow/LaneChange-v0", KWARGS, 0, 3, 7, {}, native=native)
        runner = SingleAgentEnvRunner(config=config)
        return runner.sample(num_timesteps=300, explore=False)

    native, loop = sample(True), sample(False)
    assert len(native) == len(loop) >= 3
    for a, b in zip(native, loop, strict=True):
        np.testing.assert_array_equal(a.get_observations(), b.get_observations())
        np.testing.assert_array_equal(a.get_rewards(), b.get_rewards())


# -- training ----------------------------------------------------------------------------------


def test_one_ppo_iteration_trains_saves_and_the_policy_goes_where_sb3_models_go(
    local_ray: None, tmp_path: Path
) -> None:
    out = tmp_path / "ppo"
    path = train_rllib.run("ppo", "carfollow/LaneChange-v0", KWARGS, 500, out, num_env_runners=1,
                           envs_per_runner=4, overrides=SMALL, eval_every=500, eval_episodes=2,
                           checkpoint_every=500, progress=False)  # fmt: skip
    assert path == out / "model.rllib" and path.is_dir()
    meta = json.loads((out / "model.json").read_text())
    assert meta["algo"] == "rllib-ppo" and meta["env_kwargs"] == KWARGS and meta["timesteps"] >= 500
    evals = np.load(out / "evaluations.npz")
    assert evals["results"].shape == (2, 2) and evals["timesteps"][0] == 0
    assert (out / "learning_curve.png").exists() and list((out / "checkpoints").iterdir())
    # The saved policy acts as its module's deterministic (mean) action.
    policy = load_model(str(path))
    obs = np.random.default_rng(1).normal(size=(5, len(carfollow.features("estimated")))).astype(np.float32)
    action, state = policy.predict(obs, deterministic=True)
    import torch

    with torch.no_grad():
        mean = policy.module.forward_inference({"obs": torch.from_numpy(obs)})["action_dist_inputs"][:, :2].numpy()
    np.testing.assert_allclose(action, np.clip(mean, -1, 1), rtol=1e-6)
    assert state is None and policy.predict(obs[0])[0].shape == (2,)
    # carfollow simulate, evaluate.py (over Ray tasks, equal to the local run) and the benchmark.
    assert main(["simulate", "--env", "carfollow/LaneChange-v0", "--policy", str(path), "--out",
                 str(tmp_path / "sim.csv"), "--quiet"]) == 0  # fmt: skip
    policies = benchmark.parse_policies(["smc", "random", str(path)])
    assert list(policies) == ["smc", "random", "ppo"]
    todo = evaluate.tasks(None, {}, 2)
    local = evaluate.evaluate(policies, todo)
    assert json.dumps(evaluate.evaluate(policies, todo, "auto"), sort_keys=True) == json.dumps(local, sort_keys=True)
    here = benchmark.run(policies, ["nominal", "actuator_lag"], 2, progress=False)
    there = benchmark.run(policies, ["nominal", "actuator_lag"], 2, progress=False, address="auto")
    here.pop("seconds"), there.pop("seconds")
    assert json.dumps(here, sort_keys=True) == json.dumps(there, sort_keys=True)
    assert here["results"]["ppo"]["nominal"]["episodes"] == 4


def test_sac_and_the_platoons_shared_policy_train_an_iteration(local_ray: None, tmp_path: Path) -> None:
    sac = {"num_steps_sampled_before_learning_starts": 64, "train_batch_size_per_learner": 64,
           "replay_buffer_config": {"type": "PrioritizedEpisodeReplayBuffer", "capacity": 10_000}}  # fmt: skip
    path = train_rllib.run("sac", "carfollow/LaneChange-v0", KWARGS, 100, tmp_path / "sac", 1, 2, overrides=sac,
                           eval_every=10**6, eval_episodes=1, checkpoint_every=10**6, progress=False)  # fmt: skip
    assert json.loads(path.with_suffix(".json").read_text())["algo"] == "rllib-sac"
    action, _ = load_model(str(path)).predict(np.zeros(len(carfollow.features("estimated")), np.float32))
    assert action.shape == (2,) and np.all(np.abs(action) <= 1)
    # Every follower of a platoon of four an agent, one module shared by all.
    config = rllib.algorithm_config("ppo", "carfollow/Platoon-v0", KWARGS, 1, 1, 0, SMALL, multi_agent=True)
    algo = config.build_algo()
    try:
        result = algo.train()
        agents = result["env_runners"]["num_agent_steps_sampled"]
        assert set(agents) == {f"follower_{i}" for i in range(1, 5)}
        # Every agent's steps went to the one shared module, which the learner updated.
        assert result["env_runners"]["num_module_steps_sampled"] == {rllib.SHARED_POLICY: sum(agents.values())}
        assert rllib.SHARED_POLICY in result["learners"]
    finally:
        algo.stop()
    with pytest.raises(carfollow.ConfigError, match="multi_agent trains a platoon"):
        rllib.algorithm_config("ppo", "carfollow/Random-v0", KWARGS, 1, 1, 0, {}, multi_agent=True)


def test_a_two_trial_sweep_writes_its_table_and_the_best_model(local_ray: None, tmp_path: Path) -> None:
    data = sweep.sweep({"learning_rate": [3e-4]}, [0, 1], 512, 2, tmp_path, "carfollow/LaneChange-v0", n_envs=2,
                       eval_episodes=1, grace=1)  # fmt: skip
    assert [t["seed"] for t in data["trials"]] == [0, 1]
    # ASHA at the first rung: the first trial to reach it goes on; the second stops if it is the
    # worse of the two there (which one arrives first is up to the scheduler).
    first, second = sorted(data["trials"], key=lambda t: t["stopped_early"])
    assert first["reports"] == 2 and not first["stopped_early"]
    if second["stopped_early"]:
        assert second["reports"] == 1 and second["history"][0] < first["history"][0]
    assert len(second["history"]) == second["reports"]
    assert "| seed | learning_rate |" in (tmp_path / "sweep.md").read_text()
    best = load_model(str(tmp_path / "best" / "model.zip"))
    assert best.learning_rate == 3e-4
    assert max(t["best_return"] for t in data["trials"]) == pytest.approx(data["best"]["eval_return"])
