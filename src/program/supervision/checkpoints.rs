//! The latest estimator checkpoint (weights and P), kept for a controller restart.

use std::path::{Path, PathBuf};

use iceoryx2::prelude::{Node, ipc};

use crate::process::bus::{BusError, CheckpointPublisher, CheckpointSubscriber};
use crate::process::cli::Failure;
use crate::run::run_folder;
use crate::wire::samples;

/// Keeping or handing over the controller's checkpoint failed on the bus.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CheckpointError {
    #[error("keeping the controller's checkpoints: {0}")]
    Subscribe(BusError),
    #[error("taking the controller's latest checkpoint: {0}")]
    Take(BusError),
    /// Publishing the kept checkpoint for the restarted controller.
    #[error("handing the checkpoint of tick {tick} to the restarted controller: {source}")]
    HandOver { tick: u64, source: BusError },
}

impl From<CheckpointError> for Failure {
    fn from(e: CheckpointError) -> Self {
        Failure::runtime(e)
    }
}

/// Keeps the controller's latest checkpoint; each one handed over also goes into the run folder
/// (`checkpoint-<tick>.json`), so that `sim replay` can follow the run across the restart.
pub struct CheckpointKeeper {
    run_folder: PathBuf,
    subscriber: CheckpointSubscriber,
    publisher: Option<CheckpointPublisher>,
    state: Vec<f64>,
    header: Option<samples::CheckpointHeader>,
}

impl CheckpointKeeper {
    pub fn open(node: &Node<ipc::Service>, run_folder: &Path) -> Result<Self, CheckpointError> {
        Ok(CheckpointKeeper {
            run_folder: run_folder.to_path_buf(),
            subscriber: CheckpointSubscriber::open(node).map_err(CheckpointError::Subscribe)?,
            publisher: None,
            state: Vec::new(),
            header: None,
        })
    }

    /// Takes the newest checkpoint the controller has published, if any.
    pub fn poll(&mut self) -> Result<(), CheckpointError> {
        let latest = self.subscriber.latest(&mut self.state);
        if let Some(header) = latest.map_err(CheckpointError::Take)? {
            self.header = Some(header);
        }
        Ok(())
    }

    /// Publishes the kept checkpoint (history 1), so the restarted controller finds it; returns
    /// its tick.
    pub fn hand_over(&mut self, node: &Node<ipc::Service>) -> Result<Option<u64>, CheckpointError> {
        self.poll()?;
        let Some(header) = self.header else {
            return Ok(None);
        };
        let hand_over = |source| CheckpointError::HandOver {
            tick: header.tick,
            source,
        };
        if self.publisher.is_none() {
            let publisher = CheckpointPublisher::open(node, self.state.len()).map_err(hand_over)?;
            self.publisher = Some(publisher);
        }
        if let Some(publisher) = &self.publisher {
            publisher.send(header, &self.state).map_err(hand_over)?;
        }
        // The run goes on without it: only its replay would stop at this restart.
        if let Err(e) = run_folder::write_checkpoint(&self.run_folder, &header, &self.state) {
            eprintln!("supervisor: keeping the handed-over checkpoint: {e}");
        }
        Ok(Some(header.tick))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::process::bus::{self, TestRun};

    const HEADER: samples::CheckpointHeader = samples::CheckpointHeader {
        tick: 5,
        stamp_ns: 1,
        v: 0.5,
        w: -0.25,
    };

    /// A run of its own for one test, its files removed at the end.
    fn with_run(tag: &str, test: impl FnOnce(&Node<ipc::Service>)) {
        let run = TestRun::new(tag);
        let node = bus::node(&run.0, bus::SUPERVISOR_NODE).unwrap();
        test(&node);
    }

    #[test]
    fn the_latest_checkpoint_is_handed_to_a_new_subscriber() {
        with_run("ckpt-hand", |node| {
            let folder = tempfile::tempdir().unwrap();
            let mut keeper = CheckpointKeeper::open(node, folder.path()).unwrap();
            let controller = CheckpointPublisher::open(node, 3).unwrap();
            controller.send(HEADER, &[1.0, 2.0, 3.0]).unwrap();
            keeper.poll().unwrap();
            drop(controller);
            // As in a restart: the new controller has subscribed before the hand-over.
            let restarted = CheckpointSubscriber::open(node).unwrap();
            assert_eq!(keeper.hand_over(node).unwrap(), Some(5));
            let mut state = Vec::new();
            assert_eq!(restarted.latest(&mut state).unwrap(), Some(HEADER));
            assert_eq!(state, [1.0, 2.0, 3.0]);
            // The run folder keeps what was handed over, for the run's replay.
            let kept = run_folder::read_checkpoint(folder.path(), 5).unwrap();
            assert_eq!(kept, (HEADER, vec![1.0, 2.0, 3.0]));
        });
    }

    #[test]
    fn a_hand_over_refused_by_the_bus_names_the_tick_and_the_service() {
        with_run("ckpt-full", |node| {
            let folder = tempfile::tempdir().unwrap();
            let mut keeper = CheckpointKeeper::open(node, folder.path()).unwrap();
            // Both publisher places taken: the supervisor's hand-over finds none.
            let controller = CheckpointPublisher::open(node, 3).unwrap();
            let _intruder = CheckpointPublisher::open(node, 3).unwrap();
            controller.send(HEADER, &[1.0, 2.0, 3.0]).unwrap();
            let error = keeper.hand_over(node).unwrap_err();
            let CheckpointError::HandOver { tick: 5, source } = &error else {
                panic!("{error:?}");
            };
            assert!(matches!(source, BusError::Publish { .. }), "{source:?}");
            let message = error.to_string();
            assert!(
                message.starts_with("handing the checkpoint of tick 5 to the restarted controller: publishing on neuroadaptive/checkpoint (at most 2 publisher(s) per run): "),
                "{message}"
            );
        });
    }
}
