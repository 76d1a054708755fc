//! The friction tires against physics (textbook outcomes, not the code's own formulas): braking
//! distances on ice and snow, the lateral-acceleration limit of a steady circle, agreement with
//! the paper's linear tires at small slip, and the friction ellipse under braking in a turn.
//! The plant is integrated as the simulation does: RK4 at 1 kHz.

use carfollow_core::model::integrate::rk4;
use carfollow_core::model::tire::TireModel;
use carfollow_core::road::Surface;
use carfollow_core::model::vehicle::{Command, GRAVITY, VehicleModel, VehicleParams, VehicleState};

const DT: f64 = 1e-3;

fn model(tire: TireModel, surface: Surface, edit: impl FnOnce(&mut VehicleParams)) -> VehicleModel {
    let mut p = VehicleParams { tire_model: tire, ..Default::default() };
    edit(&mut p);
    VehicleModel::on_road(&p, surface.adhesion())
}

fn step(m: &VehicleModel, s: &VehicleState, cmd: &Command) -> VehicleState {
    let rhs = |_t: f64, x: &nalgebra::SVector<f64, 6>| {
        let v = VehicleState::from_vector(x);
        m.derivative(&v, v.psi.sin_cos(), cmd).to_vector()
    };
    let mut next = VehicleState::from_vector(&rk4(&rhs, 0.0, &s.to_vector(), DT));
    next.vx = next.vx.max(0.0);
    next
}

/// Stopping distance [m] from `v0` under a constant deceleration `a` plus drag `k v^2`
/// (closed form of `v dv / (a + k v^2)` from `v0` to 0).
fn stopping_distance(v0: f64, a: f64, k: f64) -> f64 {
    (1.0 + k * v0 * v0 / a).ln() / (2.0 * k)
}

fn brake_to_standstill(m: &VehicleModel, v0: f64) -> f64 {
    let mut s = VehicleState { vx: v0, ..Default::default() };
    let full = Command { torque: m.params.torque_min, steering: 0.0 };
    for _ in 0..200_000 {
        s = step(m, &s, &full);
        if s.vx == 0.0 {
            return s.x;
        }
    }
    panic!("never stopped");
}

#[test]
fn full_braking_on_ice_and_snow_stops_where_mu_g_says() {
    for tire in [TireModel::Fiala, TireModel::Pacejka] {
        for (surface, cg_height) in [(Surface::Ice, 0.0), (Surface::Ice, 0.55), (Surface::Snow, 0.0)] {
            let m = model(tire, surface, |p| p.cg_height = cg_height);
            let p = &m.params;
            let mu = surface.peak_mu();
            // Tires at the friction limit, plus rolling resistance and drag.
            let expected = stopping_distance(20.0, mu * GRAVITY + p.rolling_resistance / p.effective_inertia, p.drag_long / p.mass);
            let got = brake_to_standstill(&m, 20.0);
            assert!((got / expected - 1.0).abs() < 0.05, "{tire:?} on {surface:?} (h = {cg_height}): {got:.1} m vs {expected:.1} m");
            // About v^2 / (2 mu g): on ice a car cannot brake at 7 m/s^2.
            assert!(got > 20.0f64.powi(2) / (2.0 * (mu * GRAVITY + 0.2)), "{got}");
        }
        // On a dry road full braking (9 m/s^2) is within the tires' grip: the torque limits it.
        let m = model(tire, Surface::Dry, |_| {});
        let p = m.params;
        let torque_limited = stopping_distance(20.0, (-p.torque_min + p.rolling_resistance) / p.effective_inertia, p.drag_long / p.mass);
        assert!((brake_to_standstill(&m, 20.0) / torque_limited - 1.0).abs() < 0.01);
    }
}

/// Constant speed, steering ramped slowly (ISO 4138's quasi-steady circle): the largest
/// steady lateral acceleration reached [m/s^2].
fn steady_circle_limit(m: &VehicleModel, speed: f64) -> f64 {
    let mut s = VehicleState { vx: speed, ..Default::default() };
    let ramp = 60.0; // s to full steering
    let mut best: f64 = 0.0;
    for k in 0..(ramp / DT) as usize {
        let steering = m.params.steering_max * (k as f64 * DT / ramp);
        // Hold the speed: torque from a P law on the speed error.
        let torque = (m.params.effective_inertia * (0.12 + 0.02 * speed + 2.0 * (speed - s.vx))).clamp(m.params.torque_min, m.params.torque_max);
        let cmd = Command { torque, steering };
        s = step(m, &s, &cmd);
        let d = m.derivative(&s, s.psi.sin_cos(), &cmd);
        // Quasi-steady samples only (not the transient of a spin): lateral acceleration vy' + vx r.
        if (s.vx - speed).abs() < 0.05 * speed && d.r.abs() < 0.05 {
            best = best.max(d.vy + s.vx * s.r);
        }
        if s.r.abs() > 2.0 {
            break; // spun
        }
    }
    best
}

