//! Property tests over random valid configurations, scenarios and action sequences, extreme
//! ones included (full brake and full steer at top speed, standstill, near-collision, ice-like
//! tires, slow physics, friction tires on every surface, lagging and delayed actuators, delayed
//! and dropping sensors, per-episode randomisation): nothing panics, the state and every observation stay finite and
//! inside the declared bounds, and an episode that fails physically ends with a reason.

use carfollow_core::sim::TimingParams;
use carfollow_core::leader::ScenarioName;
use carfollow_core::sensing::sensors::Channel;
use carfollow_core::task::observation::{OBS_BOUND, OBS_MAX, ObservationMode};
use carfollow_core::task::{INFO_FIELDS, Task};
use carfollow_core::Config;
use carfollow_core::model::actuator::ActuatorParams;
use carfollow_core::model::tire::TireModel;
use carfollow_core::road::Surface;
use proptest::prelude::*;

/// The diagnostics that may be infinite by definition (no closing, standing still).
const MAY_BE_INFINITE: [&str; 2] = ["ttc", "time_headway"];

fn scenario() -> impl Strategy<Value = ScenarioName> {
    prop_oneof![Just(ScenarioName::LaneChange), Just(ScenarioName::StopAndGo), Just(ScenarioName::Random)]
}

fn mode() -> impl Strategy<Value = ObservationMode> {
    prop_oneof![Just(ObservationMode::Estimated), Just(ObservationMode::Measured), Just(ObservationMode::Full)]
}

fn tire() -> impl Strategy<Value = TireModel> {
    prop_oneof![Just(TireModel::Linear), Just(TireModel::Fiala), Just(TireModel::Pacejka)]
}

fn surface() -> impl Strategy<Value = Surface> {
    prop::sample::select(Surface::ALL.to_vec())
}

fn timing() -> impl Strategy<Value = TimingParams> {
    prop_oneof![
        Just(TimingParams { physics_hz: 1000.0, control_hz: 100.0 }),
        Just(TimingParams { physics_hz: 100.0, control_hz: 10.0 }),
        Just(TimingParams { physics_hz: 2000.0, control_hz: 20.0 }),
        Just(TimingParams { physics_hz: 500.0, control_hz: 500.0 }),
    ]
}

prop_compose! {
    fn config()(
        scenario in scenario(), observation in mode(), timing in timing(),
        mass in 600.0..4000.0f64, cornering in 1000.0..120_000.0f64, low_speed in 0.3..3.0f64,
        noise in prop_oneof![Just(0.0), 0.0..0.5f64], rate in prop_oneof![Just(0.0), 5.0..100.0f64],
        gap in prop_oneof![(1.0..3.0f64).prop_map(|g| (g, g + 1.0)), Just((15.0, 50.0))],
        top_speed in prop_oneof![Just(false), Just(true)],
        gain_scale in 0.2..5.0f64,
        (delay, dropout) in (prop_oneof![Just(0.0), 0.0..0.3f64], prop_oneof![Just(0.0), 0.0..0.9f64]),
        (tire, surface, cg_height) in (tire(), surface(), 0.0..1.0f64),
        (torque_lag, steering_lag, dead_time) in (prop_oneof![Just(0.0), 0.0..1.0f64], prop_oneof![Just(0.0), 0.0..0.3f64], prop_oneof![Just(0.0), 0.0..0.2f64]),
        steering_rate_max in prop_oneof![Just(None), (0.05..2.0f64).prop_map(Some)],
        randomized in any::<bool>(),
    ) -> Config {
        let mut c = Config { scenario, observation, timing, ..Default::default() };
        c.vehicle.mass = mass;
        c.vehicle.yaw_inertia = mass * 1.7;
        c.vehicle.cornering_front = cornering;
        c.vehicle.cornering_rear = cornering;
        c.vehicle.low_speed = low_speed;
        c.sensors.lidar = Channel { noise_std: noise, rate_hz: rate.min(timing.physics_hz), delay, dropout };
        c.sensors.camera = Channel { noise_std: noise * 0.1, delay, ..Default::default() };
        c.sensors.stereo = Channel { noise_std: noise * 0.01, dropout, ..Default::default() };
        c.sensors.leader_speed = Channel { noise_std: noise, ..Default::default() };
        c.vehicle.tire_model = tire;
        if tire != TireModel::Linear {
            c.road.surface = surface;
            c.vehicle.cg_height = cg_height;
        }
        c.actuators = ActuatorParams { torque_lag, steering_lag, steering_rate_max, dead_time, ..Default::default() };
        if randomized {
            c.randomize.mass = Some((mass * 0.8, mass * 1.5));
            c.randomize.cornering_front = Some((cornering * 0.7, cornering));
            c.randomize.sensor_delay = Some((0.0, 0.15));
            c.randomize.torque_lag = Some((0.0, 0.5));
            if tire != TireModel::Linear {
                c.randomize.surfaces = Some(vec![Surface::Wet, Surface::Ice].into());
            }
        }
        c.observer.dxr.gain *= gain_scale;
        c.observer.dyr.gain *= gain_scale;
        c.random.initial_gap = gap;
        if top_speed {
            c.random.initial_speed = (38.0, 40.0);
            c.random.speed = (35.0, 40.0);
        }
        c
    }
}

