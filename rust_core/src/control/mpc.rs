//! A linear time-varying model predictive controller for integrated longitudinal and lateral
//! following, on the estimated observation the reference reads ([`ControllerInput`]).
//!
//! Its model (one state vector, so the two directions share one QP): the relative kinematics of
//! the pair (`dxr`, `dyr`, `psi_r`; MODEL.md's eq. for `dxr'`, `dyr'`, `psi_r' = rl − rs`), the
//! follower's speed, lateral speed and yaw rate under its believed 3-DOF model (the canonical
//! form of eq. 4 on `controller.model`), and, with `mpc.model_lag`, the first-order lag of its
//! acceleration: `X = [dxr, dyr, psi_r, vxs, vys, rs(, a)]`. The inputs are the commanded
//! acceleration and the steering angle; the torque is the acceleration through eq. (4), as the
//! classical laws command it. The leader is taken to keep its measured speed and estimated yaw
//! rate over the horizon (it is not known to the follower). Each control step the model is
//! rolled out under the last inputs (RK4), linearised along that rollout (central differences
//! of the nonlinear model, then a zero-order hold per interval) and the condensed QP of
//! [`crate::control::qp`] is solved: the first interval is the control period, the others
//! `mpc.step`, so that the rate limits hold between the commands actually applied.
//!
//! Cost: the spacing error `gap − (d0 + h vxs)` and the closing speed, the lateral offset `dyr`
//! and the relative heading, acceleration, jerk, steering and steering rate. Constraints: the
//! acceleration between `-mpc.brake_max` and `controller.accel_max`, both within the road's
//! believed friction `mpc.friction g` and the car's torque limits; the jerk `mpc.jerk_max`; the
//! steering within `controller.steering_max`, the car's limit and the believed friction at the
//! predicted speed (`|v² δ / L| ≤ μ g`), and its rate `mpc.steering_rate_max`; softly (one
//! slack, heavily weighted) the gap at least `mpc.min_gap` and at least `mpc.min_gap +
//! mpc.time_to_collision × closing speed`.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::control::qp::{Plan, Problem, SoftRow, zero_order_hold};
use crate::control::smc::{ControllerInput, ControllerParams};
use crate::control::spacing::SpacingPolicy;
use crate::error::{Interval, Result, check, inconsistent};
use crate::model::vehicle::{Command, VehicleModel, VehicleParams};

/// Gravity [m/s^2].
const G: f64 = 9.81;

/// The MPC's horizon, weights and limits (`mpc.*`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MpcParams {
    /// Steps in the horizon (the first one the control period, the others `step`).
    pub horizon: usize,
    /// Length of the horizon's steps after the first [s].
    pub step: f64,
    /// Control steps between solves: the first input of a plan is held over `every` control
    /// periods (the horizon's first step), so the QP is solved at `control_hz / every`.
    pub every: usize,
    /// Whether the model holds the first-order lag of the acceleration.
    #[serde(deserialize_with = "crate::error::strict_bool")]
    pub model_lag: bool,
    /// The lag's time constant it believes [s] (used with `model_lag`; the `actuator_lag`
    /// condition's is 0.3 s).
    pub lag: f64,
    /// Weight of the spacing error [1/m^2].
    pub w_gap: f64,
    /// Weight of the closing speed [s^2/m^2].
    pub w_speed: f64,
    /// Weight of the lateral offset `dyr` [1/m^2].
    pub w_lateral: f64,
    /// Weight of the relative heading [1/rad^2].
    pub w_heading: f64,
    /// Weight of the acceleration [s^4/m^2].
    pub w_accel: f64,
    /// Weight of the jerk [s^6/m^2].
    pub w_jerk: f64,
    /// Weight of the steering angle [1/rad^2].
    pub w_steering: f64,
    /// Weight of the steering rate [s^2/rad^2].
    pub w_steering_rate: f64,
    /// Hardest braking it may command [m/s^2] (positive).
    pub brake_max: f64,
    /// Largest jerk [m/s^3].
    pub jerk_max: f64,
    /// Largest steering rate [rad/s].
    pub steering_rate_max: f64,
    /// The road's friction coefficient it believes.
    pub friction: f64,
    /// Smallest gap (soft) [m].
    pub min_gap: f64,
    /// Time to collision below which the gap constraint tightens (soft) [s].
    pub time_to_collision: f64,
}

