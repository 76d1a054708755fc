//! What the agent observes: the feature tables of the three observation modes, the assembly of
//! an observation from what a follower knows (or, in `"full"` mode, the truth), and the inverse
//! maps that let a policy acting on the observation alone recover what it read.

use serde::{Deserialize, Serialize};

use crate::control::smc::ControllerInput;
use crate::control::spacing::SpacingPolicy;
use crate::error::{Error, Result, inconsistent};
use crate::sensing::observer::Estimates;
use crate::sensing::sensors::Measurement;
use crate::sim::Truth;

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

/// Entries every mode starts with.
pub const COMMON_LEN: usize = 10;

const COMMON: [Feature; COMMON_LEN] = [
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

/// Entries after the mode's when `actuators.observed` is set (normalized like the action).
const ACTUATOR_EXTRA: [Feature; 4] = [
    feat("applied_torque", "1", 1.0, "torque the actuators apply now, after dead time and lag, normalized like action[0]"),
    feat("applied_steering", "1", 1.0, "steering the actuators apply now, normalized like action[1]"),
    feat("dead_time_torque", "1", 1.0, "mean torque command still in the dead time (the last command without one)"),
    feat("dead_time_steering", "1", 1.0, "mean steering command still in the dead time (the last command without one)"),
];

/// Entries after those when a `residual` base is configured.
const RESIDUAL_EXTRA: [Feature; 4] = [
    feat("base_torque", "1", 1.0, "the residual base controller's torque action for this step"),
    feat("base_steering", "1", 1.0, "the residual base controller's steering action for this step"),
    feat("residual_torque", "1", 1.0, "the agent's own previous torque action (before scaling and adding)"),
    feat("residual_steering", "1", 1.0, "the agent's own previous steering action (before scaling and adding)"),
];

/// Entries after those when `observer.observed` is set. The `dxr` observer's own estimate is
/// left out: the lidar's gap is precise (0.12 m noise in the noisy sensors) while that observer
/// lags it by about a metre when the leader brakes (its gain bounds the acceleration it follows).
const OBSERVER_EXTRA: [Feature; 2] = [
    feat("lateral_offset_est", "m", 3.5, "the dyr observer's estimate of dyr itself: the camera's reading filtered"),
    feat("relative_heading_est", "rad", 0.2, "the psi_r observer's estimate of psi_r itself: the stereo heading filtered"),
];

/// The most entries the configured extras add.
pub const EXTRA_MAX: usize = ACTUATOR_EXTRA.len() + RESIDUAL_EXTRA.len() + OBSERVER_EXTRA.len();

/// The longest observation of any configuration.
pub const OBS_CAP: usize = OBS_MAX + EXTRA_MAX;

/// What an env's observation holds: its mode's features, then the actuator entries (when
/// `actuators.observed`), then the residual entries (with a `residual` base), then the
/// observers' signal estimates (when `observer.observed`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Layout {
    /// The mode.
    pub mode: ObservationMode,
    /// Whether the actuator entries follow.
    pub actuators: bool,
    /// Whether the residual entries follow.
    pub residual: bool,
    /// Whether the observers' signal estimates follow.
    pub observer: bool,
}

impl Layout {
    /// The features, in order.
    pub fn features(self) -> Vec<Feature> {
        let mut f = self.mode.features();
        if self.actuators {
            f.extend_from_slice(&ACTUATOR_EXTRA);
        }
        if self.residual {
            f.extend_from_slice(&RESIDUAL_EXTRA);
        }
        if self.observer {
            f.extend_from_slice(&OBSERVER_EXTRA);
        }
        f
    }

    /// Length of the observation vector.
    #[allow(clippy::len_without_is_empty)] // a layout, not a container
    pub fn len(self) -> usize {
        let extra = |on: bool, f: &[Feature]| if on { f.len() } else { 0 };
        self.mode.len() + extra(self.actuators, &ACTUATOR_EXTRA) + extra(self.residual, &RESIDUAL_EXTRA) + extra(self.observer, &OBSERVER_EXTRA)
    }
}

/// The extra entries' values: the actuators' `[applied, pending]` and the residual's `[base,
/// own]` actions (already normalized), and the observers' `[dyr, psi_r]` estimates (physical),
/// each where the layout has them.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Extras {
    /// Applied torque and steering, then the dead time's pending mean.
    pub actuators: Option<[[f64; 2]; 2]>,
    /// The base's action for this step, then the agent's own previous action.
    pub residual: Option<[[f64; 2]; 2]>,
    /// The lateral observers' estimates of `dyr` [m] and `psi_r` [rad].
    pub observer: Option<[f64; 2]>,
}

/// Writes `extras` into `out` (the slice after the mode's entries), scaled and clipped like
/// every entry.
pub fn extras_into(extras: &Extras, out: &mut [f32]) {
    let (mut vals, mut n) = ([0.0f64; EXTRA_MAX], 0);
    for [[a, b], [c, d]] in extras.actuators.into_iter().chain(extras.residual) {
        vals[n..n + 4].copy_from_slice(&[a, b, c, d]);
        n += 4;
    }
    if let Some([dyr, psi_r]) = extras.observer {
        vals[n..n + 2].copy_from_slice(&[dyr / OBSERVER_EXTRA[0].scale, psi_r / OBSERVER_EXTRA[1].scale]);
        n += 2;
    }
    for (o, &x) in out.iter_mut().zip(&vals[..n]) {
        *o = if x.is_finite() { x.clamp(-OBS_BOUND, OBS_BOUND) as f32 } else { 0.0 };
    }
}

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

