//! The run folder every experiment writes: `trace.csv`, `summary.json`, `scenario.toml` (the
//! scenario as run, seed included), `weights.csv` (three weights over time), `figure.png` (the
//! paper's Figure 1 from this run), `run.mcap` (every sample, for Foxglove and PlotJuggler), and
//! for a sweep `sweep.csv`, `sweep.png` and `sweep.toml` (see [`crate::run::sweep`]). Files are
//! only ever added.
//!
//! A run or a study that starts gets a folder of its own ([`OutFolder::claim`]): a new one, or
//! an empty one; a folder that holds an earlier run is refused unless `--replace` asks for its
//! files to go first. Every file of the folder is written through [`open_file`] (of
//! [`crate::run::folder_io`]), which never follows a symbolic link.

use std::fs::File;
use std::io::{self, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::config::Scenario;
pub use crate::run::folder_io::{Open, create_new_dir, open_file, write_file};
use crate::run::folder_io::{open_unnamed, with_path};
use crate::run::sim::RunOutcome;
use crate::run::summary::Summary;
use crate::run::trace::{TraceRow, TraceWriter, parse_row};

/// Where runs go without `--out`: `runs/<UTC timestamp>-<name>/`.
pub const RUNS_DIR: &str = "runs";
pub const TRACE_FILE: &str = "trace.csv";
pub const SUMMARY_FILE: &str = "summary.json";
pub const SCENARIO_FILE: &str = "scenario.toml";
pub const SWEEP_FILE: &str = "sweep.csv";
pub const WEIGHTS_FILE: &str = "weights.csv";
pub const FIGURE_FILE: &str = "figure.png";
pub const MCAP_FILE: &str = "run.mcap";
pub const SWEEP_FIGURE_FILE: &str = "sweep.png";
pub const STUDY_FILE: &str = "sweep.toml";
/// `supervisor --chaos`: the faults injected and the invariants checked.
pub const CHAOS_FILE: &str = "chaos.json";
/// Room a supervised run keeps back until its summary is due (hidden; gone once the run ends).
pub const SUMMARY_RESERVE_FILE: &str = ".summary-reserve";
/// Where the transport's own tools (the `iox2` command line) look for their configuration,
/// relative to the directory they run in: a process set's run folder holds its run's, so that
/// `cd RUNFOLDER && iox2 service list` shows that run.
pub const TOOL_CONFIG_FILE: &str = "config/iceoryx2.toml";

/// Header of `weights.csv`: the three weights of Figure 1 (d) after each tick's update.
pub const WEIGHTS_HEADER: &str = "tick,w_f_1_1,s_f_1_1,w_g_11";

/// `runs/<UTC timestamp>-<name>`: the default folder of a run.
fn default_run_dir(name: &str) -> PathBuf {
    let stamp = humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string();
    let compact: String = stamp
        .chars()
        .filter(|c| c.is_ascii_alphanumeric())
        .collect();
    PathBuf::from(RUNS_DIR).join(format!("{compact}-{name}"))
}

/// `.NAME.partial`: what is written under a temporary name in a folder, renamed when complete.
pub fn partial_name(name: &str) -> String {
    format!(".{name}.partial")
}

/// Why a run or a study was not given its folder: the folder holds something (bad input), or I/O.
#[derive(Debug, thiserror::Error)]
pub enum FolderError {
    #[error("{0}")]
    Refused(String),
    #[error(transparent)]
    Io(#[from] io::Error),
}

/// The folder a run or a study that starts now asks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum OutFolder {
    /// `--out DIR`; `replace` (`--replace`): an earlier run's or sweep's files there go first.
    Given { dir: PathBuf, replace: bool },
    /// No `--out`: a new `runs/<UTC timestamp>-<name>/`.
    Default(PathBuf),
}

/// A folder that [`OutFolder::claim`] gave a run: `created` by it, or found empty (or emptied
/// by `--replace`).
#[derive(Debug)]
pub struct Claimed {
    pub dir: PathBuf,
    pub created: bool,
}

/// How many `-N` suffixes a default folder tries when its name is taken (runs of one name that
/// started in the same second).
const DEFAULT_DIR_TRIES: u32 = 100;

impl OutFolder {
    /// `--out` and `--replace` as given; without `--out`, a run named `name` goes to
    /// `runs/<UTC timestamp>-<name>/`.
    pub fn new(out: Option<PathBuf>, replace: bool, name: &str) -> Self {
        match out {
            Some(dir) => OutFolder::Given { dir, replace },
            None => OutFolder::Default(default_run_dir(name)),
        }
    }

    /// The folder asked for (a default folder whose name is taken gets a `-N` when claimed).
    pub fn path(&self) -> &Path {
        match self {
            OutFolder::Given { dir, .. } | OutFolder::Default(dir) => dir,
        }
    }

    /// Makes the folder this run's: `--out DIR` is created when it is not there, used when it
    /// is an empty folder, refused when it holds anything (with `--replace`, an earlier run's or
    /// sweep's files are removed first; anything else is still refused). A default folder is
    /// always a new one: `runs/<stamp>-<name>-2/` (`-3`, ...) when that second's name is taken.
    pub fn claim(&self) -> Result<Claimed, FolderError> {
        let (dir, replace) = match self {
            OutFolder::Given { dir, replace } => (dir, *replace),
            OutFolder::Default(dir) => return claim_default(dir),
        };
        match create_new_dir(dir) {
            Ok(()) => {
                return Ok(Claimed {
                    dir: dir.clone(),
                    created: true,
                });
            }
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {}
            Err(e) => return Err(e.into()),
        }
        if !dir.is_dir() {
            return Err(FolderError::Refused(format!(
                "--out {}: exists and is not a folder; choose another --out",
                dir.display()
            )));
        }
        let held = Contents::of(dir)?;
        if !held.others.is_empty() {
            return Err(FolderError::Refused(format!(
                "--out {} is not empty: it holds {}, and a run is written only into a new or \
                 empty folder (--replace removes only an earlier run's or sweep's files); choose \
                 another --out",
                dir.display(),
                list(&held.others)
            )));
        }
        if !held.of_run.is_empty() && !replace {
            return Err(FolderError::Refused(format!(
                "--out {} already holds {} ({}): choose another --out, or add --replace to \
                 remove its files first",
                dir.display(),
                held.what(),
                list(&held.of_run)
            )));
        }
        held.remove(dir)?;
        Ok(Claimed {
            dir: dir.clone(),
            created: false,
        })
    }
}

fn claim_default(first: &Path) -> Result<Claimed, FolderError> {
    for n in 1..=DEFAULT_DIR_TRIES {
        let dir = match n {
            1 => first.to_path_buf(),
            n => PathBuf::from(format!("{}-{n}", first.display())),
        };
        match create_new_dir(&dir) {
            Ok(()) => return Ok(Claimed { dir, created: true }),
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e.into()),
        }
    }
    Err(FolderError::Refused(format!(
        "{} and its {} numbered variants already exist; choose a folder with --out",
        first.display(),
        DEFAULT_DIR_TRIES - 1
    )))
}

