//! The follower: a 3-DOF car (longitudinal, lateral, yaw) with linear tires.
//!
//! Equations as restated in MODEL.md ("Follower dynamics"), in the paper's canonical
//! form, eq. (1)-(4): `vx' = f0 + g0 Tc`, `vy' = f1 + g1 delta_f`, `r' = f2 + g2 delta_f`.

use nalgebra::SVector;
use serde::{Deserialize, Serialize};

use crate::error::{Interval, Result, check, inconsistent};
use crate::model::tire::{Adhesion, TireModel, ellipse_derate, lateral_force};

/// Standard gravity [m/s^2], for the tires' normal loads.
pub const GRAVITY: f64 = 9.81;

/// Body ahead of the front axle [m]: with [`REAR_OVERHANG`] and the default wheelbase, a
/// 4.6 m car. Used to place recorded vehicles (by their centres and lengths) and to draw cars.
pub const FRONT_OVERHANG: f64 = 0.9;
/// Body behind the rear axle [m].
pub const REAR_OVERHANG: f64 = 1.0;

/// Defines [`VehicleParams`] and [`VehicleOverrides`] from one list of fields, so that the
/// overrides (the reference controller's beliefs, per-vehicle differences) can never miss a
/// parameter.
macro_rules! vehicle_params {
    ($($(#[doc = $doc:literal])* $name:ident: $ty:ty = $default:expr,)*) => {
        /// Parameters of one car. Defaults: MODEL.md's mid-size passenger car (the paper prints
        /// none) with the paper's linear tires.
        #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
        #[serde(default, deny_unknown_fields)]
        pub struct VehicleParams {
            $($(#[doc = $doc])* pub $name: $ty,)*
        }

        impl Default for VehicleParams {
            fn default() -> Self {
                Self { $($name: $default,)* }
            }
        }

        /// Overrides of some [`VehicleParams`]: each field given replaces the base value, each
        /// `None` keeps it.
        #[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
        #[serde(default, deny_unknown_fields)]
        pub struct VehicleOverrides {
            $($(#[doc = $doc])* pub $name: Option<$ty>,)*
        }

        impl VehicleOverrides {
            /// `base` with these overrides applied.
            pub fn over(&self, base: &VehicleParams) -> VehicleParams {
                VehicleParams { $($name: self.$name.unwrap_or(base.$name),)* }
            }

            /// Whether nothing is overridden.
            pub fn is_empty(&self) -> bool {
                true $(&& self.$name.is_none())*
            }
        }
    };
}

vehicle_params! {
    /// Mass `m` [kg].
    mass: f64 = 1500.0,
    /// Yaw moment of inertia about the CG, `Iz` [kg m^2].
    yaw_inertia: f64 = 2500.0,
    /// CG to front axle, `lf` [m]. The follower's reference point S sits here.
    lf: f64 = 1.1,
    /// CG to rear axle, `lr` [m]. The leader's reference point Q sits here.
    lr: f64 = 1.6,
    /// Cornering stiffness of one front tire, `cf` [N/rad]; the axle gives `2 cf`.
    cornering_front: f64 = 40_000.0,
    /// Cornering stiffness of one rear tire, `cr` [N/rad]; the axle gives `2 cr`.
    cornering_rear: f64 = 40_000.0,
    /// Effective longitudinal inertia `Ieff` [kg m] (`m rw + J/rw`): `Tc/Ieff` is an acceleration.
    effective_inertia: f64 = 500.0,
    /// Rolling resistance torque `Trr` [N m].
    rolling_resistance: f64 = 60.0,
    /// Longitudinal aerodynamic drag `Cx` [kg/m].
    drag_long: f64 = 0.4,
    /// Lateral aerodynamic drag `Cy` [kg/m].
    drag_lat: f64 = 0.5,
    /// Most negative composite torque (full braking) [N m].
    torque_min: f64 = -4500.0,
    /// Largest composite torque (full drive) [N m].
    torque_max: f64 = 2000.0,
    /// Largest front steering angle magnitude [rad].
    steering_max: f64 = 0.35,
    /// Speed below which the tires turn viscous [m/s]: the slip-angle denominators are
    /// floored here and the steering authority fades linearly to zero at standstill.
    low_speed: f64 = 1.0,
    /// Tire model ([`crate::model::tire`]): `"linear"` (the paper: no friction limit), `"fiala"` or
    /// `"pacejka"` (saturating at the road's friction, with the friction ellipse).
    tire_model: TireModel = TireModel::Linear,
    /// Height of the CG above the road [m], for the longitudinal load transfer
    /// `Fx h / (lf + lr)` between the axles (0: static loads only). Friction tires only.
    cg_height: f64 = 0.0,
}

/// Why a friction setting is refused with the paper's tires.
pub const NEEDS_FRICTION_TIRES: &str =
    "has no effect with vehicle.tire_model = \"linear\" (the paper's tires never saturate); set vehicle.tire_model to \"fiala\" or \"pacejka\"";

impl VehicleParams {
    /// Checks every field; errors name `prefix.field` and the allowed range.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        let p = prefix;
        check(p, "mass", self.mass, Interval::closed(50.0, 100_000.0))?;
        check(p, "yaw_inertia", self.yaw_inertia, Interval::closed(10.0, 1e6))?;
        check(p, "lf", self.lf, Interval::closed(0.1, 10.0))?;
        check(p, "lr", self.lr, Interval::closed(0.1, 10.0))?;
        check(p, "cornering_front", self.cornering_front, Interval::closed(100.0, 1e6))?;
        check(p, "cornering_rear", self.cornering_rear, Interval::closed(100.0, 1e6))?;
        check(p, "effective_inertia", self.effective_inertia, Interval::closed(10.0, 1e6))?;
        check(p, "rolling_resistance", self.rolling_resistance, Interval::closed(0.0, 1e4))?;
        check(p, "drag_long", self.drag_long, Interval::closed(0.0, 100.0))?;
        check(p, "drag_lat", self.drag_lat, Interval::closed(0.0, 100.0))?;
        check(p, "torque_min", self.torque_min, Interval::closed_open(-1e6, 0.0))?;
        check(p, "torque_max", self.torque_max, Interval::open_closed(0.0, 1e6))?;
        if self.torque_max <= self.rolling_resistance {
            return Err(inconsistent(p, "torque_max", format!(
                "must exceed rolling_resistance ({}) so that the car can pull away",
                self.rolling_resistance
            )));
        }
        check(p, "steering_max", self.steering_max, Interval::open_closed(0.0, 1.0))?;
        check(p, "low_speed", self.low_speed, Interval::closed(0.1, 5.0))?;
        check(p, "cg_height", self.cg_height, Interval::closed(0.0, 2.0))?;
        if self.tire_model == TireModel::Linear && self.cg_height > 0.0 {
            return Err(inconsistent(p, "cg_height", NEEDS_FRICTION_TIRES));
        }
        Ok(())
    }

    /// Wheelbase `lf + lr` [m].
    pub fn wheelbase(&self) -> f64 {
        self.lf + self.lr
    }

    /// Clamps a command to the actuators' physical ranges.
    pub fn saturate(&self, cmd: Command) -> Command {
        Command {
            torque: cmd.torque.clamp(self.torque_min, self.torque_max),
            steering: cmd.steering.clamp(-self.steering_max, self.steering_max),
        }
    }
}

/// Actuator command: composite drive/brake torque `Tc` and front steering angle `delta_f`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Command {
    /// Composite torque `Tc` [N m]; negative brakes.
    pub torque: f64,
    /// Front steering angle `delta_f` [rad]; positive steers left.
    pub steering: f64,
}

/// State of the follower in the global frame and its body frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct VehicleState {
    /// CG position along the road at the start, `X` [m].
    pub x: f64,
    /// CG position to the left, `Y` [m].
    pub y: f64,
    /// Yaw angle `psi` [rad], counter-clockwise.
    pub psi: f64,
    /// Longitudinal speed `vx` [m/s] (never negative: no reversing).
    pub vx: f64,
    /// Lateral speed `vy` [m/s].
    pub vy: f64,
    /// Yaw rate `r = psi'` [rad/s].
    pub r: f64,
}

impl VehicleState {
    /// As the integrator's vector `[X, Y, psi, vx, vy, r]`.
    pub fn to_vector(&self) -> SVector<f64, 6> {
        SVector::<f64, 6>::new(self.x, self.y, self.psi, self.vx, self.vy, self.r)
    }
    /// From the integrator's vector.
    pub fn from_vector(v: &SVector<f64, 6>) -> Self {
        Self { x: v[0], y: v[1], psi: v[2], vx: v[3], vy: v[4], r: v[5] }
    }
    /// The CG's pose.
    pub fn pose(&self) -> crate::model::pose::Pose {
        crate::model::pose::Pose::new(self.x, self.y, self.psi)
    }

    /// The front axle's position, `lf` ahead of the CG.
    pub fn front_axle(&self, lf: f64) -> (f64, f64) {
        let (sin, cos) = self.psi.sin_cos();
        (self.x + lf * cos, self.y + lf * sin)
    }

    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.to_vector().iter().all(|v| v.is_finite())
    }
}

/// The canonical form of eq. (1)-(4) at one state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Canonical {
    /// Drift of `vx'` [m/s^2].
    pub f0: f64,
    /// Torque gain of `vx'`, `1/Ieff` [1/(kg m)].
    pub g0: f64,
    /// Drift of `vy'` [m/s^2].
    pub f1: f64,
    /// Steering gain of `vy'` [m/s^2/rad].
    pub g1: f64,
    /// Drift of `r'` [rad/s^2].
    pub f2: f64,
    /// Steering gain of `r'` [1/s^2].
    pub g2: f64,
}

impl Canonical {
    /// Eq. (4) at body speeds `(vx, vy, r)`; see [`VehicleModel::canonical`].
    #[inline]
    pub fn at(vx: f64, vy: f64, r: f64, p: &VehicleParams) -> Self {
        VehicleModel::new(p).canonical(vx, vy, r)
    }

    /// Longitudinal acceleration `vx'` under torque `tc`, with the standstill rule: rolling
    /// resistance and brakes hold a stopped car but never push it backwards.
    #[inline]
    pub fn vx_dot(&self, vx: f64, tc: f64) -> f64 {
        let a = self.f0 + self.g0 * tc;
        if vx <= 0.0 && a < 0.0 { 0.0 } else { a }
    }
}

/// [`VehicleParams`] with the ratios the model needs precomputed, for the hot loop, on a road
/// of given [`Adhesion`] (which only the friction tires feel).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleModel {
    /// The parameters.
    pub params: VehicleParams,
    /// The road's adhesion.
    pub adhesion: Adhesion,
    inv_mass: f64,
    inv_low_speed: f64,
    cf2: f64,
    cr2: f64,
    trr_ieff: f64,
    g0: f64,
    g1: f64,
    g2: f64,
    lf_iz: f64,
    lr_iz: f64,
    /// `m / Ieff`: the tire force the composite torque asks for per N m.
    m_ieff: f64,
    /// `mu m g`: the most longitudinal force the four tires can give.
    fx_max: f64,
    /// Static axle loads `m g lr / L`, `m g lf / L` [N].
    fz_static: (f64, f64),
    /// `h / L`: load transferred per newton of longitudinal force.
    transfer: f64,
}

