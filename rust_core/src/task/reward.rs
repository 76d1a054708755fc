//! The reward: one second of driving earns at most 1, minus a weighted, capped quadratic cost
//! on each thing a good follower keeps small; a failure ends the episode with a penalty.
//!
//! `r = dt * (alive - sum_i w_i min((x_i / s_i)^2, 1)) - penalty`, with `dt` the control step,
//! so returns are in "seconds of good driving" whatever the control rate. With the default
//! weights summing to 1, every step earns between 0 and `dt`: ending an episode early never
//! pays.

use serde::{Deserialize, Serialize};

use crate::control::spacing::SpacingPolicy;
use crate::error::{Interval, Result, check};
use crate::sim::Truth;
use crate::sim::platoon::StringScope;
use crate::task::termination::TerminationReason;

/// Weights `w_i`, scales `s_i` and penalties of the reward.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardParams {
    /// Reward per second of driving before costs.
    pub alive: f64,
    /// Weight of the spacing error (gap minus desired gap).
    pub spacing: f64,
    /// Scale of the spacing error [m].
    pub spacing_scale: f64,
    /// Weight of the lateral offset `dyr`.
    pub lateral: f64,
    /// Scale of the lateral offset [m].
    pub lateral_scale: f64,
    /// Weight of the relative heading `psi_r`.
    pub heading: f64,
    /// Scale of the relative heading [rad].
    pub heading_scale: f64,
    /// Weight of the longitudinal acceleration.
    pub accel: f64,
    /// Scale of the acceleration [m/s^2].
    pub accel_scale: f64,
    /// Weight of the longitudinal jerk.
    pub jerk: f64,
    /// Scale of the jerk [m/s^3].
    pub jerk_scale: f64,
    /// Weight of the steering rate.
    pub steering_rate: f64,
    /// Scale of the steering rate [rad/s].
    pub steering_rate_scale: f64,
    /// Penalty on a collision (gap <= `termination.collision_gap`).
    pub collision_penalty: f64,
    /// Penalty on every other failure: off the road, spin-out, lost leader, non-finite state.
    pub failure_penalty: f64,
}

impl Default for RewardParams {
    fn default() -> Self {
        Self {
            alive: 1.0,
            spacing: 0.4,
            spacing_scale: 5.0,
            lateral: 0.25,
            lateral_scale: 1.0,
            heading: 0.1,
            heading_scale: 0.1,
            accel: 0.1,
            accel_scale: 2.0,
            jerk: 0.05,
            jerk_scale: 5.0,
            steering_rate: 0.1,
            steering_rate_scale: 0.1,
            collision_penalty: 20.0,
            failure_penalty: 10.0,
        }
    }
}

impl RewardParams {
    /// Checks the fields.
    pub fn validate(&self, p: &str) -> Result<()> {
        check(p, "alive", self.alive, Interval::closed(-1e3, 1e3))?;
        for (name, w, scale_name, s) in self.terms() {
            check(p, name, w, Interval::closed(0.0, 1e3))?;
            check(p, scale_name, s, Interval::POSITIVE)?;
        }
        check(p, "collision_penalty", self.collision_penalty, Interval::closed(0.0, 1e6))?;
        check(p, "failure_penalty", self.failure_penalty, Interval::closed(0.0, 1e6))
    }

    fn terms(&self) -> [(&'static str, f64, &'static str, f64); 6] {
        [
            ("spacing", self.spacing, "spacing_scale", self.spacing_scale),
            ("lateral", self.lateral, "lateral_scale", self.lateral_scale),
            ("heading", self.heading, "heading_scale", self.heading_scale),
            ("accel", self.accel, "accel_scale", self.accel_scale),
            ("jerk", self.jerk, "jerk_scale", self.jerk_scale),
            ("steering_rate", self.steering_rate, "steering_rate_scale", self.steering_rate_scale),
        ]
    }

    /// The reward of one control step of length `dt`, term by term.
    pub fn evaluate(&self, x: &RewardInputs, dt: f64, penalty: f64) -> RewardTerms {
        let values = [x.spacing_error, x.lateral_offset, x.relative_heading, x.accel, x.jerk, x.steering_rate];
        let mut cost = [0.0; 6];
        for (c, ((_, w, _, s), v)) in cost.iter_mut().zip(self.terms().into_iter().zip(values)) {
            *c = -dt * w * (v / s).powi(2).min(1.0);
        }
        let [spacing, lateral, heading, accel, jerk, steering_rate] = cost;
        RewardTerms { alive: dt * self.alive, spacing, lateral, heading, accel, jerk, steering_rate, penalty: -penalty, string: 0.0 }
    }
}

/// The reward terms of a control step of length `dt` that ended in `truth` (the step's jerk and
/// steering rate beside it), with the penalty of `reason` if it ended the episode; `spacing`
/// gives the desired gap.
pub fn step_terms(r: &RewardParams, spacing: &SpacingPolicy, truth: &Truth, reason: Option<TerminationReason>, jerk: f64, steering_rate: f64, dt: f64) -> RewardTerms {
    let penalty = match reason {
        None => 0.0,
        Some(TerminationReason::Collision) => r.collision_penalty,
        Some(_) => r.failure_penalty,
    };
    if reason == Some(TerminationReason::NonFinite) {
        // Nothing of a non-finite state may leak into the reward.
        return RewardTerms { penalty: -penalty, ..Default::default() };
    }
    let inputs = RewardInputs {
        spacing_error: truth.gap() - spacing.desired_gap(truth.follower.vx),
        lateral_offset: truth.rel.dyr,
        relative_heading: truth.rel.psi_r,
        accel: truth.accel,
        jerk,
        steering_rate,
    };
    r.evaluate(&inputs, dt, penalty)
}