/// Writes the physical values `v` of `mode`'s features into `out[..mode.len()]`, divided by
/// their scales and clipped to `[-OBS_BOUND, OBS_BOUND]` (never NaN).
#[inline]
pub fn scale_into(mode: ObservationMode, v: &[f64; OBS_MAX], out: &mut [f32]) {
    for ((o, &x), f) in out.iter_mut().zip(v).zip(COMMON.iter().chain(mode.extra())) {
        let s = x / f.scale;
        *o = if s.is_finite() { s.clamp(-OBS_BOUND, OBS_BOUND) as f32 } else { 0.0 };
    }
}

/// The physical values of `mode`'s features for a follower in state `truth` that reads `meas`
/// and `est` (its sensors and observers; `"full"` mode reads the truth instead) and acted with
/// `last_action`; `spacing` gives its desired gap.
pub fn values(mode: ObservationMode, spacing: &SpacingPolicy, truth: &Truth, meas: &Measurement, est: &Estimates, last_action: [f64; 2]) -> [f64; OBS_MAX] {
    let mut v = [0.0f64; OBS_MAX];
    let n = COMMON_LEN;
    let (m, e) = match mode {
        ObservationMode::Full => (truth_measurement(truth), Estimates::default()),
        _ => (*meas, *est),
    };
    let gap = -m.dxr;
    v[..n].copy_from_slice(&[gap, gap - spacing.desired_gap(m.vxs), m.dyr, m.psi_r, m.vxl, m.vxs, m.vys, m.rs, last_action[0], last_action[1]]);
    let flag = |b: bool| if b { 1.0 } else { 0.0 };
    let t = truth;
    let extra: &[f64] = match mode {
        ObservationMode::Estimated => &[-e.dxr_dot, e.dyr_dot, e.psi_r_dot, e.yaw_rate_leader, flag(e.converged[0]), flag(e.converged[1]), flag(e.converged[2])],
        ObservationMode::Full => &[-t.rates.dxr, t.rates.dyr, t.rates.psi_r, t.leader_kin.yaw_rate, t.leader_kin.accel, t.leader_kin.yaw_accel],
        ObservationMode::Measured => &[],
    };
    v[n..n + extra.len()].copy_from_slice(extra);
    v
}

/// The measured signals' true values (for the privileged observation).
fn truth_measurement(t: &Truth) -> Measurement {
    let f = &t.follower;
    Measurement { vxl: t.leader_kin.v, vxs: f.vx, psi_s: f.psi, rs: f.r, vys: f.vy, dxr: t.rel.dxr, dyr: t.rel.dyr, psi_r: t.rel.psi_r }
}

/// Unscales an observation of `mode`, checking its length and finiteness.
fn unscale(obs: &[f32], mode: ObservationMode) -> Result<[f64; OBS_MAX]> {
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
pub fn decode_measurement(obs: &[f32], mode: ObservationMode) -> Result<Measurement> {
    Ok(measurement_of(&unscale(obs, mode)?))
}

/// The sensor readings among unscaled entries 0-7.
fn measurement_of(v: &[f64; OBS_MAX]) -> Measurement {
    Measurement { vxl: v[4], vxs: v[5], psi_s: 0.0, rs: v[7], vys: v[6], dxr: -v[0], dyr: v[2], psi_r: v[3] }
}

/// Reads a controller's input back from an `"estimated"` observation (the inverse of
/// [`Task::observe`] in that mode, up to float32 rounding): what a policy acting on the
/// observation alone knows.
pub fn decode_estimated(obs: &[f32], mode: ObservationMode) -> Result<ControllerInput> {
    if mode != ObservationMode::Estimated {
        return Err(inconsistent("", "observation", "the reference controller acts on the \"estimated\" observation"));
    }
    let v = unscale(obs, mode)?;
    let meas = measurement_of(&v);
    let est = Estimates {
        dxr_dot: -v[10],
        dyr_dot: v[11],
        psi_r_dot: v[12],
        yaw_rate_leader: v[13],
        heading_leader: v[3],
        converged: [v[14] > 0.5, v[15] > 0.5, v[16] > 0.5],
    };
    Ok(ControllerInput { meas, est, predecessor_accel: None })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::{Config, Task};

    #[test]
    fn estimated_observation_decodes_to_the_controller_input() {
        let cfg = Config { scenario: crate::leader::ScenarioName::StopAndGo, ..Default::default() };
        let mut task = Task::new(&cfg, 0).unwrap();
        for _ in 0..300 {
            task.step([0.05, -0.02]).unwrap();
        }
        let mut obs = [0f32; OBS_MAX];
        task.observe(&mut obs);
        let back = decode_estimated(&obs, cfg.observation).unwrap();
        let want = task.input();
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-6 * (1.0 + b.abs());
        let (m, w) = (back.meas, want.meas);
        assert!(close(m.vxl, w.vxl) && close(m.vxs, w.vxs) && close(m.rs, w.rs) && close(m.vys, w.vys));
        assert!(close(m.dxr, w.dxr) && close(m.dyr, w.dyr) && close(m.psi_r, w.psi_r));
        let (e, w) = (back.est, want.est);
        assert!(close(e.dxr_dot, w.dxr_dot) && close(e.dyr_dot, w.dyr_dot) && close(e.psi_r_dot, w.psi_r_dot));
        assert!(close(e.yaw_rate_leader, w.yaw_rate_leader) && e.converged == w.converged);
        assert!(decode_estimated(&obs, ObservationMode::Measured).unwrap_err().to_string().contains("estimated"));
        assert!(decode_estimated(&obs[..5], cfg.observation).is_err());
    }

    #[test]
    fn feature_tables_match_lengths() {
        for m in [ObservationMode::Estimated, ObservationMode::Measured, ObservationMode::Full] {
            assert_eq!(m.features().len(), m.len());
        }
        assert_eq!(ObservationMode::Estimated.len(), OBS_MAX);
    }
}
