//! Recorded leaders against geometry: an analytic path (a lane change and a curve, driven at a
//! varying speed) sampled at 10 Hz is followed within 2 cm and 2 cm/s at every physics step,
//! with the yaw rate within 0.005 rad/s; and recorded leaders keep the core's promises
//! (batch parity, snapshots, the road from the file's lanes or a corridor around the path).

use std::sync::Arc;

use carfollow_core::batch::{Batch, BatchBuffers};
use carfollow_core::leader::recorded::{self, FollowerData, LaneGeometry, TrackData, TrajectorySet};
use carfollow_core::leader::scripted::{HeadingProfile, HeadingStep, LeaderPath, SpeedProfile, StepKind};
use carfollow_core::leader::{LeaderState, ScenarioName};
use carfollow_core::task::record::{Replay, run_to_end};
use carfollow_core::{Command, Config, Task, VehicleParams};

/// The analytic leader: speed 14 + 4 sin(0.3 t) m/s, a lane change to the left over 100 m from
/// 40 m, then a 0.4 rad curve over 150 m from 220 m.
fn analytic() -> LeaderPath {
    let knots: Vec<(f64, f64)> = (0..=400).map(|k| 0.1 * k as f64).map(|t| (t, 14.0 + 4.0 * (0.3 * t).sin())).collect();
    let mut steps = HeadingProfile::lane_change(40.0, 100.0, 3.5).unwrap().to_vec();
    steps.push(HeadingStep { start: 220.0, length: 150.0, delta: 0.4, kind: StepKind::Curve });
    LeaderPath { speed: SpeedProfile::new(knots).unwrap(), heading: HeadingProfile::new(steps).unwrap() }
}

/// The analytic leader's states at 1 kHz for `seconds`.
fn drive(path: &LeaderPath, seconds: f64) -> Vec<LeaderState> {
    let dt = 1e-3;
    let (mut st, mut h) = (LeaderState::default(), path.heading.at(0.0));
    let mut out = vec![st];
    for k in 0..(seconds / dt).round() as usize {
        (st, h, _) = path.advance(k as f64 * dt, dt, &st, &h);
        out.push(st);
    }
    out
}

/// A car of length 5.2 m: its recorded centre is this project's CG, so that positions compare.
const LENGTH: f64 = 5.2;

fn sampled(states: &[LeaderState], every: usize) -> TrackData {
    let picks: Vec<(usize, &LeaderState)> = states.iter().enumerate().step_by(every).collect();
    TrackData {
        id: "analytic".into(),
        t: picks.iter().map(|(k, _)| *k as f64 * 1e-3).collect(),
        x: picks.iter().map(|(_, s)| s.x).collect(),
        y: picks.iter().map(|(_, s)| s.y).collect(),
        length: Some(LENGTH),
        ..Default::default()
    }
}

fn cfg(physics_hz: f64, control_hz: f64) -> Config {
    let mut c = Config { scenario: ScenarioName::Trajectory, ..Default::default() };
    c.timing.physics_hz = physics_hz;
    c.timing.control_hz = control_hz;
    c.termination.max_gap = 1e4;
    c
}

/// The trajectory scenario's episode 0 of `set` in `c`.
fn scenario(set: &TrajectorySet, c: &Config) -> carfollow_core::Scenario {
    scenario_of(set, 0, c)
}

/// The trajectory scenario's episode of `seed`.
fn scenario_of(set: &TrajectorySet, seed: u64, c: &Config) -> carfollow_core::Scenario {
    recorded::scenario(set, seed, &c.trajectory, &c.vehicle, &c.road, |v| c.spacing.desired_gap(v)).unwrap()
}

#[test]
fn an_analytic_path_sampled_at_10_hz_is_followed_within_2_cm() {
    let path = analytic();
    let truth = drive(&path, 38.0);
    let set = TrajectorySet::new(&[sampled(&truth, 100)], 0.0, &VehicleParams::default()).unwrap();
    let c = cfg(1000.0, 1000.0); // one physics step per control step: check every one
    let mut sim = c.pair(scenario(&set, &c), 0).unwrap();
    let (mut worst_pos, mut worst_speed, mut worst_yaw) = (0.0f64, 0.0f64, 0.0f64);
    for (k, want) in truth.iter().enumerate().take(truth.len() - 1).skip(1) {
        sim.step(Command::default()).unwrap();
        let t = sim.truth();
        let kin = path.kinematics(k as f64 * 1e-3, want);
        worst_pos = worst_pos.max((t.leader.x - want.x).hypot(t.leader.y - want.y));
        worst_speed = worst_speed.max((t.leader_kin.v - kin.v).abs());
        worst_yaw = worst_yaw.max((t.leader_kin.yaw_rate - kin.yaw_rate).abs());
        assert!((t.leader_kin.psi - kin.psi).abs() < 0.005, "heading at {} s", k as f64 * 1e-3);
    }
    assert!(worst_pos < 0.02, "position error {worst_pos} m");
    assert!(worst_speed < 0.02, "speed error {worst_speed} m/s");
    assert!(worst_yaw < 0.005, "yaw rate error {worst_yaw} rad/s");
}