impl Default for MpcParams {
    fn default() -> Self {
        Self {
            horizon: 20,
            step: 0.15,
            every: 1,
            model_lag: false,
            lag: 0.3,
            w_gap: 1.0,
            w_speed: 2.0,
            w_lateral: 0.5,
            w_heading: 5.0,
            w_accel: 1.0,
            w_jerk: 0.3,
            w_steering: 10.0,
            w_steering_rate: 300.0,
            brake_max: 6.0,
            jerk_max: 10.0,
            steering_rate_max: 0.5,
            friction: 1.0,
            min_gap: 2.0,
            time_to_collision: 1.5,
        }
    }
}

impl MpcParams {
    /// Checks the fields (`p` their section's name).
    pub fn validate(&self, p: &str) -> Result<()> {
        check(p, "horizon", self.horizon as f64, Interval::closed(2.0, 200.0))?;
        check(p, "step", self.step, Interval::closed(0.01, 1.0))?;
        check(p, "every", self.every as f64, Interval::closed(1.0, 100.0))?;
        check(p, "lag", self.lag, Interval::open_closed(0.0, 5.0))?;
        for (name, v) in [
            ("w_gap", self.w_gap),
            ("w_speed", self.w_speed),
            ("w_lateral", self.w_lateral),
            ("w_heading", self.w_heading),
            ("w_jerk", self.w_jerk),
            ("w_steering_rate", self.w_steering_rate),
        ] {
            check(p, name, v, Interval::closed(0.0, 1e6))?;
        }
        // Strictly positive input weights keep the QP strictly convex.
        check(p, "w_accel", self.w_accel, Interval::open_closed(0.0, 1e6))?;
        check(p, "w_steering", self.w_steering, Interval::open_closed(0.0, 1e6))?;
        check(p, "brake_max", self.brake_max, Interval::open_closed(0.0, 20.0))?;
        check(p, "jerk_max", self.jerk_max, Interval::open_closed(0.0, 1000.0))?;
        check(p, "steering_rate_max", self.steering_rate_max, Interval::open_closed(0.0, 100.0))?;
        check(p, "friction", self.friction, Interval::open_closed(0.0, 2.0))?;
        check(p, "min_gap", self.min_gap, Interval::closed(0.0, 100.0))?;
        check(p, "time_to_collision", self.time_to_collision, Interval::closed(0.0, 20.0))?;
        if self.horizon as f64 * self.step > 30.0 {
            return Err(inconsistent(p, "horizon", format!("horizon x step = {} s; allowed: at most 30 s", self.horizon as f64 * self.step)));
        }
        Ok(())
    }
}

/// What the MPC carries between control steps: the inputs it applied last (the rate limits
/// start from them, and they are held between solves), the control steps they still hold for,
/// and, with the lag modelled, its estimate of the acceleration the lag has reached (the
/// observation does not hold it; the MPC integrates its own model).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct MpcState {
    /// Acceleration commanded last [m/s^2].
    pub accel: f64,
    /// Steering commanded last [rad].
    pub steering: f64,
    /// Estimated acceleration after the lag [m/s^2].
    pub lagged: f64,
    /// Control steps the inputs still hold for before the next solve.
    pub hold: f64,
}

/// Number of `f64` in [`MpcState::to_array`].
pub const MPC_STATE_LEN: usize = 4;

impl MpcState {
    /// As a flat array.
    pub fn to_array(self) -> [f64; MPC_STATE_LEN] {
        [self.accel, self.steering, self.lagged, self.hold]
    }

    /// From [`MpcState::to_array`].
    pub fn from_array(a: [f64; MPC_STATE_LEN]) -> Self {
        Self { accel: a[0], steering: a[1], lagged: a[2], hold: a[3] }
    }
}

/// One control step's outcome.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MpcStep {
    /// The command.
    pub command: Command,
    /// The state for the next step.
    pub state: MpcState,
    /// Whether the QP was solved (`Some(false)`: the fallback held the steering and braked at
    /// the jerk limit), or `None` between solves (`mpc.every`).
    pub solved: Option<bool>,
    /// The slack of the gap constraints (0 while they hold).
    pub slack: f64,
}

/// Indices into the model's state.
const DXR: usize = 0;
const DYR: usize = 1;
const PSI: usize = 2;
const VX: usize = 3;
const VY: usize = 4;
const R: usize = 5;
const ACC: usize = 6;

/// The MPC of one follower: its parameters, the controller's limits and the car it believes.
#[derive(Debug, Clone, PartialEq)]
pub struct Mpc {
    params: MpcParams,
    controller: ControllerParams,
    spacing: SpacingPolicy,
    model: VehicleModel,
    dt: f64,
}

