"""Type stubs of the Rust extension module ``carfollow._core`` (checked by ``mypy.stubtest``)."""

from collections.abc import Sequence
from typing import Any, final

import numpy as np
import numpy.typing as npt

__all__ = [
    "CONTROLLER_STATE_LEN",
    "MPC_STATE_LEN",
    "INFO_FIELDS",
    "OBS_BOUND",
    "PARAM_FIELDS",
    "REWARD_TERMS",
    "SCENARIOS",
    "SURFACES",
    "TERMINATION_REASONS",
    "TIRE_MODELS",
    "TRACE_FIELDS",
    "AUTOPILOTS",
    "FRONT_OVERHANG",
    "MAX_FOLLOWERS",
    "REAR_OVERHANG",
    "WIDTH",
    "SIMD",
    "ClassicalController",
    "CoreBatch",
    "CoreEnv",
    "MpcController",
    "Oracle",
    "ReferenceController",
    "SafetyFilter",
    "TrajectorySet",
    "default_config",
    "features",
    "paper_check",
    "validate_config",
    "__version__",
]

INFO_FIELDS: list[str]
PARAM_FIELDS: list[str]
SURFACES: list[str]
TIRE_MODELS: list[str]
REWARD_TERMS: list[str]
TRACE_FIELDS: list[str]
TERMINATION_REASONS: list[str]
SCENARIOS: list[str]
OBS_BOUND: float
CONTROLLER_STATE_LEN: int
MPC_STATE_LEN: int
AUTOPILOTS: list[str]
MAX_FOLLOWERS: int
FRONT_OVERHANG: float
REAR_OVERHANG: float
WIDTH: float
SIMD: str
__version__: str

_BatchResult = tuple[
    npt.NDArray[np.float32],
    npt.NDArray[np.float64],
    npt.NDArray[np.bool_],
    npt.NDArray[np.bool_],
    npt.NDArray[np.float64],
    npt.NDArray[np.float64],
]

@final
class TrajectorySet:
    def __new__(
        cls, tracks: list[dict[str, Any]], smoothing: float = 0.0, vehicle: dict[str, Any] | None = None
    ) -> TrajectorySet: ...
    def __len__(self) -> int: ...
    @property
    def ids(self) -> list[str]: ...
    @property
    def durations(self) -> list[float]: ...
    @property
    def has_follower(self) -> list[bool]: ...
    @property
    def smoothing(self) -> float: ...

#: A record: rows (steps + 1, followers, len(INFO_FIELDS)), rewards (steps, followers), actions
#: (steps, followers, 2), and the first failure's name or None.
_Record = tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64], str | None]

@final
class CoreEnv:
    def __new__(
        cls, config: dict[str, Any] | None = None, seed: int = 0, trajectories: TrajectorySet | None = None
    ) -> CoreEnv: ...
    def replay_recorded(self) -> _Record | None: ...
    def run_autopilots(self) -> _Record: ...
    def road_outline(self, behind: float, ahead: float) -> dict[str, Any]: ...
    def cars_ahead(self) -> list[tuple[float, float, float]]: ...
    @property
    def rows(self) -> int: ...
    @property
    def primary(self) -> int: ...
    def step_rows(
        self, actions: npt.NDArray[np.float64]
    ) -> tuple[
        npt.NDArray[np.float32],
        npt.NDArray[np.float64],
        bool,
        bool,
        npt.NDArray[np.float64],
        npt.NDArray[np.float64],
    ]: ...
    def rows_now(
        self,
    ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float64], npt.NDArray[np.float64]]: ...
    def full_observations(self) -> npt.NDArray[np.float32]: ...
    def reset(self, seed: int) -> tuple[npt.NDArray[np.float32], dict[str, Any]]: ...
    def step(
        self, torque: float, steering: float
    ) -> tuple[npt.NDArray[np.float32], float, bool, bool, dict[str, Any]]: ...
    def observation(self) -> npt.NDArray[np.float32]: ...
    def info(self) -> dict[str, Any]: ...
    def info_row(self) -> npt.NDArray[np.float64]: ...
    @property
    def config(self) -> dict[str, Any]: ...
    @property
    def scenario(self) -> dict[str, Any]: ...
    @property
    def episode_config(self) -> dict[str, Any]: ...
    @property
    def done(self) -> bool: ...
    def get_state(self) -> dict[str, Any]: ...
    def set_state(self, state: dict[str, Any]) -> None: ...

