//! The car-following task on top of a [`Sim`]: normalized actions, observations, reward,
//! termination and the per-step diagnostics. The Python environments are thin shells over it.

use std::borrow::Cow;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::classical::{ClassicalController, HeadwayPdParams, IdmParams, Longitudinal};
use crate::config::Config;
use crate::controller::{ControllerInput, ControllerParams, ControllerState, SlidingModeController};
use crate::error::{Error, Result};
use crate::observation::{COMMON_LEN, OBS_MAX, ObservationMode, scale_into};
use crate::observer::Estimates;
use crate::randomize::{EpisodeParams, mix};
use crate::reward::{RewardInputs, RewardTerms};
use crate::leader::LeaderModel;
use crate::scenario::{RoadOutline, Scenario, ScenarioName};
use crate::pose::Pose;
use crate::relative::{PairMotion, geometry, rates};
use crate::trajectory::{self, RecordedLeader, TrajectorySet};
use crate::sensors::Measurement;
use crate::platoon::{Autopilot, AutopilotSteering, FollowerParams, MAX_FOLLOWERS, StringScope, line_up};
use crate::trail::Trail;
use crate::sim::{Sim, SimState, Truth};
use crate::termination::TerminationReason;
use crate::vehicle::{Command, VehicleParams, VehicleState};

/// Normalized action `[-1, 1]^2` to physical command: `a0 >= 0` drives up to `torque_max`,
/// `a0 < 0` brakes down to `torque_min` (0 coasts); `a1` scales `steering_max`. Clipped first.
pub fn action_to_command(a: [f64; 2], v: &VehicleParams) -> Command {
    let (t, s) = (a[0].clamp(-1.0, 1.0), a[1].clamp(-1.0, 1.0));
    Command { torque: if t >= 0.0 { t * v.torque_max } else { -t * v.torque_min }, steering: s * v.steering_max }
}

/// Inverse of [`action_to_command`] (the command saturated first).
pub fn command_to_action(c: Command, v: &VehicleParams) -> [f64; 2] {
    let c = v.saturate(c);
    [if c.torque >= 0.0 { c.torque / v.torque_max } else { -c.torque / v.torque_min }, c.steering / v.steering_max]
}

/// Names of the per-step diagnostics, in the order of [`Task::info_values`]. SI units,
/// angles in rad; `*_true` are the plant's exact values, `*_est` the observers'.
pub const INFO_FIELDS: [&str; 42] = [
    "t",
    "gap",
    "desired_gap",
    "spacing_error",
    "time_headway",
    "ttc",
    "vx_leader",
    "vx_follower",
    "accel",
    "jerk",
    "lateral_accel",
    "torque",
    "steering",
    "steering_rate",
    "lateral_offset",
    "relative_heading",
    "road_lateral",
    "road_lateral_leader",
    "road_heading",
    "x_leader",
    "y_leader",
    "heading_leader",
    "x_follower",
    "y_follower",
    "heading_follower",
    "dxr",
    "dyr",
    "psi_r",
    "dxr_dot_true",
    "dxr_dot_est",
    "dyr_dot_true",
    "dyr_dot_est",
    "psi_r_dot_true",
    "psi_r_dot_est",
    "yaw_rate_leader_true",
    "yaw_rate_leader_est",
    "dxr_dot_error",
    "dyr_dot_error",
    "psi_r_dot_error",
    "yaw_rate_leader_error",
    "observers_converged",
    "termination_code",
];

/// Number of diagnostics.
pub const INFO_LEN: usize = INFO_FIELDS.len();

/// What one step returns besides the observation (of the primary follower: the pair's, or the
/// agent's in a platoon; every follower's are in [`Task::row_terms`] and [`Task::row_reason`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepOutcome {
    /// The reward (sum of `terms`).
    pub reward: f64,
    /// Ended by a failure (anywhere in a platoon).
    pub terminated: bool,
    /// Ended by the scenario's duration.
    pub truncated: bool,
    /// Why it terminated (the first follower that failed).
    pub reason: Option<TerminationReason>,
    /// The reward's terms.
    pub terms: RewardTerms,
}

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
    /// The state of its controller, if no agent drives it.
    pub pilot: Option<ControllerState>,
}

/// The task's own per-episode state (the cars' lives in [`SimState`]).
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

/// The complete, restorable state of a [`Task`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskState {
    /// The cars.
    pub sim: SimState,
    /// The episode.
    pub episode: EpisodeState,
}

/// The controller of a follower that no agent drives.
#[derive(Debug, Clone, PartialEq)]
enum Pilot {
    Sliding(Box<SlidingModeController>),
    Classical(Box<ClassicalController>),
}

