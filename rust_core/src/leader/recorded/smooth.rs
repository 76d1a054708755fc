//! Smoothing of noisy recorded positions (a zero-phase Gaussian kernel) and the unwrapping of
//! recorded angles.

use std::f64::consts::{PI, TAU};

/// A zero-phase Gaussian smoothing of `ys` sampled at `ts`, of standard deviation `sigma`
/// seconds, its window truncated at `3 sigma` and shrunk symmetrically near the ends.
pub fn smooth(ts: &[f64], ys: &[f64], sigma: f64) -> Vec<f64> {
    if sigma <= 0.0 {
        return ys.to_vec();
    }
    let (first, last) = (ts[0], ts[ts.len() - 1]);
    let inv = 1.0 / (2.0 * sigma * sigma);
    let mut lo = 0;
    let mut out = Vec::with_capacity(ys.len());
    for (k, &tk) in ts.iter().enumerate() {
        let half = (3.0 * sigma).min(tk - first).min(last - tk);
        while ts[lo] < tk - half - 1e-12 {
            lo += 1;
        }
        let (mut num, mut den) = (0.0, 0.0);
        for j in lo..ts.len() {
            let dt = ts[j] - tk;
            if dt > half + 1e-12 {
                break;
            }
            let w = (-dt * dt * inv).exp();
            num += w * ys[j];
            den += w;
        }
        out.push(if den > 0.0 { num / den } else { ys[k] });
    }
    out
}

/// Angles made continuous (no jumps of 2 pi between neighbours).
pub(crate) fn unwrap(a: &[f64]) -> Vec<f64> {
    let mut out: Vec<f64> = Vec::with_capacity(a.len());
    let mut offset = 0.0f64;
    for (k, &x) in a.iter().enumerate() {
        if k > 0 {
            let d: f64 = x + offset - out[k - 1];
            if d > PI {
                offset -= TAU * ((d + PI) / TAU).floor();
            } else if d < -PI {
                offset += TAU * ((-d + PI) / TAU).floor();
            }
        }
        out.push(x + offset);
    }
    out
}


#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use crate::rng::unit;
    #[test]
    fn smoothing_removes_noise_and_keeps_a_line() {
        let ts: Vec<f64> = (0..400).map(|k| 0.1 * k as f64).collect();
        let line: Vec<f64> = ts.iter().map(|t| 3.0 + 2.0 * t).collect();
        let s = smooth(&ts, &line, 0.5);
        assert!(s.iter().zip(&line).all(|(a, b)| (a - b).abs() < 1e-9), "a straight line is a fixed point, ends included");
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let noisy: Vec<f64> = line.iter().map(|v| v + 0.3 * (unit(&mut rng) - 0.5)).collect();
        let s = smooth(&ts, &noisy, 0.5);
        let rms = |a: &[f64], b: &[f64]| (a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / a.len() as f64).sqrt();
        let (after, before) = (rms(&s[20..380], &line[20..380]), rms(&noisy[20..380], &line[20..380]));
        assert!(after < 0.3 * before, "{after} vs {before}");
        assert_eq!(smooth(&ts, &noisy, 0.0), noisy);
    }

    #[test]
    fn unwrap_removes_jumps() {
        let u = unwrap(&[3.0, -3.1, -2.9, 3.1]);
        assert!(u.windows(2).all(|w| (w[1] - w[0]).abs() < 1.0), "{u:?}");
    }

}
