//! The process roles as plain state machines: samples in, samples out, no clock and no transport
//! inside (the time is passed in). `process::runner` drives them over iceoryx2 (real time,
//! lockstep), [`crate::run::sim`] drives the same nodes in one process and
//! [`crate::run::replay`] drives the controller node with a run folder's inputs.
//!
//! - [`plant`]: the simulated robot: pose out, command in, held, braked, applied
//! - [`reference`]: the figure-of-eight's samples, ahead of their ticks
//! - [`controller`]: pose + reference paired by tick ([`pairing`]), the command decided (the
//!   critical step), then the estimator's deferred work, the status and the checkpoints;
//!   after a gap, the missed ticks learnt from ([`catch_up`])
//!
//! The logger's node writes a run folder, so it lives with the run folder: `run::recorder`.

pub mod catch_up;
pub mod controller;
pub mod pairing;
pub mod plant;
pub mod reference;

/// Where a node reads the time when it stamps a sample: CLOCK_MONOTONIC in a process, the
/// simulated time of the tick in one process, a script in a test.
pub trait Clock {
    fn now_ns(&self) -> u64;
}

impl<F: Fn() -> u64> Clock for F {
    fn now_ns(&self) -> u64 {
        self()
    }
}

/// The paper's scenario, for the nodes' tests.
#[cfg(test)]
pub(crate) fn paper_scenario() -> crate::config::Scenario {
    crate::config::Scenario::from_toml(
        include_str!("../configs/paper.toml"),
        std::path::Path::new("configs/paper.toml"),
    )
    .expect("configs/paper.toml is valid")
}