@final
class CoreBatch:
    def __new__(
        cls,
        config: dict[str, Any] | list[dict[str, Any]] | None,
        seeds: list[int],
        threads: int = 0,
        trajectories: TrajectorySet | None = None,
    ) -> CoreBatch: ...
    def episode_params(self, envs: Sequence[int] | None = None) -> npt.NDArray[np.float64]: ...
    @property
    def rows(self) -> int: ...
    @property
    def num_envs(self) -> int: ...
    @property
    def obs_len(self) -> int: ...
    def reset(self, seeds: list[int]) -> _BatchResult: ...
    def step(
        self,
        actions: npt.NDArray[np.float64],
        reset: npt.NDArray[np.bool_],
        seeds: npt.NDArray[np.uint64],
    ) -> _BatchResult: ...
    def restart(self, envs: list[int], seeds: list[int]) -> npt.NDArray[np.float32]: ...
    def get_state(self, i: int) -> dict[str, Any]: ...
    def set_state(self, i: int, state: dict[str, Any]) -> None: ...
    @property
    def config(self) -> dict[str, Any]: ...

@final
class ReferenceController:
    def __new__(cls, config: dict[str, Any] | None = None) -> ReferenceController: ...
    def act(
        self,
        obs: npt.NDArray[np.float32],
        state: npt.NDArray[np.float64],
        episode_start: npt.NDArray[np.bool_],
        trace: npt.NDArray[np.float64] | None = None,
    ) -> npt.NDArray[np.float32]: ...

@final
class MpcController:
    def __new__(cls, config: dict[str, Any] | None = None, params: dict[str, Any] | None = None) -> MpcController: ...
    @property
    def params(self) -> dict[str, Any]: ...
    def act(
        self,
        obs: npt.NDArray[np.float32],
        state: npt.NDArray[np.float64],
        episode_start: npt.NDArray[np.bool_],
        stats: npt.NDArray[np.float64] | None = None,
    ) -> npt.NDArray[np.float32]: ...

@final
class SafetyFilter:
    def __new__(cls, config: dict[str, Any] | None = None, params: dict[str, Any] | None = None) -> SafetyFilter: ...
    @property
    def params(self) -> dict[str, Any]: ...
    def filter(
        self, obs: npt.NDArray[np.float32], actions: npt.NDArray[np.float32]
    ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_], npt.NDArray[np.float64]]: ...

@final
class Oracle:
    def __new__(cls, num_envs: int, params: dict[str, Any] | None = None) -> Oracle: ...
    @property
    def params(self) -> dict[str, Any]: ...
    @property
    def values(self) -> list[float]: ...
    def reset(self) -> None: ...
    def act_batch(self, batch: CoreBatch) -> npt.NDArray[np.float32]: ...
    def act_env(self, env: CoreEnv) -> npt.NDArray[np.float32]: ...

@final
class ClassicalController:
    def __new__(
        cls, kind: str, config: dict[str, Any] | None = None, params: dict[str, Any] | None = None
    ) -> ClassicalController: ...
    def act(self, obs: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]: ...

def features(of: str | dict[str, Any]) -> list[tuple[str, str, float, str]]: ...
def default_config() -> dict[str, Any]: ...
def validate_config(config: dict[str, Any] | None = None) -> dict[str, Any]: ...
def paper_check(scenario: str, rows: npt.NDArray[np.float64]) -> list[dict[str, Any]]: ...
