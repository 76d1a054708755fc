//! Scenarios: the paper's two maneuvers (sec. V, as fixed by MODEL.md) and a seeded generator
//! of leader behaviour.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Interval, Result, check, inconsistent, join};
use crate::randomize::unit;
use crate::tire::{Adhesion, Surface, TireModel};
use crate::leader::{HeadingProfile, HeadingStep, LeaderModel, LeaderPath, LeaderState, SpeedProfile, StepKind};
use crate::spacing::SpacingPolicy;
use crate::vehicle::{GRAVITY, VehicleParams, VehicleState};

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
    /// Surface preset: peak friction and Magic Formula shape ([`crate::tire`]).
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
        Adhesion::new(self.surface, self.friction)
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

/// Which scenario to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScenarioName {
    /// The paper's lane change (20 s).
    #[default]
    #[serde(alias = "lane-change")]
    LaneChange,
    /// The paper's stop and go (80 s).
    #[serde(alias = "stop-and-go")]
    StopAndGo,
    /// A seeded random leader behaviour within [`RandomScenarioParams`].
    Random,
    /// A recorded trajectory (of the env's trajectory set, [`crate::trajectory`]).
    Trajectory,
    /// A straight road and a leader whose speed excites a platoon ([`ExcitationParams`]): for
    /// string stability.
    Excitation,
}

impl ScenarioName {
    /// Every name, as accepted in configurations.
    pub const ALL: [&'static str; 5] = ["lane_change", "stop_and_go", "random", "trajectory", "excitation"];

    /// Parses a name (`lane_change` or `lane-change`, ...).
    pub fn parse(name: &str) -> Result<Self> {
        match name.replace('-', "_").as_str() {
            "lane_change" => Ok(Self::LaneChange),
            "stop_and_go" => Ok(Self::StopAndGo),
            "random" => Ok(Self::Random),
            "trajectory" => Ok(Self::Trajectory),
            "excitation" => Ok(Self::Excitation),
            _ => Err(inconsistent("", "scenario", format!("unknown scenario {name:?}; allowed: {}", Self::ALL.join(", ")))),
        }
    }
}

/// How the excitation scenario's leader drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ExcitationKind {
    /// Speed `speed + amplitude sin(2 pi frequency t)`: the frequency response of a platoon.
    #[default]
    Sine,
    /// A brake pulse: `decel` down by `delta`, 5 s there, back up at 1 m/s^2.
    Brake,
    /// The paper's stop-and-go speed profile on a straight road.
    StopAndGo,
    /// A seeded random speed profile (the random scenario's, within `random`), straight.
    Random,
}

/// The excitation scenario: a straight road, the leader in the right lane cruising at `speed`
/// for `settle` seconds, then the excitation; the first follower starts behind it at its desired
/// gap and speed, so that a platoon starts at rest in its own frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExcitationParams {
    /// What the leader does.
    pub kind: ExcitationKind,
    /// Cruise speed [m/s].
    pub speed: f64,
    /// Sine: frequency [Hz].
    pub frequency: f64,
    /// Sine: speed amplitude [m/s].
    pub amplitude: f64,
    /// Brake: deceleration [m/s^2].
    pub decel: f64,
    /// Brake: speed drop [m/s].
    pub delta: f64,
    /// Cruise before the excitation [s].
    pub settle: f64,
    /// Episode length [s] (stop and go: the paper's 80 s after `settle`).
    pub duration: f64,
}

impl Default for ExcitationParams {
    fn default() -> Self {
        Self { kind: ExcitationKind::Sine, speed: 20.0, frequency: 0.1, amplitude: 1.0, decel: 3.0, delta: 8.0, settle: 10.0, duration: 120.0 }
    }
}

impl ExcitationParams {
    /// Checks the fields.
    pub fn validate(&self, p: &str) -> Result<()> {
        check(p, "speed", self.speed, Interval::closed(0.0, 50.0))?;
        check(p, "frequency", self.frequency, Interval::closed(0.001, 5.0))?;
        check(p, "amplitude", self.amplitude, Interval::closed(0.0, self.speed.max(0.0)))?;
        check(p, "decel", self.decel, Interval::open_closed(0.0, 10.0))?;
        check(p, "delta", self.delta, Interval::closed(0.0, self.speed.max(0.0)))?;
        check(p, "settle", self.settle, Interval::closed(0.0, 600.0))?;
        check(p, "duration", self.duration, Interval::closed(1.0, 3600.0))
    }

