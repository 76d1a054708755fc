//! Leaders from recorded trajectories: positions sampled at 10-25 Hz (real drivers' tracks,
//! traffic simulators' output) turned into a leader the observers can differentiate.
//!
//! Per trajectory, in order:
//!
//! 1. **Checks** on the samples as read (the file's rows): every value finite, time strictly
//!    increasing, no gap between samples above 1 s (a sample rate of at least 1 Hz), at least
//!    four samples, the follower's columns complete where there is a follower.
//! 2. **Smoothing** (`trajectory.smoothing = sigma` seconds; 0, the default, for clean simulator
//!    output): positions (and headings when given) are convolved with a zero-phase Gaussian
//!    kernel of standard deviation `sigma`, truncated at `3 sigma` and shrunk symmetrically near
//!    the ends so that no end is biased (the symmetric smoothing of Thiemann, Treiber & Kesting,
//!    "Estimating acceleration and lane-changing dynamics from NGSIM trajectory data", 2008).
//! 3. **Reference point**: the file's `(x, y)` is the vehicle's centre; the leader's CG is placed
//!    so that its rear axle sits [`REAR_OVERHANG`] ahead of the recorded rear bumper (with the
//!    file's `length`, else this project's car), and the samples are shifted there.
//! 4. **Interpolation**: clamped cubic splines `X(t)`, `Y(t)` through the samples (C2: position,
//!    velocity and acceleration continuous at the physics rate; end slopes from the cubic through
//!    the first and last four samples). The heading is the velocity's direction at each sample
//!    (the file's `heading` where given), held below [`HOLD_SPEED`] where the direction of a
//!    standing car means nothing, unwrapped and splined in turn, so the yaw rate is continuous.
//!    The leader drives along its heading: `vxl = V . e_psi`, `rl = psi'`, `vxl' = A . e_psi +
//!    rl (V . n_psi)`, `rl' = psi''`.
//! 5. **Plausibility**: at every sample, the speed and the acceleration (after smoothing) must be
//!    what a car reaches (below [`MAX_SPEED`] and [`MAX_ACCEL`]); a given `speed` column must
//!    agree with the positions (rms within 1 m/s), which catches feet taken for metres.
//!
//! An episode draws one trajectory of the set (uniformly) and, with `trajectory.window`, a window
//! of that length starting uniformly within it, from the episode seed.

use std::f64::consts::{PI, TAU};
use std::sync::Arc;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::error::{Error, Interval, Result, check};
use crate::leader::{HeadingSample, LeaderKinematics, LeaderModel, LeaderState};
use crate::randomize::unit;
use crate::scenario::{RoadOutline, RoadParams, Scenario, ScenarioName};
use crate::vehicle::{FRONT_OVERHANG, REAR_OVERHANG, VehicleParams, VehicleState};

/// Below this speed a recorded heading is held [m/s].
pub const HOLD_SPEED: f64 = 0.5;
/// The fastest a recorded car may drive [m/s] (250 km/h).
pub const MAX_SPEED: f64 = 70.0;
/// The largest acceleration magnitude a recorded car may show, longitudinal and lateral
/// together [m/s^2] (1.5 g).
pub const MAX_ACCEL: f64 = 15.0;
/// Longest gap between samples [s] (a sample rate of at least 1 Hz).
pub const MAX_SAMPLE_GAP: f64 = 1.0;

/// Settings of the trajectory scenario (the configuration's `trajectory` section; which file the
/// trajectories come from is the Python layer's, which reads it into [`TrackData`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrajectoryParams {
    /// Episode length [s]: a window of this length drawn within the trajectory; `None`: the
    /// whole trajectory.
    pub window: Option<f64>,
    /// Initial gap from the follower's front axle to the leader's rear axle [m]; `None`: the
    /// recorded follower's where the file has one, else the desired gap at the leader's speed.
    pub gap: Option<f64>,
    /// Initial follower speed [m/s]; `None`: the recorded follower's, else the leader's.
    pub speed: Option<f64>,
    /// Standard deviation of the Gaussian smoothing of the positions [s] (0: none; about 0.5 s
    /// for NGSIM's video tracks).
    pub smoothing: f64,
    /// Without lane geometry in the file, the follower leaves the road beyond this distance
    /// from the leader's path [m].
    pub corridor: f64,
}

impl Default for TrajectoryParams {
    fn default() -> Self {
        Self { window: None, gap: None, speed: None, smoothing: 0.0, corridor: 3.5 }
    }
}

