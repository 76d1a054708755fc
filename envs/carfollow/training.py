"""Training stable-baselines3 agents on carfollow envs over the native batch
(``carfollow.CarFollowSB3VecEnv``): the defaults per algorithm, the model, the fixed evaluation
episodes and the learning curve, shared by ``baselines/train.py`` (the command line), the Tune
sweep (``baselines/sweep.py``, whose trials run :func:`tune_trial` in Ray's workers) and the
sampling benchmark. Needs the ``rl`` extra (and ``ray`` for the sweep).

PPO is the default algorithm: on a 2-core CPU it trains on about 5000 environment steps per
second, where SAC and TD3 manage about 100 (one gradient step per transition). Defaults (see
``DEFAULTS``) are tuned for this task on a 2-core CPU: the agent acts at 20 Hz
(``timing.control_hz = 20``; physics stays at 1 kHz, so the dynamics are the same), which makes
a discount of 0.99 a 5 s horizon, about the time constants of car following. Returns are
comparable across control rates: the reward is per second of driving.
"""

from __future__ import annotations

import csv
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback, EvalCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.utils import LinearSchedule
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecMonitor
from torch import nn

import carfollow
from carfollow.env import merge_sections
from carfollow.errors import ConfigError
from carfollow.evaluation import rollouts, split_agent
from carfollow.policies import env_config
from carfollow.registration import env_sections
from carfollow.sb3 import CarFollowSB3VecEnv

__all__ = [
    "ACTIVATIONS",
    "ALGOS",
    "DEFAULTS",
    "ENV_KWARGS",
    "EVAL_SEED",
    "FixedSeeds",
    "PRESETS",
    "activation",
    "defaults",
    "eval_returns",
    "learning_curve",
    "make_model",
    "parse_value",
    "schedule",
    "reference_return",
    "train",
    "tune_trial",
    "write_meta",
]

ALGOS = {"ppo": PPO, "sac": SAC, "td3": TD3}

#: What SAC and TD3 share: a large replay buffer, one update per collected transition.
_OFF_POLICY: dict[str, Any] = {
    "buffer_size": 1_000_000,
    "learning_starts": 10_000,
    "batch_size": 256,
    "tau": 0.005,
    "gamma": 0.99,
    "train_freq": 1,
    "gradient_steps": -1,  # as many updates as transitions collected (4 per batch step)
}

#: Per algorithm: envs in the batch and the hyperparameters given to the SB3 class.
DEFAULTS: dict[str, dict[str, Any]] = {
    "sac": {
        "n_envs": 4,
        "hyperparameters": {
            **_OFF_POLICY,
            "learning_rate": 3e-4,
            "ent_coef": "auto",
            "policy_kwargs": {"net_arch": [256, 256]},
        },
    },
    "td3": {
        "n_envs": 4,
        "hyperparameters": {
            **_OFF_POLICY,
            "learning_rate": 1e-3,
            "action_noise_std": 0.1,  # Gaussian exploration noise on the [-1, 1] actions
            "policy_kwargs": {"net_arch": [400, 300]},
        },
    },
    "ppo": {
        "n_envs": 16,
        "hyperparameters": {
            "learning_rate": 3e-4,
            "n_steps": 256,  # 4096 transitions per update
            "batch_size": 512,
            "n_epochs": 10,
            "gamma": 0.99,
            "gae_lambda": 0.95,
            "clip_range": 0.2,
            "ent_coef": 0.0,
            "vf_coef": 0.5,
            "max_grad_norm": 0.5,
            "policy_kwargs": {"net_arch": {"pi": [256, 256], "vf": [256, 256]}, "log_std_init": -1.0},
        },
    },
}