    /// The leader's speed knots.
    fn knots(&self, random: &RandomScenarioParams, seed: u64) -> Result<Vec<(f64, f64)>> {
        let (v, t0) = (self.speed, self.settle);
        Ok(match self.kind {
            ExcitationKind::Sine => {
                let dt = (0.025 / self.frequency).min(0.05);
                let n = ((self.duration - t0).max(0.0) / dt).ceil() as usize;
                let mut k = vec![(0.0, v)];
                k.extend((0..=n).map(|j| {
                    let t = t0 + j as f64 * dt;
                    (t, v + self.amplitude * (std::f64::consts::TAU * self.frequency * (t - t0)).sin())
                }));
                k.dedup_by(|b, a| b.0 <= a.0);
                k
            }
            ExcitationKind::Brake => {
                let (low, t1) = (v - self.delta, t0 + self.delta / self.decel);
                vec![(0.0, v), (t0, v), (t1, low), (t1 + 5.0, low), (t1 + 5.0 + self.delta, v)]
            }
            ExcitationKind::StopAndGo => {
                let kmh = [(0.0, 36.0), (10.0, 60.0), (14.0, 60.0), (22.33, 0.0), (40.0, 0.0), (50.0, 60.0), (60.0, 60.0), (64.0, 35.0), (66.0, 36.0), (80.0, 36.0)];
                let mut k = vec![(0.0, 10.0)];
                k.extend(kmh.iter().map(|&(t, s)| (t0 + t, s / 3.6)).filter(|&(t, _)| t > 0.0));
                k
            }
            ExcitationKind::Random => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let p = RandomScenarioParams { duration: self.duration, initial_speed: (v, v), ..*random };
                Gen { rng: &mut rng }.speed_profile(&p)?.knots().to_vec()
            }
        })
    }
}

/// Bounds of the random scenario generator. Every draw lies within them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RandomScenarioParams {
    /// Episode length [s].
    pub duration: f64,
    /// Leader's initial speed range [m/s].
    pub initial_speed: (f64, f64),
    /// Range of the leader's cruise speeds after speed changes [m/s].
    pub speed: (f64, f64),
    /// Follower's initial speed minus the leader's [m/s].
    pub speed_offset: (f64, f64),
    /// Initial gap range (S to Q) [m].
    pub initial_gap: (f64, f64),
    /// Largest initial offset of the follower from its lane centre [m].
    pub lateral_jitter: f64,
    /// Largest initial heading error of the follower [rad].
    pub heading_jitter: f64,
    /// Probability that the follower starts in another lane than the leader.
    pub other_lane_probability: f64,
    /// Acceleration range of ordinary speed changes [m/s^2].
    pub accel: (f64, f64),
    /// Deceleration range of ordinary speed changes [m/s^2].
    pub decel: (f64, f64),
    /// Deceleration range of hard braking to standstill [m/s^2].
    pub hard_brake: (f64, f64),
    /// Standstill duration after hard braking [s].
    pub standstill: (f64, f64),
    /// Cruise duration between speed events [s].
    pub cruise: (f64, f64),
    /// Weights of the speed events: cruise, speed change, hard brake to standstill.
    pub speed_event_weights: (f64, f64, f64),
    /// Distance between path events [m].
    pub path_gap: (f64, f64),
    /// Weights of the path events: straight, lane change, curve.
    pub path_event_weights: (f64, f64, f64),
    /// Lane-change length range [m] (lengthened, within range, to respect `lateral_accel_max`).
    pub lane_change_length: (f64, f64),
    /// Curve length range [m].
    pub curve_length: (f64, f64),
    /// Largest heading change of one curve [rad].
    pub curve_heading_max: f64,
    /// Largest lateral acceleration of the leader on curves and lane changes [m/s^2].
    pub lateral_accel_max: f64,
}

