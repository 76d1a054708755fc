"""Native vector environments over the Rust batch: one for Gymnasium (next-step autoreset) and
one for stable-baselines3 (reset on done). Both give the numbers of N single envs seeded alike."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from carfollow import _core
from carfollow.env import SECTIONS, as_action, config_dict, episode_seed, trajectory_set
from carfollow.errors import ConfigError, ShapeError

__all__ = ["Batch", "CarFollowVectorEnv", "REASONS", "TERMINATION_CODE", "info_dict"]

REASONS = np.asarray([None, *_core.TERMINATION_REASONS], dtype=np.object_)
TERMINATION_CODE = _core.INFO_FIELDS.index("termination_code")


def _check_sections(sections: dict[str, Any]) -> None:
    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown:
        raise TypeError(f"unexpected keyword arguments {unknown}; configuration sections are {list(SECTIONS)}")


def _seed_list(seed: int | Sequence[int | None] | None, n: int) -> list[int | None]:
    """Gymnasium's convention: an int seeds env i with ``seed + i``."""
    if seed is None:
        return [None] * n
    if isinstance(seed, (int, np.integer)):
        return [int(seed) + i for i in range(n)]
    seeds = list(seed)
    if len(seeds) != n:
        raise ShapeError(f"seed has {len(seeds)} entries, expected one per env ({n})")
    return seeds


