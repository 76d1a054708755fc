//! Many independent pairs or platoons stepped in parallel (rayon), each with its own
//! configuration and seed, writing into caller-owned buffers: no allocation per step, and the
//! same numbers as the same envs stepped one by one, whatever the thread count.
//!
//! Every env has the same number of followers `rows` (1 for pairs); each follower is a row of
//! the outputs (`n * rows` rows, env by env) and takes a row of actions. Resets are per env.
//!
//! The envs are stored in blocks of [`WIDTH`] consecutive ones: their configurations, episodes
//! and controllers side by side ([`TaskCore`]), their cars the lanes of one [`Sim`] stepped in
//! SIMD registers (the same arithmetic as one env alone, lane by lane). A block is one job of
//! the thread pool.

pub mod plan;

use std::sync::Arc;

use rayon::prelude::*;

use crate::error::{Error, Result, inconsistent};
use crate::leader::recorded::TrajectorySet;
use crate::model::lanes::{LaneMask, WIDTH, Wide};
use crate::model::vehicle::Command;
use crate::sim::Sim;
use crate::task::config::Config;
use crate::task::info::INFO_LEN;
use crate::task::randomize::EpisodeParams;
use crate::task::reward::RewardTerms;
use crate::task::{Task, TaskCore, TaskState, check_actions};

/// Number of reward terms per env in [`BatchOut::terms`].
pub const TERMS_LEN: usize = RewardTerms::NAMES.len();

/// Where a batch step writes, one row per follower (`r = n * rows` rows).
#[derive(Debug)]
pub struct BatchOut<'a> {
    /// Observations, `r * obs_len`.
    pub obs: &'a mut [f32],
    /// Rewards, `r`.
    pub rewards: &'a mut [f64],
    /// Terminated flags (the env's, on each of its rows), `r`.
    pub terminated: &'a mut [bool],
    /// Truncated flags (the env's), `r`.
    pub truncated: &'a mut [bool],
    /// Diagnostics of [`crate::task::INFO_FIELDS`], `r * INFO_LEN`.
    pub info: &'a mut [f64],
    /// Reward terms of [`RewardTerms::NAMES`], `r * TERMS_LEN`.
    pub terms: &'a mut [f64],
}

/// Owned buffers for [`Batch::step`], for Rust callers.
#[derive(Debug, Clone, Default)]
pub struct BatchBuffers {
    /// Observations.
    pub obs: Vec<f32>,
    /// Rewards.
    pub rewards: Vec<f64>,
    /// Terminated flags.
    pub terminated: Vec<bool>,
    /// Truncated flags.
    pub truncated: Vec<bool>,
    /// Diagnostics.
    pub info: Vec<f64>,
    /// Reward terms.
    pub terms: Vec<f64>,
}

impl BatchBuffers {
    /// Buffers sized for `batch`.
    pub fn for_batch(batch: &Batch) -> Self {
        let n = batch.len() * batch.rows();
        Self {
            obs: vec![0.0; n * batch.obs_len()],
            rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            info: vec![0.0; n * INFO_LEN],
            terms: vec![0.0; n * TERMS_LEN],
        }
    }

    /// The buffers as a [`BatchOut`].
    pub fn out(&mut self) -> BatchOut<'_> {
        BatchOut {
            obs: &mut self.obs,
            rewards: &mut self.rewards,
            terminated: &mut self.terminated,
            truncated: &mut self.truncated,
            info: &mut self.info,
            terms: &mut self.terms,
        }
    }
}

/// A batch of envs: [`Task`]s, stored as blocks of up to [`WIDTH`] consecutive envs whose cars
/// are the lanes of one [`Sim`] (struct of arrays, stepped in SIMD lanes).
#[derive(Debug)]
pub struct Batch {
    blocks: Vec<Block>,
    n: usize,
    obs_len: usize,
    rows: usize,
    workers: Workers,
}

