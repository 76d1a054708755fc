//! The test protocols with other cars ahead: the target switches when a car cuts in or the car
//! in front cuts out, the sensors and observers restart on the new car, the reference
//! controller does not overreact to the jump, restored states continue bit for bit, and bad
//! protocol parameters are refused naming the field.

use carfollow_core::Config;
use carfollow_core::leader::ScenarioName;
use carfollow_core::leader::protocol::ProtocolParams;
use carfollow_core::paper::run_reference;
use carfollow_core::task::Task;
use carfollow_core::task::record::Record;

fn cfg(name: ScenarioName, protocol: ProtocolParams) -> Config {
    Config { scenario: name, protocol, ..Default::default() }
}

fn col(rec: &Record, name: &str) -> Vec<f64> {
    rec.column(name, 0).unwrap()
}

#[test]
fn a_cut_in_switches_the_target_once_and_the_reference_brakes_without_overreacting() {
    // 100 km/h, a car at 80 km/h crossing the lane line 20 m ahead (TTC 3.6 s).
    let p = ProtocolParams { target_speed: Some(80.0), gap: Some(20.0), duration: 40.0, ..Default::default() };
    let rec = run_reference(&cfg(ScenarioName::CutIn, p), 0).unwrap();
    let (t, target, switched, gap) = (col(&rec, "t"), col(&rec, "target"), col(&rec, "target_switched"), col(&rec, "gap"));
    let k = target.iter().position(|&c| c == 1.0).expect("the cut-in car becomes the target");
    assert!(target[..k].iter().all(|&c| c == 0.0) && target[k..].iter().all(|&c| c == 1.0), "one switch");
    assert_eq!(switched.iter().filter(|&&s| s == 1.0).count(), 1);
    assert_eq!(switched[k], 1.0);
    // It switches about when the car crosses the lane line (3.5 s): once its centre is within a
    // car's width of the lane's.
    assert!(t[k] > 3.0 && t[k] < 4.0, "switch at {} s", t[k]);
    // The measured gap jumps from the car in front's to the cut-in car's; the observers restart.
    assert!(gap[k - 1] > 50.0 && gap[k] < 25.0, "{} -> {}", gap[k - 1], gap[k]);
    assert!(col(&rec, "observers_converged")[k] < 3.0, "observers restart on the new car");
    // No collision, and no emergency braking on the jump: the deceleration stays within comfort.
    assert!(gap.iter().all(|&g| g > 1.9), "bodies never touch");
    let accel = col(&rec, "accel");
    assert!(accel.iter().all(|&a| a > -3.0), "min accel {}", accel.iter().copied().fold(0.0, f64::min));
    // It settles behind the cut-in car at its speed.
    let (vf, vl) = (col(&rec, "vx_follower"), col(&rec, "vx_leader"));
    assert!((vf.last().unwrap() - vl.last().unwrap()).abs() < 0.5);
    assert!((vl.last().unwrap() - 80.0 / 3.6).abs() < 1e-9, "the leader's fields are the target's");
}

#[test]
fn a_cut_out_reveals_the_stopped_car() {
    let rec = run_reference(&cfg(ScenarioName::CutOut, ProtocolParams { speed: Some(50.0), ..Default::default() }), 0).unwrap();
    let (target, vl, vf) = (col(&rec, "target"), col(&rec, "vx_leader"), col(&rec, "vx_follower"));
    let k = target.iter().position(|&c| c == 1.0).expect("the revealed car becomes the target");
    assert!(vl[k - 1] > 13.0 && vl[k] == 0.0);
    // It stops behind it, at half its standstill gap between the axles (the emergency stop's
    // room, [`carfollow_core::control::smc`]), where the bodies' overhangs touch.
    let gap = col(&rec, "gap");
    assert!(gap.iter().all(|&g| g > 0.9), "min gap {}", gap.iter().copied().fold(f64::INFINITY, f64::min));
    assert!(*vf.last().unwrap() < 0.05);
}

