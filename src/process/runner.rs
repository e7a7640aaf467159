//! The nodes driven over iceoryx2: each runner opens its role's ports, wakes the way its
//! [`Cadence`] asks (real time: deadlines, timers, poll windows; lockstep: the arrival of the
//! sample it waits for), hands the samples to its node (`crate::node`, the logger's
//! `run::recorder`) with the time they were received, and publishes what the node returns. What a
//! role computes is in its node; a runner only moves samples and keeps time, and waits through
//! a [`Waiter`](crate::process::wait::Waiter).
//!
//! Every runner is built on the [`Skeleton`]: the role's node on the bus, its ready line (with
//! its real-time profile) and its waits. A new role is a node, a runner on the skeleton, a main
//! and its line in the role table (`config::Role`).
//!
//! - [`plant`]: pose out, command in, applied out; [`plant::tick`], that tick, which the latency
//!   harness plays too
//! - [`controller`], [`reference`](mod@reference), [`logger`]: the other roles of the loop
//! - `ros2_slot` (feature `ros2`): the controller slot handed to a ROS 2 node

pub mod controller;
pub mod logger;
pub mod plant;
pub mod reference;
#[cfg(feature = "ros2")]
pub mod ros2_slot;
mod skeleton;

pub use skeleton::Skeleton;

use crate::process::bus::{BusError, Subscriber};
use crate::wire::samples;

/// How the loop keeps time: on the clock, or on the arrival of the samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cadence {
    /// Ticks on absolute deadlines of the period; late answers are late.
    Realtime,
    /// Each tick waits for its answer (as fast as the loop goes, deterministic).
    Lockstep,
}

impl Cadence {
    pub fn lockstep(lockstep: bool) -> Self {
        if lockstep {
            Cadence::Lockstep
        } else {
            Cadence::Realtime
        }
    }
}

/// True once the plant has announced the end of the run among the run states received now.
fn run_over(states: &Subscriber<samples::RunState>) -> Result<bool, BusError> {
    while let Some(state) = states.receive()? {
        if !state.is_running() {
            return Ok(true);
        }
    }
    Ok(false)
}
