//! The random scenario's generator: a seeded leader behaviour (cruising, speed changes, hard
//! braking to standstill and pull-away, lane changes both ways, curves) within configured bounds,
//! each lane change and curve mild enough for a lateral-acceleration limit at its speed.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Interval, Result, check, inconsistent};
use crate::leader::scripted::{HeadingProfile, HeadingStep, SpeedProfile, StepKind};
use crate::road::RoadParams;
use crate::rng::unit;

/// Bounds of the random scenario generator. Every draw lies within them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RandomScenarioParams {
    /// Episode length [s].
    pub duration: f64,
    /// Leader's initial speed range [m/s].
    pub initial_speed: (f64, f64),
    /// Range of the leader's cruise speeds after speed changes [m/s].
    pub speed: (f64, f64),
    /// Follower's initial speed minus the leader's [m/s].
    pub speed_offset: (f64, f64),
    /// Initial gap range (S to Q) [m].
    pub initial_gap: (f64, f64),
    /// Largest initial offset of the follower from its lane centre [m].
    pub lateral_jitter: f64,
    /// Largest initial heading error of the follower [rad].
    pub heading_jitter: f64,
    /// Probability that the follower starts in another lane than the leader.
    pub other_lane_probability: f64,
    /// Acceleration range of ordinary speed changes [m/s^2].
    pub accel: (f64, f64),
    /// Deceleration range of ordinary speed changes [m/s^2].
    pub decel: (f64, f64),
    /// Deceleration range of hard braking to standstill [m/s^2].
    pub hard_brake: (f64, f64),
    /// Standstill duration after hard braking [s].
    pub standstill: (f64, f64),
    /// Cruise duration between speed events [s].
    pub cruise: (f64, f64),
    /// Weights of the speed events: cruise, speed change, hard brake to standstill.
    pub speed_event_weights: (f64, f64, f64),
    /// Distance between path events [m].
    pub path_gap: (f64, f64),
    /// Weights of the path events: straight, lane change, curve.
    pub path_event_weights: (f64, f64, f64),
    /// Lane-change length range [m] (lengthened, within range, to respect `lateral_accel_max`).
    pub lane_change_length: (f64, f64),
    /// Curve length range [m].
    pub curve_length: (f64, f64),
    /// Largest heading change of one curve [rad].
    pub curve_heading_max: f64,
    /// Largest lateral acceleration of the leader on curves and lane changes [m/s^2].
    pub lateral_accel_max: f64,
}

impl Default for RandomScenarioParams {
    fn default() -> Self {
        Self {
            duration: 60.0,
            initial_speed: (8.0, 28.0),
            speed: (5.0, 30.0),
            speed_offset: (-4.0, 4.0),
            initial_gap: (15.0, 50.0),
            lateral_jitter: 0.5,
            heading_jitter: 0.02,
            other_lane_probability: 0.3,
            accel: (0.5, 1.5),
            decel: (0.5, 2.0),
            hard_brake: (3.0, 5.0),
            standstill: (1.0, 8.0),
            cruise: (2.0, 10.0),
            speed_event_weights: (0.4, 0.45, 0.15),
            path_gap: (30.0, 200.0),
            path_event_weights: (0.3, 0.4, 0.3),
            lane_change_length: (60.0, 200.0),
            curve_length: (50.0, 300.0),
            curve_heading_max: 0.5,
            lateral_accel_max: 2.0,
        }
    }
}

fn check_range(prefix: &str, name: &str, (lo, hi): (f64, f64), allowed: Interval) -> Result<()> {
    check(prefix, format_args!("{name}[0]"), lo, allowed)?;
    check(prefix, format_args!("{name}[1]"), hi, allowed)?;
    if lo > hi {
        return Err(inconsistent(prefix, name, format!("lower bound {lo} exceeds upper bound {hi}")));
    }
    Ok(())
}

fn check_weights(prefix: &str, name: &str, w: (f64, f64, f64)) -> Result<()> {
    for (i, v) in [w.0, w.1, w.2].into_iter().enumerate() {
        check(prefix, format_args!("{name}[{i}]"), v, Interval::closed(0.0, 1e3))?;
    }
    if w.0 + w.1 + w.2 <= 0.0 {
        return Err(inconsistent(prefix, name, "weights must not all be zero"));
    }
    Ok(())
}

