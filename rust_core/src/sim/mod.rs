//! A leader and its followers (one for the pair, up to 64 in a platoon): each follower's plant
//! (RK4 in the global frame), sensors aimed at its predecessor, observers, actuators, and in a
//! CACC platoon the V2V link; advanced one control period at a time.
//!
//! Per physics step: every follower's RK4 step under its (actuated) command, the leader's step,
//! then every follower's sensors, observers and V2V on the new state of its predecessor.
//!
//! The state is batch-major: a [`Sim`] holds `L::LANES` envs, one per lane of the number type
//! `L` ([`crate::model::lanes`]; one env for `f64`), every follower a row of lanes (its plant,
//! observers, held readings, commands and actuator lags, its car's precomputed model) and the
//! leaders' states lanes too; what has no lane form (a leader's profiles or recording, sensors
//! with noise streams and delay lines, dead-time lines, V2V links) lives per env beside them and
//! runs lane by lane. One function steps every lane at once ([`Sim::step_all`]), the single env
//! through the same arithmetic as a lane of the batch.

pub mod group;
pub mod lane;
pub mod platoon;
mod traffic;

pub use lane::Lane;

use serde::{Deserialize, Serialize};

use crate::control::smc::ControllerInput;
use crate::error::{Error, Interval, Result, check, inconsistent};
use crate::leader::scripted::HeadingSample;
use crate::leader::lanes::LeaderLanes;
use crate::leader::{LeaderKinematics, LeaderState, Scenario};
use crate::model::actuator::{Actuators, lag};
use crate::model::lanes::{LaneMask, Real, WIDTH, Wide};
use multiversion::multiversion;
use crate::model::pose::Pose;
use crate::model::relative::{Relative, RelativeRates, geometry_between};
use crate::model::tire::Adhesion;
use crate::model::vehicle::{Command, Plant, VehicleModel, VehicleParams, VehicleState};
use crate::rng::mix;
use crate::sensing::observer::{Estimates, ObserverLanes, ObserverParams, Observers};
use crate::sensing::target::TargetParams;
use crate::sensing::sensors::{Measurement, Sensors};
use crate::sensing::v2v::{V2vLink, V2vParams};
use crate::sim::platoon::{FollowerParams, PerFollower};
use crate::sim::traffic::Car;

/// Simulation and control rates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TimingParams {
    /// Physics rate [Hz]: RK4 step, sensors and observers.
    pub physics_hz: f64,
    /// Control rate [Hz]: one policy action (one `step()`) per control period, held over
    /// `physics_hz / control_hz` physics substeps.
    pub control_hz: f64,
}

impl Default for TimingParams {
    fn default() -> Self {
        Self { physics_hz: 1000.0, control_hz: 100.0 }
    }
}

impl TimingParams {
    /// Checks the rates; the physics rate must be a whole multiple of the control rate.
    pub fn validate(&self, p: &str) -> Result<()> {
        // The low-speed tire model is stiff (~120/s at low_speed = 1 m/s): RK4 needs dt <= ~20 ms.
        check(p, "physics_hz", self.physics_hz, Interval::closed(100.0, 100_000.0))?;
        check(p, "control_hz", self.control_hz, Interval::closed(1.0, self.physics_hz))?;
        let ratio = self.physics_hz / self.control_hz;
        if (ratio - ratio.round()).abs() > 1e-9 * ratio {
            return Err(inconsistent(p, "physics_hz", format!(
                "must be a whole multiple of control_hz ({} / {} = {ratio})",
                self.physics_hz, self.control_hz
            )));
        }
        Ok(())
    }

    /// Physics steps per control step.
    pub fn substeps(&self) -> u32 {
        (self.physics_hz / self.control_hz).round() as u32
    }

    /// Physics step [s].
    pub fn physics_dt(&self) -> f64 {
        1.0 / self.physics_hz
    }

    /// Control step [s].
    pub fn control_dt(&self) -> f64 {
        1.0 / self.control_hz
    }
}

