//! The road: straight lanes along the leader's path, numbered from the right, a shoulder, and the
//! surface it offers the tires ([`surface`]). Scripted leaders' roads follow their path's curves;
//! a recorded leader's road is its file's lanes or a corridor around its path.

pub mod surface;

use serde::{Deserialize, Serialize};

use crate::error::{Interval, Result, check};
use crate::model::tire::Adhesion;

pub use surface::Surface;

/// The road: straight lanes along the leader's path, numbered from the right (lane 0, `Y = 0`
/// at the start) to the left, and its surface.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RoadParams {
    /// Lane width [m].
    pub lane_width: f64,
    /// Number of lanes.
    pub lanes: u32,
    /// Drivable width beyond the outer lane edges; past it the follower has left the road [m].
    pub shoulder: f64,
    /// Surface preset: peak friction and Magic Formula shape ([`surface`]).
    pub surface: Surface,
    /// Peak friction coefficient `mu`; `None` takes the surface's (dry: 1.0). Felt only by
    /// friction tires (`vehicle.tire_model` `"fiala"` or `"pacejka"`).
    pub friction: Option<f64>,
}

impl Default for RoadParams {
    fn default() -> Self {
        Self { lane_width: 3.5, lanes: 2, shoulder: 1.5, surface: Surface::Dry, friction: None }
    }
}

/// The range of `road.friction`.
pub const FRICTION_RANGE: Interval = Interval::open_closed(0.0, 1.5);

impl RoadParams {
    /// Checks the fields.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        check(prefix, "lane_width", self.lane_width, Interval::closed(2.0, 6.0))?;
        check(prefix, "lanes", self.lanes as f64, Interval::closed(1.0, 8.0))?;
        check(prefix, "shoulder", self.shoulder, Interval::closed(0.0, 10.0))?;
        if let Some(mu) = self.friction {
            check(prefix, "friction", mu, FRICTION_RANGE)?;
        }
        Ok(())
    }

    /// Whether the surface differs from the default dry road.
    pub fn sets_friction(&self) -> bool {
        self.surface != Surface::Dry || self.friction.is_some()
    }

    /// What the road offers the tires.
    pub fn adhesion(&self) -> Adhesion {
        self.surface.adhesion().with_mu(self.friction)
    }

    /// Lateral position of lane `i`'s centre across the road [m].
    pub fn lane_center(&self, i: u32) -> f64 {
        i as f64 * self.lane_width
    }

    /// Lateral extent of the drivable surface `(right, left)` [m].
    pub fn edges(&self) -> (f64, f64) {
        let half = 0.5 * self.lane_width + self.shoulder;
        (-half, self.lane_center(self.lanes - 1) + half)
    }
}

/// The road around the pair, for drawing: a reference line (points `[x, y, heading]`) and the
/// lane lines as lateral offsets from it (`true`: solid edge, `false`: dashed divider).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RoadOutline {
    /// The reference line.
    pub centre: Vec<[f64; 3]>,
    /// The lane lines: offset to the left of the reference [m], and whether solid.
    pub lines: Vec<(f64, bool)>,
}

impl RoadOutline {
    /// The lines of `lanes` lanes of `width` around the right lane's centre.
    pub fn lane_lines(lanes: u32, width: f64) -> Vec<(f64, bool)> {
        (0..=lanes).map(|k| ((k as f64 - 0.5) * width, k == 0 || k == lanes)).collect()
    }
}
