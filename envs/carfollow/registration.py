"""Registration of the carfollow environments with Gymnasium (idempotent)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from carfollow import _core
from carfollow.errors import ConfigError

__all__ = ["ENV_IDS", "env_sections", "register_envs"]

#: id -> scenario
ENV_IDS = {
    "carfollow/LaneChange-v0": "lane_change",
    "carfollow/StopAndGo-v0": "stop_and_go",
    "carfollow/Random-v0": "random",
    "carfollow/Trajectory-v0": "trajectory",
    "carfollow/Traffic-v0": "trajectory",
    "carfollow/Platoon-v0": "random",
    # The field's test protocols (section `protocol`): Euro NCAP car-to-car rear, ACC cut-in/out.
    "carfollow/CCRs-v0": "ccrs",
    "carfollow/CCRm-v0": "ccrm",
    "carfollow/CCRb-v0": "ccrb",
    "carfollow/CutIn-v0": "cut_in",
    "carfollow/CutOut-v0": "cut_out",
}

#: Registered keyword arguments beside the scenario.
KWARGS: dict[str, dict[str, Any]] = {
    # Recorded leaders from any file: trajectory={"file": PATH} is required.
    "carfollow/Trajectory-v0": {},
    # The traffic shipped with the package (SUMO and highway-env), in windows of 60 s.
    "carfollow/Traffic-v0": {"trajectory": {"file": "traffic", "window": 60.0}},
    # Mixed autonomy: the agent drives the 2nd of 4 followers; the others run the reference controller.
    "carfollow/Platoon-v0": {"followers": 4, "agent_index": 2, "string_weight": 0.5},
}

#: ids whose env classes are not the pair's.
ENTRY_POINTS = {"carfollow/Platoon-v0": ("carfollow.platoon:PlatoonEnv", "carfollow.platoon:PlatoonVectorEnv")}


def register_envs() -> None:
    """Registers every id once; calling it again changes nothing."""
    control_hz = _core.default_config()["timing"]["control_hz"]
    for env_id, scenario in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        kwargs = {"scenario": scenario, **KWARGS.get(env_id, {})}
        if scenario == "trajectory":
            # Windows of a fixed length, or whole recordings, whose lengths vary (the core ends them).
            window = kwargs.get("trajectory", {}).get("window")
            steps = None if window is None else int(round(window * control_hz))
        else:
            # The time limit is the scenario's own duration at the default control rate.
            steps = int(round(_core.CoreEnv({"scenario": scenario}).scenario["duration"] * control_hz))
        entry, vector_entry = ENTRY_POINTS.get(
            env_id, ("carfollow.env:CarFollowEnv", "carfollow.vector:CarFollowVectorEnv")
        )
        gym.register(
            id=env_id,
            entry_point=entry,
            vector_entry_point=vector_entry,
            kwargs=kwargs,
            max_episode_steps=steps,
        )


def env_sections(env_id: str) -> tuple[str, dict[str, Any]]:
    """A registered id as the scenario and configuration sections of its env: what the
    evaluation harness and the benchmark configure their vector envs with (a platoon id's
    arguments go into its ``platoon`` section)."""
    if env_id not in ENV_IDS:
        raise ConfigError(f"env = {env_id!r}; allowed: {', '.join(ENV_IDS)}")
    from carfollow.platoon import platoon_section

    return ENV_IDS[env_id], platoon_section(KWARGS.get(env_id, {}))
