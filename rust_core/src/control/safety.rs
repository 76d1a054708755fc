//! A control-barrier safety filter in the style of Ames, Grizzle & Tabuada ("Control barrier
//! function based quadratic programs with application to adaptive cruise control", CDC 2014):
//! the smallest change of any policy's longitudinal command that keeps a barrier on the gap
//! non-negative under the filter's model of the pair.
//!
//! Barrier: `h = gap − d_min − v_f τ − v_f² / (2 b) + v_l² / (2 b_l)`: the room left between
//! where the follower stops (covering `v_f τ` while its believed lag `τ` answers, then braking at
//! `b = min(brake_max, μ g)`, the road's friction as the filter believes it) and where the leader
//! stops braking at its hardest, `b_l` (`leader_brake_max`, within the same friction). While the
//! leader brakes no harder than `b_l` its stopping point never moves back, so with `a_l = −b_l`
//! as the worst case, `h' ≥ −(v_f + a (τ + v_f / b))` for the follower's acceleration `a`, and
//! the condition `h' ≥ −γ h` holds for every leader if `a ≤ (γ h − v_f) / (τ + v_f / b)`. The
//! CBF-QP `min (a − a_nom)²` under that one linear constraint has the closed form
//! `a = min(a_nom, bound)`, kept at or above `−b` (no harder braking than the road gives); at
//! standstill without lag the bound does not involve `a` and the command passes.

use serde::{Deserialize, Serialize};

use crate::error::{Interval, Result, check};
use crate::model::vehicle::{Command, VehicleModel, VehicleParams};
use crate::sensing::sensors::Measurement;

/// Gravity [m/s^2].
const G: f64 = 9.81;

/// The filter's barrier and model (`safety.*`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SafetyParams {
    /// Gap the barrier keeps at standstill [m].
    pub min_gap: f64,
    /// Hardest braking the car can do [m/s^2] (positive).
    pub brake_max: f64,
    /// Hardest braking it assumes of the leader [m/s^2] (positive; within the same friction).
    pub leader_brake_max: f64,
    /// The road's friction coefficient the filter believes.
    pub friction: f64,
    /// The powertrain lag the filter believes [s] (0: none).
    pub lag: f64,
    /// Class-K gain `γ` of the barrier condition [1/s]: how fast `h` may shrink towards 0.
    pub gamma: f64,
}

impl Default for SafetyParams {
    fn default() -> Self {
        Self { min_gap: 2.0, brake_max: 6.0, leader_brake_max: 6.0, friction: 1.0, lag: 0.0, gamma: 1.0 }
    }
}

impl SafetyParams {
    /// Checks the fields (`p` their section's name).
    pub fn validate(&self, p: &str) -> Result<()> {
        check(p, "min_gap", self.min_gap, Interval::closed(0.0, 100.0))?;
        check(p, "brake_max", self.brake_max, Interval::open_closed(0.0, 20.0))?;
        check(p, "leader_brake_max", self.leader_brake_max, Interval::open_closed(0.0, 20.0))?;
        check(p, "friction", self.friction, Interval::open_closed(0.0, 2.0))?;
        check(p, "lag", self.lag, Interval::closed(0.0, 5.0))?;
        check(p, "gamma", self.gamma, Interval::open_closed(0.0, 100.0))
    }

    /// The follower's and the leader's braking the barrier assumes [m/s^2].
    pub fn braking(&self) -> (f64, f64) {
        let mu_g = self.friction * G;
        (self.brake_max.min(mu_g), self.leader_brake_max.min(mu_g))
    }

    /// The barrier `h` [m] at gap `gap`, follower speed `vf`, leader speed `vl`.
    pub fn barrier(&self, gap: f64, vf: f64, vl: f64) -> f64 {
        let ((b, bl), vf, vl) = (self.braking(), vf.max(0.0), vl.max(0.0));
        gap - self.min_gap - vf * self.lag - vf * vf / (2.0 * b) + vl * vl / (2.0 * bl)
    }

    /// The largest acceleration the barrier condition allows [m/s^2] (`+inf` when it does not
    /// involve the acceleration).
    pub fn accel_bound(&self, gap: f64, vf: f64, vl: f64) -> f64 {
        let vf = vf.max(0.0);
        let gain = self.lag + vf / self.braking().0;
        if gain <= 0.0 { f64::INFINITY } else { (self.gamma * self.barrier(gap, vf, vl) - vf) / gain }
    }
}

/// What the filter did to one command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Filtered {
    /// The command sent on.
    pub command: Command,
    /// Whether it changed the command.
    pub active: bool,
    /// The barrier `h` before the command [m].
    pub barrier: f64,
}

