//! How old the poses are that a monitor gets and shows: from the plant's stamp to their arrival,
//! and to the moment a view showing them was drawn. The stamps are CLOCK_MONOTONIC of the run's
//! machine, so the ages mean something on that machine only (a remote monitor on the same host,
//! as in the tests and the figures of docs/remote.md).

use crate::run::stats::{DurationHistogram, Percentiles};

#[derive(Debug, Clone, Default)]
pub struct PoseAges {
    arrival: DurationHistogram,
    display: DurationHistogram,
}

impl PoseAges {
    /// A pose stamped at `stamp_ns` arrived at `now_ns`.
    pub fn record_arrival(&mut self, stamp_ns: u64, now_ns: u64) {
        self.arrival.record_ns(now_ns.saturating_sub(stamp_ns));
    }

    /// A view whose newest pose was stamped at `stamp_ns` was drawn at `now_ns`.
    pub fn record_display(&mut self, stamp_ns: u64, now_ns: u64) {
        self.display.record_ns(now_ns.saturating_sub(stamp_ns));
    }

    pub fn arrival_us(&self) -> Option<Percentiles> {
        self.arrival.percentiles_us()
    }

    pub fn display_us(&self) -> Option<Percentiles> {
        self.display.percentiles_us()
    }

    /// One line for the end of a watch; None before any view was drawn. The age on arrival is
    /// there when the source stamps arrivals (a remote monitor: when Zenoh handed a pose over).
    pub fn report(&self) -> Option<String> {
        let ms = |p: Percentiles| {
            format!(
                "p50 {:.2} ms p99 {:.2} ms max {:.2} ms (n {})",
                p.p50 / 1e3,
                p.p99 / 1e3,
                p.max / 1e3,
                p.count
            )
        };
        let display = ms(self.display_us()?);
        Some(match self.arrival_us() {
            Some(arrival) => format!(
                "pose age from the plant's stamp: on arrival {}; on display {display}",
                ms(arrival)
            ),
            None => format!("pose age from the plant's stamp: on display {display}"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ages_are_stamp_to_now() {
        let mut ages = PoseAges::default();
        assert!(ages.report().is_none());
        ages.record_display(1_000_000, 1_500_000);
        assert_eq!(
            ages.report().unwrap(),
            "pose age from the plant's stamp: on display p50 0.50 ms p99 0.50 ms max 0.50 ms (n 1)"
        );
        for i in 1..=100u64 {
            ages.record_arrival(1_000_000, 1_000_000 + i * 10_000);
        }
        ages.record_display(5_000_000, 13_000_000);
        ages.record_display(5_000_000, 13_000_000);
        let arrival = ages.arrival_us().unwrap();
        assert_eq!(arrival.count, 100);
        assert!((arrival.p50 - 500.0).abs() < 1.0, "{arrival:?}");
        assert!((ages.display_us().unwrap().p50 - 8000.0).abs() < 10.0);
        // A stamp from a clock ahead of ours counts as no age at all, not as a huge one.
        ages.record_display(20_000_000, 10_000_000);
        assert!(ages.display_us().unwrap().max <= 8010.0);
        let line = ages.report().unwrap();
        assert!(
            line.contains("on arrival p50 0.50 ms") && line.contains("(n 100)"),
            "{line}"
        );
    }
}