fn actions() -> impl Strategy<Value = Vec<[f64; 2]>> {
    prop_oneof![
        // Extremes held: full brake / full drive with full steer either way, or nothing.
        prop::sample::select(vec![[-1.0, 1.0], [-1.0, -1.0], [1.0, 1.0], [1.0, -0.3], [0.0, 0.0], [-1.0, 0.0]])
            .prop_map(|a| vec![a; 400]),
        // Random, including out-of-range values (clipped).
        prop::collection::vec(prop::array::uniform2(-3.0..3.0f64), 1..400),
        // Bang-bang chattering.
        Just((0..400).map(|k| if k % 2 == 0 { [1.0, 1.0] } else { [-1.0, -1.0] }).collect()),
    ]
}

fn check_outputs(task: &Task) -> Result<(), TestCaseError> {
    let mut obs = [f32::NAN; OBS_MAX];
    let n = task.config().observation.len();
    task.observe(&mut obs[..n]);
    for (i, o) in obs[..n].iter().enumerate() {
        prop_assert!(o.is_finite() && o.abs() <= OBS_BOUND as f32, "obs[{i}] = {o}");
    }
    for (name, v) in INFO_FIELDS.iter().zip(task.info_values()) {
        prop_assert!(!v.is_nan(), "info {name} is NaN");
        prop_assert!(v.is_finite() || MAY_BE_INFINITE.contains(name), "info {name} = {v}");
    }
    prop_assert!(task.terms().total().is_finite());
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn any_valid_config_and_actions_stay_finite_and_end_with_a_reason(cfg in config(), seed in any::<u64>(), acts in actions()) {
        let mut task = match Task::new(&cfg, seed) {
            Ok(t) => t,
            // A valid-looking combination the validation refuses (e.g. stiff tires at 100 Hz)
            // must be refused with a named field, not a panic.
            Err(e) => {
                prop_assert!(e.to_string().contains('.'), "{e}");
                return Ok(());
            }
        };
        check_outputs(&task)?;
        for a in acts {
            let out = task.step(a).unwrap();
            prop_assert!(task.sim().is_finite(), "state not finite at t = {}", task.sim().time());
            prop_assert!(out.reward.is_finite());
            check_outputs(&task)?;
            prop_assert_eq!(out.terminated, out.reason.is_some());
            if out.terminated || out.truncated {
                prop_assert!(task.step([0.0, 0.0]).is_err(), "stepping past the end is refused");
                break;
            }
        }
    }

    #[test]
    fn spinning_out_at_top_speed_terminates_with_a_reason(seed in any::<u64>(), steer in prop_oneof![Just(1.0), Just(-1.0)]) {
        let mut cfg = Config { scenario: ScenarioName::Random, ..Default::default() };
        cfg.random.initial_speed = (38.0, 40.0);
        cfg.random.speed = (35.0, 40.0);
        let mut task = Task::new(&cfg, seed).unwrap();
        let mut reason = None;
        for _ in 0..2000 {
            let out = task.step([1.0, steer]).unwrap();
            check_outputs(&task)?;
            if out.terminated {
                reason = out.reason;
                break;
            }
        }
        prop_assert!(reason.is_some(), "full steer at top speed must end the episode");
    }
}