impl Default for RandomScenarioParams {
    fn default() -> Self {
        Self {
            duration: 60.0,
            initial_speed: (8.0, 28.0),
            speed: (5.0, 30.0),
            speed_offset: (-4.0, 4.0),
            initial_gap: (15.0, 50.0),
            lateral_jitter: 0.5,
            heading_jitter: 0.02,
            other_lane_probability: 0.3,
            accel: (0.5, 1.5),
            decel: (0.5, 2.0),
            hard_brake: (3.0, 5.0),
            standstill: (1.0, 8.0),
            cruise: (2.0, 10.0),
            speed_event_weights: (0.4, 0.45, 0.15),
            path_gap: (30.0, 200.0),
            path_event_weights: (0.3, 0.4, 0.3),
            lane_change_length: (60.0, 200.0),
            curve_length: (50.0, 300.0),
            curve_heading_max: 0.5,
            lateral_accel_max: 2.0,
        }
    }
}

fn check_range(prefix: &str, name: &str, (lo, hi): (f64, f64), allowed: Interval) -> Result<()> {
    check(prefix, &format!("{name}[0]"), lo, allowed)?;
    check(prefix, &format!("{name}[1]"), hi, allowed)?;
    if lo > hi {
        return Err(inconsistent(prefix, name, format!("lower bound {lo} exceeds upper bound {hi}")));
    }
    Ok(())
}

fn check_weights(prefix: &str, name: &str, w: (f64, f64, f64)) -> Result<()> {
    for (i, v) in [w.0, w.1, w.2].into_iter().enumerate() {
        check(prefix, &format!("{name}[{i}]"), v, Interval::closed(0.0, 1e3))?;
    }
    if w.0 + w.1 + w.2 <= 0.0 {
        return Err(inconsistent(prefix, name, "weights must not all be zero"));
    }
    Ok(())
}

/// Fractions of the road's grip `mu g` the random leader uses on a friction-limited road: hard
/// braking, ordinary decelerations, and accelerations and cornering.
pub const GRIP_USE: (f64, f64, f64) = (0.9, 0.7, 0.5);

impl RandomScenarioParams {
    /// The bounds capped to a leader driving on a road of grip `grip` = `mu g` [m/s^2]
    /// ([`GRIP_USE`]).
    pub fn within_grip(&self, grip: f64) -> Self {
        let cap = |(lo, hi): (f64, f64), c: f64| (lo.min(c), hi.min(c));
        let (hard, ordinary, gentle) = (GRIP_USE.0 * grip, GRIP_USE.1 * grip, GRIP_USE.2 * grip);
        Self {
            hard_brake: cap(self.hard_brake, hard),
            decel: cap(self.decel, ordinary),
            accel: cap(self.accel, gentle),
            lateral_accel_max: self.lateral_accel_max.min(gentle),
            ..*self
        }
    }

    /// Checks every bound.
    pub fn validate(&self, p: &str) -> Result<()> {
        check(p, "duration", self.duration, Interval::closed(1.0, 3600.0))?;
        check_range(p, "initial_speed", self.initial_speed, Interval::closed(0.0, 50.0))?;
        check_range(p, "speed", self.speed, Interval::closed(0.5, 50.0))?;
        check_range(p, "speed_offset", self.speed_offset, Interval::closed(-20.0, 20.0))?;
        check_range(p, "initial_gap", self.initial_gap, Interval::closed(1.0, 300.0))?;
        check(p, "lateral_jitter", self.lateral_jitter, Interval::closed(0.0, 2.0))?;
        check(p, "heading_jitter", self.heading_jitter, Interval::closed(0.0, 0.5))?;
        check(p, "other_lane_probability", self.other_lane_probability, Interval::closed(0.0, 1.0))?;
        check_range(p, "accel", self.accel, Interval::closed(0.05, 5.0))?;
        check_range(p, "decel", self.decel, Interval::closed(0.05, 10.0))?;
        check_range(p, "hard_brake", self.hard_brake, Interval::closed(0.05, 10.0))?;
        check_range(p, "standstill", self.standstill, Interval::closed(0.0, 600.0))?;
        check_range(p, "cruise", self.cruise, Interval::closed(0.1, 600.0))?;
        check_weights(p, "speed_event_weights", self.speed_event_weights)?;
        check_range(p, "path_gap", self.path_gap, Interval::closed(1.0, 1e4))?;
        check_weights(p, "path_event_weights", self.path_event_weights)?;
        check_range(p, "lane_change_length", self.lane_change_length, Interval::closed(20.0, 1e4))?;
        check_range(p, "curve_length", self.curve_length, Interval::closed(5.0, 1e4))?;
        check(p, "curve_heading_max", self.curve_heading_max, Interval::closed(0.0, 1.5))?;
        check(p, "lateral_accel_max", self.lateral_accel_max, Interval::open_closed(0.0, 10.0))
    }
}

