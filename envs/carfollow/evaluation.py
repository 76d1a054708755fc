"""Scoring policies on fixed episodes: one metrics function, shared by the evaluation script,
the benchmark across conditions and every other report, and a runner that plays many episodes
at once over the native vector env.

The held-out episodes: ``carfollow/Random-v0`` reset with seeds ``SEED0, SEED0 + 1, ...``
(no training script resets with them) and the paper's two maneuvers (seed 0).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from carfollow import _core
from carfollow.env import CarFollowEnv, merge_sections
from carfollow.errors import ConfigError
from carfollow.policies import make_policy, model_env_kwargs
from carfollow.vector import CarFollowVectorEnv

__all__ = [
    "ANOTHER_VEHICLE",
    "METRICS",
    "RECORDED",
    "SEED0",
    "SERIES",
    "TASKS",
    "agent_kwargs",
    "episode_metrics",
    "rollouts",
    "summarize",
]

#: First reset seed of the held-out Random-v0 episodes.
SEED0 = 10_000

#: The evaluation tasks: label -> scenario; the random one runs N seeds, the maneuvers one.
TASKS = {"Random-v0 (held out)": "random", "LaneChange-v0": "lane_change", "StopAndGo-v0": "stop_and_go"}

#: Per-episode metrics: key -> label (unit).
METRICS = {
    "return": "return",
    "spacing_rms": "spacing err rms [m]",
    "max_abs_accel": "max abs accel [m/s²]",
    "jerk_rms": "jerk rms [m/s³]",
    "min_ttc": "min TTC [s]",
    "collisions": "collisions",
    "failures": "other failures",
    "lateral_rms": "lateral rms [m]",
    "steering_tv": "steering TV [rad/s]",
    "observer_rms": "dxr' obs. err [m/s]",
    "observer_health": "observers converged",
}

#: The diagnostics (``carfollow.INFO_FIELDS``) the metrics read, one row per control step.
SERIES = (
    "t",
    "spacing_error",
    "accel",
    "jerk",
    "lateral_offset",
    "steering",
    "ttc",
    "dxr_dot_error",
    "observers_converged",
)

#: The policy name of the recorded driver: the follower a trajectory file holds behind its leader
#: (highD and NGSIM drivers, SUMO's or highway-env's car-following model), replayed on the same
#: episodes and scored with the same metrics (its steering is not recorded: 0).
RECORDED = "recorded"

#: Time after which the observers are expected to have converged [s] (the paper's ~3 s).
OBSERVER_WARMUP = 3.0


def episode_metrics(series: Mapping[str, np.ndarray], rewards: np.ndarray, reason: str | None) -> dict[str, Any]:
    """The metrics of one episode from its time series (``SERIES``, rows 0..T: the reset state,
    then the state after each of the T control steps), the T rewards and how it ended.

    Means and rms are over the T steps; the steering's total variation is per second; the
    observer error and health (the fraction of steps with all three observers converged) count
    the steps after ``OBSERVER_WARMUP``.
    """
    t = np.asarray(series["t"], dtype=np.float64)
    steps = len(t) - 1
    if steps < 1 or len(rewards) != steps:
        raise ValueError(f"an episode needs T >= 1 steps and T rewards; got {len(t)} rows and {len(rewards)} rewards")
    dt = float(t[1] - t[0])
    after = {k: np.asarray(series[k], dtype=np.float64)[1:] for k in SERIES}
    late = after["t"] >= OBSERVER_WARMUP

    def rms(x: np.ndarray) -> float:
        return float(np.sqrt(np.mean(x**2))) if len(x) else 0.0

    return {
        "return": float(np.sum(rewards)),
        "duration": float(t[-1] - t[0]),
        "spacing_rms": rms(after["spacing_error"]),
        "max_abs_accel": float(np.max(np.abs(after["accel"]))),
        "jerk_rms": rms(after["jerk"]),
        "min_ttc": float(np.min(after["ttc"])),
        "lateral_rms": rms(after["lateral_offset"]),
        "steering_tv": float(np.sum(np.abs(np.diff(np.asarray(series["steering"], dtype=np.float64)))) / (steps * dt)),
        "observer_rms": rms(after["dxr_dot_error"][late]),
        "observer_health": float(np.mean(after["observers_converged"][late] == 3)) if late.any() else 0.0,
        "termination_reason": reason,
        "steps": steps,
    }


def summarize(episodes: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Means over episodes (return with its spread), the smallest time to collision (0 if any
    collided), failures by reason, and ``score``: the mean of return per second of episode,
    in percent (100: every second driven without cost)."""
    if not episodes:
        raise ValueError("no episodes to summarize")
    reasons = [e["termination_reason"] for e in episodes]

    def mean(k: str) -> float:
        return float(np.mean([e[k] for e in episodes]))

    by_reason: dict[str, int] = {}
    for r in reasons:
        if r is not None:
            by_reason[r] = by_reason.get(r, 0) + 1
    returns = np.array([e["return"] for e in episodes])
    return {
        "return": float(np.mean(returns)),
        "return_std": float(np.std(returns)),
        "score": float(np.mean([100.0 * e["return"] / e["duration"] for e in episodes])),
        **{k: mean(k) for k in ("spacing_rms", "max_abs_accel", "jerk_rms", "lateral_rms", "steering_tv")},
        "observer_rms": mean("observer_rms"),
        "observer_health": mean("observer_health"),
        "min_ttc": float(max(0.0, min(e["min_ttc"] for e in episodes))),
        "collisions": by_reason.get("collision", 0),
        "failures": sum(n for r, n in by_reason.items() if r != "collision"),
        "failures_by_reason": by_reason,
        "episodes": len(episodes),
    }