# The fast preset, which fast_wide varies (see PRESETS).
_FAST: dict[str, Any] = {
    "n_envs": 128,
    "hyperparameters": {
        "learning_rate": 1e-3,
        "n_steps": 64,
        "batch_size": 2048,
        "n_epochs": 5,
        "policy_kwargs": {"net_arch": {"pi": [64, 64], "vf": [64, 64]}, "log_std_init": -1.0},
    },
}
#: Named configurations over ``DEFAULTS`` (``baselines/train.py --preset NAME``). ``fast``: PPO at
#: the speed of the env. The defaults' learner dominates their time (2 x 256 networks, 80
#: minibatches of 512 per 4096 samples); the observation has 17 entries and the command 2, so
#: 2 x 64 networks suffice, and 128 envs of the native batch fill 8192-sample rollouts that 5
#: epochs of 2048-sample minibatches learn from at a learning rate of 1e-3 (the larger batch takes
#: the larger step). 66-75 k env-steps/s end to end on a quiet 2-core AVX-512 machine, 8-10x the
#: defaults (31-48 k when it is busy), and 27 k, 7x, on a 2-core AVX2 one
#: (``baselines/benchmark.py --training``); it
#: learns the first 95 % of the defaults' score sooner, but levels off below it (docs: learned
#: controllers).
PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "ppo": {
        "fast": _FAST,
        # The fast batch with 2 x 128 networks, at 0.7-0.8x its speed: over five seeds of 5 M steps
        # (about 4 min each on 2 AVX2 cores) its mean held-out score reaches the defaults',
        # which the 2 x 64 networks never reach (docs: learned controllers).
        "fast_wide": merge_sections(
            _FAST, {"hyperparameters": {"policy_kwargs": {"net_arch": {"pi": [128, 128], "vf": [128, 128]}}}}
        ),
        # The fast batch with the 2 x 64 actor and a 2 x 128 critic: what the 2 x 64 networks lack
        # is the value estimate's capacity, and the actor's passes are the rollouts' too. At
        # 0.75-0.9x fast's speed (53 k env-steps/s on a quiet 2-core AVX-512 machine) and 1.2-1.5x
        # fast_wide's, its held-out mean over five seeds of 5 M steps reaches the defaults' score
        # (docs: learned controllers). fast_wide with 4 epochs instead ran as fast, but two of its
        # five seeds fell back.
        "fast_critic": merge_sections(
            _FAST, {"hyperparameters": {"policy_kwargs": {"net_arch": {"pi": [64, 64], "vf": [128, 128]}}}}
        ),
    },
}

#: The env every algorithm trains on unless told otherwise: the agent acts at 20 Hz.
ENV_KWARGS: dict[str, Any] = {"timing": {"control_hz": 20, "physics_hz": 1000}}

#: Reset seeds of the periodic evaluation episodes (fixed, so the curve compares like with like).
EVAL_SEED = 20_000


class TimedEval(EvalCallback):
    """SB3's ``EvalCallback`` that also writes, beside ``evaluations.npz``, ``eval_times.csv``:
    the env-steps and the wall-clock seconds since training started at every evaluation, for
    curves against time (``baselines/learning_curves.py --time``)."""

    def _on_training_start(self) -> None:
        super()._on_training_start()
        self._t0 = time.perf_counter()
        self._rows: list[tuple[int, float]] = []

    def _on_step(self) -> bool:
        before = len(self.evaluations_timesteps)
        go_on = super()._on_step()
        if len(self.evaluations_timesteps) > before and self.log_path is not None:
            self._rows.append((self.num_timesteps, time.perf_counter() - self._t0))
            with open(Path(self.log_path).parent / "eval_times.csv", "w", newline="") as f:
                w = csv.writer(f)
                w.writerow(["timesteps", "seconds"])
                w.writerows(self._rows)
        return go_on


class StopAfter(BaseCallback):
    """Stops training after ``seconds`` of wall-clock time (for throughput measurements)."""

    def __init__(self, seconds: float) -> None:
        super().__init__()
        self._seconds = seconds

    def _on_training_start(self) -> None:
        self._t0 = time.perf_counter()

    def _on_step(self) -> bool:
        return time.perf_counter() - self._t0 < self._seconds