impl VehicleModel {
    /// Precomputes the ratios of `p` on a dry road.
    pub fn new(p: &VehicleParams) -> Self {
        Self::on_road(p, Adhesion::default())
    }

    /// Precomputes the ratios of `p` on a road of `adhesion`.
    pub fn on_road(p: &VehicleParams, adhesion: Adhesion) -> Self {
        let (cf2, cr2) = (2.0 * p.cornering_front, 2.0 * p.cornering_rear);
        let weight = p.mass * GRAVITY;
        let l = p.wheelbase();
        Self {
            params: *p,
            adhesion,
            inv_mass: 1.0 / p.mass,
            inv_low_speed: 1.0 / p.low_speed,
            cf2,
            cr2,
            trr_ieff: p.rolling_resistance / p.effective_inertia,
            g0: 1.0 / p.effective_inertia,
            g1: cf2 / p.mass,
            g2: cf2 * p.lf / p.yaw_inertia,
            lf_iz: p.lf / p.yaw_inertia,
            lr_iz: p.lr / p.yaw_inertia,
            m_ieff: p.mass / p.effective_inertia,
            fx_max: adhesion.mu * weight,
            fz_static: (weight * p.lr / l, weight * p.lf / l),
            transfer: p.cg_height / l,
        }
    }

    /// Eq. (4) at body speeds `(vx, vy, r)`, with the low-speed regularization of MODEL.md:
    /// slip denominators floored at `low_speed`, steering authority `rho = min(1, vx/low_speed)`.
    /// Above `low_speed` this is exactly the paper's linear-tire model (with `g2 = 2 cf lf / Iz`,
    /// not the printed `lr`). It is what model-based controllers believe, whatever the plant's
    /// tires.
    #[inline(always)]
    pub fn canonical(&self, vx: f64, vy: f64, r: f64) -> Canonical {
        let p = &self.params;
        let inv_vxe = 1.0 / vx.max(p.low_speed);
        let rho = (vx * self.inv_low_speed).clamp(0.0, 1.0);
        let front = self.cf2 * (vy + p.lf * r) * inv_vxe; // front axle force without steering, negated
        let rear = self.cr2 * (vy - p.lr * r) * inv_vxe; // rear axle force, negated
        Canonical {
            f0: -self.trr_ieff - p.drag_long * vx * vx.abs() * self.inv_mass + vy * r,
            g0: self.g0,
            f1: -(front + rear + p.drag_lat * vy * vy.abs()) * self.inv_mass - vx * r,
            g1: rho * self.g1,
            f2: -self.lf_iz * front + self.lr_iz * rear,
            g2: rho * self.g2,
        }
    }

