//! Textbook baselines beside the paper's controller, acting on the sensors alone: the
//! Intelligent Driver Model (Treiber et al. 2000) with highway-env's parameters, or a
//! constant-time-headway PD law (Rajamani, *Vehicle Dynamics and Control*, ch. 7), each with
//! pure-pursuit steering towards the leader's rear axle. They show what the sliding-mode
//! controller and its observers buy.

use serde::{Deserialize, Serialize};

use crate::error::{Interval, Result, check};
use crate::sensing::sensors::Measurement;
use crate::control::spacing::SpacingPolicy;
use crate::model::vehicle::{Command, VehicleModel, VehicleParams};

/// The Intelligent Driver Model. Defaults: highway-env's `IDMVehicle`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IdmParams {
    /// Desired speed on a free road `v0` [m/s].
    pub desired_speed: f64,
    /// Comfortable acceleration `a` [m/s^2] (highway-env `COMFORT_ACC_MAX`).
    pub accel: f64,
    /// Comfortable deceleration `b` [m/s^2] (highway-env `-COMFORT_ACC_MIN`).
    pub decel: f64,
    /// Desired time gap `T` [s] (highway-env `TIME_WANTED`).
    pub time_gap: f64,
    /// Jam distance `s0`, centre to centre as in highway-env [m] (`DISTANCE_WANTED`: 5 m plus
    /// a 5 m car length).
    pub jam_distance: f64,
    /// Exponent `delta` of the free-road term.
    pub delta: f64,
    /// Largest acceleration magnitude commanded [m/s^2] (highway-env `ACC_MAX`).
    pub accel_limit: f64,
}

impl Default for IdmParams {
    fn default() -> Self {
        Self { desired_speed: 30.0, accel: 3.0, decel: 5.0, time_gap: 1.5, jam_distance: 10.0, delta: 4.0, accel_limit: 6.0 }
    }
}

/// The constant-time-headway PD law `a = ((vxl - vxs) + lambda e) / h` on the task's spacing
/// policy, `e` the spacing error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HeadwayPdParams {
    /// Convergence rate `lambda` of the spacing error [1/s].
    pub lambda: f64,
    /// Most negative acceleration commanded [m/s^2].
    pub accel_min: f64,
    /// Largest acceleration commanded [m/s^2].
    pub accel_max: f64,
}

impl Default for HeadwayPdParams {
    fn default() -> Self {
        Self { lambda: 0.4, accel_min: -3.0, accel_max: 2.0 }
    }
}

/// Which longitudinal law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Longitudinal {
    /// The Intelligent Driver Model.
    Idm(IdmParams),
    /// Constant time headway PD on `spacing`.
    HeadwayPd(HeadwayPdParams, SpacingPolicy),
}

impl Longitudinal {
    /// Checks the law's parameters (`idm.*` or `pd.*`, and the spacing policy).
    pub fn validate(&self) -> Result<()> {
        match self {
            Self::Idm(p) => {
                let q = "idm";
                check(q, "desired_speed", p.desired_speed, Interval::open_closed(0.0, 100.0))?;
                check(q, "accel", p.accel, Interval::open_closed(0.0, 20.0))?;
                check(q, "decel", p.decel, Interval::open_closed(0.0, 20.0))?;
                check(q, "time_gap", p.time_gap, Interval::closed(0.0, 10.0))?;
                check(q, "jam_distance", p.jam_distance, Interval::closed(0.0, 100.0))?;
                check(q, "delta", p.delta, Interval::open_closed(0.0, 20.0))?;
                check(q, "accel_limit", p.accel_limit, Interval::open_closed(0.0, 50.0))
            }
            Self::HeadwayPd(p, s) => {
                check("pd", "lambda", p.lambda, Interval::open_closed(0.0, 100.0))?;
                check("pd", "accel_min", p.accel_min, Interval::closed_open(-50.0, 0.0))?;
                check("pd", "accel_max", p.accel_max, Interval::open_closed(0.0, 50.0))?;
                s.validate("spacing")
            }
        }
    }
}

/// A classical controller: a longitudinal law and pure pursuit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClassicalController {
    law: Longitudinal,
    model: VehicleModel,
}

impl ClassicalController {
    /// A controller for a car with parameters `vehicle`.
    pub fn new(law: Longitudinal, vehicle: &VehicleParams) -> Result<Self> {
        law.validate()?;
        vehicle.validate("vehicle")?;
        Ok(Self::from_valid(law, vehicle))
    }

    /// [`ClassicalController::new`] for parameters validated already.
    pub fn from_valid(law: Longitudinal, vehicle: &VehicleParams) -> Self {
        Self { law, model: VehicleModel::new(vehicle) }
    }