fn straight_pair(id: &str, seconds: f64, with_follower: bool, lanes: bool) -> TrackData {
    let n = (seconds * 10.0) as usize + 1;
    let t: Vec<f64> = (0..n).map(|k| 0.1 * k as f64).collect();
    let x: Vec<f64> = t.iter().map(|&t| 40.0 + 20.0 * t + 3.0 * (0.2 * t).sin()).collect();
    let follower = with_follower.then(|| FollowerData {
        x: t.iter().map(|&t| 20.0 * t - 1.0 * (0.2 * t).sin()).collect(),
        y: vec![0.4; n],
        ..Default::default()
    });
    TrackData {
        id: id.into(),
        rows: (2..2 + n as u64).collect(),
        y: vec![0.0; n],
        x,
        t,
        lanes: lanes.then_some(LaneGeometry { count: 3, width: 3.5, right_edge: -1.75 }),
        follower,
        ..Default::default()
    }
}

#[test]
fn the_follower_starts_where_the_recorded_one_drove_or_behind_at_the_gap() {
    let v = VehicleParams::default();
    let set = TrajectorySet::new(&[straight_pair("p", 30.0, true, true)], 0.0, &v).unwrap();
    let c = cfg(1000.0, 100.0);
    let sc = scenario_of(&set, 3, &c);
    // The recorded follower's centre (0, 0.4) at t = 0, its model CG 0.3 m ahead.
    assert!((sc.follower_start.x - 0.3).abs() < 1e-6 && (sc.follower_start.y - 0.4).abs() < 1e-9, "{:?}", sc.follower_start);
    let mut at_gap = c.clone();
    at_gap.trajectory.gap = Some(25.0);
    let task = Task::with_trajectories(&at_gap, Some(Arc::new(set)), 3).unwrap();
    assert!((task.sim().truth().gap() - 25.0).abs() < 1e-9);
    assert!(task.sim().truth().rel.dyr.abs() < 1e-9);
    assert_eq!(sc.edges, (-3.25, 10.25), "three lanes of 3.5 m and the default 1.5 m shoulder");
}

#[test]
fn batch_and_snapshots_replay_recorded_leaders_bit_for_bit() {
    let v = VehicleParams::default();
    let data: Vec<TrackData> = (0..5).map(|i| straight_pair(&format!("t{i}"), 20.0 + 5.0 * i as f64, i % 2 == 0, i % 3 == 0)).collect();
    let set = Arc::new(TrajectorySet::new(&data, 0.0, &v).unwrap());
    let mut c = cfg(1000.0, 100.0);
    c.trajectory.window = Some(15.0);
    let seeds = [1, 2, 3, 4];
    let mut singles: Vec<Task> = seeds.iter().map(|&s| Task::with_trajectories(&c, Some(set.clone()), s).unwrap()).collect();
    let windows: Vec<_> = singles.iter().map(|t| set.draw(t.state().episode.seed, &c.trajectory)).collect();
    assert!(windows.iter().any(|w| w.0 != windows[0].0), "episodes draw different trajectories: {windows:?}");
    for threads in [1, 2] {
        let mut batch = Batch::with_trajectories(&vec![c.clone(); 4], &seeds, threads, Some(set.clone())).unwrap();
        let mut buf = BatchBuffers::for_batch(&batch);
        let mut fresh: Vec<Task> = seeds.iter().map(|&s| Task::with_trajectories(&c, Some(set.clone()), s).unwrap()).collect();
        for _ in 0..300 {
            batch.step_or_reset(&[0.1, 0.0, 0.2, 0.0, 0.0, 0.01, 0.15, 0.0], &[false; 4], &[0; 4], buf.out()).unwrap();
            for (i, task) in fresh.iter_mut().enumerate() {
                task.step([[0.1, 0.0], [0.2, 0.0], [0.0, 0.01], [0.15, 0.0]][i]).unwrap();
                assert_eq!(task.info_values().map(f64::to_bits), batch.task(i).unwrap().info_values().map(f64::to_bits));
            }
        }
    }
    // A snapshot taken mid-episode restores into another task, which re-attaches its trajectory.
    for _ in 0..200 {
        singles[1].step([0.1, 0.0]).unwrap();
    }
    let snap = singles[1].state();
    let json = serde_json::to_string(&snap).unwrap();
    let mut other = Task::with_trajectories(&c, Some(set.clone()), 99).unwrap();
    other.set_state(serde_json::from_str(&json).unwrap()).unwrap();
    for _ in 0..100 {
        singles[1].step([0.05, 0.0]).unwrap();
        other.step([0.05, 0.0]).unwrap();
        assert_eq!(singles[1].info_values().map(f64::to_bits), other.info_values().map(f64::to_bits));
    }
    // Without the trajectories, a recorded leader cannot be restored.
    let mut plain = Task::new(&Config::default(), 0).unwrap();
    let e = plain.set_state(serde_json::from_str(&json).unwrap()).unwrap_err().to_string();
    assert!(e.contains("no trajectories"), "{e}");
    let e = Task::new(&c, 0).unwrap_err().to_string();
    assert!(e.contains("needs a trajectory set"), "{e}");
}

