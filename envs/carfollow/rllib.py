"""RLlib (Ray's RL library, new API stack) on the carfollow envs: the ``ray`` extra.

Two lines give an algorithm config the env, its runners stepping the native batch::

    from ray.rllib.algorithms.ppo import PPOConfig
    from carfollow.rllib import configure

    config = configure(PPOConfig(), "carfollow/Random-v0", {"timing": {"control_hz": 20}})

Why not ``register_env("cf", lambda c: gym.make("carfollow/Random-v0"))``: RLlib's env runners
are other processes (on a cluster, other machines) that never import carfollow, so the
``carfollow`` namespace is unknown there (``NamespaceNotFound``). The creators here are classes
of this module: unpickling one in a runner imports the package, which registers the ids.

``env_config`` holds what ``carfollow.make(env_id, **kwargs)`` takes (the configuration
sections, ``observation``, ``scenario``), merged into the registered ones and validated the same
way; :func:`configure` also validates it on the driver, so a bad value raises
:class:`carfollow.ConfigError` there rather than as a dead remote actor. ``threads`` (default 1:
the batch steps on the runner's own thread, one CPU per runner as RLlib reserves) sets the
native batch's threads; ``info_keys`` (default ``["termination_reason"]``, None: all) the keys
of the env's info that the runners keep, since RLlib stores and ships every step's info.

What RLlib's current API stack allows: a single-agent env runner builds its envs with
``gym.make_vec``; in ``gym_env_vectorize_mode="vector_entry_point"`` it calls the creator with
``num_envs`` in the config and takes the vector env it returns, which here is the native batch
(one Rust call per step for all of the runner's envs, next-step autoreset as RLlib expects).
:func:`configure` sets that mode (``native=False``: RLlib's ``"sync"`` mode, a Python loop over
single envs). Multi-agent runners have no vector mode: they step one ``MultiAgentEnv`` each
(``num_envs_per_env_runner`` copies in a Python loop), so the platoon's agents
(:func:`configure_platoon`, RLlib's PettingZoo wrapper over :class:`carfollow.PlatoonParallelEnv`,
one policy shared by every follower) are stepped one platoon at a time.

Saved policies: :func:`save` writes an algorithm's module as ``DIR/model.rllib`` with the
``model.json`` sidecar; :func:`load` gives a policy with SB3's ``predict`` that the evaluation,
the benchmark and ``carfollow simulate`` use beside SB3 models (a ``PATH.rllib`` spec).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.algorithms.sac import SACConfig
from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

from carfollow._core import INFO_FIELDS, PARAM_FIELDS
from carfollow.env import make, make_vec
from carfollow.errors import ConfigError
from carfollow.platoon import PLATOON_ARGS, platoon_env
from carfollow.policies import RLLIB_SUFFIX
from carfollow.registration import ENV_IDS, KWARGS

__all__ = [
    "DEFAULTS",
    "SHARED_POLICY",
    "EnvCreator",
    "PlatoonCreator",
    "RLlibPolicy",
    "algorithm_config",
    "configure",
    "configure_platoon",
    "load",
    "register",
    "save",
]

#: The module id of the policy every platoon follower shares.
SHARED_POLICY = "shared"
#: The info keys RLlib's runners keep by default (``env_config["info_keys"]``; None: all). RLlib
#: stores every step's info in its episodes and ships them from the runners to the learner: the
#: env's full info (44 keys, about 1.2 kB a step pickled) halves a remote runner's throughput.
INFO_KEYS: tuple[str, ...] = ("termination_reason",)
#: Keys an env's info may have (``param_*`` at resets, ``failures`` when a platoon fails).
ALLOWED_INFO = (*INFO_FIELDS, "reward_terms", "termination_reason", "failures", *PARAM_FIELDS)


def _kwargs(config: Mapping[str, Any]) -> dict[str, Any]:
    # An EnvContext is a dict with the runner's index as attributes: the items are the config.
    return {str(k): v for k, v in dict(config).items()}


def _info_keys(keys: Any) -> tuple[str, ...] | None:
    if keys is None:
        return None
    if isinstance(keys, str) or not all(isinstance(k, str) for k in keys):
        raise ConfigError(f"info_keys = {keys!r}; allowed: None (all) or a list of info keys")
    unknown = sorted(set(keys) - set(ALLOWED_INFO))
    if unknown:
        raise ConfigError(f"info_keys: unknown {unknown}; allowed: {', '.join(ALLOWED_INFO)}")
    return tuple(keys)


def _keep(info: dict[str, Any], keys: tuple[str, ...] | None) -> dict[str, Any]:
    return info if keys is None else {k: info[k] for k in keys if k in info}


class _KeepInfo:
    """``reset`` and ``step`` of the wrapped env with its infos cut to ``_keys`` (the same for a
    single env and a vector env: both return the info last)."""

    env: Any
    _keys: tuple[str, ...]

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        return obs, _keep(info, self._keys)

    def step(self, action: Any) -> tuple[Any, ...]:
        *out, info = self.env.step(action)
        return (*out, _keep(info, self._keys))


class InfoSubset(_KeepInfo, gym.Wrapper[Any, Any, Any, Any]):
    """A single env whose infos keep only ``keys``."""

    def __init__(self, env: gym.Env[Any, Any], keys: tuple[str, ...]) -> None:
        super().__init__(env)
        self._keys = keys


class VectorInfoSubset(_KeepInfo, gym.vector.VectorWrapper):
    """A vector env whose infos keep only ``keys`` (and their ``_key`` masks)."""

    def __init__(self, env: gym.vector.VectorEnv[Any, Any, Any], keys: tuple[str, ...]) -> None:
        super().__init__(env)
        self._keys = (*keys, *(f"_{k}" for k in keys))


class PlatoonMultiAgentEnv(ParallelPettingZooEnv):  # type: ignore[misc]
    """RLlib's PettingZoo wrapper over the platoon's parallel env, each agent's infos keeping
    only ``keys`` (None: all)."""

    def __init__(self, env: Any, keys: tuple[str, ...] | None) -> None:
        super().__init__(env)
        self._keys = keys

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        obs, infos = super().reset(seed=seed, options=options)
        return obs, {a: _keep(i, self._keys) for a, i in infos.items()}

    def step(self, action_dict: dict[str, Any]) -> Any:
        *out, infos = super().step(action_dict)
        return (*out, {a: _keep(i, self._keys) for a, i in infos.items()})


class EnvCreator:
    """RLlib's env creator for a carfollow id: ``creator(env_config)`` is ``carfollow.make(id,
    **env_config)``, or with ``num_envs`` in the config (RLlib's vector entry point) the native
    vector env of that many envs (``carfollow.env.make_vec``)."""

    def __init__(self, env_id: str) -> None:
        if env_id not in ENV_IDS:
            raise ConfigError(f"env = {env_id!r}; allowed: {', '.join(ENV_IDS)}")
        self.env_id = env_id

    def __call__(self, config: Mapping[str, Any]) -> Any:
        kwargs = _kwargs(config)
        num_envs = kwargs.pop("num_envs", None)
        threads = kwargs.pop("threads", 1)
        keys = _info_keys(kwargs.pop("info_keys", INFO_KEYS))
        if num_envs is None:
            env = make(self.env_id, **kwargs)
            return env if keys is None else InfoSubset(env, keys)
        venv = make_vec(self.env_id, num_envs, threads=threads, **kwargs)
        return venv if keys is None else VectorInfoSubset(venv, keys)


class PlatoonCreator:
    """RLlib's multi-agent env creator: :class:`PlatoonMultiAgentEnv` over
    ``carfollow.platoon_env(**env_config)`` (``followers`` and the pair env's sections)."""

    def __call__(self, config: Mapping[str, Any]) -> Any:
        kwargs = _kwargs(config)
        kwargs.pop("threads", None)
        keys = _info_keys(kwargs.pop("info_keys", INFO_KEYS))
        return PlatoonMultiAgentEnv(platoon_env(**kwargs), keys)


def register(env_id: str, name: str | None = None) -> str:
    """Registers ``env_id`` with Ray Tune's registry under ``name`` (default: the id itself);
    returns the name to give ``config.environment(...)``."""
    from ray.tune.registry import register_env

    creator = EnvCreator(env_id)
    register_env(name or env_id, creator)
    return name or env_id


#: The env runners' ``sample_timeout_s``: none, they wait for their samples. RLlib's default
#: (60 s) drops an iteration's samples when a runner takes longer, as it can on a loaded machine,
#: and that iteration's result then has no ``env_runners`` metrics (a ``KeyError`` for whoever
#: reads them); a carfollow env never stalls, so waiting loses nothing.
SAMPLE_TIMEOUT_S = None


def configure(config: Any, env_id: str, env_config: Mapping[str, Any] | None = None, native: bool = True) -> Any:
    """``config`` (an RLlib ``AlgorithmConfig``) on ``env_id`` with ``env_config``, validated
    here first; its env runners step the native batch (``native=False``: RLlib's Python loop
    over single envs) and wait for their samples (:data:`SAMPLE_TIMEOUT_S`)."""
    env_config = dict(env_config or {})
    EnvCreator(env_id)(env_config).close()
    return config.environment(register(env_id), env_config=env_config).env_runners(
        gym_env_vectorize_mode="vector_entry_point" if native else "sync", sample_timeout_s=SAMPLE_TIMEOUT_S
    )


def configure_platoon(config: Any, env_config: Mapping[str, Any] | None = None, name: str = "carfollow/platoon") -> Any:
    """``config`` on a platoon as a multi-agent env (``env_config``: ``followers``, default 4,
    and the pair env's sections), every follower an agent driven by one shared policy
    (:data:`SHARED_POLICY`)."""
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.tune.registry import register_env

    env_config = dict(env_config or {})
    PlatoonCreator()(env_config).close()
    register_env(name, PlatoonCreator())
    return (
        config.environment(name, env_config=env_config)
        .env_runners(sample_timeout_s=SAMPLE_TIMEOUT_S)
        .multi_agent(policies={SHARED_POLICY}, policy_mapping_fn=_shared)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={SHARED_POLICY: RLModuleSpec()}))
    )