/// One car-following environment: a leader and one follower (the pair) or a platoon.
#[derive(Debug, Clone, PartialEq)]
pub struct Task {
    /// The configuration as given (the sim runs the episode's draw of it).
    cfg: Config,
    /// Where recorded leaders come from (the trajectory scenario).
    trajectories: Option<Arc<TrajectorySet>>,
    /// Each follower's physical parameters this episode.
    params: Vec<EpisodeParams>,
    sim: Sim,
    st: EpisodeState,
    /// `sim.truths()` now (derived, kept to spare recomputing it per step).
    truth: Vec<Truth>,
    /// The controllers of the followers no agent drives.
    pilots: Vec<Option<Pilot>>,
    /// The commands of the current step (scratch).
    cmds: Vec<Command>,
    /// Each follower's action, controller state and steering before the current step (scratch).
    plan: Vec<Plan>,
}

/// What a step does for one follower, decided before anything moves.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Plan {
    action: [f64; 2],
    pilot: Option<ControllerState>,
    steering: f64,
}

/// `cmd` with its steering along `trail`, the path of the car in front, for an autopilot that
/// steers so (`platoon.steering = "trail"`); `me` is the follower's state.
fn steer_on_trail(trail: Option<&mut Trail>, me: &VehicleState, controller: &ControllerParams, cmd: Command, nominal: &VehicleParams) -> Command {
    let Some(trail) = trail else {
        return cmd;
    };
    let believed = controller.model.over(nominal);
    let bound = controller.steering_max.min(believed.steering_max);
    let steering = trail.steer(me.front_axle(believed.lf), me, believed.lf + believed.lr, bound);
    Command { steering, ..cmd }
}

/// Follower `i`'s nominal car (the actions' scale), borrowed unless it has overrides.
fn nominal_vehicle(cfg: &Config, i: usize) -> Cow<'_, VehicleParams> {
    match cfg.platoon.vehicles.get(i) {
        Some(o) => Cow::Owned(o.over(&cfg.vehicle)),
        None => Cow::Borrowed(&cfg.vehicle),
    }
}

/// The reward terms of a control step of length `dt` that ended in `truth` (the step's jerk and
/// steering rate beside it), with the penalty of `reason` if it ended the episode.
fn reward_terms(cfg: &Config, truth: &Truth, reason: Option<TerminationReason>, jerk: f64, steering_rate: f64, dt: f64) -> RewardTerms {
    let penalty = match reason {
        None => 0.0,
        Some(TerminationReason::Collision) => cfg.reward.collision_penalty,
        Some(_) => cfg.reward.failure_penalty,
    };
    if reason == Some(TerminationReason::NonFinite) {
        // Nothing of a non-finite state may leak into the reward.
        return RewardTerms { penalty: -penalty, ..Default::default() };
    }
    let inputs = RewardInputs {
        spacing_error: truth.gap() - cfg.spacing.desired_gap(truth.follower.vx),
        lateral_offset: truth.rel.dyr,
        relative_heading: truth.rel.psi_r,
        accel: truth.accel,
        jerk,
        steering_rate,
    };
    cfg.reward.evaluate(&inputs, dt, penalty)
}

/// Sensor-noise seed for an episode seed (a different stream from the scenario's).
fn noise_seed(seed: u64) -> u64 {
    mix(seed ^ 0x9E37_79B9_7F4A_7C15)
}

/// The configuration an episode of `seed` runs (the draws of `cfg.randomize`: road, and the
/// first follower's car, sensors and actuators), and every follower's parameters and physical
/// parameters (each follower's drawn from its own stream).
fn episode_config(cfg: &Config, seed: u64) -> (Config, Vec<FollowerParams>, Vec<EpisodeParams>) {
    let n = cfg.platoon.followers as usize;
    let overrides = !cfg.platoon.vehicles.is_empty();
    let nominal = |i: usize| {
        let f = FollowerParams::nominal(cfg, i);
        if overrides { Config { vehicle: f.vehicle, ..cfg.clone() } } else { cfg.clone() }
    };
    let draw = |c: &Config, s: u64| if c.randomize.is_empty() { (c.clone(), EpisodeParams::of(c, 1.0)) } else { c.randomize.apply(c, s) };
    let (episode, first) = draw(&nominal(0), seed);
    let mut params = vec![FollowerParams { vehicle: episode.vehicle, sensors: episode.sensors, actuators: episode.actuators }];
    let mut drawn = vec![first];
    for i in 1..n {
        let (mut c, mut p) = draw(&nominal(i), mix(seed ^ (i as u64).wrapping_mul(0x9FB2_1C65_1E98_DF25)));
        // One road for the whole platoon: the first follower's draw.
        c.road = episode.road;
        p.surface = first.surface;
        p.friction = first.friction;
        params.push(FollowerParams { vehicle: c.vehicle, sensors: c.sensors, actuators: c.actuators });
        drawn.push(p);
    }
    (episode, params, drawn)
}

impl Task {
    /// A task at the start of an episode of `cfg.scenario` with `seed`.
    pub fn new(cfg: &Config, seed: u64) -> Result<Self> {
        Self::with_trajectories(cfg, None, seed)
    }

