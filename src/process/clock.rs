//! Time for the process set: CLOCK_MONOTONIC stamps that every process on the machine shares,
//! absolute sleeps, and the ticks' absolute deadlines (no drift: deadline k is start + k·T).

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

/// Sleeps until CLOCK_MONOTONIC reads `deadline_ns` (an absolute sleep: no drift from the time
/// it takes to compute how long to sleep), or returns at once when it has passed.
pub fn sleep_until_ns(deadline_ns: u64) {
    let deadline = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: clock_nanosleep reads the timespec we own; with TIMER_ABSTIME it needs no remainder.
    // EINTR (a signal) just returns early: callers loop on the clock.
    unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &deadline,
            std::ptr::null_mut(),
        )
    };
}

/// The first moment at or after `not_before` that lies half a period after a tick of the grid
/// through `tick_stamp_ns` (a pose's stamp): when a process that must not compete with the
/// control loop's critical instant (pose out, command back) should do its work.
pub fn next_mid_phase_ns(tick_stamp_ns: u64, period_ns: u64, not_before_ns: u64) -> u64 {
    let first = tick_stamp_ns + period_ns / 2;
    if not_before_ns <= first || period_ns == 0 {
        return first.max(not_before_ns);
    }
    first + (not_before_ns - first).div_ceil(period_ns) * period_ns
}

/// Absolute tick deadlines: tick k is due at `start + k·period` (a
/// [`Waiter`](crate::process::wait::Waiter) waits for them).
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

    /// How late tick `tick` started, if `started_ns` is when it actually began.
    pub fn lateness_ns(&self, tick: u64, started_ns: u64) -> i64 {
        started_ns as i64 - self.deadline_ns(tick) as i64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mid_phase_lies_half_a_period_after_a_tick_of_the_grid() {
        // Ticks at 1000 + 100·k: mid-phases at 1050, 1150, ...
        assert_eq!(next_mid_phase_ns(1000, 100, 0), 1050);
        assert_eq!(next_mid_phase_ns(1000, 100, 1050), 1050);
        assert_eq!(next_mid_phase_ns(1000, 100, 1051), 1150);
        assert_eq!(next_mid_phase_ns(1000, 100, 1449), 1450);
    }
}
