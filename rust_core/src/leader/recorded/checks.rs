//! The checks a recorded trajectory must pass: on the samples as read (every value finite, time
//! strictly increasing at a rate of at least 1 Hz, at least four samples, complete columns) and on
//! the motion after smoothing (what a car can do, driving along `+x`, and a speed column that
//! agrees with the positions). Every error names the file, the trajectory, the row and the column.

use crate::error::{Error, Interval, Result, check};
use crate::leader::recorded::data::TrackData;

/// Below this speed a recorded heading is held [m/s].
pub const HOLD_SPEED: f64 = 0.5;
/// The fastest a recorded car may drive [m/s] (250 km/h).
pub const MAX_SPEED: f64 = 70.0;
/// The largest acceleration magnitude a recorded car may show, longitudinal and lateral
/// together [m/s^2] (1.5 g).
pub const MAX_ACCEL: f64 = 15.0;
/// Longest gap between samples [s] (a sample rate of at least 1 Hz).
pub const MAX_SAMPLE_GAP: f64 = 1.0;

/// A data error: which trajectory, file row and column, and what is wrong.
pub(crate) fn bad(track: &TrackData, k: Option<usize>, column: &str, reason: impl Into<String>) -> Error {
    let row = k.map(|k| track.rows.get(k).copied().unwrap_or(k as u64));
    Error::Data { file: track.file.clone(), trajectory: track.id.clone(), row, column: column.into(), reason: reason.into() }
}

pub(crate) fn check_column(d: &TrackData, name: &str, v: &[f64]) -> Result<()> {
    if v.len() != d.t.len() {
        return Err(bad(d, None, name, format!("has {} values for {} times", v.len(), d.t.len())));
    }
    match v.iter().position(|x| !x.is_finite()) {
        Some(k) => Err(bad(d, Some(k), name, format!("{} is not a number", v[k]))),
        None => Ok(()),
    }
}

/// Checks the samples of one trajectory as read: enough of them, finite, time strictly
/// increasing at a rate of at least 1 Hz, every column of the right length, a plausible length and
/// lane geometry.
pub(crate) fn check_samples(d: &TrackData) -> Result<()> {
    let n = d.t.len();
    if n < 4 {
        return Err(bad(d, None, "t", format!("has {n} samples; a trajectory needs at least 4")));
    }
    if !d.rows.is_empty() && d.rows.len() != n {
        return Err(bad(d, None, "t", format!("{} row numbers for {n} samples", d.rows.len())));
    }
    check_column(d, "t", &d.t)?;
    for k in 1..n {
        let dt = d.t[k] - d.t[k - 1];
        if dt <= 0.0 {
            return Err(bad(d, Some(k), "t", format!("time {} does not increase (after {})", d.t[k], d.t[k - 1])));
        }
        if dt > MAX_SAMPLE_GAP {
            return Err(bad(d, Some(k), "t", format!("{dt:.3} s since the last sample: the sample rate must be at least 1 Hz")));
        }
    }
    check_column(d, "x", &d.x)?;
    check_column(d, "y", &d.y)?;
    for (name, col) in [("heading", &d.heading), ("speed", &d.speed)] {
        if let Some(c) = col {
            check_column(d, name, c)?;
        }
    }
    if let Some(l) = d.length {
        check("trajectory", "length", l, Interval::closed(1.0, 30.0)).map_err(|_| bad(d, None, "length", format!("{l} m is not a vehicle length (allowed: [1, 30])")))?;
    }
    if let Some(g) = &d.lanes
        && !((1..=16).contains(&g.count) && (2.0..=6.0).contains(&g.width) && g.right_edge.is_finite())
    {
        return Err(bad(d, None, "lanes, lane_width, right_edge", format!("{} lanes of {} m from {}: allowed 1-16 lanes of 2-6 m", g.count, g.width, g.right_edge)));
    }
    if let Some(f) = &d.follower {
        check_column(d, "follower_x", &f.x)?;
        check_column(d, "follower_y", &f.y)?;
        for (name, col) in [("follower_heading", &f.heading), ("follower_speed", &f.speed)] {
            if let Some(c) = col {
                check_column(d, name, c)?;
            }
        }
    }
    Ok(())
}

/// Checks one car's motion after smoothing, from its velocity `v[k]` and acceleration `a[k]` at
/// each sample: what a car can do, along `+x` (the format's road direction), and agreeing with a
/// recorded `speed` column. `names` are its `x`, `y`, `heading` and `speed` columns.
pub(crate) fn check_motion(d: &TrackData, v: &[[f64; 2]], a: &[[f64; 2]], speed: Option<&[f64]>, names: [&str; 4]) -> Result<()> {
    let xy = format!("{}, {}", names[0], names[1]);
    let mut speed_err = 0.0;
    for (k, (&[vx, vy], &[ax, ay])) in v.iter().zip(a).enumerate() {
        let (v, a) = (vx.hypot(vy), ax.hypot(ay));
        if v > MAX_SPEED {
            return Err(bad(d, Some(k), &xy, format!("speed {v:.1} m/s is more than any car drives ({MAX_SPEED} m/s): are the units metres and seconds?")));
        }
        if a > MAX_ACCEL {
            return Err(bad(d, Some(k), &xy, format!(
                "acceleration {a:.1} m/s^2 is more than any car reaches ({MAX_ACCEL} m/s^2) after smoothing; noisy positions want trajectory.smoothing (e.g. 0.5 s)"
            )));
        }
        if v >= HOLD_SPEED && vx < 0.0 {
            return Err(bad(d, Some(k), &xy, format!(
                "the car drives towards -x (velocity {vx:.1}, {vy:.1} m/s): the format's x runs along the road in the direction of travel; turn the recording around (x -> -x, y -> -y)"
            )));
        }
        if let Some(sp) = speed {
            speed_err += (v - sp[k]).powi(2);
        }
    }
    let rms = (speed_err / v.len() as f64).sqrt();
    if speed.is_some() && rms > 1.0 {
        return Err(bad(d, None, names[3], format!("disagrees with the positions by {rms:.2} m/s rms (more than 1 m/s): are they in the same units?")));
    }
    Ok(())
}
