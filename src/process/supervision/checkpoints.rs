//! The latest estimator checkpoint (weights and P), kept for a controller restart.

use iceoryx2::prelude::{Node, ipc};

use crate::process::bus::{CheckpointPublisher, CheckpointSubscriber};
use crate::process::cli::Failure;
use crate::wire::samples;

pub struct CheckpointKeeper {
    subscriber: CheckpointSubscriber,
    publisher: Option<CheckpointPublisher>,
    state: Vec<f64>,
    header: Option<samples::CheckpointHeader>,
}

impl CheckpointKeeper {
    pub fn open(node: &Node<ipc::Service>) -> Result<Self, Failure> {
        Ok(CheckpointKeeper {
            subscriber: CheckpointSubscriber::open(node)?,
            publisher: None,
            state: Vec::new(),
            header: None,
        })
    }

    /// Takes the newest checkpoint the controller has published, if any.
    pub fn poll(&mut self) -> Result<(), Failure> {
        if let Some(header) = self.subscriber.latest(&mut self.state)? {
            self.header = Some(header);
        }
        Ok(())
    }

    /// Publishes the kept checkpoint (history 1), so the restarted controller finds it; returns
    /// its tick.
    pub fn hand_over(&mut self, node: &Node<ipc::Service>) -> Result<Option<u64>, Failure> {
        self.poll()?;
        let Some(header) = self.header else {
            return Ok(None);
        };
        if self.publisher.is_none() {
            self.publisher = Some(CheckpointPublisher::open(node, self.state.len())?);
        }
        if let Some(publisher) = &self.publisher {
            publisher.send(header, &self.state)?;
        }
        Ok(Some(header.tick))
    }
}