/// Everything that defines one episode: the leader's script and both cars' start.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scenario {
    /// Which generator made it.
    pub name: ScenarioName,
    /// The leader: a scripted path or a recorded trajectory.
    pub leader: LeaderModel,
    /// The leader's initial state (scripted leaders start with heading 0).
    pub leader_start: LeaderState,
    /// Lateral position of the leader's start across the road [m] (a lane centre).
    pub leader_lateral: f64,
    /// The follower's initial state.
    pub follower_start: VehicleState,
    /// Episode length [s].
    pub duration: f64,
    /// The drivable extent `(right, left)` across the road [m], in the reference of
    /// [`crate::sim::Truth::road_lateral`]: beyond it the follower has left the road.
    pub edges: (f64, f64),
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

impl Scenario {
    /// The road from `behind` metres behind the leader to `ahead` metres ahead of it, for a
    /// leader that has travelled `s` metres (on `road`'s lanes for scripted leaders); from the
    /// scenario's own geometry, whatever was drawn before.
    /// Without lanes, a recorded leader's road is the corridor of half-width `corridor`.
    pub fn road_outline(&self, road: &RoadParams, corridor: f64, s: f64, behind: f64, ahead: f64) -> RoadOutline {
        match &self.leader {
            LeaderModel::Scripted(p) => {
                let centre = p.road_centre(&self.leader_start, self.leader_lateral, s - behind, s + ahead, 2.0);
                RoadOutline { centre, lines: RoadOutline::lane_lines(road.lanes, road.lane_width) }
            }
            LeaderModel::Recorded(r) => r.road_outline(s, behind, ahead, corridor),
        }
    }
}

/// X of the leader's CG for a follower CG at `xs` and a gap (S to Q) of `gap`, both heading 0.
fn leader_x(xs: f64, gap: f64, v: &VehicleParams) -> f64 {
    xs + v.lf + gap + v.lr
}

impl Scenario {
    /// Builds scenario `name`; `seed` matters only for [`ScenarioName::Random`].
    pub fn build(name: ScenarioName, vehicle: &VehicleParams, road: &RoadParams, random: &RandomScenarioParams, seed: u64) -> Result<Self> {
        match name {
            ScenarioName::LaneChange => Self::lane_change(vehicle, road),
            ScenarioName::StopAndGo => Self::stop_and_go(vehicle, road),
            ScenarioName::Random => Self::random(vehicle, road, random, seed),
            ScenarioName::Trajectory => Err(inconsistent("", "scenario", "\"trajectory\" needs a trajectory set: make the env with trajectory={\"file\": PATH}")),
            ScenarioName::Excitation => Self::excitation(vehicle, road, &ExcitationParams::default(), random, &SpacingPolicy::default(), seed),
        }
    }