/// "a, b, c and 4 more": the first names of a folder's entries.
fn list(names: &[String]) -> String {
    const SHOWN: usize = 4;
    match names.len() {
        n if n <= SHOWN => names.join(", "),
        n => format!("{} and {} more", names[..SHOWN].join(", "), n - SHOWN),
    }
}

/// `trace.csv`, `run.2.mcap`, `checkpoint-120.json`, ...: a file of a run.
fn is_run_file(name: &str) -> bool {
    let numbered = |prefix: &str, suffix: &str| {
        name.strip_prefix(prefix)
            .and_then(|rest| rest.strip_suffix(suffix))
            .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
    };
    [
        TRACE_FILE,
        SUMMARY_FILE,
        SCENARIO_FILE,
        WEIGHTS_FILE,
        FIGURE_FILE,
        MCAP_FILE,
        SUMMARY_RESERVE_FILE,
        CHAOS_FILE,
    ]
    .contains(&name)
        || numbered("run.", ".mcap")
        || numbered("checkpoint-", ".json")
}

/// A file of a sweep folder besides its kept runs.
fn is_sweep_file(name: &str) -> bool {
    [SWEEP_FILE, STUDY_FILE, SWEEP_FIGURE_FILE].contains(&name)
        || name == partial_name(SWEEP_FIGURE_FILE)
}

