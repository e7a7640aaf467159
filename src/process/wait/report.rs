//! What a process spent in its poll windows, as it reports it: the `spin: {json}` line it prints
//! as it ends, which the supervisor (`summary.json`'s `realtime.spin.<process>`) and the latency
//! harness (`spin.<process>`) collect.

use serde::{Deserialize, Serialize};

use crate::run::stats::Percentiles;

/// The prefix of the line a process that polled prints on stdout as it ends, with its
/// [`SpinReport`] as JSON.
pub const SPIN_REPORT_PREFIX: &str = "spin: ";

/// What a process spent in its poll windows (`[realtime.<role>] wait = "spin"`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SpinReport {
    pub window_us: f64,
    /// Windows polled, in how many the input came, and how many ran out (then it waited on
    /// the event as without polling).
    pub windows: u64,
    pub caught: u64,
    pub missed: u64,
    /// Each window's length on the wall clock, from its first poll to its end.
    pub spin_us: Option<Percentiles>,
    /// Polling time over the time since the process started its loop, in % of one CPU. A
    /// window counts here at most up to its end: the loop checks the end after every poll,
    /// so wall time past it is time the process did not run (preempted, or stopped by a
    /// signal), not polling.
    pub cpu_percent: f64,
}

impl SpinReport {
    /// Prints the report line for whoever started this process.
    pub fn print(&self) {
        if let Ok(json) = serde_json::to_string(self) {
            crate::say!("{SPIN_REPORT_PREFIX}{json}");
        }
    }
}
