//! The test scenarios the automotive field runs: Euro NCAP's car-to-car rear tests (CCRs, a
//! stationary target; CCRm, a target at 20 km/h; CCRb, a target braking ahead at 50 km/h) and
//! the ACC tests of a cut-in (a car from the next lane moves in between) and a cut-out (the car in
//! front leaves the lane and reveals a slower or stopped one), parameterised by the protocol's
//! quantities ([`ProtocolParams`]) and checked against the protocol's ranges.
//!
//! Every car is a kinematic one on a scripted path, the follower (the car under test) starts in
//! the right lane (lane 0) at the test's speed; distances are bumper to bumper, from cars
//! `FRONT_OVERHANG + lf + lr + REAR_OVERHANG` long (4.6 m by default).

use serde::{Deserialize, Serialize};

use crate::error::{Interval, Result, check, inconsistent};
use crate::leader::scenario::{Scenario, ScenarioName, TrafficCar};
use crate::leader::scripted::{HeadingProfile, LeaderPath, SpeedProfile};
use crate::leader::{LeaderModel, LeaderState};
use crate::model::vehicle::{FRONT_OVERHANG, REAR_OVERHANG, VehicleParams, VehicleState, WIDTH};
use crate::road::RoadParams;

/// The protocol scenarios' parameters (the section `protocol`). A field left out takes its
/// test's default; each test reads only its own fields.
///
/// | test | `speed` [km/h] | `target_speed` [km/h] | `gap` [m] | `decel` [m/s^2] | `overlap` |
/// |---|---|---|---|---|---|
/// | `ccrs` | 50, 10-80 | 0 (fixed) | - | - | 1, ±[0.5, 1] |
/// | `ccrm` | 50, 30-80 | 20 (fixed) | - | - | 1, ±[0.5, 1] |
/// | `ccrb` | 50 (fixed) | 50 (fixed) | 12, 12-40 | 2, 2-6 | - |
/// | `cut_in` | 100, 30-130 | 80, 10-130 | 15, (0, room] | - | - |
/// | `cut_out` | 80, 30-130 | 0, [0, speed) | 40, [clear, 200] | - | - |
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ProtocolParams {
    /// The car under test's (the follower's) speed [km/h].
    pub speed: Option<f64>,
    /// The other car's speed [km/h]: CCRm's target, the cut-in car, the revealed car.
    pub target_speed: Option<f64>,
    /// Bumper to bumper [m]: CCRb's headway when the target brakes; a cut-in's gap from the
    /// follower to the cut-in car when the cut-in car's centre crosses the lane line (halfway
    /// through its lane change; the time to collision then is `gap` over the speed difference);
    /// a cut-out's from the car in front to the revealed car when the car in front starts to
    /// leave.
    pub gap: Option<f64>,
    /// CCRb: the target's deceleration to standstill [m/s^2].
    pub decel: Option<f64>,
    /// CCRs, CCRm: the share of the follower's width that overlaps the target's; positive with
    /// the target offset to the left, negative to the right.
    pub overlap: f64,
    /// CCRs, CCRm: the time to collision at the start, at the initial speeds [s].
    pub ttc: f64,
    /// When the event starts: CCRb's braking, the cut-in's or cut-out's lane change [s].
    pub start: f64,
    /// How long the cut-in's or cut-out's lane change lasts [s].
    pub lane_change_time: f64,
    /// Episode length [s].
    pub duration: f64,
}

impl Default for ProtocolParams {
    fn default() -> Self {
        Self { speed: None, target_speed: None, gap: None, decel: None, overlap: 1.0, ttc: 4.0, start: 2.0, lane_change_time: 3.0, duration: 20.0 }
    }
}

/// A test's speed range [km/h] and default, as the table of [`ProtocolParams`] gives them.
struct Range {
    default: f64,
    lo: f64,
    hi: f64,
}

const fn range(default: f64, lo: f64, hi: f64) -> Range {
    Range { default, lo, hi }
}

/// The car's length, bumper to bumper [m].
pub fn car_length(v: &VehicleParams) -> f64 {
    FRONT_OVERHANG + v.lf + v.lr + REAR_OVERHANG
}

/// The axle-to-axle gap (follower's front axle to the car ahead's rear axle) of a bumper gap.
fn axle_gap(bumpers: f64) -> f64 {
    bumpers + FRONT_OVERHANG + REAR_OVERHANG
}

/// Part of a lane change after which the car that makes it no longer overlaps the lane it left
/// by a car's width (a cycloidal lane change of one lane is past half its lateral move by then).
const CLEAR_SHARE: f64 = 0.6;

impl ProtocolParams {
    /// Reads `field` (its test's default if left out) and checks it against `r` [km/h].
    fn value(prefix: &str, field: &str, v: Option<f64>, r: &Range) -> Result<f64> {
        let x = v.unwrap_or(r.default);
        check(prefix, field, x, Interval::closed(r.lo, r.hi))?;
        Ok(x)
    }

