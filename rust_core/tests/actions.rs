//! The action modes: a residual on a base controller that runs inside the step, the rate mode,
//! and the observed actuators; each against what it must equal, and its bad input.

use carfollow_core::control::autopilot::{Autopilot, Pilot};
use carfollow_core::leader::ScenarioName;
use carfollow_core::task::action::{ActionMode, ResidualBase, ResidualParams, command_to_action};
use carfollow_core::task::info::{INFO_FIELDS, INFO_LEN};
use carfollow_core::task::observation::{OBS_CAP, OBS_MAX};
use carfollow_core::task::termination::TerminationReason;
use carfollow_core::{Config, Task};

fn info(task: &Task, name: &str) -> f64 {
    task.info_values()[INFO_FIELDS.iter().position(|f| *f == name).unwrap()]
}

fn observe(task: &Task) -> Vec<f32> {
    let mut obs = [0f32; OBS_CAP];
    let n = task.config().layout().len();
    task.observe(&mut obs[..n]);
    obs[..n].to_vec()
}

#[test]
fn residual_with_zero_action_is_its_base_controller() {
    // A zero residual drives exactly as the base controller stepped by hand on the same input,
    // for each base; the observation previews the base's action and info reports it.
    for (base, kind) in [(ResidualBase::Smc, Autopilot::Smc), (ResidualBase::Pd, Autopilot::Pd), (ResidualBase::Idm, Autopilot::Idm)] {
        let plain = Config { scenario: ScenarioName::StopAndGo, ..Default::default() };
        let residual = Config { residual: Some(ResidualParams { base, scale: 0.3, steering_scale: None }), ..plain.clone() };
        let mut by_hand = Task::new(&plain, 3).unwrap();
        let mut inside = Task::new(&residual, 3).unwrap();
        let pilot = Pilot::new(kind, &plain.controller, plain.spacing, plain.controller_vehicle(), plain.timing.control_dt());
        let mut state = pilot.initial_state();
        assert_eq!(observe(&inside).len(), OBS_MAX + 4);
        for k in 0..1500 {
            let (cmd, next) = pilot.step(state, &by_hand.input());
            state = next;
            let a = command_to_action(cmd, &plain.vehicle);
            let preview = observe(&inside);
            assert_eq!(&preview[OBS_MAX..OBS_MAX + 2], &[a[0] as f32, a[1] as f32], "{base:?} preview, step {k}");
            let o1 = by_hand.step(a).unwrap();
            let o2 = inside.step([0.0, 0.0]).unwrap();
            assert_eq!(o1, o2, "{base:?} step {k}");
            assert_eq!(by_hand.state().sim, inside.state().sim, "{base:?} step {k}");
            assert_eq!([info(&inside, "base_torque"), info(&inside, "base_steering")], a);
            assert_eq!(info(&by_hand, "base_torque"), 0.0);
            if o1.terminated || o1.truncated {
                break;
            }
        }
    }
}

#[test]
fn residual_adds_the_scaled_action_and_clips() {
    let cfg = Config { residual: Some(ResidualParams { base: ResidualBase::Smc, scale: 0.5, steering_scale: None }), ..Default::default() };
    let mut task = Task::new(&cfg, 0).unwrap();
    for _ in 0..50 {
        task.step([0.2, -0.1]).unwrap();
    }
    let base = [info(&task, "base_torque"), info(&task, "base_steering")];
    let applied = task.row_action(0);
    assert_eq!(applied, [(base[0] + 0.1).clamp(-1.0, 1.0), (base[1] - 0.05).clamp(-1.0, 1.0)]);
    let obs = observe(&task);
    assert_eq!(&obs[OBS_MAX + 2..], &[0.2, -0.1], "the agent's own action is observed");
    task.step([5.0, 0.0]).unwrap();
    assert!(task.row_action(0)[0] <= 1.0, "the command is clipped after adding");
}

