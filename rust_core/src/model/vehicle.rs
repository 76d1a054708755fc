//! The follower: a 3-DOF car (longitudinal, lateral, yaw) with linear tires.
//!
//! Equations as restated in MODEL.md ("Follower dynamics"), in the paper's canonical
//! form, eq. (1)-(4): `vx' = f0 + g0 Tc`, `vy' = f1 + g1 delta_f`, `r' = f2 + g2 delta_f`.

use nalgebra::SVector;
use serde::{Deserialize, Serialize};

use crate::error::{Interval, Result, check, inconsistent};
use crate::model::integrate::{Field, Integrable, rk4};
use crate::model::lanes::Real;
use crate::model::pose::sin_cos_near;
use crate::model::tire::{Adhesion, TireModel, ellipse_derate, lateral_force};

/// Standard gravity [m/s^2], for the tires' normal loads.
pub const GRAVITY: f64 = 9.81;

/// Body ahead of the front axle [m]: with [`REAR_OVERHANG`] and the default wheelbase, a
/// 4.6 m car. Used to place recorded vehicles (by their centres and lengths) and to draw cars.
pub const FRONT_OVERHANG: f64 = 0.9;
/// Body behind the rear axle [m].
pub const REAR_OVERHANG: f64 = 1.0;
/// The car's width [m]: to draw cars and to place a protocol's offset target.
pub const WIDTH: f64 = 1.8;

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
pub struct Command<L = f64> {
    /// Composite torque `Tc` [N m]; negative brakes.
    pub torque: L,
    /// Front steering angle `delta_f` [rad]; positive steers left.
    pub steering: L,
}

/// State of the follower in the global frame and its body frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct VehicleState<L = f64> {
    /// CG position along the road at the start, `X` [m].
    pub x: L,
    /// CG position to the left, `Y` [m].
    pub y: L,
    /// Yaw angle `psi` [rad], counter-clockwise.
    pub psi: L,
    /// Longitudinal speed `vx` [m/s] (never negative: no reversing).
    pub vx: L,
    /// Lateral speed `vy` [m/s].
    pub vy: L,
    /// Yaw rate `r = psi'` [rad/s].
    pub r: L,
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

    /// This state in every lane.
    pub fn splat<L: Real>(&self) -> VehicleState<L> {
        VehicleState { x: L::splat(self.x), y: L::splat(self.y), psi: L::splat(self.psi), vx: L::splat(self.vx), vy: L::splat(self.vy), r: L::splat(self.r) }
    }
}

impl<L: Real> VehicleState<L> {
    /// Lane `i`.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn lane(&self, i: usize) -> VehicleState {
        VehicleState { x: self.x.lane(i), y: self.y.lane(i), psi: self.psi.lane(i), vx: self.vx.lane(i), vy: self.vy.lane(i), r: self.r.lane(i) }
    }

    /// Sets lane `i`.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn set_lane(&mut self, i: usize, s: &VehicleState) {
        self.x.set_lane(i, s.x);
        self.y.set_lane(i, s.y);
        self.psi.set_lane(i, s.psi);
        self.vx.set_lane(i, s.vx);
        self.vy.set_lane(i, s.vy);
        self.r.set_lane(i, s.r);
    }
}

impl<L: Real> Integrable<L> for VehicleState<L> {
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn add_scaled(&self, k: &Self, h: L) -> Self {
        Self { x: self.x + k.x * h, y: self.y + k.y * h, psi: self.psi + k.psi * h, vx: self.vx + k.vx * h, vy: self.vy + k.vy * h, r: self.r + k.r * h }
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn rk4_sum(&self, k1: &Self, k2: &Self, k3: &Self, k4: &Self, w: L) -> Self {
        let two = L::splat(2.0);
        let f = |x: L, a: L, b: L, c: L, d: L| x + (a + (b + c) * two + d) * w;
        Self {
            x: f(self.x, k1.x, k2.x, k3.x, k4.x),
            y: f(self.y, k1.y, k2.y, k3.y, k4.y),
            psi: f(self.psi, k1.psi, k2.psi, k3.psi, k4.psi),
            vx: f(self.vx, k1.vx, k2.vx, k3.vx, k4.vx),
            vy: f(self.vy, k1.vy, k2.vy, k3.vy, k4.vy),
            r: f(self.r, k1.r, k2.r, k3.r, k4.r),
        }
    }
}

impl<L: Real> Command<L> {
    /// Lane `i`.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn lane(&self, i: usize) -> Command {
        Command { torque: self.torque.lane(i), steering: self.steering.lane(i) }
    }

