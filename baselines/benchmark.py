"""Throughput of carfollow against highway-env, measured in one run on the same machine.

    python baselines/benchmark.py [--seconds 3] [--json results/benchmark.json] [--update-readme]

Cases: one env through ``gym.make``; Gymnasium's ``SyncVectorEnv`` over 16 envs; the native
vector env (Rust batch, GIL released) at 1, 64 and 1024 envs; highway-env's
``lane-keeping-v0`` and ``highway-fast-v0`` through ``gym.make``. Every case steps random
actions with resets (autoreset for vector envs) at carfollow's default rates (control 100 Hz,
physics 1 kHz) and highway-env's defaults, and reports env-steps per second (one env-step = one
policy action in one env) and the ratio to highway-fast-v0.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np

import carfollow  # noqa: F401  (registers the ids)

README = Path(__file__).resolve().parent.parent / "README.md"
MARK_BEGIN, MARK_END = "<!-- benchmark:begin -->", "<!-- benchmark:end -->"


def _timed(step: Callable[[], int], seconds: float) -> float:
    """Runs ``step`` (which returns the env-steps it made) for about ``seconds``; steps/s."""
    step()  # warm-up
    n, t0 = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - t0) < seconds:
        n += step()
    return n / elapsed


def single(env_id: str, seconds: float, **kwargs: object) -> float:
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (4096, *env.action_space.shape)).astype(np.float32)
    k = 0

    def step() -> int:
        nonlocal k
        for _ in range(256):
            _, _, terminated, truncated, _ = env.step(actions[k % len(actions)])
            k += 1
            if terminated or truncated:
                env.reset()
        return 256

    return _timed(step, seconds)


def vector(make: Callable[[], gym.vector.VectorEnv], seconds: float) -> float:
    env = make()
    env.reset(seed=0)
    n = env.num_envs
    actions = np.random.default_rng(0).uniform(-1, 1, (64, n, 2)).astype(np.float32)
    k = 0
    reps = max(1, 4096 // n)

    def step() -> int:
        nonlocal k
        for _ in range(reps):
            env.step(actions[k % len(actions)])
            k += 1
        return reps * n

    return _timed(step, seconds)


def run(seconds: float) -> dict[str, float]:
    results: dict[str, float] = {}
    results["carfollow single env (gym.make)"] = single("carfollow/Random-v0", seconds)
    results["carfollow SyncVectorEnv, 16 envs"] = vector(
        lambda: gym.make_vec("carfollow/Random-v0", num_envs=16, vectorization_mode="sync"), seconds
    )
    for n in (1, 64, 1024):
        results[f"carfollow native vector env, {n} envs"] = vector(
            lambda n=n: gym.make_vec("carfollow/Random-v0", num_envs=n, vectorization_mode="vector_entry_point"),
            seconds,
        )
    try:
        import highway_env  # noqa: F401

        gym.register_envs(highway_env)
        results["highway-env lane-keeping-v0 (gym.make)"] = single("lane-keeping-v0", seconds)
        results["highway-env highway-fast-v0 (gym.make)"] = single("highway-fast-v0", seconds)
    except ImportError:
        print("highway-env is not installed (pip install 'carfollow[bench]'): peer cases skipped")
    return results


def table(results: dict[str, float]) -> str:
    peer = results.get("highway-env highway-fast-v0 (gym.make)")
    lines = ["| case | env-steps/s | vs highway-fast-v0 |", "|---|---:|---:|"]
    for name, rate in results.items():
        ratio = f"{rate / peer:,.0f}x" if peer else "n/a"
        lines.append(f"| {name} | {rate:,.0f} | {ratio} |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=3.0, help="measuring time per case (default 3)")
    p.add_argument("--json", type=Path, help="also write the numbers to this JSON file")
    p.add_argument("--update-readme", action="store_true", help="replace the README's benchmark table")
    args = p.parse_args()
    results = run(args.seconds)
    md = table(results)
    machine = (
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    )
    print(md)
    print(f"\n({machine}; {args.seconds:g} s per case)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"machine": machine, "env_steps_per_s": results}, indent=2))
    if args.update_readme:
        text = README.read_text()
        block = f"{MARK_BEGIN}\n{md}\n{MARK_END}"
        new, count = re.subn(re.escape(MARK_BEGIN) + ".*?" + re.escape(MARK_END), block, text, flags=re.S)
        if count != 1:
            raise SystemExit(f"README.md has no {MARK_BEGIN} ... {MARK_END} block")
        README.write_text(new)
        print("README.md updated")


if __name__ == "__main__":
    main()
