//! The car-following task on top of a [`Sim`]: one file per stage of a control step, each owning
//! its table and its function ([`action`], [`observation`], [`reward`], [`termination`],
//! [`info`]), the configuration that gathers every stage's section ([`config`]), the draws of an
//! episode ([`randomize`], [`episode`]) and the record of one ([`record`]). [`Task`] only
//! sequences them; the Python environments are thin shells over it.

pub mod action;
pub mod config;
pub mod episode;
pub mod info;
pub mod observation;
pub mod randomize;
pub mod record;
pub mod reward;
pub mod termination;

use std::sync::Arc;

use serde::{Deserialize, Serialize};
use smallvec::smallvec;

use crate::control::autopilot::{AutopilotSteering, Pilot, steer_on_trail};
use crate::control::smc::{ControllerInput, ControllerState};
use crate::control::safety::SafetyFilter;
use crate::control::trail::Trail;
use crate::error::{Error, Result};
use crate::leader::recorded::TrajectorySet;
use crate::leader::{LeaderModel, Scenario};
use crate::model::lanes::Real;
use crate::model::pose::wrap_angle;
use crate::model::vehicle::{Command, VehicleParams, VehicleState};
use crate::sensing::lane::{LaneCamera, LaneReading};
use crate::sensing::sensors::Measurement;
use crate::road::RoadOutline;
use crate::sim::platoon::{FollowerParams, MAX_FOLLOWERS, PerFollower, line_up};
use crate::sim::{Lane, Sim, SimState, Truth};
use crate::task::action::{action_to_command, command_to_action};
use crate::task::episode::{Draw, EpisodeState, FollowerEpisode, noise_seed, nominal_vehicle};
use crate::task::info::{INFO_LEN, info_row};
use crate::task::observation::{Extras, ObservationMode, extras_into, scale_into, values};
use crate::task::randomize::EpisodeParams;
use crate::task::reward::{RewardTerms, step_terms, string_terms};
use crate::task::termination::{TerminationReason, decide};

pub use config::Config;
pub use info::INFO_FIELDS;

/// What one step returns besides the observation (of the primary follower: the pair's, or the
/// agent's in a platoon; every follower's are in [`Task::row_terms`] and [`Task::row_reason`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepOutcome {
    /// The reward (sum of `terms`).
    pub reward: f64,
    /// Ended by a failure (anywhere in a platoon).
    pub terminated: bool,
    /// Ended by the scenario's duration.
    pub truncated: bool,
    /// Why it terminated: the primary follower's own failure (`None` while the episode runs, at
    /// its end, or when another car of a platoon failed; [`Task::reason`] is the string's).
    pub reason: Option<TerminationReason>,
    /// The reward's terms.
    pub terms: RewardTerms,
}

/// The complete, restorable state of a [`Task`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskState {
    /// The cars.
    pub sim: SimState,
    /// The episode.
    pub episode: EpisodeState,
}

/// One car-following environment: a leader and one follower (the pair) or a platoon. Its
/// [`TaskCore`] over a one-env [`Sim`]; the batch steps eight cores over one [`Sim`] of eight
/// lanes, through the same functions.
#[derive(Debug, Clone, PartialEq)]
pub struct Task {
    core: TaskCore,
    sim: Sim,
}

/// One env's task apart from its cars: the configuration and the episode's draws, the
/// episode's bookkeeping, the controllers of the followers no agent drives, and the step's
/// scratch. Its functions read the cars from lane `j` of a [`Sim`] of any number type.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct TaskCore {
    /// The configuration as given (validated once, when the task was made), shared by the
    /// envs of a batch made from one and by every episode a task restarts: one copy in cache
    /// for a thousand envs, and none made per reset.
    cfg: Arc<Config>,
    /// The configuration the episode runs: `cfg` with the first follower's and the road's draws
    /// (out of line: a step reads it only for autopilots' trails).
    episode: Box<Config>,
    /// Where recorded leaders come from (the trajectory scenario).
    trajectories: Option<Arc<TrajectorySet>>,
    /// Each follower's physical parameters this episode.
    params: PerFollower<EpisodeParams>,
    st: EpisodeState,
    /// The sim's truths now (derived, kept to spare recomputing them per step).
    truth: PerFollower<Truth>,
    /// The controllers of the followers no agent drives.
    pilots: PerFollower<Option<Pilot>>,
    /// The residual base controllers under the agents' actions (`residual`), per follower.
    bases: PerFollower<Option<Pilot>>,
    /// The safety filters on the agents' commands (`safety`), per follower; empty without the
    /// section.
    filters: PerFollower<Option<SafetyFilter>>,
    /// What each follower's filter did in the current step, `[active, correction]` (scratch;
    /// empty without filters).
    filtered: PerFollower<[f64; 2]>,
    /// The commands of the current step (scratch).
    cmds: PerFollower<Command>,
    /// Each follower's action, controller state and steering before the current step (scratch).
    plan: PerFollower<Plan>,
    /// Each follower's string term of the reward (scratch).
    string: PerFollower<f64>,
}

