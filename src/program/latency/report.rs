//! What a latency measurement writes (`--json`) and prints.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use crate::process::cli::Failure;
use crate::process::machine::MachineFacts;
use crate::process::wait::SpinReport;
use crate::program::latency::floor::Floor;
use crate::program::supervision::report::RealtimeSummary;
use crate::run::stats::Percentiles;
use crate::say;
use serde::Serialize;

/// How long the harness waits for a command when there is no deadline.
pub(super) const ANSWER_TIMEOUT: Duration = Duration::from_secs(2);

#[derive(Debug, Serialize)]
pub(super) struct Report {
    pub(super) config: String,
    pub(super) run: String,
    pub(super) ticks: u64,
    pub(super) period_ms: f64,
    pub(super) echo: bool,
    pub(super) controller_started_by_harness: bool,
    pub(super) round_trip_us: Option<Percentiles>,
    pub(super) controller_compute_us: Option<Percentiles>,
    pub(super) controller_deferred_us: Option<Percentiles>,
    pub(super) deadline_misses: u64,
    pub(super) unanswered_ticks: u64,
    pub(super) cpu_features: &'static str,
    /// What the scenario's real-time profile took effect as (the harness plays the plant).
    pub(super) realtime: RealtimeSummary,
    /// The knobs of it that did not take effect, as `process.knob`.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub(super) knobs_not_applied: Vec<String>,
    /// Per process that waited by spinning, what the polling cost.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub(super) spin: BTreeMap<&'static str, SpinReport>,
    /// The machine these figures hold for.
    pub(super) machine: MachineFacts,
    /// The transport's floor measured just before (`--floor`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(super) floor: Option<Floor>,
    /// The round trip's p50 and p99 over the polled floor's (`--floor`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(super) round_trip_over_floor: Option<[f64; 2]>,
    /// CPU time over the measured ticks, in % of one CPU.
    pub(super) cpu_percent: CpuShare,
    /// CPU time the hypervisor gave to others over the measured ticks, in % of all CPUs' time.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(super) steal_percent: Option<f64>,
    /// Processes kept spinning meanwhile (`--load`).
    pub(super) load_processes: usize,
}

/// CPU time of the harness (its loop) and of the controller it started (its whole run), over
/// the wall time of the loop, in % of one CPU.
#[derive(Debug, Clone, Copy, Serialize, serde::Deserialize)]
pub(super) struct CpuShare {
    pub(super) harness: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(super) controller: Option<f64>,
}

/// CPU time (user + system) of this process or of its waited-for children so far, in ns.
pub(super) fn cpu_time_ns(who: i32) -> u64 {
    // SAFETY: getrusage writes the rusage we own.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(who, &mut usage) } != 0 {
        return 0;
    }
    let ns = |t: libc::timeval| t.tv_sec as u64 * 1_000_000_000 + t.tv_usec as u64 * 1000;
    ns(usage.ru_utime) + ns(usage.ru_stime)
}

/// The CPU features this binary was built for (see .cargo/config.toml).
pub(super) fn cpu_features() -> &'static str {
    if cfg!(target_feature = "avx512f") {
        "avx512f (native)"
    } else if cfg!(target_feature = "avx2") && cfg!(target_feature = "fma") {
        "x86-64-v3 (avx2, fma)"
    } else {
        "portable x86-64 (sse2)"
    }
}

pub(super) fn print_row(label: &str, p: &Option<Percentiles>) {
    match p {
        Some(p) => say!(
            "{label:<24} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}   (n = {})",
            p.p50,
            p.p90,
            p.p99,
            p.p999,
            p.max,
            p.count
        ),
        None => say!("{label:<24} no samples"),
    }
}

pub(super) fn load_note(load: usize) -> String {
    match load {
        0 => String::new(),
        n => format!(", {n} busy processes (--load)"),
    }
}

pub(super) fn write_json(path: &Path, value: &impl Serialize) -> Result<(), Failure> {
    let text = serde_json::to_string_pretty(value).map_err(|e| Failure::runtime(e.to_string()))?;
    std::fs::write(path, text + "\n")
        .map_err(|e| Failure::runtime(format!("{}: {e}", path.display())))
}

impl Report {
    /// The report as the harness prints it.
    pub(super) fn print(&self, load: usize) {
        say!("machine: {}", self.machine.line());
        say!(
            "controller latency, {} ticks at {} ms{}{} ({}); microseconds:",
            self.ticks,
            self.period_ms,
            if self.echo { ", --echo" } else { "" },
            load_note(load),
            self.cpu_features
        );
        say!(
            "{:<24} {:>9} {:>9} {:>9} {:>9} {:>9}",
            "",
            "p50",
            "p90",
            "p99",
            "p99.9",
            "max"
        );
        print_row("round trip", &self.round_trip_us);
        print_row("controller compute", &self.controller_compute_us);
        print_row("controller deferred", &self.controller_deferred_us);
        for (process, spin) in &self.spin {
            print_row(&format!("{process} spin"), &spin.spin_us);
            say!(
                "{:<24} window {} µs, {} of {} windows caught, {:.2} % of a CPU",
                "",
                spin.window_us,
                spin.caught,
                spin.windows,
                spin.cpu_percent
            );
        }
        say!(
            "deadline misses: {}   unanswered ticks: {}",
            self.deadline_misses,
            self.unanswered_ticks
        );
        say!(
            "CPU over the loop: harness {:.2} %, controller {} of one CPU; stolen by the hypervisor {}",
            self.cpu_percent.harness,
            self.cpu_percent
                .controller
                .map_or("-".into(), |c| format!("{c:.2} %")),
            self.steal_percent
                .map_or("-".into(), |s| format!("{s:.2} % of all CPUs"))
        );
        if let Some([p50, p99]) = self.round_trip_over_floor {
            say!("round trip over the polled floor: p50 {p50:.1}x, p99 {p99:.1}x");
        }
    }
}