/// Up to [`WIDTH`] consecutive envs: their cores and their cars.
#[derive(Debug)]
struct Block {
    cores: Vec<TaskCore>,
    cars: Cars,
    /// Every lane's commands, follower by follower (scratch).
    cmds: Vec<Command>,
    /// Each env's agents (a bit per follower) and whether its episode has ended: what the
    /// checks before a step read, without touching the envs.
    agents: [u64; WIDTH],
    done: [bool; WIDTH],
}

/// The cars of a block.
#[derive(Debug)]
enum Cars {
    /// One sim whose lanes are the block's envs (lanes past them: copies of the first, unread).
    Lanes(Box<Sim<Wide>>),
    /// One sim per env: envs of different rates, or too few to fill lanes.
    Each(Vec<Sim>),
}

/// Fewest envs a block steps in lanes: below it, the padding lanes' arithmetic would cost more
/// than stepping each env alone.
const MIN_LANES: usize = 4;

/// One block's share of a step, as the zipped iterators yield it: its index and block, then its
/// rows of observations, diagnostics and reward terms, and of rewards and flags.
type BlockRows<'a> = (usize, (&'a mut Block, (((&'a mut [f32], &'a mut [f64]), &'a mut [f64]), ((&'a mut [f64], &'a mut [bool]), &'a mut [bool]))));

/// One block's share of a step: its outputs, env by env.
struct BlockOut<'a> {
    obs: &'a mut [f32],
    info: &'a mut [f64],
    terms: &'a mut [f64],
    rewards: &'a mut [f64],
    terminated: &'a mut [bool],
    truncated: &'a mut [bool],
}

/// Where a batch steps its envs.
#[derive(Debug)]
enum Workers {
    /// Rayon's global pool (`threads = 0`).
    Global,
    /// The caller's thread (`threads = 1`).
    Caller,
    /// A pool of its own (`threads > 1`).
    Pool(rayon::ThreadPool),
}

/// Binds `$l` to env `$e`'s cars in `$cars` (a [`Cars`]) for `$body`, whichever form they take.
macro_rules! with_lane {
    ($cars:expr, $e:expr, |$l:ident| $body:expr) => {
        match $cars {
            Cars::Lanes(sim) => {
                let $l = sim.lane($e);
                $body
            }
            Cars::Each(sims) => {
                let $l = sims[$e].env();
                $body
            }
        }
    };
}

impl Block {
    /// The block of `tasks` (consecutive envs of one batch, at most [`WIDTH`]).
    fn new(tasks: Vec<Task>) -> Self {
        let rows = tasks[0].len();
        let (cores, sims): (Vec<TaskCore>, Vec<Sim>) = tasks.into_iter().map(Task::into_parts).unzip();
        let timing = |s: &Sim| (s.params().timing.physics_hz, s.params().timing.control_hz);
        let cars = if sims.len() >= MIN_LANES && sims.iter().all(|s| timing(s) == timing(&sims[0])) {
            // Lanes past the envs copy the first: never stepped on their own, never read.
            let lanes: Vec<&Sim> = (0..WIDTH).map(|j| sims.get(j).unwrap_or(&sims[0])).collect();
            Cars::Lanes(Box::new(Sim::gather(&lanes).expect("the lanes share their rates and followers")))
        } else {
            Cars::Each(sims)
        };
        let mut agents = [0; WIDTH];
        for (a, core) in agents.iter_mut().zip(&cores) {
            *a = core.agents();
        }
        Self { cores, cars, cmds: vec![Command::default(); rows * WIDTH], agents, done: [false; WIDTH] }
    }

    /// `tasks` (consecutive envs of one batch) in blocks of [`WIDTH`], the last one holding
    /// what is left.
    fn all(tasks: Vec<Task>) -> Vec<Self> {
        let mut tasks = tasks.into_iter();
        (0..tasks.len().div_ceil(WIDTH)).map(|_| Self::new(tasks.by_ref().take(WIDTH).collect())).collect()
    }

    /// Env `e` as a task of its own.
    fn task(&self, e: usize) -> Task {
        let sim = match &self.cars {
            Cars::Lanes(sim) => sim.take(e),
            Cars::Each(sims) => sims[e].clone(),
        };
        Task::of(self.cores[e].clone(), sim)
    }