    /// Sets lane `i`.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn set_lane(&mut self, i: usize, c: &Command) {
        self.torque.set_lane(i, c.torque);
        self.steering.set_lane(i, c.steering);
    }
}

/// The canonical form of eq. (1)-(4) at one state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Canonical<L = f64> {
    /// Drift of `vx'` [m/s^2].
    pub f0: L,
    /// Torque gain of `vx'`, `1/Ieff` [1/(kg m)].
    pub g0: L,
    /// Drift of `vy'` [m/s^2].
    pub f1: L,
    /// Steering gain of `vy'` [m/s^2/rad].
    pub g1: L,
    /// Drift of `r'` [rad/s^2].
    pub f2: L,
    /// Steering gain of `r'` [1/s^2].
    pub g2: L,
}

impl Canonical {
    /// Eq. (4) at body speeds `(vx, vy, r)`; see [`Plant::canonical`].
    #[inline]
    pub fn at(vx: f64, vy: f64, r: f64, p: &VehicleParams) -> Self {
        VehicleModel::new(p).canonical(vx, vy, r)
    }
}

impl<L: Real> Canonical<L> {
    /// Longitudinal acceleration `vx'` under torque `tc`, with the standstill rule: rolling
    /// resistance and brakes hold a stopped car but never push it backwards.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn vx_dot(&self, vx: L, tc: L) -> L {
        let a = self.f0 + self.g0 * tc;
        standstill(vx, a)
    }
}

/// `a`, except 0 for a stopped car (`vx <= 0`) that `a` would push backwards.
#[cfg_attr(not(debug_assertions), inline(always))]
fn standstill<L: Real>(vx: L, a: L) -> L {
    let zero = L::splat(0.0);
    L::select(vx.le(zero) & a.lt(zero), zero, a)
}

/// Which tires the lanes of a [`Plant`] have: all one model (the usual case: a batch of envs of
/// one configuration), or a mix (each lane's forces are then its own model's).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Tires<L: Real> {
    /// Every lane the same model.
    All(TireModel),
    /// Lanes of different models: which are linear and which Fiala's (the others Pacejka's).
    Mixed {
        /// The linear lanes.
        linear: L::Mask,
        /// Fiala's lanes.
        fiala: L::Mask,
    },
}

/// [`VehicleParams`] with the ratios the model needs precomputed, on a road of given adhesion,
/// in the number type of the physics: one car, or one per lane of a group of envs
/// ([`crate::model::lanes`]). Eq. (1)-(4), the friction tires and RK4 on it are written once,
/// here.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plant<L: Real = f64> {
    /// The tire models.
    pub tires: Tires<L>,
    low_speed: L,
    inv_low_speed: L,
    lf: L,
    lr: L,
    drag_long: L,
    drag_lat: L,
    yaw_inertia: L,
    inv_mass: L,
    cf2: L,
    cr2: L,
    trr_ieff: L,
    g0: L,
    g1: L,
    g2: L,
    lf_iz: L,
    lr_iz: L,
    /// `m / Ieff`: the tire force the composite torque asks for per N m.
    m_ieff: L,
    /// `mu m g`: the most longitudinal force the four tires can give.
    fx_max: L,
    /// Static axle loads `m g lr / L`, `m g lf / L` [N].
    fz_front: L,
    fz_rear: L,
    /// `h / L`: load transferred per newton of longitudinal force.
    transfer: L,
    /// The road's adhesion.
    mu: L,
    shape_c: L,
    shape_e: L,
}

