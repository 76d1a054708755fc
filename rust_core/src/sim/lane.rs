//! One env of a [`Sim`], read on its own: a lane's view of the cars (its followers' inputs,
//! estimates and commands, its exact truths, its restorable state), the same functions whether
//! the sim holds one env or a lane group of a batch.

use crate::control::smc::ControllerInput;
use crate::leader::scripted::LeaderPath;
use crate::leader::{LeaderKinematics, LeaderModel, LeaderState, Scenario};
use crate::model::lanes::Real;
use crate::model::pose::Pose;
use crate::model::relative::{PairMotion, geometry_between, rates};
use crate::model::vehicle::{Command, VehicleParams, VehicleState};
use crate::sensing::observer::Estimates;
use crate::sensing::v2v::V2vLink;
use crate::sim::traffic::across_road;
use crate::sim::{Env, FollowerState, Sim, SimParams, SimState, Truth};

/// Lane `j` of a sim: one env's leader and followers.
#[derive(Debug, Clone, Copy)]
pub struct Lane<'a, L: Real> {
    pub(super) sim: &'a Sim<L>,
    pub(super) j: usize,
}

/// A point `me` at station `behind` across a scripted leader's road, from a point `ahead` at
/// `station` whose offset across it is `lateral`, at the road's heading at their midpoint's
/// station (exact on straight roads whatever the cars' headings, to the chord's second order
/// on curves): the offset and the road's heading at `behind`.
fn along_road(path: &LeaderPath, (ahead, lateral, station): ((f64, f64), f64, f64), (me, behind): ((f64, f64), f64)) -> (f64, f64) {
    let (sin, cos) = path.road_heading(0.5 * (behind + station)).sin_cos();
    (lateral - (me.0 - ahead.0) * sin + (me.1 - ahead.1) * cos, path.road_heading(behind))
}

/// Where a follower is on the road, as a lane camera sees it ([`Lane::road_position`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoadPosition {
    /// The front axle across the road, in [`Truth::road_lateral`]'s reference [m].
    pub lateral: f64,
    /// The road's heading there [rad].
    pub heading: f64,
    /// The road's curvature there [1/m] (0 on recorded leaders' roads).
    pub curvature: f64,
}

impl<'a, L: Real> Lane<'a, L> {
    /// Follower `i`'s position on the road, from the env's truths `t` (every follower's, in
    /// order): behind a scripted leader its front axle located on the road's centre line
    /// ([`LeaderPath::locate`]), exact where [`Truth::road_lateral`] is to first order (the
    /// pair, which keeps that for the benchmark's `off_road`) or to the chord's second order;
    /// a recorded leader's as [`Truth::road_lateral`] has it.
    pub fn road_position(&self, t: &[Truth], i: usize) -> RoadPosition {
        let env = self.env();
        let LeaderModel::Scripted(path) = &env.scenario.leader else {
            return RoadPosition { lateral: t[i].road_lateral, heading: t[i].road_heading, curvature: 0.0 };
        };
        // The first guess of the station steps back from the leader's by each car's `dxr`, as
        // in `truths`.
        let guess = t[0].leader.s - env.p.leader.lr + t[0].rel.dxr;
        let guess = (1..=i).fold(guess, |s, k| s + t[k].rel.dxr - (env.models[k - 1].params.lf + env.models[k - 1].params.lr));
        let (f, lf) = (&t[i].follower, env.models[i].params.lf);
        let me = (f.x + lf * f.psi.cos(), f.y + lf * f.psi.sin());
        let leader = self.leader();
        let (lateral, station, heading) = path.locate(&leader, env.scenario.leader_lateral, me, guess);
        RoadPosition { lateral, heading, curvature: self.scenario().road_curvature(station) }
    }

