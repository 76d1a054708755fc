//! A scripted leader: a kinematic car on a scripted path (MODEL.md "Leader").
//!
//! Speed is a piecewise-linear profile in time, heading a profile over travelled distance
//! `s` built from smooth (cycloidal) steps, so curvature is continuous. `vyl = 0` and
//! `rl = v dpsi/ds`; the true derivatives `vxl'` and `rl'` come from the profiles.

use std::f64::consts::TAU;

use serde::{Deserialize, Serialize};

use crate::error::{Interval, Result, check, inconsistent};
use crate::leader::{LeaderKinematics, LeaderState};
use crate::model::pose::sin_cos_near;

/// Speed over time: linear between knots `(t [s], v [m/s])`, constant before the first and
/// after the last.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "SpeedKnots", into = "SpeedKnots")]
pub struct SpeedProfile {
    /// Knots `(time [s], speed [m/s])`, times strictly increasing.
    knots: Vec<(f64, f64)>,
    /// Acceleration on each segment between knots.
    slopes: Vec<f64>,
}

/// Serialized form of [`SpeedProfile`] (the slopes are derived).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct SpeedKnots {
    knots: Vec<(f64, f64)>,
}

impl From<SpeedKnots> for SpeedProfile {
    fn from(k: SpeedKnots) -> Self {
        Self::from_knots_unchecked(k.knots)
    }
}
impl From<SpeedProfile> for SpeedKnots {
    fn from(p: SpeedProfile) -> Self {
        Self { knots: p.knots }
    }
}

impl SpeedProfile {
    /// A profile through `knots`, checked.
    pub fn new(knots: Vec<(f64, f64)>) -> Result<Self> {
        let p = Self::from_knots_unchecked(knots);
        p.validate("leader.speed")?;
        Ok(p)
    }

    fn from_knots_unchecked(knots: Vec<(f64, f64)>) -> Self {
        let slopes = knots.windows(2).map(|w| (w[1].1 - w[0].1) / (w[1].0 - w[0].0)).collect();
        Self { knots, slopes }
    }

    /// The knots `(time [s], speed [m/s])`.
    pub fn knots(&self) -> &[(f64, f64)] {
        &self.knots
    }

    /// Checks knot times and speeds.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        if self.knots.is_empty() {
            return Err(inconsistent(prefix, "knots", "needs at least one knot"));
        }
        for (i, &(t, v)) in self.knots.iter().enumerate() {
            check(prefix, format_args!("knots[{i}].time"), t, Interval::closed(0.0, 1e6))?;
            check(prefix, format_args!("knots[{i}].speed"), v, Interval::closed(0.0, 100.0))?;
            if i > 0 && t <= self.knots[i - 1].0 {
                return Err(inconsistent(prefix, &format!("knots[{i}].time"), "knot times must increase strictly"));
            }
        }
        Ok(())
    }

    /// Speed [m/s] and acceleration [m/s^2] at time `t` (right-continuous acceleration).
    #[inline]
    pub fn at(&self, t: f64) -> (f64, f64) {
        let k = &self.knots;
        let i = k.partition_point(|&(ti, _)| ti <= t);
        if i == 0 {
            return (k[0].1, 0.0);
        }
        if i == k.len() {
            return (k[i - 1].1, 0.0);
        }
        let (t0, v0) = k[i - 1];
        let a = self.slopes[i - 1];
        (v0 + a * (t - t0), a)
    }

    /// The linear piece in force at time `t`: `(lo, hi, ta, va, a)`, the speed being
    /// `va + a (t - ta)` for `lo <= t < hi` (`a = 0` before the first knot and after the last,
    /// whose bounds are infinite), as [`SpeedProfile::distance_and_speed`] evaluates it.
    pub(crate) fn piece(&self, t: f64) -> (f64, f64, f64, f64, f64) {
        let k = &self.knots;
        let i = k.partition_point(|&(ti, _)| ti <= t);
        if i == 0 {
            (f64::NEG_INFINITY, k[0].0, 0.0, k[0].1, 0.0)
        } else if i == k.len() {
            (k[i - 1].0, f64::INFINITY, k[i - 1].0, k[i - 1].1, 0.0)
        } else {
            (k[i - 1].0, k[i].0, k[i - 1].0, k[i - 1].1, self.slopes[i - 1])
        }
    }

    /// Distance travelled from `t0` to `t1 >= t0` [m]: the exact integral of the profile.
    pub fn distance(&self, t0: f64, t1: f64) -> f64 {
        self.distance_and_speed(t0, t1).0
    }

    /// [`SpeedProfile::distance`] and the speed at `t1`.
    #[inline]
    pub fn distance_and_speed(&self, t0: f64, t1: f64) -> (f64, f64) {
        let k = &self.knots;
        let i = k.partition_point(|&(ti, _)| ti <= t0);
        if i == k.len() || t1 <= k[i].0 {
            // No knot inside (t0, t1]: one linear piece (or a constant end).
            let (v0, v1) = if i == 0 {
                (k[0].1, k[0].1)
            } else if i == k.len() {
                (k[i - 1].1, k[i - 1].1)
            } else {
                let ((ta, va), a) = (k[i - 1], self.slopes[i - 1]);
                (va + a * (t0 - ta), va + a * (t1 - ta))
            };
            return (0.5 * (v0 + v1) * (t1 - t0), v1);
        }
        let (mut ta, mut va) = (t0, self.at(t0).0);
        let mut d = 0.0;
        let mut j = i;
        while j < k.len() && k[j].0 < t1 {
            let (tk, vk) = k[j];
            d += 0.5 * (va + vk) * (tk - ta);
            (ta, va) = (tk, vk);
            j += 1;
        }
        let v1 = self.at(t1).0;
        (d + 0.5 * (va + v1) * (t1 - ta), v1)
    }
}

