//! A batch of pairs gives bit-identical numbers to the same pairs stepped one by one, for any
//! thread count, including next-step autoresets.

use carfollow_core::batch::{Batch, BatchBuffers, TERMS_LEN};
use carfollow_core::leader::ScenarioName;
use carfollow_core::sensing::sensors::Channel;
use carfollow_core::task::action::{ActionMode, ResidualBase, ResidualParams};
use carfollow_core::task::observation::{OBS_CAP, ObservationMode};
use carfollow_core::task::Task;
use carfollow_core::task::info::INFO_LEN;
use carfollow_core::Config;
use carfollow_core::model::actuator::ActuatorParams;
use carfollow_core::model::tire::TireModel;
use carfollow_core::road::Surface;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn configs() -> Vec<Config> {
    let mut noisy = Config { scenario: ScenarioName::Random, ..Default::default() };
    noisy.sensors.lidar = Channel { noise_std: 0.05, rate_hz: 20.0, delay: 0.08, dropout: 0.1 };
    noisy.sensors.camera = Channel { noise_std: 0.02, dropout: 0.05, ..Default::default() };
    let mut slow = Config { scenario: ScenarioName::StopAndGo, ..Default::default() };
    slow.timing.control_hz = 20.0;
    // Every robustness option at once: friction tires on snow with load transfer, lagging
    // actuators, and per-episode draws.
    let mut rough = Config { scenario: ScenarioName::Random, ..Default::default() };
    rough.vehicle.tire_model = TireModel::Pacejka;
    rough.vehicle.cg_height = 0.55;
    rough.road.surface = Surface::Snow;
    rough.actuators = ActuatorParams { torque_lag: 0.3, steering_lag: 0.1, steering_rate_max: Some(0.5), dead_time: 0.02, ..Default::default() };
    rough.randomize.mass = Some((1300.0, 2200.0));
    rough.randomize.friction = Some((0.2, 0.9));
    rough.randomize.sensor_delay = Some((0.0, 0.1));
    vec![
        Config::default(),
        Config { scenario: ScenarioName::Random, ..Default::default() },
        noisy,
        slow,
        Config { scenario: ScenarioName::Random, ..Default::default() },
        rough,
    ]
}