/// The filter on the car it believes it drives.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyFilter {
    params: SafetyParams,
    model: VehicleModel,
}

impl SafetyFilter {
    /// The filter with `params` on the car `believed`.
    pub fn new(params: SafetyParams, believed: &VehicleParams) -> Result<Self> {
        params.validate("safety")?;
        Ok(Self { params, model: VehicleModel::new(believed) })
    }

    /// The parameters.
    pub fn params(&self) -> &SafetyParams {
        &self.params
    }

    /// `cmd` with its torque lowered, if need be, to the barrier's bound, from the sensors `m`
    /// (gap, both speeds). The steering passes unchanged.
    pub fn filter(&self, m: &Measurement, cmd: Command) -> Filtered {
        let p = &self.model.params;
        let (gap, vf, vl) = (-m.dxr, m.vxs, m.vxl);
        let can = self.model.canonical(vf, m.vys, m.rs);
        let cmd = p.saturate(cmd);
        let wanted = can.f0 + can.g0 * cmd.torque;
        let bound = self.params.accel_bound(gap, vf, vl).max(-self.params.braking().0);
        let barrier = self.params.barrier(gap, vf, vl);
        if wanted <= bound {
            return Filtered { command: cmd, active: false, barrier };
        }
        let torque = ((bound - can.f0) / can.g0).clamp(p.torque_min, p.torque_max);
        Filtered { command: Command { torque, ..cmd }, active: torque < cmd.torque, barrier }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meas(gap: f64, vl: f64, vf: f64) -> Measurement {
        Measurement { vxl: vl, vxs: vf, dxr: -gap, ..Default::default() }
    }

    #[test]
    fn the_barrier_by_hand() {
        let p = SafetyParams { lag: 0.3, ..Default::default() };
        // 40 m behind, 25 m/s against 15: 40 - 2 - 7.5 - 625/12 + 225/12.
        assert!((p.barrier(40.0, 25.0, 15.0) - (40.0 - 2.0 - 7.5 - 400.0 / 12.0)).abs() < 1e-12);
        // At the bound, the worst-case h' (the leader braking at its hardest) is -gamma h.
        let a = p.accel_bound(40.0, 25.0, 15.0);
        let hdot = -(25.0 + a * (0.3 + 25.0 / 6.0));
        assert!((hdot + p.barrier(40.0, 25.0, 15.0)).abs() < 1e-9);
    }

    #[test]
    fn full_drive_is_cut_when_closing_and_passes_when_far() {
        let v = VehicleParams::default();
        let f = SafetyFilter::new(SafetyParams::default(), &v).unwrap();
        let full = Command { torque: v.torque_max, steering: 0.05 };
        let far = f.filter(&meas(150.0, 20.0, 20.0), full);
        assert!(!far.active && far.command == full);
        let near = f.filter(&meas(15.0, 10.0, 20.0), full);
        assert!(near.active && near.command.torque < 0.0 && near.command.steering == 0.05, "{near:?}");
        // A command already below the bound is left alone.
        let brake = Command { torque: v.torque_min, steering: 0.0 };
        assert!(!f.filter(&meas(15.0, 10.0, 20.0), brake).active);
    }

    #[test]
    fn along_the_filtered_command_the_barrier_stays_non_negative_whatever_the_leader_does() {
        // Point-mass pair; the follower floors it from h > 0 behind a leader that cruises, then
        // brakes at its hardest to a stop, then pulls away.
        let p = SafetyParams::default();
        let (mut gap, mut vf, mut vl, dt) = (60.0, 30.0, 20.0, 0.001);
        assert!(p.barrier(gap, vf, vl) > 0.0);
        let mut min_gap = f64::INFINITY;
        for k in 0..30_000 {
            let al = match k { 0..5_000 => 0.0, 5_000..15_000 => -6.0, _ => 2.0 };
            let a = 2.0f64.min(p.accel_bound(gap, vf, vl)).max(-p.braking().0);
            vf = (vf + a * dt).max(0.0);
            vl = (vl + al * dt).max(0.0);
            gap += (vl - vf) * dt;
            min_gap = min_gap.min(gap);
            assert!(p.barrier(gap, vf, vl) > -1e-2, "h = {} at step {k}: gap {gap}, vf {vf}, vl {vl}", p.barrier(gap, vf, vl));
        }
        assert!(min_gap >= p.min_gap - 1e-2, "{min_gap}");
    }

    #[test]
    fn bad_parameters_name_the_field() {
        let e = SafetyFilter::new(SafetyParams { gamma: 0.0, ..Default::default() }, &VehicleParams::default()).unwrap_err();
        assert!(e.to_string().contains("safety.gamma = 0"), "{e}");
    }
}