    /// A task whose leaders may come from `trajectories` (the trajectory scenario needs them).
    pub fn with_trajectories(cfg: &Config, trajectories: Option<Arc<TrajectorySet>>, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let (episode, params, drawn) = episode_config(cfg, seed);
        let scenario = match (&trajectories, cfg.scenario) {
            (Some(set), ScenarioName::Trajectory) => {
                set.check(&cfg.trajectory)?;
                trajectory::scenario(set, seed, &episode)?
            }
            (_, ScenarioName::Excitation) => Scenario::excitation(&episode.vehicle, &episode.road, &cfg.excitation, &cfg.random, &cfg.spacing, seed)?,
            // On the episode's road: a random leader stays within the grip it draws.
            _ => Scenario::build(cfg.scenario, &episode.vehicle, &episode.road, &cfg.random, seed)?,
        };
        Self::start(cfg, trajectories, episode, params, drawn, scenario, seed)
    }

    /// A task on a given scenario (e.g. a user-scripted leader).
    pub fn with_scenario(cfg: &Config, scenario: Scenario, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let (episode, params, drawn) = episode_config(cfg, seed);
        Self::start(cfg, None, episode, params, drawn, scenario, seed)
    }

    fn start(
        cfg: &Config,
        trajectories: Option<Arc<TrajectorySet>>,
        episode: Config,
        params: Vec<FollowerParams>,
        drawn: Vec<EpisodeParams>,
        scenario: Scenario,
        seed: u64,
    ) -> Result<Self> {
        let first = scenario.follower_start;
        let gap = cfg.platoon.gap.unwrap_or_else(|| cfg.spacing.desired_gap(first.vx));
        let starts = if params.len() == 1 {
            vec![first]
        } else {
            // Along the road at the first follower (on its own heading, which the scenario may
            // draw off the road's, the string would fan out across the lanes).
            let road = Sim::platoon(&episode, &params[..1], &[first], scenario.clone(), 0)?.truth().road_heading;
            line_up(&first, &params, gap, road)
        };
        let sim = Sim::platoon(&episode, &params, &starts, scenario, noise_seed(seed))?;
        let n = sim.len();
        let mut truth = vec![Truth::default(); n];
        sim.truths(&mut truth);
        let pilots = (0..n).map(|i| Self::pilot(cfg, i)).collect::<Result<Vec<_>>>()?;
        let followers = (0..n)
            .map(|i| FollowerEpisode {
                last_action: [0.0; 2],
                prev_accel: truth[i].accel,
                jerk: 0.0,
                steering_rate: 0.0,
                terms: RewardTerms::default(),
                reason: None,
                pilot: match &pilots[i] {
                    Some(Pilot::Sliding(c)) => Some(c.state()),
                    _ => None,
                },
            })
            .collect();
        let trails = if cfg.platoon.steering == AutopilotSteering::Trail && pilots.iter().any(Option::is_some) {
            (0..n).map(|i| pilots[i].is_some().then(|| Trail::straight(predecessor_front(&episode, &params, &truth, i), truth[i].road_heading, truth[i].gap() + 30.0))).collect()
        } else {
            Vec::new()
        };
        let st = EpisodeState { seed, done: false, followers, trails };
        Ok(Self { cfg: cfg.clone(), trajectories, params: drawn, sim, st, truth, pilots, cmds: vec![Command::default(); n], plan: vec![Plan::default(); n] })
    }

    /// The controller of follower `i`, if no agent drives it: `platoon.controller` on the car it
    /// believes it drives (its nominal car with `controller.model`'s overrides).
    fn pilot(cfg: &Config, i: usize) -> Result<Option<Pilot>> {
        if cfg.platoon.is_agent(i) {
            return Ok(None);
        }
        let believed = cfg.controller.model.over(&FollowerParams::nominal(cfg, i).vehicle);
        let dt = cfg.timing.control_dt();
        Ok(Some(match cfg.platoon.controller {
            Autopilot::Smc => Pilot::Sliding(Box::new(SlidingModeController::new(cfg.controller, cfg.spacing, believed, dt)?)),
            Autopilot::Cacc => Pilot::Sliding(Box::new(SlidingModeController::new(cfg.controller, cfg.spacing, believed, dt)?.cacc())),
            Autopilot::Idm => Pilot::Classical(Box::new(ClassicalController::new(Longitudinal::Idm(IdmParams::default()), &believed)?)),
            Autopilot::Pd => Pilot::Classical(Box::new(ClassicalController::new(Longitudinal::HeadwayPd(HeadwayPdParams::default(), cfg.spacing), &believed)?)),
        }))
    }

    /// Starts a new episode with `seed` (the random scenario and any randomised parameters are
    /// drawn from it).
    pub fn reset(&mut self, seed: u64) -> Result<()> {
        *self = Self::with_trajectories(&self.cfg, self.trajectories.clone(), seed)?;
        Ok(())
    }

