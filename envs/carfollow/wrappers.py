"""Wrappers for safe control: a control-barrier safety filter for any policy's actions, and the
per-step safety cost of constrained RL (Safety-Gymnasium's convention)."""

from __future__ import annotations

import math
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from carfollow import _core
from carfollow.errors import ConfigError
from carfollow.policies import env_config

__all__ = ["SafetyCost", "SafetyFilter", "safety_cost"]


def safety_cost(info: dict[str, Any], min_gap: float = 2.0, ttc: float = 2.0) -> float:
    """1.0 where a safety margin is violated at this step (the gap under ``min_gap`` metres or
    the time to collision under ``ttc`` seconds), else 0.0: Safety-Gymnasium's ``cost``."""
    return float(info["gap"] < min_gap or info["ttc"] < ttc)


def _check_margins(min_gap: float, ttc: float) -> None:
    for name, value in (("min_gap", min_gap), ("ttc", ttc)):
        if not (math.isfinite(value) and value >= 0.0):
            raise ConfigError(f"cost.{name} = {value} is out of range; allowed: [0, inf)")


class SafetyCost(gym.Wrapper[Any, Any, Any, Any]):
    """Adds ``info["cost"]`` (:func:`safety_cost`) at every step, for constrained-RL
    algorithms; the reward is unchanged."""

    def __init__(self, env: gym.Env[Any, Any], min_gap: float = 2.0, ttc: float = 2.0) -> None:
        super().__init__(env)
        _check_margins(min_gap, ttc)
        self.min_gap, self.ttc = min_gap, ttc

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["cost"] = safety_cost(info, self.min_gap, self.ttc)
        return obs, reward, terminated, truncated, info


class SafetyFilter(SafetyCost):
    """A control-barrier function filter (Ames et al., CDC 2014) between a policy and the env,
    run in Rust: it lowers the torque of each action as little as needed for the barrier on the
    gap to stay non-negative, and passes the steering unchanged. The barrier is the room left
    between where the follower would stop (its believed lag, then braking at
    ``min(brake_max, friction g)``) and where the leader would, braking at its hardest
    (``leader_brake_max``): it holds whatever the leader does within that. The filter reads the
    gap and both speeds from the observation's sensor entries (any observation mode).

    ``params``: ``min_gap`` [m], ``brake_max`` and ``leader_brake_max`` [m/s^2], ``friction``,
    ``lag`` [s], ``gamma`` [1/s] (``SafetyFilter(env).params`` lists the defaults). Each step's
    ``info`` gains ``filter_active`` (whether it changed the action), ``correction`` (filtered
    minus given action), ``barrier`` (the barrier before the step, m) and ``cost``
    (:class:`SafetyCost`). ``policy + "+safety"`` in a policy spec (``carfollow benchmark``,
    ``evaluate.py``, ``simulate``) puts any policy behind the same filter.
    """

    def __init__(
        self, env: gym.Env[Any, Any], params: dict[str, Any] | None = None, min_gap: float = 2.0, ttc: float = 2.0
    ) -> None:
        super().__init__(env, min_gap, ttc)
        self._filter = _core.SafetyFilter(env_config(env), params)
        #: The effective filter parameters.
        self.params: dict[str, Any] = self._filter.params
        self._obs: np.ndarray | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs = np.asarray(obs, dtype=np.float32)
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._obs is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        given = np.asarray(action, dtype=np.float32).reshape(1, 2)
        filtered, active, barrier = self._filter.filter(self._obs.reshape(1, -1), given)
        obs, reward, terminated, truncated, info = super().step(filtered[0])
        self._obs = np.asarray(obs, dtype=np.float32)
        info["filter_active"] = bool(active[0])
        info["correction"] = filtered[0] - given[0]
        info["barrier"] = float(barrier[0])
        return obs, reward, terminated, truncated, info
