//! Time for the process set: CLOCK_MONOTONIC stamps that every process on the machine shares,
//! and tick pacing on absolute deadlines (no drift: deadline k is start + k·T).

use std::time::Duration;

/// CLOCK_MONOTONIC in nanoseconds: comparable between processes of one machine.
pub fn monotonic_ns() -> u64 {
    let mut now = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes the timespec we own; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut now) };
    now.tv_sec as u64 * 1_000_000_000 + now.tv_nsec as u64
}

/// Absolute tick deadlines: tick k is due at `start + k·period`.
#[derive(Debug, Clone, Copy)]
pub struct TickClock {
    start_ns: u64,
    period_ns: u64,
}

impl TickClock {
    /// A clock whose tick 0 is due now.
    pub fn starting_now(period: Duration) -> Self {
        TickClock {
            start_ns: monotonic_ns(),
            period_ns: period.as_nanos() as u64,
        }
    }

    /// When tick `tick` is due, in CLOCK_MONOTONIC ns.
    pub fn deadline_ns(&self, tick: u64) -> u64 {
        self.start_ns + tick * self.period_ns
    }

    /// Time left until tick `tick` is due (zero when it is already due).
    pub fn until(&self, tick: u64) -> Duration {
        Duration::from_nanos(self.deadline_ns(tick).saturating_sub(monotonic_ns()))
    }

    /// How late tick `tick` started, if `started_ns` is when it actually began.
    pub fn lateness_ns(&self, tick: u64, started_ns: u64) -> i64 {
        started_ns as i64 - self.deadline_ns(tick) as i64
    }
}
