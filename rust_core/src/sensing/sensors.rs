//! Sensors: the measured set of the paper's Table 1, each with optional Gaussian noise, sample
//! rate (zero-order hold between samples), transport delay and sample dropout. Ideal (noise-free,
//! instant, at every physics step) by default, as in the paper.
//!
//! Per channel and physics step: the true value enters the channel's delay line; when a sample
//! is due (at `rate_hz`), it is lost with probability `dropout` (the last reading is held), else
//! the reading becomes the value that left the delay line plus noise.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::model::actuator::MAX_DELAY;
use crate::model::delay::DelayLine;
use crate::error::{Error, Interval, Result, check, join};
use crate::model::lanes::Real;
use crate::rng::unit;

/// What the follower can measure (Table 1) plus its own lateral speed, which the paper takes
/// as known to the follower's state estimator. Everything else about the pair is hidden. In the
/// number type of the physics (one reading per lane).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Measurement<L = f64> {
    /// Leader speed `vxl` [m/s].
    pub vxl: L,
    /// Follower speed `vxs` [m/s].
    pub vxs: L,
    /// Follower heading `psi_s` [rad].
    pub psi_s: L,
    /// Follower yaw rate `rs` [rad/s] (gyro).
    pub rs: L,
    /// Follower lateral speed `vys` [m/s].
    pub vys: L,
    /// Longitudinal offset `dxr` [m] (LiDAR).
    pub dxr: L,
    /// Lateral offset `dyr` [m] (camera).
    pub dyr: L,
    /// Relative heading `psi_r` [rad] (stereo vision).
    pub psi_r: L,
}

/// Number of measured channels.
pub const CHANNELS: usize = 8;

/// The channels that measure the car in front (`vxl`, `dxr`, `dyr`, `psi_r`).
const RELATIVE: [usize; 4] = [0, 5, 6, 7];

impl<L: Real> Measurement<L> {
    fn to_array(self) -> [L; CHANNELS] {
        [self.vxl, self.vxs, self.psi_s, self.rs, self.vys, self.dxr, self.dyr, self.psi_r]
    }
    fn from_array(a: [L; CHANNELS]) -> Self {
        Self { vxl: a[0], vxs: a[1], psi_s: a[2], rs: a[3], vys: a[4], dxr: a[5], dyr: a[6], psi_r: a[7] }
    }

    /// The channels in place, in [`NAMES`] order.
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn fields(&self) -> [&L; CHANNELS] {
        [&self.vxl, &self.vxs, &self.psi_s, &self.rs, &self.vys, &self.dxr, &self.dyr, &self.psi_r]
    }

    /// Lane `i`.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn lane(&self, i: usize) -> Measurement {
        Measurement::from_array(self.fields().map(|v| v.lane(i)))
    }

    /// Sets lane `i`, in place (a lane group's reading is half a kilobyte: copied out and back
    /// it cost a `memcpy` per noisy lane and physics step).
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn set_lane(&mut self, i: usize, m: &Measurement) {
        let Self { vxl, vxs, psi_s, rs, vys, dxr, dyr, psi_r } = self;
        for (v, x) in [vxl, vxs, psi_s, rs, vys, dxr, dyr, psi_r].into_iter().zip(m.to_array()) {
            v.set_lane(i, x);
        }
    }
}

impl Measurement {
    /// This reading in every lane.
    pub fn splat<L: Real>(&self) -> Measurement<L> {
        Measurement::from_array(self.to_array().map(L::splat))
    }
}

/// Noise, sampling, delay and dropout of one sensor.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Channel {
    /// Standard deviation of additive white Gaussian noise, in the signal's unit.
    pub noise_std: f64,
    /// Sample rate [Hz]; 0 samples at every physics step. Between samples the last one is held.
    pub rate_hz: f64,
    /// Transport delay [s] (rounded to whole physics steps): radar-like sensors 0.05-0.1 s,
    /// camera pipelines about 0.1 s.
    pub delay: f64,
    /// Probability that a due sample is lost (the last reading is held), in [0, 1).
    pub dropout: f64,
}

impl Channel {
    fn is_ideal(&self) -> bool {
        self.noise_std == 0.0 && self.rate_hz == 0.0 && self.delay == 0.0 && self.dropout == 0.0
    }
}