/// Fractions of the road's grip `mu g` the random leader uses on a friction-limited road: hard
/// braking, ordinary decelerations, and accelerations and cornering.
pub const GRIP_USE: (f64, f64, f64) = (0.9, 0.7, 0.5);

impl RandomScenarioParams {
    /// The bounds capped to a leader driving on a road of grip `grip` = `mu g` [m/s^2]
    /// ([`GRIP_USE`]).
    pub fn within_grip(&self, grip: f64) -> Self {
        let cap = |(lo, hi): (f64, f64), c: f64| (lo.min(c), hi.min(c));
        let (hard, ordinary, gentle) = (GRIP_USE.0 * grip, GRIP_USE.1 * grip, GRIP_USE.2 * grip);
        Self {
            hard_brake: cap(self.hard_brake, hard),
            decel: cap(self.decel, ordinary),
            accel: cap(self.accel, gentle),
            lateral_accel_max: self.lateral_accel_max.min(gentle),
            ..*self
        }
    }

    /// Checks every bound.
    pub fn validate(&self, p: &str) -> Result<()> {
        check(p, "duration", self.duration, Interval::closed(1.0, 3600.0))?;
        check_range(p, "initial_speed", self.initial_speed, Interval::closed(0.0, 50.0))?;
        check_range(p, "speed", self.speed, Interval::closed(0.5, 50.0))?;
        check_range(p, "speed_offset", self.speed_offset, Interval::closed(-20.0, 20.0))?;
        check_range(p, "initial_gap", self.initial_gap, Interval::closed(1.0, 300.0))?;
        check(p, "lateral_jitter", self.lateral_jitter, Interval::closed(0.0, 2.0))?;
        check(p, "heading_jitter", self.heading_jitter, Interval::closed(0.0, 0.5))?;
        check(p, "other_lane_probability", self.other_lane_probability, Interval::closed(0.0, 1.0))?;
        check_range(p, "accel", self.accel, Interval::closed(0.05, 5.0))?;
        check_range(p, "decel", self.decel, Interval::closed(0.05, 10.0))?;
        check_range(p, "hard_brake", self.hard_brake, Interval::closed(0.05, 10.0))?;
        check_range(p, "standstill", self.standstill, Interval::closed(0.0, 600.0))?;
        check_range(p, "cruise", self.cruise, Interval::closed(0.1, 600.0))?;
        check_weights(p, "speed_event_weights", self.speed_event_weights)?;
        check_range(p, "path_gap", self.path_gap, Interval::closed(1.0, 1e4))?;
        check_weights(p, "path_event_weights", self.path_event_weights)?;
        check_range(p, "lane_change_length", self.lane_change_length, Interval::closed(20.0, 1e4))?;
        check_range(p, "curve_length", self.curve_length, Interval::closed(5.0, 1e4))?;
        check(p, "curve_heading_max", self.curve_heading_max, Interval::closed(0.0, 1.5))?;
        check(p, "lateral_accel_max", self.lateral_accel_max, Interval::open_closed(0.0, 10.0))
    }
}

/// The speed profile the random generator draws from `seed` within `p` (the excitation
/// scenario's random drive).
pub fn random_speed(p: &RandomScenarioParams, seed: u64) -> Result<SpeedProfile> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Gen { rng: &mut rng }.speed_profile(p)
}

/// The random generator's draws.
pub(crate) struct Gen<'a> {
    pub(crate) rng: &'a mut ChaCha8Rng,
}

