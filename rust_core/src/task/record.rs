//! The one record of an episode: every follower's diagnostics at every control step, the
//! rewards and actions that led to each row, and why the episode ended ([`Record`]); produced by
//! one function, [`run_to_end`], from anything that plays an episode step by step ([`Episode`]): a
//! task driven by a controller ([`Driven`]: the paper's checks, string stability) or a recorded
//! follower's replay ([`Replay`]: the recorded-driver baseline).

use crate::error::{Result, inconsistent};
use crate::leader::LeaderModel;
use crate::leader::recorded::RecordedLeader;
use crate::model::pose::Pose;
use crate::model::relative::{PairMotion, geometry, rates};
use crate::model::vehicle::{Command, VehicleParams, VehicleState};
use crate::sensing::observer::Estimates;
use crate::sim::Truth;
use crate::task::Task;
use crate::task::info::{INFO_FIELDS, INFO_LEN, info_row};
use crate::task::reward::step_terms;
use crate::task::termination::{TerminationReason, decide};

/// One episode of a leader and its followers, as recorded.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Record {
    /// Followers recorded at every step.
    pub followers: usize,
    /// The diagnostics of [`INFO_FIELDS`]: `(steps + 1) * followers` rows, step by step, the
    /// first step's rows the episode's start.
    pub rows: Vec<[f64; INFO_LEN]>,
    /// The reward of each follower at each step, `steps * followers`.
    pub rewards: Vec<f64>,
    /// The normalized action each follower acted with at each step, `steps * followers`.
    pub actions: Vec<[f64; 2]>,
    /// Why the episode ended early: the first failure in the string (`None`: it ran to its end).
    pub reason: Option<TerminationReason>,
}

impl Record {
    /// An empty record of `followers` followers.
    pub fn new(followers: usize) -> Self {
        Self { followers, ..Default::default() }
    }

    /// A record of one follower from its rows alone (`rows[k]` after `k` steps).
    pub fn of_rows(rows: Vec<[f64; INFO_LEN]>) -> Self {
        Self { followers: 1, rows, ..Default::default() }
    }

    /// Control steps recorded.
    pub fn steps(&self) -> usize {
        (self.rows.len() / self.followers.max(1)).saturating_sub(1)
    }

    /// Follower `i`'s diagnostic `name` at every recorded step (the start first).
    pub fn column(&self, name: &str, i: usize) -> Result<Vec<f64>> {
        let j = INFO_FIELDS.iter().position(|&f| f == name).ok_or_else(|| inconsistent("", "column", format!("unknown column {name:?}")))?;
        Ok(self.rows.iter().skip(i).step_by(self.followers.max(1)).map(|r| r[j]).collect())
    }

    /// Follower `i`'s observers' rms errors after `t0` seconds: `dxr'`, `dyr'`, `psi_r'` and the
    /// leader's yaw rate ([`OBSERVERS`]).
    pub fn observer_rms(&self, i: usize, t0: f64) -> Result<[f64; 4]> {
        let t = self.column("t", i)?;
        let mut out = [0.0; 4];
        for (o, (_, est, truth)) in out.iter_mut().zip(OBSERVERS) {
            let (e, x) = (self.column(est, i)?, self.column(truth, i)?);
            let sq: Vec<f64> = (0..t.len()).filter(|&k| t[k] >= t0).map(|k| (e[k] - x[k]).powi(2)).collect();
            *o = (sq.iter().sum::<f64>() / sq.len().max(1) as f64).sqrt();
        }
        Ok(out)
    }
}

/// The observers whose errors [`Record::observer_rms`] reports: name, estimate and true value.
pub const OBSERVERS: [(&str, &str, &str); 4] = [
    ("dxr'", "dxr_dot_est", "dxr_dot_true"),
    ("dyr'", "dyr_dot_est", "dyr_dot_true"),
    ("psi_r'", "psi_r_dot_est", "psi_r_dot_true"),
    ("leader yaw rate", "yaw_rate_leader_est", "yaw_rate_leader_true"),
];

/// Something that plays an episode one control step at a time.
pub trait Episode {
    /// Followers it records.
    fn followers(&self) -> usize;
    /// Appends every follower's diagnostics now to `rec.rows`.
    fn record(&self, rec: &mut Record);
    /// One control step: appends every follower's reward and action to `rec`; whether the
    /// episode has ended (with `rec.reason` set where it failed).
    fn advance(&mut self, rec: &mut Record) -> Result<bool>;
}

/// Plays `episode` to its end and records it.
pub fn run_to_end(episode: &mut dyn Episode) -> Result<Record> {
    let mut rec = Record::new(episode.followers());
    episode.record(&mut rec);
    loop {
        let done = episode.advance(&mut rec)?;
        episode.record(&mut rec);
        if done {
            return Ok(rec);
        }
    }
}

/// A task whose agents' actions come from `driver` (given the task, it writes one action per
/// follower; the followers an autopilot drives ignore theirs).
pub struct Driven<'a, D: FnMut(&Task, &mut [[f64; 2]])> {
    /// The task.
    pub task: &'a mut Task,
    /// The actions' source.
    pub driver: D,
}