    /// [`derivative`] with the model's precomputed ratios, given `(sin psi, cos psi)`.
    #[inline(always)]
    pub fn derivative(&self, s: &VehicleState, trig: (f64, f64), cmd: &Command) -> VehicleState {
        match self.params.tire_model {
            TireModel::Linear => self.derivative_linear(s, trig, cmd),
            model => self.derivative_friction(model, s, trig, cmd),
        }
    }

    /// The paper's linear tires, in the canonical form.
    #[inline(always)]
    fn derivative_linear(&self, s: &VehicleState, (sin, cos): (f64, f64), cmd: &Command) -> VehicleState {
        let c = self.canonical(s.vx, s.vy, s.r);
        VehicleState {
            x: s.vx * cos - s.vy * sin,
            y: s.vx * sin + s.vy * cos,
            psi: s.r,
            vx: c.vx_dot(s.vx, cmd.torque), // eq. (1)
            vy: c.f1 + c.g1 * cmd.steering, // eq. (2)
            r: c.f2 + c.g2 * cmd.steering,  // eq. (3)
        }
    }

    /// The tire forces of friction tires ([`crate::model::tire`]) in state `s` under `cmd`: the tire
    /// force the torque asks for, `m Tc / Ieff`, is limited to `mu m g` and split between the
    /// axles in proportion to their loads (an ideal brake balance and all-wheel drive), the
    /// loads shift by `Fx h / L`, and each axle's lateral force is derated by the friction
    /// ellipse. Slip angles and the low-speed fade are the linear model's.
    #[inline(always)]
    pub fn tire_forces(&self, model: TireModel, s: &VehicleState, cmd: &Command) -> TireForces {
        let p = &self.params;
        let inv_vxe = 1.0 / s.vx.max(p.low_speed);
        let rho = (s.vx * self.inv_low_speed).clamp(0.0, 1.0);
        let alpha_f = rho * cmd.steering - (s.vy + p.lf * s.r) * inv_vxe;
        let alpha_r = -(s.vy - p.lr * s.r) * inv_vxe;
        let fx = (self.m_ieff * cmd.torque).clamp(-self.fx_max, self.fx_max);
        let shift = fx * self.transfer;
        let fz = ((self.fz_static.0 - shift).max(0.0), (self.fz_static.1 + shift).max(0.0));
        let usage = fx / self.fx_max;
        let derate = ellipse_derate(usage);
        let weight = fz.0 + fz.1;
        TireForces {
            fx: (fx * fz.0 / weight, fx * fz.1 / weight),
            fy: (
                derate * lateral_force(model, alpha_f, self.cf2, fz.0, &self.adhesion),
                derate * lateral_force(model, alpha_r, self.cr2, fz.1, &self.adhesion),
            ),
            fz,
        }
    }

