"""One episode of one env, recorded step by step: what ``carfollow reproduce`` and
``carfollow simulate`` write and plot."""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from carfollow import _core
from carfollow.policies import TRACE_FIELDS, SlidingModePolicy

__all__ = ["Episode", "run_episode"]


@dataclass
class Episode:
    """One episode: a row of ``INFO_FIELDS`` per control step (the first is the reset state),
    the action and reward that led to each row (the first row has none: NaN), and, for the
    reference controller, its internal signals at each row."""

    rows: list[list[float]] = field(default_factory=list)
    actions: list[list[float]] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    traces: list[list[float]] = field(default_factory=list)
    termination_reason: str | None = None

    def array(self) -> np.ndarray:
        return np.asarray(self.rows, dtype=np.float64)

    def column(self, name: str) -> np.ndarray:
        return self.array()[:, _core.INFO_FIELDS.index(name)]

    @property
    def episode_return(self) -> float:
        return float(np.nansum(self.rewards))

    def write_csv(self, path: Path) -> None:
        with path.open("w", newline="") as f:
            w = csv.writer(f)
            trace_cols = list(TRACE_FIELDS) if self.traces else []
            w.writerow([*_core.INFO_FIELDS, "reward", "action_torque", "action_steering", *trace_cols])
            for k, row in enumerate(self.rows):
                trace = self.traces[k] if self.traces else []
                w.writerow([*row, self.rewards[k], *self.actions[k], *trace])


def _row(info: dict[str, Any]) -> list[float]:
    return [float(info[k]) for k in _core.INFO_FIELDS]


def run_episode(env: gym.Env[Any, Any], policy: Any, seed: int, progress: str | None = None) -> Episode:
    """Runs ``policy`` on ``env`` from ``reset(seed=seed)`` to the end of the episode."""
    ep = Episode()
    obs, info = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset()
    ep.rows.append(_row(info))
    ep.actions.append([np.nan, np.nan])
    ep.rewards.append(np.nan)
    total = env.spec.max_episode_steps if env.spec is not None else None
    traced = isinstance(policy, SlidingModePolicy)
    with tqdm(total=total, desc=progress, unit="step", disable=progress is None, leave=False) as bar:
        while True:
            action, _ = policy.predict(obs, deterministic=True)
            if traced:
                ep.traces.append(list(policy.last_trace[0]))
            obs, reward, terminated, truncated, info = env.step(action)
            ep.rows.append(_row(info))
            ep.actions.append([float(a) for a in np.asarray(action).reshape(2)])
            ep.rewards.append(float(reward))
            bar.update()
            if terminated or truncated:
                break
    if traced:  # the controller's signals at the final state, for plots
        policy.predict(obs)
        ep.traces.append(list(policy.last_trace[0]))
    ep.termination_reason = info["termination_reason"]
    return ep
