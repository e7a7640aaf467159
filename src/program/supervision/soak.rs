//! The chaos soak as a [`SetWatcher`]: [`Chaos`] injects faults while the run goes,
//! [`chaos_check`] judges the ended run against the soak's invariants and writes `chaos.json`.

use super::chaos::{Chaos, ChaosOptions, Fault};
use super::chaos_check::{self, SoakEnd};
use super::process_set::ProcessSet;
use super::watcher::{EndedRun, SetWatcher, WatchedRun};
use crate::process::bus::BusError;
use crate::process::cli::Failure;
use crate::run::run_folder;

/// A soak from its options to its verdict.
pub struct ChaosSoak {
    options: ChaosOptions,
    /// Injecting, from the set's start to the run's end.
    chaos: Option<Chaos>,
    /// What was injected, once it has stopped.
    faults: Vec<Fault>,
}

impl ChaosSoak {
    pub fn new(options: ChaosOptions) -> Self {
        ChaosSoak {
            options,
            chaos: None,
            faults: Vec::new(),
        }
    }
}

impl SetWatcher for ChaosSoak {
    fn start(&mut self, run: &WatchedRun) -> Result<(), BusError> {
        self.chaos = Some(Chaos::new(self.options, run.run, run.node, run.length)?);
        Ok(())
    }

    fn step(&mut self, set: &ProcessSet) -> Result<(), BusError> {
        match self.chaos.as_mut() {
            Some(chaos) => chaos.step(set),
            None => Ok(()),
        }
    }

    fn stop(&mut self) {
        if let Some(chaos) = self.chaos.take() {
            self.faults = chaos.finish();
        }
    }

    fn verdict(&self, ended: &EndedRun) -> Result<(), Failure> {
        let end = SoakEnd {
            faults: &self.faults,
            restarts: ended.restarts,
            set: ended.set,
            supervision: ended.supervision,
            leftover_files: ended.leftover_files,
        };
        match chaos_check::report(ended.out, self.options, &end, ended.summary)? {
            None => Ok(()),
            Some(failed) => Err(Failure::runtime(format!(
                "chaos: an invariant failed ({failed}); see {}",
                ended.out.join(run_folder::CHAOS_FILE).display()
            ))),
        }
    }
}
