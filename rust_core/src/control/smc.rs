//! The reference controller: second-order sliding mode with the twisting algorithm (paper
//! sec. IV, as restated in MODEL.md).
//!
//! Sliding variables: `S_long = dxr + d0 + h vxs` (minus the spacing error) and
//! `S_lat = sigma' + k1 sigma + k2 integral(sigma)` with `sigma = dyr + lambda psi_r`, whose
//! derivative is `S' = G + B [Tc, delta_f]^T` (B lower triangular).
//!
//! How the pieces combine (the paper leaves it open): `u = u_eq + B^-1 z`, where `u_eq` solves
//! `G + B u_eq = 0` and `z` is the commanded `S'`, driven by Levant's twisting law
//! `z' = -V_M sign(S)` if `S z > 0` else `-V_m sign(S)` (the standard law; the paper swaps the
//! gains). Hence `S'' = z'`: each channel is a twisting loop on a double integrator, and `u`
//! is continuous (no chattering in the actuators). The longitudinal command is an
//! acceleration, clamped to the comfort range (lifted to emergency braking when the time to
//! collision falls below `emergency_ttc`) and turned into torque; the lateral one a steering
//! angle, clamped. After a clamp, `z` is reset to the `S'` the clamped command
//! achieves (anti-windup in place of the twisting law's `u' = -u` beyond the bound).
//!
//! Partial observability is enforced by the types: the controller sees a [`ControllerInput`]
//! (sensors and observers only) and the vehicle model it was designed with, never the plant:
//!
//! ```
//! # use carfollow_core::{Config, Scenario, SlidingModeController};
//! let cfg = Config::default();
//! let mut sim = cfg.pair(Scenario::lane_change(&cfg.vehicle, &cfg.road).unwrap(), 0).unwrap();
//! let mut ctl = SlidingModeController::new(cfg.controller, cfg.spacing, cfg.vehicle, cfg.timing.control_dt()).unwrap();
//! let cmd = ctl.step(&sim.input()); // sensors + observers
//! sim.step(cmd).unwrap();
//! ```
//!
//! ```compile_fail
//! # use carfollow_core::{Config, Scenario, SlidingModeController};
//! # let cfg = Config::default();
//! # let sim = cfg.pair(Scenario::lane_change(&cfg.vehicle, &cfg.road).unwrap(), 0).unwrap();
//! # let mut ctl = SlidingModeController::new(cfg.controller, cfg.spacing, cfg.vehicle, 0.01).unwrap();
//! ctl.step(&sim.truth()); // the plant's true state is not a ControllerInput: does not compile
//! ```
//!
//! **CACC variant** ([`SlidingModeController::cacc`], for platoons with V2V): the spacing loop
//! slides on `sigma_c = S_long' + lambda_c S_long` (rate and error of the spacing), integrating
//! the commanded acceleration `u` so that `sigma_c' = -V_c sign(sigma_c)` holds with the
//! predecessor's acceleration `a_pred` (received over V2V) as the feed-forward term:
//! `h u' = -u + a_pred - lambda_c (dxr' + h u) - V_c sign(sigma_c)` (Ploeg et al.'s CACC
//! structure, `h u' + u = a_pred + feedback`, with the sliding-mode feedback). In sliding the
//! spacing error decays at `lambda_c` and `u` follows `a_pred / (1 + h s)`: the acceleration of a
//! car is its predecessor's through a first-order filter whose gain never exceeds 1, the
//! string-stability condition, at any headway (V2V delay, loss and actuator lag erode it; the
//! `carfollow platoon` command measures how much). Comfort and emergency limits clamp `u`; the
//! lateral loop is the paper's.
//!
//! It uses an observer's estimate while that observer is converged (after its finite
//! convergence time, and as long as it keeps sliding); otherwise it predicts the rate from the
//! measured speeds with eq. (5), with the leader yaw rate estimate (0 if that observer is not
//! converged either).

use serde::{Deserialize, Serialize};

use crate::error::{Interval, Result, check, inconsistent};
use crate::sensing::observer::{Estimates, sgn};
use crate::model::relative::{PairMotion, Relative, RelativeRates, rates, second_order};
use crate::sensing::sensors::Measurement;
use crate::control::spacing::SpacingPolicy;
use crate::model::vehicle::{Canonical, Command, VehicleOverrides, VehicleParams};

