//! Work items computed on several threads and handed on in order: the sweep's rows are written
//! in study order however the runs finish, so that a folder's `sweep.csv` is the same text
//! whether it was written in one go, resumed, or merged from shards.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::time::Duration;

/// A thread does not start item `j` before item `j - WINDOW` has been handed on, so at most
/// this many finished items wait for a slow one (the reorder buffer stays small).
pub const WINDOW: u64 = 256;

/// Computes `work(j)` for `j` in `range` on `threads` threads and calls `sink(j, result)` in
/// increasing `j` on the calling thread. Stops at the first error of `sink`.
pub fn for_each_ordered<T: Send, E>(
    range: std::ops::Range<u64>,
    threads: usize,
    work: impl Fn(u64) -> T + Sync,
    mut sink: impl FnMut(u64, T) -> Result<(), E>,
) -> Result<(), E> {
    let next = AtomicU64::new(range.start);
    let handed_on = AtomicU64::new(range.start);
    let stop = AtomicBool::new(false);
    let (sender, receiver) = mpsc::channel::<(u64, T)>();
    std::thread::scope(|scope| {
        let span = range.end.saturating_sub(range.start);
        for _ in 0..(threads.max(1) as u64).min(span.max(1)) {
            let sender = sender.clone();
            let (next, handed_on, stop, work) = (&next, &handed_on, &stop, &work);
            scope.spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    let j = next.fetch_add(1, Ordering::Relaxed);
                    if j >= range.end {
                        break;
                    }
                    while j >= handed_on.load(Ordering::Acquire) + WINDOW
                        && !stop.load(Ordering::Relaxed)
                    {
                        std::thread::sleep(Duration::from_micros(200));
                    }
                    if sender.send((j, work(j))).is_err() {
                        break;
                    }
                }
            });
        }
        drop(sender);
        let mut pending = BTreeMap::new();
        let mut expected = range.start;
        let mut result = Ok(());
        for (j, item) in receiver {
            pending.insert(j, item);
            while let Some(item) = pending.remove(&expected) {
                if result.is_ok() {
                    result = sink(expected, item);
                    if result.is_err() {
                        stop.store(true, Ordering::Relaxed);
                    }
                }
                expected += 1;
                handed_on.store(expected, Ordering::Release);
            }
        }
        result
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_arrive_in_order() {
        let mut seen = Vec::new();
        let result: Result<(), ()> = for_each_ordered(
            3..600,
            3,
            |j| {
                // Uneven work, so that items finish out of order.
                std::thread::sleep(Duration::from_micros((j % 7) * 50));
                j * 2
            },
            |j, v| {
                seen.push((j, v));
                Ok(())
            },
        );
        assert!(result.is_ok());
        assert_eq!(seen, (3..600).map(|j| (j, j * 2)).collect::<Vec<_>>());
    }

    #[test]
    fn the_first_error_stops_the_work() {
        let mut handed = 0;
        let result = for_each_ordered(
            0..1_000_000,
            2,
            |j| j,
            |j, _| {
                handed += 1;
                if j == 10 { Err(j) } else { Ok(()) }
            },
        );
        assert_eq!(result, Err(10));
        assert_eq!(handed, 11);
    }
}
