"""Platoons in Python: a PettingZoo ``ParallelEnv`` with every follower an agent, and
``carfollow/Platoon-v0``, a Gymnasium env in which the agent drives one follower of a string
whose other cars run the reference controller (mixed autonomy). Both are thin shells over the
core's platoon (``platoon`` section): one row per follower, stepped in Rust.

Training one shared policy on every follower with stable-baselines3 needs no per-agent Python
loop: ``carfollow.CarFollowSB3VecEnv.platoons(env_id, platoons, followers)`` is a ``VecEnv``
with a row per follower, fed by the Rust batch.
"""

from __future__ import annotations

import functools
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding

from carfollow import _core
from carfollow.env import CarFollowEnv, episode_seed
from carfollow.errors import ConfigError
from carfollow.vector import CarFollowVectorEnv

__all__ = ["PlatoonEnv", "PlatoonParallelEnv", "PlatoonVectorEnv", "agent_name", "platoon_env", "platoon_section"]


def agent_name(i: int) -> str:
    """The agent of follower ``i`` (0-based): ``follower_1`` is the first behind the leader."""
    return f"follower_{i + 1}"


#: Platoon-v0's own keyword arguments (the ``platoon`` section's keys).
PLATOON_ARGS = ("followers", "agent_index", "string_weight")


def platoon_section(kwargs: dict[str, Any]) -> dict[str, Any]:
    """``kwargs`` with the Platoon-v0 arguments ``followers``, ``agent_index`` and
    ``string_weight`` moved into the ``platoon`` section (which they override)."""
    kwargs = dict(kwargs)
    section = dict(kwargs.pop("platoon", None) or {})
    for key in PLATOON_ARGS:
        if key in kwargs:
            section[key] = kwargs.pop(key)
    if section:
        kwargs["platoon"] = section
    return kwargs


def _check_agent(followers: Any, agent_index: Any) -> None:
    """What only an env with an agent asks of its arguments: an agent's follower, one of
    ``followers`` (the core validates the platoon section itself, ``followers`` included, and
    allows ``agent_index = 0``: no agent)."""
    counted = isinstance(followers, (int, np.integer)) and 1 <= followers <= _core.MAX_FOLLOWERS
    if counted and (not isinstance(agent_index, (int, np.integer)) or not 1 <= agent_index <= followers):
        raise ConfigError(
            f"platoon.agent_index = {agent_index!r} is out of range; allowed: [1, followers = {followers}]"
        )


def _row_info(row: np.ndarray, terms: np.ndarray) -> dict[str, Any]:
    info: dict[str, Any] = {k: float(v) for k, v in zip(_core.INFO_FIELDS, row, strict=True)}
    info["reward_terms"] = {k: float(v) for k, v in zip(_core.REWARD_TERMS, terms, strict=True)}
    code = int(info["termination_code"])
    info["termination_reason"] = _core.TERMINATION_REASONS[code - 1] if code else None
    return info


try:
    from pettingzoo import ParallelEnv as _Parallel
except ImportError:  # pettingzoo is the "marl" extra
    _Parallel = object


