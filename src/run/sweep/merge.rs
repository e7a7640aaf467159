//! `sim merge`: the shard folders of one study combined into exactly the folder one machine
//! would have written. The merged folder is built aside, under a hidden name next to `--out`,
//! and put in place only when complete: a merge that is refused (a shard not finished yet,
//! shards of different studies) leaves nothing behind, and a rerun replaces a merged folder of
//! the same study. Anything else at `--out` is refused and left untouched.

use std::fs::File;
use std::io::{self, BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use super::folder::{
    SweepError, check_space, finish, first_difference, header, study_text, with_path,
};
use super::plan::{Plan, Shard, StudyFile, read_study};
use super::report::Report;
use crate::run::run_folder::{self, Open, STUDY_FILE, SWEEP_FILE};

/// A merged sweep folder, in place: the whole study and its report.
pub struct Merged {
    pub plan: Plan,
    pub report: Report,
}

fn refuse(message: String) -> SweepError {
    SweepError::Refused(message)
}

/// Merges the shard folders into `out` (finishing it on `threads` threads: the kept folders
/// and `sweep.png`).
pub fn merge(shards: &[PathBuf], out: &Path, threads: usize) -> Result<Merged, SweepError> {
    let studies = shard_studies(shards)?;
    let plan = whole_plan(shards, &studies)?;
    let study = study_text(&plan)?;
    check_out(out, &study)?;
    let staging = beside(out, "merging")?;
    remove_if_there(&staging)?;
    check_space(&plan, &staging, plan.total())?;
    let built = write_rows(shards, &studies, &plan, &study, &staging)
        .and_then(|()| finish(&plan, &staging, threads));
    let report = match built {
        Ok(report) => report,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&staging);
            return Err(e);
        }
    };
    put_in_place(&staging, out)?;
    Ok(Merged { plan, report })
}

fn shard_studies(shards: &[PathBuf]) -> Result<Vec<StudyFile>, SweepError> {
    shards
        .iter()
        .map(|dir| {
            read_study(&dir.join(STUDY_FILE))
                .map_err(|e| refuse(format!("{} is not a sweep folder: {e}", dir.display())))
        })
        .collect()
}

fn whole(study: &StudyFile) -> StudyFile {
    StudyFile {
        shard: None,
        ..study.clone()
    }
}

fn shard_of(study: &StudyFile) -> Result<Shard, SweepError> {
    study
        .shard
        .as_deref()
        .map_or(Ok(Shard::WHOLE), Shard::parse)
        .map_err(|e| refuse(e.to_string()))
}

/// The study the shards are of, after checking that they are its N shards, each once.
fn whole_plan(shards: &[PathBuf], studies: &[StudyFile]) -> Result<Plan, SweepError> {
    let Some(first) = studies.first() else {
        return Err(refuse("no shard folder given".into()));
    };
    let count = shards.len() as u64;
    let mut seen = vec![false; shards.len()];
    for (dir, study) in shards.iter().zip(studies) {
        if whole(study) != whole(first) {
            return Err(refuse(format!(
                "{} is a shard of another study than {}",
                dir.display(),
                shards[0].display()
            )));
        }
        match shard_of(study) {
            Ok(s) if s.count == count && !seen[s.index as usize] => seen[s.index as usize] = true,
            _ => {
                return Err(refuse(format!(
                    "{}: shard {} does not fit: a study in {count} shards needs the folders of \
                     shards 0/{count} to {}/{count}, each once",
                    dir.display(),
                    study.shard.as_deref().unwrap_or("(none)"),
                    count - 1
                )));
            }
        }
    }
    let study_path = shards[0].join(STUDY_FILE);
    Plan::from_study(&whole(first), &study_path).map_err(|e| refuse(e.to_string()))
}

