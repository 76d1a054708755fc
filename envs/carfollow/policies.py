"""The paper's sliding-mode controller as a reference policy with stable-baselines3's
``predict`` signature, so that ``evaluate_policy`` and the baselines run it like a model."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from carfollow import _core
from carfollow.errors import ConfigError, ShapeError

__all__ = [
    "HeadwayPDPolicy",
    "IDMPolicy",
    "MPCPolicy",
    "ORACLE_ENV_KWARGS",
    "OraclePolicy",
    "POLICIES",
    "RandomPolicy",
    "SafetyFilteredPolicy",
    "SlidingModePolicy",
    "TRACE_FIELDS",
    "behind_filter",
    "env_config",
    "load_model",
    "make_policy",
    "model_env_kwargs",
    "pretrained",
    "pretrained_names",
    "resolve",
]

#: The reference controller's internal signals kept in ``SlidingModePolicy.last_trace``.
TRACE_FIELDS = tuple(_core.TRACE_FIELDS)


def _as_batch(observation: Any) -> tuple[np.ndarray, bool]:
    """A C-contiguous float32 ``(n, d)`` batch from one observation or a batch; and whether it
    was a single one."""
    obs = np.asarray(observation, dtype=np.float32)
    single = obs.ndim == 1
    batch = np.ascontiguousarray(obs[None, :] if single else obs)
    if batch.ndim != 2:
        raise ShapeError(f"observation has shape {np.shape(observation)}, expected (d,) or (n, d)")
    return batch, single


def _rows_state(
    state: Any, kept: np.ndarray | None, episode_start: Any, n: int, width: int
) -> tuple[np.ndarray, np.ndarray]:
    """A stateful controller's ``(n, width)`` state for a call (``state`` if given, else the one
    ``kept`` inside the policy if it fits, else fresh rows) and the rows to reset."""
    if state is not None:
        st = np.array(state, dtype=np.float64, order="C", copy=True)
        fresh = np.zeros(n, bool)
    elif kept is not None and kept.shape[0] == n:
        st, fresh = kept, np.zeros(n, bool)
    else:
        st, fresh = np.zeros((n, width), np.float64), np.ones(n, bool)
    if st.shape != (n, width):
        raise ShapeError(f"state has shape {st.shape}, expected ({n}, {width})")
    starts = fresh if episode_start is None else fresh | np.asarray(episode_start, dtype=bool).reshape(n)
    return st, np.ascontiguousarray(starts)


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
        #: The controller's internal signals of the last call, one row per env
        #: (``TRACE_FIELDS``: S_long, S_lat, commanded S_long', S_lat', sigma, acceleration).
        self.last_trace: np.ndarray | None = None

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
        obs, single = _as_batch(observation)
        n = obs.shape[0]
        st, starts = _rows_state(state, self._state, episode_start, n, _core.CONTROLLER_STATE_LEN)
        trace = np.zeros((n, len(TRACE_FIELDS)), np.float64)
        actions = self._ctl.act(obs, st, starts, trace)
        self._state, self.last_trace = st, trace
        return (actions[0] if single else actions), st.copy()


class MPCPolicy:
    """The linear time-varying model predictive controller, in Rust (Clarabel's QP solver),
    acting on the ``"estimated"`` observation the reference reads: spacing error, closing speed,
    lateral offset and relative heading over a horizon of ``params["horizon"]`` steps, within
    the comfort, jerk, steering, friction and minimum-gap / time-to-collision constraints
    (``params`` overrides them; ``MPCPolicy(env).params`` lists every one with its default).
    ``model_lag=True`` adds the believed first-order lag of the acceleration (``params["lag"]``,
    0.3 s by default) to its model.

    Stateful like :class:`SlidingModePolicy` (the last inputs, for the rate limits; the lagged
    acceleration it estimates), with the same ``predict`` convention. The rows of a batch are
    solved in parallel. ``last_stats`` holds, per row of the last call, the solve's wall time
    [s], whether the QP was solved (1), the fallback braked (0) or the plan was held between
    solves (-1, ``params["every"]``), and the gap constraints' slack [m].
    """

    def __init__(self, env: Any, params: dict[str, Any] | None = None, model_lag: bool | None = None) -> None:
        merged = dict(params or {})
        if model_lag is not None:
            merged["model_lag"] = model_lag
        self._ctl = _core.MpcController(env_config(env), merged)
        #: The effective MPC parameters.
        self.params: dict[str, Any] = self._ctl.params
        self._state: np.ndarray | None = None
        self.last_stats: np.ndarray | None = None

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
        """Actions for one observation or a batch; returns ``(actions, state)`` (see
        :class:`SlidingModePolicy`)."""
        obs, single = _as_batch(observation)
        n = obs.shape[0]
        st, starts = _rows_state(state, self._state, episode_start, n, _core.MPC_STATE_LEN)
        stats = np.zeros((n, 3), np.float64)
        actions = self._ctl.act(obs, st, starts, stats)
        self._state, self.last_stats = st, stats
        return (actions[0] if single else actions), st.copy()


class _LaggedMPC(MPCPolicy):
    """:class:`MPCPolicy` with the actuator lag in its model (the ``mpc_lag`` spec)."""

    def __init__(self, env: Any, params: dict[str, Any] | None = None) -> None:
        super().__init__(env, params, model_lag=True)


class OraclePolicy:
    """The privileged sampling planner (MPPI on the simulator itself, in Rust): every
    ``params["hold"]`` control periods it rolls ``params["samples"]`` candidate action sequences
    out from a copy of each env's complete state, in the native batch, and applies the first
    decision of the best. It sees the leader's future, the sensor noise and the episode's
    physical parameters as the simulation will play them, so it is an upper reference, not a
    controller: its score is how much of a condition's return is achievable at all (a lower
    bound on the best possible, growing with the budget). ``params`` overrides the budget and
    sampling (``OraclePolicy(env).params`` lists them); the ``oracle`` spec runs it as a
    residual on the reference (``carfollow.policies.ORACLE_ENV_KWARGS``), so its zero sequence
    is the reference itself.

    ``env`` is the :class:`carfollow.CarFollowVectorEnv` or the single env it acts on (it reads
    their state); pairs only. ``values`` holds each env's predicted return over the last plan's
    horizon and tail.
    """

    def __init__(self, env: Any, params: dict[str, Any] | None = None) -> None:
        # The simulator under the env: a vector env's (or its SB3 wrapper's) batch, a single env's.
        holders = (env, getattr(env, "_b", None), getattr(env, "unwrapped", None))
        cores = [getattr(h, a, None) for h in holders for a in ("core", "_core")]
        self._batch = next((c for c in cores if isinstance(c, _core.CoreBatch)), None)
        self._env = next((c for c in cores if isinstance(c, _core.CoreEnv)), None)
        if self._batch is None and self._env is None:
            raise ConfigError(
                "the oracle plans on the simulator: it needs a carfollow env or CarFollowVectorEnv, "
                f"not {type(env).__name__}"
            )
        self._oracle = _core.Oracle(self._batch.num_envs if self._batch is not None else 1, params)
        #: The effective planner parameters.
        self.params: dict[str, Any] = self._oracle.params

    @property
    def values(self) -> np.ndarray:
        """Each env's predicted return over its last plan's horizon and tail."""
        return np.asarray(self._oracle.values)

    def reset(self) -> None:
        """Forgets the plans: the next call plans afresh."""
        self._oracle.reset()

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        """The actions for the env's current state (the observation is not read: the planner
        sees more); returns ``(actions, None)``."""
        if self._batch is not None:
            return self._oracle.act_batch(self._batch), None
        assert self._env is not None  # one of the two, checked when made
        return self._oracle.act_env(self._env), None


def _acts_through(cfg: dict[str, Any]) -> bool:
    """Whether an agent's action is not the command the car gets (a ``residual`` or the rate
    mode), in an env's configuration or its kwargs."""
    return cfg.get("residual") is not None or (cfg.get("action") or {}).get("mode") == "rate"