impl TrajectoryParams {
    /// Checks the fields.
    pub fn validate(&self, p: &str) -> Result<()> {
        if let Some(w) = self.window {
            check(p, "window", w, Interval::closed(1.0, 1e5))?;
        }
        if let Some(g) = self.gap {
            check(p, "gap", g, Interval::closed(0.5, 300.0))?;
        }
        if let Some(v) = self.speed {
            check(p, "speed", v, Interval::closed(0.0, MAX_SPEED))?;
        }
        check(p, "smoothing", self.smoothing, Interval::closed(0.0, 5.0))?;
        check(p, "corridor", self.corridor, Interval::closed(1.0, 50.0))
    }
}

/// Straight lanes along `+X`, numbered from the right.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaneGeometry {
    /// Number of lanes.
    pub count: u32,
    /// Lane width [m].
    pub width: f64,
    /// `Y` of the road's right edge [m].
    pub right_edge: f64,
}

impl LaneGeometry {
    /// `Y` of the right lane's centre [m].
    pub fn lane0_centre(&self) -> f64 {
        self.right_edge + 0.5 * self.width
    }
}

/// A recorded follower's columns, on its leader's rows.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FollowerData {
    /// Centre `X` [m].
    pub x: Vec<f64>,
    /// Centre `Y` [m].
    pub y: Vec<f64>,
    /// Heading [rad], if recorded.
    pub heading: Option<Vec<f64>>,
    /// Speed [m/s], if recorded.
    pub speed: Option<Vec<f64>>,
    /// Vehicle length [m], if known.
    pub length: Option<f64>,
}

/// One trajectory as read from a file, before any processing. `rows[k]` is the file row of
/// sample `k`, for error messages (empty: errors name sample indices).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackData {
    /// The file it was read from (for error messages).
    pub file: String,
    /// The trajectory's id in its file.
    pub id: String,
    /// File row of each sample.
    pub rows: Vec<u64>,
    /// Time [s].
    pub t: Vec<f64>,
    /// Centre `X` [m] (along the road).
    pub x: Vec<f64>,
    /// Centre `Y` [m] (to the left).
    pub y: Vec<f64>,
    /// Heading [rad], counter-clockwise from `+X`, if recorded.
    pub heading: Option<Vec<f64>>,
    /// Speed [m/s], if recorded (checked against the positions).
    pub speed: Option<Vec<f64>>,
    /// Vehicle length [m], if known.
    pub length: Option<f64>,
    /// The road's lanes, if known.
    pub lanes: Option<LaneGeometry>,
    /// A recorded follower behind this leader, if any.
    pub follower: Option<FollowerData>,
}

/// A clamped cubic spline through `(t_k, y_k)`: per segment `y = a + b u + c u^2 + d u^3`,
/// `u = t - t_k`.
#[derive(Debug, Clone, PartialEq)]
struct Spline {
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
    fn new(ts: &[f64], ys: &[f64]) -> Self {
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
    fn eval(&self, i: usize, u: f64) -> [f64; 4] {
        let [a, b, c, d] = self.coef[i];
        [a + u * (b + u * (c + u * d)), b + u * (2.0 * c + 3.0 * d * u), 2.0 * c + 6.0 * d * u, 6.0 * d]
    }
}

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
fn unwrap(a: &[f64]) -> Vec<f64> {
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

/// The motion of one recorded car along its splines.
#[derive(Debug, Clone, PartialEq)]
pub struct Motion {
    x: Spline,
    y: Spline,
    psi: Spline,
}

/// One recorded car's state at an instant.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RecordedState {
    /// Position of the model's CG [m].
    pub x: f64,
    /// Position of the model's CG [m].
    pub y: f64,
    /// Heading [rad].
    pub psi: f64,
    /// Speed along the heading [m/s].
    pub v: f64,
    /// Acceleration along the heading [m/s^2].
    pub accel: f64,
    /// Yaw rate [rad/s].
    pub r: f64,
    /// Yaw acceleration [rad/s^2].
    pub r_dot: f64,
    /// Speed across the heading (what the kinematic model neglects) [m/s].
    pub v_lat: f64,
}

impl Motion {
    #[inline]
    fn at(&self, i: usize, u: f64) -> RecordedState {
        let ([x, vx, ax, _], [y, vy, ay, _], [psi, r, r_dot, _]) = (self.x.eval(i, u), self.y.eval(i, u), self.psi.eval(i, u));
        let (s, c) = psi.sin_cos();
        let (v, v_lat) = (vx * c + vy * s, -vx * s + vy * c);
        RecordedState { x, y, psi, v, accel: ax * c + ay * s + r * v_lat, r, r_dot, v_lat }
    }
}

/// One trajectory, ready to drive: splines of the leader (and of a recorded follower).
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    /// The file it came from.
    pub file: String,
    /// Its id in the file.
    pub id: String,
    /// Sample times [s].
    pub t: Vec<f64>,
    /// Distance the leader has travelled at each sample [m].
    pub s: Vec<f64>,
    /// The leader (its CG).
    pub leader: Motion,
    /// The recorded follower (its model CG), if any.
    pub follower: Option<Motion>,
    /// The road's lanes, if known.
    pub lanes: Option<LaneGeometry>,
}

