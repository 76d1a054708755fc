//! Control-step throughput at the default rates (control 100 Hz, physics 1 kHz: 10 RK4
//! substeps, sensors and observers per control step): one pair, and batches of 64 and 1024;
//! and one pair and a batch of 1024 under each robustness option, whose cost the default path
//! must not pay, under a residual on the reference controller and behind the safety filter (both
//! run inside the step); and
//! platoons of 8 followers, alone and 128 of them (1024 vehicles, as the pair batch of 1024),
//! counted in vehicle-steps.
//!
//! cargo bench -p carfollow-core --bench step

use std::hint::black_box;

use carfollow_core::batch::{Batch, BatchBuffers};
use carfollow_core::control::safety::{LaneBarrier, SafetyParams};
use carfollow_core::leader::ScenarioName;
use carfollow_core::model::actuator::ActuatorParams;
use carfollow_core::sensing::sensors::Channel;
use carfollow_core::task::action::{ResidualBase, ResidualParams};
use carfollow_core::task::observation::OBS_CAP;
use carfollow_core::model::tire::TireModel;
use carfollow_core::road::Surface;
use carfollow_core::{Config, Task};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

/// `Random-v0`'s defaults: 60 s episodes of random leader behaviour.
fn cfg() -> Config {
    Config { scenario: ScenarioName::Random, ..Default::default() }
}

/// A gentle constant action. The follower does not steer, so it leaves the road at the
/// leader's lane changes and episodes end every few hundred steps: resets (a new random
/// scenario each) are part of the measured cost, as in training.
const ACTION: [f64; 2] = [0.02, 0.0];

/// The robustness options, one at a time and all together.
fn variants() -> Vec<(&'static str, Config)> {
    let mut friction = cfg();
    friction.vehicle.tire_model = TireModel::Pacejka;
    friction.vehicle.cg_height = 0.55;
    friction.road.surface = Surface::Wet;
    let mut actuators = cfg();
    actuators.actuators = ActuatorParams { torque_lag: 0.3, steering_lag: 0.1, steering_rate_max: Some(0.5), dead_time: 0.05, ..Default::default() };
    let mut sensors = cfg();
    sensors.sensors.lidar = Channel { noise_std: 0.1, rate_hz: 20.0, delay: 0.08, dropout: 0.05 };
    sensors.sensors.camera = Channel { noise_std: 0.05, delay: 0.1, ..Default::default() };
    let mut randomized = friction.clone();
    randomized.actuators = actuators.actuators;
    randomized.sensors = sensors.sensors;
    randomized.randomize.mass = Some((1300.0, 2400.0));
    randomized.randomize.friction = Some((0.3, 1.0));
    randomized.randomize.sensor_delay = Some((0.0, 0.1));
    // The agent's options: the paper's controller under a residual, with observed actuators.
    let mut residual = cfg();
    residual.residual = Some(ResidualParams { base: ResidualBase::Smc, scale: 0.5, steering_scale: None });
    residual.actuators.observed = true;
    vec![
        ("task_step", cfg()),
        ("task_step_pacejka", friction),
        ("task_step_actuators", actuators),
        ("task_step_sensors", sensors),
        ("task_step_all_randomized", randomized),
        ("task_step_residual", residual),
        // A test protocol with a second car ahead: the cut-in car advanced lane by lane, the
        // target selected every control step and switched once per episode.
        ("task_step_cut_in", Config { scenario: ScenarioName::CutIn, ..Default::default() }),
        // The safety filter on the agent's command inside the step.
        ("task_step_safety", Config { safety: Some(SafetyParams::default()), ..cfg() }),
        // Both barriers, the lane camera's reading located on the road every step; and the
        // episode refereed on that exact position, located once more.
        ("task_step_lane_barrier", lane_barrier(false)),
        ("task_step_lane_barrier_exact_road", lane_barrier(true)),
    ]
}

fn lane_barrier(exact_road: bool) -> Config {
    let mut c = Config { safety: Some(SafetyParams { lane: Some(LaneBarrier::default()), ..Default::default() }), ..cfg() };
    c.termination.exact_road = exact_road;
    c
}

