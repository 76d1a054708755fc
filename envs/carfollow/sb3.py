"""The native batch as a stable-baselines3 ``VecEnv``, so SB3 trains on the fast path."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from carfollow import _core
from carfollow.env import as_action
from carfollow.errors import ConfigError
from carfollow.vector import REASONS, TERMINATION_CODE, Batch

__all__ = ["CarFollowSB3VecEnv"]


class CarFollowSB3VecEnv(VecEnv):
    """The native batch as a stable-baselines3 ``VecEnv``: an env that ends is reset at once;
    its last observation is in ``infos[i]["terminal_observation"]`` and
    ``infos[i]["TimeLimit.truncated"]`` tells truncation from termination. Gives the numbers of
    ``DummyVecEnv`` over single envs seeded alike (``seed(s)`` seeds env ``i`` with ``s + i``).

    With a ``platoon`` section, every follower an agent drives is a row of the vector env
    (``num_envs = platoons * followers`` with ``platoon.agent_index`` unset): one shared policy
    trains on every follower at once, fed by the Rust batch (:meth:`platoons`). A platoon's rows
    end and restart together.

    ``info_keywords`` names diagnostics (``carfollow.INFO_FIELDS``) to copy into every env's
    info dict at every step; by default only ended envs get entries, which keeps large batches
    fast.
    """

    def __init__(
        self,
        num_envs: int,
        scenario: str = "lane_change",
        observation: str = "estimated",
        max_episode_steps: int | None = None,
        threads: int = 0,
        info_keywords: Sequence[str] = (),
        **sections: Any,
    ) -> None:
        self._b = Batch(num_envs, scenario, observation, threads, max_episode_steps, sections)
        unknown = [k for k in info_keywords if k not in _core.INFO_FIELDS]
        if unknown:
            raise ConfigError(f"unknown info_keywords {unknown}; allowed: carfollow.INFO_FIELDS")
        self._info_cols = [(k, _core.INFO_FIELDS.index(k)) for k in info_keywords]
        self.config = self._b.config
        self.render_mode = None
        super().__init__(self._b.n * self._b.width, self._b.single_observation_space, self._b.single_action_space)
        self._actions: np.ndarray | None = None

    @classmethod
    def platoons(cls, env_id: str, platoons: int, followers: int, **kwargs: Any) -> CarFollowSB3VecEnv:
        """``platoons`` platoons of ``followers`` followers behind ``env_id``'s leaders, every
        follower a row driven by the policy (``num_envs = platoons * followers``)."""
        return cls.from_id(env_id, platoons, **{**kwargs, "followers": followers, "agent_index": None})

    @classmethod
    def from_id(cls, env_id: str, num_envs: int, **kwargs: Any) -> CarFollowSB3VecEnv:
        """The SB3 vector env for a registered id (its scenario). Episodes end at the configured
        scenario's end (truncation by the core), whatever the rates, unless
        ``max_episode_steps`` is given."""
        from carfollow.platoon import platoon_section

        spec = platoon_section(gym.spec(env_id).kwargs)
        given = platoon_section(kwargs)
        platoon = {**spec.get("platoon", {}), **given.get("platoon", {})}
        return cls(num_envs, **{**spec, **given, **({"platoon": platoon} if platoon else {})})

    def reset(self) -> np.ndarray:
        # SB3 seeds rows; a platoon takes the seed of its first row.
        seeds = self._seeds[:: self._b.width] if self._seeds else self._seeds
        obs, _, _ = self._b.reset(seeds)
        self._reset_seeds()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        # Checked here (SB3's errors come from step_async); scattered to the core's rows by step.
        self._actions = as_action(actions, (self.num_envs, 2))

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        if self._actions is None:
            raise gym.error.ResetNeeded("step_async() before step_wait()")
        n, b = self.num_envs, self._b
        none = np.zeros(b.n, bool)
        obs, rewards, terminated, truncated, info, _ = b.step(self._actions, none)
        truncated = b.time_limit(truncated, none)
        ended_envs = terminated | truncated
        dones, terminated, truncated = b.expand(ended_envs), b.expand(terminated), b.expand(truncated)
        if self._info_cols:
            keys, cols = zip(*self._info_cols, strict=True)
            infos: list[dict[str, Any]] = [dict(zip(keys, row, strict=True)) for row in info[:, list(cols)].tolist()]
        else:
            infos = [{} for _ in range(n)]
        if dones.any():
            for i in np.flatnonzero(dones):
                infos[i]["terminal_observation"] = obs[i].copy()
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                infos[i]["termination_reason"] = REASONS[int(info[i, TERMINATION_CODE])]
            # Only the ended envs restart; the rows of the others are this step's.
            envs = np.flatnonzero(ended_envs)
            obs.reshape(b.n, b.width, -1)[envs] = b.restart(envs)
            b.steps[envs] = 0
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        pass

    def _indices(self, indices: Any) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        value = getattr(self, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        raise AttributeError(f"cannot set {attr_name!r} on the envs of a native batch")

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list[Any]:
        methods: dict[str, Callable[..., Any]] = {
            "get_state": self._b.get_state,
            "set_state": self._b.set_state,
        }
        if method_name not in methods:
            raise AttributeError(f"env_method supports {sorted(methods)}, not {method_name!r}")
        return [methods[method_name](i, *method_args, **method_kwargs) for i in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