impl Mpc {
    /// The MPC stepped every `dt` seconds, on the car `believed`, within `controller`'s
    /// acceleration and steering limits, on `spacing`'s desired gap.
    pub fn new(params: MpcParams, controller: ControllerParams, spacing: SpacingPolicy, believed: &VehicleParams, dt: f64) -> Result<Self> {
        params.validate("mpc")?;
        Ok(Self { params, controller, spacing, model: VehicleModel::new(believed), dt })
    }

    /// The parameters.
    pub fn params(&self) -> &MpcParams {
        &self.params
    }

    fn states(&self) -> usize {
        if self.params.model_lag { 7 } else { 6 }
    }

    /// `X'` of the nonlinear model at `x` under `u = [accel, steering]`, the leader at speed
    /// `vxl` turning at `rl`.
    fn derivative(&self, x: &DVector<f64>, u: &DVector<f64>, vxl: f64, rl: f64) -> DVector<f64> {
        let p = &self.model.params;
        let (s, c) = x[PSI].sin_cos();
        let lat = x[VY] + p.lf * x[R];
        let can = self.model.canonical(x[VX], x[VY], x[R]);
        let mut d = DVector::zeros(self.states());
        d[DXR] = -vxl + x[DYR] * rl + x[VX] * c + lat * s;
        d[DYR] = (p.lr - x[DXR]) * rl - x[VX] * s + lat * c;
        d[PSI] = rl - x[R];
        let accel = if self.params.model_lag { x[ACC] } else { u[0] };
        // No reversing: the speed stops at zero under braking (the plant's standstill).
        d[VX] = if x[VX] <= 0.0 && accel < 0.0 { 0.0 } else { accel };
        d[VY] = can.f1 + can.g1 * u[1];
        d[R] = can.f2 + can.g2 * u[1];
        if self.params.model_lag {
            d[ACC] = (u[0] - x[ACC]) / self.params.lag;
        }
        d
    }

    /// The Jacobians of [`Mpc::derivative`] in `x` and `u` (central differences).
    fn jacobians(&self, x: &DVector<f64>, u: &DVector<f64>, vxl: f64, rl: f64) -> (DMatrix<f64>, DMatrix<f64>) {
        let n = x.len();
        let column = |v: &DVector<f64>, i: usize, f: &dyn Fn(&DVector<f64>) -> DVector<f64>| {
            let h = 1e-6 * (1.0 + v[i].abs());
            let (mut lo, mut hi) = (v.clone(), v.clone());
            lo[i] -= h;
            hi[i] += h;
            (f(&hi) - f(&lo)) / (2.0 * h)
        };
        let mut jx = DMatrix::zeros(n, n);
        for i in 0..n {
            jx.set_column(i, &column(x, i, &|y| self.derivative(y, u, vxl, rl)));
        }
        let mut ju = DMatrix::zeros(n, 2);
        for i in 0..2 {
            ju.set_column(i, &column(u, i, &|w| self.derivative(x, w, vxl, rl)));
        }
        (jx, ju)
    }

    /// The acceleration bounds at speed `vx` [m/s^2]: the controller's comfort maximum and
    /// `brake_max`, within the believed friction and what the torque limits can give.
    fn accel_bounds(&self, vx: f64) -> (f64, f64) {
        let p = &self.model.params;
        let c = self.model.canonical(vx, 0.0, 0.0);
        let mu_g = self.params.friction * G;
        let lo = (-self.params.brake_max).max(-mu_g).max(c.f0 + c.g0 * p.torque_min);
        let hi = self.controller.accel_max.min(mu_g).min(c.f0 + c.g0 * p.torque_max);
        (lo.min(0.0), hi.max(lo.min(0.0)))
    }