/// What a simulation of a leader and its followers needs besides the followers' own parameters
/// ([`FollowerParams`]): its sections of a validated configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimParams {
    /// The rates.
    pub timing: TimingParams,
    /// The leader's car (its geometry: where its rear axle and front axle are).
    pub leader: VehicleParams,
    /// What the road offers the tires.
    pub adhesion: Adhesion,
    /// The observers' gains.
    pub observer: ObserverParams,
    /// The V2V link from each car to the one behind it (CACC platoons only).
    pub v2v: Option<V2vParams>,
    /// Which car ahead the first follower tracks, when a scenario has several.
    pub target: TargetParams,
    /// The road's lane width [m] and lanes (lane `k`'s centre is `k` widths left of lane 0's).
    pub lanes: (f64, u32),
}

/// The plant's exact state of one follower and its predecessor at one instant. For logging,
/// rewards and tests: the controller never sees it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Truth {
    /// Time [s].
    pub t: f64,
    /// The follower.
    pub follower: VehicleState,
    /// The predecessor's position (the leader's integrated state, or the car in front).
    pub leader: LeaderState,
    /// The predecessor's motion.
    pub leader_kin: LeaderKinematics,
    /// Relative position and heading.
    pub rel: Relative,
    /// Their exact rates, eq. (5).
    pub rates: RelativeRates,
    /// Follower's longitudinal acceleration `vx'` under the applied command [m/s^2].
    pub accel: f64,
    /// Follower's lateral acceleration `vy' + vx r` [m/s^2].
    pub lateral_accel: f64,
    /// The follower's front point S across the road, from the right lane's centre [m] (for
    /// scripted leaders, the predecessor's position across the road plus `dyr`; without lanes,
    /// from the recorded leader's path).
    pub road_lateral: f64,
    /// The predecessor across the road, in the same reference [m].
    pub road_lateral_leader: f64,
    /// The road's heading at the leader [rad].
    pub road_heading: f64,
    /// Which car ahead is the predecessor: 0 the scenario's leader, `k` its traffic car `k - 1`
    /// (always 0 behind the first follower).
    pub target: usize,
    /// Whether the target switched at the end of the last control period.
    pub switched: bool,
}

impl Truth {
    /// Gap from the follower's front axle to the predecessor's rear axle, `-dxr` [m].
    pub fn gap(&self) -> f64 {
        -self.rel.dxr
    }
}

/// One follower's own state: plant, sensors, observers, command, actuators, V2V link (the
/// restorable form of a row of one env).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FollowerState {
    /// The plant.
    pub vehicle: VehicleState,
    /// The observers.
    pub observers: Observers,
    /// The sensors' held readings and noise stream.
    pub sensors: Sensors,
    /// The command being held (after saturation).
    pub command: Command,
    /// The actuators between the command and the plant (unused while they are ideal).
    pub actuators: Actuators,
    /// What it receives from its predecessor (CACC platoons only).
    pub v2v: Option<V2vLink>,
}

/// The complete, restorable state of one env of a [`Sim`] (everything but the configuration).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimState {
    /// The episode's script.
    pub scenario: Scenario,
    /// Physics steps taken.
    pub step: u64,
    /// The leader.
    pub leader: LeaderState,
    /// The followers, front to back.
    pub followers: Vec<FollowerState>,
    /// The scenario's other cars ahead (its `traffic`, in order).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub traffic: Vec<LeaderState>,
    /// Which car ahead the first follower tracks ([`Truth::target`]).
    #[serde(default)]
    pub target: usize,
    /// The physics step at which the target last switched.
    #[serde(default)]
    pub switched_at: Option<u64>,
    /// The centre across the road of the lane the follower started in, its path's
    /// ([`crate::sensing::target`]).
    #[serde(default)]
    pub path_lane: f64,
}

/// Seed of follower `i`'s sensor noise from the episode's noise seed (follower 0: the seed).
fn follower_seed(seed: u64, i: usize) -> u64 {
    if i == 0 { seed } else { mix(seed ^ (i as u64).wrapping_mul(0xA24B_AED4_963E_E407)) }
}