/// Whether a heading step is a turn of the road or a lane change (half of one).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StepKind {
    /// The road turns: the lanes turn with it.
    Curve,
    /// Half of a lane change: the leader turns relative to the road.
    LaneChange,
}

/// A smooth heading change of `delta` [rad] over `length` [m] of travel from `start` [m]:
/// `psi = delta * (u - sin(2 pi u) / (2 pi))`, `u = (s - start)/length`, whose curvature
/// `delta/length * (1 - cos 2 pi u)` starts and ends at zero.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HeadingStep {
    /// Travelled distance where the step begins [m].
    pub start: f64,
    /// Distance over which it completes [m].
    pub length: f64,
    /// Heading change [rad], positive to the left.
    pub delta: f64,
    /// Road curve or lane change.
    pub kind: StepKind,
}

/// Heading over travelled distance: `psi0` plus a sequence of non-overlapping steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "HeadingSteps", into = "HeadingSteps")]
pub struct HeadingProfile {
    steps: Vec<HeadingStep>,
    /// Heading (total, lane-change part) before step `i`.
    before: Vec<(f64, f64)>,
    /// `(sin, cos)` of the total heading after step `i`: the heading is constant between
    /// steps, so most evaluations need no trigonometry.
    after_trig: Vec<(f64, f64)>,
    /// `1 / length` of step `i`.
    inv_length: Vec<f64>,
}

/// Serialized form of [`HeadingProfile`] (the cumulative table is derived).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct HeadingSteps {
    steps: Vec<HeadingStep>,
}

impl From<HeadingSteps> for HeadingProfile {
    fn from(h: HeadingSteps) -> Self {
        Self::from_steps_unchecked(h.steps)
    }
}
impl From<HeadingProfile> for HeadingSteps {
    fn from(h: HeadingProfile) -> Self {
        Self { steps: h.steps }
    }
}

/// Heading and its derivatives at one travelled distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadingSample {
    /// Heading `psi` [rad].
    pub psi: f64,
    /// Curvature `dpsi/ds` [1/m].
    pub dpsi: f64,
    /// `d^2 psi / ds^2` [1/m^2].
    pub d2psi: f64,
    /// The part of `psi` due to lane changes (heading relative to the road) [rad].
    pub psi_lane: f64,
    /// `sin(psi)`.
    pub sin: f64,
    /// `cos(psi)`.
    pub cos: f64,
    /// `sin(psi_lane)`.
    pub sin_lane: f64,
    /// `cos(psi_lane)`.
    pub cos_lane: f64,
    /// Number of steps begun at this distance.
    pub(crate) index: usize,
    /// Progress `u` through the current step, and `sin, cos` of `2 pi u` (inside a step).
    pub(crate) u: f64,
    pub(crate) su: f64,
    pub(crate) cu: f64,
}