class PlatoonParallelEnv(_Parallel):  # type: ignore[misc]
    """A leader and ``followers`` followers, every follower an agent (``follower_1`` first
    behind the leader). Each agent observes, acts and is rewarded as the pair env's follower
    does, relative to the car in front of it; ``platoon={"string_weight": w}`` adds a term on
    the spacing errors of the cars behind each agent (``"string_scope": "all"``: one shared
    term). A failure anywhere (a collision, leaving the road) ends the episode for every agent;
    ``infos[agent]["termination_reason"]`` says whose. ``state()`` is every follower's
    privileged observation (true relative state, rates and predecessor accelerations),
    concatenated: for centralised critics.

    Made by ``carfollow.platoon_env(followers=N, **sections)`` with the pair env's
    configuration sections (and ``scenario``, ``observation``, ``render_mode``).
    """

    metadata: dict[str, Any] = {
        "render_modes": ["human", "rgb_array"],
        "name": "carfollow_platoon_v0",
        "is_parallelizable": True,
    }

    def __init__(
        self, followers: int = 4, scenario: str = "random", render_mode: str | None = None, **sections: Any
    ) -> None:
        observation = sections.pop("observation", "estimated")
        sections = platoon_section({**sections, "followers": followers, "agent_index": None})
        # One single env of the pair's kind does the configuration, rendering and state.
        self._env = CarFollowEnv(scenario=scenario, observation=observation, render_mode=render_mode, **sections)
        self._core = self._env._core
        self.config = self._env.config
        self.render_mode = render_mode
        self.possible_agents = [agent_name(i) for i in range(int(followers))]
        self.agents: list[str] = []
        self._obs_space = self._env.observation_space
        self._act_space = self._env.action_space
        n_full = len(_core.features("full"))
        self.state_space = spaces.Box(-_core.OBS_BOUND, _core.OBS_BOUND, (int(followers) * n_full,), np.float32)
        self._np_random, _ = seeding.np_random(None)

    @functools.cache  # noqa: B019 (one space object per agent, as PettingZoo asks)
    def observation_space(self, agent: str) -> spaces.Space[Any]:
        return self._obs_space

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Space[Any]:
        return self._act_space

    def _pack(self, obs: np.ndarray, info: np.ndarray, terms: np.ndarray) -> tuple[dict[str, Any], dict[str, Any]]:
        names = self.possible_agents
        return (
            {a: obs[i] for i, a in enumerate(names)},
            {a: _row_info(info[i], terms[i]) for i, a in enumerate(names)},
        )

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        if seed is not None:
            self._np_random, _ = seeding.np_random(seed)
        self._core.reset(episode_seed(self._np_random))
        self.agents = list(self.possible_agents)
        obs, info = self._pack(*self._core.rows_now())
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, actions: dict[str, Any]) -> tuple[dict[str, Any], ...]:
        if not self.agents:
            raise gym.error.ResetNeeded("every agent's episode has ended: call reset()")
        rows = np.zeros((len(self.possible_agents), 2))
        for i, a in enumerate(self.possible_agents):
            if a in actions:
                rows[i] = np.asarray(actions[a], dtype=np.float64).reshape(2)
        obs, rewards, terminated, truncated, info, terms = self._core.step_rows(np.ascontiguousarray(rows))
        o, infos = self._pack(obs, info, terms)
        names = self.agents
        out = (
            {a: o[a] for a in names},
            {a: float(rewards[self.possible_agents.index(a)]) for a in names},
            dict.fromkeys(names, bool(terminated)),
            dict.fromkeys(names, bool(truncated and not terminated)),
            {a: infos[a] for a in names},
        )
        if terminated or truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return out

    def state(self) -> np.ndarray:
        return self._core.full_observations().ravel()

    def render(self) -> np.ndarray | None:
        return self._env.render()

    def close(self) -> None:
        self._env.close()

    def get_state(self) -> dict[str, Any]:
        """The complete state (the platoon and the seed stream): ``set_state`` continues from it
        bit for bit."""
        return {
            "core": self._core.get_state(),
            "np_random": self._np_random.bit_generator.state,
            "agents": list(self.agents),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        self._core.set_state(state["core"])
        self._np_random.bit_generator.state = state["np_random"]
        self.agents = list(state["agents"])


def platoon_env(followers: int = 4, **sections: Any) -> PlatoonParallelEnv:
    """A PettingZoo ``ParallelEnv`` of ``followers`` agents (see :class:`PlatoonParallelEnv`)."""
    return PlatoonParallelEnv(followers=followers, **sections)


class PlatoonEnv(CarFollowEnv):
    """``carfollow/Platoon-v0``, mixed autonomy: the agent drives follower ``agent_index`` of a
    string of ``followers`` behind the scenario's leader; the others run the reference
    controller (``platoon={"controller": "cacc"}``, ``"idm"``, ``"pd"`` for others). The agent
    observes and acts as the pair env's follower; its reward is the pair's plus
    ``string_weight`` times the mean capped spacing cost of the cars behind it (in the spirit of
    Flow's wave attenuation, with dynamic cars): a car that damps a wave earns what those behind
    it save. A failure anywhere in the string ends the episode; ``info["failures"]`` names whose,
    and ``info["termination_reason"]`` is the agent's own (None when another car's failure ended
    it), as the vector env's rows and the PettingZoo env's agents report theirs.
    Rendering shows the whole string.

    Arguments: ``followers`` (default 4), ``agent_index`` (1-based, default 2), ``string_weight``
    (default 0.5), and the pair env's (``scenario`` default ``"random"``, configuration
    sections).
    """

    def __init__(self, followers: int = 4, agent_index: int = 2, string_weight: float = 0.5, **kwargs: Any) -> None:
        _check_agent(followers, agent_index)
        kwargs = platoon_section(
            {**kwargs, "followers": followers, "agent_index": int(agent_index), "string_weight": string_weight}
        )
        kwargs.setdefault("scenario", "random")
        super().__init__(**kwargs)

    def step(self, action: Any) -> tuple[np.ndarray, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = super().step(action)
        if terminated:
            codes = self._core.rows_now()[1][:, _core.INFO_FIELDS.index("termination_code")].astype(int)
            info["failures"] = {agent_name(i): _core.TERMINATION_REASONS[c - 1] for i, c in enumerate(codes) if c}
        return obs, reward, terminated, truncated, info

    def __setstate__(self, d: dict[str, Any]) -> None:
        platoon = d["init"]["platoon"]
        args = {k: platoon[k] for k in PLATOON_ARGS}
        self.__init__(render_mode=d["render_mode"], **d["init"], **args)  # type: ignore[misc]
        self.set_state(d["state"])


class PlatoonVectorEnv(CarFollowVectorEnv):
    """``carfollow/Platoon-v0``'s native vector env: ``num_envs`` platoons stepped in Rust, the
    agent's follower of each a row (the same numbers as ``gym.make("carfollow/Platoon-v0")``
    reset with ``seed + i``)."""

    def __init__(
        self, num_envs: int = 1, followers: int = 4, agent_index: int = 2, string_weight: float = 0.5, **kwargs: Any
    ) -> None:
        _check_agent(followers, agent_index)
        kwargs = platoon_section(
            {**kwargs, "followers": followers, "agent_index": int(agent_index), "string_weight": string_weight}
        )
        kwargs.setdefault("scenario", "random")
        super().__init__(num_envs=num_envs, **kwargs)