/// One env's own parts: its sections, its episode's script and clock, its leader's state, and
/// its followers' parts that have no lane form.
#[derive(Debug, Clone, PartialEq)]
struct Env {
    p: SimParams,
    scenario: Scenario,
    /// Physics steps taken.
    step: u64,
    leader: LeaderState,
    /// The leader's heading at its current distance (a function of `leader.s`).
    heading: HeadingSample,
    /// The segment of a recorded leader's trajectory reached (a search hint).
    hint: usize,
    /// Its followers' cars, front to back.
    models: PerFollower<VehicleModel>,
    /// Its followers' sensors (the readings of ideal ones are the rows' `held`).
    sensors: PerFollower<Sensors>,
    /// Its followers' actuators (their lag states are the rows' `lag`).
    actuators: PerFollower<Actuators>,
    /// Its followers' V2V links.
    v2v: PerFollower<Option<V2vLink>>,
    /// Its followers' observers' gains (their states are the rows').
    observers: PerFollower<Observers>,
    /// Whether each follower's actuators are ideal (the paper's: the plant sees the command).
    ideal: PerFollower<bool>,
    /// The scenario's other cars ahead, advanced lane by lane.
    traffic: Vec<Car>,
    /// Which car ahead the first follower tracks ([`Truth::target`]).
    target: usize,
    /// The physics step at which the target last switched.
    switched_at: Option<u64>,
    /// The centre across the road of the follower's path's lane.
    path_lane: f64,
}

/// One follower of every lane: what it computes at the physics rate, in the number type `L`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Row<L: Real> {
    vehicle: VehicleState<L>,
    /// `(sin psi, cos psi)` after the last physics step (near the exact one, [`sin_cos_near`]).
    trig: (L, L),
    /// The command held (after saturation).
    command: Command<L>,
    /// The actuators' lagged outputs (the plant sees them unless the actuators are ideal).
    lag: Command<L>,
    /// `1 - exp(-dt / tau)` of the torque and steering lags.
    lag_gain: Command<L>,
    /// Largest steering change per physics step [rad] (infinite: unlimited).
    steering_step_max: L,
    /// Where the actuators are ideal (the plant sees the command) and where they have a dead
    /// time (run lane by lane).
    ideal_actuators: L::Mask,
    dead_time: L::Mask,
    /// Where the sensors are ideal (their readings are the truth).
    ideal_sensors: L::Mask,
    /// Where the follower has delay lines (sensors that are not ideal, a dead time, a V2V link).
    delays: L::Mask,
    plant: Plant<L>,
    /// The car's front axle ahead of its CG and rear axle behind it [m].
    lf: L,
    lr: L,
    observers: ObserverLanes<L>,
    /// The sensors' last readings.
    held: Measurement<L>,
}

/// A leader and its followers in each of `L::LANES` envs, stepped at the control rate.
#[derive(Debug, Clone, PartialEq)]
pub struct Sim<L: Real = f64> {
    envs: Vec<Env>,
    rows: Vec<Row<L>>,
    /// The leaders over a control period (the envs' `leader` and `heading` between periods).
    leaders: LeaderLanes<L>,
    /// The leaders' rear axles behind their CGs [m].
    leader_lr: L,
    /// Physics step [s] and steps per control step, shared by every lane.
    dt: f64,
    substeps: u32,
    /// Whether any env has other cars ahead (a scenario's traffic).
    traffic: bool,
}

