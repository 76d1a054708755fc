//! Tire models and road adhesion: the paper's linear tires (the default) and two tires with a
//! friction limit, as pure functions of one axle's slip and load.
//!
//! Sign convention (MODEL.md): an axle's slip `alpha` is the steering angle minus the angle of
//! the axle's velocity, in the small-angle form of eq. (2)-(3) (`alpha_f = delta_f - (vy + lf r)/vx`,
//! `alpha_r = -(vy - lr r)/vx`), and a positive slip gives a positive (leftward) force. The
//! nonlinear models read this slip as the lateral slip `tan(alpha)`; `C` is the axle's cornering
//! stiffness (`2 cf` or `2 cr`), `Fz` its normal load and `mu` the road's peak friction.
//!
//! - **linear** (the paper): `Fy = C alpha`, no limit.
//! - **fiala** (brush model, Pacejka, *Tire and Vehicle Dynamics*): with
//!   `alpha_sl = 3 mu Fz / C` (the slip where the contact patch slides entirely),
//!   `Fy = C a - C^2/(3 mu Fz) |a| a + C^3/(27 mu^2 Fz^2) a^3` for `|a| < alpha_sl`,
//!   `Fy = mu Fz sgn(a)` beyond: linear with slope `C` at small slip, saturating at `mu Fz`.
//! - **pacejka** (simplified Magic Formula): `Fy = D sin(C_s atan(B a - E (B a - atan(B a))))`
//!   with `D = mu Fz`, the surface's shape factors `C_s`, `E`, and `B = C / (C_s D)` so that the
//!   slope at zero slip is the configured cornering stiffness (the linear model's).
//!
//! What a road offers the tires is an [`Adhesion`]: peak `mu` and the Magic Formula's shape (the
//! surfaces' presets are the road's, [`crate::road::Surface`]).
//!
//! Combined slip without wheel states, the friction ellipse with longitudinal priority: the
//! longitudinal force an axle is asked for is limited to `mu Fz`, and what it uses,
//! `u = Fx / (mu Fz)`, scales its lateral force by `sqrt(1 - u^2)`, so that
//! `(Fx / mu Fz)^2 + (Fy / mu Fz)^2 <= 1`. This cannot represent wheel lock or spin (braking at
//! the limit behaves like a perfect ABS).

use serde::{Deserialize, Serialize};

use crate::model::lanes::{self, Real};

/// Which lateral tire model the plant uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TireModel {
    /// The paper's linear tires: no friction limit.
    #[default]
    Linear,
    /// Fiala's brush model: linear at small slip, saturating at `mu Fz`.
    Fiala,
    /// The simplified Magic Formula with the surface's shape factors.
    Pacejka,
}

impl TireModel {
    /// Every name, as accepted in configurations.
    pub const ALL: [&'static str; 3] = ["linear", "fiala", "pacejka"];
}

/// What the road offers the tires: peak friction and the Magic Formula's shape.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Adhesion {
    /// Peak friction coefficient.
    pub mu: f64,
    /// Magic Formula shape factor `C`.
    pub shape_c: f64,
    /// Magic Formula curvature factor `E`.
    pub shape_e: f64,
}

impl Adhesion {
    /// Dry asphalt (the default road): peak friction 1.0, shape 1.9, curvature 0.97. The other
    /// surfaces' presets are the road's ([`crate::road::Surface`]).
    pub const DRY: Self = Self { mu: 1.0, shape_c: 1.9, shape_e: 0.97 };

    /// These shapes with the peak friction replaced by `mu` if given.
    pub fn with_mu(self, mu: Option<f64>) -> Self {
        Self { mu: mu.unwrap_or(self.mu), ..self }
    }
}

impl Default for Adhesion {
    fn default() -> Self {
        Self::DRY
    }
}

/// Fiala's brush model: lateral force of an axle of cornering stiffness `c` [N/rad] at slip
/// `a` under load `fz` [N] on friction `mu`.
#[cfg_attr(not(debug_assertions), inline(always))]
pub fn fiala<L: Real>(a: L, c: L, fz: L, mu: L) -> L {
    let zero = L::splat(0.0);
    let limit = mu * fz;
    let slide = L::splat(3.0) * limit / c;
    let k = c / (L::splat(3.0) * limit);
    let brush = c * a * (L::splat(1.0) - k * a.abs() + k * k * a * a / L::splat(3.0));
    let force = L::select(a.abs().ge(slide), limit.copysign(a), brush);
    L::select(limit.le(zero), zero, force)
}