fn single(c: &mut Criterion) {
    let mut g = c.benchmark_group("single");
    g.throughput(Throughput::Elements(1));
    for (name, cfg) in variants() {
        let mut task = Task::new(&cfg, 1).unwrap();
        let mut obs = [0f32; OBS_CAP];
        let len = cfg.layout().len();
        g.bench_function(name, |b| {
            b.iter(|| {
                if task.done() {
                    let seed = task.state().episode.seed + 1;
                    task.reset(seed).unwrap();
                }
                let o = task.step(black_box(ACTION)).unwrap();
                task.observe(&mut obs[..len]);
                black_box((o, task.info_values()));
            })
        });
    }
    g.finish();
}

fn batch(c: &mut Criterion) {
    let mut g = c.benchmark_group("batch");
    // The default at two sizes, then every option at 1024 (in SIMD lanes, what has no lane form
    // runs lane by lane: the options' cost in the batch).
    let mut cases: Vec<(String, Config, usize)> = vec![("step_64".into(), cfg(), 64), ("step_1024".into(), cfg(), 1024)];
    cases.extend(variants().into_iter().skip(1).map(|(name, c)| (name.replace("task_step", "step_1024"), c, 1024)));
    for (name, cfg, n) in cases {
        let seeds: Vec<u64> = (0..n as u64).collect();
        let mut b = Batch::uniform(&cfg, &seeds, 0).unwrap();
        let mut buf = BatchBuffers::for_batch(&b);
        let actions: Vec<f64> = ACTION.iter().copied().cycle().take(2 * n).collect();
        let mut reset = vec![false; n];
        let mut reset_seeds = seeds.clone();
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(name, |bench| {
            bench.iter(|| {
                b.step_or_reset(black_box(&actions), &reset, &reset_seeds, buf.out()).unwrap();
                for (i, r) in reset.iter_mut().enumerate() {
                    *r = buf.terminated[i] || buf.truncated[i];
                    reset_seeds[i] += *r as u64 * n as u64;
                }
            })
        });
    }
    g.finish();
}

/// `followers` followers behind `Random-v0`'s leader, every one an agent.
fn platoon_cfg(followers: u32) -> Config {
    let mut c = cfg();
    c.platoon.followers = followers;
    c
}

fn platoon(c: &mut Criterion) {
    const FOLLOWERS: usize = 8;
    let mut g = c.benchmark_group("platoon");
    g.throughput(Throughput::Elements(FOLLOWERS as u64));
    let mut task = Task::new(&platoon_cfg(FOLLOWERS as u32), 1).unwrap();
    let actions = [ACTION; FOLLOWERS];
    g.bench_function("task_step_rows_8", |b| {
        b.iter(|| {
            if task.done() {
                let seed = task.state().episode.seed + 1;
                task.reset(seed).unwrap();
            }
            black_box(task.step_rows(black_box(&actions)).unwrap());
        })
    });
    let n = 128usize;
    let seeds: Vec<u64> = (0..n as u64).collect();
    let mut b = Batch::uniform(&platoon_cfg(FOLLOWERS as u32), &seeds, 0).unwrap();
    let mut buf = BatchBuffers::for_batch(&b);
    let actions: Vec<f64> = ACTION.iter().copied().cycle().take(2 * n * FOLLOWERS).collect();
    let mut reset = vec![false; n];
    let mut reset_seeds = seeds.clone();
    g.throughput(Throughput::Elements((n * FOLLOWERS) as u64));
    g.bench_function("batch_step_128x8", |bench| {
        bench.iter(|| {
            b.step_or_reset(black_box(&actions), &reset, &reset_seeds, buf.out()).unwrap();
            for (i, r) in reset.iter_mut().enumerate() {
                // A platoon's rows end together: its first row says.
                *r = buf.terminated[i * FOLLOWERS] || buf.truncated[i * FOLLOWERS];
                reset_seeds[i] += *r as u64 * n as u64;
            }
        })
    });
    g.finish();
}

criterion_group!(benches, single, batch, platoon);
criterion_main!(benches);