    /// The plant with friction tires: [`VehicleModel::tire_forces`], with rolling resistance,
    /// drag and the standstill rule of the linear model.
    #[inline(always)]
    fn derivative_friction(&self, model: TireModel, s: &VehicleState, (sin, cos): (f64, f64), cmd: &Command) -> VehicleState {
        let p = &self.params;
        let f = self.tire_forces(model, s, cmd);
        let ax = (f.fx.0 + f.fx.1) * self.inv_mass - self.trr_ieff - p.drag_long * s.vx * s.vx.abs() * self.inv_mass + s.vy * s.r;
        VehicleState {
            x: s.vx * cos - s.vy * sin,
            y: s.vx * sin + s.vy * cos,
            psi: s.r,
            vx: if s.vx <= 0.0 && ax < 0.0 { 0.0 } else { ax },
            vy: (f.fy.0 + f.fy.1 - p.drag_lat * s.vy * s.vy.abs()) * self.inv_mass - s.vx * s.r,
            r: (p.lf * f.fy.0 - p.lr * f.fy.1) / p.yaw_inertia,
        }
    }
}

/// The forces of the front and rear axles `(front, rear)` [N].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TireForces {
    /// Longitudinal forces.
    pub fx: (f64, f64),
    /// Lateral forces.
    pub fy: (f64, f64),
    /// Normal loads.
    pub fz: (f64, f64),
}

