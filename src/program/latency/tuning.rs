//! `--tune`: each candidate profile measured by a `latency` process of its own.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use super::profiles;
use crate::config::Scenario;
use crate::config::value::finite_in;
use crate::process::bus::RunName;
use crate::process::cli::Failure;
use crate::process::machine::MachineFacts;
use crate::program::latency::floor::Floor;
use crate::run::stats::Percentiles;
use crate::say;
use serde::Serialize;

use super::LatencyArgs as Args;
use super::floor_first::measure_floor;
use super::report::*;

/// Ticks each candidate of `--tune` is measured for, unless `--ticks` says.
pub(super) const TUNE_TICKS: u64 = 2000;

/// A folder of its own for the candidates' scenario files and reports, removed however the
/// tuning ends.
pub(super) struct TuneFolder(PathBuf);

impl TuneFolder {
    fn create(run: &RunName) -> Result<Self, Failure> {
        let path = std::env::temp_dir().join(format!(
            "latency-tune-{}-{}",
            run.as_str(),
            std::process::id()
        ));
        std::fs::create_dir_all(&path)
            .map_err(|e| Failure::runtime(format!("{}: {e}", path.display())))?;
        Ok(TuneFolder(path))
    }
}

impl Drop for TuneFolder {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// What `--tune --json` writes.
#[derive(Debug, Serialize)]
pub(super) struct TuneReport {
    config: String,
    period_ms: f64,
    ticks_per_candidate: u64,
    cpu_budget_percent: f64,
    load_processes: usize,
    cpu_features: &'static str,
    machine: MachineFacts,
    #[serde(skip_serializing_if = "Option::is_none")]
    floor: Option<Floor>,
    candidates: Vec<profiles::Measured>,
    best: Option<String>,
    /// The best candidate's `[realtime]` block.
    block: Option<String>,
}

/// Measures one candidate by a `latency` process of its own (so no knob of one candidate stays
/// on the harness for the next), with a controller of its own.
pub(super) fn measure_candidate(
    args: &Args,
    scenario: &Scenario,
    candidate: &profiles::Candidate,
    run: &RunName,
    folder: &Path,
    ticks: u64,
) -> Result<profiles::Measured, Failure> {
    let config = folder.join(format!("{run}.toml"));
    let text = profiles::scenario_text(scenario, &candidate.realtime).map_err(Failure::runtime)?;
    std::fs::write(&config, text)
        .map_err(|e| Failure::runtime(format!("{}: {e}", config.display())))?;
    let json = folder.join(format!("{run}.json"));
    let exe = std::env::current_exe().map_err(|e| Failure::runtime(e.to_string()))?;
    let mut command = std::process::Command::new(exe);
    command
        .arg(&config)
        .args(["--run", run.as_str(), "--ticks", &ticks.to_string()])
        .args(["--period-ms", &args.period_ms.to_string(), "--json"])
        .arg(&json)
        .stdin(std::process::Stdio::null());
    if let Some(seed) = args.seed {
        command.args(["--seed", &seed.to_string()]);
    }
    let out = command
        .output()
        .map_err(|e| Failure::runtime(format!("starting latency: {e}")))?;
    if !out.status.success() {
        return Err(Failure::runtime(format!(
            "candidate \"{}\": latency {}: {}",
            candidate.name,
            crate::process::launch::describe_status(out.status),
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    let report: serde_json::Value = std::fs::read_to_string(&json)
        .ok()
        .and_then(|text| serde_json::from_str(&text).ok())
        .ok_or_else(|| Failure::runtime(format!("{}: no report", json.display())))?;
    let number = |v: &serde_json::Value| v.as_u64().unwrap_or(u64::MAX);
    Ok(profiles::Measured {
        name: candidate.name.clone(),
        round_trip_us: serde_json::from_value(report["round_trip_us"].clone()).ok(),
        deadline_misses: number(&report["deadline_misses"]),
        unanswered_ticks: number(&report["unanswered_ticks"]),
        harness_cpu_percent: report["cpu_percent"]["harness"]
            .as_f64()
            .unwrap_or(f64::NAN),
        controller_cpu_percent: report["cpu_percent"]["controller"]
            .as_f64()
            .unwrap_or(f64::NAN),
        not_applied: serde_json::from_value(report["knobs_not_applied"].clone())
            .unwrap_or_default(),
        steal_percent: report["steal_percent"].as_f64(),
    })
}

pub(super) fn print_tune_row(m: &profiles::Measured, best: bool) {
    let p = m.round_trip_us;
    let cell = |f: fn(&Percentiles) -> f64| p.map_or("-".into(), |p| format!("{:.1}", f(&p)));
    say!(
        "{} {:<38} {:>7} {:>7} {:>7} {:>7} {:>7} {:>6} {:>7.2} {:>7.2} {:>6}{}",
        if best { "*" } else { " " },
        m.name,
        cell(|p| p.p50),
        cell(|p| p.p90),
        cell(|p| p.p99),
        cell(|p| p.p999),
        cell(|p| p.max),
        m.deadline_misses + m.unanswered_ticks,
        m.harness_cpu_percent,
        m.controller_cpu_percent,
        m.steal_percent.map_or("-".into(), |s| format!("{s:.2}")),
        if m.not_applied.is_empty() {
            String::new()
        } else {
            format!("   not applied: {}", m.not_applied.join(", "))
        }
    );
}

/// `--tune`'s own flags, checked.
fn check_tune_flags(args: &Args) -> Result<(), Failure> {
    if args.period_ms <= 0.0 {
        return Err(Failure::bad_input(
            "--tune --period-ms 0: the profiles are compared on a period (a wait strategy needs one)",
        ));
    }
    if finite_in(args.cpu_budget, 0.0..=100.0).is_none() {
        return Err(Failure::bad_input(format!(
            "--cpu-budget {}: must be a number from 0 to 100 (% of one CPU)",
            args.cpu_budget
        )));
    }
    Ok(())
}

/// `--tune`: every candidate measured in turn, the table, the best as a `[realtime]` block.
pub(super) fn tune(
    args: &Args,
    scenario: &Scenario,
    run: &RunName,
    stop: &AtomicBool,
) -> Result<(), Failure> {
    check_tune_flags(args)?;
    let ticks = args.ticks.unwrap_or(TUNE_TICKS);
    let machine = MachineFacts::read();
    say!("machine: {}", machine.line());
    let floor = if args.floor {
        Some(measure_floor(args, run, stop)?)
    } else {
        None
    };
    crate::process::cargo_run::build_siblings("latency").map_err(Failure::runtime)?;
    let candidates = profiles::candidates(
        &scenario.realtime,
        args.period_ms / 1e3,
        machine.cpus_online,
        args.cpu_budget,
    );
    let measured = measure_all(args, scenario, &candidates, run, ticks, stop)?;
    let best = profiles::best(&measured);
    print_tune_table(args, ticks, &measured, best);
    let block = match best {
        Some(i) => {
            Some(profiles::realtime_block(&candidates[i].realtime).map_err(Failure::runtime)?)
        }
        None => None,
    };
    if let (Some(i), Some(block)) = (best, &block) {
        say!(
            "best (* above: every tick in time, every knob applied, lowest p99): {}\n{block}",
            measured[i].name
        );
        if let Some(path) = &args.tune_out {
            std::fs::write(path, block)
                .map_err(|e| Failure::runtime(format!("{}: {e}", path.display())))?;
        }
    }
    if let Some(path) = &args.json {
        write_json(
            path,
            &TuneReport {
                config: args.config.display().to_string(),
                period_ms: args.period_ms,
                ticks_per_candidate: ticks,
                cpu_budget_percent: args.cpu_budget,
                load_processes: args.load,
                cpu_features: cpu_features(),
                machine,
                floor,
                best: best.map(|i| measured[i].name.clone()),
                block,
                candidates: measured,
            },
        )?;
    }
    match best {
        Some(_) => Ok(()),
        None => Err(Failure::runtime(
            "no candidate answered every tick in time with every knob applied",
        )),
    }
}

/// Each candidate measured in turn by a harness of its own, its line said as it ends.
fn measure_all(
    args: &Args,
    scenario: &Scenario,
    candidates: &[profiles::Candidate],
    run: &RunName,
    ticks: u64,
    stop: &AtomicBool,
) -> Result<Vec<profiles::Measured>, Failure> {
    let folder = TuneFolder::create(run)?;
    let mut measured = Vec::new();
    for (i, candidate) in candidates.iter().enumerate() {
        if stop.load(Ordering::SeqCst) {
            return Err(Failure::runtime(
                "stopped before every candidate was measured",
            ));
        }
        let candidate_run = RunName::new(&format!("{}-tune{i}", run.as_str()))
            .map_err(|e| Failure::bad_input(format!("--run {run}: {e}")))?;
        let m = measure_candidate(args, scenario, candidate, &candidate_run, &folder.0, ticks)?;
        say!(
            "[{}/{}] {}: round trip {}, {} missed",
            i + 1,
            candidates.len(),
            m.name,
            m.round_trip_us.map_or("-".into(), |p| format!(
                "p50 {:.1} µs, p99 {:.1} µs",
                p.p50, p.p99
            )),
            m.deadline_misses + m.unanswered_ticks
        );
        measured.push(m);
    }
    Ok(measured)
}

/// The candidates side by side, the best marked.
fn print_tune_table(args: &Args, ticks: u64, measured: &[profiles::Measured], best: Option<usize>) {
    say!(
        "real-time profiles, {ticks} ticks each at {} ms{} ({}); round trip in µs, CPU in % of one, steal in % of all:",
        args.period_ms,
        load_note(args.load),
        cpu_features()
    );
    say!(
        "  {:<38} {:>7} {:>7} {:>7} {:>7} {:>7} {:>6} {:>7} {:>7} {:>6}",
        "candidate",
        "p50",
        "p90",
        "p99",
        "p99.9",
        "max",
        "missed",
        "harness",
        "control",
        "steal"
    );
    for (i, m) in measured.iter().enumerate() {
        print_tune_row(m, best == Some(i));
    }
}