    /// The configuration, as given.
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// Number of followers (rows).
    #[allow(clippy::len_without_is_empty)] // a platoon, never empty
    pub fn len(&self) -> usize {
        self.sim.len()
    }

    /// The follower whose row the single-row accessors read: the agent's (the pair's follower, or
    /// `platoon.agent_index`), else the first.
    pub fn primary(&self) -> usize {
        match self.cfg.platoon.agent_index {
            Some(k) if k >= 1 => k as usize - 1,
            _ => 0,
        }
    }

    /// The primary follower's physical parameters this episode (drawn by `randomize`, or as
    /// configured).
    pub fn params(&self) -> &EpisodeParams {
        &self.params[self.primary()]
    }

    /// Follower `i`'s physical parameters this episode.
    pub fn row_params(&self, i: usize) -> &EpisodeParams {
        &self.params[i]
    }

    /// The cars.
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// Whether the episode has ended.
    pub fn done(&self) -> bool {
        self.st.done
    }

    /// Why the episode terminated, if it did (the first follower that failed).
    pub fn reason(&self) -> Option<TerminationReason> {
        self.st.followers.iter().find_map(|f| f.reason)
    }

    /// Why follower `i` ended the episode, if it did.
    pub fn row_reason(&self, i: usize) -> Option<TerminationReason> {
        self.st.followers[i].reason
    }

    /// The primary follower's last reward terms.
    pub fn terms(&self) -> RewardTerms {
        self.st.followers[self.primary()].terms
    }

    /// Follower `i`'s last reward terms.
    pub fn row_terms(&self, i: usize) -> RewardTerms {
        self.st.followers[i].terms
    }

    /// What the primary follower's controller may read now.
    pub fn input(&self) -> ControllerInput {
        self.sim.input_of(self.primary())
    }

    /// One control step of the pair (or of a platoon's one agent) with a normalized action
    /// (clipped to `[-1, 1]`). A non-finite action is rejected and leaves the state unchanged;
    /// so is a step after the episode ended.
    pub fn step(&mut self, action: [f64; 2]) -> Result<StepOutcome> {
        let n = self.len();
        if n == 1 {
            return self.step_rows(&[action]);
        }
        let Some(k) = self.cfg.platoon.agent_index.filter(|&k| k >= 1) else {
            return Err(Error::State(format!("a platoon of {n} followers driven by agents takes one action per follower (step_rows)")));
        };
        let mut rows = [[0.0; 2]; MAX_FOLLOWERS as usize];
        rows[k as usize - 1] = action;
        self.step_rows(&rows[..n])
    }

    /// One control step with one normalized action per follower (`actions[i]`, clipped to
    /// `[-1, 1]`; ignored for the followers a controller drives). A non-finite action is
    /// rejected and leaves the state unchanged; so is a step after the episode ended. Any
    /// follower's failure ends the episode for all.
    pub fn step_rows(&mut self, actions: &[[f64; 2]]) -> Result<StepOutcome> {
        let n = self.len();
        if actions.len() != n {
            return Err(Error::Shape { field: "actions".into(), got: actions.len(), expected: n });
        }
        for (i, a) in actions.iter().enumerate() {
            if !self.cfg.platoon.is_agent(i) {
                continue;
            }
            for (j, name) in ["torque", "steering"].into_iter().enumerate() {
                if !a[j].is_finite() {
                    let field = if n == 1 { format!("action[{j}] ({name})") } else { format!("action[{i}, {j}] ({name})") };
                    return Err(Error::NonFiniteAction { field, value: a[j] });
                }
            }
        }
        if self.st.done {
            return Err(Error::State("the episode has ended; call reset() before step()".into()));
        }
        // Every command first: an error below leaves the state as it was.
        #[allow(clippy::needless_range_loop)] // one follower's pieces across several vectors
        for i in 0..n {
            let nominal = nominal_vehicle(&self.cfg, i);
            let trail = self.st.trails.get_mut(i).and_then(Option::as_mut);
            let me = &self.truth[i].follower;
            let (a, pilot) = match (&self.pilots[i], self.st.followers[i].pilot) {
                (Some(Pilot::Sliding(template)), Some(state)) => {
                    let mut c = **template;
                    c.set_state(state);
                    let cmd = c.step(&self.sim.input_of(i));
                    (command_to_action(steer_on_trail(trail, me, &self.cfg.controller, cmd, &nominal), &nominal), Some(c.state()))
                }
                (Some(Pilot::Classical(c)), _) => {
                    let cmd = c.step(&self.sim.input_of(i).meas);
                    (command_to_action(steer_on_trail(trail, me, &self.cfg.controller, cmd, &nominal), &nominal), None)
                }
                _ => ([actions[i][0].clamp(-1.0, 1.0), actions[i][1].clamp(-1.0, 1.0)], None),
            };
            self.cmds[i] = action_to_command(a, &nominal);
            self.plan[i] = Plan { action: a, pilot, steering: self.sim.applied_by(i).steering };
        }
        self.sim.step_all(&self.cmds)?;
        let cfg = &self.cfg;
        let dt = cfg.timing.control_dt();
        self.sim.truths(&mut self.truth);
        if !self.st.trails.is_empty() {
            let cfg = self.sim.config();
            for (i, trail) in self.st.trails.iter_mut().enumerate() {
                if let Some(trail) = trail {
                    trail.push(front_of_predecessor(cfg, &self.truth, |j| self.sim.vehicle(j).lf, i));
                }
            }
        }
        let edges = self.sim.scenario().edges;
        let finite = self.sim.is_finite();
        let mut terminated = false;
        for (i, (f, truth)) in self.st.followers.iter_mut().zip(&self.truth).enumerate() {
            let plan = self.plan[i];
            let steering = self.sim.applied_by(i).steering;
            f.jerk = (truth.accel - f.prev_accel) / dt;
            f.steering_rate = (steering - plan.steering) / dt;
            f.prev_accel = truth.accel;
            f.last_action = plan.action;
            if plan.pilot.is_some() {
                f.pilot = plan.pilot;
            }
            f.reason = termination(cfg, edges, truth, finite);
            terminated |= f.reason.is_some();
            f.terms = reward_terms(cfg, truth, f.reason, f.jerk, f.steering_rate, dt);
        }
        if cfg.platoon.string_weight > 0.0 && finite {
            self.add_string_terms(dt);
        }
        let truncated = !terminated && self.sim.finished();
        self.st.done = terminated || truncated;
        let p = &self.st.followers[self.primary()];
        let reason = if terminated { self.reason() } else { None };
        Ok(StepOutcome { reward: p.terms.total(), terminated, truncated, reason, terms: p.terms })
    }