    /// Env `e` becomes `task` (of its configuration).
    fn put(&mut self, e: usize, task: Task) -> Result<()> {
        let (core, sim) = task.into_parts();
        match &mut self.cars {
            Cars::Lanes(lanes) => lanes.put(e, &sim)?,
            Cars::Each(sims) => sims[e] = sim,
        }
        (self.agents[e], self.done[e]) = (core.agents(), core.done());
        self.cores[e] = core;
        Ok(())
    }

    /// Env `e` starts a new episode with `seed`.
    fn restart(&mut self, e: usize, seed: u64) -> Result<()> {
        let task = self.cores[e].restart(seed)?;
        self.put(e, task)
    }

    /// Writes env `e`'s observation rows into `obs` (`rows * obs_len`).
    fn observe(&self, e: usize, obs: &mut [f32]) {
        let (core, rows) = (&self.cores[e], self.cmds.len() / WIDTH);
        for (k, o) in obs.chunks_exact_mut(obs.len() / rows).enumerate() {
            with_lane!(&self.cars, e, |lane| core.observe_row(lane, k, o));
        }
    }

    /// Steps the block's envs (`actions`: theirs, two per row), except where `reset` says to
    /// restart with `seeds` (or, without actions, only observes), and writes their outputs.
    fn run(&mut self, actions: Option<&[f64]>, reset: &[bool], seeds: &[u64], out: BlockOut<'_>) -> Result<()> {
        let rows = self.cmds.len() / WIDTH;
        let nb = self.cores.len();
        let mut stepped = [false; WIDTH];
        if let Some(actions) = actions {
            for e in (0..nb).filter(|&e| !reset[e]) {
                let (pairs, _) = actions[2 * rows * e..2 * rows * (e + 1)].as_chunks::<2>();
                // Planned from the cars before any moves (lanes are independent).
                let core = &mut self.cores[e];
                with_lane!(&self.cars, e, |lane| core.plan_commands(lane, pairs));
                for (i, c) in core.commands().iter().enumerate() {
                    self.cmds[i * WIDTH + e] = *c;
                }
                stepped[e] = true;
            }
            match &mut self.cars {
                Cars::Lanes(sim) => sim.step_lanes(&self.cmds, LaneMask::new(stepped))?,
                Cars::Each(sims) => {
                    for e in (0..nb).filter(|&e| stepped[e]) {
                        sims[e].step_all(self.cores[e].commands())?;
                    }
                }
            }
        }
        let obs_len = out.obs.len() / (nb * rows);
        for e in 0..nb {
            let (mut done, mut cut) = (false, false);
            if reset[e] {
                self.restart(e, seeds[e])?;
            } else if stepped[e] {
                let core = &mut self.cores[e];
                let step = with_lane!(&self.cars, e, |lane| core.finish_step(lane));
                (done, cut) = (step.terminated, step.truncated);
                self.done[e] = done || cut;
            }
            let core = &self.cores[e];
            for k in 0..rows {
                let r = e * rows + k;
                out.rewards[r] = if stepped[e] { core.row_terms(k).total() } else { 0.0 };
                (out.terminated[r], out.truncated[r]) = (done, cut);
                let (o, info) = (&mut out.obs[r * obs_len..(r + 1) * obs_len], &mut out.info[r * INFO_LEN..(r + 1) * INFO_LEN]);
                with_lane!(&self.cars, e, |lane| {
                    core.observe_row(lane, k, o);
                    info.copy_from_slice(&core.info_row(lane, k));
                });
                out.terms[r * TERMS_LEN..(r + 1) * TERMS_LEN].copy_from_slice(&core.row_terms(k).values());
            }
        }
        Ok(())
    }
}