    /// The command for one control step from `input`, continuing from `state`.
    pub fn step(&self, input: &ControllerInput, state: MpcState) -> MpcStep {
        let (m, e, q) = (&input.meas, &input.est, &self.params);
        let p = &self.model.params;
        if state.hold >= 1.0 {
            return self.command(input, MpcState { hold: state.hold - 1.0, ..state }, state.accel, state.steering, None, 0.0);
        }
        let (vxl, rl) = (m.vxl, e.yaw_rate_leader);
        let n = self.states();
        let nn = q.horizon;
        let mut x0 = DVector::zeros(n);
        x0[DXR] = m.dxr;
        x0[DYR] = m.dyr;
        x0[PSI] = m.psi_r;
        x0[VX] = m.vxs;
        x0[VY] = m.vys;
        x0[R] = m.rs;
        if q.model_lag {
            x0[ACC] = state.lagged;
        }
        let tau: Vec<f64> = (0..nn).map(|k| if k == 0 { self.dt * q.every as f64 } else { q.step }).collect();
        let u_last = DVector::from_column_slice(&[state.accel, state.steering]);

        // The nominal rollout under the last inputs, and the model linearised along it: each
        // interval's affine model held exactly (its exponential), which stays stable over steps
        // far longer than the lateral dynamics' time constants at low speed.
        let mut nominal = Vec::with_capacity(nn + 1);
        nominal.push(x0.clone());
        let (mut a, mut b) = (Vec::with_capacity(nn), Vec::with_capacity(nn));
        for &t in &tau {
            let x = nominal.last().expect("starts with x0");
            let (jx, ju) = self.jacobians(x, &u_last, vxl, rl);
            let Some((ak, bk, wk)) = zero_order_hold(&jx, &ju, &self.derivative(x, &u_last, vxl, rl), t) else {
                return self.fallback(input, state);
            };
            let next = x + wk;
            a.push(ak);
            b.push(bk);
            nominal.push(next);
        }

        // Outputs: spacing error, closing speed, lateral offset, relative heading.
        let mut c = DMatrix::zeros(4, n);
        c[(0, DXR)] = -1.0;
        c[(0, VX)] = -self.spacing.time_headway;
        c[(1, VX)] = 1.0;
        c[(2, DYR)] = 1.0;
        c[(3, PSI)] = 1.0;
        let d = DVector::from_column_slice(&[-self.spacing.standstill_gap, -vxl, 0.0, 0.0]);

        let wheelbase = p.lf + p.lr;
        let steer_max = self.controller.steering_max.min(p.steering_max);
        let bounds = (0..nn)
            .map(|k| {
                let v = nominal[k][VX].max(0.0);
                let (lo, hi) = self.accel_bounds(v);
                let friction = if v > 1.0 { q.friction * G * wheelbase / (v * v) } else { f64::INFINITY };
                let s = steer_max.min(friction);
                (DVector::from_column_slice(&[lo, -s]), DVector::from_column_slice(&[hi, s]))
            })
            .collect();
        // gap ≥ min_gap and gap ≥ min_gap + ttc (vxs − vxl), i.e. dxr ≤ −min_gap and
        // dxr + ttc vxs ≤ −min_gap + ttc vxl.
        let mut soft = Vec::with_capacity(2 * nn);
        for k in 1..=nn {
            let mut g = DVector::zeros(n);
            g[DXR] = 1.0;
            soft.push(SoftRow { k, g: g.clone(), h: -q.min_gap });
            if q.time_to_collision > 0.0 {
                g[VX] = q.time_to_collision;
                soft.push(SoftRow { k, g, h: -q.min_gap + q.time_to_collision * vxl });
            }
        }
        let problem = Problem {
            tau,
            nominal,
            nominal_inputs: vec![u_last.clone(); nn],
            a,
            b,
            c,
            d,
            q: DVector::from_column_slice(&[q.w_gap, q.w_speed, q.w_lateral, q.w_heading]),
            r: DVector::from_column_slice(&[q.w_accel, q.w_steering]),
            r_rate: DVector::from_column_slice(&[q.w_jerk, q.w_steering_rate]),
            last_input: u_last,
            bounds,
            rate_max: DVector::from_column_slice(&[q.jerk_max, q.steering_rate_max]),
            soft,
            slack_weights: (1e4, 1e5),
        };
        match problem.solve() {
            Ok(Plan { inputs, slack, .. }) => self.command(input, MpcState { hold: (q.every - 1) as f64, ..state }, inputs[0][0], inputs[0][1], Some(true), slack),
            Err(_) => self.fallback(input, state),
        }
    }

    /// When no plan comes: hold the steering, brake as hard as the jerk limit lets.
    fn fallback(&self, input: &ControllerInput, state: MpcState) -> MpcStep {
        let (lo, _) = self.accel_bounds(input.meas.vxs.max(0.0));
        let accel = (state.accel - self.params.jerk_max * self.dt).max(lo);
        self.command(input, state, accel, state.steering, Some(false), 0.0)
    }

