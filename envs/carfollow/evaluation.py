"""Playing policies on fixed episodes, many at once over the native vector env, as the one
record of an episode (:class:`carfollow.episode.Episode`) scored by :mod:`carfollow.metrics`:
what the evaluation script, the benchmark across conditions and every other report run.

The held-out episodes: ``carfollow/Random-v0`` reset with seeds ``SEED0, SEED0 + 1, ...``
(no training script resets with them) and the paper's two maneuvers (seed 0).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from carfollow.env import CarFollowEnv, merge_sections
from carfollow.episode import Episode
from carfollow.errors import ConfigError
from carfollow.metrics import SERIES, episode_metrics
from carfollow.policies import make_policy, model_env_kwargs
from carfollow.vector import CarFollowVectorEnv

__all__ = ["ANOTHER_VEHICLE", "RECORDED", "SEED0", "TASKS", "VALIDATION_SEED0", "agent_kwargs", "episodes", "rollouts"]

#: First reset seed of the held-out Random-v0 episodes.
SEED0 = 10_000

#: First reset seed of the validation episodes on which a run's checkpoints are compared
#: (``baselines/select_checkpoint.py``): neither the held-out ones nor the training's periodic
#: evaluation's (``carfollow.training.EVAL_SEED``, 20000+).
VALIDATION_SEED0 = 30_000

#: The evaluation tasks: label -> scenario; the random one runs N seeds, the maneuvers one.
TASKS = {"Random-v0 (held out)": "random", "LaneChange-v0": "lane_change", "StopAndGo-v0": "stop_and_go"}

#: The policy name of the recorded driver: the follower a trajectory file holds behind its leader
#: (highD and NGSIM drivers, SUMO's or highway-env's car-following model), replayed on the same
#: episodes and scored with the same metrics (its steering is not recorded: 0).
RECORDED = "recorded"

#: The failure of an episode that another car of the platoon ended (a collision behind the
#: agent's car, a follower off the road), counted among the agent's failures.
ANOTHER_VEHICLE = "another_vehicle"


#: The env kwargs that belong to the agent, not to the world: its control rate, what it observes
#: (the mode, and :data:`AGENT_FLAGS`), how its action becomes a command (``action``,
#: ``residual``) and the filter on that command (``safety``).
AGENT_SECTIONS = ("timing", "observation", "action", "residual", "safety")

#: The agent's fields inside the world's sections: which extras it observes.
AGENT_FLAGS = (("actuators", "observed"), ("observer", "observed"))


def split_agent(kwargs: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Env kwargs split into the agent's (:data:`AGENT_SECTIONS` and :data:`AGENT_FLAGS`) and
    the world's (the rest)."""
    agent = {k: v for k, v in kwargs.items() if k in AGENT_SECTIONS}
    world = {k: v for k, v in kwargs.items() if k not in AGENT_SECTIONS}
    for section, flag in AGENT_FLAGS:
        fields = dict(world.get(section) or {})
        if flag in fields:
            agent[section] = {flag: fields.pop(flag)}
            world[section] = fields
    return agent, world


def agent_kwargs(spec: str) -> dict[str, Any]:
    """What a policy brings to the env it is scored in: a saved model its control rate, what it
    observes and how it acts (:func:`split_agent` of its ``model.json``'s env kwargs); the
    built-in controllers nothing (the defaults). The world (vehicle, road, sensors, actuators'
    dynamics, reward) is the condition's, not the training's, so every policy is scored on the
    same episodes."""
    return split_agent(model_env_kwargs(spec))[0]


def episodes(
    spec: str,
    scenarios: Sequence[str],
    seeds: Sequence[int],
    sections: Mapping[str, Any] | None = None,
    policy: Any = None,
    series: Sequence[str] = SERIES,
) -> list[Episode]:
    """Plays one episode per ``(scenarios[i], seeds[i])`` with the policy ``spec`` (``"smc"``,
    ``"idm"``, ``"pd"``, ``"random"``, ``"oracle"``, ``"recorded"`` or a model path; or ``policy``,
    already made for these envs, or a function that makes it from the vector env), all at once
    in one native vector env configured by ``sections`` (merged over the policy's
    :func:`agent_kwargs`); returns each episode's record of the diagnostics the metrics read
    (``carfollow.metrics.SERIES``; or ``series``)."""
    n = len(seeds)
    if len(scenarios) != n:
        raise ValueError(f"{len(scenarios)} scenarios for {n} seeds")
    if spec == RECORDED:
        return [_recorded(sc, s, dict(sections or {})) for sc, s in zip(scenarios, seeds, strict=True)]
    kwargs = merge_sections(agent_kwargs(spec), dict(sections or {}))
    vec = CarFollowVectorEnv(num_envs=n, scenario=list(scenarios), **kwargs)
    if policy is None:
        policy = make_policy(spec, vec)
    elif not hasattr(policy, "predict"):
        policy = policy(vec)  # a function of the env: a policy that reads the env it acts on
    reset = getattr(policy, "reset", None)
    if callable(reset):
        reset()  # a policy made before (for other episodes) starts these fresh
    obs, info = vec.reset(seed=list(seeds))
    record: dict[str, list[np.ndarray]] = {k: [info[k].copy()] for k in series}
    rewards: list[np.ndarray] = []
    actions: list[np.ndarray] = []
    active = np.ones(n, bool)
    ended_at = np.zeros(n, np.int64)
    reasons: list[str | None] = [None] * n
    state = None
    while active.any():
        action, state = policy.predict(obs, state=state, deterministic=True)
        obs, reward, terminated, truncated, info = vec.step(action)
        for k in series:
            record[k].append(info[k].copy())
        rewards.append(reward.copy())
        actions.append(np.asarray(action, dtype=np.float64).reshape(n, 2))
        ended = active & (terminated | truncated)
        for i in np.flatnonzero(ended):
            reasons[i] = info["termination_reason"][i]
            if terminated[i] and reasons[i] is None:
                # In a platoon, another car's failure ended the episode for everyone.
                reasons[i] = ANOTHER_VEHICLE
        ended_at[ended] = len(rewards)
        active &= ~ended
    cols = {k: np.stack(v) for k, v in record.items()}
    r, a = np.stack(rewards), np.stack(actions)
    out = []
    for j in range(n):
        end = int(ended_at[j])
        own = {k: c[: end + 1, j] for k, c in cols.items()}
        out.append(Episode(own, r[:end, j], a[:end, j], termination_reason=reasons[j]))
    return out


def rollouts(
    spec: str,
    scenarios: Sequence[str],
    seeds: Sequence[int],
    sections: Mapping[str, Any] | None = None,
    policy: Any = None,
) -> list[dict[str, Any]]:
    """The metrics (:func:`carfollow.metrics.episode_metrics`) of the :func:`episodes` of these
    arguments."""
    return [episode_metrics(ep) for ep in episodes(spec, scenarios, seeds, sections, policy)]


def _recorded(scenario: str, seed: int, sections: dict[str, Any]) -> Episode:
    """The recorded driver of the episode that ``reset(seed=seed)`` draws."""
    env = CarFollowEnv(scenario=scenario, **sections)
    env.reset(seed=seed)
    replay = env._core.replay_recorded()
    if replay is None:
        raise ConfigError(
            f"policy {RECORDED!r} replays the follower recorded in a trajectory file; the {scenario} episode of "
            f"seed {seed} has none (a trajectory scenario whose file has follower_x and follower_y)"
        )
    return Episode.from_core(replay)