/// What a step does for one follower, decided before anything moves.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Plan {
    action: [f64; 2],
    own: [f64; 2],
    base: [f64; 2],
    pilot: Option<ControllerState>,
    steering: f64,
}

/// The front axle of follower `i`'s predecessor (the leader, of geometry `leader`, for the
/// first) in truths `t`, `lf(j)` being follower `j`'s.
fn front_of_predecessor(leader: &VehicleParams, t: &[Truth], lf: impl Fn(usize) -> f64, i: usize) -> (f64, f64) {
    if i == 0 {
        let (l, k) = (&t[0].leader, &t[0].leader_kin);
        (l.x + leader.lf * k.cos_psi, l.y + leader.lf * k.sin_psi)
    } else {
        t[i - 1].follower.front_axle(lf(i - 1))
    }
}

impl Task {
    /// A task at the start of an episode of `cfg.scenario` with `seed`.
    pub fn new(cfg: &Config, seed: u64) -> Result<Self> {
        Self::with_trajectories(cfg, None, seed)
    }

    /// A task whose leaders may come from `trajectories` (the trajectory scenario needs them).
    pub fn with_trajectories(cfg: &Config, trajectories: Option<Arc<TrajectorySet>>, seed: u64) -> Result<Self> {
        cfg.validate()?;
        Self::from_valid(cfg, trajectories, seed)
    }

    /// [`Task::with_trajectories`] for a configuration validated already (a batch of envs
    /// sharing one validates it once).
    pub fn from_valid(cfg: &Config, trajectories: Option<Arc<TrajectorySet>>, seed: u64) -> Result<Self> {
        Self::from_shared(Arc::new(cfg.clone()), trajectories, seed)
    }

    /// [`Task::from_valid`] on a configuration shared with other tasks.
    pub(crate) fn from_shared(cfg: Arc<Config>, trajectories: Option<Arc<TrajectorySet>>, seed: u64) -> Result<Self> {
        let draw = Draw::new(&cfg, seed);
        let scenario = draw.scenario(&cfg, trajectories.as_ref(), seed)?;
        TaskCore::start(cfg, trajectories, draw, scenario, seed)
    }

    /// A task on a given scenario (e.g. a user-scripted leader).
    pub fn with_scenario(cfg: &Config, scenario: Scenario, seed: u64) -> Result<Self> {
        cfg.validate()?;
        scenario.validate("scenario")?;
        TaskCore::start(Arc::new(cfg.clone()), None, Draw::new(cfg, seed), scenario, seed)
    }

    /// The task of `core` over `sim`.
    pub(crate) fn of(core: TaskCore, sim: Sim) -> Self {
        Self { core, sim }
    }

    /// Its core and its cars.
    pub(crate) fn into_parts(self) -> (TaskCore, Sim) {
        (self.core, self.sim)
    }

    /// Starts a new episode with `seed` (the random scenario and any randomised parameters are
    /// drawn from it).
    pub fn reset(&mut self, seed: u64) -> Result<()> {
        *self = self.core.restart(seed)?;
        Ok(())
    }

    /// The configuration, as given.
    pub fn config(&self) -> &Config {
        &self.core.cfg
    }

    /// The configuration the episode runs: the given one with its `randomize` draws (the first
    /// follower's and the road's).
    pub fn episode_config(&self) -> &Config {
        &self.core.episode
    }

    /// Number of followers (rows).
    #[allow(clippy::len_without_is_empty)] // a platoon, never empty
    pub fn len(&self) -> usize {
        self.sim.len()
    }

    /// The follower whose row the single-row accessors read: the agent's (the pair's follower, or
    /// `platoon.agent_index`), else the first.
    pub fn primary(&self) -> usize {
        self.core.primary()
    }

    /// The primary follower's physical parameters this episode (drawn by `randomize`, or as
    /// configured).
    pub fn params(&self) -> &EpisodeParams {
        self.core.params()
    }