/// `seed-N`, `point-P-seed-N` (see `Plan::folder_name`), or one of them `.partial`.
fn is_kept_run_name(name: &str) -> bool {
    let name = name
        .strip_prefix('.')
        .and_then(|n| n.strip_suffix(".partial"))
        .unwrap_or(name);
    let number = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    let seed = |s: &str| s.strip_prefix("seed-").is_some_and(number);
    seed(name)
        || name.strip_prefix("point-").is_some_and(|rest| {
            rest.split_once('-')
                .is_some_and(|(point, rest)| number(point) && seed(rest))
        })
}

/// What a folder holds: the entries the run folder's contract names, and anything else.
struct Contents {
    of_run: Vec<String>,
    others: Vec<String>,
}

impl Contents {
    fn of(dir: &Path) -> io::Result<Contents> {
        let mut names = Vec::new();
        for entry in std::fs::read_dir(dir).map_err(|e| with_path(dir, e))? {
            let entry = entry.map_err(|e| with_path(dir, e))?;
            let kind = entry.file_type().map_err(|e| with_path(&entry.path(), e))?;
            names.push((entry.file_name().to_string_lossy().into_owned(), kind));
        }
        // Files first: they say best what the folder is.
        names.sort_by(|a, b| (a.1.is_dir(), &a.0).cmp(&(b.1.is_dir(), &b.0)));
        let (mut of_run, mut others) = (Vec::new(), Vec::new());
        for (name, kind) in names {
            let ours = match kind.is_dir() {
                false => is_run_file(&name) || is_sweep_file(&name),
                true => Self::is_contract_folder(&dir.join(&name), &name)?,
            };
            match ours {
                true => of_run.push(name),
                false => others.push(name),
            }
        }
        Ok(Contents { of_run, others })
    }

    /// `config/` holding the run's iceoryx2 file, or a sweep's kept run folder holding only a
    /// run's files.
    fn is_contract_folder(path: &Path, name: &str) -> io::Result<bool> {
        let (config_folder, config_file) = TOOL_CONFIG_FILE
            .split_once('/')
            .expect("a file in a folder");
        if name == config_folder {
            only_files(path, |n| n == config_file)
        } else if is_kept_run_name(name) {
            only_files(path, is_run_file)
        } else {
            Ok(false)
        }
    }

    /// "a run" or "a sweep".
    fn what(&self) -> &'static str {
        match self.of_run.iter().any(|n| is_sweep_file(n)) {
            true => "a sweep",
            false => "a run",
        }
    }

    /// Removes the contract's entries from `dir` (a symbolic link goes, not what it points to).
    fn remove(&self, dir: &Path) -> io::Result<()> {
        for name in &self.of_run {
            let path = dir.join(name);
            let is_dir = std::fs::symlink_metadata(&path)
                .map_err(|e| with_path(&path, e))?
                .is_dir();
            match is_dir {
                true => std::fs::remove_dir_all(&path),
                false => std::fs::remove_file(&path),
            }
            .map_err(|e| with_path(&path, e))?;
        }
        Ok(())
    }
}