/// Where in a track: the segment of `t` and the offset into it.
#[inline]
fn locate(ts: &[f64], t: f64, hint: usize) -> (usize, f64) {
    let last = ts.len() - 2;
    let mut i = hint.min(last);
    if t < ts[i] || t >= ts[i + 1] {
        i = ts.partition_point(|&x| x <= t).saturating_sub(1).min(last);
    }
    (i, t - ts[i])
}

impl Track {
    /// First sample time [s].
    pub fn start(&self) -> f64 {
        self.t[0]
    }
    /// Last sample time [s].
    pub fn end(&self) -> f64 {
        self.t[self.t.len() - 1]
    }
    /// Duration [s].
    pub fn duration(&self) -> f64 {
        self.end() - self.start()
    }

    /// The leader at time `t` (clamped to the track), with the segment found (a hint for the next
    /// call).
    #[inline]
    pub fn leader_at(&self, t: f64, hint: usize) -> (RecordedState, usize) {
        let (i, u) = locate(&self.t, t.clamp(self.start(), self.end()), hint);
        (self.leader.at(i, u), i)
    }

    /// The recorded follower at time `t`, if there is one.
    pub fn follower_at(&self, t: f64) -> Option<RecordedState> {
        let (i, u) = locate(&self.t, t.clamp(self.start(), self.end()), 0);
        self.follower.as_ref().map(|f| f.at(i, u))
    }

    /// The leader's travelled distance at time `t` [m].
    pub fn distance_at(&self, t: f64) -> f64 {
        let (i, u) = locate(&self.t, t.clamp(self.start(), self.end()), 0);
        self.s[i] + self.segment_distance(i, u)
    }

    /// Distance along segment `i` from its start to `u` seconds in (Simpson's rule).
    fn segment_distance(&self, i: usize, u: f64) -> f64 {
        let speed = |u: f64| {
            let (vx, vy) = (self.leader.x.eval(i, u)[1], self.leader.y.eval(i, u)[1]);
            vx.hypot(vy)
        };
        u / 6.0 * (speed(0.0) + 4.0 * speed(0.5 * u) + speed(u))
    }

    /// The leader's CG at every sample between times `t0` and `t1`, as `(x, y, heading)`.
    pub fn path(&self, t0: f64, t1: f64) -> Vec<(f64, f64, f64)> {
        let (a, b) = (self.t.partition_point(|&t| t < t0), self.t.partition_point(|&t| t <= t1));
        (a..b).map(|k| {
            let (i, u) = if k + 1 < self.t.len() { (k, 0.0) } else { (k - 1, self.t[k] - self.t[k - 1]) };
            let st = self.leader.at(i, u);
            (st.x, st.y, st.psi)
        })
        .collect()
    }
}

/// A data error: which trajectory, file row and column, and what is wrong.
fn bad(track: &TrackData, k: Option<usize>, column: &str, reason: impl Into<String>) -> Error {
    let row = k.map(|k| track.rows.get(k).copied().unwrap_or(k as u64));
    Error::Data { file: track.file.clone(), trajectory: track.id.clone(), row, column: column.into(), reason: reason.into() }
}

fn check_column(d: &TrackData, name: &str, v: &[f64]) -> Result<()> {
    if v.len() != d.t.len() {
        return Err(bad(d, None, name, format!("has {} values for {} times", v.len(), d.t.len())));
    }
    match v.iter().position(|x| !x.is_finite()) {
        Some(k) => Err(bad(d, Some(k), name, format!("{} is not a number", v[k]))),
        None => Ok(()),
    }
}

