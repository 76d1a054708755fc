//! Platoons: a leader and a string of followers, each the pair's pieces (a 3-DOF plant, sensors
//! aimed at its predecessor, observers, a controller) pointed at the car in front. The pair is a
//! platoon of one follower.
//!
//! Followers after the first start behind it in line, on its heading and at its speed, at
//! `platoon.gap` (default: the desired gap of the spacing policy). Each follower is driven either
//! by the actions of an agent or by `platoon.controller`, as `platoon.agent_index` says.

use serde::{Deserialize, Serialize};

use crate::control::autopilot::{Autopilot, AutopilotSteering};
use crate::error::{Interval, Result, check, inconsistent};
use crate::model::actuator::ActuatorParams;
use crate::model::pose::Pose;
use crate::model::vehicle::{FRONT_OVERHANG, REAR_OVERHANG, VehicleOverrides, VehicleParams, VehicleState};
use crate::sensing::sensors::SensorParams;

/// Something per follower of an env, held inline for a pair: a batch of a thousand pairs reads
/// each env's parts from one place instead of a heap block per part.
pub type PerFollower<T> = smallvec::SmallVec<[T; 1]>;

/// Most followers in one platoon.
pub const MAX_FOLLOWERS: u32 = 64;

/// Which followers' spacing errors the string term of a follower's reward weighs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StringScope {
    /// The followers behind it (a car that damps a wave helps those behind).
    #[default]
    Behind,
    /// Every follower: one shared term.
    All,
}

/// The string of followers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlatoonParams {
    /// Number of followers, 1 (the pair) to 64.
    pub followers: u32,
    /// Which follower acts on actions: `None` every follower (the pair, the multi-agent env);
    /// `k` in 1..=followers only follower `k`, the others by `controller`; 0 none.
    pub agent_index: Option<u32>,
    /// The controller of the followers that no agent drives.
    pub controller: Autopilot,
    /// How they steer.
    pub steering: AutopilotSteering,
    /// Initial gap between successive followers, front axle to rear axle [m]; `None`: the
    /// desired gap at the first follower's speed.
    pub gap: Option<f64>,
    /// Weight of the string term of each follower's reward: the capped spacing costs of
    /// `string_scope`'s followers, averaged (0: the pair's reward alone).
    pub string_weight: f64,
    /// Whose spacing errors the string term weighs.
    pub string_scope: StringScope,
    /// Per-follower overrides of the `vehicle` section, from the first follower on (followers
    /// beyond the list are the nominal car).
    pub vehicles: Vec<VehicleOverrides>,
}

impl Default for PlatoonParams {
    fn default() -> Self {
        Self { followers: 1, agent_index: None, controller: Autopilot::Smc, steering: AutopilotSteering::Trail, gap: None, string_weight: 0.0, string_scope: StringScope::Behind, vehicles: Vec::new() }
    }
}

/// The bumper-to-bumper clearance at the smallest gap accepted between followers [m].
pub const MIN_CLEARANCE: f64 = 0.1;

impl PlatoonParams {
    /// Checks the fields; `standstill_gap` is the spacing policy's, the smallest desired gap.
    pub fn validate(&self, p: &str, standstill_gap: f64, vehicle: &VehicleParams) -> Result<()> {
        check(p, "followers", self.followers as f64, Interval::closed(1.0, MAX_FOLLOWERS as f64))?;
        if let Some(k) = self.agent_index {
            check(p, "agent_index", k as f64, Interval::closed(0.0, self.followers as f64))?;
        }
        check(p, "string_weight", self.string_weight, Interval::closed(0.0, 100.0))?;
        if self.vehicles.len() > self.followers as usize {
            return Err(inconsistent(p, "vehicles", format!("{} overrides for {} followers", self.vehicles.len(), self.followers)));
        }
        for (i, o) in self.vehicles.iter().enumerate() {
            o.over(vehicle).validate(&format!("{p}.vehicles[{i}]"))?;
        }
        let touching = FRONT_OVERHANG + REAR_OVERHANG + MIN_CLEARANCE;
        if let Some(g) = self.gap {
            check(p, "gap", g, Interval::closed(touching, 500.0))?;
        } else if self.followers > 1 && standstill_gap < touching {
            return Err(inconsistent("spacing", "standstill_gap", format!(
                "{standstill_gap} m puts followers on top of each other at the start of a platoon (bumpers meet below {touching:.1} m axle to axle): raise it or set platoon.gap"
            )));
        }
        Ok(())
    }

    /// Whether follower `i` (0-based) acts on actions.
    pub fn is_agent(&self, i: usize) -> bool {
        match self.agent_index {
            None => true,
            Some(k) => k as usize == i + 1,
        }
    }
}

/// What differs between the followers of a platoon: their cars, sensors and actuators.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowerParams {
    /// The car.
    pub vehicle: VehicleParams,
    /// Its sensors.
    pub sensors: SensorParams,
    /// Its actuators.
    pub actuators: ActuatorParams,
}

/// Followers after the first, in line behind it (`first`, of geometry `params[0]`) along the
/// road (heading `road`), on the road's heading, their front axles where the first's is across
/// the road, at its speed, `gap` metres apart (rear axle to front axle, along the road).
pub fn line_up(first: &VehicleState, params: &[FollowerParams], gap: f64, road: f64) -> Vec<VehicleState> {
    let mut out = vec![*first];
    let (sin, cos) = road.sin_cos();
    for w in params.windows(2) {
        let prev = out[out.len() - 1];
        let (ps, pc) = prev.psi.sin_cos();
        // The car in front's front axle, then back along the road by its wheelbase, the gap
        // and this car's front overhang of the CG: front axles in one place across the road.
        let (fx, fy) = (prev.x + w[0].vehicle.lf * pc, prev.y + w[0].vehicle.lf * ps);
        let back = w[0].vehicle.lf + w[0].vehicle.lr + gap + w[1].vehicle.lf;
        out.push(VehicleState { x: fx - back * cos, y: fy - back * sin, psi: road, r: 0.0, vy: 0.0, ..prev });
    }
    out
}

/// A car's pose as the relative kinematics read it.
pub fn pose(v: &VehicleState, (sin, cos): (f64, f64)) -> Pose {
    Pose { x: v.x, y: v.y, psi: v.psi, sin, cos }
}