/// Gains and limits of the sliding-mode controller.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerParams {
    /// Look-ahead weight `lambda` in `sigma = dyr + lambda psi_r` [m]. Negative: `sigma` is the
    /// lateral offset of a point `|lambda|` ahead of S (MODEL.md: stable only for `lambda < 0`).
    pub lambda: f64,
    /// `k1` of `S_lat` [1/s].
    pub k1: f64,
    /// `k2` of `S_lat` [1/s^2].
    pub k2: f64,
    /// Twisting gain `V_m` (approaching, `S z <= 0`) of the spacing loop [m/s^2].
    pub long_gain_min: f64,
    /// Twisting gain `V_M` (moving away, `S z > 0`) of the spacing loop [m/s^2].
    pub long_gain_max: f64,
    /// Twisting gain `V_m` of the lateral loop [m/s^3].
    pub lat_gain_min: f64,
    /// Twisting gain `V_M` of the lateral loop [m/s^3].
    pub lat_gain_max: f64,
    /// Comfort limit: most negative commanded acceleration [m/s^2].
    pub accel_min: f64,
    /// Comfort limit: largest commanded acceleration [m/s^2].
    pub accel_max: f64,
    /// Below this time to collision (gap over closing speed) the comfort limit on braking is
    /// lifted down to `emergency_decel` [s]: comfort while following, full braking when the
    /// leader brakes harder than comfort allows.
    pub emergency_ttc: f64,
    /// Most negative acceleration commanded in an emergency [m/s^2].
    pub emergency_decel: f64,
    /// Comfort limit on the steering angle [rad] (the vehicle's own limit also applies).
    pub steering_max: f64,
    /// The integral of `sigma` accumulates only while `|sigma|` is below this [m]
    /// (conditional integration: a large initial offset does not wind it up into overshoot).
    pub integral_zone: f64,
    /// Below this speed the lateral loop holds its steering and freezes its integral [m/s]:
    /// the tires give no lateral authority at standstill.
    pub lateral_min_speed: f64,
    /// What the controller believes about its car: overrides of the `vehicle` section (default:
    /// none, the plant's own parameters). E.g. `{"cornering_front": 52000, "mass": 1300}`:
    /// tires 30% stiffer and a car 200 kg lighter than the plant. Also believed by IDM and
    /// headway PD, which turn their accelerations into torque with this model.
    pub model: VehicleOverrides,
    /// CACC variant: rate `lambda_c` at which the spacing error decays in sliding [1/s].
    pub cacc_lambda: f64,
    /// CACC variant: switching gain `V_c` on its sliding variable [m/s^3].
    pub cacc_gain: f64,
}

impl Default for ControllerParams {
    fn default() -> Self {
        Self {
            lambda: -8.0,
            k1: 0.8,
            k2: 0.15,
            long_gain_min: 0.3,
            long_gain_max: 3.0,
            lat_gain_min: 0.5,
            lat_gain_max: 2.0,
            accel_min: -2.5,
            accel_max: 1.8,
            emergency_ttc: 2.5,
            emergency_decel: -7.0,
            steering_max: 0.1,
            integral_zone: 0.5,
            lateral_min_speed: 2.0,
            model: VehicleOverrides::default(),
            cacc_lambda: 0.7,
            cacc_gain: 0.5,
        }
    }
}

impl ControllerParams {
    /// Checks the fields.
    pub fn validate(&self, p: &str) -> Result<()> {
        check(p, "lambda", self.lambda, Interval::closed(-100.0, 100.0))?;
        check(p, "k1", self.k1, Interval::closed(0.0, 100.0))?;
        check(p, "k2", self.k2, Interval::closed(0.0, 100.0))?;
        check(p, "long_gain_min", self.long_gain_min, Interval::open_closed(0.0, 1e3))?;
        check(p, "long_gain_max", self.long_gain_max, Interval::open_closed(0.0, 1e3))?;
        check(p, "lat_gain_min", self.lat_gain_min, Interval::open_closed(0.0, 1e3))?;
        check(p, "lat_gain_max", self.lat_gain_max, Interval::open_closed(0.0, 1e3))?;
        if self.long_gain_max <= self.long_gain_min {
            return Err(inconsistent(p, "long_gain_max", "must exceed long_gain_min (twisting needs V_M > V_m)"));
        }
        if self.lat_gain_max <= self.lat_gain_min {
            return Err(inconsistent(p, "lat_gain_max", "must exceed lat_gain_min (twisting needs V_M > V_m)"));
        }
        check(p, "accel_min", self.accel_min, Interval::closed_open(-20.0, 0.0))?;
        check(p, "accel_max", self.accel_max, Interval::open_closed(0.0, 20.0))?;
        check(p, "emergency_ttc", self.emergency_ttc, Interval::closed(0.0, 60.0))?;
        check(p, "emergency_decel", self.emergency_decel, Interval::closed_open(-20.0, 0.0))?;
        check(p, "steering_max", self.steering_max, Interval::open_closed(0.0, 1.0))?;
        check(p, "integral_zone", self.integral_zone, Interval::closed(0.0, 100.0))?;
        check(p, "lateral_min_speed", self.lateral_min_speed, Interval::closed(0.0, 20.0))?;
        check(p, "cacc_lambda", self.cacc_lambda, Interval::open_closed(0.0, 10.0))?;
        check(p, "cacc_gain", self.cacc_gain, Interval::closed(0.0, 100.0))
    }
}