impl Default for HeadingSample {
    fn default() -> Self {
        Self { psi: 0.0, dpsi: 0.0, d2psi: 0.0, psi_lane: 0.0, sin: 0.0, cos: 1.0, sin_lane: 0.0, cos_lane: 1.0, index: 0, u: 1.0, su: 0.0, cu: 1.0 }
    }
}

impl HeadingSample {
    /// A heading with its trigonometry and nothing else (for leaders without a heading profile).
    pub fn of_heading(psi: f64) -> Self {
        let (sin, cos) = psi.sin_cos();
        Self { psi, sin, cos, ..Default::default() }
    }
}

/// A heading step as [`HeadingProfile::step_of`] reads it: `(start, 1 / length, delta, heading
/// before, lane-change heading before, whether a lane change)`.
pub(crate) type StepRead = (f64, f64, f64, f64, f64, bool);

impl HeadingProfile {
    /// A straight path.
    pub fn straight() -> Self {
        Self::from_steps_unchecked(Vec::new())
    }

    /// A profile from steps, checked (finite, positive lengths, sorted, non-overlapping).
    pub fn new(steps: Vec<HeadingStep>) -> Result<Self> {
        let p = Self::from_steps_unchecked(steps);
        p.validate("leader.heading")?;
        Ok(p)
    }

    fn from_steps_unchecked(steps: Vec<HeadingStep>) -> Self {
        let mut before = Vec::with_capacity(steps.len());
        let mut after_trig = Vec::with_capacity(steps.len());
        let (mut psi, mut lane) = (0.0, 0.0);
        for st in &steps {
            before.push((psi, lane));
            psi += st.delta;
            after_trig.push(psi.sin_cos());
            if st.kind == StepKind::LaneChange {
                lane += st.delta;
            }
        }
        let inv_length = steps.iter().map(|st| 1.0 / st.length).collect();
        Self { steps, before, after_trig, inv_length }
    }

    /// The steps.
    pub fn steps(&self) -> &[HeadingStep] {
        &self.steps
    }

