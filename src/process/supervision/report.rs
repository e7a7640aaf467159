//! What the supervisor reports: its progress line, and the fields only it knows, added to the
//! logger's `summary.json` (adding fields, changing none).

use std::path::Path;

use super::process_set::ProcessSet;
use crate::process::cli::Failure;
use crate::run::run_folder;
use crate::wire::samples;

/// A restart the supervisor performed, as recorded in summary.json.
#[derive(Debug, serde::Serialize)]
pub struct Restart {
    pub process: &'static str,
    pub exit: String,
    /// Last tick the controller had reported before the failure.
    pub after_tick: Option<u64>,
    /// Tick of the checkpoint handed to a restarted controller.
    pub checkpoint_tick: Option<u64>,
    /// From noticing the failure to the new instance being ready.
    pub restart_ms: f64,
}

/// The line printed each second while the run goes on.
pub fn progress_line(status: &samples::Status, ticks: u64, period: f64, restarts: usize) -> String {
    let [e1, e2, e3] = status.e;
    format!(
        "[{:6.2} s] tick {:>5}/{ticks}  e = ({e1:+.4}, {e2:+.4}, {e3:+.4})  v = {:+.3} w = {:+.3}  mean diag(P) = {:.4}  restarts {restarts}",
        status.tick as f64 * period,
        status.tick,
        status.v,
        status.w,
        status.p_mean_diag
    )
}

/// Adds each process's peak RSS, its RSS at the first and last report, and the restarts to the
/// logger's summary.json; returns the summary (None when the logger wrote none).
pub fn add_supervisor_fields(
    out: &Path,
    set: &ProcessSet,
    restarts: &[Restart],
) -> Result<Option<serde_json::Value>, Failure> {
    let path = out.join(run_folder::SUMMARY_FILE);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(None);
    };
    let mut summary: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| Failure::runtime(format!("{}: {e}", path.display())))?;
    let rss: serde_json::Map<String, serde_json::Value> = set
        .slots
        .iter()
        .map(|s| (s.name.to_string(), s.peak_rss_kib.into()))
        .collect();
    summary["peak_rss_kib"] = rss.into();
    let samples: serde_json::Map<String, serde_json::Value> = set
        .slots
        .iter()
        .map(|s| {
            (
                s.name.to_string(),
                serde_json::json!({ "first": s.rss_first_kib, "last": s.rss_last_kib }),
            )
        })
        .collect();
    summary["rss_kib"] = samples.into();
    summary["restarts"] =
        serde_json::to_value(restarts).map_err(|e| Failure::runtime(e.to_string()))?;
    run_folder::write_summary(out, &summary)?;
    Ok(Some(summary))
}

/// The few lines printed at the end of a completed run.
pub fn print_human_summary(summary: &serde_json::Value, out: &Path) {
    let num = |v: &serde_json::Value| v.as_f64().map_or("-".into(), |x| format!("{x:.4}"));
    let triple = |v: &serde_json::Value| match v.as_array() {
        Some(a) => format!("[{}]", a.iter().map(num).collect::<Vec<_>>().join(", ")),
        None => "-".into(),
    };
    let verdict = if let Some(t) = summary["diverged_at_s"].as_f64() {
        format!("DIVERGED at {t:.2} s")
    } else if summary["bounded"].as_bool() == Some(true) {
        "bounded".into()
    } else {
        "not bounded".into()
    };
    crate::say!(
        "{} seed {}: {verdict}; run {} ({}/{} ticks)",
        summary["controller"].as_str().unwrap_or("?"),
        summary["seed"],
        summary["run_state"].as_str().unwrap_or("?"),
        summary["ticks"],
        summary["ticks_planned"]
    );
    crate::say!(
        "rms e before change {}, after {}",
        triple(&summary["rms_e_before_change"]),
        triple(&summary["rms_e_after_change"])
    );
    let latency = &summary["latency_us"];
    crate::say!(
        "deadline misses {}; pose->command latency p50 {} us, p99 {} us, max {} us",
        summary["deadline_misses"],
        num(&latency["p50"]),
        num(&latency["p99"]),
        num(&latency["max"])
    );
    crate::say!("run folder: {}", out.display());
}