    /// Checks the fields test `name` reads (the others are ignored); `desired_gap` is the
    /// spacing policy's, which places the car in front in the cut-in and cut-out.
    pub fn validate(&self, prefix: &str, name: ScenarioName, vehicle: &VehicleParams, road: &RoadParams, desired_gap: impl Fn(f64) -> f64) -> Result<()> {
        if name.is_protocol() {
            check(prefix, "duration", self.duration, Interval::closed(1.0, 600.0))?;
            Self::build(self, prefix, name, vehicle, road, desired_gap).map(|_| ())
        } else {
            Ok(())
        }
    }

    /// Scenario `name` of these parameters.
    pub fn scenario(&self, name: ScenarioName, vehicle: &VehicleParams, road: &RoadParams, desired_gap: impl Fn(f64) -> f64) -> Result<Scenario> {
        self.build("protocol", name, vehicle, road, desired_gap)
    }

    fn build(&self, p: &str, name: ScenarioName, vehicle: &VehicleParams, road: &RoadParams, desired_gap: impl Fn(f64) -> f64) -> Result<Scenario> {
        let kmh = 1.0 / 3.6;
        let fixed = |field: &str, v: Option<f64>, value: f64| Self::value(p, field, v, &range(value, value, value));
        match name {
            ScenarioName::Ccrs | ScenarioName::Ccrm => {
                let (speed, target) = if name == ScenarioName::Ccrs {
                    (Self::value(p, "speed", self.speed, &range(50.0, 10.0, 80.0))?, fixed("target_speed", self.target_speed, 0.0)?)
                } else {
                    (Self::value(p, "speed", self.speed, &range(50.0, 30.0, 80.0))?, fixed("target_speed", self.target_speed, 20.0)?)
                };
                let o = self.overlap;
                if !(o.is_finite() && (0.5..=1.0).contains(&o.abs())) {
                    return Err(crate::error::Error::OutOfRange { field: crate::error::join(p, "overlap"), value: o, allowed: "[-1, -0.5] or [0.5, 1]".into() });
                }
                check(p, "ttc", self.ttc, Interval::closed(1.0, 10.0))?;
                let gap = (speed - target) * kmh * self.ttc;
                let lateral = road.lane_center(0) + o.signum() * (1.0 - o.abs()) * WIDTH;
                Ok(self.scene(name, vehicle, road, speed * kmh, axle_gap(gap), lateral, constant(target * kmh)?, HeadingProfile::straight(), vec![]))
            }
            ScenarioName::Ccrb => {
                let speed = fixed("speed", self.speed, 50.0)?;
                fixed("target_speed", self.target_speed, 50.0)?;
                let gap = Self::value(p, "gap", self.gap, &range(12.0, 12.0, 40.0))?;
                let decel = Self::value(p, "decel", self.decel, &range(2.0, 2.0, 6.0))?;
                self.check_start(p)?;
                let v = speed * kmh;
                let speed = SpeedProfile::new(vec![(0.0, v), (self.start, v), (self.start + v / decel, 0.0)])?;
                Ok(self.scene(name, vehicle, road, v, axle_gap(gap), road.lane_center(0), speed, HeadingProfile::straight(), vec![]))
            }
            ScenarioName::CutIn => {
                two_lanes(road, name)?;
                let v = Self::value(p, "speed", self.speed, &range(100.0, 30.0, 130.0))? * kmh;
                let vc = Self::value(p, "target_speed", self.target_speed, &range(80.0, 10.0, 130.0))? * kmh;
                self.check_start(p)?;
                check(p, "lane_change_time", self.lane_change_time, Interval::closed(1.0, 10.0))?;
                // The car in front: where the follower's spacing policy keeps it.
                let lead_gap = desired_gap(v);
                let lead_bumpers = lead_gap - FRONT_OVERHANG - REAR_OVERHANG;
                // The cut-in car must fit between the two when it crosses the line, and stay behind
                // the car in front until it is in the lane.
                let room = lead_bumpers - car_length(vehicle) - (vc - v).max(0.0) * 0.5 * self.lane_change_time;
                // (to the centimetre, as the range is printed)
                let room = (room * 100.0).floor() / 100.0;
                if room <= 0.0 {
                    return Err(inconsistent(p, "speed", format!("at {:.0} km/h the car in front is {lead_bumpers:.1} m ahead: no room for a cut-in car", v / kmh)));
                }
                let gap = self.gap.unwrap_or(15.0_f64.min(0.5 * room));
                check(p, "gap", gap, Interval::open_closed(0.0, room)).map_err(|e| with_reason(e, "the cut-in car would overlap the follower or the car in front"))?;
                // Halfway through its lane change the cut-in car's rear bumper is `gap` ahead of the
                // follower's front bumper (the follower holding its speed until then).
                let cross = self.start + 0.5 * self.lane_change_time;
                let heading = HeadingProfile::new(HeadingProfile::lane_change(vc * self.start, vc * self.lane_change_time, -road.lane_width)?.to_vec())?;
                let x_rear = v * cross + vehicle.lf + FRONT_OVERHANG + gap + REAR_OVERHANG;
                let x0 = x_rear + vehicle.lr - heading.advance_along(vc * cross);
                let cutter = TrafficCar {
                    path: LeaderPath { speed: constant(vc)?, heading },
                    start: LeaderState { x: x0, y: road.lane_center(1), ..Default::default() },
                    lateral: road.lane_center(1),
                };
                Ok(self.scene(name, vehicle, road, v, lead_gap, road.lane_center(0), constant(v)?, HeadingProfile::straight(), vec![cutter]))
            }
            ScenarioName::CutOut => {
                two_lanes(road, name)?;
                let v = Self::value(p, "speed", self.speed, &range(80.0, 30.0, 130.0))? * kmh;
                let vr = self.target_speed.unwrap_or(0.0);
                check(p, "target_speed", vr, Interval::closed_open(0.0, v / kmh))?;
                let vr = vr * kmh;
                self.check_start(p)?;
                check(p, "lane_change_time", self.lane_change_time, Interval::closed(1.0, 10.0))?;
                // The car in front must clear the lane before it reaches the revealed car.
                let clear = (v - vr) * CLEAR_SHARE * self.lane_change_time + 1.0;
                // (to the centimetre, as the range is printed)
                let clear = (clear * 100.0 - 1e-6).ceil() / 100.0;
                let gap = self.gap.unwrap_or(40.0_f64.max(clear));
                check(p, "gap", gap, Interval::closed(clear, 200.0)).map_err(|e| with_reason(e, "the car in front would reach the revealed car before it left the lane; a revealed car behind it is not revealed"))?;
                let lead_gap = desired_gap(v);
                let lead_x = vehicle.lf + lead_gap + vehicle.lr;
                // At `start` the revealed car's rear bumper is `gap` ahead of the leaving car's
                // front bumper.
                let x_rear = lead_x + v * self.start + vehicle.lf + FRONT_OVERHANG + gap + REAR_OVERHANG;
                let revealed = TrafficCar {
                    path: LeaderPath { speed: constant(vr)?, heading: HeadingProfile::straight() },
                    start: LeaderState { x: x_rear + vehicle.lr - vr * self.start, y: road.lane_center(0), ..Default::default() },
                    lateral: road.lane_center(0),
                };
                let steps = HeadingProfile::lane_change(v * self.start, v * self.lane_change_time, road.lane_width)?;
                Ok(self.scene(name, vehicle, road, v, lead_gap, road.lane_center(0), constant(v)?, HeadingProfile::new(steps.to_vec())?, vec![revealed]))
            }
            _ => Err(inconsistent("", "scenario", format!("{name:?} is not a protocol scenario"))),
        }
    }

