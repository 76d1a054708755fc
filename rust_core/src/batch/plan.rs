//! A sampling planner on the simulator itself: model predictive path integral control (MPPI;
//! Williams, Aldrich & Theodorou, "Model predictive path integral control", J. Guidance,
//! Control, and Dynamics 2017) whose model is the env.
//!
//! It is privileged, and is labelled so (`oracle`): every candidate is rolled out from a copy
//! of the env's complete state, so it sees the leader's future, the sensor noise and the
//! episode's physical parameters exactly as the simulation will play them, and its first
//! decision lands where its rollout said. Its score says how much of a condition's return is
//! achievable at all; it is a lower bound on the best possible, which grows with the budget.
//!
//! Every `hold` control periods it plans `horizon` decisions of `hold` periods each (the agent's
//! action, held). `iterations` times it rolls `samples` candidate sequences out in a [`Batch`]
//! of copies of the env (SIMD lanes, on the caller's thread): the current centre, on the first
//! iteration also the zero sequence (in an env with a `residual` section: the base controller
//! alone), and Gaussian perturbations of the centre (per decision, `noise` in normalized units,
//! clipped to the action box). Each candidate's return is the env's own reward summed over its
//! horizon and a `tail` of zero actions after it (the base controller driving on from where the
//! plan leaves the car: Bertsekas' rollout with a base policy; without the tail the planner is
//! myopic, and on stop-and-go did worse than its base alone), or to the step that ends its
//! episode (a failure's penalty included). The next centre
//! is the returns' softmax average (temperature `temperature` times the spread of the
//! returns). It applies the first decision of the best candidate of all iterations and starts
//! the next plan from that candidate, shifted by one decision: the plan that is kept never does
//! worse over its horizon and tail than the one before or than the zero sequence.
//!
//! Its draws are a function of `seed` and the env's time, not of the env's place in a batch.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::batch::{Batch, BatchBuffers};
use crate::error::{Error, Interval, Result, check, inconsistent};
use crate::rng::{mix, unit};
use crate::task::Task;

/// The planner's budget and sampling (`oracle.*`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerParams {
    /// Candidate sequences rolled out per iteration.
    pub samples: usize,
    /// Decisions per plan.
    pub horizon: usize,
    /// Control periods each decision is held for (and between plans).
    pub hold: usize,
    /// Sampling iterations per plan.
    pub iterations: usize,
    /// Control periods each candidate is continued with the zero action after its horizon (in
    /// an env with a `residual` section: the base controller alone), which values the state a
    /// plan leaves behind; 0 sums the horizon only.
    pub tail: usize,
    /// Standard deviation of the perturbation of the torque action [normalized].
    pub noise_torque: f64,
    /// Standard deviation of the perturbation of the steering action [normalized].
    pub noise_steering: f64,
    /// Softmax temperature, relative to the spread of an iteration's returns.
    pub temperature: f64,
    /// Seed of the perturbations.
    pub seed: u64,
}

impl Default for PlannerParams {
    fn default() -> Self {
        Self { samples: 16, horizon: 10, hold: 10, iterations: 2, tail: 300, noise_torque: 0.3, noise_steering: 0.03, temperature: 0.1, seed: 0 }
    }
}

impl PlannerParams {
    /// Checks the fields (`p` prefixes their names).
    pub fn validate(&self, p: &str) -> Result<()> {
        check(p, "samples", self.samples as f64, Interval::closed(2.0, 4096.0))?;
        check(p, "horizon", self.horizon as f64, Interval::closed(1.0, 1000.0))?;
        check(p, "hold", self.hold as f64, Interval::closed(1.0, 1000.0))?;
        check(p, "iterations", self.iterations as f64, Interval::closed(1.0, 100.0))?;
        check(p, "tail", self.tail as f64, Interval::closed(0.0, 100_000.0))?;
        check(p, "noise_torque", self.noise_torque, Interval::closed(0.0, 2.0))?;
        check(p, "noise_steering", self.noise_steering, Interval::closed(0.0, 2.0))?;
        check(p, "temperature", self.temperature, Interval::open_closed(0.0, 1e3))?;
        if self.horizon * self.hold > 100_000 {
            return Err(inconsistent(p, "horizon", format!("horizon x hold = {} control periods; allowed: at most 100000", self.horizon * self.hold)));
        }
        Ok(())
    }
}

/// One env's planner: its copies of the env, the plan it keeps and the decision it holds.
#[derive(Debug)]
pub struct Planner {
    params: PlannerParams,
    /// `samples` copies of the env (built on the first plan, for its configuration).
    copies: Option<(Batch, BatchBuffers)>,
    /// The kept plan, `horizon` decisions.
    plan: Vec<[f64; 2]>,
    /// The decision being applied and the control steps it still holds for.
    current: [f64; 2],
    left: usize,
    /// The env's time at the last call: a time that goes back is a new episode.
    last_time: f64,
    /// The predicted return of the kept plan over its horizon and tail.
    value: f64,
}

impl Planner {
    /// A planner with `params` (checked).
    pub fn new(params: PlannerParams) -> Result<Self> {
        params.validate("oracle")?;
        Ok(Self { params, copies: None, plan: vec![[0.0; 2]; params.horizon], current: [0.0; 2], left: 0, last_time: f64::NEG_INFINITY, value: 0.0 })
    }

    /// The parameters.
    pub fn params(&self) -> &PlannerParams {
        &self.params
    }

