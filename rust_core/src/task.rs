//! The car-following task on top of a [`Sim`]: normalized actions, observations, reward,
//! termination and the per-step diagnostics. The Python environments are thin shells over it.

use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::controller::ControllerInput;
use crate::error::{Error, Interval, Result, check};
use crate::observer::Estimates;
use crate::reward::{RewardInputs, RewardTerms};
use crate::scenario::Scenario;
use crate::sensors::Measurement;
use crate::sim::{Sim, SimState, Truth};
use crate::vehicle::{Command, VehicleParams};

/// What the agent observes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObservationMode {
    /// The sensors plus the observers' estimates: what the paper's controller sees.
    #[default]
    Estimated,
    /// The sensors only.
    Measured,
    /// The privileged true state (noise-free, exact rates, leader accelerations), for ablations.
    Full,
}

/// One entry of an observation vector: `obs[i] = value / scale`, clipped to `[-10, 10]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Feature {
    /// Name.
    pub name: &'static str,
    /// Unit of the value before scaling.
    pub unit: &'static str,
    /// Divisor applied to the value.
    pub scale: f64,
    /// What it is.
    pub description: &'static str,
}

const fn feat(name: &'static str, unit: &'static str, scale: f64, description: &'static str) -> Feature {
    Feature { name, unit, scale, description }
}

/// Bound of every scaled observation entry.
pub const OBS_BOUND: f64 = 10.0;

const COMMON: [Feature; 10] = [
    feat("gap", "m", 50.0, "distance from the follower's front axle to the leader's rear axle, -dxr"),
    feat("spacing_error", "m", 20.0, "gap minus the desired gap d0 + h*speed_follower"),
    feat("lateral_offset", "m", 3.5, "follower front axle left of the leader's rear axle in the leader's frame, dyr"),
    feat("relative_heading", "rad", 0.2, "leader heading minus follower heading, psi_r"),
    feat("speed_leader", "m/s", 30.0, "leader speed vxl"),
    feat("speed_follower", "m/s", 30.0, "follower speed vxs"),
    feat("lateral_speed", "m/s", 2.0, "follower lateral speed vys"),
    feat("yaw_rate", "rad/s", 0.5, "follower yaw rate rs (gyro)"),
    feat("last_torque", "1", 1.0, "previous action[0], normalized torque"),
    feat("last_steering", "1", 1.0, "previous action[1], normalized steering"),
];

const ESTIMATED_EXTRA: [Feature; 7] = [
    feat("gap_rate_est", "m/s", 10.0, "observer estimate of gap' = -dxr'"),
    feat("lateral_offset_rate_est", "m/s", 2.0, "observer estimate of dyr'"),
    feat("relative_heading_rate_est", "rad/s", 0.2, "observer estimate of psi_r'"),
    feat("yaw_rate_leader_est", "rad/s", 0.5, "psi_r' estimate plus gyro: leader yaw rate rl"),
    feat("dxr_observer_converged", "1", 1.0, "1 while the dxr observer is converged"),
    feat("dyr_observer_converged", "1", 1.0, "1 while the dyr observer is converged"),
    feat("psi_r_observer_converged", "1", 1.0, "1 while the psi_r observer is converged"),
];

const FULL_EXTRA: [Feature; 6] = [
    feat("gap_rate", "m/s", 10.0, "true gap' = -dxr'"),
    feat("lateral_offset_rate", "m/s", 2.0, "true dyr'"),
    feat("relative_heading_rate", "rad/s", 0.2, "true psi_r'"),
    feat("yaw_rate_leader", "rad/s", 0.5, "true leader yaw rate rl"),
    feat("accel_leader", "m/s^2", 5.0, "true leader acceleration vxl'"),
    feat("yaw_accel_leader", "rad/s^2", 0.5, "true leader yaw acceleration rl'"),
];

impl ObservationMode {
    /// The features after the common ten, which depend on the mode.
    fn extra(self) -> &'static [Feature] {
        match self {
            Self::Estimated => &ESTIMATED_EXTRA,
            Self::Measured => &[],
            Self::Full => &FULL_EXTRA,
        }
    }

    /// The features of this mode, in order.
    pub fn features(self) -> Vec<Feature> {
        COMMON.iter().chain(self.extra()).copied().collect()
    }

    /// Length of the observation vector.
    #[allow(clippy::len_without_is_empty)] // a mode, not a container
    pub fn len(self) -> usize {
        COMMON.len() + self.extra().len()
    }
}

