//! The excitation scenario's leader: a straight road and a speed that excites a platoon (a sine
//! for the frequency response, a brake pulse, the paper's stop and go, a random drive), for the
//! string-stability analysis.

use serde::{Deserialize, Serialize};

use crate::error::{Interval, Result, check};
use crate::leader::random::{RandomScenarioParams, random_speed};

/// How the excitation scenario's leader drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ExcitationKind {
    /// Speed `speed + amplitude sin(2 pi frequency t)`: the frequency response of a platoon.
    #[default]
    Sine,
    /// A brake pulse: `decel` down by `delta`, 5 s there, back up at 1 m/s^2.
    Brake,
    /// The paper's stop-and-go speed profile on a straight road.
    StopAndGo,
    /// A seeded random speed profile (the random scenario's, within `random`), straight.
    Random,
}

/// The excitation scenario: a straight road, the leader in the right lane cruising at `speed`
/// for `settle` seconds, then the excitation; the first follower starts behind it at its desired
/// gap and speed, so that a platoon starts at rest in its own frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExcitationParams {
    /// What the leader does.
    pub kind: ExcitationKind,
    /// Cruise speed [m/s].
    pub speed: f64,
    /// Sine: frequency [Hz].
    pub frequency: f64,
    /// Sine: speed amplitude [m/s].
    pub amplitude: f64,
    /// Brake: deceleration [m/s^2].
    pub decel: f64,
    /// Brake: speed drop [m/s].
    pub delta: f64,
    /// Cruise before the excitation [s].
    pub settle: f64,
    /// Episode length [s] (stop and go: the paper's 80 s after `settle`).
    pub duration: f64,
}

impl Default for ExcitationParams {
    fn default() -> Self {
        Self { kind: ExcitationKind::Sine, speed: 20.0, frequency: 0.1, amplitude: 1.0, decel: 3.0, delta: 8.0, settle: 10.0, duration: 120.0 }
    }
}

impl ExcitationParams {
    /// Checks the fields.
    pub fn validate(&self, p: &str) -> Result<()> {
        check(p, "speed", self.speed, Interval::closed(0.0, 50.0))?;
        check(p, "frequency", self.frequency, Interval::closed(0.001, 5.0))?;
        check(p, "amplitude", self.amplitude, Interval::closed(0.0, self.speed.max(0.0)))?;
        check(p, "decel", self.decel, Interval::open_closed(0.0, 10.0))?;
        check(p, "delta", self.delta, Interval::closed(0.0, self.speed.max(0.0)))?;
        check(p, "settle", self.settle, Interval::closed(0.0, 600.0))?;
        check(p, "duration", self.duration, Interval::closed(1.0, 3600.0))
    }

    /// The leader's speed knots.
    pub(crate) fn knots(&self, random: &RandomScenarioParams, seed: u64) -> Result<Vec<(f64, f64)>> {
        let (v, t0) = (self.speed, self.settle);
        Ok(match self.kind {
            ExcitationKind::Sine => {
                let dt = (0.025 / self.frequency).min(0.05);
                let n = ((self.duration - t0).max(0.0) / dt).ceil() as usize;
                let mut k = vec![(0.0, v)];
                k.extend((0..=n).map(|j| {
                    let t = t0 + j as f64 * dt;
                    (t, v + self.amplitude * (std::f64::consts::TAU * self.frequency * (t - t0)).sin())
                }));
                k.dedup_by(|b, a| b.0 <= a.0);
                k
            }
            ExcitationKind::Brake => {
                let (low, t1) = (v - self.delta, t0 + self.delta / self.decel);
                vec![(0.0, v), (t0, v), (t1, low), (t1 + 5.0, low), (t1 + 5.0 + self.delta, v)]
            }
            ExcitationKind::StopAndGo => {
                let kmh = [(0.0, 36.0), (10.0, 60.0), (14.0, 60.0), (22.33, 0.0), (40.0, 0.0), (50.0, 60.0), (60.0, 60.0), (64.0, 35.0), (66.0, 36.0), (80.0, 36.0)];
                let mut k = vec![(0.0, 10.0)];
                k.extend(kmh.iter().map(|&(t, s)| (t0 + t, s / 3.6)).filter(|&(t, _)| t > 0.0));
                k
            }
            ExcitationKind::Random => {
                let p = RandomScenarioParams { duration: self.duration, initial_speed: (v, v), ..*random };
                random_speed(&p, seed)?.knots().to_vec()
            }
        })
    }
}