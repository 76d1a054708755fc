"""The one record of an episode in Python: a follower's diagnostics at every control step, the
reward and action of each step and why it ended (:class:`Episode`). Every report reads it: the
evaluation and the benchmark (built from the vector env's outputs), ``carfollow reproduce`` and
``carfollow simulate`` (:func:`run_episode`, through the public env API), the string-stability
analysis and the recorded-driver baseline (from the core's record, :meth:`Episode.from_core`).
:mod:`carfollow.metrics` computes every metric of it."""

from __future__ import annotations

import csv
from collections.abc import Callable, Mapping
from dataclasses import dataclass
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
    """One follower's episode of ``T`` control steps.

    ``series[name]`` holds diagnostic ``name`` (of ``carfollow.INFO_FIELDS``; a subset where
    only some were recorded) at every step, shape ``(T + 1,)``, the first the reset state;
    ``rewards`` the ``T`` rewards; ``actions`` the ``(T, 2)`` normalized actions (NaN where not
    recorded: a recorded driver's); ``traces`` the reference controller's internal signals
    (``(T + 1, len(TRACE_FIELDS))``) when it drove."""

    series: dict[str, np.ndarray]
    rewards: np.ndarray
    actions: np.ndarray | None = None
    traces: np.ndarray | None = None
    termination_reason: str | None = None

    @classmethod
    def from_rows(
        cls,
        rows: Any,
        rewards: Any,
        actions: Any = None,
        reason: str | None = None,
        traces: Any = None,
    ) -> Episode:
        """An episode from its rows of every diagnostic, ``(T + 1, len(INFO_FIELDS))``."""
        rows = np.asarray(rows, dtype=np.float64)
        series = {name: rows[:, j] for j, name in enumerate(_core.INFO_FIELDS)}
        return cls(
            series,
            np.asarray(rewards, dtype=np.float64),
            None if actions is None else np.asarray(actions, dtype=np.float64),
            None if traces is None else np.asarray(traces, dtype=np.float64),
            reason,
        )

    @classmethod
    def from_core(cls, record: tuple[np.ndarray, np.ndarray, np.ndarray, str | None], follower: int = 0) -> Episode:
        """Follower ``follower``'s episode in a record of the core (``CoreEnv.run_autopilots``,
        ``CoreEnv.replay_recorded``); the record's reason is the first failure of the string,
        the follower's own is its last row's."""
        rows, rewards, actions, _ = record
        own = int(rows[-1, follower, _core.INFO_FIELDS.index("termination_code")])
        reason = _core.TERMINATION_REASONS[own - 1] if own else None
        return cls.from_rows(rows[:, follower], rewards[:, follower], actions[:, follower], reason)

    @property
    def steps(self) -> int:
        return len(self.rewards)

    @property
    def t(self) -> np.ndarray:
        return self.series["t"]

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def episode_return(self) -> float:
        return float(np.sum(self.rewards))

    def column(self, name: str) -> np.ndarray:
        """Diagnostic ``name`` at every step (the reset state first)."""
        if name not in self.series:
            raise KeyError(f"{name!r} was not recorded; this episode has {sorted(self.series)}")
        return self.series[name]

    def array(self) -> np.ndarray:
        """The rows of every diagnostic, ``(T + 1, len(INFO_FIELDS))``."""
        return np.column_stack([self.column(name) for name in _core.INFO_FIELDS])

    def write_csv(self, path: Path) -> None:
        """One row per step: the diagnostics, the reward and action that led to it (NaN in the
        first row) and, for the reference controller, its internal signals."""
        n = self.steps + 1
        rewards = np.concatenate([[np.nan], self.rewards])
        taken = self.actions if self.actions is not None else np.full((n - 1, 2), np.nan)
        actions = np.vstack([np.full((1, 2), np.nan), taken])
        with path.open("w", newline="") as f:
            w = csv.writer(f)
            trace_cols = list(TRACE_FIELDS) if self.traces is not None else []
            w.writerow([*_core.INFO_FIELDS, "reward", "action_torque", "action_steering", *trace_cols])
            rows = self.array()
            for k in range(n):
                trace = list(self.traces[k]) if self.traces is not None else []
                w.writerow([*rows[k], rewards[k], *actions[k], *trace])


def run_episode(
    env: gym.Env[Any, Any],
    policy: Any,
    seed: int,
    progress: str | None = None,
    on_step: Callable[[int], None] | None = None,
) -> Episode:
    """Runs ``policy`` on ``env`` from ``reset(seed=seed)`` to the end of the episode;
    ``on_step(k)`` is called after the reset (``k = 0``) and after every step ``k``."""

    def row(info: Mapping[str, Any]) -> list[float]:
        return [float(info[k]) for k in _core.INFO_FIELDS]

    obs, info = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset()
    rows, rewards, actions, traces = [row(info)], [], [], []
    if on_step is not None:
        on_step(0)
    total = env.spec.max_episode_steps if env.spec is not None else None
    traced = isinstance(policy, SlidingModePolicy)
    with tqdm(total=total, desc=progress, unit="step", disable=progress is None, leave=False) as bar:
        while True:
            action, _ = policy.predict(obs, deterministic=True)
            if traced:
                traces.append(list(policy.last_trace[0]))
            obs, reward, terminated, truncated, info = env.step(action)
            rows.append(row(info))
            actions.append([float(a) for a in np.asarray(action).reshape(2)])
            rewards.append(float(reward))
            bar.update()
            if on_step is not None:
                on_step(len(rewards))
            if terminated or truncated:
                break
    if traced:  # the controller's signals at the final state, for plots
        policy.predict(obs)
        traces.append(list(policy.last_trace[0]))
    return Episode.from_rows(rows, rewards, actions, info["termination_reason"], traces if traced else None)