/// One [`Channel`] per measured signal.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorParams {
    /// Leader speed `vxl` [m/s].
    pub leader_speed: Channel,
    /// Follower speed `vxs` [m/s] (odometry).
    pub follower_speed: Channel,
    /// Follower heading `psi_s` [rad].
    pub heading: Channel,
    /// Follower yaw rate `rs` [rad/s] (gyro).
    pub yaw_rate: Channel,
    /// Follower lateral speed `vys` [m/s].
    pub lateral_speed: Channel,
    /// Longitudinal offset `dxr` [m] (LiDAR).
    pub lidar: Channel,
    /// Lateral offset `dyr` [m] (camera).
    pub camera: Channel,
    /// Relative heading `psi_r` [rad] (stereo vision).
    pub stereo: Channel,
}

/// The channels' names, in [`Measurement`] order.
pub const NAMES: [&str; CHANNELS] =
    ["leader_speed", "follower_speed", "heading", "yaw_rate", "lateral_speed", "lidar", "camera", "stereo"];

impl SensorParams {
    /// The channels in [`NAMES`] order.
    pub fn channels(&self) -> [Channel; CHANNELS] {
        [
            self.leader_speed,
            self.follower_speed,
            self.heading,
            self.yaw_rate,
            self.lateral_speed,
            self.lidar,
            self.camera,
            self.stereo,
        ]
    }

    /// Checks noise levels and rates (a rate may not exceed the physics rate).
    pub fn validate(&self, prefix: &str, physics_hz: f64) -> Result<()> {
        for (name, ch) in NAMES.iter().zip(self.channels()) {
            let p = join(prefix, name);
            check(&p, "noise_std", ch.noise_std, Interval::closed(0.0, 100.0))?;
            check(&p, "rate_hz", ch.rate_hz, Interval::closed(0.0, physics_hz))?;
            check(&p, "delay", ch.delay, Interval::closed(0.0, MAX_DELAY))?;
            check(&p, "dropout", ch.dropout, Interval::closed_open(0.0, 1.0))?;
        }
        Ok(())
    }

    /// The channels from an array in [`NAMES`] order.
    pub fn from_channels(c: [Channel; CHANNELS]) -> Self {
        Self {
            leader_speed: c[0],
            follower_speed: c[1],
            heading: c[2],
            yaw_rate: c[3],
            lateral_speed: c[4],
            lidar: c[5],
            camera: c[6],
            stereo: c[7],
        }
    }

    /// Whether any channel is noisy.
    pub fn is_noisy(&self) -> bool {
        self.channels().iter().any(|c| c.noise_std > 0.0)
    }
}

/// One sampled signal: a delay line, a sample rate with zero-order hold, dropout and noise. The
/// sensors' channels and the V2V link are made of it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampledChannel {
    params: Channel,
    held: f64,
    last_sample: u64,
    delay: DelayLine<f64>,
}

impl SampledChannel {
    /// A channel sampled on a physics clock of `physics_hz`.
    pub fn new(params: Channel, physics_hz: f64) -> Self {
        Self { params, held: 0.0, last_sample: 0, delay: DelayLine::new(DelayLine::<f64>::steps(params.delay, physics_hz), 0.0) }
    }

    /// The reading at physics step `step` of the true value `truth` (`step == 0`: the first
    /// reading, never lost, with a history of the initial value); noise and dropout from `rng`.
    #[inline]
    pub fn sample(&mut self, truth: f64, step: u64, physics_hz: f64, rng: &mut ChaCha8Rng) -> f64 {
        if self.params.is_ideal() {
            // The truth, as the general path below computes it for an ideal channel (no delay,
            // hold, loss or noise: `truth + 0.0`, which turns -0 into +0), without its branches.
            self.held = truth + 0.0;
            return self.held;
        }
        self.sample_real(truth, step, physics_hz, rng)
    }

    /// [`Self::sample`] of a channel that is not ideal. Always inlined: a call per channel and
    /// physics step spent about a third of the channel's instructions saving and restoring
    /// registers.
    #[inline(always)]
    fn sample_real(&mut self, truth: f64, step: u64, physics_hz: f64, rng: &mut ChaCha8Rng) -> f64 {
        let ch = self.params;
        let value = if step == 0 {
            // Before any history, the channel has seen the initial state forever.
            self.delay.fill(truth);
            truth
        } else {
            self.delay.push(truth)
        };
        let due = if ch.rate_hz == 0.0 {
            true
        } else {
            // Index of the sample period that `step` falls in: the float's floor, as the cast
            // truncates it (the float is at least 1e-9, and a positive float truncates to its
            // floor), without a call of libm's `floor` on the generic target. Through `i64`,
            // whose conversions are one instruction each on x86-64 (`u64`'s are several): the
            // same values, as `step` and the index stay below 2^63 (the index is at most `step`,
            // the rate at most the physics rate).
            let idx = (step as i64 as f64 * ch.rate_hz / physics_hz + 1e-9) as i64 as u64;
            let due = step == 0 || idx != self.last_sample;
            self.last_sample = idx;
            due
        };
        // The first reading is never lost: the observers start from it.
        if due && !(ch.dropout > 0.0 && step > 0 && unit(rng) < ch.dropout) {
            let noise = if ch.noise_std > 0.0 {
                ch.noise_std * <StandardNormal as Distribution<f64>>::sample(&StandardNormal, rng)
            } else {
                0.0
            };
            self.held = value + noise;
        }
        self.held
    }

