//! MODEL.md "Low speed": the model stays finite and physical down to standstill.

use carfollow_core::leader::scripted::{HeadingProfile, LeaderPath, SpeedProfile};
use carfollow_core::leader::{LeaderModel, LeaderState, Scenario, ScenarioName};
use carfollow_core::road::RoadParams;
use carfollow_core::{Command, Config, Sim, VehicleState};

/// A leader parked 50 m ahead and a follower starting in `start`.
fn parked(start: VehicleState) -> Sim {
    let scenario = Scenario {
        name: ScenarioName::StopAndGo,
        leader: LeaderModel::Scripted(LeaderPath { speed: SpeedProfile::new(vec![(0.0, 0.0)]).unwrap(), heading: HeadingProfile::straight() }),
        leader_start: LeaderState { x: 50.0, ..Default::default() },
        leader_lateral: 0.0,
        follower_start: start,
        duration: 1e4,
        edges: RoadParams::default().edges(),
        traffic: Vec::new(),
    };
    Config::default().pair(scenario, 0).unwrap()
}

fn run(sim: &mut Sim, cmd: Command, seconds: f64, mut each: impl FnMut(&Sim)) {
    let steps = (seconds * sim.params().timing.control_hz).round() as usize;
    for _ in 0..steps {
        sim.step(cmd).unwrap();
        assert!(sim.is_finite(), "non-finite state at t = {}", sim.time());
        each(sim);
    }
}

#[test]
fn a_stopped_car_with_any_steering_stays_put_for_60_s() {
    for steering in [-0.35, -0.1, 0.0, 0.2, 0.35] {
        let mut sim = parked(VehicleState::default());
        run(&mut sim, Command { torque: 0.0, steering }, 60.0, |s| {
            let f = s.truth().follower;
            assert_eq!((f.x, f.y, f.psi, f.vx, f.vy, f.r), (0.0, 0.0, 0.0, 0.0, 0.0, 0.0), "drift at t = {}", s.time());
        });
    }
}

#[test]
fn braking_at_standstill_never_reverses() {
    for torque in [-4500.0, -1000.0, -30.0, 0.0, 59.0] {
        let mut sim = parked(VehicleState::default());
        run(&mut sim, Command { torque, steering: 0.1 }, 10.0, |s| {
            let f = s.truth().follower;
            assert!(f.vx == 0.0 && f.x == 0.0, "torque {torque}: moved to x = {} at vx = {}", f.x, f.vx);
        });
    }
}

#[test]
fn drive_torque_above_rolling_resistance_pulls_away() {
    let mut sim = parked(VehicleState::default());
    run(&mut sim, Command { torque: 500.0, steering: 0.0 }, 2.0, |_| {});
    let f = sim.truth().follower;
    // (500 - 60) / 500 = 0.88 m/s^2, less a little drag.
    assert!((f.vx - 1.76).abs() < 0.01 && f.x > 1.7, "{f:?}");
}

#[test]
fn braking_to_a_stop_while_turning_comes_to_rest() {
    // Full brake and full steer at 20 m/s: the car slows, stops, and then neither slides nor
    // yaws; vx never goes negative.
    let start = VehicleState { vx: 20.0, ..Default::default() };
    let mut sim = parked(start);
    let mut stopped_at = None;
    run(&mut sim, Command { torque: -4500.0, steering: 0.35 }, 30.0, |s| {
        let f = s.truth().follower;
        assert!(f.vx >= 0.0);
        if f.vx == 0.0 && stopped_at.is_none() {
            stopped_at = Some(s.time());
        }
    });
    let t = stopped_at.expect("stops");
    assert!(t < 4.0, "stopped at {t}");
    let f = sim.truth().follower;
    assert!(f.vy.abs() < 1e-9 && f.r.abs() < 1e-9, "residual motion {f:?}");
    let before = sim.truth().follower;
    run(&mut sim, Command { torque: -4500.0, steering: 0.35 }, 10.0, |_| {});
    let after = sim.truth().follower;
    assert!((after.x - before.x).abs() < 1e-9 && (after.y - before.y).abs() < 1e-9 && (after.psi - before.psi).abs() < 1e-9);
}

#[test]
fn creeping_through_the_low_speed_band_is_smooth() {
    // Pull away with full steering: the car turns kinematically (r ~ vx delta / L) rather than
    // spinning on the spot, and everything stays finite.
    let mut sim = parked(VehicleState::default());
    let mut max_r: f64 = 0.0;
    run(&mut sim, Command { torque: 200.0, steering: 0.35 }, 3.0, |s| {
        let f = s.truth().follower;
        max_r = max_r.max(f.r.abs());
        assert!(f.r.abs() <= 1.05 * f.vx * 0.35f64.tan() / 2.7 + 1e-9, "yaw rate {} at vx {}", f.r, f.vx);
    });
    assert!(max_r > 0.0);
}