/// Headings at the samples: the given ones, else the velocity's direction, held where slow.
fn headings(given: Option<&[f64]>, x: &Spline, y: &Spline, ts: &[f64]) -> Vec<f64> {
    if let Some(h) = given {
        return unwrap(h);
    }
    let n = ts.len();
    let vel = |k: usize| {
        let (i, u) = if k + 1 < n { (k, 0.0) } else { (k - 1, ts[k] - ts[k - 1]) };
        (x.eval(i, u)[1], y.eval(i, u)[1])
    };
    let raw: Vec<Option<f64>> = (0..n)
        .map(|k| {
            let (vx, vy) = vel(k);
            (vx.hypot(vy) >= HOLD_SPEED).then(|| vy.atan2(vx))
        })
        .collect();
    let first = raw.iter().flatten().next().copied().unwrap_or(0.0);
    let mut held = first;
    let filled: Vec<f64> = raw.iter().map(|h| {
        if let Some(h) = h {
            held = *h;
        }
        held
    })
    .collect();
    unwrap(&filled)
}

/// The model CG's offset ahead of a recorded centre for a car of `length` [m] (this project's
/// car when unknown): the leader's rear axle sits `REAR_OVERHANG` ahead of its rear bumper.
fn leader_offset(length: Option<f64>, v: &VehicleParams) -> f64 {
    let length = length.unwrap_or(v.lf + v.lr + FRONT_OVERHANG + REAR_OVERHANG);
    REAR_OVERHANG + v.lr - 0.5 * length
}

/// The model CG's offset ahead of a recorded follower's centre: its front axle sits
/// `FRONT_OVERHANG` behind its front bumper.
fn follower_offset(length: Option<f64>, v: &VehicleParams) -> f64 {
    let length = length.unwrap_or(v.lf + v.lr + FRONT_OVERHANG + REAR_OVERHANG);
    0.5 * length - FRONT_OVERHANG - v.lf
}

/// Smoothed, shifted to the model's CG and splined; checked for plausibility.
/// One car's columns: `x`, `y`, and the optional `heading` and `speed`.
struct Columns<'a> {
    x: &'a [f64],
    y: &'a [f64],
    heading: Option<&'a [f64]>,
    speed: Option<&'a [f64]>,
}

fn motion(d: &TrackData, cols: Columns<'_>, names: [&str; 4], offset: f64, sigma: f64) -> Result<Motion> {
    let ts = &d.t;
    let (x, y) = (smooth(ts, cols.x, sigma), smooth(ts, cols.y, sigma));
    let given = cols.heading.map(|h| smooth(ts, &unwrap(h), sigma));
    // Headings of the centre's path first, then the CG placed along them.
    let (sx, sy) = (Spline::new(ts, &x), Spline::new(ts, &y));
    let psi = headings(given.as_deref(), &sx, &sy, ts);
    let (cx, cy): (Vec<f64>, Vec<f64>) = (0..ts.len()).map(|k| (x[k] + offset * psi[k].cos(), y[k] + offset * psi[k].sin())).unzip();
    let m = Motion { x: Spline::new(ts, &cx), y: Spline::new(ts, &cy), psi: Spline::new(ts, &psi) };
    let n = ts.len();
    let mut speed_err = 0.0;
    for k in 0..n {
        let (i, u) = if k + 1 < n { (k, 0.0) } else { (k - 1, ts[k] - ts[k - 1]) };
        let [_, vx, ax, _] = m.x.eval(i, u);
        let [_, vy, ay, _] = m.y.eval(i, u);
        let (v, a) = (vx.hypot(vy), ax.hypot(ay));
        let xy = format!("{}, {}", names[0], names[1]);
        if v > MAX_SPEED {
            return Err(bad(d, Some(k), &xy, format!("speed {v:.1} m/s is more than any car drives ({MAX_SPEED} m/s): are the units metres and seconds?")));
        }
        if a > MAX_ACCEL {
            return Err(bad(d, Some(k), &xy, format!(
                "acceleration {a:.1} m/s^2 is more than any car reaches ({MAX_ACCEL} m/s^2) after smoothing; noisy positions want trajectory.smoothing (e.g. 0.5 s)"
            )));
        }
        if let Some(sp) = cols.speed {
            speed_err += (v - sp[k]).powi(2);
        }
    }
    if cols.speed.is_some() && (speed_err / n as f64).sqrt() > 1.0 {
        return Err(bad(d, None, names[3], format!(
            "disagrees with the positions by {:.2} m/s rms (more than 1 m/s): are they in the same units?",
            (speed_err / n as f64).sqrt()
        )));
    }
    Ok(m)
}

