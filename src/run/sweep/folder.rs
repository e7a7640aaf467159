//! A sweep folder on disk: `sweep.toml` (the study), `sweep.csv` streamed one row per run in
//! study order, the kept run folders, and at the end `sweep.png`. Written so that a crash
//! loses at most the runs in flight: each row is one write of a whole line, each kept folder is
//! written under a temporary name and renamed when complete.

use std::fs::File;
use std::io::{self, BufRead, BufReader, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use super::parallel::for_each_ordered;
use super::plan::{Keep, Plan, RunId};
use super::report::Report;
use crate::run::figure::{self, GridSeries, GridSpread, GridStat, SeedSpread};
use crate::run::run_folder::{
    self, FolderError, Open, OutFolder, STUDY_FILE, SWEEP_FIGURE_FILE, SWEEP_FILE, SWEEP_HEADER,
};
use crate::run::sim;
use crate::run::summary::Summary;

/// Why a sweep did not run: a request that cannot be done as asked (exit 2), or I/O.
#[derive(Debug)]
pub enum SweepError {
    Refused(String),
    Io(io::Error),
}

impl From<io::Error> for SweepError {
    fn from(e: io::Error) -> Self {
        SweepError::Io(e)
    }
}

impl From<FolderError> for SweepError {
    fn from(e: FolderError) -> Self {
        match e {
            FolderError::Refused(message) => SweepError::Refused(message),
            FolderError::Io(e) => SweepError::Io(e),
        }
    }
}

impl std::fmt::Display for SweepError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SweepError::Refused(message) => write!(f, "{message}"),
            SweepError::Io(e) => write!(f, "{e}"),
        }
    }
}

pub(super) fn with_path(path: &Path, e: io::Error) -> io::Error {
    io::Error::new(e.kind(), format!("{}: {e}", path.display()))
}

/// The header of this plan's `sweep.csv`: the summary's columns, then one per swept field.
pub fn header(plan: &Plan) -> String {
    let fields = plan.axes.iter().map(|a| format!(",{}", a.field));
    SWEEP_HEADER.to_string() + &fields.collect::<String>()
}

fn row(plan: &Plan, run: RunId, summary: &Summary) -> String {
    let values = plan.points[run.point].values.iter();
    let mut line =
        run_folder::sweep_row(summary) + &values.map(|v| format!(",{v}")).collect::<String>();
    line.push('\n');
    line
}

/// Bytes of a kept run folder of `ticks` ticks (trace, weights, MCAP log, figure; measured on
/// the paper's scenario: about 1.9 MB for 2500 ticks).
fn folder_bytes(ticks: u64) -> u64 {
    ticks * 680 + 240_000
}

/// Bytes of one `sweep.csv` row (summary columns plus the swept values).
fn row_bytes(plan: &Plan) -> u64 {
    330 + plan
        .axes
        .iter()
        .map(|a| {
            a.values
                .iter()
                .map(|v| v.len() as u64 + 1)
                .max()
                .unwrap_or(0)
        })
        .sum::<u64>()
}

/// What a sweep of `runs` more runs will write, by an estimate from measured sizes.
pub struct SizeEstimate {
    pub rows_bytes: u64,
    pub folders: u64,
    pub folder_bytes: u64,
}

impl SizeEstimate {
    pub fn new(plan: &Plan, runs: u64) -> SizeEstimate {
        let folders = match plan.keep {
            Keep::All => runs,
            Keep::Count(n) => n.min(runs),
        };
        let ticks = plan
            .points
            .iter()
            .map(|p| p.scenario.ticks())
            .max()
            .unwrap_or(0);
        SizeEstimate {
            rows_bytes: runs.saturating_mul(row_bytes(plan)),
            folders,
            folder_bytes: folder_bytes(ticks),
        }
    }

    pub fn total(&self) -> u64 {
        const FIGURE: u64 = 400_000;
        self.folders
            .saturating_mul(self.folder_bytes)
            .saturating_add(self.rows_bytes)
            .saturating_add(FIGURE)
    }
}

