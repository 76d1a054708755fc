//! Steering along the car in front's path: the lateral autopilot of a platoon.
//!
//! Steering at the car in front, as the paper's law (on `dyr + lambda psi_r`) and pure pursuit
//! do, is laterally string unstable: each car cuts the corners of the one in front and
//! overshoots its lane changes a little more, so a string of a few cars leaves the road on the
//! curves and lane changes the pair drives through. A follower that tracks its predecessor's
//! *path* instead (here: its front axle's trace, sampled every [`SPACING`] metres) repeats the
//! curves and lane changes where they happened, without error in steady state: the classical
//! remedy (Solyom & Coelingh, 2013; Bayuwindra et al., IEEE T-ITS 2020).
//!
//! The law is Stanley's (Hoffmann et al., 2007) at the front axle, with the path's curvature
//! fed forward and the steering bounded by a lateral-acceleration budget:
//! `delta = L kappa + (psi_path - psi) + atan(k e / (v + v0)) - k_r (r - v kappa)`, where `e` is
//! the front axle's signed distance to the path (positive to its left). The positions are the
//! true ones (an idealised V2V broadcast of the predecessor's localisation).

use serde::{Deserialize, Serialize};

use crate::model::vehicle::VehicleState;

/// Distance between the trail's samples [m].
pub const SPACING: f64 = 1.0;
/// Samples kept: the path's last 512 m, more than the farthest a car may fall behind.
pub const CAPACITY: usize = 512;
/// Cross-track gain `k` [1/s].
const CROSS_GAIN: f64 = 1.0;
/// Speed softening `v0` [m/s].
const SOFT_SPEED: f64 = 1.0;
/// Yaw-rate damping `k_r` [s].
const YAW_DAMPING: f64 = 0.05;
/// The lateral acceleration the steering may ask for [m/s^2].
const LATERAL_ACCEL_MAX: f64 = 3.0;
/// Samples either side over which the curvature is averaged.
const CURVATURE_SPAN: usize = 3;

/// The car in front's front-axle path, newest last, as a ring of [`CAPACITY`] points.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trail {
    points: Vec<[f64; 2]>,
    /// Points ever pushed (the newest is `total - 1`).
    total: u64,
    /// The sample nearest the follower at the last query (searched forward from).
    nearest: u64,
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

impl Trail {
    /// A straight path at heading `road` up to `front` (the car in front's front axle), reaching
    /// `behind` metres back.
    pub fn straight(front: (f64, f64), road: f64, behind: f64) -> Self {
        let (sin, cos) = road.sin_cos();
        let n = ((behind / SPACING).ceil() as usize + 1).clamp(2 * CURVATURE_SPAN + 2, CAPACITY);
        let mut points = vec![[0.0; 2]; CAPACITY];
        for (k, p) in points.iter_mut().take(n).enumerate() {
            let back = (n - 1 - k) as f64 * SPACING;
            *p = [front.0 - back * cos, front.1 - back * sin];
        }
        Self { points, total: n as u64, nearest: 0 }
    }

    fn at(&self, k: u64) -> [f64; 2] {
        self.points[(k % CAPACITY as u64) as usize]
    }

    fn oldest(&self) -> u64 {
        self.total.saturating_sub(CAPACITY as u64)
    }

    /// Records the car in front's front axle, if it has moved [`SPACING`] from the last sample.
    pub fn push(&mut self, front: (f64, f64)) {
        let last = self.at(self.total - 1);
        if (front.0 - last[0]).hypot(front.1 - last[1]) >= SPACING {
            self.points[(self.total % CAPACITY as u64) as usize] = [front.0, front.1];
            self.total += 1;
        }
    }

    /// Heading of segment `k` (from sample `k` to `k + 1`).
    fn heading(&self, k: u64) -> f64 {
        let (a, b) = (self.at(k), self.at(k + 1));
        (b[1] - a[1]).atan2(b[0] - a[0])
    }