#[test]
fn scenarios_without_other_cars_never_switch() {
    for name in [ScenarioName::LaneChange, ScenarioName::StopAndGo, ScenarioName::Ccrs, ScenarioName::Ccrb] {
        let rec = run_reference(&Config { scenario: name, ..Default::default() }, 0).unwrap();
        assert!(col(&rec, "target").iter().chain(&col(&rec, "target_switched")).all(|&v| v == 0.0), "{name:?}");
    }
}

#[test]
fn a_state_taken_before_a_switch_continues_bit_for_bit() {
    let mut c = cfg(ScenarioName::CutIn, ProtocolParams { gap: Some(10.0), ..Default::default() });
    c.sensors.lidar.noise_std = 0.05;
    c.sensors.lidar.delay = 0.05;
    let mut a = Task::new(&c, 3).unwrap();
    for _ in 0..300 {
        a.step([0.0, 0.0]).unwrap();
    }
    let snap = a.state();
    let mut b = Task::new(&c, 99).unwrap();
    b.set_state(snap).unwrap();
    let (mut switched, mut k) = (false, 0);
    while k < 600 {
        let (oa, ob) = (a.step([0.02, 0.0]).unwrap(), b.step([0.02, 0.0]).unwrap());
        assert_eq!(a.info_values().map(f64::to_bits), b.info_values().map(f64::to_bits), "step {k}");
        assert_eq!(oa.reward.to_bits(), ob.reward.to_bits());
        switched |= a.info_values()[carfollow_core::task::info::INFO_FIELDS.iter().position(|&f| f == "target_switched").unwrap()] == 1.0;
        if oa.terminated || oa.truncated {
            break;
        }
        k += 1;
    }
    assert!(switched, "the run crosses the switch");
}

#[test]
fn protocol_parameters_out_of_range_are_config_errors() {
    let e = |json: &str| Config::from_json(json).unwrap_err().to_string();
    let m = e(r#"{"scenario": "ccrs", "protocol": {"speed": 85}}"#);
    assert!(m.contains("protocol.speed = 85") && m.contains("[10, 80]"), "{m}");
    let m = e(r#"{"scenario": "cut_in", "protocol": {"gap": 0}}"#);
    assert!(m.contains("protocol.gap = 0") && m.contains("overlap the follower"), "{m}");
    let m = e(r#"{"scenario": "cut_out", "protocol": {"gap": -20}}"#);
    assert!(m.contains("protocol.gap = -20") && m.contains("revealed car behind"), "{m}");
    let m = e(r#"{"scenario": "cut_in", "platoon": {"followers": 3}}"#);
    assert!(m.contains("platoon.followers") && m.contains("pair"), "{m}");
    let m = e(r#"{"scenario": "ccrs", "protocol": {"sped": 50}}"#);
    assert!(m.contains("unknown field `sped`"), "{m}");
    let m = e(r#"{"target": {"corridor": 0}}"#);
    assert!(m.contains("target.corridor = 0"), "{m}");
    // Other scenarios ignore the section; its fields are read by the protocols only.
    Config::from_json(r#"{"scenario": "random", "protocol": {"speed": 500}}"#).unwrap();
}

#[test]
fn the_jump_of_a_close_cut_in_is_not_taken_for_the_new_cars_braking() {
    // 8 m ahead and 20 km/h slower (TTC 1.4 s): the reference brakes at the emergency's rate for
    // the closing speed alone, not at its floor for the jump in the measured leader speed
    // (which, differentiated, reads as a leader braking at tens of g).
    let p = ProtocolParams { target_speed: Some(80.0), gap: Some(8.0), ..Default::default() };
    let rec = run_reference(&cfg(ScenarioName::CutIn, p), 0).unwrap();
    let accel = col(&rec, "accel");
    let peak = accel.iter().copied().fold(0.0, f64::min);
    assert!(peak > -4.0, "peak deceleration {peak}");
    // It cancels the closing speed within the room down to half its standstill gap between the
    // axles: the env's collision (an axle gap of 0) is avoided.
    assert!(col(&rec, "gap").iter().all(|&g| g > 0.9));
}