/// Whether the folder `path` holds files, and only files whose names `file` accepts.
fn only_files(path: &Path, file: impl Fn(&str) -> bool) -> io::Result<bool> {
    let mut any = false;
    for entry in std::fs::read_dir(path).map_err(|e| with_path(path, e))? {
        let entry = entry.map_err(|e| with_path(path, e))?;
        let kind = entry.file_type().map_err(|e| with_path(&entry.path(), e))?;
        if kind.is_dir() || !file(&entry.file_name().to_string_lossy()) {
            return Ok(false);
        }
        any = true;
    }
    Ok(any)
}

/// Removes what a run wrote of the folder `dir` (the entries the contract names; anything else
/// stays).
pub fn remove_run_files(dir: &Path) -> io::Result<()> {
    Contents::of(dir)?.remove(dir)
}

/// Whether `scenario` is the `scenario.toml` of the folder `dir`: the folder a supervisor made
/// for its run, given to its logger.
pub fn holds_scenario(dir: &Path, scenario: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (
        std::fs::metadata(dir.join(SCENARIO_FILE)),
        std::fs::metadata(scenario),
    ) {
        (Ok(a), Ok(b)) => (a.dev(), a.ino()) == (b.dev(), b.ino()),
        _ => false,
    }
}

/// Opens `trace.csv` in `dir` for streaming rows.
pub fn trace_writer(dir: &Path) -> io::Result<TraceWriter<BufWriter<File>>> {
    let path = dir.join(TRACE_FILE);
    let file = open_file(&path, Open::New)?;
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
    let open = |path: &Path| -> io::Result<(File, String)> {
        let mut file = open_file(path, Open::Continue)?;
        let mut text = String::new();
        file.read_to_string(&mut text)
            .map_err(|e| with_path(path, e))?;
        Ok((file, text))
    };
    let (trace_path, weights_path) = (dir.join(TRACE_FILE), dir.join(WEIGHTS_FILE));
    let (trace_file, trace_text) = open(&trace_path)?;
    let (weights_file, weights_text) = open(&weights_path)?;
    let mut rows = complete_lines(&trace_text, parse_row);
    let mut weights = complete_lines(&weights_text, parse_weights_row);
    let keep = rows.len().min(weights.len());
    rows.truncate(keep);
    weights.truncate(keep);
    let cut = |mut file: File, path: &Path, end: usize| -> io::Result<BufWriter<File>> {
        file.set_len(end as u64).map_err(|e| with_path(path, e))?;
        file.seek(SeekFrom::End(0))
            .map_err(|e| with_path(path, e))?;
        Ok(BufWriter::new(file))
    };
    let header_end = |text: &str| text.find('\n').map_or(0, |i| i + 1);
    let trace_end = rows.last().map_or(header_end(&trace_text), |r| r.1);
    let weights_end = weights.last().map_or(header_end(&weights_text), |r| r.1);
    Ok(ResumedRun {
        trace: TraceWriter::appending(cut(trace_file, &trace_path, trace_end)?),
        weights: cut(weights_file, &weights_path, weights_end)?,
        rows: rows.into_iter().map(|(row, _)| row).collect(),
        tracked_weights: weights.into_iter().map(|((_, w), _)| w).collect(),
    })
}

/// `run.mcap` (N = 0), or for a resumed logger the first free `run.N.mcap` (a killed writer's
/// file has no footer and cannot be continued): N, the folder's resumes so far with this one.
pub fn mcap_path(dir: &Path, resumed: bool) -> (u64, PathBuf) {
    let first = dir.join(MCAP_FILE);
    if !resumed || !first.exists() {
        return (0, first);
    }
    (1..)
        .map(|n| (n, dir.join(format!("run.{n}.mcap"))))
        .find(|(_, p)| !p.exists())
        .expect("a free name")
}

/// Writes `summary.json` (any serialisable superset of [`Summary`]).
pub fn write_summary(dir: &Path, summary: &impl Serialize) -> io::Result<()> {
    // The summary takes the room kept back for it, whoever writes it (the logger, or the
    // supervisor when the logger could not): a supervisor killed before its end leaves none.
    release_summary_reserve(dir);
    let path = dir.join(SUMMARY_FILE);
    let mut text = serde_json::to_string_pretty(summary).map_err(io::Error::other)?;
    text.push('\n');
    write_file(&path, Open::Replace, &text)
}