impl Sim {
    /// A leader at the start of `scenario` and one follower per entry of `followers`, starting
    /// at `starts`; `seed` fixes the sensor noise and V2V losses. The parameters are a validated
    /// configuration's (the task validates it once).
    pub fn new(p: &SimParams, followers: &[FollowerParams], starts: &[VehicleState], scenario: Scenario, seed: u64) -> Result<Self> {
        if followers.is_empty() || followers.len() != starts.len() {
            return Err(Error::Shape { field: "followers".into(), got: starts.len(), expected: followers.len().max(1) });
        }
        let (hz, dt) = (p.timing.physics_hz, p.timing.physics_dt());
        let state = SimState {
            leader: scenario.leader_start,
            traffic: scenario.traffic.iter().map(|c| c.start).collect(),
            target: 0,
            switched_at: None,
            path_lane: 0.0,
            scenario,
            step: 0,
            followers: followers
                .iter()
                .zip(starts)
                .enumerate()
                .map(|(i, (f, start))| FollowerState {
                    vehicle: *start,
                    observers: Observers::new(&p.observer, &Measurement::default()),
                    sensors: Sensors::new(&f.sensors, hz, follower_seed(seed, i)),
                    command: Command::default(),
                    actuators: Actuators::new(&f.actuators, dt),
                    v2v: p.v2v.map(|v2v| V2vLink::new(&v2v, hz, mix(follower_seed(seed, i) ^ 0x5851_F42D_4C95_7F2D))),
                })
                .collect(),
        };
        let models = followers.iter().map(|f| VehicleModel::on_road(&f.vehicle, p.adhesion)).collect();
        let ideal = followers.iter().map(|f| f.actuators.is_ideal()).collect();
        let mut sim = Self::of_state(p, models, ideal, state);
        if sim.traffic {
            sim.envs[0].path_lane = sim.lane_of_follower(0);
            let target = sim.select(0);
            sim.envs[0].target = target;
        }
        // The first readings, from which the observers start (and the first V2V packet).
        let vxl = sim.envs[0].scenario.leader.initial_speed();
        let accel0 = sim.lane(0).kinematics().accel;
        let (leaders, vxl) = if sim.traffic { sim.aim(sim.leaders(), vxl) } else { (sim.leaders(), vxl) };
        for i in 0..sim.len() {
            let truth = sim.measurable(&leaders, i, vxl);
            let first = sim.envs[0].sensors[i].measure(&truth.lane(0), 0);
            sim.rows[i].held.set_lane(0, &first);
            let observers = Observers::new(&p.observer, &first);
            sim.rows[i].observers = ObserverLanes::gather(&[&observers]);
            sim.envs[0].observers[i] = observers;
            if let Some(link) = sim.envs[0].v2v[i].as_mut() {
                link.update(if i == 0 { accel0 } else { 0.0 }, 0);
            }
        }
        Ok(sim)
    }

    /// A one-env sim of `models` (one per follower, `ideal` where its actuators are) in state
    /// `st`.
    fn of_state(p: &SimParams, models: PerFollower<VehicleModel>, ideal: PerFollower<bool>, st: SimState) -> Self {
        let f = &st.followers;
        let t = st.step as f64 * p.timing.physics_dt();
        let traffic = st.scenario.traffic.iter().zip(&st.traffic).map(|(c, s)| Car { st: *s, h: c.path.heading.at(s.s), v: c.path.speed.at(t).0 }).collect();
        let env = Env {
            p: *p,
            step: st.step,
            leader: st.leader,
            heading: st.scenario.leader.heading(st.step as f64 * p.timing.physics_dt(), &st.leader),
            hint: 0,
            scenario: st.scenario,
            models,
            sensors: f.iter().map(|f| f.sensors.clone()).collect(),
            actuators: f.iter().map(|f| f.actuators.clone()).collect(),
            v2v: f.iter().map(|f| f.v2v.clone()).collect(),
            observers: f.iter().map(|f| f.observers).collect(),
            ideal,
            traffic,
            target: st.target,
            switched_at: st.switched_at,
            path_lane: st.path_lane,
        };
        let rows = f.iter().enumerate().map(|(i, f)| Row::of(&env, i, f)).collect();
        let traffic = !env.traffic.is_empty();
        let mut sim = Self { envs: vec![env], rows, leaders: LeaderLanes::default(), leader_lr: p.leader.lr, dt: p.timing.physics_dt(), substeps: p.timing.substeps(), traffic };
        sim.load_leader(0);
        sim
    }