    /// Follower `i`'s physical parameters this episode.
    pub fn row_params(&self, i: usize) -> &EpisodeParams {
        &self.core.params[i]
    }

    /// The cars.
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// Whether the episode has ended.
    pub fn done(&self) -> bool {
        self.core.st.done
    }

    /// Why the episode terminated, if it did: the first follower of the string that failed.
    pub fn reason(&self) -> Option<TerminationReason> {
        self.core.st.followers.iter().find_map(|f| f.reason)
    }

    /// Why follower `i` ended the episode, if it did (`None` also when another car failed).
    pub fn row_reason(&self, i: usize) -> Option<TerminationReason> {
        self.core.st.followers[i].reason
    }

    /// The primary follower's last reward terms.
    pub fn terms(&self) -> RewardTerms {
        self.core.row_terms(self.primary())
    }

    /// Follower `i`'s last reward terms.
    pub fn row_terms(&self, i: usize) -> RewardTerms {
        self.core.row_terms(i)
    }

    /// Follower `i`'s last (clipped) action, its autopilot's where one drives it.
    pub fn row_action(&self, i: usize) -> [f64; 2] {
        self.core.st.followers[i].last_action
    }

    /// What the primary follower's controller may read now.
    pub fn input(&self) -> ControllerInput {
        self.sim.input_of(self.primary())
    }

    /// One control step of the pair (or of a platoon's one agent) with a normalized action
    /// (clipped to `[-1, 1]`). A non-finite action is rejected and leaves the state unchanged;
    /// so is a step after the episode ended.
    pub fn step(&mut self, action: [f64; 2]) -> Result<StepOutcome> {
        let n = self.len();
        if n == 1 {
            return self.step_rows(&[action]);
        }
        let Some(k) = self.core.cfg.platoon.agent_index.filter(|&k| k >= 1) else {
            return Err(Error::State(format!("a platoon of {n} followers driven by agents takes one action per follower (step_rows)")));
        };
        let mut rows = [[0.0; 2]; MAX_FOLLOWERS as usize];
        rows[k as usize - 1] = action;
        self.step_rows(&rows[..n])
    }

    /// One control step with one normalized action per follower (`actions[i]`, clipped to
    /// `[-1, 1]`; ignored for the followers a controller drives). A non-finite action is
    /// rejected and leaves the state unchanged; so is a step after the episode ended. Any
    /// follower's failure ends the episode for all.
    pub fn step_rows(&mut self, actions: &[[f64; 2]]) -> Result<StepOutcome> {
        self.core.check_step(actions, None)?;
        self.core.plan_commands(self.sim.env(), actions);
        self.sim.step_all(&self.core.cmds)?;
        Ok(self.core.finish_step(self.sim.env()))
    }

    /// Writes the primary follower's observation (scaled, clipped, never NaN) into
    /// `out[..mode.len()]`.
    pub fn observe(&self, out: &mut [f32]) {
        self.observe_row(self.primary(), out);
    }

    /// Writes follower `i`'s observation into `out[..layout.len()]` (see [`Config::layout`]).
    pub fn observe_row(&self, i: usize, out: &mut [f32]) {
        self.core.observe_row(self.sim.env(), i, out);
    }

    /// Writes follower `i`'s privileged (`"full"`) observation into `out[..16]`, whatever the
    /// configured mode: a centralised critic's view.
    pub fn observe_full(&self, i: usize, out: &mut [f32]) {
        self.core.observe_as(self.sim.env(), i, ObservationMode::Full, out);
    }

    /// The primary follower's diagnostics of [`INFO_FIELDS`], in order.
    pub fn info_values(&self) -> [f64; INFO_LEN] {
        self.info_row(self.primary())
    }

    /// Follower `i`'s diagnostics of [`INFO_FIELDS`], in order.
    pub fn info_row(&self, i: usize) -> [f64; INFO_LEN] {
        self.core.info_row(self.sim.env(), i)
    }

    /// The road from `behind` metres behind the leader to `ahead` metres ahead, from the
    /// scenario's own geometry (for drawing).
    pub fn road_outline(&self, behind: f64, ahead: f64) -> RoadOutline {
        let e = &self.core.episode;
        self.sim.scenario().road_outline(&e.road, e.trajectory.corridor, self.sim.leader().s, behind, ahead)
    }

    /// A copy of the full state, to branch rollouts.
    pub fn state(&self) -> TaskState {
        TaskState { sim: self.sim.state(), episode: self.core.st.clone() }
    }

