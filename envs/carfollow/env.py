"""The single car-following environment: a thin Gymnasium shell over the Rust core."""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import load_env_creator

from carfollow import _core
from carfollow.errors import ConfigError, ShapeError

if TYPE_CHECKING:
    from carfollow.render import Renderer

__all__ = [
    "CarFollowEnv",
    "as_action",
    "config_dict",
    "episode_seed",
    "episode_steps",
    "make",
    "make_kwargs",
    "make_vec",
    "merge_sections",
    "trajectory_set",
]

#: Sections of the configuration, each a dict of overrides (see ``carfollow.default_config()``).
SECTIONS = tuple(k for k in _core.default_config() if k not in ("scenario", "observation"))


def config_dict(scenario: str, observation: str, sections: dict[str, Any]) -> dict[str, Any]:
    """The configuration dict the core reads: the scenario, the observation mode and the
    sections that were given (``None`` means "defaults"), without ``trajectory.file`` (which
    :func:`trajectory_set` reads)."""
    cfg: dict[str, Any] = {"scenario": scenario, "observation": observation}
    for name, value in sections.items():
        if value is None:
            continue
        if not isinstance(value, dict):
            raise ConfigError(f"{name} must be a dict of overrides, got {type(value).__name__}")
        cfg[name] = {k: v for k, v in value.items() if k != "file"} if name == "trajectory" else value
    return cfg


def trajectory_set(scenario: str | Sequence[str], sections: dict[str, Any]) -> _core.TrajectorySet | None:
    """The trajectories that ``trajectory.file`` names, for the trajectory scenario (None for
    the others)."""
    section = sections.get("trajectory") or {}
    file = section.get("file") if isinstance(section, dict) else None
    uses = scenario == "trajectory" if isinstance(scenario, str) else "trajectory" in scenario
    if not uses:
        if file is not None:
            raise ConfigError("trajectory.file is read only by the trajectory scenario (scenario='trajectory')")
        return None
    if file is None:
        from carfollow.trajectories import DATASETS

        raise ConfigError(
            "the trajectory scenario needs trajectory={'file': PATH}: a CSV or .npz file of the documented "
            f"format, a list of them, or a shipped dataset ({', '.join(DATASETS)})"
        )
    from carfollow import trajectories

    return trajectories.load(file, section.get("smoothing", 0.0), sections.get("vehicle"))


