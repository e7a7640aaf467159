//! Load as a fault of the chaos soak: a burst of CPU load on every CPU, or of memory pressure,
//! for a given time, run on threads of the supervisor's own process (at its scheduling class,
//! as any other program on the machine would be) so that the watch loop goes on meanwhile.

use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Bytes between two writes that fault in a page (the smallest page of x86-64 and arm64).
const PAGE: usize = 4096;

/// A burst under way: its threads end by themselves at `until`.
#[derive(Debug)]
pub struct Burst {
    pub until: Instant,
    threads: Vec<JoinHandle<()>>,
}

impl Burst {
    /// One thread per CPU online, each spinning for `length`.
    pub fn cpu_load(length: Duration) -> Self {
        let until = Instant::now() + length;
        let threads = (0..cpus_online())
            .map(|_| {
                std::thread::spawn(move || {
                    while Instant::now() < until {
                        std::hint::spin_loop();
                    }
                })
            })
            .collect();
        Burst { until, threads }
    }

    /// `mib` MiB allocated and written page by page (so that the kernel must find the memory
    /// now, not on first use), held for `length` from the start, then freed.
    pub fn memory_pressure(mib: u64, length: Duration) -> Self {
        let until = Instant::now() + length;
        let bytes = (mib as usize) << 20;
        let thread = std::thread::spawn(move || {
            // Zeroed memory comes as pages not yet mapped: writing one byte of each maps it.
            let mut held = vec![0u8; bytes];
            for page in held.chunks_mut(PAGE) {
                page[0] = 1;
            }
            std::hint::black_box(&held);
            std::thread::sleep(until.saturating_duration_since(Instant::now()));
            drop(held);
        });
        Burst {
            until,
            threads: vec![thread],
        }
    }

    /// The burst's threads, running now.
    pub fn threads(&self) -> usize {
        self.threads.len()
    }

    /// Whether every thread has ended.
    pub fn is_over(&self) -> bool {
        self.threads.iter().all(JoinHandle::is_finished)
    }

    /// Waits for the threads to end (at `until`, at the latest soon after).
    pub fn join(self) {
        for thread in self.threads {
            let _ = thread.join();
        }
    }
}

/// The CPUs this process may run on (at least 1).
fn cpus_online() -> usize {
    std::thread::available_parallelism().map_or(1, usize::from)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// This process's resident memory, KiB.
    fn rss_kib() -> u64 {
        let status = std::fs::read_to_string("/proc/self/status").unwrap();
        let line = status.lines().find(|l| l.starts_with("VmRSS:")).unwrap();
        line.split_whitespace().nth(1).unwrap().parse().unwrap()
    }

    #[test]
    fn a_cpu_burst_runs_a_thread_on_every_cpu_and_ends_by_itself() {
        let burst = Burst::cpu_load(Duration::from_millis(50));
        assert_eq!(burst.threads(), cpus_online());
        let until = burst.until;
        burst.join();
        assert!(Instant::now() >= until);
    }

    #[test]
    fn a_memory_burst_holds_its_pages_resident_then_frees_them() {
        // 256 MiB: far more than the other unit tests running beside it allocate.
        let before = rss_kib();
        let burst = Burst::memory_pressure(256, Duration::from_secs(3));
        let mut peak = before;
        while !burst.is_over() && peak < before + 250 * 1024 {
            std::thread::sleep(Duration::from_millis(10));
            peak = peak.max(rss_kib());
        }
        assert!(
            peak >= before + 250 * 1024,
            "written: RSS {peak} KiB from {before}"
        );
        burst.join();
        let after = rss_kib();
        assert!(
            peak - after.min(peak) >= 128 * 1024,
            "freed: RSS {after} KiB from {peak}"
        );
    }
}