    /// Restores a state taken from a task with the same configuration.
    pub fn set_state(&mut self, mut st: TaskState) -> Result<()> {
        let core = &mut self.core;
        if let LeaderModel::Recorded(r) = &mut st.sim.scenario.leader {
            let set = core.trajectories.as_ref().ok_or_else(|| Error::State("the state replays a recorded leader, but this env has no trajectories".into()))?;
            r.attach(set)?;
        }
        let n = self.sim.len();
        if st.episode.followers.len() != n || st.sim.followers.len() != n {
            return Err(Error::State(format!("the state is of {} followers, this env has {n}", st.episode.followers.len())));
        }
        if st.episode.followers.iter().enumerate().any(|(i, f)| f.pilot.is_some() != core.keeps_state(i))
            || st.episode.trails.len() != core.st.trails.len()
            || st.episode.trails.iter().zip(&core.st.trails).any(|(a, b)| a.is_some() != b.is_some())
        {
            return Err(Error::State("the state's controllers differ from this env's (another platoon.agent_index, controller or steering)".into()));
        }
        let draw = Draw::new(&core.cfg, st.episode.seed);
        if draw.episode == *core.episode && (0..n).all(|i| draw.followers[i].vehicle == *self.sim.vehicle(i)) {
            self.sim.set_state(st.sim)?;
        } else {
            // Another episode's draw of the randomised parameters; nothing changes on an error.
            let starts: Vec<VehicleState> = st.sim.followers.iter().map(|f| f.vehicle).collect();
            let mut sim = Sim::new(&draw.episode.sim_params(), &draw.followers, &starts, st.sim.scenario.clone(), 0)?;
            sim.set_state(st.sim)?;
            self.sim = sim;
            *core.episode = draw.episode;
        }
        core.params = draw.params.into_iter().collect();
        core.st = st.episode;
        self.sim.truths(&mut core.truth);
        Ok(())
    }

    /// Follower `i`'s parameters in the episode running (for the recorded replay).
    pub(crate) fn follower_params(&self, i: usize) -> FollowerParams {
        let e = &self.core.episode;
        FollowerParams { vehicle: *self.sim.vehicle(i), sensors: e.sensors, actuators: e.actuators }
    }
}

/// Checks a step's actions (one per follower, `agents` a bit per follower an agent drives;
/// `env` names the env of a batch in errors) before anything moves: finite where an agent
/// drives, and an episode still running (not `done`).
pub(crate) fn check_actions(actions: &[[f64; 2]], agents: u64, done: bool, env: Option<usize>) -> Result<()> {
    let n = actions.len();
    for (i, a) in actions.iter().enumerate() {
        if agents >> i & 1 == 0 {
            continue;
        }
        for (j, name) in ["torque", "steering"].into_iter().enumerate() {
            if !a[j].is_finite() {
                let at = match (env, n) {
                    (None, 1) => format!("{j}"),
                    (None, _) => format!("{i}, {j}"),
                    (Some(e), 1) => format!("{e}, {j}"),
                    (Some(e), _) => format!("{e}, {i}, {j}"),
                };
                let field = if env.is_some() { format!("actions[{at}] ({name})") } else { format!("action[{at}] ({name})") };
                return Err(Error::NonFiniteAction { field, value: a[j] });
            }
        }
    }
    if done {
        return Err(Error::State(match env {
            None => "the episode has ended; call reset() before step()".into(),
            Some(e) => format!("env {e} has ended its episode; reset it before stepping"),
        }));
    }
    Ok(())
}

