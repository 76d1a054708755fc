//! A trajectory as read from a file, before any processing: the columns the trajectory format
//! defines (the file model; the format itself and its readers are the Python package's
//! `carfollow.trajectories`).

use serde::{Deserialize, Serialize};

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