/// All the controller may read: the sensors, the observers and (in a CACC platoon) V2V.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ControllerInput {
    /// The sensor readings.
    pub meas: Measurement,
    /// The observers' estimates.
    pub est: Estimates,
    /// The predecessor's acceleration received over V2V [m/s^2], if there is a link.
    pub predecessor_accel: Option<f64>,
}

/// Internal signals of one control step, for plots and diagnostics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ControllerTrace {
    /// `S_long` [m].
    pub s_long: f64,
    /// `S_lat` [m/s].
    pub s_lat: f64,
    /// Commanded `S_long'` [m/s].
    pub z_long: f64,
    /// Commanded `S_lat'` [m/s^2].
    pub z_lat: f64,
    /// `sigma` [m].
    pub sigma: f64,
    /// Commanded acceleration after the comfort clamp [m/s^2].
    pub accel_cmd: f64,
}

/// What the controller carries from one control step to the next.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ControllerState {
    /// Commanded `S_long'` [m/s].
    pub z_long: f64,
    /// Commanded `S_lat'` [m/s^2].
    pub z_lat: f64,
    /// Integral of `sigma` [m s].
    pub integral: f64,
    /// Steering angle held while the lateral loop is inactive [rad].
    pub steering: f64,
    /// The leader's measured speed at the previous step [m/s] (NaN before the first step).
    pub leader_speed: f64,
    /// The leader's acceleration, differentiated from its measured speed and low-passed
    /// [m/s^2], for emergency braking.
    pub leader_accel: f64,
    /// The CACC variant's commanded acceleration, which it integrates [m/s^2].
    pub accel: f64,
    /// The measured `dxr` at the previous step [m] (NaN before the first step): a jump beyond
    /// what the rates explain is a new car in front ([`NEW_TARGET_JUMP`]).
    #[serde(default = "nan")]
    pub dxr: f64,
}

fn nan() -> f64 {
    f64::NAN
}

impl Default for ControllerState {
    fn default() -> Self {
        Self { z_long: 0.0, z_lat: 0.0, integral: 0.0, steering: 0.0, leader_speed: f64::NAN, leader_accel: 0.0, accel: 0.0, dxr: f64::NAN }
    }
}

/// Length of [`ControllerState::to_array`].
pub const CONTROLLER_STATE_LEN: usize = 8;

/// A change of the measured `dxr` over one control step this much larger than its rate
/// explains [m] is a new car in front (a cut-in, a cut-out, a target switch): no sensor noise,
/// dropout or closing speed moves a reading of the same car by 2 m in one step. The controller
/// then forgets what belonged to the old car (the leader acceleration it differentiated, the
/// lateral integral) instead of acting on a jump of the differences.
pub const NEW_TARGET_JUMP: f64 = 2.0;

impl ControllerState {
    /// As an array `[z_long, z_lat, integral, steering, leader_speed, leader_accel, accel, dxr]`.
    pub fn to_array(self) -> [f64; CONTROLLER_STATE_LEN] {
        [self.z_long, self.z_lat, self.integral, self.steering, self.leader_speed, self.leader_accel, self.accel, self.dxr]
    }
    /// From an array laid out as [`ControllerState::to_array`].
    pub fn from_array(a: [f64; CONTROLLER_STATE_LEN]) -> Self {
        Self { z_long: a[0], z_lat: a[1], integral: a[2], steering: a[3], leader_speed: a[4], leader_accel: a[5], accel: a[6], dxr: a[7] }
    }
}

/// Time constant of the low-pass on the leader's differentiated speed [s].
const LEADER_ACCEL_TAU: f64 = 0.1;

