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
//!
//! The pieces: the file model ([`data`]), the checks ([`checks`]), smoothing ([`smooth`]), the
//! splines ([`spline`]), the drivable track and sets of them ([`track`]); here, the leader that
//! replays one and the episode that starts with it.

pub mod checks;
pub mod data;
pub mod smooth;
pub mod spline;
pub mod track;

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Interval, Result, check};
use crate::leader::scripted::HeadingSample;
use crate::leader::{LeaderKinematics, LeaderModel, LeaderState, Scenario, ScenarioName};
use crate::model::vehicle::{VehicleParams, VehicleState};
use crate::road::{RoadOutline, RoadParams};

pub use checks::{HOLD_SPEED, MAX_ACCEL, MAX_SAMPLE_GAP, MAX_SPEED};
pub use data::{FollowerData, LaneGeometry, TrackData};
pub use track::{RecordedState, Track, TrajectorySet};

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
        Self { index, t0, track: Some(set.tracks()[index].clone()) }
    }

    /// Re-attaches the trajectory from `set` (after a restore from a snapshot).
    pub fn attach(&mut self, set: &TrajectorySet) -> Result<()> {
        let track = set.tracks().get(self.index).ok_or_else(|| {
            Error::State(format!("the state's trajectory {} is not in this env's set of {}", self.index, set.tracks().len()))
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

/// The episode of `seed` replaying a trajectory of `set`: the leader from the drawn window, the
/// follower behind it (see [`TrajectoryParams`]) on a car of `vehicle`'s geometry, `desired_gap(v)`
/// behind at speed `v` where the gap is not given.
pub fn scenario(set: &TrajectorySet, seed: u64, p: &TrajectoryParams, vehicle: &VehicleParams, road: &RoadParams, desired_gap: impl Fn(f64) -> f64) -> Result<Scenario> {
    let (index, t0, duration) = set.draw(seed, p);
    let leader = RecordedLeader::new(set, index, t0);
    let track = leader.track();
    let (l, _) = track.leader_at(t0, 0);
    let v = vehicle;
    let recorded = track.follower_at(t0);
    let e = (l.psi.cos(), l.psi.sin());
    let q = (l.x - v.lr * e.0, l.y - v.lr * e.1);
    let follower_start = match (recorded, p.gap) {
        (Some(f), None) => VehicleState { x: f.x, y: f.y, psi: f.psi, vx: p.speed.unwrap_or(f.v).max(0.0), vy: 0.0, r: f.r },
        (f, gap) => {
            let speed = p.speed.unwrap_or(f.map_or(l.v, |f| f.v)).max(0.0);
            let gap = gap.unwrap_or_else(|| desired_gap(speed));
            let back = gap + v.lf;
            VehicleState { x: q.0 - back * e.0, y: q.1 - back * e.1, psi: l.psi, vx: speed, ..Default::default() }
        }
    };
    let edges = leader.edges(road, p.corridor);
    Ok(Scenario {
        name: ScenarioName::Trajectory,
        leader_start: LeaderState { x: l.x, y: l.y, ..Default::default() },
        leader: LeaderModel::Recorded(leader),
        leader_lateral: 0.0,
        follower_start,
        duration,
        edges,
        traffic: Vec::new(),
    })
}