    /// The string term of each follower's reward: `-dt w` times the mean capped spacing cost of
    /// the followers behind it (or of all, with `string_scope = "all"`).
    fn add_string_terms(&mut self, dt: f64) {
        let (w, r) = (self.cfg.platoon.string_weight, &self.cfg.reward);
        let n = self.len();
        let cost = |t: &Truth| (((t.gap() - self.cfg.spacing.desired_gap(t.follower.vx)) / r.spacing_scale).powi(2)).min(1.0);
        let all: f64 = self.truth.iter().map(cost).sum();
        let mut behind = all;
        for i in 0..n {
            behind -= cost(&self.truth[i]);
            let mean = match self.cfg.platoon.string_scope {
                StringScope::All => all / n as f64,
                StringScope::Behind if i + 1 < n => behind / (n - i - 1) as f64,
                StringScope::Behind => 0.0,
            };
            self.st.followers[i].terms.string = -dt * w * mean;
        }
    }

    fn observation_values(&self, i: usize, mode: ObservationMode) -> [f64; OBS_MAX] {
        let cfg = &self.cfg;
        let mut v = [0.0f64; OBS_MAX];
        let n = COMMON_LEN;
        let truth = &self.truth[i];
        let (m, e) = match mode {
            ObservationMode::Full => (truth_measurement(truth), Estimates::default()),
            _ => (self.sim.input_of(i).meas, self.sim.estimates_of(i)),
        };
        let last = self.st.followers[i].last_action;
        let gap = -m.dxr;
        v[..n].copy_from_slice(&[gap, gap - cfg.spacing.desired_gap(m.vxs), m.dyr, m.psi_r, m.vxl, m.vxs, m.vys, m.rs, last[0], last[1]]);
        let flag = |b: bool| if b { 1.0 } else { 0.0 };
        let t = truth;
        let extra: &[f64] = match mode {
            ObservationMode::Estimated => &[
                -e.dxr_dot,
                e.dyr_dot,
                e.psi_r_dot,
                e.yaw_rate_leader,
                flag(e.converged[0]),
                flag(e.converged[1]),
                flag(e.converged[2]),
            ],
            ObservationMode::Full => &[-t.rates.dxr, t.rates.dyr, t.rates.psi_r, t.leader_kin.yaw_rate, t.leader_kin.accel, t.leader_kin.yaw_accel],
            ObservationMode::Measured => &[],
        };
        v[n..n + extra.len()].copy_from_slice(extra);
        v
    }

    /// Writes the primary follower's observation (scaled, clipped, never NaN) into
    /// `out[..mode.len()]`.
    pub fn observe(&self, out: &mut [f32]) {
        self.observe_row(self.primary(), out);
    }

    /// Writes follower `i`'s observation into `out[..mode.len()]`.
    pub fn observe_row(&self, i: usize, out: &mut [f32]) {
        let mode = self.cfg.observation;
        scale_into(mode, &self.observation_values(i, mode), out);
    }