    fn check_start(&self, p: &str) -> Result<()> {
        check(p, "start", self.start, Interval::closed(0.0, 0.5 * self.duration))
    }

    /// The follower in lane 0 at `v`, the leader `gap` ahead (axle to axle) at `lateral` across
    /// the road on `speed` and `heading`, and `traffic`.
    #[allow(clippy::too_many_arguments)] // one scene from its parts
    fn scene(&self, name: ScenarioName, vehicle: &VehicleParams, road: &RoadParams, v: f64, gap: f64, lateral: f64, speed: SpeedProfile, heading: HeadingProfile, traffic: Vec<TrafficCar>) -> Scenario {
        let y0 = road.lane_center(0);
        Scenario {
            name,
            leader: LeaderModel::Scripted(LeaderPath { speed, heading }),
            leader_start: LeaderState { x: vehicle.lf + gap + vehicle.lr, y: lateral, ..Default::default() },
            leader_lateral: lateral,
            follower_start: VehicleState { y: y0, vx: v, ..Default::default() },
            duration: self.duration,
            edges: road.edges(),
            traffic,
        }
    }
}

fn constant(v: f64) -> Result<SpeedProfile> {
    SpeedProfile::new(vec![(0.0, v)])
}

fn two_lanes(road: &RoadParams, name: ScenarioName) -> Result<()> {
    if road.lanes < 2 {
        return Err(inconsistent("road", "lanes", format!("{} needs at least 2 lanes", name.as_str())));
    }
    Ok(())
}