    /// Checks the steps.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        let mut end = f64::NEG_INFINITY;
        for (i, st) in self.steps.iter().enumerate() {
            check(prefix, format_args!("steps[{i}].start"), st.start, Interval::closed(0.0, 1e7))?;
            check(prefix, format_args!("steps[{i}].length"), st.length, Interval::closed(1.0, 1e5))?;
            check(prefix, format_args!("steps[{i}].delta"), st.delta, Interval::closed(-TAU, TAU))?;
            if st.start < end {
                return Err(inconsistent(prefix, &format!("steps[{i}].start"), "steps must be sorted and must not overlap"));
            }
            end = st.start + st.length;
        }
        Ok(())
    }

    /// What [`HeadingProfile::at_near`] reads of the step a sample of `index` steps begun lies
    /// in: step `index - 1` (`None` before the first), and where the next begins (infinite after
    /// the last).
    pub(crate) fn step_of(&self, index: usize) -> (Option<StepRead>, f64) {
        let next = self.steps.get(index).map_or(f64::INFINITY, |n| n.start);
        let current = index.checked_sub(1).map(|i| {
            let (st, (psi0, lane0)) = (&self.steps[i], self.before[i]);
            (st.start, self.inv_length[i], st.delta, psi0, lane0, st.kind == StepKind::LaneChange)
        });
        (current, next)
    }

    /// Heading and derivatives at travelled distance `s`.
    #[inline]
    pub fn at(&self, s: f64) -> HeadingSample {
        self.sample(s, None, None)
    }

    /// [`HeadingProfile::at`] (exactly the same), finding the step from `hint`, the step index
    /// of a sample near `s`, where it still holds.
    #[inline]
    pub fn at_from(&self, s: f64, hint: usize) -> HeadingSample {
        self.sample(s, Some(hint), None)
    }

    /// [`HeadingProfile::at`], taking the trigonometry inside a step from a nearby sample
    /// of the same step by [`sin_cos_near`] (to rounding); exact evaluation otherwise.
    #[inline]
    pub fn at_near(&self, s: f64, base: &HeadingSample) -> HeadingSample {
        self.sample(s, Some(base.index), Some(base))
    }

    /// The sample at `s`: the step found from `hint` where it holds, the trigonometry from
    /// `base` where given.
    fn sample(&self, s: f64, hint: Option<usize>, base: Option<&HeadingSample>) -> HeadingSample {
        let steps = &self.steps;
        // The number of steps begun at s; a nearby sample usually knows it already.
        let i = match hint {
            Some(h) if h <= steps.len() && (h == 0 || steps[h - 1].start <= s) && steps.get(h).is_none_or(|n| s < n.start) => h,
            _ => steps.partition_point(|st| st.start <= s),
        };
        if i == 0 {
            return HeadingSample::default();
        }
        let st = &self.steps[i - 1];
        let (psi0, lane0) = self.before[i - 1];
        let lane = st.kind == StepKind::LaneChange;
        let inv_len = self.inv_length[i - 1];
        let u = (s - st.start) * inv_len;
        if u >= 1.0 {
            // Between steps the heading is constant. Lane changes return exactly to the road's
            // heading (a + (-a) == 0), so off them psi_lane is exactly 0.
            let psi_lane = if lane { lane0 + st.delta } else { lane0 };
            let (sin, cos) = self.after_trig[i - 1];
            let (sin_lane, cos_lane) = if psi_lane == 0.0 { (0.0, 1.0) } else { psi_lane.sin_cos() };
            return HeadingSample { psi: psi0 + st.delta, dpsi: 0.0, d2psi: 0.0, psi_lane, sin, cos, sin_lane, cos_lane, index: i, u: 1.0, su: 0.0, cu: 1.0 };
        }
        let near = base.filter(|b| b.index == i && b.u < 1.0);
        let trig = |x: f64, pick: fn(&HeadingSample) -> (f64, f64, f64)| match near {
            Some(b) => {
                let (x0, s0, c0) = pick(b);
                sin_cos_near(x, x0, (s0, c0))
            }
            None => x.sin_cos(),
        };
        let (su, cu) = trig(TAU * u, |b| (TAU * b.u, b.su, b.cu));
        let dpsi_step = st.delta * (u - su * (1.0 / TAU));
        let psi = psi0 + dpsi_step;
        let psi_lane = if lane { lane0 + dpsi_step } else { lane0 };
        let (sin, cos) = trig(psi, |b| (b.psi, b.sin, b.cos));
        let (sin_lane, cos_lane) = if psi_lane == 0.0 { (0.0, 1.0) } else { trig(psi_lane, |b| (b.psi_lane, b.sin_lane, b.cos_lane)) };
        HeadingSample {
            psi,
            dpsi: st.delta * inv_len * (1.0 - cu),
            d2psi: st.delta * inv_len * inv_len * TAU * su,
            psi_lane,
            sin,
            cos,
            sin_lane,
            cos_lane,
            index: i,
            u,
            su,
            cu,
        }
    }

    /// How far along the initial heading (X) the path gets over its first `s` metres: the
    /// integral of `cos psi` (Simpson's rule on 1 m panels, or finer: exact to rounding for the
    /// smooth steps over metres).
    pub fn advance_along(&self, s: f64) -> f64 {
        let n = (2.0 * (s.abs() / 2.0).ceil()).max(2.0) as usize * 4;
        let h = s / n as f64;
        let f = |k: usize| self.at(k as f64 * h).cos;
        let inner: f64 = (1..n).map(|k| if k % 2 == 1 { 4.0 * f(k) } else { 2.0 * f(k) }).sum();
        h / 3.0 * (f(0) + inner + f(n))
    }

    /// The two steps of a lane change that moves the path sideways by exactly `offset` [m]
    /// (positive to the left) over `length` [m] of travel from `start`: heading goes up and
    /// back down by the amplitude solved below, so the path ends parallel to where it began.
    pub fn lane_change(start: f64, length: f64, offset: f64) -> Result<[HeadingStep; 2]> {
        check("lane_change", "length", length, Interval::closed(2.0, 1e5))?;
        check("lane_change", "offset", offset, Interval::closed(-0.5 * length, 0.5 * length))?;
        let a = lane_change_amplitude(offset.abs() / length).copysign(offset);
        let half = 0.5 * length;
        Ok([
            HeadingStep { start, length: half, delta: a, kind: StepKind::LaneChange },
            HeadingStep { start: start + half, length: half, delta: -a, kind: StepKind::LaneChange },
        ])
    }
}