impl Batch {
    /// `cfgs.len()` envs, env `i` with `cfgs[i]` and `seeds[i]`. All must observe in the same
    /// mode. `threads = 0` uses rayon's global pool, 1 the caller's thread, more a pool of its own.
    pub fn new(cfgs: &[Config], seeds: &[u64], threads: usize) -> Result<Self> {
        Self::with_trajectories(cfgs, seeds, threads, None)
    }

    /// [`Batch::new`] with recorded leaders from `trajectories`, shared by every env.
    pub fn with_trajectories(cfgs: &[Config], seeds: &[u64], threads: usize, trajectories: Option<Arc<TrajectorySet>>) -> Result<Self> {
        if cfgs.is_empty() {
            return Err(inconsistent("", "num_envs", "a batch needs at least one env"));
        }
        if seeds.len() != cfgs.len() {
            return Err(Error::Shape { field: "seeds".into(), got: seeds.len(), expected: cfgs.len() });
        }
        let layout = cfgs[0].layout();
        if let Some(i) = cfgs.iter().position(|c| c.observation != layout.mode) {
            return Err(inconsistent("", &format!("configs[{i}].observation"), "every env of a batch must observe in the same mode"));
        }
        if let Some(i) = cfgs.iter().position(|c| c.layout() != layout) {
            let other = cfgs[i].layout();
            let field = if other.actuators != layout.actuators {
                "actuators.observed"
            } else if other.observer != layout.observer {
                "observer.observed"
            } else {
                "residual"
            };
            return Err(inconsistent("", &format!("configs[{i}].{field}"), "every env of a batch must observe the same entries (actuators.observed, observer.observed and residual alike)"));
        }
        let rows = cfgs[0].platoon.followers;
        if let Some(i) = cfgs.iter().position(|c| c.platoon.followers != rows) {
            return Err(inconsistent("", &format!("configs[{i}].platoon.followers"), "every env of a batch must have as many followers"));
        }
        let workers = match threads {
            0 => Workers::Global,
            1 => Workers::Caller,
            _ => Workers::Pool(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .map_err(|e| Error::State(format!("cannot start {threads} threads: {e}")))?,
            ),
        };
        // Each configuration validated once and held once: the envs of a run of equal ones share
        // it (one copy in cache, however many envs).
        let mut shared: Vec<Arc<Config>> = Vec::with_capacity(cfgs.len());
        for c in cfgs {
            match shared.last() {
                Some(last) if **last == *c => shared.push(Arc::clone(last)),
                _ => {
                    c.validate()?;
                    shared.push(Arc::new(c.clone()));
                }
            }
        }
        let tasks = shared.into_iter().zip(seeds).map(|(c, &s)| Task::from_shared(c, trajectories.clone(), s)).collect::<Result<Vec<_>>>()?;
        Ok(Self { blocks: Block::all(tasks), n: cfgs.len(), obs_len: layout.len(), rows: rows as usize, workers })
    }

    /// `n` copies of `task` (its state included), stepped on the caller's thread: e.g. the
    /// candidates a planner rolls out from one snapshot.
    pub fn copies(task: &Task, n: usize) -> Result<Self> {
        if n == 0 {
            return Err(inconsistent("", "num_envs", "a batch needs at least one env"));
        }
        let blocks = Block::all(vec![task.clone(); n]);
        Ok(Self { blocks, n, obs_len: task.config().layout().len(), rows: task.len(), workers: Workers::Caller })
    }

    /// `n` envs sharing one configuration.
    pub fn uniform(cfg: &Config, seeds: &[u64], threads: usize) -> Result<Self> {
        Self::new(&vec![cfg.clone(); seeds.len()], seeds, threads)
    }

    /// Number of envs.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether the batch is empty (never: construction needs one env).
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Observation length of every row.
    pub fn obs_len(&self) -> usize {
        self.obs_len
    }

    /// Rows (followers) of every env.
    pub fn rows(&self) -> usize {
        self.rows
    }

    fn locate(&self, i: usize) -> Result<(usize, usize)> {
        if i >= self.n {
            return Err(Error::State(format!("env index {i} out of range for {} envs", self.n)));
        }
        Ok((i / WIDTH, i % WIDTH))
    }

