//! Scenarios: the leader's script and both cars' start for one episode. The paper's two maneuvers
//! (sec. V, as fixed by MODEL.md), the seeded random generator ([`crate::leader::random`]), the
//! excitation of platoons ([`crate::leader::excitation`]) and recorded trajectories
//! ([`crate::leader::recorded`]).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Interval, Result, check, inconsistent, join};
use crate::leader::excitation::{ExcitationKind, ExcitationParams};
use crate::leader::random::{Gen, RandomScenarioParams};
use crate::leader::scripted::{HeadingProfile, HeadingStep, LeaderPath, SpeedProfile, StepKind};
use crate::leader::{LeaderModel, LeaderState};
use crate::model::tire::TireModel;
use crate::model::vehicle::{GRAVITY, VehicleParams, VehicleState};
use crate::road::{RoadOutline, RoadParams};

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
    /// A recorded trajectory (of the env's trajectory set, [`crate::leader::recorded`]).
    Trajectory,
    /// A straight road and a leader whose speed excites a platoon ([`ExcitationParams`]): for
    /// string stability.
    Excitation,
    /// Euro NCAP car-to-car rear, stationary target ([`crate::leader::protocol`]).
    Ccrs,
    /// Euro NCAP car-to-car rear, moving target (20 km/h).
    Ccrm,
    /// Euro NCAP car-to-car rear, braking target.
    Ccrb,
    /// A car from the next lane cuts in between the follower and the car in front.
    #[serde(alias = "cut-in")]
    CutIn,
    /// The car in front leaves the lane and reveals a slower or stopped car.
    #[serde(alias = "cut-out")]
    CutOut,
}

impl ScenarioName {
    /// Every name, as accepted in configurations.
    pub const ALL: [&'static str; 10] = ["lane_change", "stop_and_go", "random", "trajectory", "excitation", "ccrs", "ccrm", "ccrb", "cut_in", "cut_out"];

    const VARIANTS: [Self; 10] =
        [Self::LaneChange, Self::StopAndGo, Self::Random, Self::Trajectory, Self::Excitation, Self::Ccrs, Self::Ccrm, Self::Ccrb, Self::CutIn, Self::CutOut];

    /// Parses a name (`lane_change` or `lane-change`, ...).
    pub fn parse(name: &str) -> Result<Self> {
        let key = name.replace('-', "_");
        match Self::ALL.iter().position(|&n| n == key) {
            Some(i) => Ok(Self::VARIANTS[i]),
            None => Err(inconsistent("", "scenario", format!("unknown scenario {name:?}; allowed: {}", Self::ALL.join(", ")))),
        }
    }

    /// The name, as configurations spell it.
    pub fn as_str(self) -> &'static str {
        Self::ALL[Self::VARIANTS.iter().position(|&v| v == self).unwrap_or(0)]
    }

    /// Whether it is one of the protocol tests ([`crate::leader::protocol`]).
    pub fn is_protocol(self) -> bool {
        matches!(self, Self::Ccrs | Self::Ccrm | Self::Ccrb | Self::CutIn | Self::CutOut)
    }
}

/// Another car ahead of the follower: a kinematic car on a scripted path, like a scripted
/// leader, that the follower's sensors track when it becomes the nearest car in its path
/// ([`crate::sensing::target`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrafficCar {
    /// Its speed over time and heading over distance.
    pub path: LeaderPath,
    /// Its initial state (heading 0).
    pub start: LeaderState,
    /// Its position across the road at the start [m] (a lane centre, or offset from one).
    pub lateral: f64,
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
    /// Other cars ahead (scripted), besides the leader: the follower's target switches between
    /// them ([`crate::sensing::target`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub traffic: Vec<TrafficCar>,
}