    /// Lane change, 20 s: both cars in the right lane 20 m apart at 16.66 m/s; at t = 0 the
    /// leader moves one lane left along a smooth path over 120 m at constant speed.
    pub fn lane_change(vehicle: &VehicleParams, road: &RoadParams) -> Result<Self> {
        if road.lanes < 2 {
            return Err(inconsistent("road", "lanes", "the lane change needs at least 2 lanes"));
        }
        let v = 16.66;
        let steps = HeadingProfile::lane_change(0.0, 120.0, road.lane_width)?;
        Ok(Self {
            name: ScenarioName::LaneChange,
            leader: LeaderModel::Scripted(LeaderPath { speed: SpeedProfile::new(vec![(0.0, v)])?, heading: HeadingProfile::new(steps.to_vec())? }),
            leader_start: LeaderState { x: leader_x(0.0, 20.0, vehicle), ..Default::default() },
            leader_lateral: road.lane_center(0),
            follower_start: VehicleState { vx: v, ..Default::default() },
            duration: 20.0,
            edges: road.edges(),
        })
    }

    /// Stop and go, 80 s: leader in the right lane at 36 km/h, follower in the left lane at
    /// 60 km/h, 27.5 m behind. The leader's speed follows the paper's profile (stops from
    /// 22.33 s to 40 s) and its heading turns 0.1 rad between 60 m and 90 m of travel.
    pub fn stop_and_go(vehicle: &VehicleParams, road: &RoadParams) -> Result<Self> {
        if road.lanes < 2 {
            return Err(inconsistent("road", "lanes", "stop and go needs at least 2 lanes"));
        }
        let kmh = [(0.0, 36.0), (10.0, 60.0), (14.0, 60.0), (22.33, 0.0), (40.0, 0.0), (50.0, 60.0), (60.0, 60.0), (64.0, 35.0), (66.0, 36.0), (80.0, 36.0)];
        let turn = HeadingStep { start: 60.0, length: 30.0, delta: 0.1, kind: StepKind::Curve };
        Ok(Self {
            name: ScenarioName::StopAndGo,
            leader: LeaderModel::Scripted(LeaderPath {
                speed: SpeedProfile::new(kmh.iter().map(|&(t, v)| (t, v / 3.6)).collect())?,
                heading: HeadingProfile::new(vec![turn])?,
            }),
            leader_start: LeaderState { x: leader_x(0.0, 27.5, vehicle), ..Default::default() },
            leader_lateral: road.lane_center(0),
            follower_start: VehicleState { y: road.lane_center(1), vx: 60.0 / 3.6, ..Default::default() },
            duration: 80.0,
            edges: road.edges(),
        })
    }

