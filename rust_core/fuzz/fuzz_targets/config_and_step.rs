//! Fuzzes configuration parsing and stepping: see `carfollow_core::fuzzing`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| carfollow_core::fuzzing::run(data));
