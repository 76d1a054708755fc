//! When an episode ends early, and why: the reasons, their thresholds and the decision.

use serde::{Deserialize, Serialize};

use crate::error::{Interval, Result, check};
use crate::sim::Truth;

/// Why an episode ended early.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TerminationReason {
    /// The gap closed (`gap <= termination.collision_gap`).
    Collision,
    /// The follower left the drivable surface.
    OffRoad,
    /// The relative heading exceeded `termination.max_relative_heading`.
    SpinOut,
    /// The gap exceeded `termination.max_gap` (beyond sensor range).
    LostLeader,
    /// The plant's state stopped being finite.
    NonFinite,
}

impl TerminationReason {
    /// Every reason, in the order of their codes (code 0 is "none").
    pub const ALL: [TerminationReason; 5] = [Self::Collision, Self::OffRoad, Self::SpinOut, Self::LostLeader, Self::NonFinite];

    /// The reason's name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Collision => "collision",
            Self::OffRoad => "off_road",
            Self::SpinOut => "spin_out",
            Self::LostLeader => "lost_leader",
            Self::NonFinite => "non_finite",
        }
    }

    /// 1-based code (0 means "not terminated").
    pub fn code(self) -> u8 {
        Self::ALL.iter().position(|&r| r == self).map_or(0, |i| i as u8 + 1)
    }
}

/// When an episode ends early.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TerminationParams {
    /// Gap (axle to axle) at or below which the cars have collided [m].
    pub collision_gap: f64,
    /// Gap beyond which the leader is lost [m].
    pub max_gap: f64,
    /// Largest relative heading before the follower counts as spun out [rad].
    pub max_relative_heading: f64,
    /// Whether `off_road` (and the reported `road_lateral`, `road_heading`) takes the pair's
    /// exact position across the road ([`crate::sim::Lane::road_position`]). Off by default, as
    /// in the benchmark's suite v1: there the pair's position is the leader's plus `dyr`, off by
    /// `gap psi_lane` while the leader changes lanes (metres at a long gap), which can end an
    /// episode `off_road` that never left the road.
    #[serde(deserialize_with = "crate::error::strict_bool")]
    pub exact_road: bool,
}

impl Default for TerminationParams {
    fn default() -> Self {
        Self { collision_gap: 0.0, max_gap: 250.0, max_relative_heading: std::f64::consts::FRAC_PI_2, exact_road: false }
    }
}

impl TerminationParams {
    /// Checks the fields.
    pub fn validate(&self, p: &str) -> Result<()> {
        check(p, "collision_gap", self.collision_gap, Interval::closed(-10.0, 20.0))?;
        check(p, "max_gap", self.max_gap, Interval::closed(10.0, 1e4))?;
        check(p, "max_relative_heading", self.max_relative_heading, Interval::closed(0.05, std::f64::consts::PI))
    }
}

/// Why a follower in state `t` ends the episode, if it does (`edges`: the road's extent across
/// it; `finite`: whether the plant's whole state is).
pub fn decide(p: &TerminationParams, (right, left): (f64, f64), t: &Truth, finite: bool) -> Option<TerminationReason> {
    if !finite {
        Some(TerminationReason::NonFinite)
    } else if t.gap() <= p.collision_gap {
        Some(TerminationReason::Collision)
    } else if t.road_lateral < right || t.road_lateral > left {
        Some(TerminationReason::OffRoad)
    } else if t.rel.psi_r.abs() > p.max_relative_heading {
        Some(TerminationReason::SpinOut)
    } else if t.gap() > p.max_gap {
        Some(TerminationReason::LostLeader)
    } else {
        None
    }
}