impl<L: Real> Plant<L> {
    /// Lane `i` is `models[i]`'s plant (`models` has one car per lane).
    pub fn gather(models: &[&VehicleModel]) -> Self {
        let f = |g: fn(&Plant) -> f64| L::from_fn(|i| g(&models[i].plant));
        let tire = |i: usize| models[i].params.tire_model;
        let first = tire(0);
        let tires = if (0..L::LANES).all(|i| tire(i) == first) {
            Tires::All(first)
        } else {
            Tires::Mixed { linear: L::mask_from_fn(|i| tire(i) == TireModel::Linear), fiala: L::mask_from_fn(|i| tire(i) == TireModel::Fiala) }
        };
        Self {
            tires,
            low_speed: f(|p| p.low_speed),
            inv_low_speed: f(|p| p.inv_low_speed),
            lf: f(|p| p.lf),
            lr: f(|p| p.lr),
            drag_long: f(|p| p.drag_long),
            drag_lat: f(|p| p.drag_lat),
            yaw_inertia: f(|p| p.yaw_inertia),
            inv_mass: f(|p| p.inv_mass),
            cf2: f(|p| p.cf2),
            cr2: f(|p| p.cr2),
            trr_ieff: f(|p| p.trr_ieff),
            g0: f(|p| p.g0),
            g1: f(|p| p.g1),
            g2: f(|p| p.g2),
            lf_iz: f(|p| p.lf_iz),
            lr_iz: f(|p| p.lr_iz),
            m_ieff: f(|p| p.m_ieff),
            fx_max: f(|p| p.fx_max),
            fz_front: f(|p| p.fz_front),
            fz_rear: f(|p| p.fz_rear),
            transfer: f(|p| p.transfer),
            mu: f(|p| p.mu),
            shape_c: f(|p| p.shape_c),
            shape_e: f(|p| p.shape_e),
        }
    }

