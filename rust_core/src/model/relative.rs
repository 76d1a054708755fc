//! Relative kinematics of the pair, paper eq. (5)-(8) in MODEL.md's conventions.
//!
//! `(dxr, dyr) = R(psi_l)^T (S - Q)`: the follower's front-axle point S seen from the
//! leader's rear-axle point Q in the leader's body frame, so `dxr < 0` while following;
//! `psi_r = psi_l - psi_s`. The leader is kinematic, so `vyl = vyl' = 0` throughout.

use crate::model::lanes::Real;
use crate::model::pose::{Pose, wrap_angle};
use crate::model::vehicle::{Canonical, VehicleParams};

/// Relative position and heading of the pair.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Relative<L = f64> {
    /// Longitudinal offset of S from Q in the leader frame, `dxr` [m] (negative: behind).
    pub dxr: L,
    /// Lateral offset of S from Q in the leader frame, `dyr` [m] (positive: to the left).
    pub dyr: L,
    /// Relative heading `psi_r = psi_l - psi_s` [rad], wrapped to (-pi, pi].
    pub psi_r: L,
}

/// First time derivatives of [`Relative`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RelativeRates {
    /// `dxr'` [m/s].
    pub dxr: f64,
    /// `dyr'` [m/s].
    pub dyr: f64,
    /// `psi_r' = rl - rs` [rad/s].
    pub psi_r: f64,
}

/// The relative state from the follower's and the leader's CG poses. Both cars share the
/// geometry `p`.
#[inline]
pub fn geometry(f: &Pose, l: &Pose, p: &VehicleParams) -> Relative {
    geometry_between(f, p.lf, l, p.lr)
}

/// The relative state of a follower (CG pose `f`, front axle `lf` ahead) behind a leader (CG
/// pose `l`, rear axle `lr` behind), cars of different geometries.
#[cfg_attr(not(debug_assertions), inline(always))]
pub fn geometry_between<L: Real>(f: &Pose<L>, lf: L, l: &Pose<L>, lr: L) -> Relative<L> {
    let dx = (f.x + lf * f.cos) - (l.x - lr * l.cos);
    let dy = (f.y + lf * f.sin) - (l.y - lr * l.sin);
    Relative { dxr: l.cos * dx + l.sin * dy, dyr: -l.sin * dx + l.cos * dy, psi_r: wrap_angle(l.psi - f.psi) }
}

/// Body-frame motion of both cars, with the leader's true or estimated rates.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PairMotion {
    /// Leader speed `vxl` [m/s].
    pub vxl: f64,
    /// Leader yaw rate `rl` [rad/s].
    pub rl: f64,
    /// Leader acceleration `vxl'` [m/s^2].
    pub vxl_dot: f64,
    /// Leader yaw acceleration `rl'` [rad/s^2].
    pub rl_dot: f64,
    /// Leader lateral speed `vyl` [m/s] (0 for a kinematic leader; a dynamic predecessor in a
    /// platoon slips).
    pub vyl: f64,
    /// Follower longitudinal speed `vxs` [m/s].
    pub vxs: f64,
    /// Follower lateral speed `vys` [m/s].
    pub vys: f64,
    /// Follower yaw rate `rs` [rad/s].
    pub rs: f64,
}

/// Eq. (5) (and `psi_r' = rl - rs`): rates of the relative state.
#[inline]
pub fn rates(rel: &Relative, m: &PairMotion, p: &VehicleParams) -> RelativeRates {
    let (s, c) = rel.psi_r.sin_cos();
    let lat = m.vys + p.lf * m.rs;
    RelativeRates {
        dxr: -m.vxl + rel.dyr * m.rl + m.vxs * c + lat * s,
        dyr: (p.lr - rel.dxr) * m.rl - m.vxs * s + lat * c - m.vyl,
        psi_r: m.rl - m.rs,
    }
}

/// Coefficients of eq. (6)-(8): `dxr'' = a0 + b0 Tc + c0 delta_f`,
/// `dyr'' = a1 + b1 Tc + c1 delta_f`, `psi_r'' = ap + cp delta_f`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SecondOrder {
    /// Drift of `dxr''` [m/s^2].
    pub a0: f64,
    /// Torque gain of `dxr''`.
    pub b0: f64,
    /// Steering gain of `dxr''`.
    pub c0: f64,
    /// Drift of `dyr''` [m/s^2].
    pub a1: f64,
    /// Torque gain of `dyr''`.
    pub b1: f64,
    /// Steering gain of `dyr''`.
    pub c1: f64,
    /// Drift of `psi_r''`, `rl' - f2` [rad/s^2].
    pub ap: f64,
    /// Steering gain of `psi_r''`, `-g2`.
    pub cp: f64,
}

/// Eq. (7) as corrected in MODEL.md (the printed `a1` has `+dxr rl'`).
#[inline]
pub fn second_order(rel: &Relative, d: &RelativeRates, m: &PairMotion, c: &Canonical, p: &VehicleParams) -> SecondOrder {
    let (s, co) = rel.psi_r.sin_cos();
    let lat = m.vys + p.lf * m.rs;
    let flat = c.f1 + p.lf * c.f2;
    let glat = c.g1 + p.lf * c.g2;
    SecondOrder {
        a0: -m.vxl_dot + d.dyr * m.rl + rel.dyr * m.rl_dot + c.f0 * co - m.vxs * s * d.psi_r
            + lat * co * d.psi_r
            + flat * s,
        b0: c.g0 * co,
        c0: glat * s,
        a1: -d.dxr * m.rl + (p.lr - rel.dxr) * m.rl_dot - c.f0 * s - m.vxs * co * d.psi_r - lat * s * d.psi_r
            + flat * co,
        b1: -c.g0 * s,
        c1: glat * co,
        ap: m.rl_dot - c.f2,
        cp: -c.g2,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn geometry_by_hand() {
        let p = VehicleParams::default();
        let origin = Pose::new(0.0, 0.0, 0.0);
        // Same lane, same heading, CGs 22.7 m apart: S to Q is 20 m.
        let r = geometry(&origin, &Pose::new(22.7, 0.0, 0.0), &p);
        assert!((r.dxr + 20.0).abs() < 1e-12 && r.dyr.abs() < 1e-12 && r.psi_r == 0.0);
        // Follower one lane to the left.
        let r = geometry(&Pose::new(0.0, 3.5, 0.0), &Pose::new(22.7, 0.0, 0.0), &p);
        assert!((r.dyr - 3.5).abs() < 1e-12);
        // Leader heading north (+Y) from (10, 0): Q is 1.6 m south of it, so S at (1.1, 0)
        // is 8.9 m to the leader's left (-X) and 1.6 m ahead of Q.
        let r = geometry(&origin, &Pose::new(10.0, 0.0, std::f64::consts::FRAC_PI_2), &p);
        assert!((r.dyr - 8.9).abs() < 1e-12 && (r.dxr - 1.6).abs() < 1e-12, "{r:?}");
    }
}
