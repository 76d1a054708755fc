"""Soak test: a native vector env of 1024 pairs driven by random actions with autoreset for
10^7 env-steps; reports errors, resets and memory (RSS after warm-up, at the end, and the
peak), and fails if the memory grows.

    python baselines/soak.py [--steps 10000000] [--envs 1024] [--max-growth-mb 16]
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np

import carfollow


def rss_mb() -> float:
    """Current resident set size [MiB] (Linux)."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * resource.getpagesize() / 2**20


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def soak(steps: int, envs: int, scenario: str = "random", seed: int = 0) -> dict[str, float]:
    vec = carfollow.CarFollowVectorEnv(num_envs=envs, scenario=scenario)
    vec.reset(seed=seed)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, (32, envs, 2)).astype(np.float32)
    batches = max(1, steps // envs)
    warm = min(batches // 10 + 1, 200)
    episodes = 0
    samples = []
    t0 = time.perf_counter()
    for k in range(batches):
        obs, rewards, terminated, truncated, _ = vec.step(actions[k % len(actions)])
        if not (np.isfinite(obs).all() and np.isfinite(rewards).all()):
            raise AssertionError(f"non-finite output at batch {k}")
        episodes += int(np.count_nonzero(terminated | truncated))
        if k == warm:
            rss_warm, peak_warm = rss_mb(), peak_mb()
        if k >= warm and k % max(1, batches // 20) == 0:
            samples.append(rss_mb())
    elapsed = time.perf_counter() - t0
    return {
        "env_steps": batches * envs,
        "episodes_ended": episodes,
        "seconds": elapsed,
        "env_steps_per_s": batches * envs / elapsed,
        "rss_after_warmup_mb": rss_warm,
        "rss_end_mb": rss_mb(),
        "rss_max_sampled_mb": max(samples) if samples else rss_mb(),
        "peak_rss_after_warmup_mb": peak_warm,
        "peak_rss_end_mb": peak_mb(),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=10_000_000)
    p.add_argument("--envs", type=int, default=1024)
    p.add_argument("--max-growth-mb", type=float, default=16.0, help="allowed RSS growth after warm-up")
    args = p.parse_args()
    r = soak(args.steps, args.envs)
    for k, v in r.items():
        print(f"{k:>26}: {v:,.1f}")
    growth = r["rss_end_mb"] - r["rss_after_warmup_mb"]
    print(f"{'rss growth after warm-up':>26}: {growth:+.1f} MiB")
    if growth > args.max_growth_mb:
        raise SystemExit(f"memory grew by {growth:.1f} MiB")


if __name__ == "__main__":
    main()
