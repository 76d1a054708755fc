//! Actuators between a command and the plant: a pure dead time, then a first-order lag of the
//! torque and of the steering, and a limit on the steering's rate. All default to the paper's
//! ideal actuators (the command reaches the plant at once), which skip this module entirely.
//!
//! Per physics step of length `dt`, with `u` the command as it leaves the dead time:
//! `T += (1 - exp(-dt / tau_T)) (u_T - T)` (exact for `u` held over the step; `tau = 0` passes
//! `u` through), and likewise for the steering, whose change is then clamped to
//! `steering_rate_max * dt`. The plant sees the updated values over the step.

use serde::{Deserialize, Serialize};

use crate::model::delay::DelayLine;
use crate::error::{Interval, Result, check};
use crate::model::lanes::Real;
use crate::model::vehicle::Command;

/// One physics step of the lags (and the steering's rate limit) in every lane from `applied`
/// towards `u`: `T += g (u - T)`, and the steering's change clamped to `step_max` (infinite:
/// unlimited).
#[cfg_attr(not(debug_assertions), inline(always))]
pub fn lag<L: Real>(applied: &Command<L>, u: &Command<L>, gain: &Command<L>, step_max: L) -> Command<L> {
    let torque = applied.torque + gain.torque * (u.torque - applied.torque);
    let step = gain.steering * (u.steering - applied.steering);
    Command { torque, steering: applied.steering + step.clamp(-step_max, step_max) }
}

/// Longest dead time or sensor delay accepted [s].
pub const MAX_DELAY: f64 = 1.0;

/// The actuators' dynamics. Defaults: ideal (the paper's).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActuatorParams {
    /// Time constant of the first-order lag of the composite torque [s] (0: none; 0.1-0.5 s in
    /// the ACC literature, 0.5 s in SUMO's platooning model).
    pub torque_lag: f64,
    /// Time constant of the first-order lag of the steering angle [s] (0: none; about 0.1 s).
    pub steering_lag: f64,
    /// Largest steering rate [rad/s]; `None`: unlimited.
    pub steering_rate_max: Option<f64>,
    /// Pure dead time of both commands [s] (transport delay before the lags).
    pub dead_time: f64,
    /// Whether the agent observes the actuators' state (four entries after the mode's: the
    /// applied torque and steering, and the mean of what the dead time still holds).
    #[serde(deserialize_with = "crate::error::strict_bool")]
    pub observed: bool,
}

impl ActuatorParams {
    /// Checks the fields.
    pub fn validate(&self, p: &str) -> Result<()> {
        check(p, "torque_lag", self.torque_lag, LAG_RANGE)?;
        check(p, "steering_lag", self.steering_lag, LAG_RANGE)?;
        if let Some(rate) = self.steering_rate_max {
            check(p, "steering_rate_max", rate, Interval::open_closed(0.0, 100.0))?;
        }
        check(p, "dead_time", self.dead_time, Interval::closed(0.0, MAX_DELAY))
    }

    /// Whether commands reach the plant unchanged (the paper's case).
    pub fn is_ideal(&self) -> bool {
        self.torque_lag == 0.0 && self.steering_lag == 0.0 && self.steering_rate_max.is_none() && self.dead_time == 0.0
    }
}

/// The range of the lags' time constants [s].
pub const LAG_RANGE: Interval = Interval::closed(0.0, 5.0);

/// The actuators of one car: the dead time's history and the lagged outputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Actuators {
    /// What reaches the plant now.
    pub applied: Command,
    dead_time: DelayLine<Command>,
    /// `1 - exp(-dt / tau)` of the torque and the steering lags.
    gain: (f64, f64),
    /// Largest steering change per physics step [rad], if limited.
    steering_step_max: Option<f64>,
}

impl Actuators {
    /// Actuators at rest (no torque, straight wheels) stepped every `dt` seconds.
    pub fn new(p: &ActuatorParams, dt: f64) -> Self {
        let gain = |tau: f64| if tau > 0.0 { -(-dt / tau).exp_m1() } else { 1.0 };
        Self {
            applied: Command::default(),
            dead_time: DelayLine::new(DelayLine::<Command>::steps(p.dead_time, 1.0 / dt), Command::default()),
            gain: (gain(p.torque_lag), gain(p.steering_lag)),
            steering_step_max: p.steering_rate_max.map(|r| r * dt),
        }
    }