    /// Restores a state taken from a `Sim` with the same configuration.
    pub fn set_state(&mut self, st: SimState) -> Result<()> {
        st.scenario.validate("state.scenario")?;
        if st.followers.len() != self.len() {
            return Err(Error::State(format!("the state has {} followers, this env {}", st.followers.len(), self.len())));
        }
        if !(st.followers.iter().all(|f| f.vehicle.is_finite()) && st.leader.is_finite() && st.traffic.iter().all(LeaderState::is_finite)) {
            return Err(Error::State("state holds non-finite values".into()));
        }
        if st.traffic.len() != st.scenario.traffic.len() || st.target > st.traffic.len() {
            return Err(Error::State(format!("the state tracks car {} of {} and holds {} other cars' states", st.target, st.scenario.traffic.len() + 1, st.traffic.len())));
        }
        for f in &st.followers {
            f.sensors.validate()?;
            f.actuators.validate()?;
            if let Some(link) = &f.v2v {
                link.validate()?;
            }
        }
        let env = &self.envs[0];
        *self = Self::of_state(&env.p, env.models.clone(), env.ideal.clone(), st);
        Ok(())
    }

    /// Its one env, read through the same functions as a lane of a batch.
    pub fn env(&self) -> Lane<'_, f64> {
        self.lane(0)
    }

    /// The plant's exact state of follower 0 and the leader now.
    pub fn truth(&self) -> Truth {
        let mut t = [Truth::default(); 1];
        self.env().truths(&mut t);
        t[0]
    }

    /// The plant's exact state now of every follower (`out[i]`) and its predecessor.
    pub fn truths(&self, out: &mut [Truth]) {
        self.env().truths(out);
    }

    /// Advances one control period, follower 0 holding `cmd` (a pair's step).
    pub fn step(&mut self, cmd: Command) -> Result<()> {
        self.step_all(&[cmd])
    }

    /// What follower 0's controller may read: its sensors, observers and V2V.
    pub fn input(&self) -> ControllerInput {
        self.env().input(0)
    }

    /// What follower `i`'s controller may read.
    pub fn input_of(&self, i: usize) -> ControllerInput {
        self.env().input(i)
    }

    /// Follower 0's observers' estimates.
    pub fn estimates(&self) -> Estimates {
        self.env().estimates(0)
    }

    /// Follower `i`'s observers' estimates.
    pub fn estimates_of(&self, i: usize) -> Estimates {
        self.env().estimates(i)
    }

    /// The command follower 0 holds (after saturation).
    pub fn command(&self) -> Command {
        self.env().command(0)
    }

    /// What follower 0's actuators apply to its plant now (the command itself while they are
    /// ideal).
    pub fn applied(&self) -> Command {
        self.env().applied(0)
    }

    /// What follower `i`'s actuators apply to its plant now.
    pub fn applied_by(&self, i: usize) -> Command {
        self.env().applied(i)
    }

    /// Follower `i`'s car.
    pub fn vehicle(&self, i: usize) -> &VehicleParams {
        self.env().vehicle(i)
    }

    /// The episode's scenario.
    pub fn scenario(&self) -> &Scenario {
        self.env().scenario()
    }

    /// Time [s].
    pub fn time(&self) -> f64 {
        self.env().time()
    }

    /// Whether the scenario's duration has elapsed.
    pub fn finished(&self) -> bool {
        self.env().finished()
    }

    /// Whether the plant's state is finite.
    pub fn is_finite(&self) -> bool {
        self.env().is_finite()
    }

    /// A copy of the full state, to branch rollouts.
    pub fn state(&self) -> SimState {
        self.env().state()
    }

    /// Its sections of the configuration.
    pub fn params(&self) -> &SimParams {
        self.env().params()
    }

    /// The leader's state.
    pub fn leader(&self) -> LeaderState {
        self.env().leader()
    }
}