impl Track {
    /// Checks, smooths and splines one trajectory for a car of `vehicle`'s geometry.
    pub fn new(d: &TrackData, smoothing: f64, vehicle: &VehicleParams) -> Result<Self> {
        let n = d.t.len();
        if n < 4 {
            return Err(bad(d, None, "t", format!("has {n} samples; a trajectory needs at least 4")));
        }
        if !d.rows.is_empty() && d.rows.len() != n {
            return Err(bad(d, None, "t", format!("{} row numbers for {n} samples", d.rows.len())));
        }
        check_column(d, "t", &d.t)?;
        for k in 1..n {
            let dt = d.t[k] - d.t[k - 1];
            if dt <= 0.0 {
                return Err(bad(d, Some(k), "t", format!("time {} does not increase (after {})", d.t[k], d.t[k - 1])));
            }
            if dt > MAX_SAMPLE_GAP {
                return Err(bad(d, Some(k), "t", format!("{dt:.3} s since the last sample: the sample rate must be at least 1 Hz")));
            }
        }
        check_column(d, "x", &d.x)?;
        check_column(d, "y", &d.y)?;
        for (name, col) in [("heading", &d.heading), ("speed", &d.speed)] {
            if let Some(c) = col {
                check_column(d, name, c)?;
            }
        }
        if let Some(l) = d.length {
            check("trajectory", "length", l, Interval::closed(1.0, 30.0)).map_err(|_| bad(d, None, "length", format!("{l} m is not a vehicle length (allowed: [1, 30])")))?;
        }
        if let Some(g) = &d.lanes
            && !((1..=16).contains(&g.count) && (2.0..=6.0).contains(&g.width) && g.right_edge.is_finite())
        {
            return Err(bad(d, None, "lanes, lane_width, right_edge", format!("{} lanes of {} m from {}: allowed 1-16 lanes of 2-6 m", g.count, g.width, g.right_edge)));
        }
        let cols = Columns { x: &d.x, y: &d.y, heading: d.heading.as_deref(), speed: d.speed.as_deref() };
        let leader = motion(d, cols, ["x", "y", "heading", "speed"], leader_offset(d.length, vehicle), smoothing)?;
        let follower = match &d.follower {
            None => None,
            Some(f) => {
                check_column(d, "follower_x", &f.x)?;
                check_column(d, "follower_y", &f.y)?;
                for (name, col) in [("follower_heading", &f.heading), ("follower_speed", &f.speed)] {
                    if let Some(c) = col {
                        check_column(d, name, c)?;
                    }
                }
                let names = ["follower_x", "follower_y", "follower_heading", "follower_speed"];
                let cols = Columns { x: &f.x, y: &f.y, heading: f.heading.as_deref(), speed: f.speed.as_deref() };
                Some(motion(d, cols, names, follower_offset(f.length, vehicle), smoothing)?)
            }
        };
        let mut track = Self { file: d.file.clone(), id: d.id.clone(), t: d.t.clone(), s: vec![0.0; n], leader, follower, lanes: d.lanes };
        for k in 1..n {
            track.s[k] = track.s[k - 1] + track.segment_distance(k - 1, d.t[k] - d.t[k - 1]);
        }
        Ok(track)
    }
}

/// The trajectories an env draws its leaders from, shared by every env of a batch.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectorySet {
    tracks: Vec<Arc<Track>>,
    /// The smoothing the set was built with [s].
    pub smoothing: f64,
}

impl TrajectorySet {
    /// Builds every trajectory (an error names the first bad one, its row and column).
    pub fn new(data: &[TrackData], smoothing: f64, vehicle: &VehicleParams) -> Result<Self> {
        if data.is_empty() {
            return Err(Error::Data { file: String::new(), trajectory: String::new(), row: None, column: String::new(), reason: "the set holds no trajectory".into() });
        }
        let tracks = data.iter().map(|d| Track::new(d, smoothing, vehicle).map(Arc::new)).collect::<Result<Vec<_>>>()?;
        Ok(Self { tracks, smoothing })
    }

    /// The trajectories.
    pub fn tracks(&self) -> &[Arc<Track>] {
        &self.tracks
    }

    /// Checks that every trajectory is long enough for `p`'s episodes and was built with its
    /// smoothing.
    pub fn check(&self, p: &TrajectoryParams) -> Result<()> {
        if self.smoothing != p.smoothing {
            return Err(crate::error::inconsistent("trajectory", "smoothing", format!(
                "the trajectories were smoothed with {} s, the configuration asks for {} s", self.smoothing, p.smoothing
            )));
        }
        if let Some(w) = p.window
            && let Some(t) = self.tracks.iter().find(|t| t.duration() < w)
        {
            return Err(Error::Data {
                file: t.file.clone(),
                trajectory: t.id.clone(),
                row: None,
                column: "t".into(),
                reason: format!("lasts {:.2} s, shorter than the episode (trajectory.window = {w} s)", t.duration()),
            });
        }
        Ok(())
    }

