"""Trains an RLlib agent (PPO or SAC, RLlib's new API stack) on a carfollow environment, on this
machine or on a Ray cluster.

    python baselines/train_rllib.py --algo ppo --env carfollow/Random-v0 --address local \
        --num-env-runners 2 --timesteps 1000000 --out runs/rllib_ppo
    RAY_ADDRESS=http://HEAD:8265 ray job submit -- \
        python baselines/train_rllib.py --address auto --num-env-runners 16 --out /shared/runs/ppo

``--address``: ``local`` starts a Ray instance in this process (all of this machine's CPUs),
``auto`` joins the cluster this machine belongs to (``ray start``, or the job that ``ray job
submit`` runs), ``ray://HOST:PORT`` connects through Ray Client. Each of the
``--num-env-runners`` runners (one CPU each) steps ``--num-envs-per-env-runner`` envs through the
native batch (``carfollow.rllib.configure``; ``--python-loop`` for RLlib's own loop over single
envs). With ``--multi-agent`` (``carfollow/Platoon-v0`` only) every follower of the platoon is an
agent and all share one policy (RLlib's PettingZoo wrapper over the platoon's parallel env).

The env is ``baselines/train.py``'s: the agent acts at 20 Hz, and ``--env-kwargs`` /
``--domain-randomization`` change it the same way. Every ``--eval-every`` environment steps the
policy plays the same fixed evaluation episodes as ``train.py``'s (reset seeds 20000, 20001, ...;
deterministic actions), so the learning curves of both libraries compare. Writes into ``--out``:
``model.rllib`` (the policy's RLlib module) with its ``model.json`` sidecar, which
``carfollow simulate``, ``baselines/evaluate.py`` and ``carfollow benchmark`` take like an SB3
``model.zip``; ``checkpoints/`` (whole-algorithm checkpoints, ``Algorithm.from_checkpoint``);
``evaluations.npz``, ``learning_curve.csv`` and ``learning_curve.png``.

``--set KEY=VALUE`` overrides one of ``config.training(...)``'s arguments (VALUE read as YAML),
e.g. ``--set lr=1e-4 --set num_epochs=5``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import ray
from ray.rllib.utils.metrics import NUM_ENV_STEPS_SAMPLED_LIFETIME

import carfollow
from carfollow import cluster, rllib
from carfollow.cli import json_sections
from carfollow.conditions import DOMAIN_RANDOMIZATION
from carfollow.env import merge_sections
from carfollow.training import ENV_KWARGS, eval_returns, learning_curve, parse_value, reference_return


def run(
    algo_name: str,
    env_id: str,
    env_kwargs: dict[str, Any],
    timesteps: int,
    out: Path,
    num_env_runners: int,
    envs_per_runner: int | None = None,
    seed: int = 0,
    overrides: dict[str, Any] | None = None,
    eval_every: int = 25_000,
    eval_episodes: int = 8,
    checkpoint_every: int = 100_000,
    multi_agent: bool = False,
    native: bool = True,
    progress: bool = True,
) -> Path:
    """Trains until ``timesteps`` environment steps are sampled; returns the saved policy."""
    out.mkdir(parents=True, exist_ok=True)
    config = rllib.algorithm_config(
        algo_name, env_id, env_kwargs, num_env_runners, envs_per_runner, seed, overrides or {}, multi_agent, native
    )
    algo = config.build_algo()
    steps, next_eval, next_ckpt = 0, 0, checkpoint_every
    curve_steps: list[int] = []
    curve: list[np.ndarray] = []
    t0 = time.time()
    try:
        while True:
            if steps >= next_eval or steps >= timesteps:
                curve_steps.append(steps)
                policy = rllib.RLlibPolicy(rllib.module_of(algo))
                curve.append(eval_returns("rllib", env_id, env_kwargs, eval_episodes, policy))
                np.savez(out / "evaluations.npz", timesteps=np.array(curve_steps), results=np.stack(curve))
                next_eval = steps + eval_every
                if progress:
                    print(f"{steps:>10d} steps  eval return {curve[-1].mean():8.2f}  ({time.time() - t0:.0f} s)")
            if steps >= timesteps:
                break
            steps = int(algo.train()[NUM_ENV_STEPS_SAMPLED_LIFETIME])
            if steps >= next_ckpt:
                algo.save_to_path(str((out / "checkpoints" / f"step_{steps}").resolve()))
                next_ckpt = steps + checkpoint_every
        elapsed = time.time() - t0
        reference = reference_return(env_id, env_kwargs, min(eval_episodes, 8))
        meta = {
            "algo": f"rllib-{algo_name}",
            "env_id": env_id,
            "env_kwargs": env_kwargs,
            "multi_agent": multi_agent,
            "num_env_runners": num_env_runners,
            "envs_per_runner": config.num_envs_per_env_runner,
            "training": {**rllib.DEFAULTS[algo_name]["training"], **(overrides or {})},
            "timesteps": steps,
            "seed": seed,
            "train_seconds": round(elapsed, 1),
            "carfollow_version": carfollow.__version__,
            "ray_version": ray.__version__,
            "reference_return_on_eval_episodes": reference,
        }
        path = rllib.save(algo, out, meta)
    finally:
        algo.stop()
    learning_curve(out, reference)
    return path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algo", choices=sorted(rllib.DEFAULTS), default="ppo")
    p.add_argument("--env", choices=list(carfollow.ENV_IDS), default="carfollow/Random-v0")
    p.add_argument("--address", default="local", help="local, auto, or ray://HOST:PORT (default local)")
    p.add_argument("--num-env-runners", type=int, default=2, help="env runners, one CPU each (default 2)")
    p.add_argument("--num-envs-per-env-runner", type=int, help="envs per runner (default: 16 for PPO, 4 for SAC)")
    p.add_argument("--timesteps", type=int, default=1_000_000, help="environment steps (default 1000000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--multi-agent", action="store_true", help="every platoon follower an agent, one shared policy")
    p.add_argument("--python-loop", action="store_true", help="RLlib's loop over single envs, not the native batch")
    p.add_argument("--domain-randomization", action="store_true", help="as train.py's")
    p.add_argument("--env-kwargs", type=json_sections, help="JSON overrides of the env configuration")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override one config.training argument")
    p.add_argument("--out", type=Path, default=Path("runs/rllib"))
    p.add_argument("--eval-every", type=int, default=25_000, help="environment steps between evaluations")
    p.add_argument("--eval-episodes", type=int, default=8, help="episodes per evaluation")
    p.add_argument("--checkpoint-every", type=int, default=100_000, help="environment steps between checkpoints")
    args = p.parse_args()
    env_kwargs = ENV_KWARGS
    if args.domain_randomization:
        env_kwargs = merge_sections(env_kwargs, DOMAIN_RANDOMIZATION)
    if args.env_kwargs:
        env_kwargs = merge_sections(env_kwargs, args.env_kwargs)
    overrides = {}
    for item in args.set or []:
        key, sep, value = item.partition("=")
        if not key or not sep:
            raise SystemExit(f"--set takes KEY=VALUE, got {item!r}")
        overrides[key] = parse_value(value)
    cluster.connect(args.address)
    path = run(
        args.algo, args.env, env_kwargs, args.timesteps, args.out, args.num_env_runners, args.num_envs_per_env_runner,
        args.seed, overrides, args.eval_every, args.eval_episodes, args.checkpoint_every, args.multi_agent,
        not args.python_loop,
    )  # fmt: skip
    print(f"saved {path} ({json.loads(path.with_suffix('.json').read_text())['train_seconds']} s)")


if __name__ == "__main__":
    main()
