//! Platoons: the pair is a platoon of one, bit for bit the numbers of the pair before platoons
//! existed; a string of followers keeps the core's promises (relative kinematics of dynamic
//! predecessors against geometry, batch parity, snapshots, no allocation per step) and ends
//! for everyone when any car fails.

use carfollow_core::batch::{Batch, BatchBuffers};
use carfollow_core::paper::run_reference;
use carfollow_core::control::autopilot::{Autopilot, AutopilotSteering};
use carfollow_core::leader::ScenarioName;
use carfollow_core::leader::excitation::ExcitationKind;
use carfollow_core::task::info::INFO_LEN;
use carfollow_core::task::{INFO_FIELDS, Task};
use carfollow_core::task::termination::TerminationReason;
use carfollow_core::Config;

/// FNV-1a over the bits of every diagnostic of every row, the diagnostics there were when the
/// digests below were computed (the leader's acceleration and the residual base's action came
/// later, as did the target switch and the safety filter).
fn digest(rows: &[[f64; INFO_LEN]]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let added: Vec<usize> = ["accel_leader", "base_torque", "base_steering", "target", "target_switched", "filter_active", "filter_correction"].iter().map(|a| INFO_FIELDS.iter().position(|f| f == a).unwrap()).collect();
    for row in rows {
        for v in row.iter().enumerate().filter(|(j, _)| !added.contains(j)).map(|(_, v)| v) {
            for b in v.to_bits().to_le_bytes() {
                h ^= b as u64;
                h = h.wrapping_mul(0x0000_0100_0000_01b3);
            }
        }
    }
    h
}

#[test]
fn a_platoon_of_one_is_the_pair_bit_for_bit() {
    // The digests of both maneuvers' diagnostics as the pair computed them before platoons (and
    // every robustness option) were added: the paper's configuration stays the default.
    for (name, want) in [(ScenarioName::LaneChange, 0xd6d2_47ad_3341_99fa_u64), (ScenarioName::StopAndGo, 0x6fe1_5578_b850_3ed3)] {
        let trace = run_reference(&Config { scenario: name, ..Default::default() }, 0).unwrap();
        assert_eq!(digest(&trace.rows), want, "{name:?}");
    }
}

/// `n` followers behind the paper's stop-and-go leader on a straight road, in its lane.
fn platoon(n: u32, controller: Autopilot) -> Config {
    let mut c = Config { scenario: ScenarioName::Excitation, ..Default::default() };
    c.excitation.kind = ExcitationKind::StopAndGo;
    c.platoon.followers = n;
    c.platoon.agent_index = Some(0); // every follower by the controller
    c.platoon.controller = controller;
    c
}

fn col(name: &str) -> usize {
    INFO_FIELDS.iter().position(|&f| f == name).unwrap()
}

#[test]
fn followers_start_at_their_desired_gaps_and_follow_their_predecessors() {
    for controller in [Autopilot::Smc, Autopilot::Cacc, Autopilot::Idm, Autopilot::Pd] {
        let mut task = Task::new(&platoon(5, controller), 0).unwrap();
        for i in 1..5 {
            let row = task.info_row(i);
            assert!((row[col("spacing_error")]).abs() < 1e-9, "{controller:?}: follower {i} starts at its desired gap");
            assert!((row[col("vx_follower")] - 10.0).abs() < 1e-12 && row[col("dyr")].abs() < 1e-9);
        }
        loop {
            let out = task.step_rows(&[[0.0; 2]; 5]).unwrap();
            if out.terminated || out.truncated {
                assert!(out.truncated, "{controller:?}: {:?} at {} s", task.reason(), task.sim().time());
                break;
            }
        }
        // The last car stopped behind the one in front and pulled away: it ends near its gap.
        let last = task.info_row(4);
        assert!(last[col("gap")] > 1.0, "{controller:?}");
    }
}

#[test]
fn a_collision_anywhere_ends_the_episode_for_everyone() {
    let mut c = platoon(4, Autopilot::Smc);
    c.excitation.kind = ExcitationKind::Sine;
    c.platoon.agent_index = Some(3); // follower 3 is an agent that floors it into follower 2
    let mut task = Task::new(&c, 0).unwrap();
    let out = loop {
        let out = task.step([1.0, 0.0]).unwrap();
        if out.terminated || out.truncated {
            break out;
        }
    };
    assert!(out.terminated && out.reason == Some(TerminationReason::Collision));
    assert_eq!((0..4).map(|i| task.row_reason(i)).collect::<Vec<_>>(), [None, None, Some(TerminationReason::Collision), None]);
    assert!(task.row_terms(2).penalty < 0.0 && task.row_terms(0).penalty == 0.0);
    assert!(task.step([0.0, 0.0]).is_err(), "everyone's episode ended");
}