impl<D: FnMut(&Task, &mut [[f64; 2]])> Episode for Driven<'_, D> {
    fn followers(&self) -> usize {
        self.task.len()
    }

    fn record(&self, rec: &mut Record) {
        rec.rows.extend((0..self.task.len()).map(|i| self.task.info_row(i)));
    }

    fn advance(&mut self, rec: &mut Record) -> Result<bool> {
        let mut actions = vec![[0.0; 2]; self.task.len()];
        (self.driver)(self.task, &mut actions);
        let out = self.task.step_rows(&actions)?;
        for i in 0..self.task.len() {
            rec.rewards.push(self.task.row_terms(i).total());
            rec.actions.push(self.task.row_action(i));
        }
        rec.reason = self.task.reason();
        Ok(out.terminated || out.truncated)
    }
}

/// The recorded follower of a task's trajectory (a human driver in highD or NGSIM, the
/// simulator's own car-following model for traffic), replayed over the task's episode and scored
/// as the task scores its follower. Its pedals and steering are not recorded (the actions are
/// NaN; the steering 0 in the rows and the reward) and no observer runs (the estimates are NaN).
pub struct Replay<'a> {
    task: &'a Task,
    leader: &'a RecordedLeader,
    vehicle: VehicleParams,
    k: usize,
    steps: usize,
    truth: Truth,
    jerk: f64,
    reason: Option<TerminationReason>,
}

impl<'a> Replay<'a> {
    /// The replay of `task`'s episode, if its trajectory has a recorded follower.
    pub fn new(task: &'a Task) -> Option<Self> {
        let LeaderModel::Recorded(r) = &task.sim().scenario().leader else { return None };
        r.track().follower.as_ref()?;
        let vehicle = task.follower_params(0).vehicle;
        let cfg = task.config();
        let steps = (task.sim().scenario().duration * cfg.timing.control_hz).round() as usize;
        let truth = recorded_truth(r, 0.0, &vehicle)?;
        Some(Self { task, leader: r, vehicle, k: 0, steps, truth, jerk: 0.0, reason: None })
    }
}

impl Episode for Replay<'_> {
    fn followers(&self) -> usize {
        1
    }

    fn record(&self, rec: &mut Record) {
        let unobserved = Estimates { dxr_dot: f64::NAN, dyr_dot: f64::NAN, psi_r_dot: f64::NAN, yaw_rate_leader: f64::NAN, heading_leader: f64::NAN, converged: [false; 3] };
        rec.rows.push(info_row(&self.task.config().spacing, &self.truth, &unobserved, Command::default(), self.jerk, 0.0, [0.0; 2], [0.0; 2], self.reason));
    }

    fn advance(&mut self, rec: &mut Record) -> Result<bool> {
        let cfg = self.task.config();
        let dt = cfg.timing.control_dt();
        self.k += 1;
        let truth = recorded_truth(self.leader, self.k as f64 * dt, &self.vehicle).ok_or_else(|| inconsistent("", "trajectory", "the recorded follower ends before its leader"))?;
        self.jerk = (truth.accel - self.truth.accel) / dt;
        self.truth = truth;
        self.reason = decide(&cfg.termination, self.task.sim().scenario().edges, &truth, true);
        rec.rewards.push(step_terms(&cfg.reward, &cfg.spacing, &truth, self.reason, self.jerk, 0.0, dt).total());
        rec.actions.push([f64::NAN; 2]);
        rec.reason = self.reason;
        Ok(self.reason.is_some() || self.k >= self.steps)
    }
}

/// The pair of a recorded leader and its recorded follower `tau` seconds into the episode.
fn recorded_truth(r: &RecordedLeader, tau: f64, v: &VehicleParams) -> Option<Truth> {
    let track = r.track();
    let f = track.follower_at(r.t0 + tau)?;
    let (leader, heading, _, _) = r.at(tau, 0);
    let k = r.kinematics(tau);
    let follower = VehicleState { x: f.x, y: f.y, psi: f.psi, vx: f.v, vy: f.v_lat, r: f.r };
    let rel = geometry(&follower.pose(), &Pose { x: leader.x, y: leader.y, psi: heading.psi, sin: heading.sin, cos: heading.cos }, v);
    let motion = PairMotion { vxl: k.v, rl: k.yaw_rate, vxl_dot: k.accel, rl_dot: k.yaw_accel, vxs: f.v, vys: f.v_lat, rs: f.r, vyl: 0.0 };
    let (sin, cos) = f.psi.sin_cos();
    let road = r.road((f.x + v.lf * cos, f.y + v.lf * sin), tau);
    Some(Truth {
        t: tau,
        follower,
        leader,
        leader_kin: k,
        rel,
        rates: rates(&rel, &motion, v),
        accel: f.accel,
        lateral_accel: f.v * f.r,
        road_lateral: road.lateral,
        road_lateral_leader: road.lateral_leader,
        road_heading: road.heading,
        ..Default::default()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_are_per_follower_and_unknown_ones_are_errors() {
        let mut rows = vec![[0.0; INFO_LEN]; 6];
        for (k, r) in rows.iter_mut().enumerate() {
            r[0] = k as f64;
        }
        let rec = Record { followers: 2, rows, ..Default::default() };
        assert_eq!(rec.steps(), 2);
        assert_eq!(rec.column("t", 1).unwrap(), vec![1.0, 3.0, 5.0]);
        assert!(rec.column("nope", 0).unwrap_err().to_string().contains("\"nope\""));
    }
}