    /// One physics step under the command `cmd`; returns what the plant sees over the step.
    #[inline]
    pub fn update(&mut self, cmd: Command) -> Command {
        let u = self.dead_time.push(cmd);
        let gain = Command { torque: self.gain.0, steering: self.gain.1 };
        self.applied = lag(&self.applied, &u, &gain, self.steering_step_max.unwrap_or(f64::INFINITY));
        self.applied
    }

    /// `1 - exp(-dt / tau)` of the torque and the steering lags.
    pub fn gain(&self) -> (f64, f64) {
        self.gain
    }

    /// Largest steering change per physics step [rad], if limited.
    pub fn steering_step_max(&self) -> Option<f64> {
        self.steering_step_max
    }

    /// Whether the commands pass a dead time.
    pub fn has_dead_time(&self) -> bool {
        self.dead_time.len() > 0
    }

    /// The mean of the commands still in the dead time (`None` without one): what is yet to
    /// reach the lags.
    pub fn pending_mean(&self) -> Option<Command> {
        let n = self.dead_time.len();
        (n > 0).then(|| {
            let (t, s) = self.dead_time.pending().fold((0.0, 0.0), |(t, s), c| (t + c.torque, s + c.steering));
            Command { torque: t / n as f64, steering: s / n as f64 }
        })
    }

    /// One physics step of the dead time alone: `cmd` enters it, the command that leaves it is
    /// returned (the lags run elsewhere, see [`Actuators::update`]).
    #[inline]
    pub fn delay(&mut self, cmd: Command) -> Command {
        self.dead_time.push(cmd)
    }

    /// Brings the dead time's slots of the next `steps` physics steps into the cache
    /// ([`DelayLine::prefetch`]).
    #[inline]
    pub fn prefetch(&self, steps: usize) {
        self.dead_time.prefetch(steps);
    }

    /// Checks a restored state.
    pub fn validate(&self) -> Result<()> {
        self.dead_time.validate("actuators.dead_time")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1e-3;

    fn cmd(torque: f64, steering: f64) -> Command {
        Command { torque, steering }
    }

    #[test]
    fn a_first_order_lag_reaches_63_percent_after_one_time_constant() {
        let mut a = Actuators::new(&ActuatorParams { torque_lag: 0.3, ..Default::default() }, DT);
        let mut out = Command::default();
        for _ in 0..300 {
            out = a.update(cmd(1000.0, 0.1));
        }
        assert!((out.torque - 1000.0 * (1.0 - (-1.0f64).exp())).abs() < 1e-6, "{}", out.torque);
        assert_eq!(out.steering, 0.1, "the steering has no lag");
    }

    #[test]
    fn dead_time_delays_by_whole_physics_steps() {
        let mut a = Actuators::new(&ActuatorParams { dead_time: 0.05, ..Default::default() }, DT);
        let seen: Vec<f64> = (0..60).map(|_| a.update(cmd(500.0, 0.0)).torque).collect();
        assert!(seen[..50].iter().all(|&t| t == 0.0) && seen[50..].iter().all(|&t| t == 500.0));
    }

    #[test]
    fn steering_rate_is_limited() {
        let mut a = Actuators::new(&ActuatorParams { steering_rate_max: Some(0.5), ..Default::default() }, DT);
        for k in 1..=100 {
            let s = a.update(cmd(0.0, 0.3)).steering;
            assert!((s - (0.5 * DT * k as f64).min(0.3)).abs() < 1e-12);
        }
        for _ in 0..600 {
            a.update(cmd(0.0, 0.3));
        }
        assert_eq!(a.applied.steering, 0.3);
    }

    #[test]
    fn validation() {
        let e = ActuatorParams { torque_lag: -0.1, ..Default::default() }.validate("actuators").unwrap_err();
        assert!(e.to_string().contains("actuators.torque_lag = -0.1") && e.to_string().contains("[0, 5]"));
        let e = ActuatorParams { dead_time: 1.5, ..Default::default() }.validate("actuators").unwrap_err();
        assert!(e.to_string().contains("actuators.dead_time = 1.5") && e.to_string().contains("[0, 1]"));
        assert!(ActuatorParams::default().is_ideal());
        assert!(!ActuatorParams { steering_rate_max: Some(1.0), ..Default::default() }.is_ideal());
    }
}