class FixedSeeds(VecEnvWrapper):
    """Reseeds the wrapped VecEnv at every reset, so each evaluation runs the same episodes."""

    def __init__(self, venv: VecEnv, seed: int) -> None:
        super().__init__(venv)
        self._seed = seed

    def reset(self) -> Any:
        self.venv.seed(self._seed)
        return self.venv.reset()

    def step_wait(self) -> Any:
        return self.venv.step_wait()


def parse_value(text: str) -> Any:
    """A command-line value as YAML reads it, except that numbers in exponent notation are
    numbers (YAML 1.1, which PyYAML reads, takes ``1e-4`` for a string)."""
    value = yaml.safe_load(text)
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            pass
    return value


#: Hyperparameters that take a schedule: ``"lin_X"`` (rl-baselines3-zoo's notation) decays
#: linearly from ``X`` at the start to 0 at the last step.
SCHEDULED = ("learning_rate", "clip_range")


def schedule(name: str, value: Any) -> Any:
    """``value`` of hyperparameter ``name``, with ``"lin_X"`` as SB3's linear schedule."""
    if not isinstance(value, str):
        return value
    start = None
    if value.startswith("lin_"):
        try:
            start = float(value[4:])
        except ValueError:
            pass
    if start is None or not np.isfinite(start) or start <= 0:
        raise ConfigError(f"{name} = {value!r}; allowed: a number > 0, or 'lin_X' (linear from X > 0 to 0)")
    return LinearSchedule(start, 0.0, 1.0)


#: ``policy_kwargs.activation_fn`` by name, as a YAML file or ``--set`` gives it (SB3 takes the
#: torch module class; tanh is its default for PPO).
ACTIVATIONS: dict[str, type[nn.Module]] = {
    "tanh": nn.Tanh,
    "relu": nn.ReLU,
    "elu": nn.ELU,
    "leaky_relu": nn.LeakyReLU,
    "silu": nn.SiLU,
}


def activation(value: Any) -> Any:
    """The torch module class named ``value`` (a key of ``ACTIVATIONS``), or ``value`` if it is one."""
    if isinstance(value, type):
        return value
    if value not in ACTIVATIONS:
        raise ConfigError(f"policy_kwargs.activation_fn = {value!r}; allowed: {', '.join(ACTIVATIONS)}")
    return ACTIVATIONS[value]


def make_model(s: dict[str, Any], env: VecEnv, seed: int, tensorboard: str | None) -> Any:
    hp = dict(s["hyperparameters"])
    if "activation_fn" in hp.get("policy_kwargs", {}):
        hp["policy_kwargs"] = {**hp["policy_kwargs"], "activation_fn": activation(hp["policy_kwargs"]["activation_fn"])}
    for name in SCHEDULED:
        if name in hp:
            hp[name] = schedule(name, hp[name])
    if s["algo"] == "td3":
        std = hp.pop("action_noise_std", 0.1)
        hp["action_noise"] = NormalActionNoise(np.zeros(2), std * np.ones(2))
    model = ALGOS[s["algo"]]("MlpPolicy", env, seed=seed, verbose=0, tensorboard_log=tensorboard, device="cpu", **hp)
    if tensorboard is None:
        # SB3's own logger writes nothing at verbose 0, but makes an empty folder in the system's
        # temporary directory for each run; this one records the same values and makes none.
        model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def eval_returns(spec: str, env_id: str, env_kwargs: dict[str, Any], episodes: int, policy: Any = None) -> np.ndarray:
    """Returns of a policy (``spec``, or ``policy`` made already) on the fixed evaluation
    episodes: reset seeds ``EVAL_SEED``, ``EVAL_SEED + 1``, ... of ``env_id`` configured by
    ``env_kwargs`` over its registered sections; deterministic actions."""
    scenario, registered = env_sections(env_id)
    seeds = [EVAL_SEED + i for i in range(episodes)]
    eps = rollouts(spec, [scenario] * episodes, seeds, merge_sections(registered, env_kwargs), policy=policy)
    return np.array([e["return"] for e in eps])