/// Peak heading `A` of a lane change whose sideways offset per unit length is `ratio`:
/// solves `integral_0^1 sin(A C(x)) dx = ratio` (C the cycloidal step) by Newton's method.
/// The integrand is analytic, so 20-point Gauss-Legendre is exact to rounding.
fn lane_change_amplitude(ratio: f64) -> f64 {
    let (_, weights, cyc) = gauss_legendre_20();
    let integral = |f: &dyn Fn(f64) -> f64| -> f64 { weights.iter().zip(cyc).map(|(w, &c)| w * f(c)).sum() };
    let mut a = 2.0 * ratio; // small-angle guess: integral of C over [0, 1] is 1/2
    // Quadratic convergence from that guess: a handful of iterations reach rounding level.
    for _ in 0..20 {
        let g = integral(&|c| (a * c).sin()) - ratio;
        let dg = integral(&|c| c * (a * c).cos());
        let step = g / dg;
        a -= step;
        if step.abs() <= 1e-14 * a.abs() {
            break;
        }
    }
    a
}

/// Nodes and weights of 20-point Gauss-Legendre on [0, 1], and the cycloidal step at the
/// nodes; computed once (Newton on the Legendre polynomial).
fn gauss_legendre_20() -> &'static ([f64; 20], [f64; 20], [f64; 20]) {
    static TABLE: std::sync::OnceLock<([f64; 20], [f64; 20], [f64; 20])> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        const N: usize = 20;
        let (mut x, mut w, mut c) = ([0.0; N], [0.0; N], [0.0; N]);
        for i in 0..N {
            // Initial guess of the i-th root of P_N on [-1, 1], then Newton.
            let mut z = (std::f64::consts::PI * (i as f64 + 0.75) / (N as f64 + 0.5)).cos();
            let mut dp = 0.0;
            for _ in 0..100 {
                let (mut p0, mut p1) = (1.0, z);
                for k in 2..=N {
                    let kf = k as f64;
                    (p0, p1) = (p1, ((2.0 * kf - 1.0) * z * p1 - (kf - 1.0) * p0) / kf);
                }
                dp = N as f64 * (z * p1 - p0) / (z * z - 1.0);
                let dz = p1 / dp;
                z -= dz;
                if dz.abs() < 1e-16 {
                    break;
                }
            }
            x[i] = 0.5 * (1.0 - z);
            w[i] = 1.0 / ((1.0 - z * z) * dp * dp);
            c[i] = x[i] - (TAU * x[i]).sin() / TAU;
        }
        (x, w, c)
    })
}

/// A scripted leader: speed over time and heading over distance, from an initial pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LeaderPath {
    /// Speed profile.
    pub speed: SpeedProfile,
    /// Heading profile (relative to the initial heading, which is 0: along X).
    pub heading: HeadingProfile,
}

impl LeaderPath {
    /// Checks both profiles.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        self.speed.validate(&format!("{prefix}.speed"))?;
        self.heading.validate(&format!("{prefix}.heading"))
    }

    /// Everything the plant knows about the leader at time `t` in state `st`.
    #[inline]
    pub fn kinematics(&self, t: f64, st: &LeaderState) -> LeaderKinematics {
        self.kinematics_at(t, &self.heading.at(st.s))
    }

    /// [`LeaderPath::kinematics`] at time `t` and the heading `h` of its distance then.
    #[inline]
    pub fn kinematics_at(&self, t: f64, h: &HeadingSample) -> LeaderKinematics {
        let (v, a) = self.speed.at(t);
        self.kinematics_of(v, a, h)
    }

    /// The leader's motion at speed `v`, acceleration `a` and heading `h`.
    #[inline]
    pub fn kinematics_of(&self, v: f64, a: f64, h: &HeadingSample) -> LeaderKinematics {
        LeaderKinematics {
            v,
            accel: a,
            psi: h.psi,
            sin_psi: h.sin,
            cos_psi: h.cos,
            yaw_rate: v * h.dpsi,
            yaw_accel: a * h.dpsi + v * v * h.d2psi,
            psi_lane: h.psi_lane,
            lateral_speed: 0.0,
        }
    }

    /// Advances the leader from `t` to `t + dt`, given the heading sample `h0` at its current
    /// distance; returns the new state, the heading sample there and the speed at `t + dt`.
    /// The distance is exact (the speed profile integrates in closed form); position and lane
    /// offset integrate `dX/ds = cos psi(s)`, `dY/ds = sin psi(s)`,
    /// `d(lane)/ds = sin psi_lane(s)` over the distance covered by Simpson's rule (fourth
    /// order, like RK4), with two heading evaluations per step, near `h0`.
    #[inline]
    pub fn advance(&self, t: f64, dt: f64, st: &LeaderState, h0: &HeadingSample) -> (LeaderState, HeadingSample, f64) {
        let (ds, v1) = self.speed.distance_and_speed(t, t + dt);
        if ds == 0.0 {
            return (*st, *h0, v1);
        }
        if h0.u >= 1.0 && self.heading.steps.get(h0.index).is_none_or(|next| st.s + ds < next.start) {
            // On a straight stretch: the heading is constant over the whole step.
            let next = LeaderState { x: st.x + ds * h0.cos, y: st.y + ds * h0.sin, s: st.s + ds, lane_offset: st.lane_offset + ds * h0.sin_lane };
            return (next, *h0, v1);
        }
        let hm = self.heading.at_near(st.s + 0.5 * ds, h0);
        let h1 = self.heading.at_near(st.s + ds, &hm);
        let w = ds / 6.0;
        let next = LeaderState {
            x: st.x + w * (h0.cos + 4.0 * hm.cos + h1.cos),
            y: st.y + w * (h0.sin + 4.0 * hm.sin + h1.sin),
            s: st.s + ds,
            lane_offset: st.lane_offset + w * (h0.sin_lane + 4.0 * hm.sin_lane + h1.sin_lane),
        };
        (next, h1, v1)
    }
}