def behind_filter(policy: Any, env: Any) -> Any:
    """``policy`` behind the safety filter in ``env``: the env's own when it has a ``safety``
    section (run in the step, on the command a residual or the rate mode forms), else
    :class:`SafetyFilteredPolicy` on its actions. A residual or rate-mode agent without the
    section is refused: its actions are not the commands the wrapper filters."""
    cfg = env_config(env)
    if cfg.get("safety") is not None:
        return policy
    if _acts_through(cfg):
        raise ConfigError(
            "a residual or rate-mode policy is filtered inside the step: make its env with safety={} "
            "(carfollow.agent_kwargs('SPEC+safety') includes it)"
        )
    return SafetyFilteredPolicy(policy, env)


#: What the ``oracle`` spec brings to the env it is scored in: it plans residuals on the
#: reference, at full authority.
ORACLE_ENV_KWARGS: dict[str, Any] = {"residual": {"base": "smc", "scale": 1.0}}


class SafetyFilteredPolicy:
    """Any policy with the control-barrier safety filter on its actions (the ``"SPEC+safety"``
    spec; :class:`carfollow.wrappers.SafetyFilter` is the same filter as an env wrapper): the
    torque lowered as little as the barrier on the gap needs, the steering unchanged.
    ``last_active`` says, per row of the last call, whether the filter changed the action."""

    def __init__(self, policy: Any, env: Any, params: dict[str, Any] | None = None) -> None:
        self.policy = policy
        self._filter = _core.SafetyFilter(env_config(env), params)
        self.last_active: np.ndarray | None = None

    def reset(self) -> None:
        """Resets the filtered policy (the filter keeps no state)."""
        reset = getattr(self.policy, "reset", None)
        if callable(reset):
            reset()

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """The policy's actions for ``observation``, filtered; and the policy's state."""
        actions, state = self.policy.predict(
            observation, state=state, episode_start=episode_start, deterministic=deterministic
        )
        obs, single = _as_batch(observation)
        batch = np.ascontiguousarray(np.asarray(actions, np.float32).reshape(obs.shape[0], 2))
        filtered, self.last_active, _ = self._filter.filter(obs, batch)
        return (filtered[0] if single else filtered), state


