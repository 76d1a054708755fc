//! Many independent pairs or platoons stepped in parallel (rayon), each with its own
//! configuration and seed, writing into caller-owned buffers: no allocation per step, and the
//! same numbers as the same envs stepped one by one, whatever the thread count.
//!
//! Every env has the same number of followers `rows` (1 for pairs); each follower is a row of
//! the outputs (`n * rows` rows, env by env) and takes a row of actions. Resets are per env.

use std::sync::Arc;

use rayon::prelude::*;

use crate::task::config::Config;
use crate::error::{Error, Result, inconsistent};
use crate::task::reward::RewardTerms;
use crate::task::Task;
use crate::task::info::INFO_LEN;
use crate::leader::recorded::TrajectorySet;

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

/// A batch of [`Task`]s.
#[derive(Debug)]
pub struct Batch {
    tasks: Vec<Task>,
    obs_len: usize,
    rows: usize,
    workers: Workers,
}

/// One env's share of a step, as the zipped iterators yield it: its index and task, then its rows
/// of observations, diagnostics and reward terms, and of rewards and flags.
type EnvRows<'a> = (((((usize, &'a mut Task), &'a mut [f32]), &'a mut [f64]), &'a mut [f64]), ((&'a mut [f64], &'a mut [bool]), &'a mut [bool]));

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