/// `1.9 GB`: a byte count for a person.
pub fn human_bytes(bytes: u64) -> String {
    let units = ["B", "kB", "MB", "GB", "TB", "PB", "EB"];
    let mut value = bytes as f64;
    let mut unit = 0;
    while value >= 1000.0 && unit + 1 < units.len() {
        value /= 1000.0;
        unit += 1;
    }
    if unit == 0 {
        format!("{bytes} B")
    } else {
        format!("{value:.1} {}", units[unit])
    }
}

/// Bytes free to this user on the file system that holds `dir` (or its nearest existing parent).
pub fn free_bytes(dir: &Path) -> io::Result<u64> {
    use std::os::unix::ffi::OsStrExt;
    let absolute = std::path::absolute(dir)?;
    let existing = absolute
        .ancestors()
        .find(|p| p.exists())
        .unwrap_or(Path::new("/"));
    let path = std::ffi::CString::new(existing.as_os_str().as_bytes())
        .map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e))?;
    let mut stat: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `path` is a NUL-terminated string and `stat` a writable statvfs.
    if unsafe { libc::statvfs(path.as_ptr(), &mut stat) } != 0 {
        return Err(with_path(existing, io::Error::last_os_error()));
    }
    Ok((stat.f_bavail as u64).saturating_mul(stat.f_frsize as u64))
}

/// Refuses a sweep whose estimated output would not fit on the disk.
pub(super) fn check_space(plan: &Plan, dir: &Path, runs: u64) -> Result<(), SweepError> {
    let estimate = SizeEstimate::new(plan, runs);
    let free = free_bytes(dir)?;
    if estimate.total() <= free {
        return Ok(());
    }
    let folders = match plan.keep {
        Keep::All => format!("{} run folders (--keep-all)", estimate.folders),
        Keep::Count(_) => format!("{} kept run folders", estimate.folders),
    };
    Err(SweepError::Refused(format!(
        "{}: this sweep would write about {} ({runs} rows of sweep.csv, {}, plus {folders} of \
         about {} each) but only {} are free there; keep fewer run folders (--keep N), run a \
         share of it (--shard I/N) or choose another --out",
        dir.display(),
        human_bytes(estimate.total()),
        human_bytes(estimate.rows_bytes),
        human_bytes(estimate.folder_bytes),
        human_bytes(free),
    )))
}

pub(super) fn study_text(plan: &Plan) -> io::Result<String> {
    let text = toml::to_string(&plan.study_file()).map_err(io::Error::other)?;
    Ok(format!(
        "# The study of this sweep folder: `sim ... --resume` checks it, `sim merge` reads it.\n{text}"
    ))
}

/// `: it has `LINE`, this command `LINE``: where a folder's study differs from this one's.
pub(super) fn first_difference(existing: &str, study: &str) -> String {
    existing
        .lines()
        .zip(study.lines())
        .find(|(a, b)| a != b)
        .map_or(String::new(), |(a, b)| {
            format!(": it has `{a}`, this command `{b}`")
        })
}

/// Reopens `sweep.csv` after its last complete row; returns it and the rows already there.
fn resume_csv(path: &Path, header: &str) -> Result<(File, u64), SweepError> {
    let mut file = run_folder::open_file(path, Open::Continue)?;
    let mut reader = BufReader::new(&file);
    let mut line = Vec::new();
    let (mut end, mut rows) = (0u64, 0u64);
    loop {
        line.clear();
        let n = reader.read_until(b'\n', &mut line)?;
        if n == 0 || line.last() != Some(&b'\n') {
            break;
        }
        if end == 0 && line != format!("{header}\n").as_bytes() {
            return Err(SweepError::Refused(format!(
                "{}: its header is not this study's",
                path.display()
            )));
        }
        rows += u64::from(end > 0);
        end += n as u64;
    }
    drop(reader);
    if end == 0 {
        file.set_len(0)?;
        file.write_all(format!("{header}\n").as_bytes())?;
    } else {
        file.set_len(end)?;
    }
    file.seek(SeekFrom::End(0))?;
    Ok((file, rows))
}

/// A sweep folder ready to take rows: `sweep.csv` open after the rows already written.
pub struct Opened {
    pub dir: PathBuf,
    pub csv: File,
    pub done: u64,
}