    /// Writes follower `i`'s privileged (`"full"`) observation into `out[..16]`, whatever the
    /// configured mode: a centralised critic's view.
    pub fn observe_full(&self, i: usize, out: &mut [f32]) {
        scale_into(ObservationMode::Full, &self.observation_values(i, ObservationMode::Full), out);
    }

    /// The primary follower's diagnostics of [`INFO_FIELDS`], in order.
    pub fn info_values(&self) -> [f64; INFO_LEN] {
        self.info_row(self.primary())
    }

    /// Follower `i`'s diagnostics of [`INFO_FIELDS`], in order.
    pub fn info_row(&self, i: usize) -> [f64; INFO_LEN] {
        let f = &self.st.followers[i];
        info_row(&self.cfg, &self.truth[i], &self.sim.estimates_of(i), self.sim.applied_by(i), f.jerk, f.steering_rate, f.reason)
    }

    /// The recorded follower of the episode's trajectory (a human driver in highD or NGSIM, the
    /// simulator's own car-following model for traffic), replayed over the same episode and
    /// scored as the env scores its follower: one diagnostics row per control step (the first at
    /// the start), the rewards, and why it ended. `None` if the trajectory has no recorded
    /// follower. Steering is not recorded (0 in the rows and the reward) and no observer runs
    /// (the estimates are NaN).
    pub fn replay_recorded(&self) -> Option<Replay> {
        let LeaderModel::Recorded(r) = &self.sim.scenario().leader else { return None };
        r.track().follower.as_ref()?;
        let cfg = &self.cfg;
        let dt = cfg.timing.control_dt();
        let edges = self.sim.scenario().edges;
        let steps = (self.sim.scenario().duration * cfg.timing.control_hz).round() as usize;
        let unobserved = Estimates { dxr_dot: f64::NAN, dyr_dot: f64::NAN, psi_r_dot: f64::NAN, yaw_rate_leader: f64::NAN, heading_leader: f64::NAN, converged: [false; 3] };
        let mut replay = Replay { rows: Vec::with_capacity(steps + 1), rewards: Vec::with_capacity(steps), reason: None };
        let mut prev_accel = None;
        for k in 0..=steps {
            let truth = recorded_truth(r, k as f64 * dt, self.sim.vehicle(0))?;
            let jerk = prev_accel.map_or(0.0, |a| (truth.accel - a) / dt);
            prev_accel = Some(truth.accel);
            if k > 0 {
                replay.reason = termination(cfg, edges, &truth, true);
                replay.rewards.push(reward_terms(cfg, &truth, replay.reason, jerk, 0.0, dt).total());
            }
            replay.rows.push(info_row(cfg, &truth, &unobserved, Command::default(), jerk, 0.0, replay.reason));
            if replay.reason.is_some() {
                break;
            }
        }
        Some(replay)
    }

    /// The road from `behind` metres behind the leader to `ahead` metres ahead, from the
    /// scenario's own geometry (for drawing).
    pub fn road_outline(&self, behind: f64, ahead: f64) -> RoadOutline {
        let cfg = self.sim.config();
        self.sim.scenario().road_outline(&cfg.road, cfg.trajectory.corridor, self.sim.state().leader.s, behind, ahead)
    }

    /// A copy of the full state, to branch rollouts.
    pub fn state(&self) -> TaskState {
        TaskState { sim: self.sim.state().clone(), episode: self.st.clone() }
    }

    /// Restores a state taken from a task with the same configuration.
    pub fn set_state(&mut self, mut st: TaskState) -> Result<()> {
        if let LeaderModel::Recorded(r) = &mut st.sim.scenario.leader {
            let set = self.trajectories.as_ref().ok_or_else(|| Error::State("the state replays a recorded leader, but this env has no trajectories".into()))?;
            r.attach(set)?;
        }
        let n = self.len();
        if st.episode.followers.len() != n || st.sim.followers.len() != n {
            return Err(Error::State(format!("the state is of {} followers, this env has {n}", st.episode.followers.len())));
        }
        if st.episode.followers.iter().zip(&self.pilots).any(|(f, p)| f.pilot.is_some() != matches!(p, Some(Pilot::Sliding(_))))
            || st.episode.trails.len() != self.st.trails.len()
            || st.episode.trails.iter().zip(&self.st.trails).any(|(a, b)| a.is_some() != b.is_some())
        {
            return Err(Error::State("the state's controllers differ from this env's (another platoon.agent_index, controller or steering)".into()));
        }
        let (episode, params, drawn) = episode_config(&self.cfg, st.episode.seed);
        if episode == *self.sim.config() && (0..n).all(|i| params[i].vehicle == *self.sim.vehicle(i)) {
            self.sim.set_state(st.sim)?;
        } else {
            // Another episode's draw of the randomised parameters; nothing changes on an error.
            let starts: Vec<VehicleState> = st.sim.followers.iter().map(|f| f.vehicle).collect();
            let mut sim = Sim::platoon(&episode, &params, &starts, st.sim.scenario.clone(), 0)?;
            sim.set_state(st.sim)?;
            self.sim = sim;
        }
        self.params = drawn;
        self.st = st.episode;
        self.sim.truths(&mut self.truth);
        Ok(())
    }
}

