//! Room for a run, checked before it starts and before a process is restarted: shared memory,
//! where a process that cannot get a page dies of SIGBUS with no message of its own, and the run
//! folder's disk. And a little room kept back in the folder, so that even a disk that fills up
//! mid-run still takes the run's `summary.json`.

use std::io;
use std::path::{Path, PathBuf};

use crate::process::bus::SHARED_MEMORY_DIR;
use crate::run::run_folder;
use crate::run::sweep::folder::{free_bytes, human_bytes};

/// Shared memory a whole run takes, with room to spare: its eight publisher segments and their
/// management files come to about 15 MB.
pub const SHARED_MEMORY_FOR_A_RUN: u64 = 64 << 20;
/// Shared memory one restarted process needs (a controller's segments: about 6 MB).
pub const SHARED_MEMORY_FOR_A_PROCESS: u64 = 16 << 20;
/// A run folder's bytes per tick (trace, weights, MCAP: about 860 measured) and beyond them
/// (figure, summary, scenario).
const FOLDER_BYTES_PER_TICK: u64 = 1024;
const FOLDER_BYTES_FIXED: u64 = 1 << 20;
/// What the run folder keeps back for the end: a summary is a few kB.
const RESERVE_BYTES: usize = 256 << 10;

/// Refuses when `dir` has less than `needed` bytes free: `why` says what for.
fn require(dir: &Path, needed: u64, why: &str, advice: &str) -> Result<(), String> {
    let free = free_bytes(dir).map_err(|e| e.to_string())?;
    if free >= needed {
        return Ok(());
    }
    Err(format!(
        "{}: only {} free, {why} needs about {}; {advice}",
        dir.display(),
        human_bytes(free),
        human_bytes(needed)
    ))
}

/// Before a run starts: shared memory for its processes, and the folder `out` for `ticks` rows.
pub fn check_start(out: &Path, ticks: u64) -> Result<(), String> {
    require(
        Path::new(SHARED_MEMORY_DIR),
        SHARED_MEMORY_FOR_A_RUN,
        "a run's shared memory (its processes would die of SIGBUS)",
        "free some (df -h /dev/shm; ls -la /dev/shm)",
    )?;
    require(
        out,
        FOLDER_BYTES_FIXED + ticks.saturating_mul(FOLDER_BYTES_PER_TICK),
        &format!("the run folder of {ticks} ticks"),
        "choose another --out or a shorter --duration",
    )
}

/// Before a process of the run is restarted.
pub fn check_restart(role: &str) -> Result<(), String> {
    require(
        Path::new(SHARED_MEMORY_DIR),
        SHARED_MEMORY_FOR_A_PROCESS,
        &format!("a restarted {role} (it would die of SIGBUS)"),
        "free some (df -h /dev/shm), then start the run again",
    )
}

/// Room kept back in a run folder until the run's summary is due (whoever writes the summary
/// first gives it back, see `run_folder::write_summary`).
pub struct SummaryReserve {
    out: PathBuf,
}

impl SummaryReserve {
    /// Writes the reserve into `out` (created already).
    pub fn hold(out: &Path) -> io::Result<SummaryReserve> {
        let path = out.join(run_folder::SUMMARY_RESERVE_FILE);
        let zeros = "\0".repeat(RESERVE_BYTES);
        run_folder::write_file(&path, run_folder::Open::New, &zeros)?;
        Ok(SummaryReserve {
            out: out.to_path_buf(),
        })
    }

    /// Gives the room back, for the summary to take.
    pub fn release(self) {
        run_folder::release_summary_reserve(&self.out);
    }
}