    /// Env `i`'s configuration, as given.
    pub fn config(&self, i: usize) -> Result<&Config> {
        let (b, e) = self.locate(i)?;
        Ok(self.blocks[b].cores[e].config())
    }

    /// Env `i`'s primary follower's physical parameters this episode.
    pub fn params(&self, i: usize) -> Result<&EpisodeParams> {
        let (b, e) = self.locate(i)?;
        Ok(self.blocks[b].cores[e].params())
    }

    /// Env `i` as a task of its own (a copy: stepping it leaves the batch as it is).
    pub fn task(&self, i: usize) -> Result<Task> {
        let (b, e) = self.locate(i)?;
        Ok(self.blocks[b].task(e))
    }

    /// Env `i`'s complete state.
    pub fn state(&self, i: usize) -> Result<TaskState> {
        Ok(self.task(i)?.state())
    }

    /// Restores env `i` from a state of an env with the same configuration; nothing changes on
    /// an error.
    pub fn set_state(&mut self, i: usize, st: TaskState) -> Result<()> {
        let mut task = self.task(i)?;
        task.set_state(st)?;
        let (b, e) = self.locate(i)?;
        self.blocks[b].put(e, task)
    }

    /// Env `i` becomes a copy of `task`, which must have env `i`'s configuration (e.g. a
    /// snapshot to roll out from); nothing changes on an error.
    pub fn load(&mut self, i: usize, task: Task) -> Result<()> {
        let (b, e) = self.locate(i)?;
        if task.config() != self.blocks[b].cores[e].config() {
            return Err(inconsistent("", "task", format!("env {i} of the batch has another configuration than the task loaded into it")));
        }
        self.blocks[b].put(e, task)
    }

    fn check_out(&self, out: &BatchOut<'_>) -> Result<()> {
        let n = self.len() * self.rows;
        for (field, got, expected) in [
            ("obs", out.obs.len(), n * self.obs_len),
            ("rewards", out.rewards.len(), n),
            ("terminated", out.terminated.len(), n),
            ("truncated", out.truncated.len(), n),
            ("info", out.info.len(), n * INFO_LEN),
            ("terms", out.terms.len(), n * TERMS_LEN),
        ] {
            if got != expected {
                return Err(Error::Shape { field: field.into(), got, expected });
            }
        }
        Ok(())
    }

    /// Resets every env with its seed and writes the first observations and diagnostics.
    pub fn reset(&mut self, seeds: &[u64], out: BatchOut<'_>) -> Result<()> {
        let mask = vec![true; self.len()];
        self.run(None, &mask, seeds, out)
    }

    /// Steps every env with its rows of `actions` (`n * rows * 2`, normalized), except that envs
    /// with `reset[i]` are reset with `seeds[i]` instead (their actions are ignored, rewards 0,
    /// flags false): Gymnasium's next-step autoreset. All inputs are checked before any env
    /// moves, so an error leaves every env as it was.
    pub fn step_or_reset(&mut self, actions: &[f64], reset: &[bool], seeds: &[u64], out: BatchOut<'_>) -> Result<()> {
        let expected = 2 * self.len() * self.rows;
        if actions.len() != expected {
            return Err(Error::Shape { field: "actions".into(), got: actions.len(), expected });
        }
        self.run(Some(actions), reset, seeds, out)
    }