/// A platoon's string term of each follower's reward (`out[i]`): `-dt w` times the mean capped
/// spacing cost of the followers behind it (`StringScope::Behind`) or of all of them, in truths
/// `truths`.
pub fn string_terms(r: &RewardParams, spacing: &SpacingPolicy, w: f64, scope: StringScope, truths: &[Truth], dt: f64, out: &mut [f64]) {
    let n = truths.len();
    let cost = |t: &Truth| (((t.gap() - spacing.desired_gap(t.follower.vx)) / r.spacing_scale).powi(2)).min(1.0);
    let all: f64 = truths.iter().map(cost).sum();
    let mut behind = all;
    for (i, t) in truths.iter().enumerate() {
        behind -= cost(t);
        let mean = match scope {
            StringScope::All => all / n as f64,
            StringScope::Behind if i + 1 < n => behind / (n - i - 1) as f64,
            StringScope::Behind => 0.0,
        };
        out[i] = -dt * w * mean;
    }
}

/// The quantities the reward weighs, in SI units.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RewardInputs {
    /// Gap minus desired gap [m].
    pub spacing_error: f64,
    /// `dyr` [m].
    pub lateral_offset: f64,
    /// `psi_r` [rad].
    pub relative_heading: f64,
    /// Longitudinal acceleration [m/s^2].
    pub accel: f64,
    /// Longitudinal jerk [m/s^3].
    pub jerk: f64,
    /// Steering rate [rad/s].
    pub steering_rate: f64,
}

/// One step's reward split into its terms (costs and penalty are negative); they add up to the
/// reward.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RewardTerms {
    /// `dt * alive`.
    pub alive: f64,
    /// Spacing-error cost.
    pub spacing: f64,
    /// Lateral-offset cost.
    pub lateral: f64,
    /// Relative-heading cost.
    pub heading: f64,
    /// Acceleration cost.
    pub accel: f64,
    /// Jerk cost.
    pub jerk: f64,
    /// Steering-rate cost.
    pub steering_rate: f64,
    /// Termination penalty.
    pub penalty: f64,
    /// A platoon's string term: the spacing costs of the followers behind (or all), weighted by
    /// `platoon.string_weight` (0 for the pair).
    pub string: f64,
}

impl RewardTerms {
    /// Names, in the order of [`RewardTerms::values`].
    pub const NAMES: [&'static str; 9] = ["alive", "spacing", "lateral", "heading", "accel", "jerk", "steering_rate", "penalty", "string"];

    /// The terms in the order of [`RewardTerms::NAMES`].
    pub fn values(&self) -> [f64; 9] {
        [self.alive, self.spacing, self.lateral, self.heading, self.accel, self.jerk, self.steering_rate, self.penalty, self.string]
    }

    /// The reward: the sum of the terms.
    pub fn total(&self) -> f64 {
        self.values().iter().sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perfect_driving_earns_dt_and_costs_are_capped() {
        let p = RewardParams::default();
        let t = p.evaluate(&RewardInputs::default(), 0.01, 0.0);
        assert_eq!(t.total(), 0.01);
        // 5 m spacing error = one scale: the full spacing weight.
        let t = p.evaluate(&RewardInputs { spacing_error: -5.0, ..Default::default() }, 0.01, 0.0);
        assert!((t.spacing + 0.01 * 0.4).abs() < 1e-15);
        let huge = RewardInputs { spacing_error: 1e6, lateral_offset: 1e6, relative_heading: 9.0, accel: 1e3, jerk: 1e6, steering_rate: 1e3 };
        let t = p.evaluate(&huge, 0.01, 0.0);
        assert!(t.total().abs() < 1e-15, "the default weights sum to 1: the worst step earns 0, got {}", t.total());
        let t = p.evaluate(&RewardInputs::default(), 0.01, p.collision_penalty);
        assert_eq!(t.penalty, -20.0);
    }

    #[test]
    fn terms_add_up() {
        let p = RewardParams::default();
        let x = RewardInputs { spacing_error: 1.0, lateral_offset: 0.2, relative_heading: 0.01, accel: 0.5, jerk: 1.0, steering_rate: 0.02 };
        let t = p.evaluate(&x, 0.01, 0.0);
        let by_hand = 0.01 * (1.0 - 0.4 * 0.04 - 0.25 * 0.04 - 0.1 * 0.01 - 0.1 * 0.0625 - 0.05 * 0.04 - 0.1 * 0.04);
        assert!((t.total() - by_hand).abs() < 1e-15);
    }

    #[test]
    fn validation() {
        let p = RewardParams { jerk_scale: 0.0, ..Default::default() };
        assert!(p.validate("reward").unwrap_err().to_string().contains("reward.jerk_scale = 0"));
    }
}