impl<L: Real> Sim<L> {
    /// Lane `j`: one env.
    pub fn lane(&self, j: usize) -> Lane<'_, L> {
        Lane { sim: self, j }
    }

    /// Envs (lanes).
    pub fn lanes(&self) -> usize {
        self.envs.len()
    }

    /// Number of followers of every env.
    #[allow(clippy::len_without_is_empty)] // a platoon, never empty
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// The true values of follower `i`'s measured signals in every lane; `vxl` the leaders'
    /// speeds.
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn measurable(&self, leaders: &Leaders<L>, i: usize, vxl: L) -> Measurement<L> {
        let r = &self.rows[i];
        let f = &r.vehicle;
        // The car in front's pose read in place (the leaders' lane group is not copied).
        let (rel, vxl) = if i == 0 {
            (geometry_between(&pose_of(f, r.trig), r.lf, &leaders.pose, leaders.lr), vxl)
        } else {
            let q = &self.rows[i - 1];
            (geometry_between(&pose_of(f, r.trig), r.lf, &pose_of(&q.vehicle, q.trig), q.lr), q.vehicle.vx)
        };
        Measurement { vxl, vxs: f.vx, psi_s: f.psi, rs: f.r, vys: f.vy, dxr: rel.dxr, dyr: rel.dyr, psi_r: rel.psi_r }
    }
}

/// How a number type runs a control period's physics steps: `f64` inline, lane groups in a
/// function compiled for each instruction set and picked for the CPU at run time.
pub trait Stepped: Real {
    /// Runs `sim.substeps` physics steps of the lanes in `active`.
    fn run(sim: &mut Sim<Self>, active: Self::Mask);
}

impl Stepped for f64 {
    #[inline]
    fn run(sim: &mut Sim<f64>, active: bool) {
        sim.run(active);
    }
}

impl Stepped for Wide {
    #[inline]
    fn run(sim: &mut Sim<Wide>, active: LaneMask<WIDTH>) {
        sim.prefetch_delays(active);
        run_wide(sim, active);
    }
}

/// The instruction set the lane groups run on, on this CPU: `"avx512"`, `"avx2"`, `"neon"` or
/// `"baseline"` (the target's, e.g. SSE2), as [`run_wide`]'s dispatch picks it.
pub fn lane_isa() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        let avx2 = has!("avx2") && has!("fma");
        if avx2 && has!("avx512f") && has!("avx512dq") && has!("avx512vl") {
            return "avx512";
        }
        if avx2 {
            return "avx2";
        }
    }
    #[cfg(target_arch = "aarch64")]
    if std::arch::is_aarch64_feature_detected!("neon") {
        return "neon";
    }
    "baseline"
}

/// [`Sim::run`] of a lane group, with every model inlined: compiled for AVX-512 (eight lanes in
/// one register), AVX2 (two), and the target's baseline, dispatched on the CPU's features once.
#[multiversion(targets("x86_64+avx512f+avx512dq+avx512vl+avx2+fma", "x86_64+avx2+fma", "aarch64+neon"))]
fn run_wide(sim: &mut Sim<Wide>, active: LaneMask<WIDTH>) {
    sim.run(active);
}

impl<L: Stepped> Sim<L> {
    /// Advances every env one control period, env `j`'s follower `i` holding `cmds[i * lanes +
    /// j]` (saturated to its actuators' ranges), which reaches its plant through its actuators. A
    /// non-finite command is rejected and leaves the state unchanged.
    pub fn step_all(&mut self, cmds: &[Command]) -> Result<()> {
        self.step_lanes(cmds, L::mask_from_fn(|_| true))
    }