impl LeaderPath {
    /// Points `[x, y, heading]` of the right lane's centre every `step` metres of the leader's
    /// travel from `s0` to `s1` (negative: before the start, where the road runs straight), for a
    /// leader that started at `start`, `lateral` metres across the road. The path and the
    /// leader's offset from its lane integrate by Simpson's rule in distance.
    pub fn road_centre(&self, start: &LeaderState, lateral: f64, s0: f64, s1: f64, step: f64) -> Vec<[f64; 3]> {
        let mut out = Vec::new();
        let n_back = ((-s0).max(0.0) / step).ceil() as usize;
        for k in (1..=n_back).rev() {
            // Before the start the road runs along X at heading 0.
            let d = k as f64 * step;
            out.push([start.x - d, start.y - lateral, 0.0]);
        }
        let (mut x, mut y, mut lane) = (start.x, start.y, 0.0);
        let mut s = 0.0;
        let mut h = self.heading.at(0.0);
        let end = s1.max(0.0);
        loop {
            if s >= s0 {
                let road = h.psi - h.psi_lane;
                let off = lateral + lane;
                out.push([x + off * road.sin(), y - off * road.cos(), road]);
            }
            if s >= end {
                break;
            }
            let ds = step.min(end - s);
            let hm = self.heading.at(s + 0.5 * ds);
            let h1 = self.heading.at(s + ds);
            x += ds / 6.0 * (h.cos + 4.0 * hm.cos + h1.cos);
            y += ds / 6.0 * (h.sin + 4.0 * hm.sin + h1.sin);
            lane += ds / 6.0 * (h.sin_lane + 4.0 * hm.sin_lane + h1.sin_lane);
            (s, h) = (s + ds, h1);
        }
        out
    }

    /// The road's heading at station `s` (the path's less its lane changes'; straight along X
    /// before the start) [rad].
    pub fn road_heading(&self, s: f64) -> f64 {
        if s <= 0.0 { 0.0 } else { let h = self.heading.at(s); h.psi - h.psi_lane }
    }

