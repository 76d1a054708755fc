//! One leader-follower pair: plant (both cars, RK4 in the global frame), sensors and observers,
//! advanced one control period at a time.

use nalgebra::SVector;
use serde::{Deserialize, Serialize};

use crate::actuator::Actuators;
use crate::config::Config;
use crate::controller::ControllerInput;
use crate::error::{Error, Result};
use crate::integrate::rk4;
use crate::leader::{HeadingSample, LeaderKinematics, LeaderModel, LeaderState};
use crate::observer::{Estimates, Observers};
use crate::pose::{Pose, sin_cos_near};
use crate::relative::{PairMotion, Relative, RelativeRates, geometry, rates};
use crate::scenario::Scenario;
use crate::sensors::{Measurement, Sensors};
use crate::vehicle::{Command, VehicleModel, VehicleState};

/// The plant's exact state of the pair at one instant. For logging, rewards and tests: the
/// controller never sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// Time [s].
    pub t: f64,
    /// The follower.
    pub follower: VehicleState,
    /// The leader's integrated state.
    pub leader: LeaderState,
    /// The leader's motion.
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
    /// scripted leaders, the leader's position across the road plus `dyr`; without lanes, from
    /// the recorded leader's path).
    pub road_lateral: f64,
    /// The leader across the road, in the same reference [m].
    pub road_lateral_leader: f64,
    /// The road's heading at the leader [rad].
    pub road_heading: f64,
}

impl Truth {
    /// Gap from the follower's front axle to the leader's rear axle, `-dxr` [m].
    pub fn gap(&self) -> f64 {
        -self.rel.dxr
    }
}

/// The complete, restorable state of a [`Sim`] (everything but the configuration).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimState {
    /// The episode's script.
    pub scenario: Scenario,
    /// Physics steps taken.
    pub step: u64,
    /// The follower.
    pub follower: VehicleState,
    /// The leader.
    pub leader: LeaderState,
    /// The observers.
    pub observers: Observers,
    /// The sensors' held readings and noise stream.
    pub sensors: Sensors,
    /// The command being held (after saturation).
    pub command: Command,
    /// The actuators between the command and the plant (unused while they are ideal).
    pub actuators: Actuators,
}

/// One pair, stepped at the control rate.
#[derive(Debug, Clone, PartialEq)]
pub struct Sim {
    cfg: Config,
    dt: f64,
    substeps: u32,
    st: SimState,
    /// The leader's heading at its current distance (a function of `st.leader.s`).
    heading: HeadingSample,
    /// The segment of a recorded leader's trajectory reached (a search hint).
    hint: usize,
    model: VehicleModel,
    /// Whether commands reach the plant unchanged (the paper's ideal actuators).
    ideal_actuators: bool,
}