def reference_return(env_id: str, env_kwargs: dict[str, Any], episodes: int) -> float:
    """The sliding-mode reference's mean return on the evaluation episodes: the same world
    (the env kwargs' sections, randomisation included), at its own default rate and
    observation and action (returns are per second of driving, so they compare)."""
    return float(np.mean(eval_returns("smc", env_id, split_agent(env_kwargs)[1], episodes)))


def learning_curve(out: Path, reference: float | None = None) -> None:
    """``evaluations.npz`` (written by the evaluation callback) as CSV and PNG, with the
    reference controller's return on the same episodes as a dashed line."""
    path = out / "evaluations.npz"
    if not path.exists():
        return
    data = np.load(path)
    steps, returns = data["timesteps"], data["results"]
    with (out / "learning_curve.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["timesteps", "mean_return", "std_return"])
        for t, r in zip(steps, returns, strict=True):
            w.writerow([int(t), float(np.mean(r)), float(np.std(r))])
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 3.5), layout="constrained")
    ax = fig.subplots()
    m, sd = returns.mean(axis=1), returns.std(axis=1)
    ax.plot(steps, m, color="tab:blue")
    ax.fill_between(steps, m - sd, m + sd, color="tab:blue", alpha=0.2)
    if reference is not None:
        ax.axhline(reference, color="tab:red", ls="--", label=f"sliding-mode reference ({reference:.1f})")
        ax.legend(loc="lower right", fontsize=8)
    ax.set(xlabel="environment steps", ylabel="evaluation return (s of good driving)", title=out.name)
    fig.savefig(out / "learning_curve.png", dpi=110)