/// The simplified Magic Formula: lateral force at slip `a` under load `fz` [N], its stiffness
/// at zero slip fixed to `c` [N/rad], on a road of adhesion `(mu, C, E)`. Its arctangents and
/// sine are lane polynomials ([`crate::model::lanes::atan`], [`crate::model::lanes::sin`]).
#[cfg_attr(not(debug_assertions), inline(always))]
pub fn pacejka<L: Real>(a: L, c: L, fz: L, (mu, cs, e): (L, L, L)) -> L {
    let zero = L::splat(0.0);
    let d = mu * fz;
    let ba = c / (cs * d) * a;
    let force = d * lanes::sin(cs * lanes::atan(ba - e * (ba - lanes::atan(ba))));
    L::select(d.le(zero), zero, force)
}

/// Pure-slip lateral force of one axle under `model`, on a road of adhesion `(mu, C, E)`.
#[cfg_attr(not(debug_assertions), inline(always))]
pub fn lateral_force<L: Real>(model: TireModel, a: L, c: L, fz: L, adhesion: (L, L, L)) -> L {
    match model {
        TireModel::Linear => c * a,
        TireModel::Fiala => fiala(a, c, fz, adhesion.0),
        TireModel::Pacejka => pacejka(a, c, fz, adhesion),
    }
}

/// The friction ellipse: the fraction `sqrt(1 - u^2)` of its lateral force an axle keeps while
/// using the fraction `u` (in [-1, 1]) of its friction longitudinally.
#[cfg_attr(not(debug_assertions), inline(always))]
pub fn ellipse_derate<L: Real>(u: L) -> L {
    (L::splat(1.0) - u * u).max(L::splat(0.0)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    const C: f64 = 80_000.0;
    const FZ: f64 = 8720.0;

    /// Dry, wet, snow and ice as the road's presets give them ([`crate::road::Surface`]).
    const SURFACES: [Adhesion; 4] = [
        Adhesion::DRY,
        Adhesion { mu: 0.82, shape_c: 2.3, shape_e: 1.0 },
        Adhesion { mu: 0.3, shape_c: 2.0, shape_e: 1.0 },
        Adhesion { mu: 0.1, shape_c: 2.0, shape_e: 1.0 },
    ];

    #[test]
    fn slopes_at_zero_slip_are_the_cornering_stiffness() {
        for adh in SURFACES {
            for model in [TireModel::Fiala, TireModel::Pacejka] {
                let a = 1e-6;
                let slope = lateral_force(model, a, C, FZ, (adh.mu, adh.shape_c, adh.shape_e)) / a;
                assert!((slope / C - 1.0).abs() < 1e-4, "{model:?} on {adh:?}: {slope}");
            }
        }
    }

    #[test]
    fn forces_saturate_at_mu_fz_and_are_odd() {
        for adh in SURFACES {
            let limit = adh.mu * FZ;
            let peak_fiala = (0..2000).map(|k| fiala(k as f64 * 1e-3, C, FZ, adh.mu)).fold(0.0, f64::max);
            let peak_mf = (0..2000).map(|k| pacejka(k as f64 * 1e-3, C, FZ, (adh.mu, adh.shape_c, adh.shape_e))).fold(0.0, f64::max);
            assert!((peak_fiala / limit - 1.0).abs() < 1e-12, "{adh:?}: {peak_fiala} vs {limit}");
            assert!((peak_mf / limit - 1.0).abs() < 1e-3, "{adh:?}: {peak_mf} vs {limit}");
            for a in [0.01, 0.1, 0.5] {
                assert_eq!(fiala(-a, C, FZ, adh.mu), -fiala(a, C, FZ, adh.mu));
                assert_eq!(pacejka(-a, C, FZ, (adh.mu, adh.shape_c, adh.shape_e)), -pacejka(a, C, FZ, (adh.mu, adh.shape_c, adh.shape_e)));
            }
        }
    }

    #[test]
    fn fiala_is_continuous_at_full_sliding() {
        let slide = 3.0 * FZ / C;
        let (below, above) = (fiala(slide * (1.0 - 1e-9), C, FZ, 1.0), fiala(slide, C, FZ, 1.0));
        assert!((below - above).abs() < 1e-4 * FZ, "{below} vs {above}");
    }

    #[test]
    fn no_load_no_force() {
        assert_eq!(fiala(0.1, C, 0.0, 1.0), 0.0);
        assert_eq!(pacejka(0.0, C, 0.0, (1.0, 1.9, 0.97)), 0.0);
        assert_eq!(ellipse_derate(1.0), 0.0);
        assert_eq!(ellipse_derate(0.0), 1.0);
        assert!((ellipse_derate(0.6) - 0.8).abs() < 1e-15);
    }
}
