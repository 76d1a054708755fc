//! A leader and its followers (one for the pair, up to 64 in a platoon): each follower's plant
//! (RK4 in the global frame), sensors aimed at its predecessor, observers, actuators, and in a
//! CACC platoon the V2V link; advanced one control period at a time.
//!
//! Per physics step: every follower's RK4 step under its (actuated) command, the leader's step,
//! then every follower's sensors, observers and V2V on the new state of its predecessor.

use nalgebra::SVector;
use serde::{Deserialize, Serialize};

use crate::control::smc::ControllerInput;
use crate::error::{Error, Interval, Result, check, inconsistent};
use crate::leader::scripted::HeadingSample;
use crate::leader::{LeaderKinematics, LeaderModel, LeaderState, Scenario};
use crate::model::actuator::Actuators;
use crate::model::integrate::rk4;
use crate::model::pose::{Pose, sin_cos_near};
use crate::model::relative::{PairMotion, Relative, RelativeRates, geometry_between, rates};
use crate::model::tire::Adhesion;
use crate::model::vehicle::{Command, VehicleModel, VehicleParams, VehicleState};
use crate::sensing::observer::ObserverParams;
use crate::rng::mix;
use crate::sensing::observer::{Estimates, Observers};
use crate::sensing::sensors::{Measurement, Sensors};
use crate::sensing::v2v::{V2vLink, V2vParams};
use crate::sim::platoon::{FollowerParams, pose};

pub mod platoon;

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
}

impl Truth {
    /// Gap from the follower's front axle to the predecessor's rear axle, `-dxr` [m].
    pub fn gap(&self) -> f64 {
        -self.rel.dxr
    }
}

/// One follower's own state: plant, sensors, observers, command, actuators, V2V link.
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

/// The complete, restorable state of a [`Sim`] (everything but the configuration).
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
}

/// A follower's fixed parts: its car's model on the road.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Unit {
    model: VehicleModel,
    /// Whether commands reach the plant unchanged (the paper's ideal actuators).
    ideal_actuators: bool,
}

/// A leader and its followers, stepped at the control rate.
#[derive(Debug, Clone, PartialEq)]
pub struct Sim {
    p: SimParams,
    dt: f64,
    substeps: u32,
    st: SimState,
    /// The leader's heading at its current distance (a function of `st.leader.s`).
    heading: HeadingSample,
    /// The segment of a recorded leader's trajectory reached (a search hint).
    hint: usize,
    units: Vec<Unit>,
    /// Each follower's `(sin psi, cos psi)` after the last physics step (scratch).
    trig: Vec<(f64, f64)>,
}

/// Seed of follower `i`'s sensor noise from the episode's noise seed (follower 0: the seed).
fn follower_seed(seed: u64, i: usize) -> u64 {
    if i == 0 { seed } else { mix(seed ^ (i as u64).wrapping_mul(0xA24B_AED4_963E_E407)) }
}

impl Sim {
    /// A leader at the start of `scenario` and one follower per entry of `followers`, starting
    /// at `starts`; `seed` fixes the sensor noise and V2V losses. The parameters are a validated
    /// configuration's (the task validates it once).
    pub fn new(p: &SimParams, followers: &[FollowerParams], starts: &[VehicleState], scenario: Scenario, seed: u64) -> Result<Self> {
        let params = followers;
        if params.is_empty() || params.len() != starts.len() {
            return Err(Error::Shape { field: "followers".into(), got: starts.len(), expected: params.len().max(1) });
        }
        let (hz, dt) = (p.timing.physics_hz, p.timing.physics_dt());
        let followers = params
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
            .collect();
        let units = params.iter().map(|f| Unit { model: VehicleModel::on_road(&f.vehicle, p.adhesion), ideal_actuators: f.actuators.is_ideal() }).collect();
        let st = SimState { leader: scenario.leader_start, scenario, step: 0, followers };
        let trig = st.followers.iter().map(|f| f.vehicle.psi.sin_cos()).collect();
        let mut sim = Self { p: *p, dt, substeps: p.timing.substeps(), st, heading: HeadingSample::default(), hint: 0, units, trig };
        sim.heading = sim.leader_heading();
        let vxl = sim.st.scenario.leader.initial_speed();
        let accel0 = sim.kinematics().accel;
        for i in 0..sim.len() {
            let truth = sim.measurable(i, vxl);
            let f = &mut sim.st.followers[i];
            let first = f.sensors.measure(&truth, 0);
            f.observers = Observers::new(&p.observer, &first);
            if let Some(link) = f.v2v.as_mut() {
                link.update(if i == 0 { accel0 } else { 0.0 }, 0);
            }
        }
        Ok(sim)
    }

