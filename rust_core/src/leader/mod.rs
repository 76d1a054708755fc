//! The leader: one interface ([`LeaderModel`]) over the sources of its motion, a kinematic car on
//! a scripted path ([`scripted`]: the paper's maneuvers, the random generator's drives, the
//! excitation of platoons) or a recorded trajectory ([`recorded`]: real drivers' tracks, traffic
//! simulators' output); the scenarios that start an episode with it ([`scenario`]), the field's
//! test protocols among them ([`protocol`]), some with other cars ahead.

pub mod excitation;
pub mod lanes;
pub mod protocol;
pub mod random;
pub mod recorded;
pub mod scenario;
pub mod scripted;

use nalgebra::SVector;
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::leader::recorded::RecordedLeader;
use crate::leader::scripted::{HeadingSample, LeaderPath};

pub use scenario::{Scenario, ScenarioName, TrafficCar};

/// Where the leader's motion comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LeaderModel {
    /// A scripted path: speed over time, heading over distance.
    Scripted(LeaderPath),
    /// A recorded trajectory.
    Recorded(RecordedLeader),
}

impl LeaderModel {
    /// Checks the leader's data.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        match self {
            Self::Scripted(p) => p.validate(prefix),
            Self::Recorded(r) => r.validate(prefix),
        }
    }

    /// The scripted path, if scripted.
    pub fn scripted(&self) -> Option<&LeaderPath> {
        match self {
            Self::Scripted(p) => Some(p),
            Self::Recorded(_) => None,
        }
    }

    /// The speed at the start of the episode [m/s].
    pub fn initial_speed(&self) -> f64 {
        match self {
            Self::Scripted(p) => p.speed.at(0.0).0,
            Self::Recorded(r) => r.at(0.0, 0).2,
        }
    }

    /// The heading at time `t` in state `st`: at its distance along a scripted path (exactly, so
    /// that a restored state continues bit for bit), or from its recorded trajectory.
    pub fn heading(&self, t: f64, st: &LeaderState) -> HeadingSample {
        match self {
            Self::Scripted(p) => p.heading.at(st.s),
            Self::Recorded(r) => r.at(t, 0).1,
        }
    }

    /// [`LeaderModel::heading`] (exactly the same), a scripted path's step found from a
    /// `previous` sample near it.
    pub fn heading_from(&self, t: f64, st: &LeaderState, previous: &HeadingSample) -> HeadingSample {
        match self {
            Self::Scripted(p) => p.heading.at_from(st.s, previous.index),
            Self::Recorded(_) => self.heading(t, st),
        }
    }

    /// Everything the plant knows about the leader's motion at time `t` in state `st`.
    pub fn kinematics(&self, t: f64, st: &LeaderState) -> LeaderKinematics {
        match self {
            Self::Scripted(p) => p.kinematics(t, st),
            Self::Recorded(r) => r.kinematics(t),
        }
    }

    /// [`LeaderModel::kinematics`] given the heading `h` that [`LeaderModel::heading`] gives at
    /// the time `t` and the state (which a scripted leader's needs).
    pub fn kinematics_at(&self, t: f64, h: &HeadingSample) -> LeaderKinematics {
        match self {
            Self::Scripted(p) => p.kinematics_at(t, h),
            Self::Recorded(r) => r.kinematics(t),
        }
    }

    /// Advances the leader from `t` to `t + dt`, given the heading `h0` at its current state;
    /// returns the new state, its heading and the speed at `t + dt`. `hint` is a recorded
    /// trajectory's segment reached (a search hint, kept by the caller).
    #[inline]
    pub fn advance(&self, t: f64, dt: f64, st: &LeaderState, h0: &HeadingSample, hint: &mut usize) -> (LeaderState, HeadingSample, f64) {
        match self {
            // Scripted: exact distance, Simpson in space.
            Self::Scripted(p) => p.advance(t, dt, st, h0),
            Self::Recorded(r) => {
                let (leader, heading, v, i) = r.at(t + dt, *hint);
                *hint = i;
                (leader, heading, v)
            }
        }
    }
}

/// The leader's integrated state.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LeaderState {
    /// CG position `X` [m].
    pub x: f64,
    /// CG position `Y` [m].
    pub y: f64,
    /// Travelled distance `s` [m].
    pub s: f64,
    /// Lateral offset from the lane it started in, measured across the road [m]
    /// (integrates `sin(psi_lane)` over distance; curves and lane changes never overlap).
    pub lane_offset: f64,
}

impl LeaderState {
    /// As the integrator's vector.
    pub fn to_vector(&self) -> SVector<f64, 4> {
        SVector::<f64, 4>::new(self.x, self.y, self.s, self.lane_offset)
    }
    /// From the integrator's vector.
    pub fn from_vector(v: &SVector<f64, 4>) -> Self {
        Self { x: v[0], y: v[1], s: v[2], lane_offset: v[3] }
    }

    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.to_vector().iter().all(|v| v.is_finite())
    }
}

/// The leader's motion at one instant (body frame: `vyl = 0`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeaderKinematics {
    /// Speed `vxl` [m/s].
    pub v: f64,
    /// `vxl'` [m/s^2].
    pub accel: f64,
    /// Heading `psi_l` [rad].
    pub psi: f64,
    /// `sin(psi_l)`.
    pub sin_psi: f64,
    /// `cos(psi_l)`.
    pub cos_psi: f64,
    /// Yaw rate `rl` [rad/s].
    pub yaw_rate: f64,
    /// `rl'` [rad/s^2].
    pub yaw_accel: f64,
    /// Heading relative to the road [rad].
    pub psi_lane: f64,
    /// Lateral speed `vyl` [m/s]: 0 for a kinematic leader, a platoon predecessor's body slip.
    pub lateral_speed: f64,
}

impl Default for LeaderKinematics {
    fn default() -> Self {
        Self { v: 0.0, accel: 0.0, psi: 0.0, sin_psi: 0.0, cos_psi: 1.0, yaw_rate: 0.0, yaw_accel: 0.0, psi_lane: 0.0, lateral_speed: 0.0 }
    }
}