impl ControllerTrace {
    /// Names, in the order of [`ControllerTrace::values`].
    pub const NAMES: [&'static str; 6] = ["s_long", "s_lat", "z_long", "z_lat", "sigma", "accel_cmd"];

    /// The signals in the order of [`ControllerTrace::NAMES`].
    pub fn values(&self) -> [f64; 6] {
        [self.s_long, self.s_lat, self.z_long, self.z_lat, self.sigma, self.accel_cmd]
    }
}

/// The controller's state across control steps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SlidingModeController {
    params: ControllerParams,
    spacing: SpacingPolicy,
    vehicle: VehicleParams,
    dt: f64,
    /// The CACC variant (the predecessor's acceleration over V2V fed forward).
    cacc: bool,
    st: ControllerState,
    trace: ControllerTrace,
}

/// One twisting step on `z` (the commanded `S'`) given `S`.
#[inline]
fn twist(z: f64, s: f64, v_min: f64, v_max: f64, dt: f64) -> f64 {
    let gain = if s * z > 0.0 { v_max } else { v_min };
    z - gain * sgn(s) * dt
}

impl SlidingModeController {
    /// A controller running every `dt` seconds with the model `vehicle` of its own car.
    pub fn new(params: ControllerParams, spacing: SpacingPolicy, vehicle: VehicleParams, dt: f64) -> Result<Self> {
        params.validate("controller")?;
        spacing.validate("spacing")?;
        vehicle.validate("vehicle")?;
        check("timing", "control_dt", dt, Interval::open_closed(0.0, 1.0))?;
        Ok(Self::from_valid(params, spacing, vehicle, dt))
    }

    /// [`SlidingModeController::new`] for parameters validated already (a task's, whose
    /// configuration was).
    pub fn from_valid(params: ControllerParams, spacing: SpacingPolicy, vehicle: VehicleParams, dt: f64) -> Self {
        Self { params, spacing, vehicle, dt, cacc: false, st: ControllerState::default(), trace: ControllerTrace::default() }
    }

    /// The CACC variant of this controller: its spacing loop feeds the predecessor's
    /// acceleration received over V2V forward (see the module docs).
    pub fn cacc(mut self) -> Self {
        self.cacc = true;
        self
    }

    /// Forgets the episode: twisting states, integral and held steering back to zero.
    pub fn reset(&mut self) {
        self.st = ControllerState::default();
        self.trace = ControllerTrace::default();
    }

    /// The state carried between steps.
    pub fn state(&self) -> ControllerState {
        self.st
    }

    /// Replaces the state carried between steps.
    pub fn set_state(&mut self, st: ControllerState) {
        self.st = st;
    }

    /// The parameters.
    pub fn params(&self) -> &ControllerParams {
        &self.params
    }

    /// Internal signals of the last step.
    pub fn trace(&self) -> ControllerTrace {
        self.trace
    }

    /// The rates the controller uses: converged observer estimates, else eq. (5) from the
    /// measured speeds with the leader yaw rate taken as its estimate once converged, else 0.
    /// Also returns the relative state and motion it read, for eq. (7).
    fn rates(&self, input: &ControllerInput) -> (Relative, PairMotion, RelativeRates) {
        let (m, e) = (&input.meas, &input.est);
        let [dxr_ok, dyr_ok, psi_ok] = e.converged;
        let rl = if psi_ok { e.yaw_rate_leader } else { 0.0 };
        let rel = Relative { dxr: m.dxr, dyr: m.dyr, psi_r: m.psi_r };
        let motion = PairMotion { vxl: m.vxl, rl, vxs: m.vxs, vys: m.vys, rs: m.rs, ..Default::default() };
        let kin = rates(&rel, &motion, &self.vehicle);
        let d = RelativeRates {
            dxr: if dxr_ok { e.dxr_dot } else { kin.dxr },
            dyr: if dyr_ok { e.dyr_dot } else { kin.dyr },
            psi_r: if psi_ok { e.psi_r_dot } else { kin.psi_r },
        };
        (rel, motion, d)
    }

