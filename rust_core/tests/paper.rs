//! The paper's two maneuvers in closed loop (plant -> sensors -> observers -> sliding-mode
//! controller -> plant) meet every bound the paper shows (sec. V, Fig. 3-5).

use carfollow_core::paper::{check, run_reference};
use carfollow_core::task::record::Record;
use carfollow_core::{Config, ScenarioName};

fn run(name: ScenarioName) -> Record {
    run_reference(&Config { scenario: name, ..Default::default() }, 0).unwrap()
}

fn assert_all_pass(name: ScenarioName, trace: &Record) {
    let checks = check(name, trace).unwrap();
    assert!(checks.len() >= 7);
    let failed: Vec<_> = checks.iter().filter(|c| !c.pass).collect();
    assert!(failed.is_empty(), "{name:?}: {failed:#?}");
}

/// rms of `est - truth` over t >= t0.
fn rms_after(trace: &Record, est: &str, truth: &str, t0: f64) -> f64 {
    let (t, e, x) = (trace.column("t", 0).unwrap(), trace.column(est, 0).unwrap(), trace.column(truth, 0).unwrap());
    let sq: Vec<f64> = (0..t.len()).filter(|&i| t[i] >= t0).map(|i| (e[i] - x[i]).powi(2)).collect();
    (sq.iter().sum::<f64>() / sq.len() as f64).sqrt()
}

fn assert_observers_track(trace: &Record) {
    // Finite-time convergence: every observer has converged within 3 s and the estimates
    // then track the true derivatives to the discrete chattering level (~U dt).
    let t = trace.column("t", 0).unwrap();
    let conv = trace.column("observers_converged", 0).unwrap();
    let t_all = t.iter().zip(&conv).find(|(_, c)| **c == 3.0).map(|(t, _)| *t).expect("all converge");
    assert!(t_all < 3.0, "observers converged at {t_all} s");
    assert!(conv.iter().skip_while(|c| **c < 3.0).all(|c| *c == 3.0), "the observers keep sliding: no dropout");
    for (est, truth, tol) in [
        ("dxr_dot_est", "dxr_dot_true", 0.03),
        ("dyr_dot_est", "dyr_dot_true", 0.01),
        ("psi_r_dot_est", "psi_r_dot_true", 0.005),
        ("yaw_rate_leader_est", "yaw_rate_leader_true", 0.005),
    ] {
        let rms = rms_after(trace, est, truth, 3.0);
        assert!(rms < tol, "{est}: rms error after 3 s = {rms}");
    }
    // Before convergence the dxr' estimate is far off: the paper's e(0) = 10 m.
    assert!(rms_after(trace, "dxr_dot_est", "dxr_dot_true", 0.0) > 10.0 * rms_after(trace, "dxr_dot_est", "dxr_dot_true", 3.0));
}

#[test]
fn lane_change_meets_the_papers_bounds() {
    let trace = run(ScenarioName::LaneChange);
    assert_eq!(trace.rows.len(), 2001, "20 s at 100 Hz plus the initial row");
    assert_all_pass(ScenarioName::LaneChange, &trace);
    assert_observers_track(&trace);
}

#[test]
fn stop_and_go_meets_the_papers_bounds() {
    let trace = run(ScenarioName::StopAndGo);
    assert_eq!(trace.rows.len(), 8001);
    assert_all_pass(ScenarioName::StopAndGo, &trace);
    assert_observers_track(&trace);
}

#[test]
fn the_checks_can_fail() {
    // A controller without its comfort limits brakes too hard at the start of stop and go.
    let mut cfg = Config { scenario: ScenarioName::StopAndGo, ..Default::default() };
    cfg.controller.accel_min = -6.0;
    let trace = run_reference(&cfg, 0).unwrap();
    let checks = check(ScenarioName::StopAndGo, &trace).unwrap();
    assert!(checks.iter().any(|c| c.name == "min acceleration" && !c.pass), "{checks:#?}");
}

#[test]
fn closed_loop_is_deterministic() {
    let a = run(ScenarioName::LaneChange);
    let b = run(ScenarioName::LaneChange);
    assert!(a.rows.iter().zip(&b.rows).all(|(x, y)| x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits())));
}