#[test]
fn a_dynamic_predecessors_rates_match_the_geometry() {
    // Follower 3 behind follower 2, both weaving (the agent steers): eq. (5) with the
    // predecessor's lateral slip against central differences of the relative state.
    let mut c = platoon(3, Autopilot::Smc);
    c.scenario = ScenarioName::LaneChange;
    c.timing.control_hz = 1000.0;
    c.platoon.agent_index = Some(2);
    let mut task = Task::new(&c, 0).unwrap();
    let dt = 1e-3;
    let steer = |k: usize| 0.03 * (k as f64 * dt * 1.3).sin();
    let mut worst: f64 = 0.0;
    for k in 0..6000 {
        task.step([0.1, steer(k)]).unwrap();
        let r3 = task.info_row(2);
        if k > 2000 && k % 7 == 0 {
            // One step ahead on a copy: the change of the relative state over it against the
            // mean of eq. (5) at both ends.
            let mut ahead = task.clone();
            ahead.step([0.1, steer(k + 1)]).unwrap();
            let next = ahead.info_row(2);
            let (dxr_fd, dyr_fd) = ((next[col("dxr")] - r3[col("dxr")]) / dt, (next[col("dyr")] - r3[col("dyr")]) / dt);
            let (dxr_eq, dyr_eq) = (0.5 * (r3[col("dxr_dot_true")] + next[col("dxr_dot_true")]), 0.5 * (r3[col("dyr_dot_true")] + next[col("dyr_dot_true")]));
            worst = worst.max((dxr_fd - dxr_eq).abs()).max((dyr_fd - dyr_eq).abs());
        }
    }
    assert!(worst < 2e-4, "eq. (5) off the geometry by {worst} m/s");
}

#[test]
fn platoon_batches_match_single_platoons_for_any_thread_count() {
    let mut c = platoon(6, Autopilot::Cacc);
    c.scenario = ScenarioName::Random;
    c.platoon.agent_index = Some(3);
    c.sensors.lidar.noise_std = 0.05;
    c.randomize.mass = Some((1300.0, 2000.0));
    c.v2v.loss = 0.2;
    let seeds = [3, 4, 5];
    let actions: Vec<f64> = (0..3 * 6).flat_map(|k| [0.05 * (k % 4) as f64, 0.0]).collect();
    for threads in [1, 2] {
        let mut batch = Batch::uniform(&c, &seeds, threads).unwrap();
        assert_eq!(batch.rows(), 6);
        let mut buf = BatchBuffers::for_batch(&batch);
        let mut singles: Vec<Task> = seeds.iter().map(|&s| Task::new(&c, s).unwrap()).collect();
        for _ in 0..300 {
            batch.step_or_reset(&actions, &[false; 3], &[0; 3], buf.out()).unwrap();
            for (e, task) in singles.iter_mut().enumerate() {
                let rows: Vec<[f64; 2]> = actions[12 * e..12 * (e + 1)].chunks(2).map(|a| [a[0], a[1]]).collect();
                let out = task.step_rows(&rows).unwrap();
                for k in 0..6 {
                    let r = 6 * e + k;
                    assert_eq!(buf.info[r * INFO_LEN..(r + 1) * INFO_LEN].iter().map(|v| v.to_bits()).collect::<Vec<_>>(), task.info_row(k).map(f64::to_bits).to_vec());
                    assert_eq!(buf.rewards[r].to_bits(), task.row_terms(k).total().to_bits());
                    assert_eq!(buf.terminated[r], out.terminated);
                }
            }
        }
    }
    // A snapshot restores a platoon, controllers and V2V links included.
    let mut task = Task::new(&c, 9).unwrap();
    for _ in 0..150 {
        task.step([0.1, 0.0]).unwrap();
    }
    let snap = task.state();
    let a: Vec<_> = (0..100).map(|_| (task.step([0.2, 0.0]).unwrap(), task.info_row(5))).collect();
    task.set_state(serde_json::from_str(&serde_json::to_string(&snap).unwrap()).unwrap()).unwrap();
    let b: Vec<_> = (0..100).map(|_| (task.step([0.2, 0.0]).unwrap(), task.info_row(5))).collect();
    assert!(a.iter().zip(&b).all(|(x, y)| x.0 == y.0 && x.1.map(f64::to_bits) == y.1.map(f64::to_bits)));
}

