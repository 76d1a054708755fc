//! An episode of the task: its restorable state ([`EpisodeState`], beside the cars' in
//! [`crate::sim::SimState`]) and how one is drawn from a seed (the randomised parameters of every
//! follower and the road, the scenario, the string's line-up).

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::control::smc::ControllerState;
use crate::control::trail::Trail;
use crate::error::Result;
use crate::leader::recorded::{self, TrajectorySet};
use crate::leader::{Scenario, ScenarioName};
use crate::model::vehicle::VehicleParams;
use crate::rng::{mix, stream};
use crate::sim::platoon::FollowerParams;
use crate::task::config::Config;
use crate::task::randomize::EpisodeParams;
use crate::task::reward::RewardTerms;
use crate::task::termination::TerminationReason;

/// One follower's own episode state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FollowerEpisode {
    /// The last (clipped) action.
    pub last_action: [f64; 2],
    /// Acceleration after the previous step [m/s^2].
    pub prev_accel: f64,
    /// Jerk of the last step [m/s^3].
    pub jerk: f64,
    /// Steering rate of the last step [rad/s].
    pub steering_rate: f64,
    /// The last step's reward terms.
    pub terms: RewardTerms,
    /// Why this follower ended the episode, if it did.
    pub reason: Option<TerminationReason>,
    /// The state of its controller, if no agent drives it, or of the residual base under the
    /// agent's action.
    pub pilot: Option<ControllerState>,
    /// The agent's own last action (before a residual adds it to the base's; in `"rate"` mode the
    /// command it integrated to). The last action without either.
    #[serde(default)]
    pub own_action: [f64; 2],
    /// The residual base's action in the last step (zeros without one).
    #[serde(default)]
    pub base_action: [f64; 2],
    /// The safety filter in the last step: `[active, correction]` (zeros without one).
    #[serde(default)]
    pub filter: [f64; 2],
}

/// The task's own per-episode state (the cars' lives in [`crate::sim::SimState`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeState {
    /// The episode's seed.
    pub seed: u64,
    /// Whether the episode has ended.
    pub done: bool,
    /// Each follower's.
    pub followers: Vec<FollowerEpisode>,
    /// The path of the car in front of each follower an autopilot steers along it (empty
    /// without such autopilots).
    #[serde(default)]
    pub trails: Vec<Option<Trail>>,
}

/// Follower `i`'s (0-based) nominal car in `cfg`: the vehicle section with the platoon's override
/// for it.
pub fn nominal_vehicle(cfg: &Config, i: usize) -> VehicleParams {
    cfg.platoon.vehicles.get(i).map_or(cfg.vehicle, |o| o.over(&cfg.vehicle))
}

/// Follower `i`'s nominal parameters in `cfg`: its car, the sensors and the actuators.
pub fn nominal_follower(cfg: &Config, i: usize) -> FollowerParams {
    FollowerParams { vehicle: nominal_vehicle(cfg, i), sensors: cfg.sensors, actuators: cfg.actuators }
}

/// Sensor-noise seed for an episode seed (a different stream from the scenario's).
pub fn noise_seed(seed: u64) -> u64 {
    stream(seed, 0x9E37_79B9_7F4A_7C15)
}

/// What an episode of a configuration draws from its seed.
#[derive(Debug, Clone, PartialEq)]
pub struct Draw {
    /// The configuration the episode runs: the first follower's car, sensors and actuators and the
    /// road as `randomize` drew them (the leader, a car like the first follower, shares its
    /// geometry).
    pub episode: Config,
    /// Every follower's parameters, drawn from a stream of its own (one road for all).
    pub followers: Vec<FollowerParams>,
    /// Every follower's physical parameters, as `info` reports them.
    pub params: Vec<EpisodeParams>,
}

impl Draw {
    /// The draws of `cfg.randomize` for the episode of `seed`.
    pub fn new(cfg: &Config, seed: u64) -> Self {
        let n = cfg.platoon.followers as usize;
        let draw = |i: usize, s: u64| {
            let f = nominal_follower(cfg, i);
            if cfg.randomize.is_empty() {
                (f, cfg.road, EpisodeParams::of(&f, &cfg.road, 1.0))
            } else {
                cfg.randomize.apply(&f, &cfg.road, s)
            }
        };
        let (first, road, first_params) = draw(0, seed);
        let episode = Config { vehicle: first.vehicle, sensors: first.sensors, actuators: first.actuators, road, ..cfg.clone() };
        let (mut followers, mut params) = (vec![first], vec![first_params]);
        for i in 1..n {
            let (f, _, mut p) = draw(i, mix(seed ^ (i as u64).wrapping_mul(0x9FB2_1C65_1E98_DF25)));
            // One road for the whole platoon: the first follower's draw.
            p.surface = first_params.surface;
            p.friction = first_params.friction;
            followers.push(f);
            params.push(p);
        }
        Self { episode, followers, params }
    }

    /// The scenario of the episode of `seed` on this draw's road and car (a random leader stays
    /// within the grip it draws); recorded leaders come from `trajectories`.
    pub fn scenario(&self, cfg: &Config, trajectories: Option<&Arc<TrajectorySet>>, seed: u64) -> Result<Scenario> {
        let e = &self.episode;
        let gap = |v: f64| cfg.spacing.desired_gap(v);
        match (trajectories, cfg.scenario) {
            (Some(set), ScenarioName::Trajectory) => {
                set.check(&cfg.trajectory)?;
                recorded::scenario(set, seed, &cfg.trajectory, &e.vehicle, &e.road, gap)
            }
            (_, ScenarioName::Excitation) => Scenario::excitation(&e.vehicle, &e.road, &cfg.excitation, &cfg.random, gap, seed),
            (_, name) if name.is_protocol() => cfg.protocol.scenario(name, &e.vehicle, &e.road, gap),
            _ => Scenario::build(cfg.scenario, &e.vehicle, &e.road, &cfg.random, seed),
        }
    }
}
