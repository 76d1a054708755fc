//! A lane camera: where the follower sits across the road and how it is heading along it, read
//! from the lane markings: the offset of the front axle across the road from the right lane's
//! centre, the heading relative to the road, the road's curvature, and its drivable edges in the
//! same reference. It is not one of the paper's Table 1 sensors; the safety filter's lane
//! barrier ([`crate::control::safety`]) is what reads it.
//!
//! Its noise is white and Gaussian on the offset and the heading, and stateless: each reading's
//! draw is a function of the episode's noise seed, the time and the follower, so a reading is
//! the same in the single env and anywhere in a batch, and a restored snapshot replays the same
//! draws with no state to keep. The curvature and the edges are a map's, exact.

use serde::{Deserialize, Serialize};

use crate::error::{Interval, Result, check};
use crate::rng::{mix, normal_pair};

/// The lane camera's noise (`safety.lane.camera.*`; noise-free by default, as the paper's
/// sensors are).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LaneCamera {
    /// Standard deviation of the offset across the road [m].
    pub offset_noise: f64,
    /// Standard deviation of the heading relative to the road [rad].
    pub heading_noise: f64,
}

/// One reading of the lane camera.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LaneReading {
    /// The front axle across the road, from the right lane's centre (left positive) [m].
    pub offset: f64,
    /// The follower's heading relative to the road's [rad].
    pub heading: f64,
    /// The road's curvature there [1/m] (left turns positive).
    pub curvature: f64,
    /// The drivable edges `(right, left)` in the offset's reference [m].
    pub edges: (f64, f64),
}

impl LaneCamera {
    /// Checks the fields (`p` their section's name).
    pub fn validate(&self, p: &str) -> Result<()> {
        check(p, "offset_noise", self.offset_noise, Interval::closed(0.0, 2.0))?;
        check(p, "heading_noise", self.heading_noise, Interval::closed(0.0, 0.5))
    }

    /// The reading of the true lane geometry `truth`, its offset and heading noisy; `key`
    /// names the draw (the episode's noise seed, the time, the follower: [`LaneCamera::key`]).
    pub fn read(&self, truth: LaneReading, key: u64) -> LaneReading {
        if self.offset_noise == 0.0 && self.heading_noise == 0.0 {
            return truth;
        }
        let (a, b) = normal_pair(key);
        LaneReading { offset: truth.offset + self.offset_noise * a, heading: truth.heading + self.heading_noise * b, ..truth }
    }

    /// The draw of follower `i`'s reading at time `t` of an episode of noise seed `seed`.
    pub fn key(seed: u64, t: f64, i: usize) -> u64 {
        mix(seed ^ mix(t.to_bits() ^ mix(i as u64 + 1)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_free_by_default_and_seeded_draws_otherwise() {
        let truth = LaneReading { offset: 0.4, heading: 0.01, curvature: 1e-3, edges: (-3.25, 6.75) };
        assert_eq!(LaneCamera::default().read(truth, 7), truth);
        let cam = LaneCamera { offset_noise: 0.1, heading_noise: 0.01 };
        let (k1, k2) = (LaneCamera::key(3, 1.25, 0), LaneCamera::key(3, 1.26, 0));
        assert_eq!(cam.read(truth, k1), cam.read(truth, k1));
        assert_ne!(cam.read(truth, k1), cam.read(truth, k2));
        assert_ne!(k1, LaneCamera::key(3, 1.25, 1));
        let r = cam.read(truth, k1);
        assert_eq!((r.curvature, r.edges), (truth.curvature, truth.edges));
        // The spread over many draws is the configured one, on both channels.
        for (channel, sd_want) in [(0, 0.1), (1, 0.01)] {
            let x: Vec<f64> = (0..20_000)
                .map(|k| {
                    let r = cam.read(LaneReading::default(), LaneCamera::key(1, k as f64 * 0.01, 0));
                    if channel == 0 { r.offset } else { r.heading }
                })
                .collect();
            let mean = x.iter().sum::<f64>() / x.len() as f64;
            let sd = (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / x.len() as f64).sqrt();
            assert!(mean.abs() < 0.03 * sd_want && (sd - sd_want).abs() < 0.03 * sd_want, "{channel}: {mean} {sd}");
        }
    }

    #[test]
    fn bad_noise_names_the_field() {
        let e = LaneCamera { offset_noise: -1.0, ..Default::default() }.validate("safety.lane.camera").unwrap_err();
        assert!(e.to_string().contains("safety.lane.camera.offset_noise = -1"), "{e}");
    }
}