#[test]
fn bad_platoons_are_refused_naming_the_field() {
    let check = |edit: &dyn Fn(&mut Config), want: &str| {
        let mut c = Config::default();
        edit(&mut c);
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains(want), "{e}");
    };
    check(&|c| c.platoon.followers = 0, "platoon.followers = 0 is out of range; allowed: [1, 64]");
    check(&|c| c.platoon.followers = 65, "platoon.followers = 65");
    check(&|c| { c.platoon.followers = 3; c.platoon.gap = Some(1.0) }, "platoon.gap = 1 is out of range; allowed: [2, 500]");
    check(&|c| { c.platoon.followers = 3; c.spacing.standstill_gap = 0.5 }, "spacing.standstill_gap: 0.5 m puts followers on top of each other");
    check(&|c| c.platoon.agent_index = Some(4), "platoon.agent_index = 4");
    check(&|c| c.v2v.delay = 1.2, "v2v.delay = 1.2 is out of range; allowed: [0, 1]");
    check(&|c| c.v2v.loss = 1.0, "v2v.loss = 1 is out of range; allowed: [0, 1)");
    check(&|c| c.excitation.frequency = 0.0, "excitation.frequency = 0");
    let mut c = Config::default();
    c.platoon.followers = 2;
    c.platoon.vehicles = vec![Default::default(), Default::default(), Default::default()];
    assert!(c.validate().unwrap_err().to_string().contains("platoon.vehicles: 3 overrides for 2 followers"));
}

#[test]
fn a_string_lines_up_along_the_road_and_reads_its_place_across_it() {
    // Random scenarios draw the first follower's heading off the road's: the others still start
    // in its place across the road, on the road's heading.
    let mut c = Config { scenario: ScenarioName::Random, ..Default::default() };
    c.platoon.followers = 6;
    c.platoon.agent_index = Some(0);
    for seed in 0..20 {
        let mut task = Task::new(&c, seed).unwrap();
        let first = task.info_row(0);
        for i in 1..6 {
            let row = task.info_row(i);
            assert!((row[col("road_lateral")] - first[col("road_lateral")]).abs() < 1e-9, "seed {seed}: follower {i}: {} vs {}", row[col("road_lateral")], first[col("road_lateral")]);
            assert!(row[col("road_heading")].abs() < 1e-12 && row[col("heading_follower")].abs() < 1e-12);
        }
        // The whole string on the road's curves and through the leader's lane changes, by the
        // reference controller: nobody leaves the road, and the spread across the road between
        // neighbours stays what the pair shows between leader and first follower (the car in
        // front may be mid lane change), give or take a third of a lane: no amplification.
        let mut worst: f64 = 0.0;
        let mut pair: f64 = 0.0;
        loop {
            let out = task.step_rows(&[[0.0; 2]; 6]).unwrap();
            let first = task.info_row(0);
            pair = pair.max((first[col("road_lateral_leader")] - first[col("road_lateral")]).abs());
            for i in 1..6 {
                let (a, b) = (task.info_row(i - 1), task.info_row(i));
                worst = worst.max((a[col("road_lateral")] - b[col("road_lateral")]).abs());
            }
            if out.terminated || out.truncated {
                assert!(out.truncated, "seed {seed}: {:?} at {} s", task.reason(), task.sim().time());
                break;
            }
        }
        assert!(worst < pair + 1.2, "seed {seed}: neighbours {worst} m apart across the road, the pair {pair} m");
    }
}

#[test]
fn steering_at_the_car_in_front_is_laterally_string_unstable() {
    // The paper's lateral law (and pure pursuit) aim at the car in front: down a string of six,
    // each car cuts the corners and overshoots the lane changes of the one before, and the
    // string leaves the road where the pair (and the trail-steered string above) does not.
    for controller in [Autopilot::Smc, Autopilot::Idm] {
        let mut c = Config { scenario: ScenarioName::Random, ..Default::default() };
        c.platoon.followers = 6;
        c.platoon.agent_index = Some(0);
        c.platoon.controller = controller;
        c.platoon.steering = AutopilotSteering::Predecessor;
        let mut off_road = 0;
        for seed in 0..12 {
            let mut task = Task::new(&c, seed).unwrap();
            let out = loop {
                let out = task.step_rows(&[[0.0; 2]; 6]).unwrap();
                if out.terminated || out.truncated {
                    break out;
                }
            };
            // Never the first follower: the pair's law is fine for the pair.
            off_road += (out.terminated && task.reason() == Some(TerminationReason::OffRoad) && task.row_reason(0).is_none()) as u32;
        }
        assert!(off_road >= 4, "{controller:?}: {off_road} of 12");
    }
}