    /// The env's own parts.
    fn env(&self) -> &'a Env {
        &self.sim.envs[self.j]
    }

    /// Number of followers.
    #[allow(clippy::len_without_is_empty)] // a platoon, never empty
    pub fn len(&self) -> usize {
        self.sim.len()
    }

    /// The car of follower `i`.
    pub fn vehicle(&self, i: usize) -> &'a VehicleParams {
        &self.env().models[i].params
    }

    /// The scenario.
    pub fn scenario(&self) -> &'a Scenario {
        &self.env().scenario
    }

    /// Its sections of the configuration.
    pub fn params(&self) -> &'a SimParams {
        &self.env().p
    }

    /// The leader's state.
    pub fn leader(&self) -> LeaderState {
        self.env().leader
    }

    /// Time [s].
    pub fn time(&self) -> f64 {
        self.env().step as f64 * self.sim.dt
    }

    /// Whether the scenario has run its duration.
    pub fn finished(&self) -> bool {
        self.time() >= self.env().scenario.duration - 0.5 * self.sim.dt
    }

    /// The command follower `i` holds (after saturation).
    pub fn command(&self, i: usize) -> Command {
        self.sim.rows[i].command.lane(self.j)
    }

    /// What follower `i`'s actuators apply to its plant now (the command itself while
    /// they are ideal).
    pub fn applied(&self, i: usize) -> Command {
        let r = &self.sim.rows[i];
        if L::mask_lane(r.ideal_actuators, self.j) { r.command.lane(self.j) } else { r.lag.lane(self.j) }
    }

    /// The mean of the commands still in follower `i`'s dead time (the command it holds without
    /// one).
    pub fn pending(&self, i: usize) -> Command {
        self.env().actuators[i].pending_mean().unwrap_or_else(|| self.command(i))
    }

    /// What follower `i`'s controller may read: its sensors, observers and V2V.
    pub fn input(&self, i: usize) -> ControllerInput {
        let meas = self.sim.rows[i].held.lane(self.j);
        ControllerInput { meas, est: self.estimates(i), predecessor_accel: self.env().v2v[i].as_ref().map(V2vLink::received) }
    }

    /// Follower `i`'s observers' estimates.
    pub fn estimates(&self, i: usize) -> Estimates {
        let r = &self.sim.rows[i];
        let [dxr, dyr, psi_r] = r.observers.lane(self.j);
        let m = r.held.lane(self.j);
        Estimates {
            dxr_dot: dxr.v_hat(),
            dyr_dot: dyr.v_hat(),
            psi_r_dot: psi_r.v_hat(),
            yaw_rate_leader: psi_r.v_hat() + m.rs,
            heading_leader: m.psi_r + m.psi_s,
            converged: [dxr.converged(), dyr.converged(), psi_r.converged()],
        }
    }

    /// Follower `i`'s observers' estimates of their signals themselves (`dxr`, `dyr`, `psi_r`,
    /// not their rates): the readings as the observers track them.
    pub fn signal_estimates(&self, i: usize) -> [f64; 3] {
        self.sim.rows[i].observers.channels.map(|c| c.y_hat().lane(self.j))
    }

    /// Whether the plant's state is finite.
    pub fn is_finite(&self) -> bool {
        self.sim.rows.iter().all(|r| r.vehicle.lane(self.j).is_finite()) && self.env().leader.is_finite()
    }

    /// Which car ahead the first follower tracks: 0 the scenario's leader, `k` its traffic car
    /// `k - 1` ([`crate::sensing::target`]).
    pub fn target(&self) -> usize {
        self.env().target
    }

    /// Whether the target switched at the end of the last control period.
    pub fn switched(&self) -> bool {
        self.env().switched_at == Some(self.env().step)
    }

    /// Every car ahead (the leader, then the scenario's traffic): CG position and heading
    /// `(x, y, psi)`.
    pub fn cars_ahead(&self) -> Vec<(f64, f64, f64)> {
        self.sim.cars_ahead(self.j).iter().map(|(p, _, _)| (p.x, p.y, p.psi)).collect()
    }

    /// A copy of the full state, to branch rollouts.
    pub fn state(&self) -> SimState {
        let env = self.env();
        let followers = self
            .sim
            .rows
            .iter()
            .enumerate()
            .map(|(i, r)| {
                let held = r.held.lane(self.j);
                let mut actuators = env.actuators[i].clone();
                actuators.applied = r.lag.lane(self.j);
                FollowerState {
                    vehicle: r.vehicle.lane(self.j),
                    observers: env.observers[i].with_state(r.observers.lane(self.j), &held),
                    sensors: env.sensors[i].with_last(held),
                    command: r.command.lane(self.j),
                    actuators,
                    v2v: env.v2v[i].clone(),
                }
            })
            .collect();
        SimState {
            scenario: env.scenario.clone(),
            step: env.step,
            leader: env.leader,
            followers,
            traffic: env.traffic.iter().map(|c| c.st).collect(),
            target: env.target,
            switched_at: env.switched_at,
            path_lane: env.path_lane,
        }
    }

    /// The leader's motion now.
    pub(super) fn kinematics(&self) -> LeaderKinematics {
        // Between control periods the env's heading is its exact one at the leader's distance.
        let (env, t) = (self.env(), self.time());
        match (&env.scenario.leader, self.sim.leaders.speed_at(self.j, t)) {
            (LeaderModel::Scripted(path), Some((v, a))) => path.kinematics_of(v, a, &env.heading),
            (leader, _) => leader.kinematics_at(t, &env.heading),
        }
    }

    /// Follower `i`'s derivative under its applied command.
    pub(super) fn derivative(&self, i: usize) -> VehicleState {
        let f = self.sim.rows[i].vehicle.lane(self.j);
        self.env().models[i].derivative(&f, f.psi.sin_cos(), &self.applied(i))
    }

    /// The plant's exact state now of every follower (`out[i]`) and its predecessor.
    pub fn truths(&self, out: &mut [Truth]) {
        let env = self.env();
        let k0 = self.kinematics();
        let time = self.time();
        // Scripted roads behind the first follower: the station of the car in front's front
        // axle along the leader's path, and that front axle.
        let (mut station, mut front) = (0.0, (0.0, 0.0));
        let n = self.sim.len();
        // Each car's exact trigonometry and derivative, once (the car in front's carried over).
        let mut ahead: Option<(VehicleState, VehicleState, (f64, f64))> = None;
        for i in 0..out.len().min(n) {
            let f = self.sim.rows[i].vehicle.lane(self.j);
            let p = &env.models[i].params;
            let (l, k, lr) = match ahead {
                None if env.target > 0 => {
                    let (car, c) = (&env.traffic[env.target - 1], &env.scenario.traffic[env.target - 1]);
                    (car.st, c.path.kinematics_at(time, &car.h), env.p.leader.lr)
                }
                None => (env.leader, k0, env.p.leader.lr),
                Some((v, dv, (sin_psi, cos_psi))) => {
                    let d = out[i - 1].accel;
                    let road = out[i - 1].road_heading;
                    let k = LeaderKinematics { v: v.vx, accel: d, psi: v.psi, sin_psi, cos_psi, yaw_rate: v.r, yaw_accel: dv.r, psi_lane: v.psi - road, lateral_speed: v.vy };
                    (LeaderState { x: v.x, y: v.y, ..Default::default() }, k, env.models[i - 1].params.lr)
                }
            };
            let trig = f.psi.sin_cos();
            let pose = Pose { x: f.x, y: f.y, psi: f.psi, sin: trig.0, cos: trig.1 };
            let rel = geometry_between(&pose, p.lf, &Pose { x: l.x, y: l.y, psi: k.psi, sin: k.sin_psi, cos: k.cos_psi }, lr);
            let motion = PairMotion { vxl: k.v, rl: k.yaw_rate, vxl_dot: k.accel, rl_dot: k.yaw_accel, vxs: f.vx, vys: f.vy, rs: f.r, vyl: k.lateral_speed };
            let d = env.models[i].derivative(&f, trig, &self.applied(i));
            ahead = Some((f, d, trig));
            let (road_lateral, road_lateral_leader, road_heading) = match &env.scenario.leader {
                // The pair: across the road, the follower sits where the leader does plus `dyr`
                // (to the angles' first order: off by `gap psi_lane` while the leader changes
                // lanes; kept, as the pair's numbers are the paper's).
                LeaderModel::Scripted(_) if n == 1 && env.traffic.is_empty() => {
                    let lateral = env.scenario.leader_lateral + l.lane_offset + rel.dyr;
                    (lateral, lateral - rel.dyr, k.psi - k.psi_lane)
                }
                // With other cars (the protocols' straight roads), exactly: the front axle's
                // offset across the road from the tracked car's CG, at the road's heading there.
                LeaderModel::Scripted(_) if n == 1 => {
                    let start = if env.target > 0 { env.scenario.traffic[env.target - 1].lateral } else { env.scenario.leader_lateral };
                    let (road, car) = (k.psi - k.psi_lane, start + l.lane_offset);
                    let me = (f.x + p.lf * trig.1, f.y + p.lf * trig.0);
                    (across_road(car, (l.x, l.y), road, me), car, road)
                }
                // A string, along the road: each front axle's offset across the road from the car
                // in front's (the leader's CG for the first) at the road's heading at their
                // midpoint's station, exact on straight roads whatever the cars' headings (and
                // to the chord's second order on curves); the stations step back by each car's
                // `dxr`.
                LeaderModel::Scripted(path) => {
                    let (behind, ahead, ahead_lateral) = if i == 0 {
                        station = l.s;
                        (l.s - env.p.leader.lr + rel.dxr, (l.x, l.y), env.scenario.leader_lateral + l.lane_offset)
                    } else {
                        let q = &env.models[i - 1].params;
                        (station - (q.lf + q.lr) + rel.dxr, front, out[i - 1].road_lateral)
                    };
                    let me = (f.x + p.lf * trig.1, f.y + p.lf * trig.0);
                    let (lateral, heading) = along_road(path, (ahead, ahead_lateral, station), (me, behind));
                    station = behind;
                    front = me;
                    (lateral, ahead_lateral, heading)
                }
                LeaderModel::Recorded(r) => {
                    let (sin, cos) = trig;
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
                target: if i == 0 { env.target } else { 0 },
                switched: i == 0 && self.switched(),
            };
        }
    }
}