class _Stateless:
    """``predict`` for controllers without memory, on single or batched observations."""

    def _act(self, obs: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def reset(self) -> None:
        """Nothing to forget."""

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        batch, single = _as_batch(observation)
        actions = self._act(batch)
        return (actions[0] if single else actions), None


class IDMPolicy(_Stateless):
    """The Intelligent Driver Model with highway-env's parameters (``a`` = 3, ``b`` = 5 m/s^2,
    ``T`` = 1.5 s, ``s0`` = 10 m centre to centre, ``delta`` = 4, ``v0`` = 30 m/s) and
    pure-pursuit steering towards the leader's rear axle. Acts on the sensor entries of any
    observation mode; ``params`` overrides the IDM parameters."""

    def __init__(self, env: Any, params: dict[str, Any] | None = None) -> None:
        self._ctl = _core.ClassicalController("idm", env_config(env), params)

    def _act(self, obs: np.ndarray) -> np.ndarray:
        return self._ctl.act(obs)


class HeadwayPDPolicy(_Stateless):
    """Constant-time-headway PD, ``a = ((v_leader - v) + lambda e) / h`` on the task's desired
    gap (``lambda`` = 0.4 /s, acceleration within [-3, 2] m/s^2), with pure-pursuit steering.
    Acts on the sensor entries of any observation mode; ``params`` overrides its gains."""

    def __init__(self, env: Any, params: dict[str, Any] | None = None) -> None:
        self._ctl = _core.ClassicalController("pd", env_config(env), params)

    def _act(self, obs: np.ndarray) -> np.ndarray:
        return self._ctl.act(obs)


class RandomPolicy(_Stateless):
    """Uniform random actions in [-1, 1]^2, seeded."""

    def __init__(self, env: Any, seed: int | None = 0) -> None:
        self._rng = np.random.default_rng(seed)

    def _act(self, obs: np.ndarray) -> np.ndarray:
        return self._rng.uniform(-1.0, 1.0, (obs.shape[0], 2)).astype(np.float32)


#: Policy names for :func:`make_policy`, besides paths to saved models.
POLICIES = {
    "smc": SlidingModePolicy,
    "idm": IDMPolicy,
    "pd": HeadwayPDPolicy,
    "mpc": MPCPolicy,
    "mpc_lag": _LaggedMPC,
    "random": RandomPolicy,
    "oracle": OraclePolicy,
}
#: Saved models: stable-baselines3's zip files (``baselines/train.py``) and RLlib modules
#: (``baselines/train_rllib.py``, ``carfollow.rllib.save``), each with a ``model.json`` sidecar.
SB3_SUFFIX, RLLIB_SUFFIX = ".zip", ".rllib"
#: Appended to any policy spec: the policy behind the safety filter.
SAFETY_SUFFIX = "+safety"
MODEL_SUFFIXES = (SB3_SUFFIX, RLLIB_SUFFIX)


#: The spec prefix of the policies shipped in the package: ``pretrained:NAME``.
PRETRAINED_PREFIX = "pretrained:"
_PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained"


def pretrained_names() -> list[str]:
    """The names of the policies shipped in the package (``pretrained:NAME``)."""
    return sorted(p.stem for p in _PRETRAINED_DIR.glob("*.zip"))


def pretrained_path(name: str) -> Path:
    """The model file of the shipped policy ``name`` (its ``.json`` sidecar beside it holds the
    command and configuration that trained it)."""
    path = _PRETRAINED_DIR / f"{name}{SB3_SUFFIX}"
    if not path.is_file():
        raise ConfigError(f"pretrained policy {name!r} does not exist; allowed: {', '.join(pretrained_names())}")
    return path


def resolve(spec: str) -> str:
    """A policy spec with ``pretrained:NAME`` replaced by the shipped model's path (a
    ``+safety`` suffix kept); any other spec unchanged."""
    base, filtered = spec.removesuffix(SAFETY_SUFFIX), spec.endswith(SAFETY_SUFFIX)
    if not base.startswith(PRETRAINED_PREFIX):
        return spec
    return str(pretrained_path(base.removeprefix(PRETRAINED_PREFIX))) + (SAFETY_SUFFIX if filtered else "")


def pretrained(name: str) -> Any:
    """The shipped policy ``name`` (``"ppo"``, ``"ppo_dr"``, ``"residual_dr"``, ``"residual_obs"``;
    see :func:`pretrained_names`) as a stable-baselines3 model: ``predict(obs, deterministic=True)``
    on an env with its side of the training env, ``carfollow.agent_kwargs("pretrained:NAME")``
    (its control rate, observation and action; the world is yours to choose; :func:`model_env_kwargs`
    gives the whole training env)."""
    return load_model(str(pretrained_path(name)))


def is_model(spec: str) -> bool:
    """Whether a policy spec is a saved model (a path by its suffix, or ``pretrained:NAME``),
    filtered or not."""
    return resolve(spec).removesuffix(SAFETY_SUFFIX).rstrip("/").endswith(MODEL_SUFFIXES)


def model_env_kwargs(spec: str) -> dict[str, Any]:
    """The env kwargs a policy acts in: a saved model's training ones (its ``model.json``
    sidecar), the oracle's ``ORACLE_ENV_KWARGS``, else none (the defaults); behind the
    filter (``+safety``), a residual or rate-mode agent's also have ``safety={}``
    (:func:`behind_filter`)."""
    import json

    spec = resolve(spec)
    base = spec.removesuffix(SAFETY_SUFFIX)
    kwargs: dict[str, Any] = {}
    if base == "oracle":
        kwargs = {k: dict(v) for k, v in ORACLE_ENV_KWARGS.items()}
    elif is_model(spec):
        sidecar = Path(base.rstrip("/")).with_suffix(".json")
        if sidecar.exists():
            kwargs = json.loads(sidecar.read_text()).get("env_kwargs", {})
    # A residual or rate-mode agent is filtered inside the step (see behind_filter).
    if spec.endswith(SAFETY_SUFFIX) and _acts_through(kwargs):
        kwargs = {**kwargs, "safety": {}}
    return kwargs


def load_model(path: str) -> Any:
    """A model saved by ``baselines/train.py`` (or any stable-baselines3 PPO, SAC or TD3 zip),
    or an RLlib policy saved by ``baselines/train_rllib.py`` (a ``.rllib`` directory)."""
    import json

    p = Path(resolve(path).rstrip("/"))
    if not p.exists():
        raise ConfigError(f"no model at {path}")
    if p.suffix == RLLIB_SUFFIX:
        from carfollow import rllib

        return rllib.load(p)

    import stable_baselines3 as sb3
    from stable_baselines3.common.base_class import BaseAlgorithm

    sidecar = p.with_suffix(".json")
    algos: dict[str, type[BaseAlgorithm]] = {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}
    if sidecar.exists():
        algo = json.loads(sidecar.read_text())["algo"]
        return algos[algo].load(p, device="cpu")
    for cls in algos.values():
        try:
            return cls.load(p, device="cpu")
        except (ValueError, KeyError, TypeError, AssertionError):
            continue
    raise ConfigError(f"{path} is not a PPO, SAC or TD3 model")


def make_policy(spec: str, env: Any, seed: int = 0) -> Any:
    """``"smc"``, ``"idm"``, ``"pd"``, ``"mpc"``, ``"mpc_lag"``, ``"random"``, ``"oracle"``, a shipped
    ``"pretrained:NAME"`` or a path to a saved model (SB3's ``.zip``, RLlib's ``.rllib``), for
    ``env``; any of them with ``"+safety"`` appended behind the safety filter
    (:func:`behind_filter`)."""
    spec = resolve(spec)
    if spec.endswith(SAFETY_SUFFIX):
        return behind_filter(make_policy(spec.removesuffix(SAFETY_SUFFIX), env, seed), env)
    if spec in POLICIES:
        return RandomPolicy(env, seed) if spec == "random" else POLICIES[spec](env)
    if is_model(spec):
        return load_model(spec)
    raise ConfigError(
        f"policy = {spec!r}; allowed: {', '.join(POLICIES)}, pretrained:NAME ({', '.join(pretrained_names())}) "
        "or a path to a saved model (.zip or .rllib)"
    )
