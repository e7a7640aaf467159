//! What the supervisor can be given to run beside its watch of the set: started with the set,
//! stepped on every turn of the watch loop while the run goes, stopped with the set, and asked
//! for its verdict once `summary.json` is written. The chaos soak ([`super::soak`]) is one; the
//! supervisor itself knows nothing of what a watcher does.

use std::path::Path;
use std::time::Duration;

use iceoryx2::prelude::{Node, ipc};

use super::process_set::ProcessSet;
use super::report::Restart;
use crate::config::SupervisionConfig;
use crate::process::bus::{BusError, RunName};
use crate::process::cli::Failure;

/// The run a watcher is started on.
pub struct WatchedRun<'a> {
    pub run: &'a RunName,
    /// The supervisor's node, for subscriptions of the watcher's own.
    pub node: &'a Node<ipc::Service>,
    /// How long the run lasts from now.
    pub length: Duration,
}

/// The ended run a watcher judges.
pub struct EndedRun<'a> {
    /// The run folder, its `summary.json` written.
    pub out: &'a Path,
    pub summary: &'a serde_json::Value,
    pub restarts: &'a [Restart],
    pub set: &'a ProcessSet,
    pub supervision: &'a SupervisionConfig,
    /// The run's files still in /dev/shm or under the transport's root after it was released.
    pub leftover_files: &'a [String],
}

/// Work the supervisor runs beside its watch of the set.
pub trait SetWatcher {
    /// The set has started.
    fn start(&mut self, run: &WatchedRun) -> Result<(), BusError>;
    /// One turn of the watch loop, while the run goes (not once its end was announced).
    fn step(&mut self, set: &ProcessSet) -> Result<(), BusError>;
    /// The run has ended: leave nothing of the watcher's own running, before the set is
    /// stopped and the run's files released.
    fn stop(&mut self);
    /// Its verdict on the ended run: a failure makes the supervisor's exit a failure.
    fn verdict(&self, ended: &EndedRun) -> Result<(), Failure>;
}
