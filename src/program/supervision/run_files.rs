//! What a run leaves on the machine, and clearing it: the iceoryx2 files of its name (stale ones
//! before it starts, its own once it has ended) and the run folder of a set that never started.

use std::path::Path;
use std::time::{Duration, Instant};

use crate::process::bus::{self, RunName};
use crate::process::cli::Failure;
use crate::run::run_folder;

/// At the end, how long attached monitors get to leave before the run's files are removed.
const MONITOR_GRACE: Duration = Duration::from_millis(1500);

/// "plant (pid 12), logger (pid 13)".
fn describe_nodes(nodes: &[(String, u32)]) -> String {
    let named: Vec<String> = nodes
        .iter()
        .map(|(name, pid)| format!("{name} (pid {pid})"))
        .collect();
    named.join(", ")
}

/// Refuses a run name whose processes are running; clears what a killed earlier run of this
/// name left. Only the run's own processes count: a tool or a script that attached early does
/// not, and files are removed wholesale only when no program at all is attached (another one's
/// files stay its own).
pub fn claim_run(run: &RunName) -> Result<(), Failure> {
    let running = bus::run_process_nodes(run)?;
    if !running.is_empty() {
        return Err(Failure::runtime(format!(
            "run `{run}` is already running: {}; pick another --run",
            describe_nodes(&running)
        )));
    }
    if let Some(first) = bus::foreign_run_files(run)?.first() {
        return Err(Failure::runtime(first.error()));
    }
    let mut stale = bus::cleanup_dead_nodes(run)?;
    if bus::alive_nodes(run)?.is_empty() {
        stale += bus::remove_run_files(run)?;
    }
    if stale > 0 {
        eprintln!("supervisor: removed {stale} stale resource(s) of an earlier run `{run}`");
    }
    Ok(())
}

/// Monitors leave by themselves once the run has ended; give them a moment before the run's
/// files are removed from under them.
fn wait_for_monitors_to_leave(run: &RunName) {
    let started = Instant::now();
    while started.elapsed() < MONITOR_GRACE
        && bus::alive_nodes(run).is_ok_and(|nodes| !nodes.is_empty())
    {
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Once the supervisor's own ports are closed: lets attached monitors leave, then removes the
/// run's files, unless someone is still attached (then the files are theirs: iceoryx2 removes the
/// services when the last of them leaves).
pub fn release_run(run: &RunName) -> Result<(), Failure> {
    wait_for_monitors_to_leave(run);
    let _ = bus::cleanup_dead_nodes(run);
    let still_attached = bus::alive_nodes(run)?;
    if still_attached.is_empty() {
        bus::remove_run_files(run)?;
        for file in bus::foreign_run_files(run)? {
            eprintln!("supervisor: left {} (not yours)", file.error());
        }
    } else {
        eprintln!(
            "supervisor: {} still attached to run `{run}`; leaving its files to them",
            describe_nodes(&still_attached)
        );
    }
    Ok(())
}

/// What a set that could not start wrote of its run folder, removed: the whole folder when this
/// supervisor created it, else the run's files in it (the folder and anything else stay).
pub fn discard_run_folder(out: &Path, created: bool) {
    let _ = match created {
        true => std::fs::remove_dir_all(out),
        false => run_folder::remove_run_files(out),
    };
}