/// The largest observation length of any mode.
pub const OBS_MAX: usize = COMMON.len() + ESTIMATED_EXTRA.len();

/// Why an episode ended early.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TerminationReason {
    /// The gap closed (`gap <= termination.collision_gap`).
    Collision,
    /// The follower left the drivable surface.
    OffRoad,
    /// The relative heading exceeded `termination.max_relative_heading`.
    SpinOut,
    /// The gap exceeded `termination.max_gap` (beyond sensor range).
    LostLeader,
    /// The plant's state stopped being finite.
    NonFinite,
}

impl TerminationReason {
    /// Every reason, in the order of their codes (code 0 is "none").
    pub const ALL: [TerminationReason; 5] = [Self::Collision, Self::OffRoad, Self::SpinOut, Self::LostLeader, Self::NonFinite];

    /// The reason's name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Collision => "collision",
            Self::OffRoad => "off_road",
            Self::SpinOut => "spin_out",
            Self::LostLeader => "lost_leader",
            Self::NonFinite => "non_finite",
        }
    }

    /// 1-based code (0 means "not terminated").
    pub fn code(self) -> u8 {
        Self::ALL.iter().position(|&r| r == self).map_or(0, |i| i as u8 + 1)
    }
}

/// When an episode ends early.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TerminationParams {
    /// Gap (axle to axle) at or below which the cars have collided [m].
    pub collision_gap: f64,
    /// Gap beyond which the leader is lost [m].
    pub max_gap: f64,
    /// Largest relative heading before the follower counts as spun out [rad].
    pub max_relative_heading: f64,
}

impl Default for TerminationParams {
    fn default() -> Self {
        Self { collision_gap: 0.0, max_gap: 250.0, max_relative_heading: std::f64::consts::FRAC_PI_2 }
    }
}

impl TerminationParams {
    /// Checks the fields.
    pub fn validate(&self, p: &str) -> Result<()> {
        check(p, "collision_gap", self.collision_gap, Interval::closed(-10.0, 20.0))?;
        check(p, "max_gap", self.max_gap, Interval::closed(10.0, 1e4))?;
        check(p, "max_relative_heading", self.max_relative_heading, Interval::closed(0.05, std::f64::consts::PI))
    }
}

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

/// What one step returns besides the observation.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepOutcome {
    /// The reward (sum of `terms`).
    pub reward: f64,
    /// Ended by a failure.
    pub terminated: bool,
    /// Ended by the scenario's duration.
    pub truncated: bool,
    /// Why it terminated.
    pub reason: Option<TerminationReason>,
    /// The reward's terms.
    pub terms: RewardTerms,
}

/// The task's own per-episode state (the pair's lives in [`SimState`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpisodeState {
    /// The episode's seed.
    pub seed: u64,
    /// The last (clipped) action.
    pub last_action: [f64; 2],
    /// Acceleration after the previous step [m/s^2].
    pub prev_accel: f64,
    /// Jerk of the last step [m/s^3].
    pub jerk: f64,
    /// Steering rate of the last step [rad/s].
    pub steering_rate: f64,
    /// Whether the episode has ended.
    pub done: bool,
    /// The last step's reward terms.
    pub terms: RewardTerms,
    /// Why it terminated.
    pub reason: Option<TerminationReason>,
}

/// The complete, restorable state of a [`Task`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskState {
    /// The pair.
    pub sim: SimState,
    /// The episode.
    pub episode: EpisodeState,
}

/// One car-following environment.
#[derive(Debug, Clone, PartialEq)]
pub struct Task {
    sim: Sim,
    st: EpisodeState,
    /// `sim.truth()` now (derived, kept to spare recomputing it per step).
    truth: Truth,
}