    /// Eq. (4) at body speeds `(vx, vy, r)`, with the low-speed regularization of MODEL.md:
    /// slip denominators floored at `low_speed`, steering authority `rho = min(1, vx/low_speed)`.
    /// Above `low_speed` this is exactly the paper's linear-tire model (with `g2 = 2 cf lf / Iz`,
    /// not the printed `lr`). It is what model-based controllers believe, whatever the plant's
    /// tires.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn canonical(&self, vx: L, vy: L, r: L) -> Canonical<L> {
        let inv_vxe = L::splat(1.0) / vx.max(self.low_speed);
        let rho = (vx * self.inv_low_speed).clamp(L::splat(0.0), L::splat(1.0));
        let front = self.cf2 * (vy + self.lf * r) * inv_vxe; // front axle force without steering, negated
        let rear = self.cr2 * (vy - self.lr * r) * inv_vxe; // rear axle force, negated
        Canonical {
            f0: -self.trr_ieff - self.drag_long * vx * vx.abs() * self.inv_mass + vy * r,
            g0: self.g0,
            f1: -(front + rear + self.drag_lat * vy * vy.abs()) * self.inv_mass - vx * r,
            g1: rho * self.g1,
            f2: -self.lf_iz * front + self.lr_iz * rear,
            g2: rho * self.g2,
        }
    }

    /// The time derivative of state `s` under `cmd`, given `(sin psi, cos psi)`: eq. (1)-(3) (or
    /// the friction tires' forces) plus the global-frame kinematics `X' = vx cos psi - vy sin
    /// psi`, `Y' = vx sin psi + vy cos psi`.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn derivative(&self, s: &VehicleState<L>, trig: (L, L), cmd: &Command<L>) -> VehicleState<L> {
        match self.tires {
            Tires::All(TireModel::Linear) => self.derivative_linear(s, trig, cmd),
            Tires::All(model) => self.derivative_friction(model, s, trig, cmd),
            Tires::Mixed { linear, fiala } => {
                let (lin, fia, mf) = (self.derivative_linear(s, trig, cmd), self.derivative_friction(TireModel::Fiala, s, trig, cmd), self.derivative_friction(TireModel::Pacejka, s, trig, cmd));
                let pick = |a: fn(&VehicleState<L>) -> L| L::select(linear, a(&lin), L::select(fiala, a(&fia), a(&mf)));
                VehicleState { x: pick(|v| v.x), y: pick(|v| v.y), psi: pick(|v| v.psi), vx: pick(|v| v.vx), vy: pick(|v| v.vy), r: pick(|v| v.r) }
            }
        }
    }

    /// The paper's linear tires, in the canonical form.
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn derivative_linear(&self, s: &VehicleState<L>, (sin, cos): (L, L), cmd: &Command<L>) -> VehicleState<L> {
        let c = self.canonical(s.vx, s.vy, s.r);
        VehicleState {
            x: s.vx * cos - s.vy * sin,
            y: s.vx * sin + s.vy * cos,
            psi: s.r,
            vx: c.vx_dot(s.vx, cmd.torque),     // eq. (1)
            vy: c.f1 + c.g1 * cmd.steering,     // eq. (2)
            r: c.f2 + c.g2 * cmd.steering,      // eq. (3)
        }
    }

    /// The tire forces of friction tires ([`crate::model::tire`]) in state `s` under `cmd`: the
    /// tire force the torque asks for, `m Tc / Ieff`, is limited to `mu m g` and split between
    /// the axles in proportion to their loads (an ideal brake balance and all-wheel drive), the
    /// loads shift by `Fx h / L`, and each axle's lateral force is derated by the friction
    /// ellipse. Slip angles and the low-speed fade are the linear model's.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn tire_forces(&self, model: TireModel, s: &VehicleState<L>, cmd: &Command<L>) -> TireForces<L> {
        let inv_vxe = L::splat(1.0) / s.vx.max(self.low_speed);
        let rho = (s.vx * self.inv_low_speed).clamp(L::splat(0.0), L::splat(1.0));
        let alpha_f = rho * cmd.steering - (s.vy + self.lf * s.r) * inv_vxe;
        let alpha_r = -(s.vy - self.lr * s.r) * inv_vxe;
        let fx = (self.m_ieff * cmd.torque).clamp(-self.fx_max, self.fx_max);
        let shift = fx * self.transfer;
        let zero = L::splat(0.0);
        let fz = ((self.fz_front - shift).max(zero), (self.fz_rear + shift).max(zero));
        let usage = fx / self.fx_max;
        let derate = ellipse_derate(usage);
        let weight = fz.0 + fz.1;
        let adhesion = (self.mu, self.shape_c, self.shape_e);
        TireForces {
            fx: (fx * fz.0 / weight, fx * fz.1 / weight),
            fy: (derate * lateral_force(model, alpha_f, self.cf2, fz.0, adhesion), derate * lateral_force(model, alpha_r, self.cr2, fz.1, adhesion)),
            fz,
        }
    }

    /// The plant with friction tires: [`Plant::tire_forces`], with rolling resistance, drag and
    /// the standstill rule of the linear model.
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn derivative_friction(&self, model: TireModel, s: &VehicleState<L>, (sin, cos): (L, L), cmd: &Command<L>) -> VehicleState<L> {
        let f = self.tire_forces(model, s, cmd);
        let ax = (f.fx.0 + f.fx.1) * self.inv_mass - self.trr_ieff - self.drag_long * s.vx * s.vx.abs() * self.inv_mass + s.vy * s.r;
        VehicleState {
            x: s.vx * cos - s.vy * sin,
            y: s.vx * sin + s.vy * cos,
            psi: s.r,
            vx: standstill(s.vx, ax),
            vy: (f.fy.0 + f.fy.1 - self.drag_lat * s.vy * s.vy.abs()) * self.inv_mass - s.vx * s.r,
            r: (self.lf * f.fy.0 - self.lr * f.fy.1) / self.yaw_inertia,
        }
    }

    /// One RK4 step of `dt` from `s` under `cmd` held over it, given `trig = (sin, cos)` of
    /// `s.psi` (exact): the stages' trigonometry from it by [`sin_cos_near`]. Returns the new
    /// state, never reversing (a car braking to a stop stays stopped, MODEL.md "Low speed"),
    /// and the trigonometry of its heading from `trig` likewise.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn step(&self, s: &VehicleState<L>, trig: (L, L), cmd: &Command<L>, dt: f64) -> (VehicleState<L>, (L, L)) {
        let psi0 = s.psi;
        let mut next = rk4(&Stage { plant: self, psi0, trig, cmd }, 0.0, s, dt);
        next.vx = next.vx.max(L::splat(0.0));
        let trig1 = sin_cos_near(next.psi, psi0, trig);
        (next, trig1)
    }
}