/// Removes the room a supervised run kept back in `dir` for its summary, if it is there.
pub fn release_summary_reserve(dir: &Path) {
    let _ = std::fs::remove_file(dir.join(SUMMARY_RESERVE_FILE));
}

/// Writes `scenario.toml`.
pub fn write_scenario(dir: &Path, scenario: &Scenario, seed: u64) -> io::Result<()> {
    let path = dir.join(SCENARIO_FILE);
    let text = scenario.resolved_text(seed).map_err(io::Error::other)?;
    write_file(&path, Open::Replace, &text)
}

/// Opens `weights.csv` in `dir` and writes its header.
pub fn weights_writer(dir: &Path) -> io::Result<BufWriter<File>> {
    let path = dir.join(WEIGHTS_FILE);
    let mut out = BufWriter::new(open_file(&path, Open::New)?);
    writeln!(out, "{WEIGHTS_HEADER}").map_err(|e| with_path(&path, e))?;
    Ok(out)
}

/// One row of `weights.csv`.
pub fn write_weights_row(out: &mut impl Write, tick: u64, weights: &[f64; 3]) -> io::Result<()> {
    writeln!(out, "{tick},{},{},{}", weights[0], weights[1], weights[2])
}

/// Writes a whole in-process run into the folder `dir` (new or empty): trace, tracked weights,
/// summary, scenario, figure and MCAP log.
pub fn write_run(dir: &Path, scenario: &Scenario, outcome: &RunOutcome) -> io::Result<()> {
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
    let text = serde_json::to_string(&file).map_err(|e| fail(e.to_string()))? + "\n";
    open_unnamed(&path, Open::Replace)
        .and_then(|mut out| out.write_all(text.as_bytes()))
        .map_err(|e| fail(e.to_string()))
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

#[cfg(test)]
mod tests {
    use super::*;

    fn given(dir: &Path, replace: bool) -> OutFolder {
        OutFolder::Given {
            dir: dir.to_path_buf(),
            replace,
        }
    }

    fn refusal(out: &OutFolder) -> String {
        match out.claim() {
            Err(FolderError::Refused(message)) => message,
            other => panic!("not refused: {other:?}"),
        }
    }

    /// A folder as an earlier run and sweep left it: files, a kept run and `config/`.
    fn earlier_run(dir: &Path) {
        for file in [
            TRACE_FILE,
            SUMMARY_FILE,
            "run.1.mcap",
            "checkpoint-42.json",
            SWEEP_FILE,
        ] {
            std::fs::write(dir.join(file), "old").unwrap();
        }
        std::fs::create_dir_all(dir.join("point-1-seed-3")).unwrap();
        std::fs::write(dir.join("point-1-seed-3").join(TRACE_FILE), "old").unwrap();
        std::fs::create_dir_all(dir.join("config")).unwrap();
        std::fs::write(dir.join(TOOL_CONFIG_FILE), "old").unwrap();
    }

    #[test]
    fn a_given_folder_is_created_or_used_when_empty() {
        let temp = tempfile::tempdir().unwrap();
        let new = temp.path().join("a/b");
        let claimed = given(&new, false).claim().unwrap();
        assert!(claimed.created && new.is_dir());
        let claimed = given(&new, false).claim().unwrap();
        assert!(!claimed.created, "an empty folder is used as it is");
    }

    #[test]
    fn a_folder_that_holds_a_run_is_refused_and_replace_empties_it() {
        let temp = tempfile::tempdir().unwrap();
        earlier_run(temp.path());
        let message = refusal(&given(temp.path(), false));
        assert!(
            message.contains(&temp.path().display().to_string())
                && message.contains("a sweep")
                && message.contains("--replace")
                && message.contains(SWEEP_FILE),
            "{message}"
        );
        assert!(temp.path().join(TRACE_FILE).exists(), "nothing removed");
        let claimed = given(temp.path(), true).claim().unwrap();
        assert!(!claimed.created);
        let left: Vec<_> = std::fs::read_dir(temp.path()).unwrap().collect();
        assert!(left.is_empty(), "left: {left:?}");
    }

    #[test]
    fn anything_else_in_the_folder_is_refused_even_with_replace() {
        let temp = tempfile::tempdir().unwrap();
        earlier_run(temp.path());
        std::fs::write(temp.path().join("notes.txt"), "mine").unwrap();
        // A kept run's name with something else in it is not a kept run.
        std::fs::create_dir(temp.path().join("seed-9")).unwrap();
        std::fs::write(temp.path().join("seed-9/thesis.tex"), "mine").unwrap();
        let message = refusal(&given(temp.path(), true));
        assert!(
            message.contains("notes.txt") && message.contains("seed-9"),
            "{message}"
        );
        assert!(temp.path().join(TRACE_FILE).exists(), "nothing removed");
        let file = temp.path().join("file");
        std::fs::write(&file, "").unwrap();
        assert!(refusal(&given(&file, true)).contains("not a folder"));
    }

    #[test]
    fn a_default_folder_is_always_a_new_one() {
        let temp = tempfile::tempdir().unwrap();
        let first = temp.path().join("runs/20260101T000000Z-main");
        let dirs: Vec<PathBuf> = (0..3)
            .map(|_| OutFolder::Default(first.clone()).claim().unwrap())
            .inspect(|claimed| assert!(claimed.created))
            .map(|claimed| claimed.dir)
            .collect();
        let suffixed = |n: u32| PathBuf::from(format!("{}-{n}", first.display()));
        assert_eq!(dirs, [first.clone(), suffixed(2), suffixed(3)]);
    }

    #[test]
    fn kept_run_names_are_recognised() {
        for name in ["seed-0", "point-2-seed-14", ".seed-3.partial"] {
            assert!(is_kept_run_name(name), "{name}");
        }
        for name in [
            "seed-",
            "seed-x",
            "point-seed-1",
            "point-1-seed",
            "seeds-1",
            ".seed-1",
        ] {
            assert!(!is_kept_run_name(name), "{name}");
        }
        assert!(is_run_file("run.12.mcap") && is_run_file("checkpoint-7.json"));
        assert!(!is_run_file("run..mcap") && !is_run_file("checkpoint-x.json"));
    }

    #[test]
    fn no_file_of_a_run_folder_is_written_through_a_symbolic_link() {
        let temp = tempfile::tempdir().unwrap();
        let (dir, target) = (temp.path().join("run"), temp.path().join("target"));
        std::fs::create_dir(&dir).unwrap();
        std::fs::write(&target, "tick\n").unwrap();
        for name in [TRACE_FILE, WEIGHTS_FILE, SUMMARY_FILE] {
            std::os::unix::fs::symlink(&target, dir.join(name)).unwrap();
        }
        let summary = serde_json::json!({ "ticks": 1 });
        let errors = [
            trace_writer(&dir).err(),
            weights_writer(&dir).err(),
            write_summary(&dir, &summary).err(),
            resume_run(&dir).err(),
        ];
        for error in errors {
            let message = error.expect("refused").to_string();
            assert!(
                message.contains(&dir.display().to_string()) && message.contains("symbolic link"),
                "{message}"
            );
        }
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "tick\n");
        // A dangling link too: nothing is created where it points.
        let nowhere = temp.path().join("nowhere");
        std::os::unix::fs::symlink(&nowhere, dir.join(FIGURE_FILE)).unwrap();
        assert!(write_file(&dir.join(FIGURE_FILE), Open::Replace, "x").is_err());
        assert!(!nowhere.exists());
    }
}
