"""carfollow: Gymnasium car-following environments on a Rust core.

Importing the package registers every id of ``carfollow.ENV_IDS`` with Gymnasium: the
paper's ``carfollow/LaneChange-v0`` and ``carfollow/StopAndGo-v0``, ``carfollow/Random-v0``,
recorded leaders (``Trajectory-v0``, ``Traffic-v0``), the mixed-autonomy ``Platoon-v0`` and the
test protocols (``CCRs-v0``, ``CCRm-v0``, ``CCRb-v0``, ``CutIn-v0``, ``CutOut-v0``).
"""

from carfollow import wrappers
from carfollow._core import (
    INFO_FIELDS,
    PARAM_FIELDS,
    REWARD_TERMS,
    SCENARIOS,
    SURFACES,
    TERMINATION_REASONS,
    TIRE_MODELS,
    __version__,
    default_config,
    features,
    validate_config,
)
from carfollow.env import CarFollowEnv, make
from carfollow.errors import ActionError, CarfollowError, ConfigError, ShapeError, StateError
from carfollow.evaluation import agent_kwargs
from carfollow.platoon import PlatoonEnv, PlatoonParallelEnv, platoon_env
from carfollow.policies import (
    HeadwayPDPolicy,
    IDMPolicy,
    MPCPolicy,
    OraclePolicy,
    RandomPolicy,
    SlidingModePolicy,
    make_policy,
    pretrained,
    pretrained_names,
)
from carfollow.registration import ENV_IDS, register_envs
from carfollow.vector import CarFollowVectorEnv

register_envs()


def __getattr__(name: str) -> object:
    # stable-baselines3 (the "rl" extra) is imported only when its vector env is asked for.
    if name == "CarFollowSB3VecEnv":
        from carfollow.sb3 import CarFollowSB3VecEnv

        return CarFollowSB3VecEnv
    raise AttributeError(f"module 'carfollow' has no attribute {name!r}")


__all__ = [
    "agent_kwargs",
    "ENV_IDS",
    "INFO_FIELDS",
    "PARAM_FIELDS",
    "REWARD_TERMS",
    "SCENARIOS",
    "SURFACES",
    "TERMINATION_REASONS",
    "TIRE_MODELS",
    "ActionError",
    "CarFollowEnv",
    "CarFollowSB3VecEnv",
    "CarFollowVectorEnv",
    "CarfollowError",
    "ConfigError",
    "HeadwayPDPolicy",
    "PlatoonEnv",
    "PlatoonParallelEnv",
    "IDMPolicy",
    "MPCPolicy",
    "OraclePolicy",
    "RandomPolicy",
    "ShapeError",
    "SlidingModePolicy",
    "StateError",
    "__version__",
    "default_config",
    "features",
    "make",
    "make_policy",
    "pretrained",
    "pretrained_names",
    "platoon_env",
    "register_envs",
    "validate_config",
    "wrappers",
]