    /// [`Sim::step_all`] of the lanes in `active` only. The others' own parts (leader, clock,
    /// sensors, dead time, V2V) stay as they were; their cars' state is overwritten by that of
    /// the first active lane and stepped with it, unread (the batch's padding and the lanes it
    /// restarts).
    pub(crate) fn step_lanes(&mut self, cmds: &[Command], active: L::Mask) -> Result<()> {
        let (w, n) = (self.lanes(), self.len());
        if cmds.len() != w * n {
            return Err(Error::Shape { field: "commands".into(), got: cmds.len(), expected: w * n });
        }
        for (k, cmd) in cmds.iter().enumerate() {
            for (name, v) in [("torque", cmd.torque), ("steering", cmd.steering)] {
                if !v.is_finite() && L::mask_lane(active, k % w) {
                    let (i, j) = (k / w, k % w);
                    let field = if w * n == 1 { format!("command.{name}") } else if w == 1 { format!("command[{i}].{name}") } else { format!("command[{i}, lane {j}].{name}") };
                    return Err(Error::NonFiniteAction { field, value: v });
                }
            }
        }
        let Some(first) = (0..w).find(|&j| L::mask_lane(active, j)) else { return Ok(()) };
        for j in (0..w).filter(|&j| !L::mask_lane(active, j)) {
            self.copy_cars(first, j);
        }
        for (i, row) in self.rows.iter_mut().enumerate() {
            for j in 0..w {
                let k = if L::mask_lane(active, j) { j } else { first };
                row.command.set_lane(j, &self.envs[k].models[i].params.saturate(cmds[i * w + k]));
            }
        }
        for j in (0..w).filter(|&j| L::mask_lane(active, j)) {
            let env = &self.envs[j];
            self.leaders.restart_lane(j, env.scenario.leader.scripted(), env.step as f64 * self.dt, &env.leader, &env.heading);
        }
        L::run(self, active);
        // Restart the heading chains exactly at every control step, so that a restored state
        // continues bit for bit.
        for j in (0..w).filter(|&j| L::mask_lane(active, j)) {
            let env = &mut self.envs[j];
            env.leader = self.leaders.lane(j).0;
            env.heading = env.scenario.leader.heading_from(env.step as f64 * self.dt, &env.leader, &env.heading);
            for (car, c) in env.traffic.iter_mut().zip(&env.scenario.traffic) {
                car.h = c.path.heading.at(car.st.s);
            }
        }
        if self.traffic {
            for j in (0..w).filter(|&j| L::mask_lane(active, j)) {
                self.retarget(j);
            }
        }
        Ok(())
    }
}

impl<L: Real> Sim<L> {
    /// The control period's physics steps of the lanes in `active`.
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn run(&mut self, active: L::Mask) {
        // Compiled twice: without other cars ahead (every scenario but the protocols with
        // traffic) the physics steps hold no trace of them.
        if self.traffic {
            for _ in 0..self.substeps {
                self.substep::<true>(active);
            }
        } else {
            for _ in 0..self.substeps {
                self.substep::<false>(active);
            }
        }
    }