/// Sensor-noise seed for an episode seed (a different stream from the scenario's).
fn noise_seed(seed: u64) -> u64 {
    // SplitMix64 finalizer.
    let mut z = seed ^ 0x9E37_79B9_7F4A_7C15;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Task {
    /// A task at the start of an episode of `cfg.scenario` with `seed`.
    pub fn new(cfg: &Config, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let scenario = Scenario::build(cfg.scenario, &cfg.vehicle, &cfg.road, &cfg.random, seed)?;
        Self::with_scenario(cfg, scenario, seed)
    }

    /// A task on a given scenario (e.g. a user-scripted leader).
    pub fn with_scenario(cfg: &Config, scenario: Scenario, seed: u64) -> Result<Self> {
        let sim = Sim::new(cfg, scenario, noise_seed(seed))?;
        let truth = sim.truth();
        let prev_accel = truth.accel;
        let st = EpisodeState {
            seed,
            last_action: [0.0; 2],
            prev_accel,
            jerk: 0.0,
            steering_rate: 0.0,
            done: false,
            terms: RewardTerms::default(),
            reason: None,
        };
        Ok(Self { sim, st, truth })
    }

    /// Starts a new episode with `seed` (the random scenario is drawn from it).
    pub fn reset(&mut self, seed: u64) -> Result<()> {
        *self = Self::new(self.sim.config(), seed)?;
        Ok(())
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        self.sim.config()
    }

    /// The pair.
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// Whether the episode has ended.
    pub fn done(&self) -> bool {
        self.st.done
    }

    /// Why the episode terminated, if it did.
    pub fn reason(&self) -> Option<TerminationReason> {
        self.st.reason
    }

    /// The last step's reward terms.
    pub fn terms(&self) -> RewardTerms {
        self.st.terms
    }

    /// What a controller may read now.
    pub fn input(&self) -> ControllerInput {
        self.sim.input()
    }

    /// One control step with a normalized action (clipped to `[-1, 1]`). A non-finite action
    /// is rejected and leaves the state unchanged; so is a step after the episode ended.
    pub fn step(&mut self, action: [f64; 2]) -> Result<StepOutcome> {
        for (i, name) in ["torque", "steering"].into_iter().enumerate() {
            if !action[i].is_finite() {
                return Err(Error::NonFiniteAction { field: format!("action[{i}] ({name})"), value: action[i] });
            }
        }
        if self.st.done {
            return Err(Error::State("the episode has ended; call reset() before step()".into()));
        }
        let cfg = *self.sim.config();
        let a = [action[0].clamp(-1.0, 1.0), action[1].clamp(-1.0, 1.0)];
        let prev_steering = self.sim.command().steering;
        self.sim.step(action_to_command(a, &cfg.vehicle))?;
        let dt = cfg.timing.control_dt();
        self.truth = self.sim.truth();
        let truth = self.truth;
        let steering = self.sim.command().steering;
        self.st.jerk = (truth.accel - self.st.prev_accel) / dt;
        self.st.steering_rate = (steering - prev_steering) / dt;
        self.st.prev_accel = truth.accel;
        self.st.last_action = a;

        let reason = self.check_termination(&truth);
        let penalty = match reason {
            None => 0.0,
            Some(TerminationReason::Collision) => cfg.reward.collision_penalty,
            Some(_) => cfg.reward.failure_penalty,
        };
        let inputs = RewardInputs {
            spacing_error: truth.gap() - cfg.spacing.desired_gap(truth.follower.vx),
            lateral_offset: truth.rel.dyr,
            relative_heading: truth.rel.psi_r,
            accel: truth.accel,
            jerk: self.st.jerk,
            steering_rate: self.st.steering_rate,
        };
        let mut terms = cfg.reward.evaluate(&inputs, dt, penalty);
        if reason == Some(TerminationReason::NonFinite) {
            // Nothing of a non-finite state may leak into the reward.
            terms = RewardTerms { penalty: -penalty, ..Default::default() };
        }
        let terminated = reason.is_some();
        let truncated = !terminated && self.sim.finished();
        self.st.terms = terms;
        self.st.reason = reason;
        self.st.done = terminated || truncated;
        Ok(StepOutcome { reward: terms.total(), terminated, truncated, reason, terms })
    }

    fn check_termination(&self, truth: &Truth) -> Option<TerminationReason> {
        let cfg = self.sim.config();
        let t = &cfg.termination;
        let (right, left) = cfg.road.edges();
        if !self.sim.is_finite() {
            Some(TerminationReason::NonFinite)
        } else if truth.gap() <= t.collision_gap {
            Some(TerminationReason::Collision)
        } else if truth.road_lateral < right || truth.road_lateral > left {
            Some(TerminationReason::OffRoad)
        } else if truth.rel.psi_r.abs() > t.max_relative_heading {
            Some(TerminationReason::SpinOut)
        } else if truth.gap() > t.max_gap {
            Some(TerminationReason::LostLeader)
        } else {
            None
        }
    }

    /// Writes the observation (scaled, clipped, never NaN) into `out[..mode.len()]`.
    pub fn observe(&self, out: &mut [f32]) {
        let cfg = self.sim.config();
        let mode = cfg.observation;
        let mut v = [0.0f64; OBS_MAX];
        let (m, e) = match mode {
            ObservationMode::Full => (truth_measurement(&self.truth), Estimates::default()),
            _ => (self.sim.input().meas, self.sim.estimates()),
        };
        let gap = -m.dxr;
        v[..COMMON.len()].copy_from_slice(&[
            gap,
            gap - cfg.spacing.desired_gap(m.vxs),
            m.dyr,
            m.psi_r,
            m.vxl,
            m.vxs,
            m.vys,
            m.rs,
            self.st.last_action[0],
            self.st.last_action[1],
        ]);
        let n = COMMON.len();
        match mode {
            ObservationMode::Estimated => {
                let flag = |b: bool| if b { 1.0 } else { 0.0 };
                v[n..n + ESTIMATED_EXTRA.len()].copy_from_slice(&[
                    -e.dxr_dot,
                    e.dyr_dot,
                    e.psi_r_dot,
                    e.yaw_rate_leader,
                    flag(e.converged[0]),
                    flag(e.converged[1]),
                    flag(e.converged[2]),
                ]);
            }
            ObservationMode::Full => {
                let t = &self.truth;
                v[n..n + FULL_EXTRA.len()].copy_from_slice(&[
                    -t.rates.dxr,
                    t.rates.dyr,
                    t.rates.psi_r,
                    t.leader_kin.yaw_rate,
                    t.leader_kin.accel,
                    t.leader_kin.yaw_accel,
                ]);
            }
            ObservationMode::Measured => {}
        }
        for ((o, x), f) in out.iter_mut().zip(v).zip(COMMON.iter().chain(mode.extra())) {
            let s = x / f.scale;
            *o = if s.is_finite() { s.clamp(-OBS_BOUND, OBS_BOUND) as f32 } else { 0.0 };
        }
    }

    /// The diagnostics of [`INFO_FIELDS`], in order.
    pub fn info_values(&self) -> [f64; INFO_LEN] {
        let cfg = self.sim.config();
        let t = &self.truth;
        let e = self.sim.estimates();
        let cmd = self.sim.command();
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
            self.st.jerk,
            t.lateral_accel,
            cmd.torque,
            cmd.steering,
            self.st.steering_rate,
            t.rel.dyr,
            t.rel.psi_r,
            t.road_lateral,
            t.road_lateral - t.rel.dyr,
            t.leader_kin.psi - t.leader_kin.psi_lane,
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
            self.st.reason.map_or(0.0, |r| r.code() as f64),
        ]
    }

    /// A copy of the full state, to branch rollouts.
    pub fn state(&self) -> TaskState {
        TaskState { sim: self.sim.state().clone(), episode: self.st }
    }

    /// Restores a state taken from a task with the same configuration.
    pub fn set_state(&mut self, st: TaskState) -> Result<()> {
        self.sim.set_state(st.sim)?;
        self.st = st.episode;
        self.truth = self.sim.truth();
        Ok(())
    }
}