    /// One control step: the command to hold until the next.
    pub fn step(&mut self, input: &ControllerInput) -> Command {
        let (p, veh) = (self.params, self.vehicle);
        let m = &input.meas;
        let (rel, motion, d) = self.rates(input);
        if (m.dxr - self.st.dxr - d.dxr * self.dt).abs() > NEW_TARGET_JUMP {
            // A new car in front: nothing differentiated or integrated on the old one carries over.
            self.st.leader_speed = f64::NAN;
            self.st.leader_accel = 0.0;
            self.st.integral = 0.0;
        }
        self.st.dxr = m.dxr;
        let c = Canonical::at(m.vxs, m.vys, m.rs, &veh);
        let h = self.spacing.time_headway;

        // Longitudinal: S' = dxr' + h vxs' = z, so the commanded acceleration is (z - dxr')/h.
        let s_long = m.dxr + self.spacing.standstill_gap + h * m.vxs;
        let mut accel = if self.cacc {
            // CACC: h u' = -u + a_pred - lambda_c S' - V_c sgn(S' + lambda_c S), S' = dxr' + h u.
            let a_pred = input.predecessor_accel.unwrap_or(self.st.leader_accel);
            let s_dot = d.dxr + h * self.st.accel;
            let sigma = s_dot + p.cacc_lambda * s_long;
            let du = (a_pred - self.st.accel - p.cacc_lambda * s_dot - p.cacc_gain * sgn(sigma)) / h;
            (self.st.accel + du * self.dt).clamp(p.accel_min, p.accel_max)
        } else {
            self.st.z_long = twist(self.st.z_long, s_long, p.long_gain_min, p.long_gain_max, self.dt);
            ((self.st.z_long - d.dxr) / h).clamp(p.accel_min, p.accel_max)
        };
        // The leader's acceleration, from its measured speed: the emergency braking needs it.
        if self.st.leader_speed.is_finite() {
            let raw = (m.vxl - self.st.leader_speed) / self.dt;
            self.st.leader_accel += (self.dt / (LEADER_ACCEL_TAU + self.dt)) * (raw - self.st.leader_accel);
        }
        self.st.leader_speed = m.vxl;
        let (gap, closing) = (-m.dxr, d.dxr);
        if closing > 0.0 && gap < p.emergency_ttc * closing {
            // Emergency: match the leader's braking and cancel the closing speed within the gap
            // left (down to half the standstill gap), beyond comfort if need be.
            let room = (gap - 0.5 * self.spacing.standstill_gap).max(0.1);
            let required = self.st.leader_accel.min(0.0) - closing * closing / (2.0 * room);
            accel = accel.min(required).max(p.emergency_decel);
        }
        self.st.z_long = d.dxr + h * accel;
        self.st.accel = accel;
        let torque = ((accel - c.f0) / c.g0).clamp(veh.torque_min, veh.torque_max);

        // Lateral: S_lat' = G_lat + b1 Tc + (c1 - lambda g2) delta = z.
        let sigma = m.dyr + p.lambda * m.psi_r;
        let sigma_dot = d.dyr + p.lambda * d.psi_r;
        let active = m.vxs >= p.lateral_min_speed.max(veh.low_speed);
        if active && sigma.abs() < p.integral_zone {
            self.st.integral += sigma * self.dt;
        }
        let s_lat = sigma_dot + p.k1 * sigma + p.k2 * self.st.integral;
        let so = second_order(&rel, &d, &motion, &c, &veh);
        let g_lat = so.a1 + p.lambda * so.ap + p.k1 * sigma_dot + p.k2 * sigma + so.b1 * torque;
        let b_lat = so.c1 + p.lambda * so.cp;
        let steer_max = p.steering_max.min(veh.steering_max);
        if active && b_lat.abs() > 1e-6 {
            self.st.z_lat = twist(self.st.z_lat, s_lat, p.lat_gain_min, p.lat_gain_max, self.dt);
            self.st.steering = ((self.st.z_lat - g_lat) / b_lat).clamp(-steer_max, steer_max);
        }
        self.st.z_lat = g_lat + b_lat * self.st.steering;

        self.trace = ControllerTrace { s_long, s_lat, z_long: self.st.z_long, z_lat: self.st.z_lat, sigma, accel_cmd: accel };
        Command { torque, steering: self.st.steering }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn controller() -> SlidingModeController {
        SlidingModeController::new(ControllerParams::default(), SpacingPolicy::default(), VehicleParams::default(), 0.01).unwrap()
    }

    fn at_rest_input(dxr: f64, v: f64) -> ControllerInput {
        let meas = Measurement { vxl: v, vxs: v, dxr, ..Default::default() };
        ControllerInput { meas, est: Estimates { converged: [true; 3], ..Default::default() }, predecessor_accel: None }
    }

    #[test]
    fn holds_speed_at_the_desired_gap() {
        let mut c = controller();
        let v = 20.0;
        let desired = SpacingPolicy::default().desired_gap(v);
        let cmd = c.step(&at_rest_input(-desired, v));
        // Exactly on the surface with zero rates: the equivalent control cancels drag and
        // rolling resistance, and nothing steers.
        let f0 = Canonical::at(v, 0.0, 0.0, &VehicleParams::default()).f0;
        assert!((cmd.torque - (-f0 * 500.0)).abs() < 1e-9, "{cmd:?}");
        assert_eq!(cmd.steering, 0.0);
    }

    #[test]
    fn brakes_when_too_close_and_drives_when_too_far() {
        let mut c = controller();
        let hold = c.step(&at_rest_input(-42.0, 20.0)).torque;
        let mut close = controller();
        let mut far = controller();
        let (mut tc_close, mut tc_far) = (0.0, 0.0);
        for _ in 0..50 {
            tc_close = close.step(&at_rest_input(-30.0, 20.0)).torque;
            tc_far = far.step(&at_rest_input(-60.0, 20.0)).torque;
        }
        assert!(tc_close < hold && hold < tc_far, "{tc_close} {hold} {tc_far}");
    }

    #[test]
    fn acceleration_command_respects_the_comfort_limits() {
        let mut c = controller();
        for _ in 0..2000 {
            c.step(&at_rest_input(-5.0, 20.0));
            let a = c.trace().accel_cmd;
            assert!((-2.5..=1.8).contains(&a));
        }
        assert_eq!(c.trace().accel_cmd, -2.5, "saturates braking when far too close");
    }

    #[test]
    fn emergency_braking_below_the_ttc_threshold() {
        // 10 m behind a leader at constant speed, closing at 8 m/s: TTC 1.25 s < 2.5 s;
        // cancelling the closing speed within the 9 m left takes 64 / 18 = 3.56 m/s^2.
        let mut c = controller();
        let mut input = at_rest_input(-10.0, 12.0);
        input.meas.vxs = 20.0;
        input.est.dxr_dot = 8.0;
        c.step(&input);
        assert!((c.trace().accel_cmd + 64.0 / 18.0).abs() < 1e-9, "{}", c.trace().accel_cmd);
        // Closer still: capped at the emergency limit.
        input.meas.dxr = -2.5;
        c.step(&input);
        assert_eq!(c.trace().accel_cmd, -7.0);
        // A braking leader (its measured speed falling 4 m/s^2) adds its deceleration.
        let mut c = controller();
        (input.meas.dxr, input.est.dxr_dot) = (-10.0, 6.0);
        for k in 0..100 {
            input.meas.vxl = 12.0 - 0.04 * k as f64;
            c.step(&input);
        }
        assert!((c.state().leader_accel + 4.0).abs() < 1e-3, "{}", c.state().leader_accel);
        assert!((c.trace().accel_cmd - (-4.0 - 36.0 / 18.0)).abs() < 1e-3, "{}", c.trace().accel_cmd); // filter lag
        // Not closing: comfort again.
        input.est.dxr_dot = -1.0;
        c.step(&input);
        assert!(c.trace().accel_cmd >= -2.5);
    }

    #[test]
    fn steers_toward_the_leaders_side() {
        let mut c = controller();
        let mut input = at_rest_input(-42.0, 20.0);
        input.meas.dyr = 1.0; // follower 1 m left of the leader: steer right
        let mut cmd = Command::default();
        for _ in 0..20 {
            cmd = c.step(&input);
        }
        assert!(cmd.steering < 0.0, "{cmd:?}");
    }

    #[test]
    fn unconverged_observer_falls_back_to_kinematics() {
        let mut c = controller();
        let mut input = at_rest_input(-42.0, 20.0);
        input.est = Estimates { dxr_dot: 8.0, ..Default::default() }; // far off, not converged
        let a = c.step(&input).torque;
        let b = controller().step(&at_rest_input(-42.0, 20.0)).torque;
        assert_eq!(a, b, "an unconverged estimate must not reach the command");
    }

    #[test]
    fn rejects_bad_gains() {
        let p = ControllerParams { long_gain_max: 0.1, ..Default::default() };
        let e = SlidingModeController::new(p, SpacingPolicy::default(), VehicleParams::default(), 0.01).unwrap_err();
        assert!(e.to_string().contains("controller.long_gain_max"));
    }
}
