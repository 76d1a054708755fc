//! The per-step diagnostics: one table of names ([`INFO_FIELDS`], SI units) and the function
//! that fills a follower's row of it.

use crate::control::spacing::SpacingPolicy;
use crate::model::vehicle::Command;
use crate::sensing::observer::Estimates;
use crate::sim::Truth;
use crate::task::termination::TerminationReason;

/// Names of the per-step diagnostics, in the order of [`info_row`]. SI units,
/// angles in rad; `*_true` are the plant's exact values, `*_est` the observers'. `target` is the
/// car ahead the follower tracks (0 the scenario's leader, `k` its other car `k - 1`; the
/// `*_leader` fields are that car's), `target_switched` 1 in the step a switch ended;
/// `filter_active` 1 in a step where the `safety` filter changed the agent's command, and
/// `filter_correction` what it changed the normalized torque by (0 without a filter).
pub const INFO_FIELDS: [&str; 49] = [
    "t",
    "gap",
    "desired_gap",
    "spacing_error",
    "time_headway",
    "ttc",
    "vx_leader",
    "vx_follower",
    "accel_leader",
    "accel",
    "jerk",
    "lateral_accel",
    "torque",
    "steering",
    "steering_rate",
    "lateral_offset",
    "relative_heading",
    "road_lateral",
    "road_lateral_leader",
    "road_heading",
    "x_leader",
    "y_leader",
    "heading_leader",
    "x_follower",
    "y_follower",
    "heading_follower",
    "dxr",
    "dyr",
    "psi_r",
    "dxr_dot_true",
    "dxr_dot_est",
    "dyr_dot_true",
    "dyr_dot_est",
    "psi_r_dot_true",
    "psi_r_dot_est",
    "yaw_rate_leader_true",
    "yaw_rate_leader_est",
    "dxr_dot_error",
    "dyr_dot_error",
    "psi_r_dot_error",
    "yaw_rate_leader_error",
    "observers_converged",
    "base_torque",
    "base_steering",
    "target",
    "target_switched",
    "filter_active",
    "filter_correction",
    "termination_code",
];

/// Number of diagnostics.
pub const INFO_LEN: usize = INFO_FIELDS.len();

/// The diagnostics of [`INFO_FIELDS`] of a follower in state `t`, in order: what its observers
/// estimate (`e`), what its actuators apply (`cmd`), the step's jerk and steering rate and the
/// follower's own termination reason; `spacing` gives the desired gap, `base` a residual base
/// controller's action in the step (zeros without one), `filter` the safety filter's
/// `[active, correction]` in it (zeros without one).
#[allow(clippy::too_many_arguments)] // one row of diagnostics from every stage's piece
pub fn info_row(spacing: &SpacingPolicy, t: &Truth, e: &Estimates, cmd: Command, jerk: f64, steering_rate: f64, base: [f64; 2], filter: [f64; 2], reason: Option<TerminationReason>) -> [f64; INFO_LEN] {
    let gap = t.gap();
    let desired = spacing.desired_gap(t.follower.vx);
    let closing = t.rates.dxr; // dxr' > 0: the gap shrinks
    let rl = t.leader_kin.yaw_rate;
    [
        t.t,
        gap,
        desired,
        gap - desired,
        if t.follower.vx > 0.0 { gap / t.follower.vx } else { f64::INFINITY },
        if closing > 0.0 { gap / closing } else { f64::INFINITY },
        t.leader_kin.v,
        t.follower.vx,
        t.leader_kin.accel,
        t.accel,
        jerk,
        t.lateral_accel,
        cmd.torque,
        cmd.steering,
        steering_rate,
        t.rel.dyr,
        t.rel.psi_r,
        t.road_lateral,
        t.road_lateral_leader,
        t.road_heading,
        t.leader.x,
        t.leader.y,
        t.leader_kin.psi,
        t.follower.x,
        t.follower.y,
        t.follower.psi,
        t.rel.dxr,
        t.rel.dyr,
        t.rel.psi_r,
        t.rates.dxr,
        e.dxr_dot,
        t.rates.dyr,
        e.dyr_dot,
        t.rates.psi_r,
        e.psi_r_dot,
        rl,
        e.yaw_rate_leader,
        e.dxr_dot - t.rates.dxr,
        e.dyr_dot - t.rates.dyr,
        e.psi_r_dot - t.rates.psi_r,
        e.yaw_rate_leader - rl,
        e.converged.iter().filter(|&&c| c).count() as f64,
        base[0],
        base[1],
        t.target as f64,
        f64::from(u8::from(t.switched)),
        filter[0],
        filter[1],
        reason.map_or(0.0, |r| r.code() as f64),
    ]
}

