//! The sampling planner on the simulator (the oracle): its rollouts replay the env exactly, it
//! does at least as well as its base controller, it is deterministic, and it refuses what it
//! cannot plan.

use carfollow_core::batch::plan::{Planner, PlannerParams};
use carfollow_core::batch::{Batch, BatchBuffers};
use carfollow_core::leader::ScenarioName;
use carfollow_core::task::action::{ResidualBase, ResidualParams};
use carfollow_core::{Config, Task};

fn residual(scenario: ScenarioName) -> Config {
    Config { scenario, residual: Some(ResidualParams { base: ResidualBase::Smc, scale: 1.0, steering_scale: None }), ..Default::default() }
}

/// The return of `task` driven by `act` to the end of its episode.
fn episode_return(mut task: Task, mut act: impl FnMut(&Task) -> [f64; 2]) -> f64 {
    let mut total = 0.0;
    loop {
        let a = act(&task);
        let step = task.step(a).unwrap();
        total += step.reward;
        if step.terminated || step.truncated {
            return total;
        }
    }
}

#[test]
fn copies_in_a_batch_step_as_the_task_alone() {
    // A snapshot loaded into every row of a batch (SIMD lanes) steps bit for bit as the task.
    let mut task = Task::new(&Config { scenario: ScenarioName::Random, ..Default::default() }, 11).unwrap();
    for _ in 0..250 {
        task.step([0.2, 0.0]).unwrap();
    }
    let mut batch = Batch::copies(&task, 9).unwrap();
    let mut buf = BatchBuffers::for_batch(&batch);
    for i in 0..9 {
        batch.load(i, task.clone()).unwrap();
    }
    let actions: Vec<f64> = (0..9).flat_map(|i| [0.1 * i as f64 - 0.4, 0.0]).collect();
    for _ in 0..300 {
        batch.step_or_reset(&actions, &[false; 9], &[0; 9], buf.out()).unwrap();
    }
    for i in [0, 4, 8] {
        let mut alone = task.clone();
        for _ in 0..300 {
            alone.step([actions[2 * i], actions[2 * i + 1]]).unwrap();
        }
        assert_eq!(batch.state(i).unwrap(), alone.state(), "row {i}");
    }
    let other = Task::new(&Config { scenario: ScenarioName::StopAndGo, ..Default::default() }, 0).unwrap();
    let e = batch.load(3, other).unwrap_err();
    assert!(e.to_string().contains("another configuration"), "{e}");
}

#[test]
fn the_predicted_value_is_what_the_env_returns() {
    // With the zero sequence as its only candidate, the plan's value is the return of the zero
    // action (the base controller alone) over the horizon, stepped in the env itself.
    let cfg = residual(ScenarioName::StopAndGo);
    let mut task = Task::new(&cfg, 0).unwrap();
    for _ in 0..400 {
        task.step([0.0; 2]).unwrap();
    }
    let params = PlannerParams { samples: 2, horizon: 7, hold: 9, iterations: 1, tail: 20, ..Default::default() };
    let mut planner = Planner::new(params).unwrap();
    assert_eq!(planner.act(&task).unwrap(), [0.0; 2]);
    let mut alone = task.clone();
    let expected: f64 = (0..83).map(|_| alone.step([0.0; 2]).unwrap().reward).sum();
    assert_eq!(planner.value(), expected);
}

#[test]
fn the_oracle_beats_its_base_controller_and_repeats_itself() {
    let cfg = residual(ScenarioName::StopAndGo);
    let base = episode_return(Task::new(&cfg, 0).unwrap(), |_| [0.0; 2]);
    let params = PlannerParams { samples: 8, horizon: 10, hold: 10, iterations: 1, tail: 200, ..Default::default() };
    let run = || {
        let mut planner = Planner::new(params).unwrap();
        episode_return(Task::new(&cfg, 0).unwrap(), |t| planner.act(t).unwrap())
    };
    let oracle = run();
    assert!(oracle > base + 0.05, "oracle {oracle} vs the reference alone {base}");
    assert_eq!(run(), oracle, "the same episode, the same plan");
}

#[test]
fn bad_parameters_and_platoons_are_refused() {
    let e = Planner::new(PlannerParams { samples: 1, ..Default::default() }).unwrap_err();
    assert_eq!(e.to_string(), "oracle.samples = 1 is out of range; allowed: [2, 4096]");
    let e = Planner::new(PlannerParams { noise_torque: f64::NAN, ..Default::default() }).unwrap_err();
    assert!(e.to_string().starts_with("oracle.noise_torque = NaN"), "{e}");
    let mut cfg = Config::default();
    cfg.platoon.followers = 3;
    let mut planner = Planner::new(PlannerParams::default()).unwrap();
    let e = planner.act(&Task::new(&cfg, 0).unwrap()).unwrap_err();
    assert!(e.to_string().contains("platoon of 3"), "{e}");
}
