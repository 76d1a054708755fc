//! One-env sims gathered into the lanes of one, and taken back out: the batch steps groups of
//! envs as one [`Sim`] of `L::LANES` lanes, each lane the exact state of one env; and what a lane
//! group alone does before its physics steps (fetching its delay lines ahead).

use crate::error::{Error, Result, inconsistent};
use crate::leader::lanes::LeaderLanes;
use crate::model::lanes::{LaneMask, Real, WIDTH, Wide};
use crate::model::vehicle::{Command, Plant, VehicleModel, VehicleState};
use crate::sensing::observer::{Channel, ObserverLanes, Observers};
use crate::sensing::sensors::Measurement;
use crate::sim::{Env, FollowerState, Row, Sim};

impl Env {
    /// Brings follower `i`'s delay lines' slots of the next `steps` physics steps into the cache
    /// (its sensors', its actuators' dead time and its V2V link's, those it has).
    #[inline]
    fn prefetch_delays(&self, i: usize, steps: usize) {
        self.sensors[i].prefetch(steps);
        self.actuators[i].prefetch(steps);
        if let Some(link) = &self.v2v[i] {
            link.prefetch(steps);
        }
    }
}

impl Sim<Wide> {
    /// The delay lines' slots of the control period's physics steps, asked for at once for the
    /// lanes in `active` before the steps: in a batch each was a miss to memory. Lane groups
    /// only: a single env's state stays in cache between its steps.
    pub(super) fn prefetch_delays(&self, active: LaneMask<WIDTH>) {
        for (i, row) in self.rows.iter().enumerate() {
            let delayed = row.delays & active;
            if Wide::any(delayed) {
                for j in (0..WIDTH).filter(|&j| Wide::mask_lane(delayed, j)) {
                    self.envs[j].prefetch_delays(i, self.substeps as usize);
                }
            }
        }
    }
}

impl<L: Real> Row<L> {
    /// Copies the state (not the parameters) of every lane from `o`.
    fn copy_state_from(&mut self, o: &Self) {
        (self.vehicle, self.trig, self.command, self.lag, self.held) = (o.vehicle, o.trig, o.command, o.lag, o.held);
        self.observers.channels = o.observers.channels;
    }

    /// Follower `i` of the one env `env` in state `f` (lanes: one).
    pub(super) fn of(env: &Env, i: usize, f: &FollowerState) -> Self {
        let mut r = Self::gather(&[env], i);
        r.vehicle.set_lane(0, &f.vehicle);
        let (sin, cos) = f.vehicle.psi.sin_cos();
        r.trig = (L::splat(sin), L::splat(cos));
        r.command.set_lane(0, &f.command);
        r.lag.set_lane(0, &f.actuators.applied);
        r.held.set_lane(0, &f.sensors.last());
        r
    }

    /// Follower `i` of each env of `envs` (one per lane), its state taken from their parts.
    fn gather(envs: &[&Env], i: usize) -> Self {
        let lane = |g: &dyn Fn(&Env) -> f64| L::from_fn(|j| g(envs[j]));
        let mask = |g: &dyn Fn(&Env) -> bool| L::mask_from_fn(|j| g(envs[j]));
        let models: Vec<&VehicleModel> = envs.iter().map(|e| &e.models[i]).collect();
        let observers: Vec<&Observers> = envs.iter().map(|e| &e.observers[i]).collect();
        Self {
            vehicle: VehicleState::default().splat(),
            trig: (L::splat(0.0), L::splat(1.0)),
            command: Command { torque: L::splat(0.0), steering: L::splat(0.0) },
            lag: Command { torque: lane(&|e| e.actuators[i].applied.torque), steering: lane(&|e| e.actuators[i].applied.steering) },
            lag_gain: Command { torque: lane(&|e| e.actuators[i].gain().0), steering: lane(&|e| e.actuators[i].gain().1) },
            steering_step_max: lane(&|e| e.actuators[i].steering_step_max().unwrap_or(f64::INFINITY)),
            ideal_actuators: mask(&|e| e.ideal[i]),
            dead_time: mask(&|e| e.actuators[i].has_dead_time()),
            ideal_sensors: mask(&|e| e.sensors[i].is_ideal()),
            delays: mask(&|e| !e.sensors[i].is_ideal() || e.actuators[i].has_dead_time() || e.v2v[i].is_some()),
            plant: Plant::gather(&models),
            lf: lane(&|e| e.models[i].params.lf),
            lr: lane(&|e| e.models[i].params.lr),
            observers: ObserverLanes::gather(&observers),
            held: Measurement::default().splat(),
        }
    }
}