def train(
    s: dict[str, Any],
    timesteps: int,
    seed: int,
    out: Path,
    eval_every: int,
    eval_episodes: int,
    checkpoint_every: int,
    tensorboard: bool,
    progress: bool,
    max_seconds: float | None = None,
    command: str | None = None,
) -> Path:
    """Trains the run ``s`` for ``timesteps`` env-steps (or until ``max_seconds`` of wall-clock
    time) with ``seed`` into ``out``: the model, its ``model.json`` (with ``command``, the command
    line that made it, if given), the periodic evaluation (every ``eval_every`` steps,
    ``eval_episodes`` fixed episodes) and its curve, checkpoints."""
    out.mkdir(parents=True, exist_ok=True)
    # Both wrapped alike (SB3 checks the types); training resets once, at the start.
    env = FixedSeeds(VecMonitor(CarFollowSB3VecEnv.from_id(s["env"], s["n_envs"], **s["env_kwargs"])), seed)
    eval_env = FixedSeeds(
        VecMonitor(CarFollowSB3VecEnv.from_id(s["env"], min(eval_episodes, 8), **s["env_kwargs"])), EVAL_SEED
    )
    model = make_model(s, env, seed, str(out / "tb") if tensorboard else None)
    per_batch = max(1, s["n_envs"])
    callbacks = [
        TimedEval(
            eval_env,
            n_eval_episodes=eval_episodes,
            eval_freq=max(1, eval_every // per_batch),
            log_path=str(out),
            best_model_save_path=str(out / "best"),
            deterministic=True,
            verbose=0,
        ),
        CheckpointCallback(save_freq=max(1, checkpoint_every // per_batch), save_path=str(out / "checkpoints")),
    ]
    if max_seconds is not None:
        callbacks.append(StopAfter(max_seconds))
    t0 = time.time()
    model.learn(total_timesteps=timesteps, callback=CallbackList(callbacks), progress_bar=progress)
    elapsed = time.time() - t0
    model.save(out / "model.zip")
    reference = reference_return(s["env"], s["env_kwargs"], min(eval_episodes, 8))
    meta = {
        "algo": s["algo"],
        "env_id": s["env"],
        "env_kwargs": s["env_kwargs"],
        "n_envs": s["n_envs"],
        "hyperparameters": s["hyperparameters"],
        "timesteps": model.num_timesteps,
        "seed": seed,
        "train_seconds": round(elapsed, 1),
        "carfollow_version": carfollow.__version__,
        "config": env_config(env),
        "reference_return_on_eval_episodes": reference,
    }
    if command is not None:
        meta["command"] = command
    write_meta(out, meta)
    learning_curve(out, reference)
    return out / "model.zip"


def write_meta(out: Path, meta: dict[str, Any]) -> None:
    """A run's sidecar: ``model.json`` beside the final model, and the same beside the checkpoint
    that scored best on the evaluation episodes (``best/best_model.zip``), so that either loads
    as a policy spec with the env it was trained for."""
    (out / "model.json").write_text(json.dumps(meta, indent=2, default=str))
    if (out / "best" / "best_model.zip").exists():
        best = {**meta, "checkpoint": "best mean return on the evaluation episodes (EvalCallback)"}
        (out / "best" / "best_model.json").write_text(json.dumps(best, indent=2, default=str))


def defaults(algo: str = "ppo", env_id: str = "carfollow/Random-v0", preset: str | None = None) -> dict[str, Any]:
    """A run's settings before any file or command line: the algorithm, the env and its kwargs,
    ``n_envs`` and the hyperparameters (``DEFAULTS``, with ``PRESETS[algo][preset]`` over them)."""
    s = merge_sections({"algo": algo, "env": env_id, "env_kwargs": ENV_KWARGS}, DEFAULTS[algo])
    if preset is None:
        return s
    presets = PRESETS.get(algo, {})
    if preset not in presets:
        raise ConfigError(f"preset = {preset!r} for {algo}; allowed: {', '.join(presets) or 'none'}")
    # Network shapes are replaced whole, not merged key by key.
    over = presets[preset]
    s = merge_sections(s, over)
    if "policy_kwargs" in over.get("hyperparameters", {}):
        s["hyperparameters"]["policy_kwargs"] = dict(over["hyperparameters"]["policy_kwargs"])
    return s


#: The metric a Tune trial reports.
TUNE_METRIC = "eval_return"


def tune_trial(config: dict[str, Any]) -> None:
    """One trial of a Tune sweep (Tune's function API): trains ``config["settings"]`` with the
    hyperparameters ``config["hp"]`` and seed ``config["seed"]`` in ``config["reports"]`` chunks of
    ``config["chunk"]`` steps, reporting the mean return on the fixed evaluation episodes (and a
    checkpoint of the model) after each."""
    from ray import tune

    s = merge_sections(config["settings"], {"hyperparameters": config["hp"]})
    seed, chunk, episodes = config["seed"], config["chunk"], config["eval_episodes"]
    env = FixedSeeds(VecMonitor(CarFollowSB3VecEnv.from_id(s["env"], s["n_envs"], threads=1, **s["env_kwargs"])), seed)
    model = make_model(s, env, seed, None)
    for _ in range(config["reports"]):
        model.learn(total_timesteps=chunk, reset_num_timesteps=False)
        returns = eval_returns("ppo", s["env"], s["env_kwargs"], episodes, policy=model)
        with tempfile.TemporaryDirectory() as tmp:
            model.save(Path(tmp) / "model.zip")
            meta = {"algo": "ppo", "env_id": s["env"], "env_kwargs": s["env_kwargs"], "n_envs": s["n_envs"],
                    "hyperparameters": s["hyperparameters"], "timesteps": model.num_timesteps,
                    "seed": seed}  # fmt: skip
            (Path(tmp) / "model.json").write_text(json.dumps(meta, indent=2, default=str))
            tune.report(
                {TUNE_METRIC: float(np.mean(returns)), "timesteps": model.num_timesteps},
                checkpoint=tune.Checkpoint.from_directory(tmp),
            )