/// Envs per rayon job: enough work per job to amortize scheduling.
const MIN_CHUNK: usize = 8;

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
        let mode = cfgs[0].observation;
        if let Some(i) = cfgs.iter().position(|c| c.observation != mode) {
            return Err(inconsistent("", &format!("configs[{i}].observation"), "every env of a batch must observe in the same mode"));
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
        // Each configuration validated once: a batch of envs sharing one checks it once.
        for (i, c) in cfgs.iter().enumerate() {
            if i == 0 || *c != cfgs[i - 1] {
                c.validate()?;
            }
        }
        let tasks = cfgs.iter().zip(seeds).map(|(c, &s)| Task::from_valid(c, trajectories.clone(), s)).collect::<Result<Vec<_>>>()?;
        Ok(Self { tasks, obs_len: mode.len(), rows: rows as usize, workers })
    }

    /// `n` envs sharing one configuration.
    pub fn uniform(cfg: &Config, seeds: &[u64], threads: usize) -> Result<Self> {
        Self::new(&vec![cfg.clone(); seeds.len()], seeds, threads)
    }

    /// Number of envs.
    pub fn len(&self) -> usize {
        self.tasks.len()
    }

    /// Whether the batch is empty (never: construction needs one env).
    pub fn is_empty(&self) -> bool {
        self.tasks.is_empty()
    }

    /// Observation length of every row.
    pub fn obs_len(&self) -> usize {
        self.obs_len
    }

    /// Rows (followers) of every env.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// The envs.
    pub fn tasks(&self) -> &[Task] {
        &self.tasks
    }

    /// Env `i`, mutable (for snapshots and restores).
    pub fn task_mut(&mut self, i: usize) -> Result<&mut Task> {
        let n = self.tasks.len();
        self.tasks.get_mut(i).ok_or_else(|| Error::State(format!("env index {i} out of range for {n} envs")))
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

    /// Resets the envs flagged in `mask` with their `seeds` entry and leaves the others as they
    /// are; every row is written (reward 0, flags false), e.g. for reset-on-done wrappers.
    pub fn reset_where(&mut self, mask: &[bool], seeds: &[u64], out: BatchOut<'_>) -> Result<()> {
        self.run(None, mask, seeds, out)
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
            for (i, (task, a)) in self.tasks.iter().zip(actions.chunks_exact(2 * rows)).enumerate() {
                if reset[i] {
                    continue;
                }
                for (k, pair) in a.chunks_exact(2).enumerate() {
                    if !task.config().platoon.is_agent(k) {
                        continue;
                    }
                    for (j, name) in ["torque", "steering"].into_iter().enumerate() {
                        if !pair[j].is_finite() {
                            let at = if rows == 1 { format!("{i}, {j}") } else { format!("{i}, {k}, {j}") };
                            return Err(Error::NonFiniteAction { field: format!("actions[{at}] ({name})"), value: pair[j] });
                        }
                    }
                }
                if task.done() {
                    return Err(Error::State(format!("env {i} has ended its episode; reset it before stepping")));
                }
            }
        }
        let obs_len = self.obs_len;
        let BatchOut { obs, rewards, terminated, truncated, info, terms } = out;
        // One env: its action, or its reset, and all of its rows of output.
        let one = |(((((i, task), o), inf), te), ((r, term), trunc)): EnvRows<'_>| -> Result<()> {
            let (mut done, mut cut) = (false, false);
            if reset[i] {
                task.reset(seeds[i])?;
            } else if let Some(a) = actions {
                let (pairs, _) = a[2 * rows * i..2 * rows * (i + 1)].as_chunks::<2>();
                let step = task.step_rows(pairs)?;
                (done, cut) = (step.terminated, step.truncated);
            }
            for k in 0..rows {
                r[k] = if reset[i] || actions.is_none() { 0.0 } else { task.row_terms(k).total() };
                (term[k], trunc[k]) = (done, cut);
                task.observe_row(k, &mut o[k * obs_len..(k + 1) * obs_len]);
                inf[k * INFO_LEN..(k + 1) * INFO_LEN].copy_from_slice(&task.info_row(k));
                te[k * TERMS_LEN..(k + 1) * TERMS_LEN].copy_from_slice(&task.row_terms(k).values());
            }
            Ok(())
        };
        let tasks = &mut self.tasks;
        match &self.workers {
            // One thread: on the caller's, without a hop to a pool.
            Workers::Caller => tasks
                .iter_mut()
                .enumerate()
                .zip(obs.chunks_exact_mut(rows * obs_len))
                .zip(info.chunks_exact_mut(rows * INFO_LEN))
                .zip(terms.chunks_exact_mut(rows * TERMS_LEN))
                .zip(rewards.chunks_exact_mut(rows).zip(terminated.chunks_exact_mut(rows)).zip(truncated.chunks_exact_mut(rows)))
                .try_for_each(one),
            workers => {
                let mut work = move || {
                    tasks
                        .par_iter_mut()
                        .enumerate()
                        .zip(obs.par_chunks_exact_mut(rows * obs_len))
                        .zip(info.par_chunks_exact_mut(rows * INFO_LEN))
                        .zip(terms.par_chunks_exact_mut(rows * TERMS_LEN))
                        .zip(rewards.par_chunks_exact_mut(rows).zip(terminated.par_chunks_exact_mut(rows)).zip(truncated.par_chunks_exact_mut(rows)))
                        .with_min_len(MIN_CHUNK)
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
    fn reset_where_restarts_only_the_flagged_envs() {
        let mut b = Batch::uniform(&Config::default(), &[1, 2], 0).unwrap();
        let mut buf = BatchBuffers::for_batch(&b);
        for _ in 0..10 {
            b.step_or_reset(&[0.1, 0.0, 0.1, 0.0], &[false; 2], &[0; 2], buf.out()).unwrap();
        }
        let kept = b.tasks()[1].state();
        b.reset_where(&[true, false], &[5, 0], buf.out()).unwrap();
        assert_eq!(b.tasks()[0].sim().time(), 0.0);
        assert_eq!(b.tasks()[1].state(), kept);
        assert_eq!(buf.info[INFO_LEN], 0.1, "row 1 still shows env 1 at t = 0.1 s");
    }

    #[test]
    fn a_bad_action_moves_no_env() {
        let cfg = Config { scenario: ScenarioName::Random, ..Default::default() };
        let mut b = Batch::uniform(&cfg, &[1, 2, 3], 0).unwrap();
        let before: Vec<_> = b.tasks().iter().map(|t| t.state()).collect();
        let mut buf = BatchBuffers::for_batch(&b);
        let e = b.step_or_reset(&[0.0, 0.0, 0.0, 0.0, f64::NAN, 0.0], &[false; 3], &[0; 3], buf.out()).unwrap_err();
        assert_eq!(e.to_string(), "actions[2, 0] (torque) must be finite, got NaN");
        let after: Vec<_> = b.tasks().iter().map(|t| t.state()).collect();
        assert_eq!(before, after);
    }
}