/// Time derivative of the follower's state under `cmd` (held constant) on a dry road: eq.
/// (1)-(3) (or the friction tires' forces) plus the global-frame kinematics
/// `X' = vx cos psi - vy sin psi`, `Y' = vx sin psi + vy cos psi`.
#[inline]
pub fn derivative(s: &VehicleState, cmd: &Command, p: &VehicleParams) -> VehicleState {
    VehicleModel::new(p).derivative(s, s.psi.sin_cos(), cmd)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The force form of MODEL.md, written out independently of `Canonical`.
    fn force_form(vx: f64, vy: f64, r: f64, cmd: Command, p: &VehicleParams) -> (f64, f64, f64) {
        let alpha_f = cmd.steering - (vy + p.lf * r) / vx;
        let alpha_r = -(vy - p.lr * r) / vx;
        let fyf = 2.0 * p.cornering_front * alpha_f;
        let fyr = 2.0 * p.cornering_rear * alpha_r;
        let ax = (cmd.torque - p.rolling_resistance) / p.effective_inertia - p.drag_long * vx * vx.abs() / p.mass + vy * r;
        let ay = (fyf + fyr - p.drag_lat * vy * vy.abs()) / p.mass - vx * r;
        let yaw = (p.lf * fyf - p.lr * fyr) / p.yaw_inertia;
        (ax, ay, yaw)
    }

    #[test]
    fn canonical_form_matches_force_form_above_low_speed() {
        let p = VehicleParams::default();
        for &(vx, vy, r, tc, d) in &[
            (16.66, 0.0, 0.0, 0.0, 0.0),
            (20.0, 0.3, -0.1, 800.0, 0.02),
            (5.0, -0.5, 0.4, -3000.0, -0.2),
            (1.0, 0.1, 0.05, 100.0, 0.3),
        ] {
            let cmd = Command { torque: tc, steering: d };
            let s = VehicleState { vx, vy, r, ..Default::default() };
            let dot = derivative(&s, &cmd, &p);
            let (ax, ay, yaw) = force_form(vx, vy, r, cmd, &p);
            assert!((dot.vx - ax).abs() < 1e-12 && (dot.vy - ay).abs() < 1e-12 && (dot.r - yaw).abs() < 1e-12);
        }
    }

    #[test]
    fn canonical_gains_by_hand() {
        let p = VehicleParams::default();
        let c = Canonical::at(16.66, 0.0, 0.0, &p);
        assert!((c.g0 - 1.0 / 500.0).abs() < 1e-15);
        assert!((c.g1 - 80_000.0 / 1500.0).abs() < 1e-12);
        // g2 = 2 cf lf / Iz (MODEL.md's correction of the printed lr).
        assert!((c.g2 - 80_000.0 * 1.1 / 2500.0).abs() < 1e-12);
        // Straight running: rolling resistance plus drag only.
        assert!((c.f0 - (-60.0 / 500.0 - 0.4 * 16.66 * 16.66 / 1500.0)).abs() < 1e-12);
        assert_eq!((c.f1, c.f2), (0.0, 0.0));
    }

    #[test]
    fn drag_opposes_motion_in_both_directions() {
        let p = VehicleParams { rolling_resistance: 0.0, ..Default::default() };
        let plus = Canonical::at(10.0, 1.0, 0.0, &p);
        let minus = Canonical::at(10.0, -1.0, 0.0, &p);
        assert!(plus.f0 < 0.0);
        // Lateral drag (and tires) oppose vy of either sign.
        assert!(plus.f1 < 0.0 && minus.f1 > 0.0);
    }

    #[test]
    fn standstill_holds_and_drive_pulls_away() {
        let p = VehicleParams::default();
        let c = Canonical::at(0.0, 0.0, 0.0, &p);
        assert_eq!(c.vx_dot(0.0, 0.0), 0.0, "rolling resistance must not reverse a stopped car");
        assert_eq!(c.vx_dot(0.0, p.torque_min), 0.0, "brakes must not reverse a stopped car");
        assert_eq!(c.vx_dot(0.0, 0.9 * p.rolling_resistance), 0.0);
        assert!(c.vx_dot(0.0, 2.0 * p.rolling_resistance) > 0.0);
        // Steering at standstill exerts nothing.
        let d = derivative(&VehicleState::default(), &Command { torque: 0.0, steering: 0.35 }, &p);
        assert_eq!(d, VehicleState::default());
    }

    #[test]
    fn validation_names_field_and_range() {
        let bad = VehicleParams { mass: -1.0, ..Default::default() };
        let msg = bad.validate("vehicle").unwrap_err().to_string();
        assert!(msg.contains("vehicle.mass") && msg.contains("[50, 100000]"), "{msg}");
        let bad = VehicleParams { lf: f64::NAN, ..Default::default() };
        assert!(bad.validate("vehicle").unwrap_err().to_string().contains("vehicle.lf = NaN"));
        let bad = VehicleParams { torque_max: 50.0, ..Default::default() };
        assert!(bad.validate("vehicle").unwrap_err().to_string().contains("rolling_resistance"));
        VehicleParams::default().validate("vehicle").unwrap();
    }
}