#[test]
fn residual_steering_scale_sets_the_steering_authority_alone() {
    // The same agent actions with the steering's authority at 0.1 instead of the torque's 0.5:
    // the torque command is the same as with one scale, the steering's adds 0.1 * action[1].
    let one = Config { residual: Some(ResidualParams { base: ResidualBase::Smc, scale: 0.5, steering_scale: None }), ..Default::default() };
    let both = Config { residual: Some(ResidualParams { base: ResidualBase::Smc, scale: 0.5, steering_scale: Some(0.5) }), ..Default::default() };
    let split = Config { residual: Some(ResidualParams { base: ResidualBase::Smc, scale: 0.5, steering_scale: Some(0.1) }), ..Default::default() };
    let (mut a, mut b, mut c) = (Task::new(&one, 0).unwrap(), Task::new(&both, 0).unwrap(), Task::new(&split, 0).unwrap());
    for _ in 0..50 {
        a.step([0.2, -0.4]).unwrap();
        b.step([0.2, -0.4]).unwrap();
        c.step([0.2, -0.4]).unwrap();
    }
    assert_eq!(a.state().sim, b.state().sim, "steering_scale equal to scale is the one scale, bit for bit");
    let base = [info(&c, "base_torque"), info(&c, "base_steering")];
    assert_eq!(c.row_action(0), [(base[0] + 0.5 * 0.2).clamp(-1.0, 1.0), (base[1] + 0.1 * -0.4).clamp(-1.0, 1.0)]);
    let bad = Config { residual: Some(ResidualParams { base: ResidualBase::Smc, scale: 0.5, steering_scale: Some(-0.1) }), ..Default::default() };
    let Err(e) = Task::new(&bad, 0) else { panic!("a negative steering_scale is refused") };
    assert_eq!(e.to_string(), "residual.steering_scale = -0.1 is out of range; allowed: [0, 2]");
}

#[test]
fn a_zero_steering_scale_leaves_the_steering_to_the_base() {
    // Torque-only: the agent's steering entry is ignored, whatever it is; its torque still adds.
    let cfg = Config { residual: Some(ResidualParams { base: ResidualBase::Smc, scale: 0.5, steering_scale: Some(0.0) }), ..Default::default() };
    let (mut a, mut b) = (Task::new(&cfg, 3).unwrap(), Task::new(&cfg, 3).unwrap());
    for k in 0..80 {
        let s = if k % 2 == 0 { 1.0 } else { -1.0 };
        a.step([0.3, s]).unwrap();
        b.step([0.3, 0.0]).unwrap();
        let base = [info(&a, "base_torque"), info(&a, "base_steering")];
        assert_eq!(a.row_action(0), [(base[0] + 0.5 * 0.3).clamp(-1.0, 1.0), base[1].clamp(-1.0, 1.0)]);
    }
    assert_eq!(a.state().sim, b.state().sim, "the steering entry changes nothing, bit for bit");
}

#[test]
fn rate_mode_bounds_the_command_rate() {
    let mut cfg = Config::default();
    cfg.action.mode = ActionMode::Rate;
    cfg.action.torque_rate = 2.0;
    cfg.action.steering_rate = 0.5;
    let dt = cfg.timing.control_dt();
    let mut task = Task::new(&cfg, 0).unwrap();
    let mut prev = [0.0, 0.0];
    for k in 0..50 {
        let a = if k < 30 { [1.0, -1.0] } else { [-3.0, 0.0] };
        task.step(a).unwrap();
        let now = task.row_action(0);
        assert!((now[0] - prev[0]).abs() <= 2.0 * dt + 1e-12 && (now[1] - prev[1]).abs() <= 0.5 * dt + 1e-12, "step {k}");
        prev = now;
    }
    // 30 steps at full rate from 0, then 20 back at the (clipped) full rate.
    assert!((prev[0] - (30.0 - 20.0) * 2.0 * dt).abs() < 1e-12, "{prev:?}");
    assert!((prev[1] + 30.0 * 0.5 * dt).abs() < 1e-12);
    // The default mode is the clipped action, unchanged.
    let mut plain = Task::new(&Config::default(), 0).unwrap();
    plain.step([0.3, 7.0]).unwrap();
    assert_eq!(plain.row_action(0), [0.3, 1.0]);
}

