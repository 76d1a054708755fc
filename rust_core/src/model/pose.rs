//! Planar poses and the angle helpers both cars' models use (below [`crate::model::vehicle`] and
//! [`crate::model::relative`], which share them).

use crate::model::lanes::Real;

/// Wraps an angle to (-pi, pi].
#[cfg_attr(not(debug_assertions), inline(always))]
pub fn wrap_angle<L: Real>(a: L) -> L {
    use std::f64::consts::{PI, TAU};
    let inside = a.gt(L::splat(-PI)) & a.le(L::splat(PI));
    L::select(inside, a, a - L::splat(TAU) * ((a + L::splat(PI)) / L::splat(TAU)).ceil() + L::splat(TAU))
}

/// `sin` and `cos` of `psi` from those of a nearby `psi0` (`|psi - psi0| < 0.02`), to machine
/// precision by Taylor series of the difference; farther away, directly. RK4's stages move
/// the heading by `r dt` only, so this saves most trigonometry in the hot loop.
#[cfg_attr(not(debug_assertions), inline(always))]
pub fn sin_cos_near<L: Real>(psi: L, psi0: L, (s0, c0): (L, L)) -> (L, L) {
    let d = psi - psi0;
    // Horner with multiplications only (divisions would dominate the hot loop).
    const S3: f64 = -1.0 / 6.0;
    const S5: f64 = 1.0 / 120.0;
    const S7: f64 = -1.0 / 5040.0;
    const C2: f64 = -0.5;
    const C4: f64 = 1.0 / 24.0;
    const C6: f64 = -1.0 / 720.0;
    const C8: f64 = 1.0 / 40320.0;
    let k = |c: f64| L::splat(c);
    let d2 = d * d;
    let sd = d + d * d2 * (k(S3) + d2 * (k(S5) + d2 * k(S7)));
    let cd = k(1.0) + d2 * (k(C2) + d2 * (k(C4) + d2 * (k(C6) + d2 * k(C8))));
    let near = (s0 * cd + c0 * sd, c0 * cd - s0 * sd);
    let far = d.abs().ge(k(0.02));
    if L::any(far) {
        let exact = psi.sin_cos();
        (L::select(far, exact.0, near.0), L::select(far, exact.1, near.1))
    } else {
        near
    }
}

/// A planar pose with its heading's sine and cosine.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose<L = f64> {
    /// `X` [m].
    pub x: L,
    /// `Y` [m].
    pub y: L,
    /// Heading [rad].
    pub psi: L,
    /// `sin(psi)`.
    pub sin: L,
    /// `cos(psi)`.
    pub cos: L,
}

impl Pose {
    /// A pose, computing the trigonometry.
    pub fn new(x: f64, y: f64, psi: f64) -> Self {
        let (sin, cos) = psi.sin_cos();
        Self { x, y, psi, sin, cos }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_angle_range() {
        use std::f64::consts::PI;
        for (a, w) in [(0.0, 0.0), (PI, PI), (-PI, PI), (3.0 * PI, PI), (2.0 * PI + 0.1, 0.1), (-2.0 * PI - 0.1, -0.1)] {
            assert!((wrap_angle(a) - w).abs() < 1e-12, "{a} -> {}", wrap_angle(a));
        }
    }

    #[test]
    fn sin_cos_near_is_exact_to_rounding() {
        for psi0 in [-3.0, -0.4, 0.0, 0.7, 2.9] {
            let base = f64::sin_cos(psi0);
            for d in [-0.019, -1e-3, -1e-9, 0.0, 3e-6, 0.0123, 0.0199, 0.5] {
                let (s, c) = sin_cos_near(psi0 + d, psi0, base);
                let (se, ce) = (psi0 + d).sin_cos();
                assert!((s - se).abs() < 4e-16 && (c - ce).abs() < 4e-16, "{psi0} {d}: {} {}", s - se, c - ce);
            }
        }
    }
}