    /// The command for the acceleration `accel` and the steering `steering`, and the state after.
    fn command(&self, input: &ControllerInput, state: MpcState, accel: f64, steering: f64, solved: Option<bool>, slack: f64) -> MpcStep {
        let (m, q, p) = (&input.meas, &self.params, &self.model.params);
        let can = self.model.canonical(m.vxs, m.vys, m.rs);
        let torque = ((accel - can.f0) / can.g0).clamp(p.torque_min, p.torque_max);
        let lagged = if q.model_lag { state.lagged + (accel - state.lagged) * (1.0 - (-self.dt / q.lag).exp()) } else { accel };
        MpcStep { command: Command { torque, steering }, state: MpcState { accel, steering, lagged, hold: state.hold }, solved, slack }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensing::sensors::Measurement;

    fn mpc(params: MpcParams) -> Mpc {
        Mpc::new(params, ControllerParams::default(), SpacingPolicy::default(), &VehicleParams::default(), 0.01).unwrap()
    }

    fn input(gap: f64, vxl: f64, vxs: f64, dyr: f64) -> ControllerInput {
        ControllerInput { meas: Measurement { vxl, vxs, dxr: -gap, dyr, ..Default::default() }, ..Default::default() }
    }

    #[test]
    fn at_the_desired_gap_it_holds_still() {
        // 20 m/s behind a 20 m/s leader at d0 + h v = 42 m: nothing to correct.
        let s = mpc(MpcParams::default()).step(&input(42.0, 20.0, 20.0, 0.0), MpcState::default());
        assert_eq!(s.solved, Some(true));
        assert!(s.state.accel.abs() < 1e-3 && s.command.steering.abs() < 1e-4, "{s:?}");
    }

    #[test]
    fn it_closes_a_gap_and_brakes_for_a_slower_car_within_its_limits() {
        let m = mpc(MpcParams::default());
        let far = m.step(&input(80.0, 20.0, 20.0, 0.0), MpcState::default());
        assert!(far.state.accel > 0.0, "{far:?}");
        // The first move is within the jerk limit from the last input.
        assert!(far.state.accel <= 10.0 * 0.01 + 1e-9);
        let near = m.step(&input(15.0, 10.0, 20.0, 0.0), MpcState { accel: -3.0, ..Default::default() });
        assert!(near.state.accel < -3.0 && near.state.accel >= -6.0 - 1e-9, "{near:?}");
        // Left of the leader's path: steer right.
        let left = m.step(&input(42.0, 20.0, 20.0, 0.5), MpcState::default());
        assert!(left.command.steering < 0.0, "{left:?}");
    }

    #[test]
    fn a_gap_too_short_to_keep_is_softened_not_failed() {
        let s = mpc(MpcParams::default()).step(&input(1.0, 0.0, 15.0, 0.0), MpcState::default());
        assert!(s.solved == Some(true) && s.slack > 0.0, "{s:?}");
        assert!(s.state.accel < 0.0);
    }

    #[test]
    fn between_solves_it_holds_the_plans_first_input() {
        let m = mpc(MpcParams { every: 3, ..Default::default() });
        let inp = input(60.0, 20.0, 20.0, 0.2);
        let first = m.step(&inp, MpcState::default());
        assert_eq!((first.solved, first.state.hold), (Some(true), 2.0));
        let second = m.step(&inp, first.state);
        let third = m.step(&inp, second.state);
        assert_eq!((second.solved, third.solved, third.state.hold), (None, None, 0.0));
        assert_eq!((second.command, third.command), (first.command, first.command));
        // The first step of its horizon is the held period: the jerk limit spans three periods.
        assert!(first.state.accel > 10.0 * 0.01 + 1e-6 && first.state.accel <= 10.0 * 0.03 + 1e-9, "{first:?}");
        assert_eq!(m.step(&inp, third.state).solved, Some(true));
    }

    #[test]
    fn bad_parameters_name_the_field() {
        let e = Mpc::new(MpcParams { horizon: 1, ..Default::default() }, ControllerParams::default(), SpacingPolicy::default(), &VehicleParams::default(), 0.01).unwrap_err();
        assert!(e.to_string().contains("mpc.horizon = 1"), "{e}");
        let e = MpcParams { w_accel: 0.0, ..Default::default() }.validate("mpc").unwrap_err();
        assert!(e.to_string().contains("mpc.w_accel"), "{e}");
        let e = MpcParams { step: f64::NAN, ..Default::default() }.validate("mpc").unwrap_err();
        assert!(e.to_string().contains("mpc.step"), "{e}");
    }
}