/// `--out` may be absent, an empty folder, or a merged folder of this very study (replaced).
fn check_out(out: &Path, study: &str) -> Result<(), SweepError> {
    if !out.exists() {
        return Ok(());
    }
    let study_path = out.join(STUDY_FILE);
    if study_path.exists() {
        let existing =
            std::fs::read_to_string(&study_path).map_err(|e| with_path(&study_path, e))?;
        if existing == study {
            return Ok(());
        }
        return Err(refuse(format!(
            "{} already holds another sweep{}; choose another --out",
            out.display(),
            first_difference(&existing, study)
        )));
    }
    let empty = out.is_dir()
        && std::fs::read_dir(out)
            .map_err(|e| with_path(out, e))?
            .next()
            .is_none();
    if empty {
        return Ok(());
    }
    Err(refuse(format!(
        "{} exists and is not a sweep folder; choose another --out",
        out.display()
    )))
}

/// `DIR/.NAME.TAG` for `--out DIR/NAME`: on the same file system, so that a rename moves it.
fn beside(out: &Path, tag: &str) -> Result<PathBuf, SweepError> {
    let absolute = std::path::absolute(out)?;
    match (absolute.parent(), absolute.file_name()) {
        (Some(parent), Some(name)) => Ok(parent.join(format!(".{}.{tag}", name.to_string_lossy()))),
        _ => Err(refuse(format!(
            "--out {}: not a folder a merge can write",
            out.display()
        ))),
    }
}

fn remove_if_there(dir: &Path) -> io::Result<()> {
    match std::fs::remove_dir_all(dir) {
        Err(e) if e.kind() != io::ErrorKind::NotFound => Err(with_path(dir, e)),
        _ => Ok(()),
    }
}

/// `sweep.toml` of the whole study and `sweep.csv` with every row in study order: row j of
/// shard I is run I + j N, so the shards' rows are taken round robin.
fn write_rows(
    shards: &[PathBuf],
    studies: &[StudyFile],
    plan: &Plan,
    study: &str,
    dir: &Path,
) -> Result<(), SweepError> {
    let header = header(plan);
    let mut readers = Vec::new();
    for (shard, study) in shards.iter().zip(studies) {
        let path = shard.join(SWEEP_FILE);
        let file = File::open(&path).map_err(|e| with_path(&path, e))?;
        let mut lines = BufReader::new(file).lines();
        if lines.next().transpose()?.as_deref() != Some(header.as_str()) {
            return Err(refuse(format!(
                "{}: its header is not this study's",
                path.display()
            )));
        }
        readers.push((shard_of(study)?.index, path, lines));
    }
    readers.sort_by_key(|r| r.0);
    run_folder::create_new_dir(dir)?;
    run_folder::write_file(&dir.join(STUDY_FILE), Open::New, study)?;
    let csv_path = dir.join(SWEEP_FILE);
    let mut csv = BufWriter::new(run_folder::open_file(&csv_path, Open::New)?);
    writeln!(csv, "{header}")?;
    let count = shards.len() as u64;
    for i in 0..plan.total() {
        let (_, path, lines) = &mut readers[(i % count) as usize];
        let Some(line) = lines.next().transpose()? else {
            return Err(refuse(format!(
                "{}: the shard is not finished (run it again with --resume)",
                path.display()
            )));
        };
        writeln!(csv, "{line}")?;
    }
    for (_, path, lines) in &mut readers {
        if lines.next().is_some() {
            return Err(refuse(format!(
                "{}: more rows than the study has",
                path.display()
            )));
        }
    }
    csv.flush()?;
    Ok(())
}

/// Renames the complete merged folder to `out`, moving a previous one aside first and removing
/// it after.
fn put_in_place(staging: &Path, out: &Path) -> Result<(), SweepError> {
    if !out.exists() {
        return std::fs::rename(staging, out).map_err(|e| with_path(out, e).into());
    }
    let previous = beside(out, "replaced")?;
    remove_if_there(&previous)?;
    std::fs::rename(out, &previous).map_err(|e| with_path(out, e))?;
    std::fs::rename(staging, out).map_err(|e| with_path(out, e))?;
    remove_if_there(&previous)?;
    Ok(())
}