/// Unscales an observation of `cfg`'s mode, checking its length and finiteness.
fn unscale(obs: &[f32], cfg: &Config) -> Result<[f64; OBS_MAX]> {
    let mode = cfg.observation;
    if obs.len() != mode.len() {
        return Err(Error::Shape { field: "observation".into(), got: obs.len(), expected: mode.len() });
    }
    let mut v = [0.0f64; OBS_MAX];
    for ((x, &o), f) in v.iter_mut().zip(obs).zip(COMMON.iter().chain(mode.extra())) {
        if !o.is_finite() {
            return Err(Error::NonFiniteAction { field: format!("observation ({})", f.name), value: o as f64 });
        }
        *x = o as f64 * f.scale;
    }
    Ok(v)
}

/// The sensor readings in an observation of any mode (entries 0-7; in `"full"` mode they are
/// the true values). The follower's heading `psi_s` is not observed and is 0.
pub fn decode_measurement(obs: &[f32], cfg: &Config) -> Result<Measurement> {
    Ok(measurement_of(&unscale(obs, cfg)?))
}

/// The sensor readings among unscaled entries 0-7.
fn measurement_of(v: &[f64; OBS_MAX]) -> Measurement {
    Measurement { vxl: v[4], vxs: v[5], psi_s: 0.0, rs: v[7], vys: v[6], dxr: -v[0], dyr: v[2], psi_r: v[3] }
}