    /// Number of followers.
    #[allow(clippy::len_without_is_empty)] // a platoon, never empty
    pub fn len(&self) -> usize {
        self.st.followers.len()
    }

    /// Its sections of the configuration.
    pub fn params(&self) -> &SimParams {
        &self.p
    }

    /// Follower `i`'s car.
    pub fn vehicle(&self, i: usize) -> &VehicleParams {
        &self.units[i].model.params
    }

    /// The episode's scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.st.scenario
    }

    /// Time [s].
    pub fn time(&self) -> f64 {
        self.st.step as f64 * self.dt
    }

    /// Control steps taken.
    pub fn control_steps(&self) -> u64 {
        self.st.step / self.substeps as u64
    }

    /// Whether the scenario's duration has elapsed.
    pub fn finished(&self) -> bool {
        self.time() >= self.st.scenario.duration - 0.5 * self.dt
    }

    /// The command follower 0 holds (after saturation).
    pub fn command(&self) -> Command {
        self.st.followers[0].command
    }

    /// What follower `i`'s actuators apply to its plant now (the command itself while they are
    /// ideal).
    pub fn applied_by(&self, i: usize) -> Command {
        let f = &self.st.followers[i];
        if self.units[i].ideal_actuators { f.command } else { f.actuators.applied }
    }

    /// What follower 0's actuators apply now.
    pub fn applied(&self) -> Command {
        self.applied_by(0)
    }

    /// What follower `i`'s controller may read: its sensors, observers and V2V.
    pub fn input_of(&self, i: usize) -> ControllerInput {
        let f = &self.st.followers[i];
        ControllerInput { meas: f.sensors.last(), est: f.observers.estimates(), predecessor_accel: f.v2v.as_ref().map(V2vLink::received) }
    }

    /// What follower 0's controller may read.
    pub fn input(&self) -> ControllerInput {
        self.input_of(0)
    }

    /// Follower 0's observers' estimates.
    pub fn estimates(&self) -> Estimates {
        self.st.followers[0].observers.estimates()
    }

    /// Follower `i`'s observers' estimates.
    pub fn estimates_of(&self, i: usize) -> Estimates {
        self.st.followers[i].observers.estimates()
    }

    /// Whether the plant's state is finite.
    pub fn is_finite(&self) -> bool {
        self.st.followers.iter().all(|f| f.vehicle.is_finite()) && self.st.leader.is_finite()
    }

    /// A copy of the full state, to branch rollouts.
    pub fn state(&self) -> &SimState {
        &self.st
    }

    /// Restores a state taken from a `Sim` with the same configuration.
    pub fn set_state(&mut self, st: SimState) -> Result<()> {
        st.scenario.validate("state.scenario")?;
        if st.followers.len() != self.len() {
            return Err(Error::State(format!("the state has {} followers, this env {}", st.followers.len(), self.len())));
        }
        if !(st.followers.iter().all(|f| f.vehicle.is_finite()) && st.leader.is_finite()) {
            return Err(Error::State("state holds non-finite values".into()));
        }
        for f in &st.followers {
            f.sensors.validate()?;
            f.actuators.validate()?;
            if let Some(link) = &f.v2v {
                link.validate()?;
            }
        }
        self.st = st;
        for (t, f) in self.trig.iter_mut().zip(&self.st.followers) {
            *t = f.vehicle.psi.sin_cos();
        }
        self.heading = self.leader_heading();
        Ok(())
    }

    /// The leader's heading now: at its distance along a scripted path (exactly, so that a
    /// restored state continues bit for bit), or from its recorded trajectory.
    fn leader_heading(&self) -> HeadingSample {
        self.st.scenario.leader.heading(self.time(), &self.st.leader)
    }

    fn kinematics(&self) -> LeaderKinematics {
        self.st.scenario.leader.kinematics(self.time(), &self.st.leader)
    }

    /// Follower `i`'s predecessor: its pose and the distance of its rear axle behind its CG.
    fn predecessor(&self, i: usize) -> (Pose, f64) {
        if i == 0 {
            let (l, h) = (&self.st.leader, &self.heading);
            (Pose { x: l.x, y: l.y, psi: h.psi, sin: h.sin, cos: h.cos }, self.p.leader.lr)
        } else {
            (pose(&self.st.followers[i - 1].vehicle, self.trig[i - 1]), self.units[i - 1].model.params.lr)
        }
    }

    /// The true values of follower `i`'s measured signals; `vxl` the leader's speed.
    fn measurable(&self, i: usize, vxl: f64) -> Measurement {
        let f = &self.st.followers[i].vehicle;
        let (lp, lr) = self.predecessor(i);
        let rel = geometry_between(&pose(f, self.trig[i]), self.units[i].model.params.lf, &lp, lr);
        let vxl = if i == 0 { vxl } else { self.st.followers[i - 1].vehicle.vx };
        Measurement { vxl, vxs: f.vx, psi_s: f.psi, rs: f.r, vys: f.vy, dxr: rel.dxr, dyr: rel.dyr, psi_r: rel.psi_r }
    }

    /// Follower `i`'s derivative under its applied command.
    fn derivative_of(&self, i: usize) -> VehicleState {
        let f = &self.st.followers[i].vehicle;
        self.units[i].model.derivative(f, f.psi.sin_cos(), &self.applied_by(i))
    }

    /// The plant's exact state of follower 0 and the leader now.
    pub fn truth(&self) -> Truth {
        let mut t = [Truth::default(); 1];
        self.truths(&mut t);
        t[0]
    }

    /// The plant's exact state now of every follower (`out[i]`) and its predecessor.
    pub fn truths(&self, out: &mut [Truth]) {
        let k0 = self.kinematics();
        let time = self.time();
        // Scripted roads behind the first follower: the station of the car in front's front
        // axle along the leader's path, and that front axle.
        let (mut station, mut front) = (0.0, (0.0, 0.0));
        let n = self.len();
        for i in 0..out.len().min(n) {
            let f = self.st.followers[i].vehicle;
            let p = &self.units[i].model.params;
            let (l, k, lr) = if i == 0 {
                (self.st.leader, k0, self.p.leader.lr)
            } else {
                let v = self.st.followers[i - 1].vehicle;
                let d = out[i - 1].accel;
                let dr = self.derivative_of(i - 1).r;
                let (sin_psi, cos_psi) = v.psi.sin_cos();
                let road = out[i - 1].road_heading;
                let k = LeaderKinematics { v: v.vx, accel: d, psi: v.psi, sin_psi, cos_psi, yaw_rate: v.r, yaw_accel: dr, psi_lane: v.psi - road, lateral_speed: v.vy };
                (LeaderState { x: v.x, y: v.y, ..Default::default() }, k, self.units[i - 1].model.params.lr)
            };
            let rel = geometry_between(&f.pose(), p.lf, &Pose { x: l.x, y: l.y, psi: k.psi, sin: k.sin_psi, cos: k.cos_psi }, lr);
            let motion = PairMotion { vxl: k.v, rl: k.yaw_rate, vxl_dot: k.accel, rl_dot: k.yaw_accel, vxs: f.vx, vys: f.vy, rs: f.r, vyl: k.lateral_speed };
            let d = self.derivative_of(i);
            let (road_lateral, road_lateral_leader, road_heading) = match &self.st.scenario.leader {
                // The pair: across the road, the follower sits where the leader does plus `dyr`
                // (to the angles' first order: off by `gap psi_lane` while the leader changes
                // lanes; kept, as the pair's numbers are the paper's).
                LeaderModel::Scripted(_) if n == 1 => {
                    let lateral = self.st.scenario.leader_lateral + l.lane_offset + rel.dyr;
                    (lateral, lateral - rel.dyr, k.psi - k.psi_lane)
                }
                // A string, along the road: each front axle's offset across the road from the car
                // in front's (the leader's CG for the first) at the road's heading at their
                // midpoint's station, exact on straight roads whatever the cars' headings (and
                // to the chord's second order on curves); the stations step back by each car's
                // `dxr`.
                LeaderModel::Scripted(path) => {
                    let road = |s: f64| if s <= 0.0 { 0.0 } else { let h = path.heading.at(s); h.psi - h.psi_lane };
                    let (behind, ahead, ahead_lateral) = if i == 0 {
                        station = l.s;
                        (l.s - self.p.leader.lr + rel.dxr, (l.x, l.y), self.st.scenario.leader_lateral + l.lane_offset)
                    } else {
                        let q = &self.units[i - 1].model.params;
                        (station - (q.lf + q.lr) + rel.dxr, front, out[i - 1].road_lateral)
                    };
                    let (sin, cos) = road(0.5 * (behind + station)).sin_cos();
                    let me = f.front_axle(p.lf);
                    let lateral = ahead_lateral - (me.0 - ahead.0) * sin + (me.1 - ahead.1) * cos;
                    station = behind;
                    front = me;
                    (lateral, ahead_lateral, road(behind))
                }
                LeaderModel::Recorded(r) => {
                    let (sin, cos) = f.psi.sin_cos();
                    let pos = r.road((f.x + p.lf * cos, f.y + p.lf * sin), time);
                    let lateral_leader = if i == 0 { pos.lateral_leader } else { out[i - 1].road_lateral };
                    (pos.lateral, lateral_leader, pos.heading)
                }
            };
            out[i] = Truth {
                t: time,
                follower: f,
                leader: l,
                leader_kin: k,
                rel,
                rates: rates(&rel, &motion, &VehicleParams { lf: p.lf, lr, ..*p }),
                accel: d.vx,
                lateral_accel: d.vy + f.vx * f.r,
                road_lateral,
                road_lateral_leader,
                road_heading,
            };
        }
    }

    /// Advances one control period, follower 0 holding `cmd` (a pair's step).
    pub fn step(&mut self, cmd: Command) -> Result<()> {
        self.step_all(&[cmd])
    }

    /// Advances one control period, follower `i` holding `cmds[i]` (saturated to its actuators'
    /// ranges), which reaches its plant through its actuators. A non-finite command is rejected
    /// and leaves the state unchanged.
    pub fn step_all(&mut self, cmds: &[Command]) -> Result<()> {
        if cmds.len() != self.len() {
            return Err(Error::Shape { field: "commands".into(), got: cmds.len(), expected: self.len() });
        }
        for (i, cmd) in cmds.iter().enumerate() {
            for (name, v) in [("torque", cmd.torque), ("steering", cmd.steering)] {
                if !v.is_finite() {
                    let field = if self.len() == 1 { format!("command.{name}") } else { format!("command[{i}].{name}") };
                    return Err(Error::NonFiniteAction { field, value: v });
                }
            }
        }
        for (i, cmd) in cmds.iter().enumerate() {
            self.st.followers[i].command = self.units[i].model.params.saturate(*cmd);
        }
        // Restart the leader's heading chain exactly at every control step, so that a restored
        // state continues bit for bit.
        self.heading = self.leader_heading();
        let mut vxl;
        for _ in 0..self.substeps {
            let t = self.time();
            for (i, (f, unit)) in self.st.followers.iter_mut().zip(&self.units).enumerate() {
                let cmd = if unit.ideal_actuators { f.command } else { f.actuators.update(f.command) };
                // RK4 in the global frame, stage trigonometry from the step's start.
                // The model by reference: copying it (272 bytes) twice a substep was a tenth of
                // the pair's step.
                let (f0, model) = (f.vehicle, &unit.model);
                let trig0 = f0.psi.sin_cos();
                let rhs = |_t: f64, x: &SVector<f64, 6>| {
                    let s = VehicleState::from_vector(x);
                    model.derivative(&s, sin_cos_near(s.psi, f0.psi, trig0), &cmd).to_vector()
                };
                let mut f1 = VehicleState::from_vector(&rk4(rhs, t, &f0.to_vector(), self.dt));
                // No reversing: a car braking to a stop stays stopped (MODEL.md "Low speed").
                f1.vx = f1.vx.max(0.0);
                f.vehicle = f1;
                self.trig[i] = sin_cos_near(f1.psi, f0.psi, trig0);
            }
            (self.st.leader, self.heading, vxl) = self.st.scenario.leader.advance(t, self.dt, &self.st.leader, &self.heading, &mut self.hint);
            self.st.step += 1;
            let step = self.st.step;
            for i in 0..self.len() {
                let truth = self.measurable(i, vxl);
                let f = &mut self.st.followers[i];
                let meas = f.sensors.measure(&truth, step);
                f.observers.update(&meas, self.dt);
            }
            if self.st.followers[0].v2v.is_some() {
                self.broadcast(step);
            }
        }
        Ok(())
    }

    /// Every follower receives its predecessor's acceleration (CACC platoons).
    fn broadcast(&mut self, step: u64) {
        for i in (0..self.len()).rev() {
            let accel = if i == 0 { self.kinematics().accel } else { self.derivative_of(i - 1).vx };
            if let Some(link) = self.st.followers[i].v2v.as_mut() {
                link.update(accel, step);
            }
        }
    }
}
