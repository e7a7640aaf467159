//! Spinning where the loop's schedule says an input is due: a window of polling the subscriber
//! instead of a scheduler wake-up on its event, and what it costs. Every window's polling time
//! is recorded; the report gives their percentiles and the share of one CPU they took.

use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::process::clock::monotonic_ns;
use crate::run::stats::{DurationHistogram, Percentiles};

/// The prefix of the line a spinning process prints on stdout as it ends, with its
/// [`SpinReport`] as JSON (the supervisor and the latency harness collect it).
pub const SPIN_REPORT_PREFIX: &str = "spin: ";

/// Polling windows of one process and their cost.
#[derive(Debug, Clone)]
pub struct SpinMeter {
    window: Duration,
    spin: DurationHistogram,
    total_ns: u64,
    caught: u64,
    missed: u64,
    started_ns: u64,
}

/// What a process spent spinning: `summary.json`'s `realtime.spin.<process>`, the latency
/// harness's `spin.<process>`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SpinReport {
    pub window_us: f64,
    /// Windows polled, in how many the input came, and how many ran out (then it waited on
    /// the event as without spinning).
    pub windows: u64,
    pub caught: u64,
    pub missed: u64,
    /// Each window's length on the wall clock, from its first poll to its end.
    pub spin_us: Option<Percentiles>,
    /// Polling time over the time since the process started its loop, in % of one CPU. A
    /// window counts here at most up to its deadline: the loop checks the deadline after every
    /// poll, so wall time past it is time the process did not run (preempted, or stopped by a
    /// signal), not polling.
    pub cpu_percent: f64,
}

impl SpinMeter {
    pub fn new(window: Duration) -> Self {
        SpinMeter {
            window,
            spin: DurationHistogram::default(),
            total_ns: 0,
            caught: 0,
            missed: 0,
            started_ns: monotonic_ns(),
        }
    }

    pub fn window(&self) -> Duration {
        self.window
    }

    pub fn window_ns(&self) -> u64 {
        self.window.as_nanos() as u64
    }

    /// Polls `poll` until it yields something or CLOCK_MONOTONIC passes `until_ns` (a window
    /// whose end has passed polls once); records the time it took.
    pub fn spin<T, E>(
        &mut self,
        until_ns: u64,
        mut poll: impl FnMut() -> Result<Option<T>, E>,
    ) -> Result<Option<T>, E> {
        let start = monotonic_ns();
        loop {
            if let Some(found) = poll()? {
                self.record(start, until_ns, true);
                return Ok(Some(found));
            }
            if monotonic_ns() >= until_ns {
                self.record(start, until_ns, false);
                return Ok(None);
            }
            std::hint::spin_loop();
        }
    }

    fn record(&mut self, start_ns: u64, until_ns: u64, caught: bool) {
        let spent = monotonic_ns().saturating_sub(start_ns);
        self.spin.record_ns(spent);
        self.total_ns += spent.min(until_ns.saturating_sub(start_ns));
        if caught {
            self.caught += 1;
        } else {
            self.missed += 1;
        }
    }

    pub fn report(&self) -> SpinReport {
        let elapsed = monotonic_ns().saturating_sub(self.started_ns).max(1);
        SpinReport {
            window_us: self.window.as_secs_f64() * 1e6,
            windows: self.caught + self.missed,
            caught: self.caught,
            missed: self.missed,
            spin_us: self.spin.percentiles_us(),
            cpu_percent: 100.0 * self.total_ns as f64 / elapsed as f64,
        }
    }

    /// Prints the report line for whoever started this process.
    pub fn print_report(&self) {
        if let Ok(json) = serde_json::to_string(&self.report()) {
            crate::say!("{SPIN_REPORT_PREFIX}{json}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_window_ends_when_the_input_comes_or_its_time_is_up() {
        let mut meter = SpinMeter::new(Duration::from_micros(300));
        let mut polls = 0;
        let found: Result<Option<u32>, ()> = meter.spin(u64::MAX, || {
            polls += 1;
            Ok((polls == 5).then_some(7))
        });
        assert_eq!(found, Ok(Some(7)));
        let until = monotonic_ns() + 300_000;
        let nothing: Result<Option<u32>, ()> = meter.spin(until, || Ok(None));
        assert_eq!(nothing, Ok(None));
        assert!(monotonic_ns() >= until);
        let report = meter.report();
        assert_eq!((report.windows, report.caught, report.missed), (2, 1, 1));
        // Both windows are timed: the one that ran out (until `until`, asserted above) spun
        // longer than the one its fifth poll ended. Its length is timing, not asserted: it is
        // timed from its own start, a moment after `until` was set.
        let spin = report.spin_us.unwrap();
        assert!(spin.count == 2 && spin.max > spin.p50, "{spin:?}");
        assert!(report.cpu_percent > 0.0 && report.cpu_percent <= 100.0);
    }

    #[test]
    fn time_a_window_was_not_running_past_its_deadline_is_not_charged_as_polling() {
        // A process stopped mid-window (here: one poll that sleeps 50 ms, as a SIGSTOP would
        // hold it) ends that window long after its 300 µs: the window's length says so, its
        // share of the CPU counts the 300 µs at most.
        let mut meter = SpinMeter::new(Duration::from_micros(300));
        let until = monotonic_ns() + 300_000;
        let caught: Result<Option<u32>, ()> = meter.spin(until, || {
            std::thread::sleep(Duration::from_millis(50));
            Ok(Some(1))
        });
        assert_eq!(caught, Ok(Some(1)));
        let report = meter.report();
        assert!(report.spin_us.unwrap().max >= 50_000.0, "{report:?}");
        assert!(report.cpu_percent < 1.0, "{report:?}");
    }
}