def merge_sections(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``over`` merged into a copy of ``base``, nested dicts key by key (configuration sections
    and their sub-dicts), anything else replaced."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        out[k] = merge_sections(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else copy.deepcopy(v)
    return out


def episode_seed(rng: np.random.Generator) -> int:
    """The seed of the next episode, drawn from an env's ``np_random``."""
    return int(rng.integers(0, 2**63 - 1, dtype=np.int64))


def as_action(action: Any, shape: tuple[int, ...] = (2,)) -> np.ndarray:
    """``action`` (``[torque, steering]``, or rows of them) as a real array of ``shape``, with
    clear errors otherwise."""
    a = action if isinstance(action, np.ndarray) else np.asarray(action)
    if a.dtype.kind not in "fiu":
        raise TypeError(f"actions must be real numbers, got dtype {a.dtype}")
    if a.shape != shape:
        raise ShapeError(f"action has shape {a.shape}, expected {shape}: [torque, steering] in [-1, 1]")
    return a


class CarFollowEnv(gym.Env[np.ndarray, np.ndarray]):
    """
    ## Description

    A follower car must follow a leader car: keep the gap of a constant-time-headway policy
    (``d0 + h * speed``, 2 m + 2 s by default) and track the leader's lane changes and turns, as
    in Chaibet, Boukhnifer & Larouci (IEEE CCA 2009). The follower is a 3-DOF vehicle
    (longitudinal, lateral, yaw) with linear tires simulated in Rust at the physics rate
    (1 kHz); the leader is a kinematic car on a scripted path. The follower sees only what its
    sensors measure; sliding-mode observers estimate the rates it does not measure.

    Scenarios: ``"lane_change"`` and ``"stop_and_go"`` (the paper's two maneuvers) and
    ``"random"`` (a new seeded leader behaviour every reset: cruising, speed changes, hard
    braking to standstill and pull-away, lane changes both ways, curves); the test protocols
    ``"ccrs"``, ``"ccrm"``, ``"ccrb"`` (Euro NCAP car-to-car rear), ``"cut_in"`` and ``"cut_out"``
    (ACC tests with a second car ahead), parameterised by ``protocol={...}``. With several cars
    ahead the sensors track the nearest one in the follower's lane (``target={"corridor",
    "hysteresis"}``); a switch restarts them and the observers on the new car, and
    ``info["target"]``, ``info["target_switched"]`` report it.

    ## Action Space

    ``Box(-1, 1, (2,), float32)``, held for one control period (10 ms by default):

    | Num | Action   | Min                              | Max                          |
    |-----|----------|----------------------------------|------------------------------|
    | 0   | torque   | -1: full braking (-4500 N m)     | 1: full drive (2000 N m)     |
    | 1   | steering | -1: full right (-0.35 rad)       | 1: full left (0.35 rad)      |

    ``action={"mode": "rate", "torque_rate": 2.0, "steering_rate": 0.5}`` makes the action the
    commands' rate of change instead: per control step of ``dt`` seconds the normalized command
    moves by ``action * rate * dt`` (clipped to [-1, 1]), so it is continuous and its rate bounded
    (2/s: coasting to full drive in 0.5 s). ``residual={"base": "smc" | "pd" | "idm", "scale":
    0.5}`` adds the agent's action, times ``scale``, to a base controller's, which runs in Rust
    inside the step on the follower's sensors and observers (the paper's reference, headway PD
    or IDM with pure pursuit; ``controller`` sets their limits and model): the command is
    ``clip(base + scale * action)`` (``"steering_scale"`` gives the steering its own authority;
    at 0 the base steers alone), a zero action drives exactly as the base, and
    ``info["base_torque"]``, ``info["base_steering"]`` hold the base's action. Both work in the
    vector envs and, for the agents' followers, in platoons; with both, the rate mode integrates
    the agent's part.

    Torque maps piecewise linearly (0 coasts; negative values scale ``vehicle.torque_min``,
    positive ones ``vehicle.torque_max``); steering scales ``vehicle.steering_max``. Values
    outside [-1, 1] are clipped; a non-finite action raises ``carfollow.ActionError`` (a
    ``ValueError``) and leaves the state unchanged.

    ## Observation Space

    ``Box(-10, 10, (n,), float32)``: each entry is a physical value divided by its scale,
    clipped to [-10, 10], never NaN. With ``observation="estimated"`` (default, n = 17: what
    the paper's controller sees) and ``"measured"`` (n = 10, sensors only):

    | Num | Name                      | Unit  | Scale | Meaning                                              |
    |-----|---------------------------|-------|-------|------------------------------------------------------|
    | 0   | gap                       | m     | 50    | front axle of the follower to rear axle of the leader |
    | 1   | spacing_error             | m     | 20    | gap minus desired gap                                |
    | 2   | lateral_offset            | m     | 3.5   | follower left of the leader, in the leader's frame   |
    | 3   | relative_heading          | rad   | 0.2   | leader heading minus follower heading                |
    | 4   | speed_leader              | m/s   | 30    | leader speed                                         |
    | 5   | speed_follower            | m/s   | 30    | follower speed                                       |
    | 6   | lateral_speed             | m/s   | 2     | follower lateral speed                               |
    | 7   | yaw_rate                  | rad/s | 0.5   | follower yaw rate (gyro)                             |
    | 8   | last_torque               | 1     | 1     | previous action[0]                                   |
    | 9   | last_steering             | 1     | 1     | previous action[1]                                   |
    | 10  | gap_rate_est              | m/s   | 10    | observer estimate of the gap's rate                  |
    | 11  | lateral_offset_rate_est   | m/s   | 2     | observer estimate of the lateral offset's rate       |
    | 12  | relative_heading_rate_est | rad/s | 0.2   | observer estimate of the relative heading's rate     |
    | 13  | yaw_rate_leader_est       | rad/s | 0.5   | leader yaw rate from the observer and the gyro       |
    | 14  | dxr_observer_converged    | 1     | 1     | 1 while the gap observer is converged               |
    | 15  | dyr_observer_converged    | 1     | 1     | 1 while the lateral observer is converged           |
    | 16  | psi_r_observer_converged  | 1     | 1     | 1 while the heading observer is converged           |

    ``observation="full"`` (n = 16) replaces entries 0-7 by their true, noise-free values and
    10-15 by the true ``gap_rate``, ``lateral_offset_rate``, ``relative_heading_rate``,
    ``yaw_rate_leader``, ``accel_leader`` (m/s^2, scale 5) and ``yaw_accel_leader``
    (rad/s^2, scale 0.5): privileged information, for ablations. ``env.unwrapped.features``
    lists the table of the configured observation.

    Extras, appended in this order when configured (normalized like the action, scale 1):
    ``actuators={"observed": True}`` adds ``applied_torque``, ``applied_steering`` (what the
    actuators apply now, after the dead time and the lags) and ``dead_time_torque``,
    ``dead_time_steering`` (the mean of the commands still in the dead time: the last command
    without one), so a policy can see, and compensate, the lag it acts through. A ``residual``
    adds ``base_torque``, ``base_steering`` (the base controller's action for this step) and
    ``residual_torque``, ``residual_steering`` (the agent's own previous action).
    ``observer={"observed": True}`` adds ``lateral_offset_est`` (m, scale 3.5) and
    ``relative_heading_est`` (rad, scale 0.2): the lateral observers' own estimates of ``dyr``
    and ``psi_r``, the camera's and stereo heading's readings filtered, which move far less from
    step to step than the readings in entries 2-3 do under sensor noise.

    ## Rewards

    Per control step of length ``dt``: ``dt * (alive - sum_i w_i * min((x_i / s_i)^2, 1))``
    over spacing error (5 m), lateral offset (1 m), relative heading (0.1 rad), acceleration
    (2 m/s^2), jerk (5 m/s^3) and steering rate (0.1 rad/s), weights 0.4, 0.25, 0.1, 0.1, 0.05,
    0.1 (scales in brackets). The defaults sum to 1, so every step earns between 0 and ``dt``
    and an episode returns at most its duration in seconds. A collision costs 20, any other
    failure 10. Each term is in ``info["reward_terms"]``; all are set through ``reward``.

    ## Starting State

    Fixed by the scenario: lane change, both cars in the right lane 20 m apart at 16.66 m/s;
    stop and go, follower in the left lane at 60 km/h 27.5 m behind a leader at 36 km/h; random,
    drawn within ``random`` (initial gap 15-50 m, leader speed 8-28 m/s, follower speed within
    ±4 m/s of it, lane, lateral and heading jitter). The observers start at the paper's initial
    errors (10 m on the gap), so their estimates converge during the first seconds.

    ## Episode End

    Termination: collision (gap <= ``termination.collision_gap``, 0 m), the follower off the
    road (beyond the outer lane edges plus a 1.5 m shoulder), spin-out (``|relative heading|``
    > pi/2), the leader lost (gap > 250 m) or a non-finite state; the reason is in
    ``info["termination_reason"]``. Truncation: the scenario's end (20 s, 80 s, 60 s), also set
    as ``max_episode_steps`` by the registration.

    ## Arguments

    ```python
    import gymnasium as gym
    import carfollow

    env = gym.make(
        "carfollow/Random-v0",
        render_mode="rgb_array",
        observation="estimated",                       # or "measured", "full"
        timing={"control_hz": 50},                     # physics_hz must be a multiple
        sensors={"lidar": {"noise_std": 0.1, "rate_hz": 20}},
        vehicle={"mass": 1800},
        reward={"jerk": 0.1},
        random={"duration": 120, "hard_brake": [4, 7]},
    )
    ```

    Conditions beyond the paper's nominal case, each a value in a section (defaults: the paper):

    * ``vehicle={"tire_model": "fiala" | "pacejka", "cg_height": 0.55}`` and
      ``road={"surface": "dry" | "wet" | "snow" | "ice", "friction": mu}``: tires with a
      friction limit and the friction ellipse (the paper's ``"linear"`` tires never saturate).
    * ``actuators={"torque_lag": 0.3, "steering_lag": 0.1, "steering_rate_max": 0.5,
      "dead_time": 0.05}``: lags, a steering rate limit and a dead time (s, rad/s).
    * ``sensors={"lidar": {"delay": 0.08, "dropout": 0.05}}``: per channel, beside
      ``noise_std`` and ``rate_hz``, a transport delay (s) and the probability of losing a
      sample (the last one is held).
    * ``controller={"model": {"mass": 1300, "cornering_front": 52000}}``: what the reference
      controller (and IDM, headway PD) believe about the car, when it differs from the plant.
    * ``randomize={"mass": [1300, 2200], "surfaces": ["dry", "wet"], "sensor_delay": [0, 0.1],
      "torque_lag": [0, 0.4], ...}``: ranges drawn once per episode from the episode seed (so
      from ``np_random``); the reset ``info`` holds the episode's values as ``param_*``
      (``carfollow.PARAM_FIELDS``). Controllers are not told the draws.

    * ``safety={}`` (or its fields ``min_gap``, ``brake_max``, ``leader_brake_max``,
      ``friction``, ``lag``, ``gamma``): a control-barrier safety filter inside the step that
      lowers the agent's torque as little as keeps the barrier on the gap non-negative;
      ``info["filter_active"]``, ``info["filter_correction"]`` report it. ``"lane": {}`` (or
      ``margin``, ``gain``, ``camera``) adds a second-order barrier on the road's edges that
      bounds the steering, from a lane camera's readings.
    * ``termination={"exact_road": True}``: ``off_road`` on the exact position across the road
      (the default's first-order one, suite v1's, can call a car off the road while the leader
      changes lanes at a long gap).

    Every section is a dict of overrides of ``carfollow.default_config()``; unknown keys and
    out-of-range values raise ``carfollow.ConfigError`` (a ``ValueError``) naming the field and
    its allowed range. ``env.unwrapped.config`` is the effective configuration. The registered
    ``max_episode_steps`` is the default episode's length; when a change lengthens the episode
    (a longer ``random.duration``, a higher ``control_hz``), make the env with
    ``carfollow.make(id, ...)``, which sets the matching limit, or pass ``max_episode_steps``.

    ## Version History

    * v0: Initial release. Later options (friction tires, actuators, sensor delay and dropout,
      model mismatch, randomisation) default to the paper's configuration, bit for bit.
    """

    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array"], "render_fps": 100}

    def __init__(
        self,
        scenario: str = "lane_change",
        render_mode: str | None = None,
        observation: str = "estimated",
        random: dict[str, Any] | None = None,
        timing: dict[str, Any] | None = None,
        vehicle: dict[str, Any] | None = None,
        road: dict[str, Any] | None = None,
        sensors: dict[str, Any] | None = None,
        actuators: dict[str, Any] | None = None,
        observer: dict[str, Any] | None = None,
        spacing: dict[str, Any] | None = None,
        controller: dict[str, Any] | None = None,
        reward: dict[str, Any] | None = None,
        termination: dict[str, Any] | None = None,
        randomize: dict[str, Any] | None = None,
        trajectory: dict[str, Any] | None = None,
        excitation: dict[str, Any] | None = None,
        protocol: dict[str, Any] | None = None,
        target: dict[str, Any] | None = None,
        platoon: dict[str, Any] | None = None,
        v2v: dict[str, Any] | None = None,
        action: dict[str, Any] | None = None,
        residual: dict[str, Any] | None = None,
        safety: dict[str, Any] | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render_mode = {render_mode!r}; allowed: None, 'human', 'rgb_array'")
        sections = dict(
            random=random,
            timing=timing,
            vehicle=vehicle,
            road=road,
            sensors=sensors,
            actuators=actuators,
            observer=observer,
            spacing=spacing,
            controller=controller,
            reward=reward,
            termination=termination,
            randomize=randomize,
            trajectory=trajectory,
            excitation=excitation,
            protocol=protocol,
            target=target,
            platoon=platoon,
            v2v=v2v,
            action=action,
            residual=residual,
            safety=safety,
        )
        self._init_kwargs: dict[str, Any] = dict(scenario=scenario, observation=observation, **sections)
        self._core = _core.CoreEnv(config_dict(scenario, observation, sections), 0, trajectory_set(scenario, sections))
        #: The effective configuration.
        self.config: dict[str, Any] = self._core.config
        #: The observation table of the configured mode: (name, unit, scale, description).
        self.features = _core.features(self.config)
        self.observation_space = spaces.Box(-_core.OBS_BOUND, _core.OBS_BOUND, (len(self.features),), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.metadata = {**self.metadata, "render_fps": self.config["timing"]["control_hz"]}
        self.render_mode = render_mode
        self._renderer: Renderer | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Starts an episode. ``options={"episode_seed": k}`` replays the episode drawn from
        ``k`` (the random scenario and the sensor noise) instead of drawing one from
        ``np_random``."""
        super().reset(seed=seed)
        options = dict(options or {})
        chosen = options.pop("episode_seed", None)
        if options:
            raise ConfigError(f"unknown reset options {sorted(options)}; allowed: ['episode_seed']")
        obs, info = self._core.reset(episode_seed(self.np_random) if chosen is None else int(chosen))
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        a = as_action(action)
        obs, reward, terminated, truncated, info = self._core.step(float(a[0]), float(a[1]))
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    # (gymnasium before 1.3 types the frame as an unbound TypeVar, which no concrete type overrides)
    def render(self) -> np.ndarray | None:  # type: ignore[override, unused-ignore]
        if self.render_mode is None:
            gym.logger.warn("render() without a render_mode: pass render_mode='rgb_array' or 'human' to make()")
            return None
        from carfollow.render import ROAD_AHEAD, ROAD_BEHIND, Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.config, human=self.render_mode == "human")
        road = self._core.road_outline(ROAD_BEHIND, ROAD_AHEAD)
        if self._core.rows == 1:
            frame = self._renderer.draw(self._core.info(), road, cars_ahead=self._core.cars_ahead())
        else:
            infos = [dict(zip(_core.INFO_FIELDS, row, strict=True)) for row in self._core.rows_now()[1]]
            frame = self._renderer.draw(infos, road, self._core.primary)
        return frame if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- state -----------------------------------------------------------------------------

    def get_state(self) -> dict[str, Any]:
        """The complete state (simulation, observers, sensor noise stream and ``np_random``),
        as plain Python data: ``set_state`` continues from it bit for bit."""
        return {"core": self._core.get_state(), "np_random": self.np_random.bit_generator.state}

    def set_state(self, state: dict[str, Any]) -> None:
        """Restores a state from ``get_state`` of an env made with the same arguments."""
        self._core.set_state(state["core"])
        self.np_random.bit_generator.state = state["np_random"]

    def __getstate__(self) -> dict[str, Any]:
        return {"init": self._init_kwargs, "render_mode": self.render_mode, "state": self.get_state()}

    def __setstate__(self, d: dict[str, Any]) -> None:
        self.__init__(render_mode=d["render_mode"], **d["init"])  # type: ignore[misc]
        self.set_state(d["state"])


def episode_steps(duration: float, config: dict[str, Any]) -> int:
    """Control steps in an episode of ``duration`` seconds."""
    return int(round(duration * config["timing"]["control_hz"]))


def make_kwargs(env_id: str, kwargs: dict[str, Any]) -> dict[str, Any]:
    """The keyword arguments :func:`make` and :func:`make_vec` hand to Gymnasium: the
    configuration sections merged key by key into the registered ones, and
    ``max_episode_steps`` set to the configured episode's length unless given. Raises
    :class:`ConfigError` on any bad value, as ``gym.make`` would."""
    spec = gym.spec(env_id)
    kwargs = dict(kwargs)
    for name, value in spec.kwargs.items():
        if isinstance(value, dict) and isinstance(kwargs.get(name), dict):
            kwargs[name] = merge_sections(value, kwargs[name])
    if "max_episode_steps" not in kwargs:
        entry = spec.entry_point
        creator: Any = load_env_creator(entry) if isinstance(entry, str) else entry
        probe: CarFollowEnv = creator(
            **{**spec.kwargs, **{k: v for k, v in kwargs.items() if k not in ("render_mode", "threads")}}
        )
        whole = probe.config["scenario"] == "trajectory" and probe.config["trajectory"]["window"] is None
        kwargs["max_episode_steps"] = None if whole else episode_steps(probe._core.scenario["duration"], probe.config)
    return kwargs


def make(env_id: str, **kwargs: Any) -> gym.Env[np.ndarray, np.ndarray]:
    """``gym.make(env_id, **kwargs)`` with the configuration sections merged key by key into
    the registered ones (``trajectory={"window": 30}`` keeps ``carfollow/Traffic-v0``'s file),
    and ``max_episode_steps`` set to the configured episode's length (the scenario's duration at
    the configured control rate; none for whole recorded trajectories, whose lengths vary)
    unless given."""
    return gym.make(env_id, **make_kwargs(env_id, kwargs))


def make_vec(env_id: str, num_envs: int, **kwargs: Any) -> Any:
    """The native vector env of ``num_envs`` envs as :func:`make` makes each: env ``i`` reset
    with seed ``s + i`` gives the numbers of ``make(env_id, **kwargs)`` reset with ``s + i``.
    Takes ``threads`` besides (0: one per core, 1: stepped on the caller's thread)."""
    return gym.make_vec(
        env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **make_kwargs(env_id, kwargs)
    )
