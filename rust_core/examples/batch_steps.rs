//! A fixed amount of batch stepping, for counting instructions and simulated cache misses
//! (cachegrind), which a shared machine's timings cannot resolve: `ENVS` envs of `Random-v0`,
//! `STEPS` steps of the step benchmark's constant action with its resets, on `THREADS` threads
//! (1, the caller's, by default; 0 rayon's global pool), each env a platoon of `FOLLOWERS`
//! followers (1, the pair, by default).
//!
//! cargo run --release --example batch_steps -- 1024 1000 2
//! valgrind --tool=cachegrind --cache-sim=yes --LL=1048576,16,64 target/release/examples/batch_steps 1024 100
//! valgrind --tool=cachegrind --cache-sim=yes --LL=1048576,16,64 target/release/examples/batch_steps 128 100 1 8
//!
//! (docs/performance.md gives the counts before and after the per-env state moved inline.)

use carfollow_core::batch::{Batch, BatchBuffers};
use carfollow_core::leader::ScenarioName;
use carfollow_core::Config;

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).map(|a| a.parse().expect("usage: batch_steps [ENVS [STEPS [THREADS [FOLLOWERS]]]]")).collect();
    let (n, steps, threads) = (args.first().copied().unwrap_or(1024), args.get(1).copied().unwrap_or(200), args.get(2).copied().unwrap_or(1));
    let followers = args.get(3).copied().unwrap_or(1);
    let mut cfg = Config { scenario: ScenarioName::Random, ..Default::default() };
    cfg.platoon.followers = followers as u32;
    let seeds: Vec<u64> = (0..n as u64).collect();
    let mut b = Batch::uniform(&cfg, &seeds, threads).expect("the default configuration is valid");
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