    /// Brings the delay line's slots of the next `steps` samples into the cache
    /// ([`DelayLine::prefetch`]).
    #[inline]
    pub fn prefetch(&self, steps: usize) {
        self.delay.prefetch(steps);
    }

    /// The last reading.
    pub fn last(&self) -> f64 {
        self.held
    }

    /// Restarts on a new signal `truth` (a new track): its history is the value now, and the
    /// reading is taken now (with noise, never lost).
    pub fn restart(&mut self, truth: f64, rng: &mut ChaCha8Rng) -> f64 {
        self.delay.fill(truth);
        let ch = self.params;
        let noise = if ch.noise_std > 0.0 { ch.noise_std * <StandardNormal as Distribution<f64>>::sample(&StandardNormal, rng) } else { 0.0 };
        self.held = truth + noise;
        self.held
    }

    /// Checks a restored channel.
    pub fn validate(&self, field: &str) -> Result<()> {
        self.delay.validate(field)
    }
}

/// The channels set in `mask` (bit `i`: channel `i`), in channel order.
#[inline]
fn channels_of(mut mask: u8) -> impl Iterator<Item = usize> {
    std::iter::from_fn(move || {
        (mask != 0).then(|| {
            let i = mask.trailing_zeros() as usize;
            mask &= mask - 1;
            i
        })
    })
}

/// The sensor suite of one follower: seeded noise and dropout, delay lines, zero-order holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sensors {
    /// Bit `i` set: channel `i` is not ideal. 0: every channel is, and the readings are the truth.
    real: u8,
    physics_hz: f64,
    rng: ChaCha8Rng,
    channels: [SampledChannel; CHANNELS],
    /// The readings of an ideal suite (which skips the channels).
    held: [f64; CHANNELS],
}

impl Sensors {
    /// A suite whose noise and dropout stream is fixed by `seed`.
    pub fn new(params: &SensorParams, physics_hz: f64, seed: u64) -> Self {
        let channels = params.channels();
        Self {
            real: Self::real(&channels),
            physics_hz,
            rng: ChaCha8Rng::seed_from_u64(seed),
            channels: channels.map(|c| SampledChannel::new(c, physics_hz)),
            held: [0.0; CHANNELS],
        }
    }

    /// The mask of the channels that are not ideal.
    fn real(channels: &[Channel; CHANNELS]) -> u8 {
        channels.iter().enumerate().filter(|(_, c)| !c.is_ideal()).fold(0, |m, (i, _)| m | 1 << i)
    }

    /// Checks a restored suite.
    pub fn validate(&self) -> Result<()> {
        for (name, c) in NAMES.iter().zip(&self.channels) {
            c.validate(&join("sensors", name))?;
        }
        if self.real != Self::real(&self.channels.each_ref().map(|c| c.params)) {
            return Err(Error::State("sensors.real: the mask of the channels that are not ideal disagrees with their parameters".into()));
        }
        Ok(())
    }

    /// Reads the sensors at physics step `step` given the true values; `step == 0` samples
    /// every channel. Out of line: inlined into the lanes' step, which calls it for the lanes
    /// whose suite is not ideal only, it cost the default (ideal) step 0.4 % more instructions.
    #[inline(never)]
    pub fn measure(&mut self, truth: &Measurement, step: u64) -> Measurement {
        if self.real == 0 {
            self.held = truth.to_array();
            return *truth;
        }
        let truth = truth.to_array();
        // The ideal channels read what [`SampledChannel::sample`] reads for them (`truth + 0.0`),
        // all at once and held here (their own `held` is not kept); the others in channel order,
        // which is the order they draw from the stream in. Skipping the ideal ones by the mask
        // saves their per-step check: a noisy suite's channels are mostly ideal.
        self.held = truth.map(|v| v + 0.0);
        for i in channels_of(self.real) {
            self.held[i] = self.channels[i].sample_real(truth[i], step, self.physics_hz, &mut self.rng);
        }
        Measurement::from_array(self.held)
    }