class Batch:
    """What both vector envs share: the core batch, per-env ``np_random`` streams (as a single
    env's), step counters for ``max_episode_steps``, and the conversion of actions.

    In a platoon every follower is a row of the core's outputs (``rows`` per env); the vector
    envs see the agents' rows (``width`` per env: all followers, or ``platoon.agent_index``'s
    one), which ``select`` picks out and ``actions`` scatters back into."""

    def __init__(
        self,
        num_envs: int,
        scenario: str | Sequence[str],
        observation: str,
        threads: int,
        max_episode_steps: int | None,
        sections: dict[str, Any],
    ) -> None:
        if not isinstance(num_envs, (int, np.integer)) or isinstance(num_envs, bool) or num_envs < 1:
            raise ConfigError(f"num_envs = {num_envs!r}; allowed: an integer >= 1")
        if max_episode_steps is not None and (not isinstance(max_episode_steps, int) or max_episode_steps < 1):
            raise ConfigError(f"max_episode_steps = {max_episode_steps!r}; allowed: None or an integer >= 1")
        _check_sections(sections)
        self.n = int(num_envs)
        if isinstance(scenario, str):
            config: dict[str, Any] | list[dict[str, Any]] = config_dict(scenario, observation, sections)
        else:
            if len(scenario) != self.n:
                raise ShapeError(f"scenario has {len(scenario)} entries, expected one per env ({self.n})")
            config = [config_dict(s, observation, sections) for s in scenario]
        self.core = _core.CoreBatch(config, [0] * self.n, threads, trajectory_set(scenario, sections))
        self.config: dict[str, Any] = self.core.config
        self.features = _core.features(self.config)
        self.single_observation_space = spaces.Box(-_core.OBS_BOUND, _core.OBS_BOUND, (len(self.features),), np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.max_episode_steps = max_episode_steps
        self.rngs: list[np.random.Generator | None] = [None] * self.n
        self.steps = np.zeros(self.n, np.int64)
        self.rows = self.core.rows
        k = self.config["platoon"]["agent_index"]
        agents = list(range(self.rows)) if k is None else ([] if k == 0 else [k - 1])
        if not agents:
            raise ConfigError("platoon.agent_index = 0 leaves no follower to an agent: a vector env needs one")
        self.width = len(agents)
        #: The agents' rows within an env's rows.
        self.agents = agents
        #: Rows of the core's outputs that the agents see (None: all of them, in order).
        self.index = None if self.width == self.rows else (np.arange(self.n)[:, None] * self.rows + agents).ravel()

    def select(self, a: np.ndarray) -> np.ndarray:
        """The agents' rows of a core output."""
        return a if self.index is None else a[self.index]

    def expand(self, per_env: np.ndarray) -> np.ndarray:
        """A per-env array repeated for each of the env's agents' rows."""
        return per_env if self.width == 1 else np.repeat(per_env, self.width)

    def restart(self, envs: np.ndarray) -> np.ndarray:
        """Restarts the envs ``envs`` (indices) with their next episode seeds; their agents'
        first observations, ``(len(envs), width, obs_len)``."""
        seeds = [episode_seed(self.rng(int(i))) for i in envs]
        obs = self.core.restart(envs.tolist(), seeds)
        return obs.reshape(len(envs), self.rows, -1)[:, self.agents]

    def rng(self, i: int) -> np.random.Generator:
        """Env ``i``'s ``np_random`` (unseeded on first use)."""
        rng = self.rngs[i]
        if rng is None:
            rng = self.rngs[i] = seeding.np_random(None)[0]
        return rng

    def episode_seeds(self, which: np.ndarray) -> np.ndarray:
        """Next episode seeds (from each env's ``np_random``) for the envs in ``which``."""
        seeds = np.zeros(self.n, np.uint64)
        for i in np.flatnonzero(which):
            seeds[i] = episode_seed(self.rng(int(i)))
        return seeds

    def reset(self, seed: int | Sequence[int | None] | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        for i, s in enumerate(_seed_list(seed, self.n)):
            if s is not None or self.rngs[i] is None:
                self.rngs[i] = seeding.np_random(s)[0]
        obs, _, _, _, info, terms = self.core.reset(self.episode_seeds(np.ones(self.n, bool)).tolist())
        self.steps[:] = 0
        return self.select(obs), self.select(info), self.select(terms)

    def step(self, actions: Any, reset: np.ndarray) -> tuple[np.ndarray, ...]:
        """One step of every env (``reset`` ones restart instead); the agents' rows of
        ``(obs, rewards, terminated, truncated, info, terms)``, the flags per env."""
        out = self.core.step(self.actions(actions), reset, self.episode_seeds(reset))
        obs, rewards, terminated, truncated, info, terms = (self.select(a) for a in out)
        if self.width > 1 or self.rows > 1:
            terminated, truncated = out[2][:: self.rows], out[3][:: self.rows]
        return obs, rewards, terminated, truncated, info, terms

    def actions(self, actions: Any) -> np.ndarray:
        a = np.ascontiguousarray(as_action(actions, (self.n * self.width, 2)), dtype=np.float64)
        if self.index is None:
            return a
        full = np.zeros((self.n * self.rows, 2))
        full[self.index] = a
        return full

    def time_limit(self, truncated: np.ndarray, reset: np.ndarray) -> np.ndarray:
        """Counts the step and truncates at ``max_episode_steps`` (as ``TimeLimit`` does)."""
        self.steps += 1
        if reset.any():
            self.steps[reset] = 0
        if self.max_episode_steps is None:
            return truncated
        np.logical_or(truncated, self.steps >= self.max_episode_steps, out=truncated)
        return truncated

    def get_state(self, i: int) -> dict[str, Any]:
        rng = self.rngs[i]
        return {
            "core": self.core.get_state(i),
            "np_random": None if rng is None else rng.bit_generator.state,
            "steps": int(self.steps[i]),
        }

    def set_state(self, i: int, state: dict[str, Any]) -> None:
        self.core.set_state(i, state["core"])
        if state["np_random"] is not None:
            rng = self.rngs[i] = seeding.np_random(0)[0]
            rng.bit_generator.state = state["np_random"]
        self.steps[i] = state["steps"]


#: The keys of :func:`info_dict`, in order, and their masks' (``_key``).
_INFO_KEYS = tuple(_core.INFO_FIELDS)
_MASK_KEYS = tuple("_" + k for k in (*_core.INFO_FIELDS, "reward_terms", "termination_reason"))
_PARAM_MASK_KEYS = tuple("_" + k for k in _core.PARAM_FIELDS)


def info_dict(
    info: np.ndarray, terms: np.ndarray, params: tuple[np.ndarray, np.ndarray] | None = None
) -> dict[str, Any]:
    """Gymnasium's vector info: one array per key, with an all-true ``_key`` mask; and where
    envs (re)started an episode, ``params = (values, started)``, its ``param_*`` entries, masked
    to the envs that started. The columns are views of ``info``, ``terms`` and ``values``."""
    n = info.shape[0]
    d: dict[str, Any] = {}
    if params is not None:
        values, started = params
        d.update(zip(_core.PARAM_FIELDS, values.T, strict=True))
        d.update(dict.fromkeys(_PARAM_MASK_KEYS, started))
    d.update(zip(_INFO_KEYS, info.T, strict=True))
    d["reward_terms"] = dict(zip(_core.REWARD_TERMS, terms.T, strict=True))
    # Most rows run on (code 0): name only the ended ones.
    reasons = np.empty(n, dtype=np.object_)  # None-filled
    codes = info[:, TERMINATION_CODE]
    ended = codes.nonzero()[0]
    reasons[ended] = REASONS[codes[ended].astype(np.intp)]
    d["termination_reason"] = reasons
    d.update(dict.fromkeys(_MASK_KEYS, np.ones(n, bool)))
    return d


class CarFollowVectorEnv(VectorEnv[np.ndarray, np.ndarray, np.ndarray]):
    """``num_envs`` car-following envs stepped in parallel in Rust (GIL released), with
    Gymnasium 1.x next-step autoreset: after an env ends, its next ``step`` resets it (its
    action is ignored, reward 0, flags False).

    Made by ``gym.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point", **kwargs)``
    with the keyword arguments of :class:`carfollow.CarFollowEnv`, plus ``threads`` (0: one per
    core); ``scenario`` may also be a list of one scenario per env. ``reset(seed=s)`` seeds env
    ``i`` with ``s + i``: env ``i`` then gives exactly the numbers of ``gym.make(id, **kwargs)``
    reset with ``seed=s + i`` and fed the same actions.
    """

    metadata: dict[str, Any] = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        scenario: str | Sequence[str] = "lane_change",
        observation: str = "estimated",
        render_mode: str | None = None,
        max_episode_steps: int | None = None,
        threads: int = 0,
        **sections: Any,
    ) -> None:
        if render_mode is not None:
            raise ConfigError(f"render_mode = {render_mode!r}; the native vector env does not render (allowed: None)")
        self._b = Batch(num_envs, scenario, observation, threads, max_episode_steps, sections)
        if self._b.width != 1:
            raise ConfigError(
                f"a platoon of {self._b.width} agents: use carfollow.platoon_env (PettingZoo) or "
                "CarFollowSB3VecEnv (a row per follower); this vector env drives one follower per env"
            )
        self.num_envs = self._b.n
        self.config = self._b.config
        self.features = self._b.features
        self.single_observation_space = self._b.single_observation_space
        self.single_action_space = self._b.single_action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.metadata = {**self.metadata, "render_fps": self.config["timing"]["control_hz"]}
        self.render_mode = None
        self._done: np.ndarray | None = None
        self._params = np.zeros((self.num_envs, len(_core.PARAM_FIELDS)))

    def reset(
        self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if options:
            raise ConfigError(f"unknown reset options {sorted(options)}; the vector env takes none")
        super().reset(seed=seed if isinstance(seed, (int, type(None))) else None)
        obs, info, terms = self._b.reset(seed)
        self._done = np.zeros(self.num_envs, bool)
        self._params = self._b.core.episode_params()
        return obs, info_dict(info, terms, (self._params.copy(), np.ones(self.num_envs, bool)))

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if self._done is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        reset = self._done
        obs, rewards, terminated, truncated, info, terms = self._b.step(actions, reset)
        truncated = self._b.time_limit(truncated, reset)
        self._done = terminated | truncated
        params = None
        if reset.any():
            # Only the envs that restarted drew new parameters.
            started = np.flatnonzero(reset)
            self._params[started] = self._b.core.episode_params(started.tolist())
            params = (self._params.copy(), reset.copy())
        return obs, rewards, terminated, truncated, info_dict(info, terms, params)

    def get_state(self, i: int) -> dict[str, Any]:
        """The complete state of env ``i`` (see ``CarFollowEnv.get_state``)."""
        return self._b.get_state(i)

    def set_state(self, i: int, state: dict[str, Any]) -> None:
        """Restores env ``i`` (its pending autoreset is not part of the state)."""
        self._b.set_state(i, state)
