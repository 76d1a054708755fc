//! Vehicle-to-vehicle communication in a platoon: each car broadcasts its longitudinal
//! acceleration; its follower receives it at `rate_hz`, `delay` seconds late, losing each packet
//! with probability `loss` (the last received value is held). The CACC variant of the reference
//! controller feeds it forward. One sampled channel, as the sensors' ([`SampledChannel`]).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::model::actuator::MAX_DELAY;
use crate::error::{Interval, Result, check};
use crate::sensing::sensors::{Channel, SampledChannel};

/// The V2V link's rate, latency and packet loss.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct V2vParams {
    /// Broadcast rate [Hz] (ETSI CAM / DSRC beacons: 10 Hz); 0: every physics step.
    pub rate_hz: f64,
    /// Latency [s].
    pub delay: f64,
    /// Probability that a packet is lost, in [0, 1).
    pub loss: f64,
}

impl Default for V2vParams {
    fn default() -> Self {
        Self { rate_hz: 10.0, delay: 0.0, loss: 0.0 }
    }
}

impl V2vParams {
    /// Checks the fields.
    pub fn validate(&self, p: &str, physics_hz: f64) -> Result<()> {
        check(p, "rate_hz", self.rate_hz, Interval::closed(0.0, physics_hz))?;
        check(p, "delay", self.delay, Interval::closed(0.0, MAX_DELAY))?;
        check(p, "loss", self.loss, Interval::closed_open(0.0, 1.0))
    }
}

/// What one follower receives from its predecessor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct V2vLink {
    channel: SampledChannel,
    rng: ChaCha8Rng,
    physics_hz: f64,
}

impl V2vLink {
    /// A link on a physics clock of `physics_hz`, its losses drawn from `seed`.
    pub fn new(p: &V2vParams, physics_hz: f64, seed: u64) -> Self {
        let ch = Channel { noise_std: 0.0, rate_hz: p.rate_hz, delay: p.delay, dropout: p.loss };
        Self { channel: SampledChannel::new(ch, physics_hz), rng: ChaCha8Rng::seed_from_u64(seed), physics_hz }
    }

    /// The predecessor's acceleration `accel` at physics step `step`; returns what is received.
    #[inline]
    pub fn update(&mut self, accel: f64, step: u64) -> f64 {
        self.channel.sample(accel, step, self.physics_hz, &mut self.rng)
    }

    /// Brings the link's delay slots of the next `steps` physics steps into the cache
    /// ([`crate::model::delay::DelayLine::prefetch`]).
    #[inline]
    pub fn prefetch(&self, steps: usize) {
        self.channel.prefetch(steps);
    }

    /// The last value received [m/s^2].
    pub fn received(&self) -> f64 {
        self.channel.last()
    }

    /// Checks a restored link.
    pub fn validate(&self) -> Result<()> {
        self.channel.validate("v2v")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packets_arrive_late_at_the_rate_and_losses_hold() {
        let p = V2vParams { rate_hz: 10.0, delay: 0.1, loss: 0.0 };
        let mut link = V2vLink::new(&p, 1000.0, 0);
        let got: Vec<f64> = (0..400).map(|k| link.update(k as f64, k)).collect();
        // A packet every 100 physics steps, carrying the value of 100 steps before.
        assert_eq!((got[0], got[99], got[100], got[199], got[200], got[300]), (0.0, 0.0, 0.0, 0.0, 100.0, 200.0));
        let lossy = V2vParams { loss: 0.5, ..p };
        let mut link = V2vLink::new(&lossy, 1000.0, 1);
        let changes = (0..100_000u64).map(|k| link.update(k as f64, k)).collect::<Vec<_>>().windows(2).filter(|w| w[1] != w[0]).count();
        assert!((changes as f64 - 500.0).abs() < 60.0, "about half of 1000 packets arrive: {changes}");
        let e = V2vParams { delay: 1.5, ..p }.validate("v2v", 1000.0).unwrap_err().to_string();
        assert!(e.contains("v2v.delay = 1.5") && e.contains("[0, 1]"), "{e}");
        let e = V2vParams { loss: 1.0, ..p }.validate("v2v", 1000.0).unwrap_err().to_string();
        assert!(e.contains("v2v.loss = 1") && e.contains("[0, 1)"), "{e}");
    }
}