    /// Forgets the kept plan: the next call plans afresh.
    pub fn reset(&mut self) {
        self.plan.iter_mut().for_each(|d| *d = [0.0; 2]);
        (self.left, self.last_time, self.value) = (0, f64::NEG_INFINITY, 0.0);
    }

    /// The predicted return of the kept plan over its horizon and tail (seconds of good
    /// driving).
    pub fn value(&self) -> f64 {
        self.value
    }

    /// The action for `task`'s next step: the held decision, or the first one of a new plan
    /// when it has been held for `hold` periods. A task whose episode has ended gets zeros. Pairs
    /// only: a platoon's agent is one car of many, which this planner does not plan for.
    pub fn act(&mut self, task: &Task) -> Result<[f64; 2]> {
        if task.len() != 1 {
            return Err(inconsistent("", "platoon.followers", format!("the oracle plans for a pair, not a platoon of {}", task.len())));
        }
        if task.done() {
            self.reset();
            return Ok([0.0; 2]);
        }
        let time = task.sim().time();
        if time < self.last_time {
            self.reset();
        }
        self.last_time = time;
        if self.left == 0 {
            self.replan(task)?;
            self.left = self.params.hold;
        }
        self.left -= 1;
        Ok(self.current)
    }

    /// Plans from `task` and keeps the best candidate.
    fn replan(&mut self, task: &Task) -> Result<()> {
        let PlannerParams { samples, horizon, iterations, noise_torque, noise_steering, temperature, seed, .. } = self.params;
        if self.copies.as_ref().is_none_or(|(b, _)| b.config(0).is_ok_and(|c| c != task.config())) {
            let batch = Batch::copies(task, samples)?;
            let buffers = BatchBuffers::for_batch(&batch);
            self.copies = Some((batch, buffers));
        }
        // Draws from the seed and the env's time (in control steps), wherever the env is.
        let step = (task.sim().time() * task.config().timing.control_hz).round() as u64;
        let mut rng = ChaCha8Rng::seed_from_u64(mix(seed ^ mix(step)));
        let sigma = [noise_torque, noise_steering];
        let mut centre = self.plan.clone();
        let mut best = (f64::NEG_INFINITY, centre.clone());
        let mut candidates = vec![vec![[0.0; 2]; horizon]; samples];
        for it in 0..iterations {
            for (k, c) in candidates.iter_mut().enumerate() {
                for (d, m) in c.iter_mut().zip(&centre) {
                    *d = match (it, k) {
                        (_, 0) => *m,
                        (0, 1) => [0.0; 2],
                        _ => std::array::from_fn(|j| (m[j] + sigma[j] * normal(&mut rng)).clamp(-1.0, 1.0)),
                    };
                }
            }
            let returns = self.roll_out(task, &candidates)?;
            let (hi, lo) = returns.iter().fold((f64::NEG_INFINITY, f64::INFINITY), |(h, l), &r| (h.max(r), l.min(r)));
            if let Some((k, &r)) = returns.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1))
                && r > best.0
            {
                best = (r, candidates[k].clone());
            }
            let scale = temperature * (hi - lo).max(1e-12);
            let weights: Vec<f64> = returns.iter().map(|r| ((r - hi) / scale).exp()).collect();
            let total: f64 = weights.iter().sum();
            for (t, m) in centre.iter_mut().enumerate() {
                *m = std::array::from_fn(|j| candidates.iter().zip(&weights).map(|(c, w)| w * c[t][j]).sum::<f64>() / total);
            }
        }
        let (value, kept) = best;
        self.current = kept[0];
        self.value = value;
        // The next plan starts from this one, one decision on (its last decision repeated).
        self.plan.clear();
        self.plan.extend_from_slice(&kept[1..]);
        self.plan.push(kept[horizon - 1]);
        Ok(())
    }

    /// The returns of `candidates` rolled out from `task` in the copies.
    fn roll_out(&mut self, task: &Task, candidates: &[Vec<[f64; 2]>]) -> Result<Vec<f64>> {
        let (batch, buf) = self.copies.as_mut().expect("built before the first rollout");
        let n = candidates.len();
        for i in 0..n {
            batch.load(i, task.clone())?;
        }
        let hold = self.params.hold;
        let (mut returns, mut ended) = (vec![0.0; n], vec![false; n]);
        let (mut actions, mut restart, seeds) = (vec![0.0; 2 * n], vec![false; n], vec![0u64; n]);
        let planned = self.params.horizon * hold;
        for s in 0..planned + self.params.tail {
            for (i, c) in candidates.iter().enumerate() {
                actions[2 * i..2 * i + 2].copy_from_slice(c.get(s / hold).filter(|_| s < planned).unwrap_or(&[0.0; 2]));
            }
            batch.step_or_reset(&actions, &restart, &seeds, buf.out())?;
            for i in 0..n {
                // A copy whose episode ended is restarted (and its rows ignored after).
                restart[i] = buf.terminated[i] || buf.truncated[i];
                if !ended[i] {
                    returns[i] += buf.rewards[i];
                    ended[i] = restart[i];
                }
            }
            if ended.iter().all(|&e| e) {
                break;
            }
        }
        if let Some(i) = returns.iter().position(|r| !r.is_finite()) {
            return Err(Error::State(format!("the oracle's rollout {i} returned {}", returns[i])));
        }
        Ok(returns)
    }
}

/// A standard normal draw (Box-Muller).
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let (u, v) = (1.0 - unit(rng), unit(rng));
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}