impl TaskCore {
    /// The start of an episode of `scenario` with the draws `draw` of `seed`.
    fn start(cfg: Arc<Config>, trajectories: Option<Arc<TrajectorySet>>, draw: Draw, scenario: Scenario, seed: u64) -> Result<Task> {
        let Draw { episode, followers: params, params: drawn } = draw;
        let sim_params = episode.sim_params();
        let first = scenario.follower_start;
        let gap = cfg.platoon.gap.unwrap_or_else(|| cfg.spacing.desired_gap(first.vx));
        let starts = if params.len() == 1 {
            vec![first]
        } else {
            // Along the road at the first follower (on its own heading, which the scenario may
            // draw off the road's, the string would fan out across the lanes).
            let road = Sim::new(&sim_params, &params[..1], &[first], scenario.clone(), 0)?.truth().road_heading;
            line_up(&first, &params, gap, road)
        };
        let sim = Sim::new(&sim_params, &params, &starts, scenario, noise_seed(seed))?;
        let n = sim.len();
        let mut truth: PerFollower<Truth> = smallvec![Truth::default(); n];
        sim.truths(&mut truth);
        let pilots: PerFollower<Option<Pilot>> = (0..n).map(|i| Self::pilot(&cfg, i)).collect();
        let bases: PerFollower<Option<Pilot>> = (0..n).map(|i| Self::base(&cfg, i)).collect();
        let filters: PerFollower<Option<SafetyFilter>> =
            if cfg.safety.is_some() { (0..n).map(|i| Self::filter(&cfg, i)).collect::<Result<_>>()? } else { PerFollower::new() };
        let filtered = smallvec![[0.0; 2]; filters.len()];
        let followers = (0..n)
            .map(|i| FollowerEpisode {
                last_action: [0.0; 2],
                prev_accel: truth[i].accel,
                jerk: 0.0,
                steering_rate: 0.0,
                terms: RewardTerms::default(),
                reason: None,
                pilot: pilots[i].as_ref().or(bases[i].as_ref()).and_then(Pilot::initial_state),
                own_action: [0.0; 2],
                base_action: [0.0; 2],
                filter: [0.0; 2],
            })
            .collect();
        let trails = if cfg.platoon.steering == AutopilotSteering::Trail && pilots.iter().any(Option::is_some) {
            let front = |i: usize| front_of_predecessor(&episode.vehicle, &truth, |j| params[j].vehicle.lf, i);
            (0..n).map(|i| pilots[i].is_some().then(|| Trail::straight(front(i), truth[i].road_heading, truth[i].gap() + 30.0))).collect()
        } else {
            Vec::new()
        };
        let st = EpisodeState { seed, done: false, followers, trails };
        let core = Self {
            cfg,
            episode: Box::new(episode),
            trajectories,
            params: drawn.into_iter().collect(),
            st,
            truth,
            pilots,
            bases,
            filters,
            filtered,
            cmds: smallvec![Command::default(); n],
            plan: smallvec![Plan::default(); n],
            string: smallvec![0.0; n],
        };
        Ok(Task { core, sim })
    }

    /// A new episode of the same configuration with `seed`.
    pub(crate) fn restart(&self, seed: u64) -> Result<Task> {
        Task::from_shared(Arc::clone(&self.cfg), self.trajectories.clone(), seed)
    }

    /// The controller of follower `i`, if no agent drives it: `platoon.controller` on the car it
    /// believes it drives (its nominal car with `controller.model`'s overrides).
    fn pilot(cfg: &Config, i: usize) -> Option<Pilot> {
        if cfg.platoon.is_agent(i) {
            return None;
        }
        let believed = cfg.controller.model.over(&nominal_vehicle(cfg, i));
        Some(Pilot::new(cfg.platoon.controller, &cfg.controller, cfg.spacing, believed, cfg.timing.control_dt()))
    }

    /// The residual base of follower `i`, if an agent drives it over one: `residual.base` on the
    /// car it believes it drives, steering by its own law.
    fn base(cfg: &Config, i: usize) -> Option<Pilot> {
        let r = cfg.residual.as_ref().filter(|_| cfg.platoon.is_agent(i))?;
        let believed = cfg.controller.model.over(&nominal_vehicle(cfg, i));
        Some(Pilot::new(r.base.autopilot(), &cfg.controller, cfg.spacing, believed, cfg.timing.control_dt()))
    }

    /// The safety filter on follower `i`'s commands, if an agent drives it and `safety` is set:
    /// on the car it believes it drives.
    fn filter(cfg: &Config, i: usize) -> Result<Option<SafetyFilter>> {
        match &cfg.safety {
            Some(p) if cfg.platoon.is_agent(i) => Ok(Some(SafetyFilter::new(*p, &cfg.controller.model.over(&nominal_vehicle(cfg, i)))?)),
            _ => Ok(None),
        }
    }

    /// Whether follower `i`'s episode state holds a controller's state (a sliding-mode autopilot
    /// or residual base).
    fn keeps_state(&self, i: usize) -> bool {
        matches!(self.pilots[i].as_ref().or(self.bases[i].as_ref()), Some(Pilot::Sliding(_)))
    }

    /// The residual base's action for follower `i` now, from `sim`, if it has one (normalized
    /// on its nominal car), and the base's state after it.
    fn base_action<L: Real>(&self, sim: Lane<'_, L>, i: usize) -> Option<([f64; 2], Option<ControllerState>)> {
        let b = self.bases[i].as_ref()?;
        let (cmd, state) = b.step(self.st.followers[i].pilot, &sim.input(i));
        Some((command_to_action(cmd, &nominal_vehicle(&self.cfg, i)), state))
    }

