"""Registration of the carfollow environments with Gymnasium (idempotent)."""

from __future__ import annotations

import gymnasium as gym

from carfollow import _core

__all__ = ["ENV_IDS", "register_envs"]

#: id -> scenario
ENV_IDS = {
    "carfollow/LaneChange-v0": "lane_change",
    "carfollow/StopAndGo-v0": "stop_and_go",
    "carfollow/Random-v0": "random",
}


def register_envs() -> None:
    """Registers every id once; calling it again changes nothing."""
    control_hz = _core.default_config()["timing"]["control_hz"]
    for env_id, scenario in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        # The time limit is the scenario's own duration at the default control rate.
        duration = _core.CoreEnv({"scenario": scenario}).scenario["duration"]
        gym.register(
            id=env_id,
            entry_point="carfollow.env:CarFollowEnv",
            vector_entry_point="carfollow.vector:CarFollowVectorEnv",
            kwargs={"scenario": scenario},
            max_episode_steps=int(round(duration * control_hz)),
        )