impl<L: Real> Sim<L> {
    /// `L::LANES` one-env sims stepped together (each lane one of `sims`); they must share
    /// their rates and number of followers.
    pub fn gather(sims: &[&Sim]) -> Result<Self> {
        if sims.len() != L::LANES {
            return Err(Error::Shape { field: "sims".into(), got: sims.len(), expected: L::LANES });
        }
        let (dt, substeps, n) = (sims[0].dt, sims[0].substeps, sims[0].len());
        if sims.iter().any(|s| s.dt != dt || s.substeps != substeps || s.len() != n) {
            return Err(inconsistent("", "timing", "the envs stepped together must share their rates and followers"));
        }
        let mut out = Self { envs: sims.iter().map(|s| s.envs[0].clone()).collect(), rows: Vec::with_capacity(n), leaders: LeaderLanes::default(), leader_lr: L::splat(0.0), dt, substeps, traffic: false };
        let envs: Vec<&Env> = out.envs.iter().collect();
        out.rows = (0..n).map(|i| Row::gather(&envs, i)).collect();
        for (j, s) in sims.iter().enumerate() {
            out.copy_lane(j, s);
            out.load_leader(j);
        }
        out.traffic = sims.iter().any(|s| s.traffic);
        Ok(out)
    }

    /// Replaces lane `j` by the one-env `sim` (of the same rates and followers).
    pub fn put(&mut self, j: usize, sim: &Sim) -> Result<()> {
        if sim.dt != self.dt || sim.substeps != self.substeps || sim.len() != self.len() {
            return Err(inconsistent("", "timing", "the envs stepped together must share their rates and followers"));
        }
        self.envs[j] = sim.envs[0].clone();
        let envs: Vec<&Env> = self.envs.iter().collect();
        let rows: Vec<Row<L>> = (0..self.len()).map(|i| Row::gather(&envs, i)).collect();
        let old = std::mem::replace(&mut self.rows, rows);
        // Every other lane keeps its state; lane j takes the sim's.
        for (new, old) in self.rows.iter_mut().zip(&old) {
            new.copy_state_from(old);
        }
        self.copy_lane(j, sim);
        self.load_leader(j);
        self.traffic = self.envs.iter().any(|e| !e.traffic.is_empty());
        Ok(())
    }

    /// Lane `j` as a one-env sim.
    pub fn take(&self, j: usize) -> Sim {
        let env = &self.envs[j];
        Sim::of_state(&env.p, env.models.clone(), env.ideal.clone(), self.lane(j).state())
    }

    /// Copies the hot state of the one-env `sim` into lane `j`.
    fn copy_lane(&mut self, j: usize, sim: &Sim) {
        for (row, src) in self.rows.iter_mut().zip(&sim.rows) {
            row.set_cars(j, &src.cars(0));
        }
    }

    /// Lane `j`'s cars take lane `k`'s state.
    pub(super) fn copy_cars(&mut self, k: usize, j: usize) {
        for row in &mut self.rows {
            let cars = row.cars(k);
            row.set_cars(j, &cars);
        }
    }
}

/// One lane of a row's hot state.
struct CarLane {
    vehicle: VehicleState,
    trig: (f64, f64),
    command: Command,
    lag: Command,
    held: Measurement,
    observers: [Channel; 3],
}

impl<L: Real> Row<L> {
    /// Lane `k`'s hot state (plant, commands, lags, readings, observers).
    fn cars(&self, k: usize) -> CarLane {
        CarLane {
            vehicle: self.vehicle.lane(k),
            trig: (self.trig.0.lane(k), self.trig.1.lane(k)),
            command: self.command.lane(k),
            lag: self.lag.lane(k),
            held: self.held.lane(k),
            observers: self.observers.lane(k),
        }
    }

    /// Lane `j`'s hot state becomes `c`.
    fn set_cars(&mut self, j: usize, c: &CarLane) {
        self.vehicle.set_lane(j, &c.vehicle);
        self.trig.0.set_lane(j, c.trig.0);
        self.trig.1.set_lane(j, c.trig.1);
        self.command.set_lane(j, &c.command);
        self.lag.set_lane(j, &c.lag);
        self.held.set_lane(j, &c.held);
        self.observers.set_lane(j, &c.observers);
    }
}