    /// The configuration, as given.
    pub(crate) fn config(&self) -> &Config {
        &self.cfg
    }

    /// See [`Task::primary`].
    pub(crate) fn primary(&self) -> usize {
        match self.cfg.platoon.agent_index {
            Some(k) if k >= 1 => k as usize - 1,
            _ => 0,
        }
    }

    /// See [`Task::params`].
    pub(crate) fn params(&self) -> &EpisodeParams {
        &self.params[self.primary()]
    }

    /// Follower `i`'s last reward terms.
    pub(crate) fn row_terms(&self, i: usize) -> RewardTerms {
        self.st.followers[i].terms
    }

    /// The commands [`TaskCore::plan_commands`] decided, one per follower.
    pub(crate) fn commands(&self) -> &[Command] {
        &self.cmds
    }

    /// Checks a step's actions (one per follower; `env` names the env of a batch in errors)
    /// before anything moves: finite where an agent drives, and an episode still running.
    pub(crate) fn check_step(&self, actions: &[[f64; 2]], env: Option<usize>) -> Result<()> {
        let n = self.cmds.len();
        if actions.len() != n {
            return Err(Error::Shape { field: "actions".into(), got: actions.len(), expected: n });
        }
        check_actions(actions, self.agents(), self.st.done, env)
    }

    /// Whether the episode has ended.
    pub(crate) fn done(&self) -> bool {
        self.st.done
    }

    /// The followers agents drive, a bit each (follower `i`: bit `i`).
    pub(crate) fn agents(&self) -> u64 {
        (0..self.cmds.len()).filter(|&i| self.cfg.platoon.is_agent(i)).fold(0, |m, i| m | 1 << i)
    }

    /// Every follower's action and command for this step (into [`TaskCore::commands`]),
    /// decided before anything moves, from `sim`: an error after it leaves the
    /// state as it was.
    pub(crate) fn plan_commands<L: Real>(&mut self, sim: Lane<'_, L>, actions: &[[f64; 2]]) {
        let dt = self.cfg.timing.control_dt();
        #[allow(clippy::needless_range_loop)] // one follower's pieces across several vectors
        for i in 0..self.cmds.len() {
            let cfg = &self.cfg;
            let nominal = nominal_vehicle(cfg, i);
            let f = &self.st.followers[i];
            let plan = match &self.pilots[i] {
                Some(p) => {
                    let (cmd, state) = p.step(f.pilot, &sim.input(i));
                    let trail = self.st.trails.get_mut(i).and_then(Option::as_mut);
                    let believed = cfg.controller.model.over(&nominal);
                    let cmd = steer_on_trail(trail, &self.truth[i].follower, &cfg.controller, &believed, cmd);
                    let a = command_to_action(cmd, &nominal);
                    Plan { action: a, own: a, base: [0.0; 2], pilot: state, steering: 0.0 }
                }
                None => {
                    let own = cfg.action.integrate(f.own_action, actions[i], dt);
                    let plan = match (self.base_action(sim, i), &cfg.residual) {
                        (Some((base, state)), Some(r)) => Plan { action: r.combine(base, own), own, base, pilot: state, steering: 0.0 },
                        _ => Plan { action: own, own, base: [0.0; 2], pilot: None, steering: 0.0 },
                    };
                    match self.filters.get(i) {
                        Some(Some(filter)) => {
                            let lane = filter.params().lane.map(|b| self.lane_reading(&b.camera, sim, i));
                            let (action, did) = Self::filtered(filter, &sim.input(i).meas, lane.as_ref(), plan.action, &nominal);
                            self.filtered[i] = did;
                            Plan { action, ..plan }
                        }
                        _ => plan,
                    }
                }
            };
            self.cmds[i] = action_to_command(plan.action, &nominal);
            self.plan[i] = Plan { steering: sim.applied(i).steering, ..plan };
        }
    }

    /// `action` behind the safety filter, on the sensors `meas`: the filtered action where the
    /// filter acts (the command the car gets, and the last action the agent observes), and what
    /// it did, `[active, correction]`. Out of line: the default path holds no trace of it.
    #[inline(never)]
    fn filtered(filter: &SafetyFilter, meas: &Measurement, lane: Option<&LaneReading>, action: [f64; 2], nominal: &VehicleParams) -> ([f64; 2], [f64; 2]) {
        let f = filter.filter(meas, lane, action_to_command(action, nominal));
        if !f.active {
            return (action, [0.0; 2]);
        }
        let filtered = command_to_action(f.command, nominal);
        (filtered, [1.0, filtered[0] - action[0]])
    }