    /// A random leader behaviour within `p`, fixed by `seed` (bit for bit). On a road whose
    /// friction the tires feel (`vehicle.tire_model` not linear), the leader, a car on the same
    /// road, stays within its grip ([`RandomScenarioParams::within_grip`]).
    pub fn random(vehicle: &VehicleParams, road: &RoadParams, p: &RandomScenarioParams, seed: u64) -> Result<Self> {
        p.validate("random")?;
        let limited;
        let p = if vehicle.tire_model == TireModel::Linear {
            p
        } else {
            limited = p.within_grip(road.adhesion().mu * GRAVITY);
            &limited
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut draw = Gen { rng: &mut rng };
        let speed = draw.speed_profile(p)?;
        let lead_lane = draw.index(road.lanes);
        let heading = draw.heading_profile(p, road, &speed, lead_lane)?;
        let v0 = speed.at(0.0).0;
        let follower_lane = if road.lanes > 1 && draw.uniform((0.0, 1.0)) < p.other_lane_probability {
            // Any other lane, uniformly.
            let k = draw.index(road.lanes - 1);
            if k >= lead_lane { k + 1 } else { k }
        } else {
            lead_lane
        };
        let jitter = draw.uniform((-p.lateral_jitter, p.lateral_jitter));
        let psi = draw.uniform((-p.heading_jitter, p.heading_jitter));
        let vx = (v0 + draw.uniform(p.speed_offset)).max(0.0);
        let gap = draw.uniform(p.initial_gap);
        let lateral = road.lane_center(lead_lane);
        Ok(Self {
            name: ScenarioName::Random,
            leader: LeaderModel::Scripted(LeaderPath { speed, heading }),
            leader_start: LeaderState { x: leader_x(0.0, gap, vehicle), y: lateral, ..Default::default() },
            leader_lateral: lateral,
            follower_start: VehicleState { y: road.lane_center(follower_lane) + jitter, psi, vx, ..Default::default() },
            duration: p.duration,
            edges: road.edges(),
        })
    }

    /// The excitation scenario ([`ExcitationParams`]): the first follower at the desired gap of
    /// `spacing` behind the leader, both at its initial speed, in the right lane.
    pub fn excitation(vehicle: &VehicleParams, road: &RoadParams, p: &ExcitationParams, random: &RandomScenarioParams, spacing: &SpacingPolicy, seed: u64) -> Result<Self> {
        p.validate("excitation")?;
        let speed = SpeedProfile::new(p.knots(random, seed)?)?;
        let v0 = speed.at(0.0).0;
        let duration = if p.kind == ExcitationKind::StopAndGo { p.settle + 80.0 } else { p.duration };
        Ok(Self {
            name: ScenarioName::Excitation,
            leader: LeaderModel::Scripted(LeaderPath { speed, heading: HeadingProfile::straight() }),
            leader_start: LeaderState { x: leader_x(0.0, spacing.desired_gap(v0), vehicle), ..Default::default() },
            leader_lateral: road.lane_center(0),
            follower_start: VehicleState { vx: v0, ..Default::default() },
            duration,
            edges: road.edges(),
        })
    }

    /// Checks the scenario's own data (for user-made scenarios).
    pub fn validate(&self, prefix: &str) -> Result<()> {
        self.leader.validate(&join(prefix, "leader"))?;
        check(prefix, "duration", self.duration, Interval::closed(0.01, 1e5))?;
        let f = &self.follower_start;
        check(prefix, "follower_start.vx", f.vx, Interval::closed(0.0, 100.0))?;
        for (n, v) in [("x", f.x), ("y", f.y), ("psi", f.psi), ("vy", f.vy), ("r", f.r)] {
            check(prefix, &format!("follower_start.{n}"), v, Interval::FINITE)?;
        }
        Ok(())
    }
}

/// The random generator's draws.
struct Gen<'a> {
    rng: &'a mut ChaCha8Rng,
}

impl Gen<'_> {
    fn unit(&mut self) -> f64 {
        unit(self.rng)
    }
    fn uniform(&mut self, (lo, hi): (f64, f64)) -> f64 {
        lo + (hi - lo) * self.unit()
    }
    fn index(&mut self, n: u32) -> u32 {
        ((self.unit() * n as f64) as u32).min(n - 1)
    }
    fn choose(&mut self, w: (f64, f64, f64)) -> usize {
        let x = self.unit() * (w.0 + w.1 + w.2);
        if x < w.0 { 0 } else if x < w.0 + w.1 { 1 } else { 2 }
    }

    /// Speed knots: cruises, speed changes and hard stops, until the duration is covered.
    fn speed_profile(&mut self, p: &RandomScenarioParams) -> Result<SpeedProfile> {
        let mut t = 0.0;
        let mut v = self.uniform(p.initial_speed);
        let mut knots = vec![(0.0, v)];
        while t < p.duration {
            match self.choose(p.speed_event_weights) {
                0 => t += self.uniform(p.cruise),
                1 => {
                    let target = self.uniform(p.speed);
                    let rate = if target > v { self.uniform(p.accel) } else { self.uniform(p.decel) };
                    t += ((target - v).abs() / rate).max(0.1);
                    v = target;
                }
                _ => {
                    if v > 0.0 {
                        t += v / self.uniform(p.hard_brake);
                        v = 0.0;
                        knots.push((t, v));
                    }
                    t += self.uniform(p.standstill).max(0.1);
                    knots.push((t, v));
                    let target = self.uniform(p.speed);
                    t += target / self.uniform(p.accel);
                    v = target;
                }
            }
            knots.push((t, v));
        }
        SpeedProfile::new(knots)
    }

    /// Heading steps placed along the distance the leader covers: lane changes within the
    /// road and curves, each mild enough for `lateral_accel_max` at the speed it is driven.
    fn heading_profile(&mut self, p: &RandomScenarioParams, road: &RoadParams, speed: &SpeedProfile, mut lane: u32) -> Result<HeadingProfile> {
        let table = DistanceTable::new(speed, p.duration);
        let mut steps = Vec::new();
        let mut s = self.uniform(p.path_gap);
        while s < table.total() {
            let kind = self.choose(p.path_event_weights);
            let mut advance = 0.0;
            if kind == 1 && road.lanes > 1 {
                let left = lane == 0 || (lane + 1 < road.lanes && self.unit() < 0.5);
                let offset = if left { road.lane_width } else { -road.lane_width };
                let len0 = self.uniform(p.lane_change_length);
                // Peak curvature of the two-step bump is about 8|offset|/L^2 (A ~ 2|offset|/L).
                let v = table.max_speed(s, s + p.lane_change_length.1);
                let need = v * (8.0 * offset.abs() / p.lateral_accel_max).sqrt();
                let len = len0.max(need);
                if len <= p.lane_change_length.1 {
                    steps.extend(HeadingProfile::lane_change(s, len, offset)?);
                    lane = if left { lane + 1 } else { lane - 1 };
                    advance = len;
                }
            } else if kind == 2 && p.curve_heading_max > 0.0 {
                let len = self.uniform(p.curve_length);
                let v = table.max_speed(s, s + len).max(1.0);
                // Peak curvature of a cycloidal step is 2|delta|/L.
                let cap = (p.lateral_accel_max * len / (2.0 * v * v)).min(p.curve_heading_max);
                let delta = self.uniform((-cap, cap));
                steps.push(HeadingStep { start: s, length: len, delta, kind: StepKind::Curve });
                advance = len;
            }
            s += advance + self.uniform(p.path_gap);
        }
        HeadingProfile::new(steps)
    }
}

