"""The paper's sliding-mode controller as a reference policy with stable-baselines3's
``predict`` signature, so that ``evaluate_policy`` and the baselines run it like a model."""

from __future__ import annotations

from typing import Any

import numpy as np

from carfollow import _core
from carfollow.errors import ConfigError, ShapeError

__all__ = ["SlidingModePolicy", "env_config"]


def env_config(env: Any) -> dict[str, Any]:
    """The effective configuration of a carfollow env, vector env or SB3 vector env (through
    any wrappers)."""
    for candidate in (env, getattr(env, "unwrapped", None)):
        cfg = getattr(candidate, "config", None)
        if isinstance(cfg, dict):
            return cfg
    if hasattr(env, "get_attr"):  # any SB3 VecEnv (Dummy, Subproc, wrappers) over carfollow envs
        try:
            cfg = env.get_attr("config", [0])[0]
        except AttributeError:
            cfg = None
        if isinstance(cfg, dict):
            return cfg
    raise ConfigError(f"{type(env).__name__} is not a carfollow environment (it has no .config)")


class SlidingModePolicy:
    """The second-order sliding-mode (twisting) controller of the paper, acting only on the
    ``"estimated"`` observation (sensors plus observers), run in Rust.

    The controller is stateful (twisting states, the lateral integral, the held steering).
    ``predict`` keeps that state per env row and returns it as the second element, SB3's
    recurrent convention: pass it back as ``state`` (``evaluate_policy`` does), or leave
    ``state=None`` to use the state kept inside the policy. Rows with ``episode_start`` set are
    reset; call :meth:`reset` when starting a new episode without ``episode_start``.

    >>> import gymnasium as gym, carfollow
    >>> env = gym.make("carfollow/StopAndGo-v0")
    >>> policy = carfollow.SlidingModePolicy(env)
    >>> obs, info = env.reset(seed=0)
    >>> action, _ = policy.predict(obs, deterministic=True)
    """

    def __init__(self, env: Any) -> None:
        cfg = env_config(env)
        if cfg["observation"] != "estimated":
            raise ConfigError(
                f"SlidingModePolicy acts on the 'estimated' observation; this env observes {cfg['observation']!r}"
            )
        self._ctl = _core.ReferenceController(cfg)
        self._state: np.ndarray | None = None
        self.observation_space = getattr(env, "single_observation_space", None) or env.observation_space

    def reset(self) -> None:
        """Forgets the internal state: the next call starts fresh episodes."""
        self._state = None

    def predict(
        self,
        observation: np.ndarray,
        state: np.ndarray | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Actions for one observation ``(17,)`` or a batch ``(n, 17)``; returns
        ``(actions, state)``. The controller is deterministic: ``deterministic`` is accepted
        for SB3 compatibility and has no effect."""
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        if single:
            obs = obs[None, :]
        if obs.ndim != 2:
            raise ShapeError(f"observation has shape {np.shape(observation)}, expected (17,) or (n, 17)")
        obs = np.ascontiguousarray(obs)
        n = obs.shape[0]
        if state is not None:
            st = np.array(state, dtype=np.float64, order="C", copy=True)
            fresh = np.zeros(n, bool)
        elif self._state is not None and self._state.shape[0] == n:
            st, fresh = self._state, np.zeros(n, bool)
        else:
            st, fresh = np.zeros((n, 4), np.float64), np.ones(n, bool)
        if st.shape != (n, 4):
            raise ShapeError(f"state has shape {st.shape}, expected ({n}, 4)")
        starts = fresh if episode_start is None else fresh | np.asarray(episode_start, dtype=bool).reshape(n)
        actions = self._ctl.act(obs, st, np.ascontiguousarray(starts))
        self._state = st
        return (actions[0] if single else actions), st.copy()