/// Creates the sweep folder (see [`OutFolder::claim`]), or with `resume` reopens the sweep
/// folder `--out` holds, after checking that the output fits on the disk and, when resuming,
/// that the folder holds this very study.
pub fn open(plan: &Plan, out: &OutFolder, resume: bool) -> Result<Opened, SweepError> {
    let dir = out.path();
    let (study_path, csv_path) = (dir.join(STUDY_FILE), dir.join(SWEEP_FILE));
    let study = study_text(plan)?;
    let holds_a_sweep = matches!(out, OutFolder::Given { replace: false, .. })
        && std::fs::symlink_metadata(&study_path).is_ok();
    if holds_a_sweep {
        if !resume {
            return Err(SweepError::Refused(format!(
                "--out {} already holds a sweep ({STUDY_FILE}): --resume continues it, --replace \
                 removes it first; or choose another --out",
                dir.display()
            )));
        }
        let existing =
            std::fs::read_to_string(&study_path).map_err(|e| with_path(&study_path, e))?;
        if existing != study {
            return Err(SweepError::Refused(format!(
                "{} holds another study{}",
                study_path.display(),
                first_difference(&existing, &study)
            )));
        }
        let (csv, done) = resume_csv(&csv_path, &header(plan))?;
        if done > plan.share() {
            return Err(SweepError::Refused(format!(
                "{}: more rows than the study has",
                csv_path.display()
            )));
        }
        check_space(plan, dir, plan.share() - done)?;
        return Ok(Opened {
            dir: dir.to_path_buf(),
            csv,
            done,
        });
    }
    check_space(plan, dir, plan.share())?;
    let dir = out.claim()?.dir;
    run_folder::write_file(&dir.join(STUDY_FILE), Open::New, &study)?;
    let csv_path = dir.join(SWEEP_FILE);
    let mut csv = run_folder::open_file(&csv_path, Open::New)?;
    csv.write_all(format!("{}\n", header(plan)).as_bytes())
        .map_err(|e| with_path(&csv_path, e))?;
    Ok(Opened { dir, csv, done: 0 })
}

/// Runs a run and writes its folder in the sweep folder (under a temporary name, renamed
/// when complete); returns its summary.
fn write_kept(plan: &Plan, dir: &Path, run: RunId) -> io::Result<Summary> {
    let scenario = &plan.points[run.point].scenario;
    let outcome = sim::run(scenario, run.seed);
    let name = plan.folder_name(run);
    let (partial, done) = (dir.join(run_folder::partial_name(&name)), dir.join(&name));
    for stale in [&partial, &done] {
        if std::fs::symlink_metadata(stale).is_ok() {
            std::fs::remove_dir_all(stale).map_err(|e| with_path(stale, e))?;
        }
    }
    run_folder::create_new_dir(&partial)?;
    run_folder::write_run(&partial, scenario, &outcome)?;
    std::fs::rename(&partial, &done).map_err(|e| with_path(&done, e))?;
    Ok(outcome.summary)
}

/// Runs this shard's runs from `opened.done` on, streaming each row to `sweep.csv` in study
/// order; the first runs (and with `--keep-all` every run) also write their folder. `progress`
/// is called after each row.
pub fn run_share(
    plan: &Plan,
    opened: Opened,
    threads: usize,
    progress: impl Fn(),
) -> Result<(), SweepError> {
    let Opened { dir, mut csv, done } = opened;
    let dir = dir.as_path();
    let work = |j: u64| -> io::Result<String> {
        let run = plan.shard_run(j);
        let summary = if plan.kept_first(run) {
            write_kept(plan, dir, run)?
        } else {
            sim::summarize(&plan.points[run.point].scenario, run.seed)
        };
        Ok(row(plan, run, &summary))
    };
    let csv_path = dir.join(SWEEP_FILE);
    for_each_ordered(done..plan.share(), threads, work, |_, line| {
        csv.write_all(line?.as_bytes())
            .map_err(|e| with_path(&csv_path, e))?;
        progress();
        Ok::<(), io::Error>(())
    })?;
    Ok(())
}

