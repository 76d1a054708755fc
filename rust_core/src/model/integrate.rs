//! One generic fixed-step integrator, for any state that can be scaled and added: nalgebra
//! vectors and the vehicle's state, in either number type of the physics
//! ([`crate::model::lanes`]).

use nalgebra::SVector;

use crate::model::lanes::Real;

/// A state RK4 can integrate, in the number type `L`.
pub trait Integrable<L: Real>: Copy {
    /// `self + k h`, component by component.
    fn add_scaled(&self, k: &Self, h: L) -> Self;
    /// `self + (k1 + (k2 + k3) 2 + k4) w`, component by component.
    fn rk4_sum(&self, k1: &Self, k2: &Self, k3: &Self, k4: &Self, w: L) -> Self;
}

impl<const N: usize> Integrable<f64> for SVector<f64, N> {
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn add_scaled(&self, k: &Self, h: f64) -> Self {
        self + k * h
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn rk4_sum(&self, k1: &Self, k2: &Self, k3: &Self, k4: &Self, w: f64) -> Self {
        self + (k1 + (k2 + k3) * 2.0 + k4) * w
    }
}

/// The right-hand side `f(t, x)` of `x' = f(t, x)`: a closure, or a type whose method is
/// inlined into the integrator (a closure's body may not be, in a function compiled for a
/// wider instruction set than the closure).
pub trait Field<S> {
    /// `x'` at `(t, x)`.
    fn at(&self, t: f64, x: &S) -> S;
}

impl<S, F: Fn(f64, &S) -> S> Field<S> for F {
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn at(&self, t: f64, x: &S) -> S {
        self(t, x)
    }
}

/// One classical Runge-Kutta step of `x' = f(t, x)` from `t` to `t + dt`.
#[cfg_attr(not(debug_assertions), inline(always))]
pub fn rk4<L: Real, S: Integrable<L>>(f: &impl Field<S>, t: f64, x: &S, dt: f64) -> S {
    let h = 0.5 * dt;
    let k1 = f.at(t, x);
    let k2 = f.at(t + h, &x.add_scaled(&k1, L::splat(h)));
    let k3 = f.at(t + h, &x.add_scaled(&k2, L::splat(h)));
    let k4 = f.at(t + dt, &x.add_scaled(&k3, L::splat(dt)));
    x.rk4_sum(&k1, &k2, &k3, &k4, L::splat(dt / 6.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    #[test]
    fn fourth_order_on_the_harmonic_oscillator() {
        // x'' = -x from (1, 0): exact solution (cos t, -sin t).
        let f = |_t: f64, x: &Vector2<f64>| Vector2::new(x[1], -x[0]);
        let err = |n: usize| {
            let dt = 1.0 / n as f64;
            let mut x = Vector2::new(1.0, 0.0);
            for k in 0..n {
                x = rk4(&f, k as f64 * dt, &x, dt);
            }
            (x[0] - 1f64.cos()).abs() + (x[1] + 1f64.sin()).abs()
        };
        let ratio = err(20) / err(40);
        assert!((ratio - 16.0).abs() < 1.0, "halving dt should cut the error 16x, got {ratio}");
        assert!(err(1000) < 1e-13);
    }

    #[test]
    fn time_dependent_right_hand_side() {
        // x' = 3 t^2 integrates t^3 exactly (RK4 is exact for cubics).
        let f = |t: f64, _x: &SVector<f64, 1>| SVector::<f64, 1>::new(3.0 * t * t);
        let x = rk4(&f, 1.0, &SVector::<f64, 1>::new(1.0), 1.0);
        assert!((x[0] - 8.0).abs() < 1e-12);
    }
}