    /// Follower `i`'s lane camera reading now, in `sim`.
    fn lane_reading<L: Real>(&self, camera: &LaneCamera, sim: Lane<'_, L>, i: usize) -> LaneReading {
        let (t, road) = (&self.truth[i], sim.road_position(&self.truth, i));
        let heading = wrap_angle(t.follower.psi - road.heading);
        let truth = LaneReading { offset: road.lateral, heading, curvature: road.curvature, edges: sim.scenario().edges };
        camera.read(truth, LaneCamera::key(noise_seed(self.st.seed), t.t, i))
    }

    /// After `sim` stepped on the planned commands: the truths, the autopilots'
    /// trails, and every follower's jerk, steering rate, termination and reward.
    pub(crate) fn finish_step<L: Real>(&mut self, sim: Lane<'_, L>) -> StepOutcome {
        sim.truths(&mut self.truth);
        if self.cfg.termination.exact_road {
            self.exact_road(sim);
        }
        self.follow_trails(sim);
        self.score(sim)
    }

    /// `termination.exact_road`: the truths' road geometry from [`Lane::road_position`].
    #[cold]
    #[inline(never)]
    fn exact_road<L: Real>(&mut self, sim: Lane<'_, L>) {
        for i in 0..self.truth.len() {
            let road = sim.road_position(&self.truth, i);
            (self.truth[i].road_lateral, self.truth[i].road_heading) = (road.lateral, road.heading);
        }
    }

    /// The autopilots' trails record where the car in front of each went.
    fn follow_trails<L: Real>(&mut self, sim: Lane<'_, L>) {
        if self.st.trails.is_empty() {
            return;
        }
        for (i, trail) in self.st.trails.iter_mut().enumerate() {
            if let Some(trail) = trail {
                trail.push(front_of_predecessor(&self.episode.vehicle, &self.truth, |k| sim.vehicle(k).lf, i));
            }
        }
    }

    /// Every follower's jerk, steering rate, termination and reward after a step.
    fn score<L: Real>(&mut self, sim: Lane<'_, L>) -> StepOutcome {
        let cfg = &self.cfg;
        let dt = cfg.timing.control_dt();
        let edges = sim.scenario().edges;
        let finite = sim.is_finite();
        let mut terminated = false;
        for (i, (f, truth)) in self.st.followers.iter_mut().zip(&self.truth).enumerate() {
            let plan = self.plan[i];
            let steering = sim.applied(i).steering;
            f.jerk = (truth.accel - f.prev_accel) / dt;
            f.steering_rate = (steering - plan.steering) / dt;
            f.prev_accel = truth.accel;
            f.last_action = plan.action;
            f.own_action = plan.own;
            f.base_action = plan.base;
            if let Some(&did) = self.filtered.get(i) {
                f.filter = did;
            }
            if plan.pilot.is_some() {
                f.pilot = plan.pilot;
            }
            f.reason = decide(&cfg.termination, edges, truth, finite);
            terminated |= f.reason.is_some();
            f.terms = step_terms(&cfg.reward, &cfg.spacing, truth, f.reason, f.jerk, f.steering_rate, dt);
        }
        let p = &cfg.platoon;
        if p.string_weight > 0.0 && finite {
            string_terms(&cfg.reward, &cfg.spacing, p.string_weight, p.string_scope, &self.truth, dt, &mut self.string);
            for (f, &s) in self.st.followers.iter_mut().zip(&self.string) {
                f.terms.string = s;
            }
        }
        let truncated = !terminated && sim.finished();
        self.st.done = terminated || truncated;
        let primary = &self.st.followers[self.primary()];
        StepOutcome { reward: primary.terms.total(), terminated, truncated, reason: primary.reason, terms: primary.terms }
    }

    /// Writes follower `i`'s observation in `mode` from `sim` into `out[..mode.len()]`.
    pub(crate) fn observe_as<L: Real>(&self, sim: Lane<'_, L>, i: usize, mode: ObservationMode, out: &mut [f32]) {
        let input = sim.input(i);
        let v = values(mode, &self.cfg.spacing, &self.truth[i], &input.meas, &input.est, self.st.followers[i].last_action);
        scale_into(mode, &v, out);
    }