/// The runs whose folders a finished sweep keeps: the first ones of this share, then the worst.
pub fn kept_runs(plan: &Plan, report: &Report) -> Vec<RunId> {
    let first = match plan.keep {
        Keep::All => (0..plan.share())
            .map(|j| plan.shard_run(j))
            .collect::<Vec<_>>(),
        Keep::Count(_) => {
            let points = plan.points.len() as u64;
            (0..plan.keep.first_count().min(plan.total()))
                .map(|rank| (rank / points) + (rank % points) * plan.seed_count())
                .filter(|&i| i < plan.total() && i % plan.shard.count == plan.shard.index)
                .map(|i| plan.run(i))
                .collect()
        }
    };
    first
        .into_iter()
        .chain(report.worst.iter().copied())
        .collect()
}

/// Ends a sweep whose rows are all in `sweep.csv`: reads it back, writes the kept folders that
/// are not there yet (the worst runs are known only now) and, last, `sweep.png`: a sweep folder
/// that has it is finished.
pub fn finish(plan: &Plan, dir: &Path, threads: usize) -> Result<Report, SweepError> {
    let report = Report::read(plan, &dir.join(SWEEP_FILE))?;
    let missing: Vec<RunId> = kept_runs(plan, &report)
        .into_iter()
        .filter(|run| !dir.join(plan.folder_name(*run)).exists())
        .collect();
    let write = |k: u64| write_kept(plan, dir, missing[k as usize]).map(drop);
    for_each_ordered(0..missing.len() as u64, threads, write, |_, done| done)?;
    // Under a temporary name, renamed when complete: a folder with `sweep.png` is finished.
    let (partial, figure) = (
        dir.join(run_folder::partial_name(SWEEP_FIGURE_FILE)),
        dir.join(SWEEP_FIGURE_FILE),
    );
    write_figure(plan, &report, &partial)?;
    std::fs::rename(&partial, &figure).map_err(|e| with_path(&figure, e))?;
    Ok(report)
}

fn write_figure(plan: &Plan, report: &Report, path: &Path) -> io::Result<()> {
    if plan.axes.is_empty() {
        let group = &report.groups[0];
        let scenario = &plan.points[0].scenario;
        let change = scenario.first_change_tick();
        let spread = SeedSpread {
            controller: &group.controller,
            runs: group.runs,
            bounded: group.bounded,
            diverged: group.diverged,
            change_at_s: change.map(|k| k as f64 * scenario.timing.period_s),
            points: &report.seed_points,
            drawn_every: report.drawn_every,
        };
        return figure::write_sweep_figure(path, &spread);
    }
    // The x axis: the last swept field whose values are all numbers (else the point number).
    let numeric = |values: &[String]| values.iter().all(|v| v.parse::<f64>().is_ok());
    let x_axis = plan.axes.iter().rposition(|a| numeric(&a.values));
    let mut series: Vec<GridSeries> = Vec::new();
    for (p, (point, group)) in plan.points.iter().zip(&report.groups).enumerate() {
        let others = plan.axes.iter().zip(&point.values).enumerate();
        let label: Vec<String> = others
            .filter(|(i, _)| Some(*i) != x_axis)
            .map(|(_, (a, v))| format!("{}={v}", a.field))
            .collect();
        let label = label.join(", ");
        let x = x_axis.map_or(p as f64, |i| point.values[i].parse().unwrap_or(f64::NAN));
        let stat = GridStat {
            x,
            runs: group.runs,
            bounded: group.bounded,
            diverged: group.diverged,
            median_diverged_at_s: group.diverged_at.get(),
            median_rms_after: [0, 1, 2].map(|i| group.rms_after[i].get()),
        };
        match series.iter_mut().find(|s| s.label == label) {
            Some(s) => s.points.push(stat),
            None => series.push(GridSeries {
                label,
                points: vec![stat],
            }),
        }
    }
    let spread = GridSpread {
        x_field: x_axis.map_or("grid point", |i| &plan.axes[i].field),
        points: plan.points.len(),
        seeds: plan.seed_count(),
        series: &series,
    };
    figure::write_grid_figure(path, &spread)
}
