"""Trains a stable-baselines3 agent (PPO, SAC or TD3) on a carfollow environment over the native
batch (``carfollow.CarFollowSB3VecEnv``).

    python baselines/train.py --algo ppo --env carfollow/Random-v0 --timesteps 8000000 --out runs/ppo
    python baselines/train.py --algo ppo --config hp.yaml --set learning_rate=1e-4 --set n_epochs=5

Writes into ``--out``: ``model.zip`` and ``model.json`` (algorithm, env id and kwargs, the
effective env configuration, hyperparameters, seed, time), ``checkpoints/``, the periodic
evaluation (``evaluations.npz``, ``learning_curve.csv`` and ``learning_curve.png``) and, with
``--tensorboard``, TensorBoard logs in ``tb/``.

PPO is the default algorithm: on a 2-core CPU it trains on about 5000 environment steps per
second, where SAC and TD3 manage about 100 (one gradient step per transition). Defaults (see
``DEFAULTS``) are tuned for this task on a 2-core CPU: the agent acts at 20 Hz
(``timing.control_hz = 20``; physics stays at 1 kHz, so the dynamics are the same), which makes
a discount of 0.99 a 5 s horizon, about the time constants of car following. Returns are
comparable across control rates: the reward is per second of driving.

A YAML ``--config`` file may hold ``algo``, ``env``, ``n_envs``, ``env_kwargs`` (any of the env's
configuration sections: ``vehicle``, ``road``, ``sensors``, ``actuators``, ``randomize``, ...) and
``hyperparameters`` (merged over the defaults); ``--domain-randomization`` merges the ranges that
span the benchmark's conditions into the env kwargs, ``--env-kwargs JSON`` any others, and
``--set KEY=VALUE`` overrides one hyperparameter (VALUE is read as YAML; ``1e-4`` is a number).
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback, EvalCallback
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecMonitor

import carfollow
from carfollow.benchmark import DOMAIN_RANDOMIZATION
from carfollow.env import merge_sections
from carfollow.evaluation import rollouts
from carfollow.registration import env_sections
from carfollow.sb3 import CarFollowSB3VecEnv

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

#: The env every algorithm trains on unless told otherwise: the agent acts at 20 Hz.
ENV_KWARGS: dict[str, Any] = {"timing": {"control_hz": 20, "physics_hz": 1000}}

#: Reset seeds of the periodic evaluation episodes (fixed, so the curve compares like with like).
EVAL_SEED = 20_000


class FixedSeeds(VecEnvWrapper):
    """Reseeds the wrapped VecEnv at every reset, so each evaluation runs the same episodes."""

    def __init__(self, venv: VecEnv, seed: int) -> None:
        super().__init__(venv)
        self._seed = seed

    def reset(self) -> np.ndarray:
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


def settings(args: argparse.Namespace) -> dict[str, Any]:
    """The run's settings: defaults, then the YAML file, then the command line."""
    file: dict[str, Any] = yaml.safe_load(args.config.read_text()) if args.config else {}
    algo = args.algo or file.get("algo", "ppo")
    if algo not in ALGOS:
        raise SystemExit(f"--algo must be one of {sorted(ALGOS)}, got {algo!r}")
    s = merge_sections({"algo": algo, "env": "carfollow/Random-v0", "env_kwargs": ENV_KWARGS, **DEFAULTS[algo]}, file)
    s["algo"] = algo
    if args.env:
        s["env"] = args.env
    if args.n_envs:
        s["n_envs"] = args.n_envs
    if args.domain_randomization:
        s["env_kwargs"] = merge_sections(s["env_kwargs"], DOMAIN_RANDOMIZATION)
    if args.env_kwargs:
        s["env_kwargs"] = merge_sections(s["env_kwargs"], json.loads(args.env_kwargs))
    for item in args.set or []:
        key, _, value = item.partition("=")
        if not key or not _:
            raise SystemExit(f"--set takes KEY=VALUE, got {item!r}")
        s["hyperparameters"][key] = parse_value(value)
    return s


def make_model(s: dict[str, Any], env: VecEnv, seed: int, tensorboard: str | None) -> Any:
    hp = dict(s["hyperparameters"])
    if s["algo"] == "td3":
        std = hp.pop("action_noise_std", 0.1)
        hp["action_noise"] = NormalActionNoise(np.zeros(2), std * np.ones(2))
    return ALGOS[s["algo"]]("MlpPolicy", env, seed=seed, verbose=0, tensorboard_log=tensorboard, device="cpu", **hp)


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
    observation (returns are per second of driving, so they compare)."""
    world = {k: v for k, v in env_kwargs.items() if k not in ("timing", "observation")}
    return float(np.mean(eval_returns("smc", env_id, world, episodes)))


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
) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    # Both wrapped alike (SB3 checks the types); training resets once, at the start.
    env = FixedSeeds(VecMonitor(CarFollowSB3VecEnv.from_id(s["env"], s["n_envs"], **s["env_kwargs"])), seed)
    eval_env = FixedSeeds(
        VecMonitor(CarFollowSB3VecEnv.from_id(s["env"], min(eval_episodes, 8), **s["env_kwargs"])), EVAL_SEED
    )
    model = make_model(s, env, seed, str(out / "tb") if tensorboard else None)
    per_batch = max(1, s["n_envs"])
    callbacks = [
        EvalCallback(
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
        "timesteps": timesteps,
        "seed": seed,
        "train_seconds": round(elapsed, 1),
        "carfollow_version": carfollow.__version__,
        "config": env.venv.venv.config,
        "reference_return_on_eval_episodes": reference,
    }
    (out / "model.json").write_text(json.dumps(meta, indent=2, default=str))
    learning_curve(out, reference)
    return out / "model.zip"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algo", choices=sorted(ALGOS), help="algorithm (default: ppo, or the YAML file's)")
    p.add_argument("--env", choices=list(carfollow.ENV_IDS), help="environment id (default carfollow/Random-v0)")
    p.add_argument("--timesteps", type=int, default=600_000, help="environment steps (default 600000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-envs", type=int, help="envs in the batch (default per algorithm)")
    p.add_argument(
        "--domain-randomization",
        action="store_true",
        help="train over the ranges that span the benchmark's conditions (carfollow.benchmark.DOMAIN_RANDOMIZATION)",
    )
    p.add_argument("--env-kwargs", help='JSON overrides of the env configuration, e.g. \'{"observation": "full"}\'')
    p.add_argument("--config", type=Path, help="YAML file with algo, env, n_envs, env_kwargs, hyperparameters")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override one hyperparameter")
    p.add_argument("--out", type=Path, default=Path("runs/agent"), help="output directory")
    p.add_argument("--eval-every", type=int, default=25_000, help="environment steps between evaluations")
    p.add_argument("--eval-episodes", type=int, default=8, help="episodes per evaluation")
    p.add_argument("--checkpoint-every", type=int, default=100_000, help="environment steps between checkpoints")
    p.add_argument("--tensorboard", action="store_true", help="write TensorBoard logs to OUT/tb")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = p.parse_args()
    s = settings(args)
    path = train(
        s,
        args.timesteps,
        args.seed,
        args.out,
        args.eval_every,
        args.eval_episodes,
        args.checkpoint_every,
        args.tensorboard,
        not args.no_progress,
    )
    print(f"saved {path} ({json.loads(path.with_suffix('.json').read_text())['train_seconds']} s)")


if __name__ == "__main__":
    main()
