//! The nodes driven over iceoryx2: each runner opens its role's ports, wakes the way its timing
//! mode asks (real time: deadlines, timers, spin windows; lockstep: the arrival of the sample it
//! waits for), hands the samples to its node (`crate::node`, the logger's `run::recorder`) with
//! the time they were received, and publishes what the node returns. What a role computes is in
//! its node; a runner only moves samples and keeps time.

pub mod controller;
pub mod logger;
pub mod plant;
pub mod reference;

/// How the loop keeps time: on the clock, or on the arrival of the samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Timing {
    /// Ticks on absolute deadlines of the period; late answers are late.
    Realtime,
    /// Each tick waits for its answer (as fast as the loop goes, deterministic).
    Lockstep,
}

impl Timing {
    pub fn lockstep(lockstep: bool) -> Self {
        if lockstep {
            Timing::Lockstep
        } else {
            Timing::Realtime
        }
    }
}