/// Reads a controller's input back from an `"estimated"` observation (the inverse of
/// [`Task::observe`] in that mode, up to float32 rounding): what a policy acting on the
/// observation alone knows.
pub fn decode_estimated(obs: &[f32], cfg: &Config) -> Result<ControllerInput> {
    if cfg.observation != ObservationMode::Estimated {
        return Err(crate::error::inconsistent("", "observation", "the reference controller acts on the \"estimated\" observation"));
    }
    let v = unscale(obs, cfg)?;
    let meas = measurement_of(&v);
    let est = Estimates {
        dxr_dot: -v[10],
        dyr_dot: v[11],
        psi_r_dot: v[12],
        yaw_rate_leader: v[13],
        heading_leader: v[3],
        converged: [v[14] > 0.5, v[15] > 0.5, v[16] > 0.5],
    };
    Ok(ControllerInput { meas, est })
}

/// The measured signals' true values (for the privileged observation).
fn truth_measurement(t: &Truth) -> Measurement {
    let f = &t.follower;
    Measurement { vxl: t.leader_kin.v, vxs: f.vx, psi_s: f.psi, rs: f.r, vys: f.vy, dxr: t.rel.dxr, dyr: t.rel.dyr, psi_r: t.rel.psi_r }
}

#[cfg(test)]
mod tests {
    use super::*;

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
    fn estimated_observation_decodes_to_the_controller_input() {
        let cfg = Config { scenario: crate::scenario::ScenarioName::StopAndGo, ..Default::default() };
        let mut task = Task::new(&cfg, 0).unwrap();
        for _ in 0..300 {
            task.step([0.05, -0.02]).unwrap();
        }
        let mut obs = [0f32; OBS_MAX];
        task.observe(&mut obs);
        let back = decode_estimated(&obs, &cfg).unwrap();
        let want = task.input();
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-6 * (1.0 + b.abs());
        let (m, w) = (back.meas, want.meas);
        assert!(close(m.vxl, w.vxl) && close(m.vxs, w.vxs) && close(m.rs, w.rs) && close(m.vys, w.vys));
        assert!(close(m.dxr, w.dxr) && close(m.dyr, w.dyr) && close(m.psi_r, w.psi_r));
        let (e, w) = (back.est, want.est);
        assert!(close(e.dxr_dot, w.dxr_dot) && close(e.dyr_dot, w.dyr_dot) && close(e.psi_r_dot, w.psi_r_dot));
        assert!(close(e.yaw_rate_leader, w.yaw_rate_leader) && e.converged == w.converged);
        let measured = Config { observation: ObservationMode::Measured, ..cfg };
        assert!(decode_estimated(&obs, &measured).unwrap_err().to_string().contains("estimated"));
        assert!(decode_estimated(&obs[..5], &cfg).is_err());
    }

    #[test]
    fn feature_tables_match_lengths() {
        for m in [ObservationMode::Estimated, ObservationMode::Measured, ObservationMode::Full] {
            assert_eq!(m.features().len(), m.len());
        }
        assert_eq!(ObservationMode::Estimated.len(), OBS_MAX);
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
