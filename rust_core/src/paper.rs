//! The paper's outcomes (sec. V, Fig. 3-5) as checkable bounds on the record of an episode, and
//! the closed loop that reproduces them: plant -> sensors -> observers -> sliding-mode
//! controller -> plant.

use serde::Serialize;

use crate::control::smc::SlidingModeController;
use crate::error::{Result, inconsistent};
use crate::leader::scenario::ScenarioName;
use crate::task::action::command_to_action;
use crate::task::record::{Driven, Record, run_to_end};
use crate::task::{Config, Task};

/// Runs the reference controller through `cfg`'s scenario (seed `seed`) to its end.
pub fn run_reference(cfg: &Config, seed: u64) -> Result<Record> {
    let mut task = Task::new(cfg, seed)?;
    let mut ctl = SlidingModeController::new(cfg.controller, cfg.spacing, cfg.controller_vehicle(), cfg.timing.control_dt())?;
    let vehicle = cfg.vehicle;
    let driver = |t: &Task, a: &mut [[f64; 2]]| a[0] = command_to_action(ctl.step(&t.input()), &vehicle);
    run_to_end(&mut Driven { task: &mut task, driver })
}

/// One bound of the paper and how the run fared.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Check {
    /// What is bounded.
    pub name: String,
    /// The bound, as text.
    pub bound: String,
    /// The measured value.
    pub value: f64,
    /// Whether the bound holds.
    pub pass: bool,
}

fn within(name: &str, (lo, hi): (f64, f64), value: f64, unit: &str) -> Check {
    Check { name: name.into(), bound: format!("[{lo}, {hi}] {unit}"), value, pass: value >= lo && value <= hi }
}

fn range_check(name: &str, (lo, hi): (f64, f64), xs: &[f64], unit: &str) -> [Check; 2] {
    let min = xs.iter().copied().fold(f64::INFINITY, f64::min);
    let max = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    [
        Check { name: format!("min {name}"), bound: format!(">= {lo} {unit}"), value: min, pass: min >= lo },
        Check { name: format!("max {name}"), bound: format!("<= {hi} {unit}"), value: max, pass: max <= hi },
    ]
}

/// The bounds the paper shows for `scenario`, measured on the (first) follower of `rec`. Random
/// scenarios have none.
pub fn check(scenario: ScenarioName, rec: &Record) -> Result<Vec<Check>> {
    let col = |n: &str| rec.column(n, 0);
    if rec.rows.is_empty() {
        return Err(inconsistent("", "trace", "no rows"));
    }
    let last = |v: &[f64]| *v.last().expect("non-empty");
    let mut out = Vec::new();
    match scenario {
        ScenarioName::LaneChange => {
            let e = col("spacing_error")?;
            out.push(within("initial spacing error", (-15.33, -15.31), e[0], "m"));
            out.push(within("final spacing error", (-0.1, 0.1), last(&e), "m"));
            out.push(within("final follower lateral position", (3.4, 3.6), last(&col("y_follower")?), "m"));
            let deg: Vec<f64> = col("steering")?.iter().map(|s| s.to_degrees()).collect();
            out.extend(range_check("steering", (-1.2, 0.8), &deg, "deg"));
            out.extend(range_check("acceleration", (-1.5, 1.5), &col("accel")?, "m/s^2"));
        }
        ScenarioName::StopAndGo => {
            // [-0.3 g, 0.2 g] with g = 9.81 m/s^2.
            out.extend(range_check("acceleration", (-2.943, 1.962), &col("accel")?, "m/s^2"));
            out.extend(range_check("composite torque", (-1500.0, 1500.0), &col("torque")?, "N m"));
            let e = col("spacing_error")?;
            out.extend(range_check("spacing error", (-10.0, 2.0), &e, "m"));
            out.push(within("final spacing error", (-0.2, 0.2), last(&e), "m"));
            let gap = col("gap")?;
            let min_gap = gap.iter().copied().fold(f64::INFINITY, f64::min);
            out.push(Check { name: "min gap (no collision)".into(), bound: "> 0 m".into(), value: min_gap, pass: min_gap > 0.0 });
            let (t, vl, vs) = (col("t")?, col("vx_leader")?, col("vx_follower")?);
            // The follower stops while the leader stands...
            let standing: Vec<usize> = (0..t.len()).filter(|&i| vl[i] == 0.0).collect();
            let slowest = standing.iter().map(|&i| vs[i]).fold(f64::INFINITY, f64::min);
            out.push(Check {
                name: "follower speed while the leader stands".into(),
                bound: "< 0.05 m/s".into(),
                value: slowest,
                pass: slowest < 0.05,
            });
            // ...and pulls away only after the leader does.
            let leader_go = standing.last().map_or(f64::NAN, |&i| t[i]);
            let stop = standing.iter().copied().find(|&i| vs[i] < 0.05);
            let follower_go = stop.and_then(|i0| (i0..t.len()).find(|&i| vs[i] >= 0.05)).map_or(f64::NAN, |i| t[i]);
            let lag = follower_go - leader_go;
            out.push(Check {
                name: "follower pulls away after the leader by".into(),
                bound: "> 0 s".into(),
                value: lag,
                pass: lag > 0.0,
            });
            let dyr = col("dyr")?;
            out.push(within("final lateral offset |dyr|", (0.0, 0.1), last(&dyr).abs(), "m"));
        }
        _ => {}
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_checks_fail_outside() {
        let [lo, hi] = range_check("x", (-1.0, 1.0), &[-2.0, 0.5], "m");
        assert!(!lo.pass && hi.pass && lo.value == -2.0 && hi.value == 0.5);
    }
}