/// The front axle of follower `i`'s predecessor (the leader for the first), in truths `t`,
/// `lf(j)` follower `j`'s.
fn front_of_predecessor(cfg: &Config, t: &[Truth], lf: impl Fn(usize) -> f64, i: usize) -> (f64, f64) {
    if i == 0 {
        let (l, k) = (&t[0].leader, &t[0].leader_kin);
        (l.x + cfg.vehicle.lf * k.cos_psi, l.y + cfg.vehicle.lf * k.sin_psi)
    } else {
        t[i - 1].follower.front_axle(lf(i - 1))
    }
}

/// [`front_of_predecessor`] at the start, from the followers' parameters.
fn predecessor_front(cfg: &Config, params: &[FollowerParams], t: &[Truth], i: usize) -> (f64, f64) {
    front_of_predecessor(cfg, t, |j| params[j].vehicle.lf, i)
}

/// The diagnostics of [`INFO_FIELDS`] of a pair in state `t`, in order.
fn info_row(cfg: &Config, t: &Truth, e: &Estimates, cmd: Command, jerk: f64, steering_rate: f64, reason: Option<TerminationReason>) -> [f64; INFO_LEN] {
    let gap = t.gap();
    let desired = cfg.spacing.desired_gap(t.follower.vx);
    let closing = t.rates.dxr; // dxr' > 0: the gap shrinks
    let rl = t.leader_kin.yaw_rate;
    [
        t.t,
        gap,
        desired,
        gap - desired,
        if t.follower.vx > 0.0 { gap / t.follower.vx } else { f64::INFINITY },
        if closing > 0.0 { gap / closing } else { f64::INFINITY },
        t.leader_kin.v,
        t.follower.vx,
        t.accel,
        jerk,
        t.lateral_accel,
        cmd.torque,
        cmd.steering,
        steering_rate,
        t.rel.dyr,
        t.rel.psi_r,
        t.road_lateral,
        t.road_lateral_leader,
        t.road_heading,
        t.leader.x,
        t.leader.y,
        t.leader_kin.psi,
        t.follower.x,
        t.follower.y,
        t.follower.psi,
        t.rel.dxr,
        t.rel.dyr,
        t.rel.psi_r,
        t.rates.dxr,
        e.dxr_dot,
        t.rates.dyr,
        e.dyr_dot,
        t.rates.psi_r,
        e.psi_r_dot,
        rl,
        e.yaw_rate_leader,
        e.dxr_dot - t.rates.dxr,
        e.dyr_dot - t.rates.dyr,
        e.psi_r_dot - t.rates.psi_r,
        e.yaw_rate_leader - rl,
        e.converged.iter().filter(|&&c| c).count() as f64,
        reason.map_or(0.0, |r| r.code() as f64),
    ]
}

/// Why a pair in state `t` ends its episode, if it does (`edges`: the road's extent).
fn termination(cfg: &Config, (right, left): (f64, f64), t: &Truth, finite: bool) -> Option<TerminationReason> {
    let p = &cfg.termination;
    if !finite {
        Some(TerminationReason::NonFinite)
    } else if t.gap() <= p.collision_gap {
        Some(TerminationReason::Collision)
    } else if t.road_lateral < right || t.road_lateral > left {
        Some(TerminationReason::OffRoad)
    } else if t.rel.psi_r.abs() > p.max_relative_heading {
        Some(TerminationReason::SpinOut)
    } else if t.gap() > p.max_gap {
        Some(TerminationReason::LostLeader)
    } else {
        None
    }
}

/// A recorded follower's episode, scored ([`Task::replay_recorded`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Replay {
    /// Diagnostics of [`INFO_FIELDS`], one row per control step, the first at the start.
    pub rows: Vec<[f64; INFO_LEN]>,
    /// The reward of each step.
    pub rewards: Vec<f64>,
    /// Why it ended early, if it did.
    pub reason: Option<TerminationReason>,
}

/// The pair of a recorded leader and its recorded follower `tau` seconds into the episode.
fn recorded_truth(r: &RecordedLeader, tau: f64, v: &VehicleParams) -> Option<Truth> {
    let track = r.track();
    let f = track.follower_at(r.t0 + tau)?;
    let (leader, heading, _, _) = r.at(tau, 0);
    let k = r.kinematics(tau);
    let follower = VehicleState { x: f.x, y: f.y, psi: f.psi, vx: f.v, vy: f.v_lat, r: f.r };
    let rel = geometry(&follower.pose(), &Pose { x: leader.x, y: leader.y, psi: heading.psi, sin: heading.sin, cos: heading.cos }, v);
    let motion = PairMotion { vxl: k.v, rl: k.yaw_rate, vxl_dot: k.accel, rl_dot: k.yaw_accel, vxs: f.v, vys: f.v_lat, rs: f.r, vyl: 0.0 };
    let (sin, cos) = f.psi.sin_cos();
    let road = r.road((f.x + v.lf * cos, f.y + v.lf * sin), tau);
    Some(Truth {
        t: tau,
        follower,
        leader,
        leader_kin: k,
        rel,
        rates: rates(&rel, &motion, v),
        accel: f.accel,
        lateral_accel: f.v * f.r,
        road_lateral: road.lateral,
        road_lateral_leader: road.lateral_leader,
        road_heading: road.heading,
    })
}