#[test]
fn observed_actuators_report_the_lag_and_the_dead_time() {
    let mut cfg = Config::default();
    cfg.actuators.torque_lag = 0.3;
    cfg.actuators.dead_time = 0.05;
    cfg.actuators.observed = true;
    let mut task = Task::new(&cfg, 0).unwrap();
    assert_eq!(observe(&task).len(), OBS_MAX + 4);
    assert_eq!(&observe(&task)[OBS_MAX..], &[0.0; 4]);
    for _ in 0..3 {
        task.step([0.5, 0.0]).unwrap();
    }
    let obs = observe(&task);
    // 30 ms into a 50 ms dead time: nothing has reached the lag yet; the line holds 30 ms of
    // 0.5 among 50 ms.
    assert_eq!(obs[OBS_MAX], 0.0);
    assert!((obs[OBS_MAX + 2] - 0.5 * 30.0 / 50.0).abs() < 1e-6, "{obs:?}");
    for _ in 0..100 {
        task.step([0.5, 0.0]).unwrap();
    }
    let obs = observe(&task);
    let torque = info(&task, "torque") / cfg.vehicle.torque_max;
    assert!((obs[OBS_MAX] as f64 - torque).abs() < 1e-6 && torque > 0.4 && torque < 0.5, "{obs:?}");
    assert_eq!(obs[OBS_MAX + 2], 0.5);
    // Without a dead time the pending entries are the command held.
    let mut cfg = Config::default();
    cfg.actuators.observed = true;
    let mut task = Task::new(&cfg, 0).unwrap();
    task.step([0.25, -0.5]).unwrap();
    assert_eq!(&observe(&task)[OBS_MAX..], &[0.25, -0.5, 0.25, -0.5]);
    assert_eq!(INFO_LEN, INFO_FIELDS.len());
}

#[test]
fn observed_observers_give_the_lateral_signals_filtered() {
    // The two entries are the dyr and psi_r observers' own estimates, scaled like the readings'
    // entries; with a noisy camera and stereo heading they move far less from step to step than
    // the readings do. The flag changes the observation only: the drive is the same, bit for bit.
    let mut plain = Config { scenario: ScenarioName::LaneChange, ..Default::default() };
    (plain.sensors.camera.noise_std, plain.sensors.stereo.noise_std) = (0.05, 0.005);
    let mut cfg = plain.clone();
    cfg.observer.observed = true;
    assert_eq!(cfg.layout().features()[OBS_MAX..].iter().map(|f| f.name).collect::<Vec<_>>(), ["lateral_offset_est", "relative_heading_est"]);
    let (mut task, mut without) = (Task::new(&cfg, 4).unwrap(), Task::new(&plain, 4).unwrap());
    let pilot = Pilot::new(Autopilot::Smc, &cfg.controller, cfg.spacing, cfg.controller_vehicle(), cfg.timing.control_dt());
    let mut state = pilot.initial_state();
    let (mut moved_raw, mut moved_est, mut prev) = (0.0, 0.0, None);
    for k in 0..2000 {
        let (cmd, next) = pilot.step(state, &task.input());
        state = next;
        let a = command_to_action(cmd, &cfg.vehicle);
        assert_eq!(task.step(a).unwrap(), without.step(a).unwrap(), "step {k}");
        let obs = observe(&task);
        assert_eq!(obs.len(), OBS_MAX + 2);
        assert_eq!(&obs[..OBS_MAX], &observe(&without)[..], "step {k}: the mode's entries are unchanged");
        let o = &task.state().sim.followers[0].observers;
        assert_eq!(&obs[OBS_MAX..], &[(o.dyr.y_hat / 3.5) as f32, (o.psi_r.y_hat / 0.2) as f32], "step {k}");
        if let Some((raw, est)) = prev.filter(|_| k > 300) {
            moved_raw += (obs[2] - raw as f32).abs() as f64;
            moved_est += (obs[OBS_MAX] - est as f32).abs() as f64;
        }
        prev = Some((obs[2] as f64, obs[OBS_MAX] as f64));
    }
    assert_eq!(task.state().sim, without.state().sim);
    assert!(moved_est < 0.3 * moved_raw, "the estimate moves {moved_est}, the reading {moved_raw}");
}

