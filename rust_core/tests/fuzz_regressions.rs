//! Replays the fuzz target's seed corpus and every input it ever found a fault with
//! (`fuzz/regressions/`), through the same harness: each must end cleanly.
//!
//! Fuzz for longer with (stable toolchain; `cargo install cargo-fuzz` first):
//!     cd rust_core/fuzz && RUSTC_BOOTSTRAP=1 cargo fuzz run config_and_step --sanitizer none -- -max_total_time=300

use std::path::Path;

use carfollow_core::fuzzing;

fn replay(dir: &Path, prefix: &str) -> usize {
    let mut n = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.file_name().unwrap().to_string_lossy().starts_with(prefix) {
            fuzzing::run(&std::fs::read(&path).unwrap());
            n += 1;
        }
    }
    n
}

#[test]
fn seed_corpus_and_regressions_run_cleanly() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz");
    assert!(replay(&root.join("corpus/config_and_step"), "seed-") >= 8);
    replay(&root.join("regressions"), "");
}

#[test]
fn the_harness_checks_what_it_claims() {
    // A non-finite action is rejected without changing the state; a bad config is refused.
    fuzzing::run(&fuzzing::input(1, "{}", &[[f32::NAN, 0.0], [f32::INFINITY, 1.0], [0.5, -0.5]]));
    fuzzing::run(&fuzzing::input(1, r#"{"vehicle": {"mass": -1}}"#, &[[0.0, 0.0]]));
    fuzzing::run(&fuzzing::input(1, "not json", &[]));
    fuzzing::run(&[0u8; 3]);
}