    /// The steering angle for a car of wheelbase `wheelbase` whose front axle is at `front`,
    /// with state `v`, bounded by `steering_max`.
    pub fn steer(&mut self, front: (f64, f64), v: &VehicleState, wheelbase: f64, steering_max: f64) -> f64 {
        // The nearest segment, searched forward from the last one (the car moves along it).
        let last = self.total - 2;
        let mut k = self.nearest.clamp(self.oldest(), last);
        let d2 = |p: [f64; 2]| (p[0] - front.0).powi(2) + (p[1] - front.1).powi(2);
        while k < last && d2(self.at(k + 1)) <= d2(self.at(k)) {
            k += 1;
        }
        self.nearest = k;
        let (a, psi) = (self.at(k), self.heading(k));
        let (sin, cos) = psi.sin_cos();
        let e = cos * (front.1 - a[1]) - sin * (front.0 - a[0]);
        let (lo, hi) = (k.saturating_sub(CURVATURE_SPAN as u64).max(self.oldest()), (k + CURVATURE_SPAN as u64).min(last));
        // Samples fall at least SPACING apart (a control step's travel more): the curvature is
        // the heading's change over the distance between the segments' midpoints.
        let mid = |k: u64| {
            let (p, q) = (self.at(k), self.at(k + 1));
            [0.5 * (p[0] + q[0]), 0.5 * (p[1] + q[1])]
        };
        let (m0, m1) = (mid(lo), mid(hi));
        let span = (m1[0] - m0[0]).hypot(m1[1] - m0[1]);
        let kappa = if span > 0.0 { wrap(self.heading(hi) - self.heading(lo)) / span } else { 0.0 };
        // The path's heading where the front axle projects onto the segment (the chord's is its
        // midpoint's).
        let b = self.at(k + 1);
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        let along = cos * (front.0 - a[0]) + sin * (front.1 - a[1]);
        let psi = psi + kappa * (along - 0.5 * len);
        let speed = v.vx.max(0.0);
        let delta = wheelbase * kappa + wrap(psi - v.psi) + (-CROSS_GAIN * e).atan2(speed + SOFT_SPEED) - YAW_DAMPING * (v.r - speed * kappa);
        let budget = if speed > 0.0 { wheelbase * LATERAL_ACCEL_MAX / (speed * speed) } else { f64::INFINITY };
        let bound = steering_max.min(budget.max(wheelbase * kappa.abs()));
        delta.clamp(-bound, bound)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn on_a_straight_path_the_steering_points_back_to_it() {
        let mut t = Trail::straight((100.0, 0.0), 0.0, 200.0);
        let state = |y: f64, psi: f64| VehicleState { x: 50.0, y, psi, vx: 20.0, ..Default::default() };
        assert_eq!(t.steer((51.0, 0.0), &state(0.0, 0.0), 2.8, 0.1), 0.0);
        assert!(t.steer((51.0, 1.0), &state(1.0, 0.0), 2.8, 0.1) < 0.0, "left of the path: steer right");
        assert!(t.steer((51.0, -1.0), &state(-1.0, 0.0), 2.8, 0.1) > 0.0);
        // The lateral-acceleration budget: 3 m/s^2 at 20 m/s on a 2.8 m wheelbase.
        let d = t.steer((51.0, 30.0), &state(30.0, 0.0), 2.8, 0.1);
        assert!((d + 2.8 * 3.0 / 400.0).abs() < 1e-12, "{d}");
    }

    #[test]
    fn on_a_circle_it_feeds_the_curvature_forward() {
        // A circle of radius 200 m, counter-clockwise, driven in steps of 0.3 m (30 m/s at
        // 100 Hz): samples every 1.2 m.
        let r = 200.0;
        let mut t = Trail::straight((r, 0.0), std::f64::consts::FRAC_PI_2, 0.0);
        for k in 1..1000 {
            let a = k as f64 * 0.3 / r;
            t.push((r * a.cos(), r * a.sin()));
        }
        let a: f64 = 120.0 / r;
        let on = VehicleState { x: 0.0, y: 0.0, psi: a + std::f64::consts::FRAC_PI_2, vx: 20.0, r: 20.0 / r, ..Default::default() };
        let d = t.steer((r * a.cos(), r * a.sin()), &on, 2.8, 0.1);
        assert!((d - 2.8 / r).abs() < 2e-3, "kinematic steering on the circle: {d} vs {}", 2.8 / r);
    }

    #[test]
    fn the_ring_keeps_the_last_capacity_samples() {
        let mut t = Trail::straight((0.0, 0.0), 0.0, 10.0);
        for k in 1..=2000 {
            t.push((k as f64, 0.0));
        }
        assert_eq!(t.at(t.total - 1), [2000.0, 0.0]);
        assert_eq!(t.at(t.oldest()), [2000.0 - (CAPACITY - 1) as f64, 0.0]);
        // A car far behind the oldest sample steers on the oldest segment.
        let v = VehicleState { vx: 10.0, ..Default::default() };
        assert_eq!(t.steer((0.0, 0.0), &v, 2.8, 0.1), 0.0);
    }
}