/// The plant's right-hand side over one RK4 step: `cmd` held, the stages' trigonometry near
/// the step start's exact `trig` of `psi0`.
struct Stage<'a, L: Real> {
    plant: &'a Plant<L>,
    psi0: L,
    trig: (L, L),
    cmd: &'a Command<L>,
}

impl<L: Real> Field<VehicleState<L>> for Stage<'_, L> {
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn at(&self, _t: f64, x: &VehicleState<L>) -> VehicleState<L> {
        self.plant.derivative(x, sin_cos_near(x.psi, self.psi0, self.trig), self.cmd)
    }
}

/// [`VehicleParams`] with the ratios the model needs precomputed, for one car on a road of
/// given [`Adhesion`] (which only the friction tires feel): its [`Plant`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleModel {
    /// The parameters.
    pub params: VehicleParams,
    /// The road's adhesion.
    pub adhesion: Adhesion,
    /// The precomputed plant.
    pub plant: Plant,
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
        let plant = Plant {
            tires: Tires::All(p.tire_model),
            low_speed: p.low_speed,
            inv_low_speed: 1.0 / p.low_speed,
            lf: p.lf,
            lr: p.lr,
            drag_long: p.drag_long,
            drag_lat: p.drag_lat,
            yaw_inertia: p.yaw_inertia,
            inv_mass: 1.0 / p.mass,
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
            fz_front: weight * p.lr / l,
            fz_rear: weight * p.lf / l,
            transfer: p.cg_height / l,
            mu: adhesion.mu,
            shape_c: adhesion.shape_c,
            shape_e: adhesion.shape_e,
        };
        Self { params: *p, adhesion, plant }
    }

    /// Eq. (4) at body speeds `(vx, vy, r)` ([`Plant::canonical`]).
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn canonical(&self, vx: f64, vy: f64, r: f64) -> Canonical {
        self.plant.canonical(vx, vy, r)
    }

    /// The time derivative of `s` under `cmd`, given `(sin psi, cos psi)` ([`Plant::derivative`]).
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn derivative(&self, s: &VehicleState, trig: (f64, f64), cmd: &Command) -> VehicleState {
        self.plant.derivative(s, trig, cmd)
    }

    /// The tire forces of friction tires ([`Plant::tire_forces`]).
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn tire_forces(&self, model: TireModel, s: &VehicleState, cmd: &Command) -> TireForces {
        self.plant.tire_forces(model, s, cmd)
    }
}

/// The forces of the front and rear axles `(front, rear)` [N].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TireForces<L = f64> {
    /// Longitudinal forces.
    pub fx: (L, L),
    /// Lateral forces.
    pub fy: (L, L),
    /// Normal loads.
    pub fz: (L, L),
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
