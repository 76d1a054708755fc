//! Reproduces one of the paper's maneuvers with the reference controller in closed loop.
//!
//! cargo run --release --example reproduce -- --scenario lane-change|stop-and-go [--csv FILE]
//!     [--config JSON]   (overrides, e.g. '{"controller": {"k1": 1.0}}')
//!
//! Prints each bound of the paper with the measured value and pass/fail (exit code 1 if any
//! fails), the observers' rms errors after 3 s, and writes one CSV row per control step.

use std::io::Write;
use std::process::ExitCode;

use carfollow_core::paper::{check, run_reference};
use carfollow_core::task::INFO_FIELDS;
use carfollow_core::task::record::{OBSERVERS, Record};
use carfollow_core::{Config, ScenarioName};

fn usage() -> ExitCode {
    eprintln!("usage: reproduce --scenario lane-change|stop-and-go [--csv FILE] [--config JSON]");
    ExitCode::from(2)
}

fn write_csv(path: &str, trace: &Record) -> std::io::Result<()> {
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(w, "{}", INFO_FIELDS.join(","))?;
    for row in &trace.rows {
        let cells: Vec<String> = row.iter().map(|v| format!("{v}")).collect();
        writeln!(w, "{}", cells.join(","))?;
    }
    w.flush()
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (mut scenario, mut csv, mut overrides) = (None, None, None);
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--scenario" => scenario = it.next().cloned(),
            "--csv" => csv = it.next().cloned(),
            "--config" => overrides = it.next().cloned(),
            "-h" | "--help" => return usage(),
            _ => return usage(),
        }
    }
    let Some(name) = scenario else { return usage() };
    let name = match ScenarioName::parse(&name) {
        Ok(ScenarioName::Random) | Err(_) => {
            eprintln!("--scenario must be lane-change or stop-and-go, got {name:?}");
            return ExitCode::from(2);
        }
        Ok(n) => n,
    };
    let cfg = match Config::from_json(overrides.as_deref().unwrap_or("{}")) {
        Ok(c) => Config { scenario: name, ..c },
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let trace = match run_reference(&cfg, 0) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let checks = check(name, &trace).expect("trace has every column");
    if let Some(path) = &csv
        && let Err(e) = write_csv(path, &trace)
    {
        eprintln!("cannot write {path}: {e}");
        return ExitCode::FAILURE;
    }
    // A closed pipe (`| head`) is not an error of the run.
    let _ = report(&checks, &trace, csv.as_deref());
    if checks.iter().all(|c| c.pass) { ExitCode::SUCCESS } else { ExitCode::FAILURE }
}

fn report(checks: &[carfollow_core::paper::Check], trace: &Record, csv: Option<&str>) -> std::io::Result<()> {
    let mut out = std::io::stdout().lock();
    writeln!(out, "{:<42} {:>14} {:>22}  result", "bound", "measured", "allowed")?;
    for c in checks {
        writeln!(out, "{:<42} {:>14.4} {:>22}  {}", c.name, c.value, c.bound, if c.pass { "pass" } else { "FAIL" })?;
    }
    writeln!(out, "\nobserver rms error after 3 s:")?;
    let rms = trace.observer_rms(0, 3.0).expect("a record has every column");
    for ((label, _, _), (rms, unit)) in OBSERVERS.iter().zip(rms.iter().zip(["m/s", "m/s", "rad/s", "rad/s"])) {
        writeln!(out, "  {label:<16} {rms:.3e} {unit}")?;
    }
    if let Some(path) = csv {
        writeln!(out, "\nwrote {} rows to {path}", trace.rows.len())?;
    }
    Ok(())
}