    /// The trajectory and the window `(index, start time, duration)` of the episode of `seed`.
    pub fn draw(&self, seed: u64, p: &TrajectoryParams) -> (usize, f64, f64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let i = ((unit(&mut rng) * self.tracks.len() as f64) as usize).min(self.tracks.len() - 1);
        let t = &self.tracks[i];
        let u = unit(&mut rng);
        match p.window {
            Some(w) => (i, t.start() + u * (t.duration() - w).max(0.0), w),
            None => (i, t.start(), t.duration()),
        }
    }
}

/// A leader replaying one trajectory of a set from track time `t0`. Its state in a snapshot is
/// `(index, t0)`: a restore re-attaches the trajectory from the env's own set.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RecordedLeader {
    /// Index of the trajectory in its set.
    pub index: usize,
    /// Track time at the episode's start [s].
    pub t0: f64,
    #[serde(skip)]
    track: Option<Arc<Track>>,
}

impl PartialEq for RecordedLeader {
    fn eq(&self, other: &Self) -> bool {
        self.index == other.index && self.t0 == other.t0
    }
}

/// Where the road is, for a recorded leader.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoadPosition {
    /// The follower's front point across the road, from the right lane's centre, or (without
    /// lanes) from the leader's path [m].
    pub lateral: f64,
    /// The leader across the road (same reference) [m].
    pub lateral_leader: f64,
    /// The road's heading there [rad].
    pub heading: f64,
}

impl RecordedLeader {
    /// Trajectory `index` of `set` from its time `t0`.
    pub fn new(set: &TrajectorySet, index: usize, t0: f64) -> Self {
        Self { index, t0, track: Some(set.tracks[index].clone()) }
    }

    /// Re-attaches the trajectory from `set` (after a restore from a snapshot).
    pub fn attach(&mut self, set: &TrajectorySet) -> Result<()> {
        let track = set.tracks.get(self.index).ok_or_else(|| {
            Error::State(format!("the state's trajectory {} is not in this env's set of {}", self.index, set.tracks.len()))
        })?;
        self.track = Some(track.clone());
        Ok(())
    }

    /// Checks that the trajectory is attached and the start lies within it.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        let Some(t) = &self.track else {
            return Err(Error::State(format!("{prefix}: a recorded leader without its trajectory (restore it into an env made with the same trajectories)")));
        };
        check(prefix, "t0", self.t0, Interval::closed(t.start(), t.end()))
    }

    /// The trajectory.
    pub fn track(&self) -> &Track {
        // Attached at construction and by every restore (`validate` refuses a detached one).
        self.track.as_deref().expect("a validated recorded leader has its trajectory")
    }

    /// The leader `tau` seconds into the episode: its state, heading and speed, and the
    /// trajectory segment found (a hint for the next call).
    #[inline]
    pub fn at(&self, tau: f64, hint: usize) -> (LeaderState, HeadingSample, f64, usize) {
        let track = self.track();
        let (st, i) = track.leader_at(self.t0 + tau, hint);
        let s = track.distance_at(self.t0 + tau) - track.distance_at(self.t0);
        (LeaderState { x: st.x, y: st.y, s, lane_offset: 0.0 }, HeadingSample::of_heading(st.psi), st.v, i)
    }

    /// The leader's motion `tau` seconds into the episode.
    pub fn kinematics(&self, tau: f64) -> LeaderKinematics {
        let (st, _) = self.track().leader_at(self.t0 + tau, 0);
        let (sin_psi, cos_psi) = st.psi.sin_cos();
        let road = if self.track().lanes.is_some() { 0.0 } else { st.psi };
        LeaderKinematics { v: st.v, accel: st.accel, psi: st.psi, sin_psi, cos_psi, yaw_rate: st.r, yaw_accel: st.r_dot, psi_lane: st.psi - road, lateral_speed: 0.0 }
    }

    /// The follower's front point `front` across the road, `tau` seconds into the episode.
    pub fn road(&self, front: (f64, f64), tau: f64) -> RoadPosition {
        let track = self.track();
        let (now, _) = track.leader_at(self.t0 + tau, 0);
        if let Some(lanes) = &track.lanes {
            let c = lanes.lane0_centre();
            return RoadPosition { lateral: front.1 - c, lateral_leader: now.y - c, heading: 0.0 };
        }
        let (_, p) = track.nearest(front, self.t0 + tau);
        let (sin, cos) = p.psi.sin_cos();
        let lateral = -sin * (front.0 - p.x) + cos * (front.1 - p.y);
        RoadPosition { lateral, lateral_leader: 0.0, heading: p.psi }
    }

    /// The road from `behind` metres behind the leader (which has travelled `s` metres this
    /// episode) to `ahead` metres ahead: the file's lanes, or the corridor around the path.
    pub fn road_outline(&self, s: f64, behind: f64, ahead: f64, corridor: f64) -> RoadOutline {
        let track = self.track();
        let s_now = track.distance_at(self.t0) + s;
        let time_at = |d: f64| {
            let k = track.s.partition_point(|&x| x < d).min(track.t.len() - 1);
            track.t[k]
        };
        let (t0, t1) = (time_at(s_now - behind), time_at(s_now + ahead));
        match &track.lanes {
            Some(l) => {
                let (a, b) = (track.leader_at(t0, 0).0.x - behind, track.leader_at(t1, 0).0.x + ahead);
                let c = l.lane0_centre();
                RoadOutline { centre: vec![[a, c, 0.0], [b, c, 0.0]], lines: RoadOutline::lane_lines(l.count, l.width) }
            }
            None => RoadOutline {
                centre: track.path(t0, t1).into_iter().map(|(x, y, h)| [x, y, h]).collect(),
                lines: vec![(-corridor, true), (0.0, false), (corridor, true)],
            },
        }
    }

    /// The road's extent `(right, left)` across it [m].
    pub fn edges(&self, road: &RoadParams, corridor: f64) -> (f64, f64) {
        match &self.track().lanes {
            Some(l) => RoadParams { lanes: l.count, lane_width: l.width, ..*road }.edges(),
            None => (-corridor, corridor),
        }
    }
}

