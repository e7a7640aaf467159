//! The run folder every experiment writes: `trace.csv`, `summary.json`, `scenario.toml` (the
//! scenario as run, seed included), `weights.csv` (three weights over time), `figure.png` (the
//! paper's Figure 1 from this run), `run.mcap` (every sample, for Foxglove and PlotJuggler), and
//! for a sweep `sweep.csv`, `sweep.png` and `sweep.toml` (see [`crate::run::sweep`]). Files are
//! only ever added.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::config::Scenario;
use crate::run::sim::RunOutcome;
use crate::run::summary::Summary;
use crate::run::trace::{TraceRow, TraceWriter, parse_row};

pub const TRACE_FILE: &str = "trace.csv";
pub const SUMMARY_FILE: &str = "summary.json";
pub const SCENARIO_FILE: &str = "scenario.toml";
pub const SWEEP_FILE: &str = "sweep.csv";
pub const WEIGHTS_FILE: &str = "weights.csv";
pub const FIGURE_FILE: &str = "figure.png";
pub const MCAP_FILE: &str = "run.mcap";
pub const SWEEP_FIGURE_FILE: &str = "sweep.png";
pub const STUDY_FILE: &str = "sweep.toml";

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

/// What a resuming logger finds in a run folder: the complete rows written so far (a killed
/// logger may leave a cut last line, which is dropped) and writers that append after them.
pub struct ResumedRun {
    pub rows: Vec<TraceRow>,
    pub tracked_weights: Vec<[f64; 3]>,
    pub trace: TraceWriter<BufWriter<File>>,
    pub weights: BufWriter<File>,
}

fn parse_weights_row(line: &str) -> Option<(u64, [f64; 3])> {
    let cells: Vec<&str> = line.split(',').collect();
    if cells.len() != 4 {
        return None;
    }
    let f = |i: usize| cells[i].parse::<f64>().ok();
    Some((cells[0].parse().ok()?, [f(1)?, f(2)?, f(3)?]))
}

/// The complete, parsing lines after the header, each with the byte offset where it ends.
fn complete_lines<T>(text: &str, parse: impl Fn(&str) -> Option<T>) -> Vec<(T, usize)> {
    let mut rows = Vec::new();
    let mut offset = match text.find('\n') {
        Some(i) => i + 1,
        None => return rows,
    };
    while let Some(len) = text[offset..].find('\n') {
        let Some(row) = parse(&text[offset..offset + len]) else {
            break;
        };
        offset += len + 1;
        rows.push((row, offset));
    }
    rows
}

/// Opens `trace.csv` and `weights.csv` of a run folder to continue them: both are cut back to
/// the last tick complete in both, then appended to.
pub fn resume_run(dir: &Path) -> io::Result<ResumedRun> {
    let (trace_path, weights_path) = (dir.join(TRACE_FILE), dir.join(WEIGHTS_FILE));
    let read = |path: &Path| std::fs::read_to_string(path).map_err(|e| with_path(path, e));
    let (trace_text, weights_text) = (read(&trace_path)?, read(&weights_path)?);
    let mut rows = complete_lines(&trace_text, parse_row);
    let mut weights = complete_lines(&weights_text, parse_weights_row);
    let keep = rows.len().min(weights.len());
    rows.truncate(keep);
    weights.truncate(keep);
    let reopen = |path: &Path, end: usize| -> io::Result<BufWriter<File>> {
        let file = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(|e| with_path(path, e))?;
        file.set_len(end as u64).map_err(|e| with_path(path, e))?;
        let mut file = file;
        std::io::Seek::seek(&mut file, std::io::SeekFrom::End(0))?;
        Ok(BufWriter::new(file))
    };
    let header_end = |text: &str| text.find('\n').map_or(0, |i| i + 1);
    let trace_end = rows.last().map_or(header_end(&trace_text), |r| r.1);
    let weights_end = weights.last().map_or(header_end(&weights_text), |r| r.1);
    Ok(ResumedRun {
        trace: TraceWriter::appending(reopen(&trace_path, trace_end)?),
        weights: reopen(&weights_path, weights_end)?,
        rows: rows.into_iter().map(|(row, _)| row).collect(),
        tracked_weights: weights.into_iter().map(|((_, w), _)| w).collect(),
    })
}

