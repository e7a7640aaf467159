//! Waiting for a moment on CLOCK_MONOTONIC: sleeping to it on an absolute timer, except for the
//! deadline spin (`realtime.deadline_spin_us`), the last moments before it busy-waited (a
//! sleeping thread wakes a few µs late; a spinning one does not).

use crate::process::clock::{monotonic_ns, sleep_until_ns};

/// What a wait for `deadline_ns` does next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Step {
    /// The deadline has come.
    Due,
    /// Sleep until `until_ns`: the start of the deadline spin, or `longest` from now if sooner.
    Sleep { until_ns: u64 },
    /// Within the deadline spin: busy-wait to the deadline.
    Spin,
}

/// The next step of a wait for `deadline_ns` at `now_ns`, spinning its last `spin_ns` and
/// sleeping at most `longest_ns` at once.
pub(super) fn step(now_ns: u64, deadline_ns: u64, spin_ns: u64, longest_ns: u64) -> Step {
    if now_ns >= deadline_ns {
        return Step::Due;
    }
    let spin_from = deadline_ns.saturating_sub(spin_ns);
    if spin_from > now_ns {
        Step::Sleep {
            until_ns: spin_from.min(now_ns + longest_ns),
        }
    } else {
        Step::Spin
    }
}

/// Waits for `deadline_ns`, for at most `longest_ns` of sleep (so that a caller can look at a
/// stop flag); true once it is due, never before.
pub(super) fn wait_for(deadline_ns: u64, spin_ns: u64, longest_ns: u64) -> bool {
    match step(monotonic_ns(), deadline_ns, spin_ns, longest_ns) {
        Step::Due => return true,
        Step::Sleep { until_ns } => {
            sleep_until_ns(until_ns);
            if monotonic_ns() < deadline_ns.saturating_sub(spin_ns) {
                return false;
            }
        }
        Step::Spin => {}
    }
    while monotonic_ns() < deadline_ns {
        std::hint::spin_loop();
    }
    true
}

/// Watching for an input until a deadline `remaining_ns` away: how long to sleep on its event
/// (at most `longest_ns`), or `None` within the last `spin_ns`, the deadline spin, where the
/// caller looks for the input without sleeping.
pub(super) fn event_sleep_ns(remaining_ns: u64, spin_ns: u64, longest_ns: u64) -> Option<u64> {
    (remaining_ns > spin_ns).then(|| (remaining_ns - spin_ns).min(longest_ns))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wait_sleeps_to_the_deadline_spin_then_spins_to_the_deadline() {
        // Deadline at 10 ms, spinning its last 200 µs, sleeping 50 ms at once at most.
        let (deadline, spin, longest) = (10_000_000, 200_000, 50_000_000);
        assert_eq!(
            step(1_000_000, deadline, spin, longest),
            Step::Sleep {
                until_ns: 9_800_000
            }
        );
        assert_eq!(step(9_800_000, deadline, spin, longest), Step::Spin);
        assert_eq!(step(9_999_999, deadline, spin, longest), Step::Spin);
        assert_eq!(step(10_000_000, deadline, spin, longest), Step::Due);
        assert_eq!(step(12_000_000, deadline, spin, longest), Step::Due);
        // Without a deadline spin it sleeps to the deadline itself.
        assert_eq!(
            step(1_000_000, deadline, 0, longest),
            Step::Sleep {
                until_ns: 10_000_000
            }
        );
    }

    #[test]
    fn a_long_wait_sleeps_in_slices() {
        assert_eq!(
            step(1_000_000, 500_000_000, 0, 50_000_000),
            Step::Sleep {
                until_ns: 51_000_000
            }
        );
    }

    #[test]
    fn watching_for_an_input_sleeps_on_its_event_until_the_deadline_spin() {
        // 3 ms left with a 200 µs deadline spin: sleep 2.8 ms, or 50 µs at most at once.
        assert_eq!(
            event_sleep_ns(3_000_000, 200_000, 50_000_000),
            Some(2_800_000)
        );
        assert_eq!(event_sleep_ns(3_000_000, 200_000, 50_000), Some(50_000));
        assert_eq!(event_sleep_ns(200_000, 200_000, 50_000_000), None);
        assert_eq!(event_sleep_ns(1, 0, 50_000_000), Some(1));
    }

    #[test]
    fn waiting_for_a_deadline_never_returns_before_it() {
        let start = monotonic_ns();
        for k in 1..=5 {
            let deadline = start + k * 2_000_000;
            while !wait_for(deadline, 200_000, 50_000_000) {}
            assert!(monotonic_ns() >= deadline);
        }
    }
}
