//! Poll windows (`[realtime.<role>] wait = "spin"`, its `spin_window_us`): polling an input in a
//! window where the loop's schedule says it is due, instead of a scheduler wake-up on its event,
//! and what it costs. Every window's polling time is recorded; the report gives their
//! percentiles and the share of one CPU they took.

use std::time::Duration;

use crate::process::clock::monotonic_ns;
use crate::process::wait::report::SpinReport;
use crate::run::stats::DurationHistogram;

/// The poll windows of one process and their cost.
#[derive(Debug, Clone)]
pub struct PollWindow {
    window: Duration,
    spin: DurationHistogram,
    total_ns: u64,
    caught: u64,
    missed: u64,
    started_ns: u64,
}

/// The window a process may poll around an input due every `period_ns`: less than half a
/// period, so that a window never reaches back to the previous input.
pub fn under_half_period(window: Duration, period_ns: u64) -> Duration {
    window.min(Duration::from_nanos((period_ns / 2).saturating_sub(1)))
}

/// What a window from `start_ns` to `end_ns` that was to end at `until_ns` charges as polling:
/// its time up to `until_ns` at most (the loop looks at the clock after every poll, so time
/// past it is time the process did not run).
fn charged_ns(start_ns: u64, end_ns: u64, until_ns: u64) -> u64 {
    end_ns
        .saturating_sub(start_ns)
        .min(until_ns.saturating_sub(start_ns))
}

impl PollWindow {
    /// Windows of `window`; the CPU share counts from now.
    pub fn new(window: Duration) -> Self {
        PollWindow {
            window,
            spin: DurationHistogram::default(),
            total_ns: 0,
            caught: 0,
            missed: 0,
            started_ns: monotonic_ns(),
        }
    }

    pub fn window_ns(&self) -> u64 {
        self.window.as_nanos() as u64
    }

    /// Polls `poll` until it yields something or CLOCK_MONOTONIC passes `until_ns` (a window
    /// whose end has passed polls once); records the time it took.
    pub fn poll<T, E>(
        &mut self,
        until_ns: u64,
        mut poll: impl FnMut() -> Result<Option<T>, E>,
    ) -> Result<Option<T>, E> {
        let start = monotonic_ns();
        loop {
            if let Some(found) = poll()? {
                self.record(start, monotonic_ns(), until_ns, true);
                return Ok(Some(found));
            }
            if monotonic_ns() >= until_ns {
                self.record(start, monotonic_ns(), until_ns, false);
                return Ok(None);
            }
            std::hint::spin_loop();
        }
    }

    fn record(&mut self, start_ns: u64, end_ns: u64, until_ns: u64, caught: bool) {
        self.spin.record_ns(end_ns.saturating_sub(start_ns));
        self.total_ns += charged_ns(start_ns, end_ns, until_ns);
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
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_window_ends_when_the_input_comes_or_its_time_is_up() {
        let mut window = PollWindow::new(Duration::from_micros(300));
        let mut polls = 0;
        let found: Result<Option<u32>, ()> = window.poll(u64::MAX, || {
            polls += 1;
            Ok((polls == 5).then_some(7))
        });
        assert_eq!((found, polls), (Ok(Some(7)), 5));
        let until = monotonic_ns() + 300_000;
        let nothing: Result<Option<u32>, ()> = window.poll(until, || Ok(None));
        assert_eq!(nothing, Ok(None));
        assert!(monotonic_ns() >= until);
        let report = window.report();
        assert_eq!((report.windows, report.caught, report.missed), (2, 1, 1));
        assert_eq!(report.window_us, 300.0);
        assert_eq!(report.spin_us.unwrap().count, 2);
    }

    #[test]
    fn a_window_whose_end_has_passed_polls_once() {
        let mut window = PollWindow::new(Duration::from_micros(300));
        let mut polls = 0;
        let nothing: Result<Option<u32>, ()> = window.poll(0, || {
            polls += 1;
            Ok(None)
        });
        assert_eq!((nothing, polls), (Ok(None), 1));
        assert_eq!(window.report().missed, 1);
    }

    #[test]
    fn a_window_charges_its_time_up_to_its_end_at_most() {
        // Ended by the input 120 µs into a window that was to last 300 µs: all 120 µs.
        assert_eq!(charged_ns(1_000_000, 1_120_000, 1_300_000), 120_000);
        // Stopped mid-window and ended 50 ms later: the 300 µs of the window, not the 50 ms.
        assert_eq!(charged_ns(1_000_000, 51_000_000, 1_300_000), 300_000);
        // Started after its end (it polls once): nothing.
        assert_eq!(charged_ns(2_000_000, 2_000_100, 1_300_000), 0);
    }

    #[test]
    fn time_a_window_was_not_running_past_its_end_is_not_charged_as_polling() {
        let mut window = PollWindow::new(Duration::from_micros(300));
        window.record(1_000_000, 51_000_000, 1_300_000, true);
        assert_eq!(window.total_ns, 300_000);
        assert_eq!(window.spin.percentiles_us().unwrap().count, 1);
        assert!(window.spin.percentiles_us().unwrap().max >= 49_000.0);
    }

    #[test]
    fn the_window_stays_under_half_a_period() {
        let period_ns = 10_000_000;
        let asked = Duration::from_micros(300);
        assert_eq!(under_half_period(asked, period_ns), asked);
        assert_eq!(
            under_half_period(Duration::from_millis(6), period_ns),
            Duration::from_nanos(4_999_999)
        );
        // The latency harness's as-fast-as-possible loop has no period: no window.
        assert_eq!(under_half_period(asked, 0), Duration::ZERO);
    }
}