    /// Restarts the envs `envs` (indices, each at most once), env `envs[j]` with `seeds[j]`,
    /// and writes only their observations into `obs` (`envs.len() * rows * obs_len`, env by env
    /// in `envs`' order); the other envs are left as they are. For reset-on-done wrappers, which
    /// need nothing else of the batch. All inputs are checked before any env restarts.
    pub fn restart(&mut self, envs: &[usize], seeds: &[u64], obs: &mut [f32]) -> Result<()> {
        if seeds.len() != envs.len() {
            return Err(Error::Shape { field: "seeds".into(), got: seeds.len(), expected: envs.len() });
        }
        let per_env = self.rows * self.obs_len;
        if obs.len() != envs.len() * per_env {
            return Err(Error::Shape { field: "obs".into(), got: obs.len(), expected: envs.len() * per_env });
        }
        let mut seen = vec![false; self.n];
        for &i in envs {
            self.locate(i)?;
            if std::mem::replace(&mut seen[i], true) {
                return Err(Error::State(format!("env {i} is listed twice")));
            }
        }
        for ((&i, &seed), o) in envs.iter().zip(seeds).zip(obs.chunks_exact_mut(per_env.max(1))) {
            let block = &mut self.blocks[i / WIDTH];
            block.restart(i % WIDTH, seed)?;
            block.observe(i % WIDTH, o);
        }
        Ok(())
    }