/// A range error with the reason the range has.
fn with_reason(e: crate::error::Error, reason: &str) -> crate::error::Error {
    match e {
        crate::error::Error::OutOfRange { field, value, allowed } => crate::error::Error::OutOfRange { field, value, allowed: format!("{allowed} ({reason})") },
        e => e,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::spacing::SpacingPolicy;

    fn build(name: ScenarioName, p: ProtocolParams) -> Result<Scenario> {
        let s = SpacingPolicy::default();
        p.scenario(name, &VehicleParams::default(), &RoadParams::default(), |v| s.desired_gap(v))
    }

    fn bumper_gap(sc: &Scenario) -> f64 {
        let v = VehicleParams::default();
        sc.leader_start.x - v.lr - REAR_OVERHANG - (sc.follower_start.x + v.lf + FRONT_OVERHANG)
    }

    #[test]
    fn ccr_tests_start_at_their_time_to_collision() {
        let sc = build(ScenarioName::Ccrs, ProtocolParams { speed: Some(72.0), ..Default::default() }).unwrap();
        assert!((bumper_gap(&sc) - 20.0 * 4.0).abs() < 1e-9);
        assert_eq!(sc.leader.initial_speed(), 0.0);
        assert_eq!(sc.follower_start.vx, 20.0);
        let sc = build(ScenarioName::Ccrm, ProtocolParams { speed: Some(56.0), overlap: -0.5, ..Default::default() }).unwrap();
        assert!((bumper_gap(&sc) - 36.0 / 3.6 * 4.0).abs() < 1e-9);
        assert!((sc.leader_lateral + 0.9).abs() < 1e-12, "half the width to the right");
        let sc = build(ScenarioName::Ccrb, ProtocolParams { gap: Some(40.0), decel: Some(6.0), ..Default::default() }).unwrap();
        assert!((bumper_gap(&sc) - 40.0).abs() < 1e-9);
        let path = sc.leader.scripted().unwrap();
        assert!((path.speed.at(2.5).1 + 6.0).abs() < 1e-12 && path.speed.at(10.0).0 == 0.0);
    }

    #[test]
    fn the_cut_in_car_is_at_its_gap_when_it_moves_in() {
        let p = ProtocolParams { speed: Some(90.0), target_speed: Some(72.0), gap: Some(12.0), ..Default::default() };
        let sc = build(ScenarioName::CutIn, p).unwrap();
        let v = VehicleParams::default();
        let car = &sc.traffic[0];
        // Halfway through the lane change (3.5 s), the path's own advance along X.
        let at_cross = car.start.x + car.path.heading.advance_along(20.0 * 3.5);
        let follower_front = 25.0 * 3.5 + v.lf + FRONT_OVERHANG;
        assert!((at_cross - v.lr - REAR_OVERHANG - follower_front - 12.0).abs() < 1e-9);
        assert_eq!(car.path.heading.steps()[0].start, 40.0);
        // A lane change of 3.5 m over 60 m falls short of its length along X by centimetres.
        let short = 70.0 - car.path.heading.advance_along(70.0);
        assert!(short > 0.01 && short < 0.3, "{short}");
        assert_eq!(car.lateral, 3.5);
    }

    #[test]
    fn protocol_ranges_name_the_field() {
        let msg = |name, p| build(name, p).unwrap_err().to_string();
        let m = msg(ScenarioName::Ccrs, ProtocolParams { speed: Some(90.0), ..Default::default() });
        assert!(m.contains("protocol.speed = 90") && m.contains("[10, 80]"), "{m}");
        let m = msg(ScenarioName::Ccrm, ProtocolParams { target_speed: Some(30.0), ..Default::default() });
        assert!(m.contains("protocol.target_speed = 30") && m.contains("[20, 20]"), "{m}");
        let m = msg(ScenarioName::Ccrb, ProtocolParams { decel: Some(8.0), ..Default::default() });
        assert!(m.contains("protocol.decel = 8") && m.contains("[2, 6]"), "{m}");
        let m = msg(ScenarioName::Ccrs, ProtocolParams { overlap: 0.2, ..Default::default() });
        assert!(m.contains("protocol.overlap = 0.2") && m.contains("[0.5, 1]"), "{m}");
        let m = msg(ScenarioName::CutIn, ProtocolParams { gap: Some(-1.0), ..Default::default() });
        assert!(m.contains("protocol.gap = -1") && m.contains("overlap the follower"), "{m}");
        let m = msg(ScenarioName::CutIn, ProtocolParams { gap: Some(200.0), ..Default::default() });
        assert!(m.contains("protocol.gap = 200") && m.contains("car in front"), "{m}");
        let m = msg(ScenarioName::CutOut, ProtocolParams { gap: Some(-30.0), ..Default::default() });
        assert!(m.contains("protocol.gap = -30") && m.contains("revealed car behind"), "{m}");
        let m = msg(ScenarioName::CutOut, ProtocolParams { target_speed: Some(80.0), ..Default::default() });
        assert!(m.contains("protocol.target_speed = 80") && m.contains("[0, 80)"), "{m}");
    }
}