impl Track {
    /// The point of the leader's path up to time `now` nearest to `p`: its time and state
    /// (before the first sample, the path continues straight back).
    pub fn nearest(&self, p: (f64, f64), now: f64) -> (f64, RecordedState) {
        let dist2 = |t: f64| {
            let (st, _) = self.leader_at(t, 0);
            (st.x - p.0).powi(2) + (st.y - p.1).powi(2)
        };
        let (mut k, _) = locate(&self.t, now.clamp(self.start(), self.end()), 0);
        let mut best = dist2(self.t[k]);
        while k > 0 {
            let d = dist2(self.t[k - 1]);
            if d > best {
                break;
            }
            (best, k) = (d, k - 1);
        }
        // Refine on the two segments around the nearest sample (golden-section search).
        let (mut a, mut b) = (self.t[k.saturating_sub(1)], self.t[(k + 1).min(self.t.len() - 1)].min(now.max(self.start())));
        let g = 0.5 * (5f64.sqrt() - 1.0);
        for _ in 0..40 {
            let (c, d) = (b - g * (b - a), a + g * (b - a));
            if dist2(c) < dist2(d) { b = d } else { a = c }
        }
        // (Behind the first sample this is the first sample, and the offset across its heading
        // is the distance from the straight line back.)
        let t = 0.5 * (a + b);
        (t, self.leader_at(t, 0).0)
    }
}