    /// Where `point` is on the road of a leader now at `leader`, which started `lateral` metres
    /// across the road: its offset across the road from the right lane's centre, the station of
    /// its foot on that centre line and the road's heading there, `(offset, station, heading)`.
    /// The centre line is integrated back from the leader by Simpson's rule in distance (as
    /// [`LeaderPath::road_centre`] integrates it forward), from `guess`, and the station moved
    /// along it until `point` lies on the road's normal there. Exact to the integration's
    /// accuracy (below a millimetre) whatever the curves between them.
    pub fn locate(&self, leader: &LeaderState, lateral: f64, point: (f64, f64), guess: f64) -> (f64, f64, f64) {
        // The leader's heading, its lane part's sine and the road's heading at `s` (straight
        // along X before the start).
        let at = |s: f64| if s <= 0.0 { (1.0, 0.0, 0.0, 0.0) } else { let h = self.heading.at(s); (h.cos, h.sin, h.sin_lane, h.psi - h.psi_lane) };
        // The leader's path point and lane offset at `s1` from those at `s0` (intervals of at
        // most 8 m: the profiles' steps and knots are tens of metres long).
        let walk = |(x, y, lane): (f64, f64, f64), s0: f64, s1: f64| {
            let n = ((s1 - s0).abs() / 8.0).ceil().max(1.0);
            let ds = (s1 - s0) / n;
            let (mut x, mut y, mut lane, mut h0) = (x, y, lane, at(s0));
            for k in 0..n as usize {
                let a = s0 + k as f64 * ds;
                let (hm, h1) = (at(a + 0.5 * ds), at(a + ds));
                x += ds / 6.0 * (h0.0 + 4.0 * hm.0 + h1.0);
                y += ds / 6.0 * (h0.1 + 4.0 * hm.1 + h1.1);
                lane += ds / 6.0 * (h0.2 + 4.0 * hm.2 + h1.2);
                h0 = h1;
            }
            (x, y, lane)
        };
        let (mut s, mut path) = (guess, walk((leader.x, leader.y, leader.lane_offset), leader.s, guess));
        let mut k = 0;
        loop {
            let road = at(s).3;
            let (sin, cos) = road.sin_cos();
            let off = lateral + path.2;
            let (dx, dy) = (point.0 - path.0 - off * sin, point.1 - path.1 + off * cos);
            let along = dx * cos + dy * sin;
            if along.abs() < 1e-9 || k == 4 {
                return (-dx * sin + dy * cos, s, road);
            }
            (path, s, k) = (walk(path, s, s + along), s + along, k + 1);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_is_the_exact_integral_across_knots() {
        let p = SpeedProfile::new(vec![(1.0, 10.0), (3.0, 20.0), (4.0, 0.0)]).unwrap();
        assert_eq!(p.distance(0.0, 1.0), 10.0);
        assert!((p.distance(0.0, 3.0) - (10.0 + 30.0)).abs() < 1e-12);
        assert!((p.distance(2.5, 3.5) - (0.5 * (17.5 + 20.0) * 0.5 + 0.5 * (20.0 + 10.0) * 0.5)).abs() < 1e-12);
        assert!((p.distance(0.0, 10.0) - (10.0 + 30.0 + 10.0)).abs() < 1e-12);
        let sum: f64 = (0..1000).map(|k| p.distance(k as f64 * 0.01, (k + 1) as f64 * 0.01)).sum();
        assert!((sum - 50.0).abs() < 1e-10);
    }

    #[test]
    fn speed_profile_interpolates_and_holds() {
        let p = SpeedProfile::new(vec![(0.0, 10.0), (10.0, 20.0), (14.0, 20.0)]).unwrap();
        assert_eq!(p.at(-1.0), (10.0, 0.0));
        assert_eq!(p.at(5.0), (15.0, 1.0));
        assert_eq!(p.at(12.0), (20.0, 0.0));
        assert_eq!(p.at(100.0), (20.0, 0.0));
        assert!(SpeedProfile::new(vec![(0.0, 1.0), (0.0, 2.0)]).is_err());
        assert!(SpeedProfile::new(vec![(0.0, -1.0)]).unwrap_err().to_string().contains("knots[0].speed"));
    }

    #[test]
    fn heading_step_is_smooth_and_complete() {
        let h = HeadingProfile::new(vec![HeadingStep { start: 60.0, length: 30.0, delta: 0.1, kind: StepKind::Curve }]).unwrap();
        assert_eq!(h.at(0.0).psi, 0.0);
        assert!((h.at(75.0).psi - 0.05).abs() < 1e-15);
        assert!((h.at(90.0).psi - 0.1).abs() < 1e-15 && h.at(200.0).dpsi == 0.0);
        // Curvature continuous at both ends and the derivatives consistent by differences.
        assert!(h.at(60.0).dpsi.abs() < 1e-15 && h.at(89.999_999).dpsi.abs() < 1e-9);
        for s in [61.0, 70.0, 80.3, 88.0] {
            let e = 1e-5;
            let fd = (h.at(s + e).psi - h.at(s - e).psi) / (2.0 * e);
            let fd2 = (h.at(s + e).dpsi - h.at(s - e).dpsi) / (2.0 * e);
            assert!((fd - h.at(s).dpsi).abs() < 1e-9 && (fd2 - h.at(s).d2psi).abs() < 1e-7);
        }
        assert_eq!(h.at(75.0).psi_lane, 0.0, "a curve is not a lane change");
        for s in [0.0, 61.0, 75.0, 90.0, 200.0] {
            let x = h.at(s);
            assert!((x.sin - x.psi.sin()).abs() < 1e-16 && (x.cos - x.psi.cos()).abs() < 1e-16);
        }
    }

    #[test]
    fn a_hinted_sample_is_the_exact_one_whatever_the_hint() {
        let mut steps = HeadingProfile::lane_change(10.0, 100.0, -3.5).unwrap().to_vec();
        steps.push(HeadingStep { start: 120.0, length: 40.0, delta: 0.4, kind: StepKind::Curve });
        let h = HeadingProfile::new(steps).unwrap();
        let n = h.steps.len();
        for s in [0.0, 10.0, 55.5, 100.0, 110.0, 119.999, 120.0, 140.0, 160.0, 500.0] {
            let exact = h.at(s);
            // Right, stale, out-of-range hints alike give the exact sample, bit for bit.
            for hint in 0..n + 3 {
                assert_eq!(h.at_from(s, hint), exact, "s = {s}, hint = {hint}");
            }
        }
    }

    #[test]
    fn near_evaluation_matches_exact_to_rounding() {
        let mut steps = HeadingProfile::lane_change(10.0, 100.0, -3.5).unwrap().to_vec();
        steps.push(HeadingStep { start: 120.0, length: 40.0, delta: 0.4, kind: StepKind::Curve });
        let h = HeadingProfile::new(steps).unwrap();
        // Chained as the simulation chains them within one control step (20 evaluations),
        // then restarted from an exact evaluation.
        let mut base = h.at(0.0);
        let mut s = 0.0;
        for k in 1..15_000 {
            s += 0.013;
            let (near, exact) = (h.at_near(s, &base), h.at(s));
            for (a, b) in [(near.sin, exact.sin), (near.cos, exact.cos), (near.sin_lane, exact.sin_lane), (near.dpsi, exact.dpsi), (near.psi, exact.psi)] {
                assert!((a - b).abs() < 4e-15, "at {s}: {a} vs {b}"); // a few ulp after 20 links
            }
            base = if k % 20 == 0 { exact } else { near };
        }
    }

    #[test]
    fn overlapping_steps_are_rejected() {
        let a = HeadingStep { start: 0.0, length: 50.0, delta: 0.1, kind: StepKind::Curve };
        let b = HeadingStep { start: 40.0, ..a };
        let msg = HeadingProfile::new(vec![a, b]).unwrap_err().to_string();
        assert!(msg.contains("steps[1].start") && msg.contains("overlap"), "{msg}");
    }

    #[test]
    fn gauss_legendre_integrates_polynomials_exactly() {
        let (x, w, _) = gauss_legendre_20();
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-14);
        for p in [1, 5, 17, 39] {
            let integral: f64 = x.iter().zip(w).map(|(x, w)| w * x.powi(p)).sum();
            assert!((integral - 1.0 / (p as f64 + 1.0)).abs() < 1e-14, "x^{p}");
        }
    }

    #[test]
    fn lane_change_moves_exactly_one_lane() {
        let steps = HeadingProfile::lane_change(0.0, 120.0, 3.5).unwrap();
        let path = LeaderPath { speed: SpeedProfile::new(vec![(0.0, 16.66)]).unwrap(), heading: HeadingProfile::new(steps.to_vec()).unwrap() };
        let (mut st, mut h) = (LeaderState::default(), path.heading.at(0.0));
        let dt = 1e-3;
        for k in 0..10_000 {
            (st, h, _) = path.advance(k as f64 * dt, dt, &st, &h);
        }
        assert!((st.y - 3.5).abs() < 1e-6, "lateral offset {}", st.y);
        assert!((st.lane_offset - 3.5).abs() < 1e-6);
        assert!(path.heading.at(st.s).psi.abs() < 1e-15, "ends parallel");
        assert!((st.s - 166.6).abs() < 1e-9);
    }
}