fn actions(rng: &mut ChaCha8Rng, n: usize) -> Vec<f64> {
    // Mostly gentle actions (episodes last), sometimes wild ones (episodes end).
    (0..2 * n).map(|_| (rng.next_u64() % 2001) as f64 / 1000.0 - 1.0).map(|a| a * 0.2).collect()
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Steps `cfgs` in a batch on `threads` threads against one [`Task`] per env stepped alone,
/// with next-step autoresets, for `steps` steps: every output bit for bit.
fn check_parity(cfgs: &[Config], steps: usize, threads: &[usize]) {
    let n = cfgs.len();
    let seeds: Vec<u64> = (0..n as u64).map(|i| 100 + i).collect();

    // Reference: one Task per env, stepped alone, with autoreset after each episode end.
    let mut singles: Vec<Task> = cfgs.iter().zip(&seeds).map(|(c, &s)| Task::new(c, s).unwrap()).collect();
    let mut reference = Vec::new();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut done = vec![false; n];
    let mut reset_count = vec![0u64; n];
    for _ in 0..steps {
        let a = actions(&mut rng, n);
        let mut row = Vec::new();
        for i in 0..n {
            let (r, term, trunc) = if done[i] {
                reset_count[i] += 1;
                singles[i].reset(seeds[i] + 1000 * reset_count[i]).unwrap();
                (0.0, false, false)
            } else {
                let o = singles[i].step([a[2 * i], a[2 * i + 1]]).unwrap();
                (o.reward, o.terminated, o.truncated)
            };
            done[i] = term || trunc;
            let mut obs = [0f32; OBS_CAP];
            singles[i].observe(&mut obs);
            row.push((obs, r, term, trunc, singles[i].info_values(), singles[i].terms().values()));
        }
        reference.push(row);
    }
    assert!(reset_count.iter().any(|&c| c > 0), "the run must exercise autoreset");

    for &threads in threads {
        let mut batch = Batch::new(cfgs, &seeds, threads).unwrap();
        let mut buf = BatchBuffers::for_batch(&batch);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut done = vec![false; n];
        let mut reset_count = vec![0u64; n];
        for (k, row) in reference.iter().enumerate() {
            let a = actions(&mut rng, n);
            let mut reset_seeds = vec![0u64; n];
            for i in 0..n {
                if done[i] {
                    reset_count[i] += 1;
                    reset_seeds[i] = seeds[i] + 1000 * reset_count[i];
                }
            }
            batch.step_or_reset(&a, &done, &reset_seeds, buf.out()).unwrap();
            let d = batch.obs_len();
            for (i, (obs, r, term, trunc, info, terms)) in row.iter().enumerate() {
                assert_eq!(&buf.obs[i * d..(i + 1) * d], &obs[..d], "obs, env {i}, step {k}, {threads} threads");
                assert_eq!(buf.rewards[i].to_bits(), r.to_bits(), "reward, env {i}, step {k}");
                assert_eq!((buf.terminated[i], buf.truncated[i]), (*term, *trunc), "flags, env {i}, step {k}");
                assert_eq!(bits(&buf.info[i * INFO_LEN..(i + 1) * INFO_LEN]), bits(info), "info, env {i}, step {k}");
                assert_eq!(bits(&buf.terms[i * TERMS_LEN..(i + 1) * TERMS_LEN]), bits(terms), "terms, env {i}, step {k}");
                done[i] = *term || *trunc;
            }
        }
        // A copy of an env taken out of its lane continues as the single env does.
        for i in [0, n / 2, n - 1] {
            assert_eq!(batch.state(i).unwrap(), singles[i].state(), "state of env {i}");
        }
    }
}

#[test]
fn batch_matches_single_envs_for_any_thread_count() {
    check_parity(&configs(), 600, &[0, 1, 2, 3]);
}

#[test]
fn envs_stepped_in_simd_lanes_match_single_envs() {
    // Blocks of eight envs share one sim of eight lanes when their rates agree, whatever else
    // differs (scenarios, sensors, actuators, tire models, draws): 22 envs make a block of
    // eight mixed ones, a block holding the 20 Hz env (stepped env by env), and a block of six
    // (two padding lanes).
    let mut fiala = Config { scenario: ScenarioName::Random, ..Default::default() };
    fiala.vehicle.tire_model = TireModel::Fiala;
    fiala.road.surface = Surface::Wet;
    let cfgs = configs();
    let same_rate: Vec<Config> = cfgs.iter().filter(|c| c.timing.control_hz == 100.0).cloned().chain([fiala]).collect();
    let slow = cfgs.iter().find(|c| c.timing.control_hz != 100.0).unwrap().clone();
    let mut mixed: Vec<Config> = same_rate.iter().cycle().take(8).cloned().collect();
    mixed.extend(same_rate.iter().cycle().skip(3).take(4).cloned());
    mixed.push(slow);
    mixed.extend(same_rate.iter().cycle().skip(1).take(9).cloned());
    assert_eq!(mixed.len(), 22);
    check_parity(&mixed, 400, &[1, 2]);
}

#[test]
fn residual_rate_and_observed_actuators_batch_like_single_envs() {
    // The residual base runs inside the step, lane by lane; the rate mode integrates per env:
    // both, with observed (lagging, delayed) actuators and observers, stay bit-identical in SIMD
    // lanes.
    let with = |c: &Config, base: ResidualBase| {
        let mut c = c.clone();
        c.residual = Some(ResidualParams { base, scale: 0.4, steering_scale: None });
        c.action.mode = ActionMode::Rate;
        c.actuators.observed = true;
        c.observer.observed = true;
        c
    };
    let cfgs = configs();
    let fast: Vec<&Config> = cfgs.iter().filter(|c| c.timing.control_hz == 100.0).collect();
    let mixed: Vec<Config> = (0..11).map(|i| with(fast[i % fast.len()], [ResidualBase::Smc, ResidualBase::Pd, ResidualBase::Idm][i % 3])).collect();
    // Long enough for the 20 s lane change to end and autoreset.
    check_parity(&mixed, 2100, &[1, 2]);
    let mut other = mixed.clone();
    other[3].actuators.observed = false;
    let e = Batch::new(&other, &(0..11).collect::<Vec<_>>(), 0).unwrap_err().to_string();
    assert!(e.contains("configs[3]") && e.contains("same entries"), "{e}");
    let mut other = mixed.clone();
    other[5].observer.observed = false;
    let e = Batch::new(&other, &(0..11).collect::<Vec<_>>(), 0).unwrap_err().to_string();
    assert!(e.contains("configs[5].observer.observed") && e.contains("same entries"), "{e}");
}

#[test]
fn every_observation_mode_batches() {
    for mode in [ObservationMode::Estimated, ObservationMode::Measured, ObservationMode::Full] {
        let cfg = Config { observation: mode, ..Default::default() };
        let mut b = Batch::uniform(&cfg, &[1, 2], 0).unwrap();
        let mut buf = BatchBuffers::for_batch(&b);
        assert_eq!(buf.obs.len(), 2 * mode.len());
        b.reset(&[1, 2], buf.out()).unwrap();
        b.step_or_reset(&[0.1, 0.0, -0.1, 0.0], &[false, false], &[0, 0], buf.out()).unwrap();
        assert!(buf.obs.iter().all(|o| o.is_finite()));
    }
    let mixed = [Config::default(), Config { observation: ObservationMode::Full, ..Default::default() }];
    let e = Batch::new(&mixed, &[0, 1], 0).unwrap_err().to_string();
    assert!(e.contains("configs[1].observation"), "{e}");
}

#[test]
fn protocol_scenarios_switch_targets_in_simd_lanes_like_single_envs() {
    // Cut-ins and cut-outs (other cars advanced lane by lane, target switches restarting the
    // sensors' delay lines and the observers of one lane) beside the NCAP tests and the paper's
    // scenarios in the same lane groups, with noisy, delayed sensors in some.
    use carfollow_core::leader::protocol::ProtocolParams;
    let with = |name: ScenarioName, protocol: ProtocolParams, noisy: bool| {
        let mut c = Config { scenario: name, protocol, ..Default::default() };
        if noisy {
            c.sensors.lidar = Channel { noise_std: 0.05, rate_hz: 20.0, delay: 0.08, dropout: 0.1 };
        }
        c.residual = Some(ResidualParams { base: ResidualBase::Smc, scale: 0.2, steering_scale: None });
        c
    };
    let p = ProtocolParams::default();
    let cfgs = vec![
        with(ScenarioName::CutIn, ProtocolParams { gap: Some(10.0), ..p }, true),
        with(ScenarioName::CutOut, ProtocolParams { speed: Some(50.0), ..p }, false),
        with(ScenarioName::Ccrs, ProtocolParams { speed: Some(40.0), ..p }, true),
        with(ScenarioName::LaneChange, p, false),
        with(ScenarioName::CutIn, ProtocolParams { target_speed: Some(70.0), gap: Some(20.0), ..p }, false),
        with(ScenarioName::Ccrb, ProtocolParams { gap: Some(40.0), decel: Some(6.0), ..p }, false),
        with(ScenarioName::CutOut, ProtocolParams { speed: Some(90.0), target_speed: Some(30.0), ..p }, true),
        with(ScenarioName::Ccrm, p, false),
        with(ScenarioName::CutIn, p, true),
        with(ScenarioName::Random, p, false),
    ];
    check_parity(&cfgs, 2100, &[1, 2]);
}

#[test]
fn the_safety_filter_in_the_step_batches_like_single_envs() {
    // The filter acts inside the step, lane by lane, on each env's held sensors; with barriers
    // wide enough that it acts in most steps (and a residual under it in some envs).
    use carfollow_core::control::safety::{LaneBarrier, SafetyParams};
    use carfollow_core::sensing::lane::LaneCamera;
    let with = |c: &Config, i: usize| {
        let mut c = c.clone();
        // Every third with the lane barrier, its camera noisy in one of two.
        let camera = LaneCamera { offset_noise: 0.2 * (i % 2) as f64, heading_noise: 0.01 };
        let lane = (i % 3 == 2).then_some(LaneBarrier { margin: 2.5, gain: 2.0, camera });
        c.safety = Some(SafetyParams { min_gap: [2.0, 30.0, 60.0][i % 3], lag: 0.2, lane, ..Default::default() });
        if i % 2 == 1 {
            c.residual = Some(ResidualParams { base: ResidualBase::Smc, scale: 0.4, steering_scale: None });
        }
        c
    };
    let cfgs = configs();
    let fast: Vec<&Config> = cfgs.iter().filter(|c| c.timing.control_hz == 100.0).collect();
    let plain: Vec<Config> = (0..11).map(|i| with(fast[i % fast.len()], 2 * i)).collect();
    let residual: Vec<Config> = (0..11).map(|i| with(fast[i % fast.len()], 2 * i + 1)).collect();
    check_parity(&plain, 2100, &[1, 2]);
    check_parity(&residual, 2100, &[1, 2]);
}