    /// The acceleration the longitudinal law asks for [m/s^2].
    pub fn acceleration(&self, m: &Measurement) -> f64 {
        let p = &self.model.params;
        let gap = -m.dxr;
        match self.law {
            Longitudinal::Idm(q) => {
                // highway-env measures centre to centre; S and Q are lf and lr from the centres.
                let d = (gap + p.lf + p.lr).max(1e-3);
                let dv = m.vxs - m.vxl;
                let v = m.vxs.max(0.0);
                let desired = q.jam_distance + v * q.time_gap + v * dv / (2.0 * (q.accel * q.decel).sqrt());
                let a = q.accel * (1.0 - (v / q.desired_speed).powf(q.delta)) - q.accel * (desired / d).powi(2);
                a.clamp(-q.accel_limit, q.accel_limit)
            }
            Longitudinal::HeadwayPd(q, s) => {
                let e = gap - s.desired_gap(m.vxs);
                (((m.vxl - m.vxs) + q.lambda * e) / s.time_headway).clamp(q.accel_min, q.accel_max)
            }
        }
    }

    /// Pure pursuit from the rear axle towards the leader's rear axle Q:
    /// `delta = atan(2 L sin(alpha) / l_d)`.
    pub fn steering(&self, m: &Measurement) -> f64 {
        let p = &self.model.params;
        // Q - S in the leader's frame is (-dxr, -dyr); the follower's frame is turned by -psi_r.
        let (s, c) = m.psi_r.sin_cos();
        let (qx, qy) = (-m.dxr, -m.dyr);
        let (x, y) = (c * qx - s * qy + p.wheelbase(), s * qx + c * qy);
        let ld2 = x * x + y * y;
        if ld2 < 1e-6 {
            return 0.0;
        }
        (2.0 * p.wheelbase() * y / ld2).atan().clamp(-p.steering_max, p.steering_max)
    }

    /// The command for one control step.
    pub fn step(&self, m: &Measurement) -> Command {
        let p = &self.model.params;
        let c = self.model.canonical(m.vxs, m.vys, m.rs);
        let torque = ((self.acceleration(m) - c.f0) / c.g0).clamp(p.torque_min, p.torque_max);
        Command { torque, steering: self.steering(m) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meas(gap: f64, vxl: f64, vxs: f64, dyr: f64) -> Measurement {
        Measurement { vxl, vxs, dxr: -gap, dyr, ..Default::default() }
    }

    #[test]
    fn idm_by_hand() {
        let v = VehicleParams::default();
        let c = ClassicalController::new(Longitudinal::Idm(IdmParams::default()), &v).unwrap();
        // 20 m/s behind a 20 m/s leader, centre distance 40 m: desired 10 + 30 = 40 m.
        let a = c.acceleration(&meas(40.0 - 2.7, 20.0, 20.0, 0.0));
        let by_hand = 3.0 * (1.0 - (20.0f64 / 30.0).powi(4)) - 3.0;
        assert!((a - by_hand).abs() < 1e-12);
        // Closing fast at a short distance: full braking, clipped at ACC_MAX.
        assert_eq!(c.acceleration(&meas(5.0, 0.0, 20.0, 0.0)), -6.0);
    }

    #[test]
    fn headway_pd_by_hand() {
        let v = VehicleParams::default();
        let c = ClassicalController::new(Longitudinal::HeadwayPd(HeadwayPdParams::default(), SpacingPolicy::default()), &v).unwrap();
        // Desired 2 + 2*20 = 42 m; 2 m too far, opening at 1 m/s: (1 + 0.4*2)/2.
        assert!((c.acceleration(&meas(44.0, 21.0, 20.0, 0.0)) - 0.9).abs() < 1e-12);
        assert_eq!(c.acceleration(&meas(10.0, 10.0, 30.0, 0.0)), -3.0);
    }

    #[test]
    fn pure_pursuit_steers_towards_the_leader() {
        let v = VehicleParams::default();
        let c = ClassicalController::new(Longitudinal::Idm(IdmParams::default()), &v).unwrap();
        assert_eq!(c.steering(&meas(30.0, 20.0, 20.0, 0.0)), 0.0);
        // The follower is 1 m left of the leader: steer right.
        assert!(c.steering(&meas(30.0, 20.0, 20.0, 1.0)) < 0.0);
        // Small-angle check: delta ~ 2 L y / ld^2 with y = -1, ld = 30 + 2.7.
        let d = c.steering(&meas(30.0, 20.0, 20.0, 1.0));
        assert!((d - (-2.0 * 2.7 / (32.7f64.powi(2) + 1.0)).atan()).abs() < 1e-12);
    }

    #[test]
    fn bad_parameters_are_rejected() {
        let p = IdmParams { time_gap: -1.0, ..Default::default() };
        let e = ClassicalController::new(Longitudinal::Idm(p), &VehicleParams::default()).unwrap_err();
        assert!(e.to_string().contains("idm.time_gap = -1"));
    }
}
