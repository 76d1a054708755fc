//! A recorded trajectory ready to drive: the leader's (and a recorded follower's) splines from
//! the checked, smoothed samples ([`Track`]), and the sets of them an env draws its episodes from
//! ([`TrajectorySet`]).

use std::sync::Arc;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::error::{Error, Result};
use crate::leader::recorded::checks::{HOLD_SPEED, check_motion, check_samples};
use crate::leader::recorded::data::{LaneGeometry, TrackData};
use crate::leader::recorded::smooth::{smooth, unwrap};
use crate::leader::recorded::spline::Spline;
use crate::leader::recorded::TrajectoryParams;
use crate::model::vehicle::{FRONT_OVERHANG, REAR_OVERHANG, VehicleParams};
use crate::rng::unit;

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
pub(crate) fn locate(ts: &[f64], t: f64, hint: usize) -> (usize, f64) {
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
    let (mut v, mut a) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for k in 0..n {
        let (i, u) = if k + 1 < n { (k, 0.0) } else { (k - 1, ts[k] - ts[k - 1]) };
        let ([_, vx, ax, _], [_, vy, ay, _]) = (m.x.eval(i, u), m.y.eval(i, u));
        v.push([vx, vy]);
        a.push([ax, ay]);
    }
    check_motion(d, &v, &a, cols.speed, names)?;
    Ok(m)
}

impl Track {
    /// Checks, smooths and splines one trajectory for a car of `vehicle`'s geometry.
    pub fn new(d: &TrackData, smoothing: f64, vehicle: &VehicleParams) -> Result<Self> {
        check_samples(d)?;
        let n = d.t.len();
        let cols = Columns { x: &d.x, y: &d.y, heading: d.heading.as_deref(), speed: d.speed.as_deref() };
        let leader = motion(d, cols, ["x", "y", "heading", "speed"], leader_offset(d.length, vehicle), smoothing)?;
        let follower = match &d.follower {
            None => None,
            Some(f) => {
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

#[cfg(test)]
mod tests {
    use super::*;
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
        let mut d = data(50, 0.1);
        d.x = d.x.iter().map(|x| -x).collect(); // the other carriageway, not turned around
        let e = Track::new(&d, 0.0, &v).unwrap_err().to_string();
        assert!(e.contains("row 2, column x, y") && e.contains("drives towards -x") && e.contains("x -> -x"), "{e}");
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