def _shared(agent_id: Any, episode: Any, **kwargs: Any) -> str:
    return SHARED_POLICY


# -- saved policies --------------------------------------------------------------------------


class RLlibPolicy:
    """An RLlib module as a policy with SB3's ``predict``: the deterministic action of its
    inference distribution (the Gaussian's mean for PPO, the squashed mean for SAC), clipped to
    the action space, as RLlib's own evaluation acts."""

    def __init__(self, module: Any) -> None:
        import torch

        self._torch = torch
        self.module = module
        self._dist = module.get_inference_action_dist_cls()

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        batch = obs[None] if single else obs
        with self._torch.no_grad():
            out = self.module.forward_inference({"obs": self._torch.from_numpy(np.ascontiguousarray(batch))})
            dist = self._dist.from_logits(out["action_dist_inputs"])
            action = (dist.to_deterministic() if deterministic else dist).sample().numpy()
        action = np.clip(action, -1.0, 1.0).astype(np.float32)
        return (action[0] if single else action), state


def module_of(algo: Any) -> Any:
    """The algorithm's (single-agent) module, or the platoon's shared one."""
    module = algo.get_module()
    return module if module is not None else algo.get_module(SHARED_POLICY)


def save(algo: Any, out: Path, meta: Mapping[str, Any]) -> Path:
    """Writes the algorithm's module to ``out/model.rllib`` and ``meta`` (algorithm, env id,
    env kwargs, ...) to the ``out/model.json`` sidecar; returns the module's path."""
    path = Path(out) / f"model{RLLIB_SUFFIX}"
    module_of(algo).save_to_path(str(path.resolve()))
    path.with_suffix(".json").write_text(json.dumps(dict(meta), indent=2, default=str))
    return path