#: The failure of an episode that another car of the platoon ended (a collision behind the
#: agent's car, a follower off the road), counted among the agent's failures.
ANOTHER_VEHICLE = "another_vehicle"


def agent_kwargs(spec: str) -> dict[str, Any]:
    """What a policy brings to the env it is scored in: a saved model its control rate and
    observation mode (from its ``model.json``); the built-in controllers nothing (the defaults).
    The world (vehicle, road, sensors, actuators, reward) is the condition's, not the
    training's, so every policy is scored on the same episodes."""
    trained = model_env_kwargs(spec)
    return {k: trained[k] for k in ("timing", "observation") if k in trained}


def rollouts(
    spec: str,
    scenarios: Sequence[str],
    seeds: Sequence[int],
    sections: Mapping[str, Any] | None = None,
    policy: Any = None,
) -> list[dict[str, Any]]:
    """Plays one episode per ``(scenarios[i], seeds[i])`` with the policy ``spec`` (``"smc"``,
    ``"idm"``, ``"pd"``, ``"random"`` or a model path; or ``policy``, already made for these
    envs), all at once in one native vector env configured by ``sections`` (merged over the
    policy's :func:`agent_kwargs`); returns each episode's :func:`episode_metrics`."""
    n = len(seeds)
    if len(scenarios) != n:
        raise ValueError(f"{len(scenarios)} scenarios for {n} seeds")
    if spec == RECORDED:
        return [_recorded(sc, s, dict(sections or {})) for sc, s in zip(scenarios, seeds, strict=True)]
    kwargs = merge_sections(agent_kwargs(spec), dict(sections or {}))
    vec = CarFollowVectorEnv(num_envs=n, scenario=list(scenarios), **kwargs)
    if policy is None:
        policy = make_policy(spec, vec)
    obs, info = vec.reset(seed=list(seeds))
    series: dict[str, list[np.ndarray]] = {k: [info[k].copy()] for k in SERIES}
    rewards: list[np.ndarray] = []
    active = np.ones(n, bool)
    ended_at = np.zeros(n, np.int64)
    reasons: list[str | None] = [None] * n
    state = None
    while active.any():
        action, state = policy.predict(obs, state=state, deterministic=True)
        obs, reward, terminated, truncated, info = vec.step(action)
        for k in SERIES:
            series[k].append(info[k].copy())
        rewards.append(reward.copy())
        ended = active & (terminated | truncated)
        for i in np.flatnonzero(ended):
            reasons[i] = info["termination_reason"][i]
            if terminated[i] and reasons[i] is None:
                # In a platoon, another car's failure ended the episode for everyone.
                reasons[i] = ANOTHER_VEHICLE
        ended_at[ended] = len(rewards)
        active &= ~ended
    cols = {k: np.stack(v) for k, v in series.items()}
    r = np.stack(rewards)
    return [
        episode_metrics({k: c[: ended_at[i] + 1, i] for k, c in cols.items()}, r[: ended_at[i], i], reasons[i])
        for i in range(n)
    ]


def _recorded(scenario: str, seed: int, sections: dict[str, Any]) -> dict[str, Any]:
    """The recorded driver of the episode that ``reset(seed=seed)`` draws."""
    env = CarFollowEnv(scenario=scenario, **sections)
    env.reset(seed=seed)
    replay = env._core.replay_recorded()
    if replay is None:
        raise ConfigError(
            f"policy {RECORDED!r} replays the follower recorded in a trajectory file; the {scenario} episode of "
            f"seed {seed} has none (a trajectory scenario whose file has follower_x and follower_y)"
        )
    rows, rewards, reason = replay
    return episode_metrics({k: rows[:, _core.INFO_FIELDS.index(k)] for k in SERIES}, rewards, reason)
