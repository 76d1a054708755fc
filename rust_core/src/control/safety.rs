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
//!
//! Lane barrier (`safety.lane`, off by default): `h_r = y − (right + margin)` and
//! `h_l = (left − margin) − y` on the front axle's offset `y` across the road, read by the lane
//! camera ([`crate::sensing::lane`]) with the road's drivable edges. Steering reaches `y` through
//! the lateral dynamics, two integrations away (relative degree two), so each is a second-order
//! barrier (an exponential CBF, Nguyen & Sreenath, ACC 2016): `h'' + 2k h' + k² h ≥ 0`, both
//! poles at `−k` (`gain`). With `e` the heading relative to the road, `w = vy + lf r` the front
//! axle's lateral speed, `u = vx cos e − w sin e` its speed along the road and `κ` the road's
//! curvature (so `e' = r − κ u`, to first order in `κ y`), `y' = vx sin e + w cos e` and
//! `y'' = A + B δ` with `A = vx' sin e + u (r − κ u) + (f1 + lf f2) cos e` and
//! `B = (g1 + lf g2) cos e`, from the believed car's linear-tire model (eq. (4)). The two
//! conditions bound the steering to an interval `[lo, hi]` (non-empty while the road is wider
//! than two margins), and the CBF-QP `min (δ − δ_nom)²` is the projection onto it, then the
//! car's steering limits. It assumes the steering acts at once (no steering lag), the curvature
//! constant over the next instants and the tires linear; a lag, the curvature's changes and the
//! tires' saturation are what `margin` must absorb.

use serde::{Deserialize, Serialize};

use crate::error::{Interval, Result, check, join};
use crate::model::vehicle::{Command, VehicleModel, VehicleParams};
use crate::sensing::lane::{LaneCamera, LaneReading};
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
    /// The lane barrier on the steering (none by default).
    pub lane: Option<LaneBarrier>,
}

impl Default for SafetyParams {
    fn default() -> Self {
        Self { min_gap: 2.0, brake_max: 6.0, leader_brake_max: 6.0, friction: 1.0, lag: 0.0, gamma: 1.0, lane: None }
    }
}

/// The lane barrier (`safety.lane.*`): the front axle kept `margin` inside the road's drivable
/// edges, from the lane camera's readings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LaneBarrier {
    /// How far inside the drivable edges the front axle stays [m] (half a car's width: its
    /// body stays on the road).
    pub margin: f64,
    /// The barrier's two poles, `−gain` [1/s]: how fast the car may approach an edge.
    pub gain: f64,
    /// The lane camera's noise.
    pub camera: LaneCamera,
}

impl Default for LaneBarrier {
    fn default() -> Self {
        Self { margin: 1.0, gain: 1.0, camera: LaneCamera::default() }
    }
}

impl LaneBarrier {
    /// Checks the fields (`p` their section's name).
    pub fn validate(&self, p: &str) -> Result<()> {
        check(p, "margin", self.margin, Interval::closed(0.0, 5.0))?;
        check(p, "gain", self.gain, Interval::open_closed(0.0, 20.0))?;
        self.camera.validate(&join(p, "camera"))
    }

    /// The barriers `(h_r, h_l)` [m] at the reading `lane`.
    pub fn barriers(&self, lane: &LaneReading) -> (f64, f64) {
        (lane.offset - (lane.edges.0 + self.margin), (lane.edges.1 - self.margin) - lane.offset)
    }

    /// The steering interval `[lo, hi]` [rad] the two conditions allow, given `y'' = a + b δ`
    /// and the rate `ydot` across the road; `None` where steering does not reach `y''` (at
    /// standstill, or heading across the road). Where the road is narrower than two margins
    /// it steers for the middle.
    pub fn steering_bounds(&self, lane: &LaneReading, ydot: f64, a: f64, b: f64) -> Option<(f64, f64)> {
        if b.abs() < 1e-9 {
            return None;
        }
        let ((hr, hl), k) = (self.barriers(lane), self.gain);
        // y'' >= -2k y' - k² h_r (right) and y'' <= -2k y' + k² h_l (left).
        let (lo, hi) = (-2.0 * k * ydot - k * k * hr, -2.0 * k * ydot + k * k * hl);
        let (lo, hi) = if lo <= hi { (lo, hi) } else { (0.5 * (lo + hi), 0.5 * (lo + hi)) };
        let (lo, hi) = ((lo - a) / b, (hi - a) / b);
        Some(if b > 0.0 { (lo, hi) } else { (hi, lo) })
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
        check(p, "gamma", self.gamma, Interval::open_closed(0.0, 100.0))?;
        self.lane.as_ref().map_or(Ok(()), |l| l.validate(&join(p, "lane")))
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
    /// (gap, both speeds); with the lane barrier, its steering kept to the lane barrier's
    /// interval from the lane camera's reading `lane` (without either, the steering passes).
    pub fn filter(&self, m: &Measurement, lane: Option<&LaneReading>, cmd: Command) -> Filtered {
        let f = self.filter_torque(m, cmd);
        match (self.params.lane, lane) {
            (Some(barrier), Some(lane)) => self.filter_steering(&barrier, m, lane, f),
            _ => f,
        }
    }

    /// The lane barrier on the steering of `f` (its torque filtered already).
    fn filter_steering(&self, barrier: &LaneBarrier, m: &Measurement, lane: &LaneReading, f: Filtered) -> Filtered {
        let p = &self.model.params;
        let (vx, r, (se, ce)) = (m.vxs, m.rs, lane.heading.sin_cos());
        let can = self.model.canonical(vx, m.vys, r);
        let w = m.vys + p.lf * r;
        let along = vx * ce - w * se; // the front axle's speed along the road
        let accel = can.f0 + can.g0 * f.command.torque;
        let a = accel * se + along * (r - lane.curvature * along) + (can.f1 + p.lf * can.f2) * ce;
        let b = (can.g1 + p.lf * can.g2) * ce;
        let Some((lo, hi)) = barrier.steering_bounds(lane, vx * se + w * ce, a, b) else { return f };
        let steering = f.command.steering.max(lo).min(hi).clamp(-p.steering_max, p.steering_max);
        if steering == f.command.steering {
            return f;
        }
        Filtered { command: Command { steering, ..f.command }, active: true, ..f }
    }

    /// The gap barrier on the torque of `cmd`.
    fn filter_torque(&self, m: &Measurement, cmd: Command) -> Filtered {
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
        let far = f.filter(&meas(150.0, 20.0, 20.0), None, full);
        assert!(!far.active && far.command == full);
        let near = f.filter(&meas(15.0, 10.0, 20.0), None, full);
        assert!(near.active && near.command.torque < 0.0 && near.command.steering == 0.05, "{near:?}");
        // A command already below the bound is left alone.
        let brake = Command { torque: v.torque_min, steering: 0.0 };
        assert!(!f.filter(&meas(15.0, 10.0, 20.0), None, brake).active);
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