#[test]
fn bad_action_sections_name_the_field_and_range() {
    let e = Config::from_json(r#"{"residual": {"base": "smc", "scale": 0}}"#).unwrap_err().to_string();
    assert_eq!(e, "residual.scale = 0 is out of range; allowed: (0, 2]");
    let e = Config::from_json(r#"{"residual": {"base": "lqr"}}"#).unwrap_err().to_string();
    assert!(e.contains("residual.base") && e.contains("smc") && e.contains("idm"), "{e}");
    let e = Config::from_json(r#"{"action": {"mode": "rate", "torque_rate": -1}}"#).unwrap_err().to_string();
    assert_eq!(e, "action.torque_rate = -1 is out of range; allowed: (0, 1000]");
    let e = Config::from_json(r#"{"action": {"mode": "jerk"}}"#).unwrap_err().to_string();
    assert!(e.contains("action.mode") && e.contains("rate"), "{e}");
    let e = Config::from_json(r#"{"residual": {"base": "pd"}, "platoon": {"followers": 3, "agent_index": 0}}"#).unwrap_err().to_string();
    assert!(e.contains("residual.base") && e.contains("no agent"), "{e}");
    let e = Config::from_json(r#"{"observer": {"observed": 1}}"#).unwrap_err().to_string();
    assert!(e.contains("observer.observed") && e.contains("true or false"), "{e}");
    let cfg = Config::from_json(r#"{"residual": {"base": "idm"}}"#).unwrap();
    assert_eq!(cfg.residual.unwrap().scale, 0.5);
}

#[test]
fn residual_state_survives_snapshots() {
    let cfg = Config { scenario: ScenarioName::Random, residual: Some(ResidualParams { base: ResidualBase::Smc, scale: 0.3, steering_scale: None }), ..Default::default() };
    let mut a = Task::new(&cfg, 11).unwrap();
    for _ in 0..200 {
        a.step([0.1, 0.05]).unwrap();
    }
    let snap = a.state();
    let mut b = Task::new(&cfg, 99).unwrap();
    b.set_state(snap).unwrap();
    for _ in 0..200 {
        assert_eq!(a.step([-0.1, 0.0]).unwrap(), b.step([-0.1, 0.0]).unwrap());
    }
    assert_eq!(a.state(), b.state());
    // A residual's state does not restore into an env without one.
    let mut plain = Task::new(&Config { scenario: ScenarioName::Random, ..Default::default() }, 0).unwrap();
    assert!(plain.set_state(a.state()).is_err());
}

#[test]
fn the_safety_filter_in_the_step_is_the_filter_applied_by_hand() {
    // Full drive behind the in-step filter drives exactly as full drive filtered by hand on the
    // same sensors: the car gets the filtered command, the agent observes it as its last action,
    // and info reports what the filter did; it never lowers the steering.
    use carfollow_core::control::safety::{SafetyFilter, SafetyParams};
    use carfollow_core::task::action::action_to_command;
    let plain = Config { scenario: ScenarioName::StopAndGo, ..Default::default() };
    let params = SafetyParams { lag: 0.1, ..Default::default() };
    let safe = Config { safety: Some(params), ..plain.clone() };
    let filter = SafetyFilter::new(params, &plain.controller_vehicle()).unwrap();
    let (mut by_hand, mut inside) = (Task::new(&plain, 3).unwrap(), Task::new(&safe, 3).unwrap());
    let full = [1.0, 0.0];
    let mut acted = 0;
    for k in 0..8000 {
        let f = filter.filter(&by_hand.input().meas, None, action_to_command(full, &plain.vehicle));
        let a = if f.active { command_to_action(f.command, &plain.vehicle) } else { full };
        let o1 = by_hand.step(a).unwrap();
        let o2 = inside.step(full).unwrap();
        assert_eq!(o1, o2, "step {k}");
        assert_eq!(by_hand.state().sim, inside.state().sim, "step {k}");
        assert_eq!(observe(&by_hand), observe(&inside), "step {k}");
        assert_eq!(a[1], full[1]);
        assert_eq!(info(&inside, "filter_active"), f64::from(u8::from(f.active)), "step {k}");
        assert_eq!(info(&inside, "filter_correction"), a[0] - full[0], "step {k}");
        assert_eq!(info(&by_hand, "filter_active") + info(&by_hand, "filter_correction"), 0.0);
        acted += usize::from(f.active);
        if o1.terminated || o1.truncated {
            // Straight ahead it may leave the road where the leader turns; it never reaches it.
            assert_ne!(o1.reason, Some(TerminationReason::Collision), "step {k}");
            break;
        }
    }
    assert!(acted > 1000, "{acted}");
}

#[test]
fn the_safety_filter_needs_an_agent_and_valid_parameters() {
    use carfollow_core::control::safety::SafetyParams;
    let mut cfg = Config { safety: Some(SafetyParams { gamma: 0.0, ..Default::default() }), ..Default::default() };
    let e = Task::new(&cfg, 0).unwrap_err().to_string();
    assert!(e.contains("safety.gamma = 0"), "{e}");
    cfg.safety = Some(SafetyParams::default());
    cfg.platoon.followers = 3;
    cfg.platoon.agent_index = Some(0);
    let e = Task::new(&cfg, 0).unwrap_err().to_string();
    assert!(e.contains("platoon.agent_index") && e.contains("safety filter"), "{e}");
}

#[test]
fn the_lane_barrier_keeps_a_car_steering_hard_left_on_the_road() {
    // Full drive with the steering held at full left, behind both barriers: without the lane
    // barrier it leaves the road within seconds; with it, it keeps its margin to the left edge
    // (to a tenth of it) on held-out random episodes and the lane change, and never collides.
    use carfollow_core::control::safety::{LaneBarrier, SafetyParams};
    let hard_left = [1.0, 1.0];
    let run = |cfg: &Config, seed: u64| {
        let mut task = Task::new(cfg, seed).unwrap();
        let (mut worst, mut acted) = (f64::INFINITY, 0);
        loop {
            let o = task.step(hard_left).unwrap();
            // Measured on the exact position (the lane camera's, without noise).
            let mut truth = [carfollow_core::sim::Truth::default()];
            task.sim().truths(&mut truth);
            worst = worst.min(task.sim().scenario().edges.1 - task.sim().env().road_position(&truth, 0).lateral);
            acted += usize::from(info(&task, "filter_active") == 1.0);
            if o.terminated || o.truncated {
                return (o.reason, worst, acted);
            }
        }
    };
    for (scenario, seed) in [(ScenarioName::Random, 10_000), (ScenarioName::Random, 10_001), (ScenarioName::Random, 10_002), (ScenarioName::LaneChange, 0)] {
        let plain = Config { scenario, safety: Some(SafetyParams::default()), ..Default::default() };
        assert_eq!(run(&plain, seed).0, Some(TerminationReason::OffRoad), "{scenario:?}");
        let lane = Some(LaneBarrier::default());
        let mut safe = Config { safety: Some(SafetyParams { lane, ..Default::default() }), ..plain };
        // Refereed on the exact position: the default's first-order one can end it off_road
        // where the leader changes lanes at a long gap, the car still on the road.
        safe.termination.exact_road = true;
        let (reason, worst, acted) = run(&safe, seed);
        assert!(reason.is_none(), "{scenario:?} {seed}: {reason:?}");
        assert!(worst > 0.9, "{scenario:?} {seed}: {worst} m from the left edge");
        assert!(acted > 100, "{acted}");
    }
}

#[test]
fn the_exact_road_position_is_the_front_axle_on_the_straight_lane_change() {
    // The paper's lane change is on a straight road along X, the right lane's centre at Y = 0:
    // with `termination.exact_road` the pair's position across the road is its front axle's Y
    // while the leader changes lanes too; the default's first-order one is metres off then.
    let mut cfg = Config { scenario: ScenarioName::LaneChange, ..Default::default() };
    cfg.termination.exact_road = true;
    let (mut exact, mut first_order) = (Task::new(&cfg, 0).unwrap(), Task::new(&Config { scenario: ScenarioName::LaneChange, ..Default::default() }, 0).unwrap());
    let (lf, mut worst, mut off) = (cfg.vehicle.lf, 0.0f64, 0.0f64);
    for _ in 0..2000 {
        let (a, b) = (exact.step([0.3, 0.0]).unwrap(), first_order.step([0.3, 0.0]).unwrap());
        assert_eq!(a.reward, b.reward, "only the road's geometry differs");
        let front = info(&exact, "y_follower") + lf * info(&exact, "heading_follower").sin();
        worst = worst.max((info(&exact, "road_lateral") - front).abs());
        off = off.max((info(&first_order, "road_lateral") - front).abs());
        assert_eq!(info(&exact, "road_heading"), 0.0);
        if a.terminated || a.truncated {
            break;
        }
    }
    assert!(worst < 1e-9 && off > 0.5, "exact {worst}, first order {off}");
}