/// The measured signals' true values (for the privileged observation).
fn truth_measurement(t: &Truth) -> Measurement {
    let f = &t.follower;
    Measurement { vxl: t.leader_kin.v, vxs: f.vx, psi_s: f.psi, rs: f.r, vys: f.vy, dxr: t.rel.dxr, dyr: t.rel.dyr, psi_r: t.rel.psi_r }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observation::OBS_BOUND;

    #[test]
    fn action_mapping_round_trips_and_clips() {
        let v = VehicleParams::default();
        assert_eq!(action_to_command([0.0, 0.0], &v), Command::default());
        assert_eq!(action_to_command([1.0, -1.0], &v), Command { torque: 2000.0, steering: -0.35 });
        assert_eq!(action_to_command([-1.0, 0.5], &v), Command { torque: -4500.0, steering: 0.175 });
        assert_eq!(action_to_command([7.0, -3.0], &v), action_to_command([1.0, -1.0], &v));
        for a in [[0.3, -0.2], [-0.7, 0.9]] {
            let back = command_to_action(action_to_command(a, &v), &v);
            assert!((back[0] - a[0]).abs() < 1e-15 && (back[1] - a[1]).abs() < 1e-15);
        }
    }

    #[test]
    fn non_finite_action_is_rejected_and_changes_nothing() {
        let mut task = Task::new(&Config::default(), 0).unwrap();
        let before = task.state();
        let e = task.step([f64::NAN, 0.0]).unwrap_err().to_string();
        assert_eq!(e, "action[0] (torque) must be finite, got NaN");
        assert!(task.step([0.0, f64::INFINITY]).unwrap_err().to_string().contains("action[1] (steering)"));
        assert_eq!(task.state(), before);
    }

    #[test]
    fn flooring_it_into_the_leader_ends_in_a_collision() {
        let mut task = Task::new(&Config::default(), 0).unwrap();
        let mut last = StepOutcome::default();
        for _ in 0..2000 {
            last = task.step([1.0, 0.0]).unwrap();
            if last.terminated {
                break;
            }
        }
        assert_eq!(last.reason, Some(TerminationReason::Collision));
        assert_eq!(last.terms.penalty, -20.0);
        assert!(task.step([0.0, 0.0]).unwrap_err().to_string().contains("reset"));
        let info = task.info_values();
        assert_eq!(info[INFO_LEN - 1], 1.0, "termination code of a collision");
    }

    #[test]
    fn steering_hard_leaves_the_road() {
        let mut task = Task::new(&Config::default(), 0).unwrap();
        let mut reason = None;
        for _ in 0..2000 {
            let o = task.step([0.0, 1.0]).unwrap();
            if o.terminated {
                reason = o.reason;
                break;
            }
        }
        assert!(matches!(reason, Some(TerminationReason::OffRoad | TerminationReason::SpinOut)), "{reason:?}");
    }

    #[test]
    fn observation_is_scaled_and_clipped() {
        let task = Task::new(&Config::default(), 0).unwrap();
        let mut obs = [f32::NAN; OBS_MAX];
        task.observe(&mut obs);
        // Lane change start: gap 20 m, speeds 16.66 m/s.
        assert!((obs[0] - 20.0 / 50.0).abs() < 1e-6);
        assert!((obs[1] - (-15.32 / 20.0)).abs() < 1e-6);
        assert!((obs[4] - 16.66 / 30.0).abs() < 1e-6);
        assert!(obs.iter().all(|o| o.is_finite() && o.abs() <= OBS_BOUND as f32));
    }

    #[test]
    fn truncates_at_the_scenario_end() {
        let cfg = Config { timing: crate::config::TimingParams { physics_hz: 1000.0, control_hz: 10.0 }, ..Default::default() };
        let mut task = Task::new(&cfg, 0).unwrap();
        let mut steps = 0;
        loop {
            // Hold speed, no steering: the leader changes lanes, the follower does not.
            let o = task.step([0.06, 0.0]).unwrap();
            steps += 1;
            if o.terminated || o.truncated {
                assert!(o.truncated, "{:?}", o.reason);
                break;
            }
        }
        assert_eq!(steps, 200, "20 s at 10 Hz");
    }
}