/// `run.mcap`, or for a resumed logger the first free `run.N.mcap` (a killed writer's file has
/// no footer and cannot be continued).
pub fn mcap_path(dir: &Path, resumed: bool) -> PathBuf {
    let first = dir.join(MCAP_FILE);
    if !resumed || !first.exists() {
        return first;
    }
    (1..)
        .map(|n| dir.join(format!("run.{n}.mcap")))
        .find(|p| !p.exists())
        .expect("a free name")
}

/// Writes `summary.json` (any serialisable superset of [`Summary`]).
pub fn write_summary(dir: &Path, summary: &impl Serialize) -> io::Result<()> {
    let path = dir.join(SUMMARY_FILE);
    let mut text = serde_json::to_string_pretty(summary).map_err(io::Error::other)?;
    text.push('\n');
    std::fs::write(&path, text).map_err(|e| with_path(&path, e))
}

/// Writes `scenario.toml`.
pub fn write_scenario(dir: &Path, scenario: &Scenario, seed: u64) -> io::Result<()> {
    let path = dir.join(SCENARIO_FILE);
    let text = scenario.resolved_text(seed).map_err(io::Error::other)?;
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
    crate::run::figure::write_figure(
        &dir.join(FIGURE_FILE),
        scenario,
        outcome.summary.seed,
        &outcome.rows,
        &outcome.tracked_weights,
    )?;
    crate::run::mcap_log::write_run(&dir.join(MCAP_FILE), scenario, outcome)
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

/// One row of `sweep.csv` for a run's summary (without the line end; a grid sweep appends the
/// swept fields' values).
pub fn sweep_row(s: &Summary) -> String {
    format!(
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
    )
}

/// `checkpoint-<tick>.json`: the estimator checkpoint the supervisor handed to a restarted
/// controller (its header and its state), kept so that the run can be replayed across the
/// restart (`sim replay`).
pub fn checkpoint_path(dir: &Path, tick: u64) -> PathBuf {
    dir.join(format!("checkpoint-{tick}.json"))
}

/// Why a kept checkpoint could not be written or read.
#[derive(Debug, thiserror::Error)]
#[error("{}: {reason}", path.display())]
pub struct CheckpointFileError {
    pub path: PathBuf,
    pub reason: String,
}

#[derive(Serialize, serde::Deserialize)]
struct CheckpointFile {
    tick: u64,
    stamp_ns: u64,
    v: f64,
    w: f64,
    state: Vec<f64>,
}

/// Keeps a handed-over checkpoint in the run folder (numbers in their shortest exact form).
pub fn write_checkpoint(
    dir: &Path,
    header: &crate::wire::samples::CheckpointHeader,
    state: &[f64],
) -> Result<(), CheckpointFileError> {
    let path = checkpoint_path(dir, header.tick);
    let fail = |reason: String| CheckpointFileError {
        path: path.clone(),
        reason,
    };
    if let Some(bad) = state.iter().position(|x| !x.is_finite()) {
        return Err(fail(format!("state[{bad}] is {}", state[bad])));
    }
    let file = CheckpointFile {
        tick: header.tick,
        stamp_ns: header.stamp_ns,
        v: header.v,
        w: header.w,
        state: state.to_vec(),
    };
    let text = serde_json::to_string(&file).map_err(|e| fail(e.to_string()))?;
    std::fs::write(&path, text + "\n").map_err(|e| fail(e.to_string()))
}

/// The checkpoint of `tick` kept in the run folder.
pub fn read_checkpoint(
    dir: &Path,
    tick: u64,
) -> Result<(crate::wire::samples::CheckpointHeader, Vec<f64>), CheckpointFileError> {
    let path = checkpoint_path(dir, tick);
    let fail = |reason: String| CheckpointFileError {
        path: path.clone(),
        reason,
    };
    let text = std::fs::read_to_string(&path).map_err(|e| fail(e.to_string()))?;
    let file: CheckpointFile = serde_json::from_str(&text).map_err(|e| fail(e.to_string()))?;
    if file.tick != tick {
        return Err(fail(format!("holds the checkpoint of tick {}", file.tick)));
    }
    let header = crate::wire::samples::CheckpointHeader {
        tick: file.tick,
        stamp_ns: file.stamp_ns,
        v: file.v,
        w: file.w,
    };
    Ok((header, file.state))
}