    /// Writes follower `i`'s observation as configured (the mode's entries, then the
    /// configured extras) into `out[..layout.len()]`.
    pub(crate) fn observe_row<L: Real>(&self, sim: Lane<'_, L>, i: usize, out: &mut [f32]) {
        let layout = self.cfg.layout();
        let n = layout.mode.len();
        self.observe_as(sim, i, layout.mode, out);
        if layout.len() > n {
            let nominal = nominal_vehicle(&self.cfg, i);
            let norm = |c: Command| command_to_action(c, &nominal);
            let f = &self.st.followers[i];
            let extras = Extras {
                actuators: layout.actuators.then(|| [norm(sim.applied(i)), norm(sim.pending(i))]),
                residual: self.base_action(sim, i).map(|(base, _)| [base, f.own_action]),
                observer: layout.observer.then(|| sim.signal_estimates(i)).map(|[_, dyr, psi_r]| [dyr, psi_r]),
            };
            extras_into(&extras, &mut out[n..layout.len()]);
        }
    }

    /// Follower `i`'s diagnostics of [`INFO_FIELDS`] from `sim`.
    pub(crate) fn info_row<L: Real>(&self, sim: Lane<'_, L>, i: usize) -> [f64; INFO_LEN] {
        let f = &self.st.followers[i];
        info_row(&self.cfg.spacing, &self.truth[i], &sim.estimates(i), sim.applied(i), f.jerk, f.steering_rate, f.base_action, f.filter, f.reason)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::observation::{OBS_BOUND, OBS_MAX};

    #[test]
    fn non_finite_action_is_rejected_and_changes_nothing() {
        let mut task = Task::new(&Config::default(), 0).unwrap();
        let before = task.state();
        let e = task.step([f64::NAN, 0.0]).unwrap_err().to_string();
        assert_eq!(e, "action[0] (torque) must be finite, got NaN");
        assert!(task.step([0.0, f64::INFINITY]).unwrap_err().to_string().contains("action[1] (steering)"));
        assert_eq!(task.state(), before);
    }

    #[test]
    fn flooring_it_into_the_leader_ends_in_a_collision() {
        let mut task = Task::new(&Config::default(), 0).unwrap();
        let mut last = StepOutcome::default();
        for _ in 0..2000 {
            last = task.step([1.0, 0.0]).unwrap();
            if last.terminated {
                break;
            }
        }
        assert_eq!(last.reason, Some(TerminationReason::Collision));
        assert_eq!(last.terms.penalty, -20.0);
        assert!(task.step([0.0, 0.0]).unwrap_err().to_string().contains("reset"));
        let info = task.info_values();
        assert_eq!(info[INFO_LEN - 1], 1.0, "termination code of a collision");
    }

    #[test]
    fn steering_hard_leaves_the_road() {
        let mut task = Task::new(&Config::default(), 0).unwrap();
        let mut reason = None;
        for _ in 0..2000 {
            let o = task.step([0.0, 1.0]).unwrap();
            if o.terminated {
                reason = o.reason;
                break;
            }
        }
        assert!(matches!(reason, Some(TerminationReason::OffRoad | TerminationReason::SpinOut)), "{reason:?}");
    }

    #[test]
    fn observation_is_scaled_and_clipped() {
        let task = Task::new(&Config::default(), 0).unwrap();
        let mut obs = [f32::NAN; OBS_MAX];
        task.observe(&mut obs);
        // Lane change start: gap 20 m, speeds 16.66 m/s.
        assert!((obs[0] - 20.0 / 50.0).abs() < 1e-6);
        assert!((obs[1] - (-15.32 / 20.0)).abs() < 1e-6);
        assert!((obs[4] - 16.66 / 30.0).abs() < 1e-6);
        assert!(obs.iter().all(|o| o.is_finite() && o.abs() <= OBS_BOUND as f32));
    }

    #[test]
    fn truncates_at_the_scenario_end() {
        let cfg = Config { timing: crate::sim::TimingParams { physics_hz: 1000.0, control_hz: 10.0 }, ..Default::default() };
        let mut task = Task::new(&cfg, 0).unwrap();
        let mut steps = 0;
        loop {
            // Hold speed, no steering: the leader changes lanes, the follower does not.
            let o = task.step([0.06, 0.0]).unwrap();
            steps += 1;
            if o.terminated || o.truncated {
                assert!(o.truncated, "{:?}", o.reason);
                break;
            }
        }
        assert_eq!(steps, 200, "20 s at 10 Hz");
    }
}