def load(path: str | Path) -> RLlibPolicy:
    """A policy saved by :func:`save` (``baselines/train_rllib.py``'s ``model.rllib``)."""
    from ray.rllib.core.rl_module.rl_module import RLModule

    p = Path(path)
    if not p.is_dir():
        raise ConfigError(f"no RLlib policy at {path} (a directory written by carfollow.rllib.save)")
    return RLlibPolicy(RLModule.from_checkpoint(str(p.resolve())))


#: Per algorithm: envs per runner and ``config.training`` arguments, matched to train.py's SB3
#: defaults where the two libraries have the same knob.
DEFAULTS: dict[str, dict[str, Any]] = {
    "ppo": {
        "envs_per_runner": 16,
        "training": {
            "lr": 3e-4,
            "train_batch_size_per_learner": 4096,
            "minibatch_size": 512,
            "num_epochs": 10,
            "gamma": 0.99,
            "lambda_": 0.95,
            "clip_param": 0.2,
            "entropy_coeff": 0.0,
            "vf_loss_coeff": 0.5,
            "grad_clip": 0.5,
        },
    },
    "sac": {
        "envs_per_runner": 4,
        "training": {
            "actor_lr": 3e-4,
            "critic_lr": 3e-4,
            "alpha_lr": 3e-4,
            "gamma": 0.99,
            "tau": 0.005,
            "train_batch_size_per_learner": 256,
            "num_steps_sampled_before_learning_starts": 10_000,
            "replay_buffer_config": {"type": "PrioritizedEpisodeReplayBuffer", "capacity": 1_000_000},
        },
    },
}
CONFIGS = {"ppo": PPOConfig, "sac": SACConfig}


def algorithm_config(
    algo: str,
    env_id: str,
    env_kwargs: dict[str, Any],
    num_env_runners: int,
    envs_per_runner: int | None,
    seed: int,
    overrides: dict[str, Any],
    multi_agent: bool = False,
    native: bool = True,
) -> Any:
    """The RLlib config of a run (what ``--set`` does not override is ``DEFAULTS``)."""
    d = DEFAULTS[algo]
    config = CONFIGS[algo]()
    if multi_agent:
        if env_id != "carfollow/Platoon-v0":
            raise ConfigError(f"multi_agent trains a platoon's followers: --env carfollow/Platoon-v0, not {env_id}")
        # Every follower an agent: the platoon's length from the id, not its agent index.
        followers = {k: v for k, v in KWARGS[env_id].items() if k in PLATOON_ARGS and k != "agent_index"}
        config = configure_platoon(config, {**followers, **env_kwargs})
    else:
        config = configure(config, env_id, env_kwargs, native=native)
    return (
        config.env_runners(
            num_env_runners=num_env_runners, num_envs_per_env_runner=envs_per_runner or d["envs_per_runner"]
        )
        .training(**{**d["training"], **overrides})
        .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=[256, 256], fcnet_activation="tanh"))
        .debugging(seed=seed)
    )