    /// Brings the delay lines' slots of the next `steps` physics steps into the cache
    /// ([`DelayLine::prefetch`]), for the channels that are not ideal.
    #[inline]
    pub fn prefetch(&self, steps: usize) {
        for i in channels_of(self.real) {
            self.channels[i].prefetch(steps);
        }
    }

    /// The last reading.
    pub fn last(&self) -> Measurement {
        Measurement::from_array(self.held)
    }

    /// A new target ([`crate::sensing::target`]): the channels on the car in front (its speed,
    /// `dxr`, `dyr`, `psi_r`) restart on its true values `truth`; returns the reading.
    pub fn restart_track(&mut self, truth: &Measurement) -> Measurement {
        let t = truth.to_array();
        if self.real == 0 {
            self.held = t;
            return *truth;
        }
        for i in RELATIVE {
            self.held[i] = self.channels[i].restart(t[i], &mut self.rng);
        }
        Measurement::from_array(self.held)
    }

    /// Whether every channel is ideal (the readings are the truth, and no noise is drawn).
    pub fn is_ideal(&self) -> bool {
        self.real == 0
    }

    /// The suite with the last reading `held` (an ideal suite's readings are kept outside it).
    pub fn with_last(&self, held: Measurement) -> Self {
        Self { held: held.to_array(), ..self.clone() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth(v: f64) -> Measurement {
        Measurement::from_array([v; CHANNELS])
    }

    #[test]
    fn noise_free_by_default_passes_truth_through() {
        let mut s = Sensors::new(&SensorParams::default(), 1000.0, 1);
        for k in 0..10 {
            assert_eq!(s.measure(&truth(k as f64), k), truth(k as f64));
        }
    }

    #[test]
    fn an_ideal_channel_reads_what_the_general_path_reads_bit_for_bit() {
        // The shortcut of an ideal channel against the path every other channel takes, on the
        // values where the two could part: signed zeros, infinities, NaN, tiny and huge numbers.
        let values = [0.0, -0.0, 1.5, -2.25, 1e-310, -1e-310, 1e300, f64::INFINITY, f64::NEG_INFINITY, f64::NAN];
        let (mut fast, mut general) = (SampledChannel::new(Channel::default(), 1000.0), SampledChannel::new(Channel::default(), 1000.0));
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for (step, &v) in values.iter().enumerate() {
            let (a, b) = (fast.sample(v, step as u64, 1000.0, &mut rng), general.sample_real(v, step as u64, 1000.0, &mut rng));
            assert_eq!(a.to_bits(), b.to_bits(), "{v}");
            // (A NaN reading is unequal to itself: its state's other fields are compared.)
            assert_eq!((fast.held.to_bits(), fast.last_sample), (general.held.to_bits(), general.last_sample), "{v}");
            assert_eq!(fast.delay, general.delay, "{v}");
        }
        // Neither drew from the stream.
        assert_eq!(rng, ChaCha8Rng::seed_from_u64(3));
    }

    #[test]
    fn a_mixed_suite_reads_what_its_channels_read_one_by_one() {
        // The suite skips its ideal channels by a mask; each channel sampled on its own, in
        // channel order from one stream, is what it stands for.
        let noisy = Channel { noise_std: 0.1, rate_hz: 250.0, delay: 0.003, dropout: 0.2 };
        let params = SensorParams { follower_speed: noisy, camera: Channel { noise_std: 0.05, ..Default::default() }, stereo: noisy, ..Default::default() };
        let mut suite = Sensors::new(&params, 1000.0, 9);
        let mut channels = params.channels().map(|c| SampledChannel::new(c, 1000.0));
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for k in 0..200u64 {
            let t: [f64; CHANNELS] = std::array::from_fn(|c| if k % 7 == 0 { -0.0 } else { (k * 8 + c as u64) as f64 * 0.01 });
            let got = suite.measure(&Measurement::from_array(t), k).to_array();
            let want: [f64; CHANNELS] = std::array::from_fn(|c| channels[c].sample(t[c], k, 1000.0, &mut rng));
            assert_eq!(got.map(f64::to_bits), want.map(f64::to_bits), "step {k}");
        }
        assert_eq!(suite.rng, rng);
        assert!(suite.validate().is_ok());
        let tampered = Sensors { real: 0, ..suite };
        assert!(tampered.validate().unwrap_err().to_string().contains("sensors.real"));
    }

    #[test]
    fn lanes_are_read_and_written_in_place() {
        let mut m = Measurement::splat::<crate::model::lanes::Wide>(&Measurement::default());
        let one = Measurement::from_array(std::array::from_fn(|c| c as f64 + 0.5));
        m.set_lane(3, &one);
        assert_eq!(m.lane(3), one);
        assert_eq!(m.lane(2), Measurement::default());
        assert_eq!(m.dyr.lane(3), 6.5);
    }

    #[test]
    fn zero_order_hold_at_the_sample_rate() {
        let params = SensorParams { lidar: Channel { rate_hz: 100.0, ..Default::default() }, ..Default::default() };
        let mut s = Sensors::new(&params, 1000.0, 1);
        let lidar: Vec<f64> = (0..25).map(|k| s.measure(&truth(k as f64), k).dxr).collect();
        assert_eq!(&lidar[..12], &[0., 0., 0., 0., 0., 0., 0., 0., 0., 0., 10., 10.]);
        assert_eq!(lidar[20], 20.0);
        // Other channels are unaffected.
        assert_eq!(s.measure(&truth(7.0), 25).vxl, 7.0);
    }

    #[test]
    fn noise_is_seeded_and_has_the_right_spread() {
        let params = SensorParams { camera: Channel { noise_std: 0.1, ..Default::default() }, ..Default::default() };
        let draw = |seed| {
            let mut s = Sensors::new(&params, 1000.0, seed);
            (0..20_000).map(|k| s.measure(&truth(1.0), k).dyr - 1.0).collect::<Vec<_>>()
        };
        let a = draw(3);
        assert_eq!(a, draw(3));
        assert_ne!(a, draw(4));
        let mean = a.iter().sum::<f64>() / a.len() as f64;
        let sd = (a.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / a.len() as f64).sqrt();
        assert!(mean.abs() < 0.004 && (sd - 0.1).abs() < 0.003, "mean {mean} sd {sd}");
    }

    #[test]
    fn delay_shifts_the_readings_by_whole_physics_steps() {
        let params = SensorParams { lidar: Channel { delay: 0.005, ..Default::default() }, ..Default::default() };
        let mut s = Sensors::new(&params, 1000.0, 1);
        let lidar: Vec<f64> = (0..10).map(|k| s.measure(&truth(10.0 + k as f64), k).dxr).collect();
        assert_eq!(lidar, [10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 11.0, 12.0, 13.0, 14.0]);
        assert_eq!(s.measure(&truth(3.0), 10).vxl, 3.0, "other channels are instant");
    }

    #[test]
    fn dropout_holds_the_last_reading_at_the_configured_rate() {
        let params = SensorParams { camera: Channel { dropout: 0.3, ..Default::default() }, ..Default::default() };
        let mut s = Sensors::new(&params, 1000.0, 5);
        let n = 50_000;
        let held = (1..=n).filter(|&k| s.measure(&truth(k as f64), k as u64).dyr != k as f64).count();
        let rate = held as f64 / n as f64;
        assert!((rate - 0.3).abs() < 0.01, "lost {rate}");
        // A lost sample holds the previous reading exactly.
        let mut s = Sensors::new(&params, 1000.0, 5);
        let mut last = s.measure(&truth(0.0), 0).dyr;
        for k in 1..200u64 {
            let r = s.measure(&truth(k as f64), k).dyr;
            assert!(r == k as f64 || r == last);
            last = r;
        }
    }

    #[test]
    fn validation() {
        let p = SensorParams { stereo: Channel { noise_std: -1.0, ..Default::default() }, ..Default::default() };
        assert!(p.validate("sensors", 1000.0).unwrap_err().to_string().contains("sensors.stereo.noise_std"));
        let p = SensorParams { lidar: Channel { rate_hz: 2000.0, ..Default::default() }, ..Default::default() };
        assert!(p.validate("sensors", 1000.0).unwrap_err().to_string().contains("sensors.lidar.rate_hz = 2000"));
        let p = SensorParams { lidar: Channel { delay: 1.2, ..Default::default() }, ..Default::default() };
        let e = p.validate("sensors", 1000.0).unwrap_err().to_string();
        assert!(e.contains("sensors.lidar.delay = 1.2") && e.contains("[0, 1]"), "{e}");
        let p = SensorParams { camera: Channel { dropout: 1.0, ..Default::default() }, ..Default::default() };
        let e = p.validate("sensors", 1000.0).unwrap_err().to_string();
        assert!(e.contains("sensors.camera.dropout = 1") && e.contains("[0, 1)"), "{e}");
    }
}