/// Travelled distance at each speed knot, to map distance back to time and speed.
struct DistanceTable {
    /// `(t, v, s)` at each knot, then at the end of the episode.
    rows: Vec<(f64, f64, f64)>,
}

impl DistanceTable {
    fn new(speed: &SpeedProfile, duration: f64) -> Self {
        let mut rows = Vec::with_capacity(speed.knots().len() + 1);
        let mut s = 0.0;
        let (mut tp, mut vp) = (0.0, speed.at(0.0).0);
        for &(t, v) in speed.knots().iter().chain(std::iter::once(&(duration, speed.at(duration).0))) {
            if t < tp {
                continue;
            }
            s += 0.5 * (vp + v) * (t - tp);
            rows.push((t, v, s));
            (tp, vp) = (t, v);
        }
        Self { rows }
    }

    fn total(&self) -> f64 {
        self.rows.last().map_or(0.0, |r| r.2)
    }

    /// Largest speed while the travelled distance lies in `[s0, s1]` (speed is monotone
    /// between knots, so the knots bracketing the stretch bound it).
    fn max_speed(&self, s0: f64, s1: f64) -> f64 {
        let r = &self.rows;
        let first = r.partition_point(|row| row.2 < s0).saturating_sub(1);
        let last = r.partition_point(|row| row.2 <= s1).min(r.len() - 1);
        r[first..=last].iter().map(|row| row.1).fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn build(name: ScenarioName, seed: u64) -> Scenario {
        Scenario::build(name, &VehicleParams::default(), &RoadParams::default(), &RandomScenarioParams::default(), seed).unwrap()
    }

    #[test]
    fn names_parse_with_either_separator() {
        assert_eq!(ScenarioName::parse("stop-and-go").unwrap(), ScenarioName::StopAndGo);
        assert_eq!(ScenarioName::parse("lane_change").unwrap(), ScenarioName::LaneChange);
        let msg = ScenarioName::parse("highway").unwrap_err().to_string();
        assert!(msg.contains("\"highway\"") && msg.contains("lane_change, stop_and_go, random"), "{msg}");
    }

    #[test]
    fn paper_maneuvers_start_as_printed() {
        let lc = build(ScenarioName::LaneChange, 0);
        assert_eq!(lc.duration, 20.0);
        assert_eq!(lc.leader.scripted().unwrap().speed.at(5.0).0, 16.66);
        let sg = build(ScenarioName::StopAndGo, 0);
        assert_eq!(sg.duration, 80.0);
        assert!((sg.leader.scripted().unwrap().speed.at(0.0).0 - 10.0).abs() < 1e-12);
        assert!((sg.leader.scripted().unwrap().speed.at(30.0).0).abs() < 1e-12, "leader stands at 30 s");
        assert!((sg.leader.scripted().unwrap().speed.at(55.0).0 - 60.0 / 3.6).abs() < 1e-12);
        assert!((sg.leader.scripted().unwrap().heading.at(100.0).psi - 0.1).abs() < 1e-15);
        assert_eq!(sg.follower_start.y, 3.5);
    }

    #[test]
    fn random_is_deterministic_per_seed_and_varies_across_seeds() {
        let a = build(ScenarioName::Random, 7);
        assert_eq!(a, build(ScenarioName::Random, 7));
        assert_ne!(a, build(ScenarioName::Random, 8));
    }

    #[test]
    fn random_draws_stay_within_bounds() {
        let p = RandomScenarioParams::default();
        let road = RoadParams::default();
        let mut saw_stop = false;
        let mut saw_lane_change = false;
        let mut saw_curve = false;
        for seed in 0..300 {
            let sc = build(ScenarioName::Random, seed);
            let v0 = sc.leader.scripted().unwrap().speed.at(0.0).0;
            assert!(v0 >= p.initial_speed.0 && v0 <= p.initial_speed.1);
            let gap = sc.leader_start.x - sc.follower_start.x - 2.7;
            assert!(gap >= p.initial_gap.0 - 1e-9 && gap <= p.initial_gap.1 + 1e-9);
            for &(_, v) in sc.leader.scripted().unwrap().speed.knots() {
                assert!(v == 0.0 || (v >= p.speed.0.min(p.initial_speed.0) && v <= p.speed.1.max(p.initial_speed.1)));
                saw_stop |= v == 0.0;
            }
            // Curves are within bounds, and the leader never leaves the road's lanes.
            let mut lateral = sc.leader_lateral;
            let steps = sc.leader.scripted().unwrap().heading.steps();
            for st in steps.iter().filter(|s| s.kind == StepKind::Curve) {
                saw_curve = true;
                assert!(st.delta.abs() <= p.curve_heading_max);
            }
            let changes: Vec<_> = steps.iter().filter(|s| s.kind == StepKind::LaneChange).collect();
            for c in changes.chunks(2) {
                saw_lane_change = true;
                assert_eq!(c[0].delta, -c[1].delta, "a lane change ends parallel to the road");
                lateral += road.lane_width * c[0].delta.signum();
                assert!(lateral >= -1e-9 && lateral <= road.lane_center(road.lanes - 1) + 1e-9);
            }
        }
        assert!(saw_stop && saw_lane_change && saw_curve);
    }

    #[test]
    fn on_ice_the_random_leader_stays_within_its_grip() {
        let vehicle = VehicleParams { tire_model: TireModel::Pacejka, ..Default::default() };
        let road = RoadParams { surface: Surface::Ice, ..Default::default() };
        let p = RandomScenarioParams::default();
        let grip = 0.1 * GRAVITY;
        for seed in 0..100 {
            let sc = Scenario::random(&vehicle, &road, &p, seed).unwrap();
            let k = sc.leader.scripted().unwrap().speed.knots();
            for w in k.windows(2) {
                let a = (w[1].1 - w[0].1) / (w[1].0 - w[0].0);
                assert!(a >= -0.9 * grip - 1e-9 && a <= 0.5 * grip + 1e-9, "seed {seed}: {a}");
            }
        }
    }

    #[test]
    fn invalid_bounds_name_the_field() {
        let p = RandomScenarioParams { initial_gap: (50.0, 10.0), ..Default::default() };
        let msg = Scenario::random(&VehicleParams::default(), &RoadParams::default(), &p, 0).unwrap_err().to_string();
        assert!(msg.contains("random.initial_gap") && msg.contains("exceeds"), "{msg}");
        let p = RandomScenarioParams { duration: f64::INFINITY, ..Default::default() };
        assert!(p.validate("random").unwrap_err().to_string().contains("random.duration = inf"));
    }
}
