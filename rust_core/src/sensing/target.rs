//! Which car ahead the follower's sensors track when there are several (a scenario's traffic):
//! the nearest car in its path, as a production ACC's target selection picks it.
//!
//! The rule. A car is in the follower's path when its rear axle lies ahead of the follower's
//! front axle (`d > 0` along the follower's heading) and its centre lies within `corridor` of the
//! centre of the follower's lane (the lane under test: the one its front axle was in at the
//! episode's start) across the road; the car tracked
//! now keeps its place while within `corridor + hysteresis`, so that a car on the corridor's edge
//! does not make the target chatter. Of the cars in the path, the nearest (smallest `d`) is the
//! target; with none in the path the target stays. Selection runs once per control period, on
//! the plant's true positions (the sensors then measure the target, with their noise, delays and
//! dropout). The path is the lane, as the protocols mean it: a follower that tracks its leader
//! laterally (the reference and the learned policies do) starts after a car leaving the lane, and
//! turns back to the car revealed once the leaving one is out of the corridor.
//!
//! A switch is a new track: the follower's relative sensors (leader speed, `dxr`, `dyr`,
//! `psi_r`) restart on the new car, their delay lines filled with its current values, and its
//! observers restart from that first reading as at an episode's start (so the reference
//! controller falls back on eq. (5) until they re-converge).

use serde::{Deserialize, Serialize};

use crate::error::{Interval, Result, check};
use crate::model::pose::Pose;

/// Target selection's corridor (the section `target`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TargetParams {
    /// Half-width of the predicted path a car's centre must be inside to be tracked [m] (1.8 m,
    /// a car's width: any car whose body overlaps the follower's path).
    pub corridor: f64,
    /// How far beyond the corridor the tracked car stays tracked [m].
    pub hysteresis: f64,
}

impl Default for TargetParams {
    fn default() -> Self {
        Self { corridor: crate::model::vehicle::WIDTH, hysteresis: 0.3 }
    }
}

impl TargetParams {
    /// Checks the fields.
    pub fn validate(&self, p: &str) -> Result<()> {
        check(p, "corridor", self.corridor, Interval::closed(0.2, 5.0))?;
        check(p, "hysteresis", self.hysteresis, Interval::closed(0.0, 2.0))
    }

    /// The target among `cars` (their CG poses, rear axles `lr` behind, and their centres'
    /// positions across the road) of a follower whose front axle is at `front` with heading
    /// `(sin, cos)`, in the lane centred at `lane` across the road, tracking car `current` now.
    #[allow(clippy::too_many_arguments)] // one geometry, from the caller's parts
    pub fn select(&self, front: (f64, f64), (sin, cos): (f64, f64), lane: f64, cars: &[(Pose<f64>, f64)], lr: f64, current: usize) -> usize {
        let mut best: Option<(f64, usize)> = None;
        for (k, (c, lateral)) in cars.iter().enumerate() {
            let (qx, qy) = (c.x - lr * c.cos - front.0, c.y - lr * c.sin - front.1);
            let d = qx * cos + qy * sin;
            let width = self.corridor + if k == current { self.hysteresis } else { 0.0 };
            if d > 0.0 && (lateral - lane).abs() < width && best.is_none_or(|(db, _)| d < db) {
                best = Some((d, k));
            }
        }
        best.map_or(current, |(_, k)| k)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(x: f64, y: f64) -> (Pose<f64>, f64) {
        (Pose { x, y, psi: 0.0, sin: 0.0, cos: 1.0 }, y)
    }

    fn pick(cars: &[(Pose<f64>, f64)], current: usize) -> usize {
        TargetParams::default().select((1.2, 0.0), (0.0, 1.0), 0.0, cars, 1.5, current)
    }

    #[test]
    fn the_nearest_car_in_the_lane_is_the_target() {
        // A far car in the lane, a near one in the next lane: the far one.
        assert_eq!(pick(&[at(60.0, 0.0), at(20.0, 3.5)], 0), 0);
        // The near one moves in within a car's width of the lane's centre: it takes over.
        assert_eq!(pick(&[at(60.0, 0.0), at(20.0, 1.7)], 0), 1);
        // The tracked car leaving: kept within the hysteresis, dropped beyond it.
        assert_eq!(pick(&[at(30.0, 2.0), at(80.0, 0.0)], 0), 0);
        assert_eq!(pick(&[at(30.0, 2.0), at(80.0, 0.0)], 1), 1);
        assert_eq!(pick(&[at(30.0, 2.2), at(80.0, 0.0)], 0), 1);
        // Nothing in the path (or behind): the target stays.
        assert_eq!(pick(&[at(-30.0, 0.0), at(40.0, 3.5)], 1), 1);
    }

    #[test]
    fn the_lane_is_the_followers_own() {
        let p = TargetParams::default();
        // In the left lane (centre 3.5 m), the car there is the target.
        let cars = [at(40.0, 0.0), at(60.0, 3.5)];
        assert_eq!(p.select((1.2, 3.5), (0.0, 1.0), 3.5, &cars, 1.5, 0), 1);
        // Ahead is along the follower's heading: a car abeam is not ahead.
        let turned = p.select((0.0, 0.0), (1.0, 0.0), 0.0, &[at(40.0, 0.0)], 1.5, 7);
        assert_eq!(turned, 7);
    }
}
