//! One generic fixed-step integrator.

use nalgebra::SVector;

/// One classical Runge-Kutta step of `x' = f(t, x)` from `t` to `t + dt`.
#[inline(always)]
pub fn rk4<const N: usize>(
    f: impl Fn(f64, &SVector<f64, N>) -> SVector<f64, N>,
    t: f64,
    x: &SVector<f64, N>,
    dt: f64,
) -> SVector<f64, N> {
    let h = 0.5 * dt;
    let k1 = f(t, x);
    let k2 = f(t + h, &(x + k1 * h));
    let k3 = f(t + h, &(x + k2 * h));
    let k4 = f(t + dt, &(x + k3 * dt));
    x + (k1 + (k2 + k3) * 2.0 + k4) * (dt / 6.0)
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
                x = rk4(f, k as f64 * dt, &x, dt);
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
        let x = rk4(f, 1.0, &SVector::<f64, 1>::new(1.0), 1.0);
        assert!((x[0] - 8.0).abs() < 1e-12);
    }
}