#[test]
fn without_lanes_the_road_is_a_corridor_around_the_leaders_path() {
    let v = VehicleParams::default();
    let set = TrajectorySet::new(&[straight_pair("c", 30.0, false, false)], 0.0, &v).unwrap();
    let mut c = cfg(1000.0, 100.0);
    c.trajectory.gap = Some(20.0);
    let sc = scenario(&set, &c);
    assert_eq!(sc.edges, (-3.5, 3.5));
    let mut sim = c.pair(sc, 0).unwrap();
    // Steer left: the offset from the leader's path grows until the follower leaves the corridor.
    let mut last = sim.truth().road_lateral;
    assert!(last.abs() < 1e-6);
    for _ in 0..150 {
        sim.step(Command { torque: 500.0, steering: 0.02 }).unwrap();
        let t = sim.truth();
        assert!(t.road_lateral > last - 1e-9, "{} after {last}", t.road_lateral);
        last = t.road_lateral;
    }
    assert!(last > 0.5, "{last}");
}

/// Distance from `p` to the polyline `line` [m].
fn distance_to(line: &[[f64; 3]], p: (f64, f64)) -> f64 {
    line.windows(2)
        .map(|w| {
            let (a, b) = (w[0], w[1]);
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let u = (((p.0 - a[0]) * dx + (p.1 - a[1]) * dy) / (dx * dx + dy * dy).max(1e-12)).clamp(0.0, 1.0);
            (p.0 - a[0] - u * dx).hypot(p.1 - a[1] - u * dy)
        })
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn the_road_comes_from_the_scenarios_geometry_at_any_time() {
    // Lane change: after 15 s the leader drives in the left lane, 3.5 m from the right lane's
    // centre line, which runs straight along Y = 0 behind and ahead of it.
    for (scenario, seconds, lane) in [(ScenarioName::LaneChange, 15.0, 1.0), (ScenarioName::StopAndGo, 12.0, 0.0), (ScenarioName::StopAndGo, 70.0, 0.0)] {
        let c = Config { scenario, ..Default::default() };
        let mut task = Task::new(&c, 0).unwrap();
        for _ in 0..(seconds * 100.0) as usize {
            task.step([0.02, 0.0]).ok();
            if task.done() {
                break;
            }
        }
        let out = task.road_outline(80.0, 60.0);
        let l = task.sim().truth().leader;
        let d = distance_to(&out.centre, (l.x, l.y));
        assert!((d - 3.5 * lane).abs() < 0.05, "{scenario:?} at {seconds} s: leader {d} m from the right lane's centre");
        assert_eq!(out.lines.len(), 3, "two lanes: three lines");
        let first = out.centre[0];
        assert!((l.x - first[0]).hypot(l.y - first[1]) > 70.0, "the road reaches back behind the pair");
    }
}

#[test]
fn a_recorded_follower_is_replayed_and_scored() {
    let v = VehicleParams::default();
    let set = Arc::new(TrajectorySet::new(&[straight_pair("p", 30.0, true, true)], 0.0, &v).unwrap());
    let mut c = cfg(1000.0, 100.0);
    c.trajectory.window = Some(20.0);
    let task = Task::with_trajectories(&c, Some(set), 5).unwrap();
    let replay = run_to_end(&mut Replay::new(&task).unwrap()).unwrap();
    assert_eq!(replay.rows.len(), 2001);
    assert_eq!(replay.rewards.len(), 2000);
    assert_eq!(replay.reason, None);
    let f = carfollow_core::task::INFO_FIELDS;
    let col = |name: &str| f.iter().position(|&n| n == name).unwrap();
    // The centres are 40 + 4 sin(0.2 t) m apart; the gap runs from the follower's front axle
    // (1.4 m ahead of its centre) to the leader's rear axle (1.3 m behind its centre).
    let row = &replay.rows[1000];
    assert!((row[col("gap")] - 37.3).abs() < 4.0 + 0.1, "{}", row[col("gap")]);
    assert!((row[col("vx_follower")] - 20.0).abs() < 1.0);
    assert!(row[col("dxr_dot_est")].is_nan() && row[col("observers_converged")] == 0.0);
    assert!(replay.rewards.iter().all(|r| r.is_finite() && *r <= 0.01 + 1e-12));
    // The same episode through the env: the same trajectory and window.
    assert_eq!(task.info_values()[col("t")], replay.rows[0][col("t")]);
    assert!((task.info_values()[col("x_leader")] - replay.rows[0][col("x_leader")]).abs() < 1e-9);
    assert!(Replay::new(&Task::new(&Config::default(), 0).unwrap()).is_none());
}