impl Gen<'_> {
    pub(crate) fn unit(&mut self) -> f64 {
        unit(self.rng)
    }
    pub(crate) fn uniform(&mut self, (lo, hi): (f64, f64)) -> f64 {
        lo + (hi - lo) * self.unit()
    }
    pub(crate) fn index(&mut self, n: u32) -> u32 {
        ((self.unit() * n as f64) as u32).min(n - 1)
    }
    pub(crate) fn choose(&mut self, w: (f64, f64, f64)) -> usize {
        let x = self.unit() * (w.0 + w.1 + w.2);
        if x < w.0 { 0 } else if x < w.0 + w.1 { 1 } else { 2 }
    }

    /// Speed knots: cruises, speed changes and hard stops, until the duration is covered.
    pub(crate) fn speed_profile(&mut self, p: &RandomScenarioParams) -> Result<SpeedProfile> {
        let mut t = 0.0;
        let mut v = self.uniform(p.initial_speed);
        let mut knots = vec![(0.0, v)];
        while t < p.duration {
            match self.choose(p.speed_event_weights) {
                0 => t += self.uniform(p.cruise),
                1 => {
                    let target = self.uniform(p.speed);
                    let rate = if target > v { self.uniform(p.accel) } else { self.uniform(p.decel) };
                    t += ((target - v).abs() / rate).max(0.1);
                    v = target;
                }
                _ => {
                    if v > 0.0 {
                        t += v / self.uniform(p.hard_brake);
                        v = 0.0;
                        knots.push((t, v));
                    }
                    t += self.uniform(p.standstill).max(0.1);
                    knots.push((t, v));
                    let target = self.uniform(p.speed);
                    t += target / self.uniform(p.accel);
                    v = target;
                }
            }
            knots.push((t, v));
        }
        SpeedProfile::new(knots)
    }

    /// Heading steps placed along the distance the leader covers: lane changes within the
    /// road and curves, each mild enough for `lateral_accel_max` at the speed it is driven.
    pub(crate) fn heading_profile(&mut self, p: &RandomScenarioParams, road: &RoadParams, speed: &SpeedProfile, mut lane: u32) -> Result<HeadingProfile> {
        let table = DistanceTable::new(speed, p.duration);
        let mut steps = Vec::new();
        let mut s = self.uniform(p.path_gap);
        while s < table.total() {
            let kind = self.choose(p.path_event_weights);
            let mut advance = 0.0;
            if kind == 1 && road.lanes > 1 {
                let left = lane == 0 || (lane + 1 < road.lanes && self.unit() < 0.5);
                let offset = if left { road.lane_width } else { -road.lane_width };
                let len0 = self.uniform(p.lane_change_length);
                // Peak curvature of the two-step bump is about 8|offset|/L^2 (A ~ 2|offset|/L).
                let v = table.max_speed(s, s + p.lane_change_length.1);
                let need = v * (8.0 * offset.abs() / p.lateral_accel_max).sqrt();
                let len = len0.max(need);
                if len <= p.lane_change_length.1 {
                    steps.extend(HeadingProfile::lane_change(s, len, offset)?);
                    lane = if left { lane + 1 } else { lane - 1 };
                    advance = len;
                }
            } else if kind == 2 && p.curve_heading_max > 0.0 {
                let len = self.uniform(p.curve_length);
                let v = table.max_speed(s, s + len).max(1.0);
                // Peak curvature of a cycloidal step is 2|delta|/L.
                let cap = (p.lateral_accel_max * len / (2.0 * v * v)).min(p.curve_heading_max);
                let delta = self.uniform((-cap, cap));
                steps.push(HeadingStep { start: s, length: len, delta, kind: StepKind::Curve });
                advance = len;
            }
            s += advance + self.uniform(p.path_gap);
        }
        HeadingProfile::new(steps)
    }
}

/// Travelled distance at each speed knot, to map distance back to time and speed.
struct DistanceTable {
    /// `(t, v, s)` at each knot, then at the end of the episode.
    rows: Vec<(f64, f64, f64)>,
}

impl DistanceTable {
    fn new(speed: &SpeedProfile, duration: f64) -> Self {
        let mut rows = Vec::with_capacity(speed.knots().len() + 1);
        let mut s = 0.0;
        let (mut tp, mut vp) = (0.0, speed.at(0.0).0);
        for &(t, v) in speed.knots().iter().chain(std::iter::once(&(duration, speed.at(duration).0))) {
            if t < tp {
                continue;
            }
            s += 0.5 * (vp + v) * (t - tp);
            rows.push((t, v, s));
            (tp, vp) = (t, v);
        }
        Self { rows }
    }

    fn total(&self) -> f64 {
        self.rows.last().map_or(0.0, |r| r.2)
    }

    /// Largest speed while the travelled distance lies in `[s0, s1]` (speed is monotone
    /// between knots, so the knots bracketing the stretch bound it).
    fn max_speed(&self, s0: f64, s1: f64) -> f64 {
        let r = &self.rows;
        let first = r.partition_point(|row| row.2 < s0).saturating_sub(1);
        let last = r.partition_point(|row| row.2 <= s1).min(r.len() - 1);
        r[first..=last].iter().map(|row| row.1).fold(0.0, f64::max)
    }
}