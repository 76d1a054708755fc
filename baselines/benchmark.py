"""Throughput of carfollow against highway-env, measured in one run on the same machine.

    python baselines/benchmark.py [--seconds 3] [--json results/benchmark.json] [--update-docs]
    python baselines/benchmark.py --sampling [--seconds 3] [--update-docs]
    python baselines/benchmark.py --controllers [--seconds 3] [--update-docs]
    python baselines/benchmark.py --training [--seconds 60] [--update-docs]

Cases: one env through ``gym.make``; Gymnasium's ``SyncVectorEnv`` over 16 envs; the native
vector env (Rust batch, GIL released) at 1, 64 and 1024 envs; highway-env's
``lane-keeping-v0`` and ``highway-fast-v0`` through ``gym.make``. Every case steps random
actions with resets (autoreset for vector envs) at carfollow's default rates (control 100 Hz,
physics 1 kHz) and highway-env's defaults, and reports env-steps per second (one env-step = one
policy action in one env) and the ratio to highway-fast-v0.

``--sampling`` (the ``rl`` and ``ray`` extras) measures instead what training sees: environment
steps per second with the PPO policy network in the loop (``baselines/train.py``'s and
``train_rllib.py``'s, 2 x 256 tanh), 16 envs per sampler, at their 20 Hz control rate.
SB3's rollout collection (``PPO.collect_rollouts`` into its buffer, over
``CarFollowSB3VecEnv``); one RLlib env runner in this process over the native batch
(``carfollow.rllib.configure``) and over RLlib's own loop of single envs; and one, then two,
remote RLlib env runners (Ray actors, native batch; two sample at once), their episodes sent
back to this process as training does, once with every key of the env's info (RLlib ships each
step's info with its episodes; ``carfollow.rllib`` keeps only ``termination_reason`` by default).

``--training`` (the ``rl`` extra) measures PPO training end to end, as ``baselines/train.py``
runs it (rollouts with the policy in the loop, the updates, the periodic evaluation every 100 k
steps on 8 episodes), ``--seconds`` of it with the defaults and as many with each preset
(``carfollow.training.PRESETS``), and reports env-steps per second and the ratio to the defaults;
beside each, the rate that its updates alone would allow in bare torch (the arithmetic any PPO
library does per sample, which bounds the end-to-end rate from above).

``--controllers`` measures the built-in controllers' wall time per control step (one
``predict`` on one env of ``Random-v0``, resets included): mean and 99th percentile against
the 10 ms control period, for the MPC also at 20 Hz (``every`` = 5).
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
from typing import Any

import gymnasium as gym
import numpy as np

import carfollow  # noqa: F401  (registers the ids)

#: The pages whose tables the measurements replace (each table lives on one page).
DOCS = Path(__file__).resolve().parent.parent / "docs"
MARK_BEGIN, MARK_END = "<!-- benchmark:begin -->", "<!-- benchmark:end -->"
SAMPLING_BEGIN, SAMPLING_END = "<!-- sampling:begin -->", "<!-- sampling:end -->"
CONTROLLERS_BEGIN, CONTROLLERS_END = "<!-- controllers:begin -->", "<!-- controllers:end -->"
TRAINING_BEGIN, TRAINING_END = "<!-- training:begin -->", "<!-- training:end -->"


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


def sampling(seconds: float) -> dict[str, float]:
    """Env-steps/s of the samplers that training uses, policy in the loop (see the docstring)."""
    import ray
    from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner
    from stable_baselines3.common.vec_env import VecMonitor

    from carfollow import cluster, rllib
    from carfollow.sb3 import CarFollowSB3VecEnv
    from carfollow.training import ENV_KWARGS, defaults, make_model

    env_id, kwargs, n = "carfollow/Random-v0", ENV_KWARGS, 16
    results: dict[str, float] = {}
    s = {**defaults("ppo", env_id), "n_envs": n}
    model = make_model(s, VecMonitor(CarFollowSB3VecEnv.from_id(env_id, n, threads=1, **kwargs)), 0, None)
    _, callback = model._setup_learn(10**9, None)

    def sb3() -> int:
        model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=model.n_steps)
        return model.n_steps * n

    results[f"SB3 PPO rollouts, {n} envs (native batch)"] = _timed(sb3, seconds)

    def rllib_config(runners: int, native: bool, infos: dict[str, object] | None = None) -> object:
        env_kwargs = {**kwargs, **(infos or {})}
        return rllib.algorithm_config("ppo", env_id, env_kwargs, runners, n, 0, {}, native=native)

    for native, label in ((True, "native batch"), (False, "RLlib's loop of single envs")):
        runner = SingleAgentEnvRunner(config=rllib_config(0, native))
        results[f"RLlib env runner, {n} envs ({label})"] = _timed(
            lambda runner=runner: sum(len(e) for e in runner.sample(num_timesteps=4096)), seconds
        )
    cluster.connect("local")
    for runners, infos in ((1, {"info_keys": None}), (1, None), (2, None)):
        algo = rllib_config(runners, True, infos).build_algo()
        group = algo.env_runner_group
        what = "native batch" + (", every info key" if infos else "")
        results[f"RLlib {runners} remote env runner{'s' * (runners > 1)}, {n} envs each ({what})"] = _timed(
            lambda group=group: sum(len(e) for eps in group.foreach_env_runner(
                lambda r: r.sample(num_timesteps=4096), local_env_runner=False) for e in eps),
            seconds,
        )  # fmt: skip
        algo.stop()
    ray.shutdown()
    return results


def training(seconds: float) -> dict[str, float]:
    """End-to-end PPO training throughput (``carfollow.training.train``: rollouts with the
    policy in the loop, updates and the periodic evaluation, every 100 k steps on 8 episodes)
    for ``seconds`` each, with the defaults and with each preset, in this run; and for each, the
    rate its updates alone would allow (:func:`update_floor`)."""
    import tempfile

    from carfollow.training import PRESETS, defaults, train

    results: dict[str, float] = {}
    for label, preset in (("defaults", None), *((name, name) for name in PRESETS["ppo"])):
        s = defaults("ppo", preset=preset)
        hp = s["hyperparameters"]
        pi, vf = ("x".join(map(str, hp["policy_kwargs"]["net_arch"][k])) for k in ("pi", "vf"))
        net = f"{pi} nets" if pi == vf else f"{pi} actor, {vf} critic"
        with tempfile.TemporaryDirectory() as tmp:
            path = train(s, 10**12, 0, Path(tmp), 100_000, 8, 10**12, False, False, max_seconds=seconds)
            meta = json.loads(path.with_suffix(".json").read_text())
        samples = hp["n_steps"] * s["n_envs"]
        name = (f"PPO {label} ({s['n_envs']} envs, {net}, {samples} samples x {hp['n_epochs']} epochs "
                f"in minibatches of {hp['batch_size']}, lr {hp['learning_rate']:g})")  # fmt: skip
        results[name] = meta["timesteps"] / meta["train_seconds"]
        inputs = gym.make(s["env"], **s["env_kwargs"]).observation_space.shape[0]
        results[f"PPO {label}: its updates alone, bare torch"] = update_floor(hp, inputs, min(seconds, 5.0))
    return results


def update_floor(hp: dict[str, Any], inputs: int, seconds: float) -> float:
    """Env-steps/s that PPO's updates alone allow with hyperparameters ``hp``: the same actor and
    critic (``inputs`` observation entries, 2 and 1 outputs, ``net_arch``, the activation) in
    bare torch, each minibatch's forward and backward pass, gradient clipping and Adam step timed
    on random data, ``n_epochs`` of them per ``batch_size`` samples. No PPO library does less
    arithmetic per sample, so this bounds training from above whatever drives the loop (the
    rollouts cost on top)."""
    import torch
    from torch import nn

    from carfollow.training import activation

    act = activation(hp["policy_kwargs"].get("activation_fn", "tanh"))

    def mlp(hidden: list[int], outputs: int) -> nn.Sequential:
        sizes = [inputs, *hidden]
        layers: list[nn.Module] = []
        for a, b in zip(sizes, sizes[1:], strict=False):
            layers += [nn.Linear(a, b), act()]
        return nn.Sequential(*layers, nn.Linear(sizes[-1], outputs))

    arch = hp["policy_kwargs"]["net_arch"]
    actor, critic = mlp(arch["pi"], 2), mlp(arch["vf"], 1)
    params = [*actor.parameters(), *critic.parameters()]
    optimizer = torch.optim.Adam(params, lr=1e-3, eps=1e-5)
    n = hp["batch_size"]
    x, target, value = torch.randn(n, inputs), torch.randn(n, 2), torch.randn(n, 1)

    def minibatch() -> int:
        loss = (actor(x) - target).square().mean() + (critic(x) - value).square().mean()
        optimizer.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(params, hp["max_grad_norm"])
        optimizer.step()
        return n

    return _timed(minibatch, seconds) / hp["n_epochs"]


def controllers(seconds: float) -> str:
    """Wall time per control step of each built-in controller, as a markdown table."""
    from carfollow.policies import MPCPolicy, make_policy, model_env_kwargs

    def spec(name: str) -> Callable[[Any], Any]:
        return lambda env: make_policy(name, env)

    cases: dict[str, Callable[[Any], Any]] = {name: spec(name) for name in ("smc", "idm", "pd", "mpc", "mpc_lag")}
    cases["mpc, every = 5 (20 Hz)"] = lambda env: MPCPolicy(env, {"every": 5})
    # Privileged, not a controller: it plans every 10th step (p99 is a plan, the mean a tenth).
    cases["oracle (one thread)"] = spec("oracle")
    lines = ["| controller | mean per step | p99 | mean / 10 ms period |", "|---|---:|---:|---:|"]
    for name, make in cases.items():
        env = gym.make("carfollow/Random-v0", **model_env_kwargs(name.split(" ")[0]))
        policy = make(env)
        obs, _ = env.reset(seed=0)
        times: list[float] = []
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            t0 = time.perf_counter()
            action, _ = policy.predict(obs)
            times.append(time.perf_counter() - t0)
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                obs, _ = env.reset()
                policy.reset()
        mean, p99 = float(np.mean(times)), float(np.percentile(times, 99))
        lines.append(f"| {name} | {mean * 1e6:,.0f} µs | {p99 * 1e6:,.0f} µs | {mean / 0.01:.1%} |")
    return "\n".join(lines)


def table(results: dict[str, float], peer_case: str = "highway-env highway-fast-v0 (gym.make)") -> str:
    peer = results.get(peer_case)
    label = peer_case.split(" (")[0].removeprefix("highway-env ")
    lines = [f"| case | env-steps/s | vs {label} |", "|---|---:|---:|"]
    for name, rate in results.items():
        ratio = (f"{rate / peer:,.0f}x" if rate / peer >= 10 else f"{rate / peer:.2f}x") if peer else "n/a"
        lines.append(f"| {name} | {rate:,.0f} | {ratio} |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=3.0, help="measuring time per case (default 3)")
    p.add_argument("--json", type=Path, help="also write the numbers to this JSON file")
    p.add_argument("--update-docs", action="store_true", help="replace the table on the docs page that holds it")
    p.add_argument("--sampling", action="store_true", help="samplers with the policy in the loop: SB3 and RLlib")
    p.add_argument("--controllers", action="store_true", help="the built-in controllers' time per control step")
    p.add_argument("--training", action="store_true", help="PPO training end to end: the defaults and the presets")
    args = p.parse_args()
    results: dict[str, float] = {}
    if args.controllers:
        md = controllers(args.seconds)
        begin, end = CONTROLLERS_BEGIN, CONTROLLERS_END
    elif args.training:
        results = training(args.seconds)
        md = table(results, next(iter(results)))
        begin, end = TRAINING_BEGIN, TRAINING_END
    elif args.sampling:
        results = sampling(args.seconds)
        md = table(results, next(iter(results)))
        begin, end = SAMPLING_BEGIN, SAMPLING_END
    else:
        results = run(args.seconds)
        md = table(results)
        begin, end = MARK_BEGIN, MARK_END
    machine = (
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    )
    print(md)
    print(f"\n({machine}; {args.seconds:g} s per case)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"machine": machine, "env_steps_per_s": results}, indent=2))
    if args.update_docs:
        pages = [page for page in sorted(DOCS.glob("*.md")) if begin in page.read_text()]
        if len(pages) != 1:
            raise SystemExit(f"expected one page of {DOCS} with a {begin} ... {end} block, found {len(pages)}")
        text = pages[0].read_text()
        block = f"{begin}\n{md}\n{end}"
        pages[0].write_text(re.sub(re.escape(begin) + ".*?" + re.escape(end), lambda _: block, text, flags=re.S))
        print(f"{pages[0].name} updated")


if __name__ == "__main__":
    main()
