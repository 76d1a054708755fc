"""Trains a stable-baselines3 agent (PPO, SAC or TD3) on a carfollow environment over the native
batch (``carfollow.CarFollowSB3VecEnv``).

    python baselines/train.py --algo ppo --env carfollow/Random-v0 --timesteps 8000000 --out runs/ppo
    python baselines/train.py --algo ppo --config hp.yaml --set learning_rate=1e-4 --set n_epochs=5
    python baselines/train.py --preset fast --domain-randomization --timesteps 5000000 --out runs/ppo_dr

Writes into ``--out``: ``model.zip`` and ``model.json`` (algorithm, env id and kwargs, the
effective env configuration, hyperparameters, seed, time), ``checkpoints/``, the periodic
evaluation (``evaluations.npz``, ``learning_curve.csv`` and ``learning_curve.png``) and, with
``--tensorboard``, TensorBoard logs in ``tb/``.

The defaults per algorithm and the training itself are ``carfollow.training``'s (PPO by default;
the agent acts at 20 Hz).

A YAML ``--config`` file may hold ``algo``, ``env``, ``n_envs``, ``env_kwargs`` (any of the env's
configuration sections: ``vehicle``, ``road``, ``sensors``, ``actuators``, ``randomize``, ...) and
``hyperparameters`` (merged over the defaults, or over a ``--preset``'s: ``fast`` trains PPO at
27-75 k env-steps/s depending on the CPU and how busy it is, ``fast_critic`` (a 2 x 128 critic) and
``fast_wide`` (2 x 128 networks) at 0.75-0.9x and 0.6-0.7x that and reach the defaults' score; see
``carfollow.training.PRESETS``); ``--domain-randomization`` merges the ranges that span the
benchmark's conditions into the env kwargs, ``--env-kwargs JSON`` any others, and
``--set KEY=VALUE`` overrides one hyperparameter (VALUE is read as YAML; ``1e-4`` is a number).
``learning_rate`` and ``clip_range`` also take ``lin_X``, rl-baselines3-zoo's linear schedule
from X at the start to 0 at the last step (``--set learning_rate=lin_1e-3``).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path
from typing import Any

import yaml

import carfollow
from carfollow.cli import json_sections
from carfollow.conditions import DOMAIN_RANDOMIZATION
from carfollow.env import merge_sections
from carfollow.training import ALGOS, defaults, parse_value, train


def settings(args: argparse.Namespace) -> dict[str, Any]:
    """The run's settings: defaults, then the YAML file, then the command line."""
    file: dict[str, Any] = yaml.safe_load(args.config.read_text()) if args.config else {}
    algo = args.algo or file.get("algo", "ppo")
    if algo not in ALGOS:
        raise SystemExit(f"--algo must be one of {sorted(ALGOS)}, got {algo!r}")
    s = merge_sections(
        defaults(algo, preset=args.preset or file.get("preset")), {k: v for k, v in file.items() if k != "preset"}
    )
    s["algo"] = algo
    if args.env:
        s["env"] = args.env
    if args.n_envs:
        s["n_envs"] = args.n_envs
    if args.domain_randomization:
        s["env_kwargs"] = merge_sections(s["env_kwargs"], DOMAIN_RANDOMIZATION)
    if args.env_kwargs:
        s["env_kwargs"] = merge_sections(s["env_kwargs"], args.env_kwargs)
    for item in args.set or []:
        key, _, value = item.partition("=")
        if not key or not _:
            raise SystemExit(f"--set takes KEY=VALUE, got {item!r}")
        s["hyperparameters"][key] = parse_value(value)
    return s


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algo", choices=sorted(ALGOS), help="algorithm (default: ppo, or the YAML file's)")
    p.add_argument("--env", choices=list(carfollow.ENV_IDS), help="environment id (default carfollow/Random-v0)")
    p.add_argument("--timesteps", type=int, default=600_000, help="environment steps (default 600000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--preset",
        help="a named configuration over the defaults (carfollow.training.PRESETS: ppo 'fast', 'fast_wide', "
        "'fast_critic')",
    )
    p.add_argument("--n-envs", type=int, help="envs in the batch (default per algorithm)")
    p.add_argument(
        "--domain-randomization",
        action="store_true",
        help="train over the ranges that span the benchmark's conditions (carfollow.conditions.DOMAIN_RANDOMIZATION)",
    )
    p.add_argument(
        "--env-kwargs",
        type=json_sections,
        help='JSON overrides of the env configuration, e.g. \'{"observation": "full"}\'',
    )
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
        # The command that made the model, in its sidecar (shipped with the pretrained policies).
        command=" ".join(["python", "baselines/train.py", *map(shlex.quote, sys.argv[1:])]),
    )
    print(f"saved {path} ({json.loads(path.with_suffix('.json').read_text())['train_seconds']} s)")


if __name__ == "__main__":
    main()