impl Sim {
    /// A pair at the start of `scenario`; `seed` fixes the sensor noise.
    pub fn new(cfg: &Config, scenario: Scenario, seed: u64) -> Result<Self> {
        cfg.validate()?;
        scenario.validate("scenario")?;
        let sensors = Sensors::new(&cfg.sensors, cfg.timing.physics_hz, seed);
        let st = SimState {
            follower: scenario.follower_start,
            leader: scenario.leader_start,
            scenario,
            step: 0,
            observers: Observers::new(&cfg.observer, &Measurement::default()),
            sensors,
            command: Command::default(),
            actuators: Actuators::new(&cfg.actuators, cfg.timing.physics_dt()),
        };
        let mut sim = Self {
            cfg: *cfg,
            dt: cfg.timing.physics_dt(),
            substeps: cfg.timing.substeps(),
            st,
            heading: HeadingSample::default(),
            hint: 0,
            model: VehicleModel::on_road(&cfg.vehicle, cfg.road.adhesion()),
            ideal_actuators: cfg.actuators.is_ideal(),
        };
        sim.heading = sim.leader_heading();
        let vxl = match &sim.st.scenario.leader {
            LeaderModel::Scripted(p) => p.speed.at(0.0).0,
            LeaderModel::Recorded(r) => r.at(0.0, 0).2,
        };
        let first = sim.st.sensors.measure(&sim.measurable(sim.st.follower.psi.sin_cos(), vxl), 0);
        sim.st.observers = Observers::new(&cfg.observer, &first);
        Ok(sim)
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.cfg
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

    /// The command being held (after saturation).
    pub fn command(&self) -> Command {
        self.st.command
    }

    /// What the actuators apply to the plant now (the command itself while they are ideal).
    pub fn applied(&self) -> Command {
        if self.ideal_actuators { self.st.command } else { self.st.actuators.applied }
    }

    /// What the follower's controller may read.
    pub fn input(&self) -> ControllerInput {
        ControllerInput { meas: self.st.sensors.last(), est: self.st.observers.estimates() }
    }

    /// The observers' estimates.
    pub fn estimates(&self) -> Estimates {
        self.st.observers.estimates()
    }

    /// Whether the plant's state is finite.
    pub fn is_finite(&self) -> bool {
        self.st.follower.is_finite() && self.st.leader.to_vector().iter().all(|v| v.is_finite())
    }

    /// A copy of the full state, to branch rollouts.
    pub fn state(&self) -> &SimState {
        &self.st
    }

    /// Restores a state taken from a `Sim` with the same configuration.
    pub fn set_state(&mut self, st: SimState) -> Result<()> {
        st.scenario.validate("state.scenario")?;
        if !(st.follower.is_finite() && st.leader.to_vector().iter().all(|v| v.is_finite())) {
            return Err(Error::State("state holds non-finite values".into()));
        }
        st.sensors.validate()?;
        st.actuators.validate()?;
        self.st = st;
        self.heading = self.leader_heading();
        Ok(())
    }

    /// The leader's heading now: at its distance along a scripted path (exactly, so that a
    /// restored state continues bit for bit), or from its recorded trajectory.
    fn leader_heading(&self) -> HeadingSample {
        match &self.st.scenario.leader {
            LeaderModel::Scripted(p) => p.heading.at(self.st.leader.s),
            LeaderModel::Recorded(r) => r.at(self.time(), 0).1,
        }
    }

    fn kinematics(&self) -> LeaderKinematics {
        match &self.st.scenario.leader {
            LeaderModel::Scripted(p) => p.kinematics(self.time(), &self.st.leader),
            LeaderModel::Recorded(r) => r.kinematics(self.time()),
        }
    }

    /// The true values of the measured signals, given the follower's `(sin psi, cos psi)`.
    fn measurable(&self, trig: (f64, f64), vxl: f64) -> Measurement {
        let (f, l, h) = (&self.st.follower, &self.st.leader, &self.heading);
        let fp = Pose { x: f.x, y: f.y, psi: f.psi, sin: trig.0, cos: trig.1 };
        let lp = Pose { x: l.x, y: l.y, psi: h.psi, sin: h.sin, cos: h.cos };
        let rel = geometry(&fp, &lp, &self.cfg.vehicle);
        Measurement { vxl, vxs: f.vx, psi_s: f.psi, rs: f.r, vys: f.vy, dxr: rel.dxr, dyr: rel.dyr, psi_r: rel.psi_r }
    }

    /// The plant's exact state now.
    pub fn truth(&self) -> Truth {
        let (f, l) = (self.st.follower, self.st.leader);
        let veh = &self.cfg.vehicle;
        let k = self.kinematics();
        let rel = geometry(&f.pose(), &Pose { x: l.x, y: l.y, psi: k.psi, sin: k.sin_psi, cos: k.cos_psi }, veh);
        let motion = PairMotion { vxl: k.v, rl: k.yaw_rate, vxl_dot: k.accel, rl_dot: k.yaw_accel, vxs: f.vx, vys: f.vy, rs: f.r };
        let d = self.model.derivative(&f, f.psi.sin_cos(), &self.applied());
        let (road_lateral, road_lateral_leader, road_heading) = match &self.st.scenario.leader {
            LeaderModel::Scripted(_) => {
                let lateral = self.st.scenario.leader_lateral + l.lane_offset + rel.dyr;
                (lateral, lateral - rel.dyr, k.psi - k.psi_lane)
            }
            LeaderModel::Recorded(r) => {
                let (sin, cos) = f.psi.sin_cos();
                let p = r.road((f.x + veh.lf * cos, f.y + veh.lf * sin), self.time());
                (p.lateral, p.lateral_leader, p.heading)
            }
        };
        Truth {
            t: self.time(),
            follower: f,
            leader: l,
            leader_kin: k,
            rel,
            rates: rates(&rel, &motion, veh),
            accel: d.vx,
            lateral_accel: d.vy + f.vx * f.r,
            road_lateral,
            road_lateral_leader,
            road_heading,
        }
    }

    /// Advances one control period holding `cmd` (saturated to the actuators' ranges), which
    /// reaches the plant through the actuators. A non-finite command is rejected and leaves the
    /// state unchanged.
    pub fn step(&mut self, cmd: Command) -> Result<()> {
        for (name, v) in [("command.torque", cmd.torque), ("command.steering", cmd.steering)] {
            if !v.is_finite() {
                return Err(Error::NonFiniteAction { field: name.into(), value: v });
            }
        }
        let cmd = self.cfg.vehicle.saturate(cmd);
        let model = self.model;
        // Restart the leader's heading chain exactly at every control step, so that a restored
        // state continues bit for bit.
        self.heading = self.leader_heading();
        let mut vxl;
        self.st.command = cmd;
        for _ in 0..self.substeps {
            let t = self.time();
            let cmd = if self.ideal_actuators { cmd } else { self.st.actuators.update(cmd) };
            // Follower: RK4 in the global frame, stage trigonometry from the step's start.
            let f0 = self.st.follower;
            let trig0 = f0.psi.sin_cos();
            let rhs = |_t: f64, x: &SVector<f64, 6>| {
                let s = VehicleState::from_vector(x);
                model.derivative(&s, sin_cos_near(s.psi, f0.psi, trig0), &cmd).to_vector()
            };
            let mut f1 = VehicleState::from_vector(&rk4(rhs, t, &f0.to_vector(), self.dt));
            // No reversing: a car braking to a stop stays stopped (MODEL.md "Low speed").
            f1.vx = f1.vx.max(0.0);
            self.st.follower = f1;
            (self.st.leader, self.heading, vxl) = match &self.st.scenario.leader {
                // Scripted: exact distance, Simpson in space.
                LeaderModel::Scripted(p) => p.advance(t, self.dt, &self.st.leader, &self.heading),
                LeaderModel::Recorded(r) => {
                    let (leader, heading, v, hint) = r.at(t + self.dt, self.hint);
                    self.hint = hint;
                    (leader, heading, v)
                }
            };
            self.st.step += 1;
            let truth = self.measurable(sin_cos_near(f1.psi, f0.psi, trig0), vxl);
            let meas = self.st.sensors.measure(&truth, self.st.step);
            self.st.observers.update(&meas, self.dt);
        }
        Ok(())
    }
}
