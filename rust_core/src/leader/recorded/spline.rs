//! The clamped cubic spline through a recorded car's samples: position, velocity and
//! acceleration continuous (C2) at the physics rate, end slopes from the cubic through the first
//! and last four samples.

/// A clamped cubic spline through `(t_k, y_k)`: per segment `y = a + b u + c u^2 + d u^3`,
/// `u = t - t_k`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Spline {
    coef: Vec<[f64; 4]>,
}

/// Derivative at `ts[0]` of the cubic through the four points `(ts, ys)` (Lagrange).
fn end_slope(ts: [f64; 4], ys: [f64; 4]) -> f64 {
    let x0 = ts[0];
    let mut d = 0.0;
    for j in 0..4 {
        let denom: f64 = (0..4).filter(|&m| m != j).map(|m| ts[j] - ts[m]).product();
        let num = if j == 0 {
            (1..4).map(|m| 1.0 / (x0 - ts[m])).sum::<f64>() * denom
        } else {
            (0..4).filter(|&m| m != j && m != 0).map(|m| x0 - ts[m]).product()
        };
        d += ys[j] * num / denom;
    }
    d
}

impl Spline {
    /// Through `ys` at `ts` (at least four points, `ts` strictly increasing).
    pub(crate) fn new(ts: &[f64], ys: &[f64]) -> Self {
        let n = ts.len();
        let h: Vec<f64> = ts.windows(2).map(|w| w[1] - w[0]).collect();
        let slope: Vec<f64> = (0..n - 1).map(|i| (ys[i + 1] - ys[i]) / h[i]).collect();
        let d0 = end_slope([ts[0], ts[1], ts[2], ts[3]], [ys[0], ys[1], ys[2], ys[3]]);
        let (a, b) = (n - 1, n - 4);
        let dn = end_slope([ts[a], ts[a - 1], ts[a - 2], ts[b]], [ys[a], ys[a - 1], ys[a - 2], ys[b]]);
        // Second derivatives M: a tridiagonal system (Thomas algorithm).
        let (mut diag, mut upper, mut rhs) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let mut lower = vec![0.0; n];
        diag[0] = 2.0 * h[0];
        upper[0] = h[0];
        rhs[0] = 6.0 * (slope[0] - d0);
        for i in 1..n - 1 {
            lower[i] = h[i - 1];
            diag[i] = 2.0 * (h[i - 1] + h[i]);
            upper[i] = h[i];
            rhs[i] = 6.0 * (slope[i] - slope[i - 1]);
        }
        lower[n - 1] = h[n - 2];
        diag[n - 1] = 2.0 * h[n - 2];
        rhs[n - 1] = 6.0 * (dn - slope[n - 2]);
        for i in 1..n {
            let w = lower[i] / diag[i - 1];
            diag[i] -= w * upper[i - 1];
            rhs[i] -= w * rhs[i - 1];
        }
        let mut m = vec![0.0; n];
        m[n - 1] = rhs[n - 1] / diag[n - 1];
        for i in (0..n - 1).rev() {
            m[i] = (rhs[i] - upper[i] * m[i + 1]) / diag[i];
        }
        let coef = (0..n - 1)
            .map(|i| [ys[i], slope[i] - h[i] * (2.0 * m[i] + m[i + 1]) / 6.0, 0.5 * m[i], (m[i + 1] - m[i]) / (6.0 * h[i])])
            .collect();
        Self { coef }
    }

    /// Value and first three derivatives in segment `i` at `u = t - t_i`.
    #[inline]
    pub(crate) fn eval(&self, i: usize, u: f64) -> [f64; 4] {
        let [a, b, c, d] = self.coef[i];
        [a + u * (b + u * (c + u * d)), b + u * (2.0 * c + 3.0 * d * u), 2.0 * c + 6.0 * d * u, 6.0 * d]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn the_spline_reproduces_cubics_and_is_c2() {
        // Non-uniform knots: a cubic is reproduced exactly (its end slopes too).
        let ts: Vec<f64> = (0..12).map(|k| 0.1 * k as f64 + 0.013 * (k % 3) as f64).collect();
        let f = |t: f64| 2.0 - t + 0.5 * t * t - 0.3 * t * t * t;
        let sp = Spline::new(&ts, &ts.iter().map(|&t| f(t)).collect::<Vec<_>>());
        for (i, &t0) in ts.iter().enumerate().take(ts.len() - 1) {
            for u in [0.0, 0.03, 0.07] {
                let t = t0 + u;
                let [y, dy, d2y, _] = sp.eval(i, u);
                assert!((y - f(t)).abs() < 1e-12 && (dy - (-1.0 + t - 0.9 * t * t)).abs() < 1e-10 && (d2y - (1.0 - 1.8 * t)).abs() < 1e-9);
            }
        }
        // C2 at the knots of a generic signal.
        let g: Vec<f64> = ts.iter().map(|t| (3.0 * t).sin()).collect();
        let sp = Spline::new(&ts, &g);
        for i in 1..ts.len() - 1 {
            let h = ts[i] - ts[i - 1];
            let (left, right) = (sp.eval(i - 1, h), sp.eval(i, 0.0));
            for d in 0..3 {
                assert!((left[d] - right[d]).abs() < 1e-9, "derivative {d} at knot {i}: {} vs {}", left[d], right[d]);
            }
        }
    }

}
