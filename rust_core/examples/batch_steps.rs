//! A fixed amount of batch stepping, for counting instructions and simulated cache misses
//! (cachegrind), which a shared machine's timings cannot resolve: `ENVS` envs of `Random-v0`,
//! `STEPS` steps of the step benchmark's constant action with its resets, on `THREADS` threads
//! (1, the caller's, by default; 0 rayon's global pool), each env a platoon of `FOLLOWERS`
//! followers (1, the pair, by default). A fifth argument names a JSON file of the configuration
//! to step instead of `Random-v0`'s (the sections of the Python config, missing keys at their
//! defaults; `FOLLOWERS` still applies), to count a robustness option.
//!
//! cargo run --release --example batch_steps -- 1024 1000 2
//! valgrind --tool=cachegrind --cache-sim=yes --LL=1048576,16,64 target/release/examples/batch_steps 1024 100
//! valgrind --tool=cachegrind --cache-sim=yes --LL=1048576,16,64 target/release/examples/batch_steps 128 100 1 8
//! valgrind --tool=callgrind target/release/examples/batch_steps 256 100 1 1 sensors.json
//!
//! (docs/performance.md gives the counts before and after the per-env state moved inline.)

use carfollow_core::batch::{Batch, BatchBuffers};
use carfollow_core::leader::ScenarioName;
use carfollow_core::Config;

fn main() {
    const USAGE: &str = "usage: batch_steps [ENVS [STEPS [THREADS [FOLLOWERS [CONFIG.json]]]]]";
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let file = if args.len() > 4 { args.pop() } else { None };
    let args: Vec<usize> = args.iter().map(|a| a.parse().expect(USAGE)).collect();
    let (n, steps, threads) = (args.first().copied().unwrap_or(1024), args.get(1).copied().unwrap_or(200), args.get(2).copied().unwrap_or(1));
    let followers = args.get(3).copied().unwrap_or(1);
    let mut cfg = match &file {
        Some(path) => {
            let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
            Config::from_json(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
        }
        None => Config { scenario: ScenarioName::Random, ..Default::default() },
    };
    cfg.platoon.followers = followers as u32;
    let seeds: Vec<u64> = (0..n as u64).collect();
    let mut b = Batch::uniform(&cfg, &seeds, threads).unwrap_or_else(|e| panic!("{}: {e}", file.as_deref().unwrap_or("Random-v0")));
    let mut buf = BatchBuffers::for_batch(&b);
    let actions: Vec<f64> = [0.02, 0.0].iter().copied().cycle().take(2 * n * followers).collect();
    let (mut reset, mut reset_seeds) = (vec![false; n], seeds.clone());
    let mut total = 0.0;
    for _ in 0..steps {
        b.step_or_reset(&actions, &reset, &reset_seeds, buf.out()).expect("finite actions");
        for (i, r) in reset.iter_mut().enumerate() {
            // A platoon's rows end together: its first row says.
            *r = buf.terminated[i * followers] || buf.truncated[i * followers];
            reset_seeds[i] += *r as u64 * n as u64;
        }
        total += buf.rewards.iter().sum::<f64>();
    }
    println!("{n} envs of {followers} followers, {steps} steps, threads = {threads}: reward sum {total:.6}");
}