/// The episode of `seed` replaying a trajectory of `set`: the leader from the drawn window, the
/// follower behind it (see [`TrajectoryParams`]).
pub fn scenario(set: &TrajectorySet, seed: u64, cfg: &Config) -> Result<Scenario> {
    let p = &cfg.trajectory;
    let (index, t0, duration) = set.draw(seed, p);
    let leader = RecordedLeader::new(set, index, t0);
    let track = leader.track();
    let (l, _) = track.leader_at(t0, 0);
    let v = &cfg.vehicle;
    let recorded = track.follower_at(t0);
    let e = (l.psi.cos(), l.psi.sin());
    let q = (l.x - v.lr * e.0, l.y - v.lr * e.1);
    let follower_start = match (recorded, p.gap) {
        (Some(f), None) => VehicleState { x: f.x, y: f.y, psi: f.psi, vx: p.speed.unwrap_or(f.v).max(0.0), vy: 0.0, r: f.r },
        (f, gap) => {
            let speed = p.speed.unwrap_or(f.map_or(l.v, |f| f.v)).max(0.0);
            let gap = gap.unwrap_or_else(|| cfg.spacing.desired_gap(speed));
            let back = gap + v.lf;
            VehicleState { x: q.0 - back * e.0, y: q.1 - back * e.1, psi: l.psi, vx: speed, ..Default::default() }
        }
    };
    let edges = leader.edges(&cfg.road, p.corridor);
    Ok(Scenario {
        name: ScenarioName::Trajectory,
        leader_start: LeaderState { x: l.x, y: l.y, ..Default::default() },
        leader: LeaderModel::Recorded(leader),
        leader_lateral: 0.0,
        follower_start,
        duration,
        edges,
    })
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

    fn data(n: usize, dt: f64) -> TrackData {
        let t: Vec<f64> = (0..n).map(|k| k as f64 * dt).collect();
        TrackData { id: "a".into(), rows: (2..2 + n as u64).collect(), x: t.iter().map(|t| 20.0 * t).collect(), y: vec![0.0; n], t, ..Default::default() }
    }

    #[test]
    fn bad_data_names_the_trajectory_the_row_and_the_column() {
        let v = VehicleParams::default();
        let mut d = data(50, 0.1);
        d.t[10] = d.t[9];
        let e = Track::new(&d, 0.0, &v).unwrap_err().to_string();
        assert!(e.contains("trajectory \"a\", row 12, column t") && e.contains("does not increase"), "{e}");
        let mut d = data(50, 0.1);
        d.y[7] = f64::NAN;
        let e = Track::new(&d, 0.0, &v).unwrap_err().to_string();
        assert!(e.contains("row 9, column y") && e.contains("NaN is not a number"), "{e}");
        let mut d = data(50, 0.1);
        for t in d.t[20..].iter_mut() {
            *t += 1.5;
        }
        let e = Track::new(&d, 0.0, &v).unwrap_err().to_string();
        assert!(e.contains("row 22, column t") && e.contains("at least 1 Hz"), "{e}");
        let mut d = data(50, 0.1);
        d.x = d.x.iter().map(|x| x * 3.281 * 2.0).collect(); // 131 m/s: feet taken twice
        let e = Track::new(&d, 0.0, &v).unwrap_err().to_string();
        assert!(e.contains("column x, y") && e.contains("more than any car drives"), "{e}");
        let mut d = data(50, 0.1);
        d.speed = Some(vec![20.0 * 3.281; 50]);
        let e = Track::new(&d, 0.0, &v).unwrap_err().to_string();
        assert!(e.contains("column speed") && e.contains("disagrees with the positions"), "{e}");
        let mut d = data(50, 0.1);
        d.y[25] = 0.5; // a 0.5 m jump in one sample: 50 m/s^2 sideways
        let e = Track::new(&d, 0.0, &v).unwrap_err().to_string();
        assert!(e.contains("acceleration") && e.contains("trajectory.smoothing"), "{e}");
        assert!(Track::new(&d, 0.5, &v).is_ok(), "smoothing makes it a plausible car");
        let e = Track::new(&data(3, 0.1), 0.0, &v).unwrap_err().to_string();
        assert!(e.contains("at least 4"), "{e}");
        let e = TrajectorySet::new(&[], 0.0, &v).unwrap_err().to_string();
        assert!(e.contains("no trajectory"), "{e}");
        let set = TrajectorySet::new(&[data(50, 0.1)], 0.0, &v).unwrap();
        let e = set.check(&TrajectoryParams { window: Some(10.0), ..Default::default() }).unwrap_err().to_string();
        assert!(e.contains("trajectory \"a\"") && e.contains("shorter than the episode"), "{e}");
    }

    #[test]
    fn a_standing_car_keeps_its_heading() {
        // Drives north-east, stops for 3 s, drives on.
        let mut t = Vec::new();
        let (mut x, mut y) = (Vec::new(), Vec::new());
        let mut p = 0.0;
        for k in 0..120 {
            let tk = 0.1 * k as f64;
            // 10 m/s, braking at 2.5 m/s^2 to a stop from 2 s to 6 s, pulling away after 8 s.
            let v = (10.0 - 2.5 * (tk - 2.0).clamp(0.0, 4.0) + 2.5 * (tk - 8.0).max(0.0)).min(10.0);
            t.push(tk);
            x.push(p * 0.6);
            y.push(p * 0.8);
            p += v * 0.1;
        }
        let d = TrackData { id: "stop".into(), t, x, y, ..Default::default() };
        let track = Track::new(&d, 0.0, &VehicleParams::default()).unwrap();
        for k in 0..1200 {
            let (st, _) = track.leader_at(0.01 * k as f64, 0);
            assert!((st.psi - 0.8f64.atan2(0.6)).abs() < 0.02, "t = {}: heading {}", 0.01 * k as f64, st.psi);
        }
    }
}