    /// One physics step of every lane (the own parts of the lanes in `active` only); `TRAFFIC`:
    /// some lane has other cars ahead.
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn substep<const TRAFFIC: bool>(&mut self, active: L::Mask) {
        let (dt, w) = (self.dt, self.lanes());
        for (i, row) in self.rows.iter_mut().enumerate() {
            // What reaches the plant: the command, or the actuators' lags after the dead time.
            let mut u = row.command;
            if L::any(row.dead_time & active) {
                for j in (0..w).filter(|&j| L::mask_lane(row.dead_time & active, j)) {
                    u.set_lane(j, &self.envs[j].actuators[i].delay(row.command.lane(j)));
                }
            }
            let lagged = lag(&row.lag, &u, &row.lag_gain, row.steering_step_max);
            row.lag = Command { torque: L::select(row.ideal_actuators, row.lag.torque, lagged.torque), steering: L::select(row.ideal_actuators, row.lag.steering, lagged.steering) };
            let cmd = Command { torque: L::select(row.ideal_actuators, row.command.torque, row.lag.torque), steering: L::select(row.ideal_actuators, row.command.steering, row.lag.steering) };
            // RK4 in the global frame, stage trigonometry from the exact one of the step's start.
            let trig0 = row.vehicle.psi.sin_cos();
            (row.vehicle, row.trig) = row.plant.step(&row.vehicle, trig0, &cmd, dt);
        }
        let t = L::from_fn(|j| self.envs[j].step as f64 * dt);
        let (mut vxl, slow) = self.leaders.advance(t, dt, active);
        if L::any(slow) {
            for j in (0..w).filter(|&j| L::mask_lane(slow, j)) {
                let env = &mut self.envs[j];
                let (st, h) = self.leaders.lane(j);
                let t = t.lane(j);
                let (leader, heading, v) = env.scenario.leader.advance(t, dt, &st, &h, &mut env.hint);
                self.leaders.set_lane(j, env.scenario.leader.scripted(), t + dt, &leader, &heading);
                vxl.set_lane(j, v);
            }
        }
        if TRAFFIC {
            self.advance_traffic(t, active);
        }
        for (j, env) in self.envs.iter_mut().enumerate() {
            if L::mask_lane(active, j) {
                env.step += 1;
            }
        }
        let (leaders, vxl) = if TRAFFIC { self.aim(self.leaders(), vxl) } else { (self.leaders(), vxl) };
        for i in 0..self.len() {
            // The true values, replaced in the lanes whose sensors are not ideal (written in
            // place: a lane group's reading is half a kilobyte).
            self.rows[i].held = self.measurable(&leaders, i, vxl);
            let row = &mut self.rows[i];
            let noisy = !row.ideal_sensors & active;
            if L::any(noisy) {
                for j in (0..w).filter(|&j| L::mask_lane(noisy, j)) {
                    let env = &mut self.envs[j];
                    let read = env.sensors[i].measure(&row.held.lane(j), env.step);
                    row.held.set_lane(j, &read);
                }
            }
            let held = &row.held;
            row.observers.update((held.dxr, held.dyr, held.psi_r), dt);
        }
        if self.envs.iter().any(|e| e.v2v[0].is_some()) {
            self.broadcast(active);
        }
    }

    /// Every follower of the lanes in `active` receives its predecessor's acceleration (CACC
    /// platoons).
    fn broadcast(&mut self, active: L::Mask) {
        for j in (0..self.lanes()).filter(|&j| L::mask_lane(active, j)) {
            if self.envs[j].v2v[0].is_none() {
                continue;
            }
            let step = self.envs[j].step;
            for i in (0..self.len()).rev() {
                let accel = if i == 0 { self.leader_kinematics(j).accel } else { self.lane(j).derivative(i - 1).vx };
                if let Some(link) = self.envs[j].v2v[i].as_mut() {
                    link.update(accel, step);
                }
            }
        }
    }
}

/// The leaders of every lane, as their followers' sensors see them: the pose and the distance of
/// the rear axle behind the CG.
struct Leaders<L: Real> {
    pose: Pose<L>,
    lr: L,
}

impl<L: Real> Sim<L> {
    /// The leaders now.
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn leaders(&self) -> Leaders<L> {
        let (x, y, psi, sin, cos) = self.leaders.pose();
        Leaders { pose: Pose { x, y, psi, sin, cos }, lr: self.leader_lr }
    }

    /// Lane `j`'s leader enters the leader lanes (at the start of a control period, and when a
    /// lane is replaced).
    pub(super) fn load_leader(&mut self, j: usize) {
        let env = &self.envs[j];
        self.leaders.set_lane(j, env.scenario.leader.scripted(), env.step as f64 * self.dt, &env.leader, &env.heading);
        self.leader_lr.set_lane(j, env.p.leader.lr);
    }

    /// Lane `j`'s leader's motion inside a control period.
    fn leader_kinematics(&self, j: usize) -> LeaderKinematics {
        let env = &self.envs[j];
        env.scenario.leader.kinematics(env.step as f64 * self.dt, &self.leaders.lane(j).0)
    }
}

/// A car's pose in every lane as the relative kinematics read it.
#[cfg_attr(not(debug_assertions), inline(always))]
fn pose_of<L: Real>(v: &VehicleState<L>, (sin, cos): (L, L)) -> Pose<L> {
    Pose { x: v.x, y: v.y, psi: v.psi, sin, cos }
}