impl Scenario {
    /// The road's curvature at station `s` along a scripted leader's road [1/m] (left turns
    /// positive; the lane changes' part of the path excluded), by a central difference over a
    /// metre; 0 for recorded leaders (their files' lanes are straight; a corridor's is not
    /// known).
    pub fn road_curvature(&self, s: f64) -> f64 {
        match &self.leader {
            LeaderModel::Scripted(p) => p.road_heading(s + 0.5) - p.road_heading(s - 0.5),
            LeaderModel::Recorded(_) => 0.0,
        }
    }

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
            ScenarioName::Excitation => Err(inconsistent("", "scenario", "\"excitation\" is built from its section (Scenario::excitation)")),
            n => Err(inconsistent("", "scenario", format!("{:?} is built from the protocol section (ProtocolParams::scenario)", n.as_str()))),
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
            traffic: Vec::new(),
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
            traffic: Vec::new(),
        })
    }

    /// A random leader behaviour within `p`, fixed by `seed` (bit for bit). On a road whose
    /// friction the tires feel (`vehicle.tire_model` not linear), the leader, a car on the same
    /// road, stays within its grip ([`RandomScenarioParams::within_grip`]).
    pub fn random(vehicle: &VehicleParams, road: &RoadParams, p: &RandomScenarioParams, seed: u64) -> Result<Self> {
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
            traffic: Vec::new(),
        })
    }

    /// The excitation scenario ([`ExcitationParams`]): the first follower `desired_gap(v)` behind
    /// the leader (the spacing policy's gap at their initial speed `v`), both at `v`, in the right
    /// lane.
    pub fn excitation(vehicle: &VehicleParams, road: &RoadParams, p: &ExcitationParams, random: &RandomScenarioParams, desired_gap: impl Fn(f64) -> f64, seed: u64) -> Result<Self> {
        let speed = SpeedProfile::new(p.knots(random, seed)?)?;
        let v0 = speed.at(0.0).0;
        let duration = if p.kind == ExcitationKind::StopAndGo { p.settle + 80.0 } else { p.duration };
        Ok(Self {
            name: ScenarioName::Excitation,
            leader: LeaderModel::Scripted(LeaderPath { speed, heading: HeadingProfile::straight() }),
            leader_start: LeaderState { x: leader_x(0.0, desired_gap(v0), vehicle), ..Default::default() },
            leader_lateral: road.lane_center(0),
            follower_start: VehicleState { vx: v0, ..Default::default() },
            duration,
            edges: road.edges(),
            traffic: Vec::new(),
        })
    }

    /// Checks the scenario's own data (for user-made scenarios).
    pub fn validate(&self, prefix: &str) -> Result<()> {
        self.leader.validate(&join(prefix, "leader"))?;
        check(prefix, "duration", self.duration, Interval::closed(0.01, 1e5))?;
        let f = &self.follower_start;
        check(prefix, "follower_start.vx", f.vx, Interval::closed(0.0, 100.0))?;
        for (n, v) in [("x", f.x), ("y", f.y), ("psi", f.psi), ("vy", f.vy), ("r", f.r)] {
            check(prefix, format_args!("follower_start.{n}"), v, Interval::FINITE)?;
        }
        if !self.traffic.is_empty() && self.leader.scripted().is_none() {
            return Err(inconsistent(prefix, "traffic", "other cars run beside a scripted leader only"));
        }
        for (k, car) in self.traffic.iter().enumerate() {
            let p = format!("{}.traffic[{k}]", if prefix.is_empty() { "scenario" } else { prefix });
            car.path.validate(&join(&p, "path"))?;
            for (n, v) in [("start.x", car.start.x), ("start.y", car.start.y), ("lateral", car.lateral)] {
                check(&p, n, v, Interval::FINITE)?;
            }
        }
        Ok(())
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
        let road = RoadParams { surface: crate::road::Surface::Ice, ..Default::default() };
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
        let msg = p.validate("random").unwrap_err().to_string();
        assert!(msg.contains("random.initial_gap") && msg.contains("exceeds"), "{msg}");
        let p = RandomScenarioParams { duration: f64::INFINITY, ..Default::default() };
        assert!(p.validate("random").unwrap_err().to_string().contains("random.duration = inf"));
    }
}
