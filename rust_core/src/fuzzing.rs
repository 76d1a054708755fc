//! The fuzz harness, shared by the `cargo fuzz` target (`rust_core/fuzz`) and the regression
//! test that replays its findings (`tests/fuzz_regressions.rs`).
//!
//! Input layout: 8 bytes of episode seed, 2 bytes (little endian) of configuration length `L`,
//! `L` bytes of configuration JSON, then actions as pairs of little-endian `f32` (any bits:
//! NaN, infinities, huge values). Everything must end in `Ok` or a clean `Err`, never a panic,
//! and a task that runs must keep its outputs finite.

use crate::task::config::Config;
use crate::task::observation::OBS_MAX;
use crate::task::{INFO_FIELDS, Task};

/// Runs one fuzz input; panics only if an invariant is broken.
pub fn run(data: &[u8]) {
    if data.len() < 10 {
        return;
    }
    let seed = u64::from_le_bytes(data[..8].try_into().expect("8 bytes"));
    let len = u16::from_le_bytes([data[8], data[9]]) as usize;
    let rest = &data[10..];
    let (json, actions) = rest.split_at(len.min(rest.len()));
    let Ok(cfg) = Config::from_json(&String::from_utf8_lossy(json)) else { return };
    let Ok(mut task) = Task::new(&cfg, seed) else { return };
    let mut obs = [0f32; OBS_MAX];
    let n = cfg.observation.len();
    for (k, pair) in actions.chunks_exact(8).take(2000).enumerate() {
        let a0 = f32::from_le_bytes(pair[..4].try_into().expect("4 bytes")) as f64;
        let a1 = f32::from_le_bytes(pair[4..].try_into().expect("4 bytes")) as f64;
        let before = task.state();
        match task.step([a0, a1]) {
            Ok(out) => {
                assert!(out.reward.is_finite(), "step {k}: reward {}", out.reward);
                task.observe(&mut obs[..n]);
                assert!(obs[..n].iter().all(|o| o.is_finite()), "step {k}: observation {obs:?}");
                for (name, v) in INFO_FIELDS.iter().zip(task.info_values()) {
                    assert!(!v.is_nan(), "step {k}: info {name} is NaN");
                }
                if out.terminated || out.truncated {
                    assert!(task.step([0.0, 0.0]).is_err());
                    return;
                }
            }
            Err(_) => assert_eq!(task.state(), before, "a rejected action changed the state"),
        }
    }
}

/// Builds an input from its parts (for seeding the corpus and writing regressions).
pub fn input(seed: u64, config_json: &str, actions: &[[f32; 2]]) -> Vec<u8> {
    let mut v = seed.to_le_bytes().to_vec();
    v.extend((config_json.len() as u16).to_le_bytes());
    v.extend(config_json.as_bytes());
    for a in actions {
        v.extend(a[0].to_le_bytes());
        v.extend(a[1].to_le_bytes());
    }
    v
}