#[test]
fn a_steady_circle_saturates_lateral_acceleration_at_mu_g() {
    for tire in [TireModel::Fiala, TireModel::Pacejka] {
        // Dry grip needs more steering than the default rack's 0.35 rad with these soft tires.
        for (surface, speed, steering_max) in [(Surface::Dry, 25.0, 0.7), (Surface::Wet, 20.0, 0.7), (Surface::Snow, 15.0, 0.35), (Surface::Ice, 10.0, 0.35)] {
            let m = model(tire, surface, |p| p.steering_max = steering_max);
            let limit = surface.peak_mu() * GRAVITY;
            let got = steady_circle_limit(&m, speed);
            assert!(got > 0.95 * limit && got < limit * (1.0 + 1e-9), "{tire:?} on {surface:?}: {got:.3} vs mu g = {limit:.3}");
        }
    }
    // The paper's linear tires know no limit: far beyond snow's grip at the same steering.
    let linear = model(TireModel::Linear, Surface::Dry, |_| {});
    assert!(steady_circle_limit(&linear, 15.0) > 2.0 * 0.3 * GRAVITY);
}

#[test]
fn at_small_slip_the_friction_tires_match_the_linear_ones() {
    let linear = model(TireModel::Linear, Surface::Dry, |_| {});
    for tire in [TireModel::Fiala, TireModel::Pacejka] {
        for surface in Surface::ALL {
            let m = model(tire, surface, |_| {});
            // A 1.5 s steering step of 0.002 rad at 20 m/s: lateral acceleration and yaw rate.
            let (mut a, mut b) = (VehicleState { vx: 20.0, ..Default::default() }, VehicleState { vx: 20.0, ..Default::default() });
            let cmd = Command { torque: 60.0, steering: 0.002 * surface.peak_mu() };
            for _ in 0..1500 {
                a = step(&linear, &a, &cmd);
                b = step(&m, &b, &cmd);
            }
            let (ay_lin, ay) = (a.vx * a.r, b.vx * b.r);
            assert!((ay / ay_lin - 1.0).abs() < 0.01, "{tire:?} on {surface:?}: {ay} vs {ay_lin}");
            assert!((b.r / a.r - 1.0).abs() < 0.01);
        }
    }
}

#[test]
fn braking_in_a_turn_on_snow_uses_up_the_friction_ellipse() {
    for (tire, cg_height) in [(TireModel::Fiala, 0.0), (TireModel::Pacejka, 0.0), (TireModel::Fiala, 0.55), (TireModel::Pacejka, 0.55)] {
        let m = model(tire, Surface::Snow, |p| p.cg_height = cg_height);
        let mu = 0.3;
        // A state cornering at about 70% of the grip.
        let s = VehicleState { vx: 15.0, vy: -0.1, r: 0.09, ..Default::default() };
        let steering = 0.05;
        let mut last_fy = f64::INFINITY;
        for k in 0..=20 {
            let torque = m.params.torque_min * k as f64 / 20.0 * 0.4; // up to 0.4 * full: beyond mu g on snow
            let f = m.tire_forces(tire, &s, &Command { torque, steering });
            let fy = f.fy.0 + f.fy.1;
            // (With load transfer a saturated front axle may first gain from the load it takes.)
            assert!(cg_height > 0.0 || fy < last_fy + 1e-9, "lateral force must drop as braking rises: {fy} after {last_fy}");
            last_fy = fy;
            for (fx, fy, fz) in [(f.fx.0, f.fy.0, f.fz.0), (f.fx.1, f.fy.1, f.fz.1)] {
                let used = (fx / (mu * fz)).powi(2) + (fy / (mu * fz)).powi(2);
                assert!(used <= 1.0 + 1e-9, "outside the ellipse: {used}");
            }
            // Load moves to the front axle under braking.
            assert!(f.fz.0 >= m.tire_forces(tire, &s, &Command { torque: 0.0, steering }).fz.0);
        }
        // At full braking the tires have no lateral force left: the ellipse is used up.
        assert!(last_fy.abs() < 1e-6, "{last_fy}");
    }
}
