//! The run folder every experiment writes: `trace.csv`, `summary.json`, `scenario.toml` (the
//! scenario as run, seed included), `weights.csv` (three weights over time), `figure.png` (the
//! paper's Figure 1 from this run), `run.mcap` (every sample, for Foxglove and PlotJuggler), and
//! for a sweep `sweep.csv` and `sweep.png`. Files are only ever added.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::config::Scenario;
use crate::sim::RunOutcome;
use crate::summary::Summary;
use crate::trace::TraceWriter;

pub const TRACE_FILE: &str = "trace.csv";
pub const SUMMARY_FILE: &str = "summary.json";
pub const SCENARIO_FILE: &str = "scenario.toml";
pub const SWEEP_FILE: &str = "sweep.csv";
pub const WEIGHTS_FILE: &str = "weights.csv";
pub const FIGURE_FILE: &str = "figure.png";
pub const MCAP_FILE: &str = "run.mcap";
pub const SWEEP_FIGURE_FILE: &str = "sweep.png";

/// Header of `weights.csv`: the three weights of Figure 1 (d) after each tick's update.
pub const WEIGHTS_HEADER: &str = "tick,w_f_1_1,s_f_1_1,w_g_11";

/// `runs/<UTC timestamp>-<name>`: the default folder of a run.
pub fn default_run_dir(name: &str) -> PathBuf {
    let stamp = humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string();
    let compact: String = stamp
        .chars()
        .filter(|c| c.is_ascii_alphanumeric())
        .collect();
    PathBuf::from("runs").join(format!("{compact}-{name}"))
}

fn with_path(path: &Path, e: io::Error) -> io::Error {
    io::Error::new(e.kind(), format!("{}: {e}", path.display()))
}

/// Creates the folder (and parents).
pub fn create(dir: &Path) -> io::Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| with_path(dir, e))
}

/// Opens `trace.csv` in `dir` for streaming rows.
pub fn trace_writer(dir: &Path) -> io::Result<TraceWriter<BufWriter<File>>> {
    let path = dir.join(TRACE_FILE);
    let file = File::create(&path).map_err(|e| with_path(&path, e))?;
    TraceWriter::new(BufWriter::new(file)).map_err(|e| with_path(&path, e))
}

/// Writes `summary.json` (any serialisable superset of [`Summary`]).
pub fn write_summary(dir: &Path, summary: &impl Serialize) -> io::Result<()> {
    let path = dir.join(SUMMARY_FILE);
    let mut text = serde_json::to_string_pretty(summary).map_err(io::Error::other)?;
    text.push('\n');
    std::fs::write(&path, text).map_err(|e| with_path(&path, e))
}

/// The text of `scenario.toml`: the scenario as run, with the seed actually used.
pub fn scenario_text(scenario: &Scenario, seed: u64) -> io::Result<String> {
    let mut resolved = scenario.clone();
    resolved.seed = seed;
    toml::to_string(&resolved).map_err(io::Error::other)
}

/// Writes `scenario.toml`.
pub fn write_scenario(dir: &Path, scenario: &Scenario, seed: u64) -> io::Result<()> {
    let path = dir.join(SCENARIO_FILE);
    let text = scenario_text(scenario, seed)?;
    std::fs::write(&path, text).map_err(|e| with_path(&path, e))
}

/// Opens `weights.csv` in `dir` and writes its header.
pub fn weights_writer(dir: &Path) -> io::Result<BufWriter<File>> {
    let path = dir.join(WEIGHTS_FILE);
    let mut out = BufWriter::new(File::create(&path).map_err(|e| with_path(&path, e))?);
    writeln!(out, "{WEIGHTS_HEADER}").map_err(|e| with_path(&path, e))?;
    Ok(out)
}

/// One row of `weights.csv`.
pub fn write_weights_row(out: &mut impl Write, tick: u64, weights: &[f64; 3]) -> io::Result<()> {
    writeln!(out, "{tick},{},{},{}", weights[0], weights[1], weights[2])
}

/// Writes a whole in-process run: trace, tracked weights, summary, scenario, figure and MCAP log.
pub fn write_run(dir: &Path, scenario: &Scenario, outcome: &RunOutcome) -> io::Result<()> {
    create(dir)?;
    let mut trace = trace_writer(dir)?;
    let mut weights = weights_writer(dir)?;
    for (row, tracked) in outcome.rows.iter().zip(&outcome.tracked_weights) {
        trace.write(row)?;
        write_weights_row(&mut weights, row.tick, tracked)?;
    }
    trace.flush()?;
    weights.flush()?;
    write_summary(dir, &outcome.summary)?;
    write_scenario(dir, scenario, outcome.summary.seed)?;
    crate::figure::write_figure(
        &dir.join(FIGURE_FILE),
        scenario,
        outcome.summary.seed,
        &outcome.rows,
        &outcome.tracked_weights,
    )?;
    crate::mcap_log::write_run(&dir.join(MCAP_FILE), scenario, outcome)
}

fn csv_option(value: Option<f64>) -> String {
    value.map_or_else(String::new, |v| v.to_string())
}

fn csv_triple(value: Option<[f64; 3]>) -> String {
    match value {
        Some([a, b, c]) => format!("{a},{b},{c}"),
        None => ",,".to_string(),
    }
}

/// Header of `sweep.csv`: the summary fields, vectors split into e1, e2, e3 columns.
pub const SWEEP_HEADER: &str = "seed,controller,ticks,completed,bounded,diverged_at_s,\
rms_e1_before_change,rms_e2_before_change,rms_e3_before_change,\
rms_e1_after_change,rms_e2_after_change,rms_e3_after_change,\
max_abs_e1_after_2s,max_abs_e2_after_2s,max_abs_e3_after_2s,\
weights_min,weights_max,p_mean_diag_first,p_mean_diag_last";

/// Writes `sweep.csv`, one row per seed.
pub fn write_sweep(dir: &Path, summaries: &[&Summary]) -> io::Result<()> {
    let path = dir.join(SWEEP_FILE);
    let mut out = BufWriter::new(File::create(&path).map_err(|e| with_path(&path, e))?);
    writeln!(out, "{SWEEP_HEADER}")?;
    for s in summaries {
        writeln!(
            out,
            "{},{},{},{},{},{},{},{},{},{},{},{},{}",
            s.seed,
            s.controller,
            s.ticks,
            s.completed,
            s.bounded,
            csv_option(s.diverged_at_s),
            csv_triple(s.rms_e_before_change),
            csv_triple(s.rms_e_after_change),
            csv_triple(s.max_abs_e_after_2s),
            csv_option(s.weights_min),
            csv_option(s.weights_max),
            csv_option(s.p_mean_diag_first),
            csv_option(s.p_mean_diag_last),
        )?;
    }
    out.flush().map_err(|e| with_path(&path, e))
}