    /// Resets where `reset` is set; elsewhere steps with `actions`, or only observes without.
    fn run(&mut self, actions: Option<&[f64]>, reset: &[bool], seeds: &[u64], out: BatchOut<'_>) -> Result<()> {
        let n = self.len();
        for (field, got) in [("reset", reset.len()), ("seeds", seeds.len())] {
            if got != n {
                return Err(Error::Shape { field: field.into(), got, expected: n });
            }
        }
        self.check_out(&out)?;
        let rows = self.rows;
        if let Some(actions) = actions {
            for i in (0..n).filter(|&i| !reset[i]) {
                let (b, e) = (&self.blocks[i / WIDTH], i % WIDTH);
                let (pairs, _) = actions[2 * rows * i..2 * rows * (i + 1)].as_chunks::<2>();
                check_actions(pairs, b.agents[e], b.done[e], Some(i))?;
            }
        }
        let (obs_len, a_len) = (self.obs_len, 2 * rows);
        let BatchOut { obs, rewards, terminated, truncated, info, terms } = out;
        let w = WIDTH * rows;
        let one = |(b, (block, (((o, inf), te), ((r, term), trunc)))): BlockRows<'_>| {
            let envs = b * WIDTH..(b * WIDTH + block.cores.len());
            let a = actions.map(|a| &a[envs.start * a_len..envs.end * a_len]);
            block.run(a, &reset[envs.clone()], &seeds[envs], BlockOut { obs: o, info: inf, terms: te, rewards: r, terminated: term, truncated: trunc })
        };
        let blocks = &mut self.blocks;
        match &self.workers {
            // One thread: on the caller's, without a hop to a pool.
            Workers::Caller => blocks
                .iter_mut()
                .zip(obs.chunks_mut(w * obs_len).zip(info.chunks_mut(w * INFO_LEN)).zip(terms.chunks_mut(w * TERMS_LEN)).zip(rewards.chunks_mut(w).zip(terminated.chunks_mut(w)).zip(truncated.chunks_mut(w))))
                .enumerate()
                .try_for_each(one),
            workers => {
                let mut work = move || {
                    // One contiguous share of the blocks per thread: the blocks cost alike, and
                    // every further split costs a steal (cache lines moving between cores).
                    let share = blocks.len().div_ceil(rayon::current_num_threads()).max(1);
                    blocks
                        .par_iter_mut()
                        .zip(obs.par_chunks_mut(w * obs_len).zip(info.par_chunks_mut(w * INFO_LEN)).zip(terms.par_chunks_mut(w * TERMS_LEN)).zip(rewards.par_chunks_mut(w).zip(terminated.par_chunks_mut(w)).zip(truncated.par_chunks_mut(w))))
                        .enumerate()
                        .with_min_len(share)
                        .try_for_each(one)
                };
                match workers {
                    Workers::Pool(pool) => pool.install(work),
                    _ => work(),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::leader::scenario::ScenarioName;

    #[test]
    fn blocks_step_in_lanes_when_their_rates_agree() {
        let lanes = |b: &Batch| b.blocks.iter().map(|k| matches!(k.cars, Cars::Lanes(_))).collect::<Vec<_>>();
        let seeds: Vec<u64> = (0..19).collect();
        // 8 + 8 + 3: the last block is too small for lanes.
        assert_eq!(lanes(&Batch::uniform(&Config::default(), &seeds, 1).unwrap()), [true, true, false]);
        let mut cfgs = vec![Config::default(); 12];
        cfgs[3].timing.control_hz = 50.0;
        // The first block mixes rates; the second holds four envs (four padding lanes).
        assert_eq!(lanes(&Batch::new(&cfgs, &seeds[..12], 1).unwrap()), [false, true]);
    }

    #[test]
    fn shape_errors_name_the_buffer() {
        let mut b = Batch::uniform(&Config::default(), &[1, 2], 0).unwrap();
        let mut buf = BatchBuffers::for_batch(&b);
        let e = b.step_or_reset(&[0.0; 3], &[false; 2], &[0; 2], buf.out()).unwrap_err();
        assert_eq!(e.to_string(), "actions has length 3, expected 4");
        buf.obs.pop();
        let e = b.step_or_reset(&[0.0; 4], &[false; 2], &[0; 2], buf.out()).unwrap_err();
        assert!(e.to_string().starts_with("obs has length"));
        assert!(Batch::uniform(&Config::default(), &[], 0).is_err());
    }

    #[test]
    fn restart_restarts_only_the_listed_envs_and_observes_them() {
        let cfg = Config { scenario: ScenarioName::Random, ..Default::default() };
        let mut b = Batch::uniform(&cfg, &[1, 2, 3], 0).unwrap();
        let mut buf = BatchBuffers::for_batch(&b);
        for _ in 0..10 {
            b.step_or_reset(&[0.1, 0.0, 0.1, 0.0, 0.1, 0.0], &[false; 3], &[0; 3], buf.out()).unwrap();
        }
        let kept = b.state(1).unwrap();
        let d = b.obs_len();
        let mut obs = vec![0.0; 2 * d];
        b.restart(&[2, 0], &[7, 5], &mut obs).unwrap();
        assert_eq!(b.state(1).unwrap(), kept);
        // The same as a whole-batch reset with those seeds, rows in the order asked.
        let mut fresh = Batch::uniform(&cfg, &[1, 2, 3], 0).unwrap();
        fresh.reset(&[5, 0, 7], buf.out()).unwrap();
        assert_eq!(obs[..d], buf.obs[2 * d..]);
        assert_eq!(obs[d..], buf.obs[..d]);
        assert_eq!(b.state(0).unwrap(), fresh.state(0).unwrap());
        assert_eq!(b.state(2).unwrap(), fresh.state(2).unwrap());
        // Bad input changes nothing.
        for (envs, seeds, n, msg) in [
            (&[0, 3][..], &[1, 1][..], 2, "env index 3 out of range for 3 envs"),
            (&[1, 1][..], &[1, 1][..], 2, "env 1 is listed twice"),
            (&[1][..], &[1, 1][..], 1, "seeds has length 2"),
            (&[1][..], &[1][..], 2, "obs has length"),
        ] {
            let mut o = vec![0.0; n * d];
            let e = b.restart(envs, seeds, &mut o).unwrap_err().to_string();
            assert!(e.contains(msg), "{e}");
            assert_eq!(b.state(1).unwrap(), kept);
        }
    }

    #[test]
    fn a_bad_action_moves_no_env() {
        let cfg = Config { scenario: ScenarioName::Random, ..Default::default() };
        let mut b = Batch::uniform(&cfg, &[1, 2, 3], 0).unwrap();
        let before: Vec<_> = (0..b.len()).map(|i| b.state(i).unwrap()).collect();
        let mut buf = BatchBuffers::for_batch(&b);
        let e = b.step_or_reset(&[0.0, 0.0, 0.0, 0.0, f64::NAN, 0.0], &[false; 3], &[0; 3], buf.out()).unwrap_err();
        assert_eq!(e.to_string(), "actions[2, 0] (torque) must be finite, got NaN");
        let after: Vec<_> = (0..b.len()).map(|i| b.state(i).unwrap()).collect();
        assert_eq!(before, after);
    }
}
