//! Waiting, in one room: every way a process of the set waits for an input or a moment, and what
//! it costs. A [`Waiter`] does them all:
//!
//! - event waits: asleep until an input's event wakes the process ([`Events`])
//! - poll windows (`[realtime.<role>] wait = "spin"`, the window `spin_window_us`): polling an
//!   input that is due instead of sleeping on its event, each window's time recorded and
//!   charged as CPU ([`poll_window`], reported as a [`SpinReport`])
//! - deadline waits: asleep on an absolute timer until a moment, with the deadline spin
//!   (`realtime.deadline_spin_us`), its last µs busy-waited (`wait/deadline.rs`)

mod deadline;
mod events;
pub mod poll_window;
mod report;

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::config::{RealtimeConfig, Role};
use crate::process::bus::BusError;
use crate::process::clock::monotonic_ns;

pub use events::{Events, Woken};
pub use poll_window::PollWindow;
pub use report::{SPIN_REPORT_PREFIX, SpinReport};

/// `[realtime.<role>] wait = "spin"`: the poll window of `role` (its `spin_window_us`); none
/// with `wait = "event"`.
pub fn poll_window_of(config: &RealtimeConfig, role: Role) -> Option<Duration> {
    config.profile(role.as_str())?.spin_window()
}

/// `realtime.deadline_spin_us`: how long before a deadline the plant stops sleeping and spins.
pub fn deadline_spin_of(config: &RealtimeConfig) -> Duration {
    Duration::from_micros(u64::from(config.deadline_spin_us))
}

/// Longest single sleep of an answer's wait, so that a stop request is seen promptly.
const ANSWER_SLICE: Duration = Duration::from_millis(50);
/// Longest single sleep before a poll window, so that a stop request is seen promptly.
const WINDOW_SLICE: Duration = Duration::from_millis(100);

/// Until when a process waits for the answer to what it sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Until {
    /// Real time: until the deadline (CLOCK_MONOTONIC ns) of the next tick, so that it starts
    /// on time, answered or not.
    Deadline(u64),
    /// Lockstep, as fast as possible: until the answer arrives, or `timeout` has passed.
    Answered { timeout: Duration },
}

/// How one process waits: its poll window, if it polls, and its deadline spin.
#[derive(Debug, Clone, Default)]
pub struct Waiter {
    poll_window: Option<PollWindow>,
    deadline_spin_ns: u64,
}

impl Waiter {
    /// Polls for `window` where an input is due (none: waits on events).
    pub fn new(window: Option<Duration>) -> Self {
        Waiter {
            poll_window: window.map(PollWindow::new),
            deadline_spin_ns: 0,
        }
    }

    /// The same, spinning the last `spin` before each deadline (`realtime.deadline_spin_us`).
    pub fn spinning_to_deadlines(self, spin: Duration) -> Self {
        Waiter {
            deadline_spin_ns: spin.as_nanos() as u64,
            ..self
        }
    }

    /// Waits for the moment `deadline_ns` on CLOCK_MONOTONIC, asleep for at most `longest` (so
    /// that a caller can look at a stop flag) and spinning its deadline spin; true once it is
    /// due, never before.
    pub fn sleep_to(&self, deadline_ns: u64, longest: Duration) -> bool {
        deadline::wait_for(
            deadline_ns,
            self.deadline_spin_ns,
            longest.as_nanos() as u64,
        )
    }

    /// Sleeps until one of `events`' inputs wakes it or `longest` passes, and consumes their
    /// wake-ups.
    pub fn sleep_on(&self, events: &Events<'_, '_>, longest: Duration) -> Result<(), BusError> {
        events.sleep(longest)
    }

    /// Waits for the answer to what was sent at `sent_ns`, `poll` looking for it (and draining
    /// what is older). With a poll window and a deadline, it first polls for the window from
    /// `sent_ns` (the answer follows within µs when the other side is awake), then sleeps on
    /// `events` as without. Answered before a deadline, it sleeps on to the deadline. `None`
    /// when it was not answered in time or a stop was requested.
    pub fn await_answer<T>(
        &mut self,
        events: &Events<'_, '_>,
        until: Until,
        sent_ns: u64,
        stop: &AtomicBool,
        mut poll: impl FnMut() -> Result<Option<T>, BusError>,
    ) -> Result<Option<T>, BusError> {
        let started = Instant::now();
        let mut answer = None;
        if let (Some(window), Until::Deadline(_)) = (self.poll_window.as_mut(), until) {
            answer = window.poll(sent_ns + window.window_ns(), &mut poll)?;
        }
        loop {
            if let Some(found) = poll()?
                && answer.is_none()
            {
                answer = Some(found);
            }
            let (remaining_ns, spin_ns) = match until {
                Until::Deadline(deadline_ns) => {
                    if answer.is_some() {
                        if self.sleep_to(deadline_ns, ANSWER_SLICE) || stop.load(Ordering::SeqCst) {
                            return Ok(answer);
                        }
                        continue;
                    }
                    let remaining = deadline_ns.saturating_sub(monotonic_ns());
                    (remaining, self.deadline_spin_ns)
                }
                Until::Answered { .. } if answer.is_some() => return Ok(answer),
                Until::Answered { timeout } => {
                    let remaining = timeout.saturating_sub(started.elapsed());
                    (remaining.as_nanos() as u64, 0)
                }
            };
            if remaining_ns == 0 || stop.load(Ordering::SeqCst) {
                return Ok(answer);
            }
            let longest = ANSWER_SLICE.as_nanos() as u64;
            match deadline::event_sleep_ns(remaining_ns, spin_ns, longest) {
                Some(ns) => events.sleep(Duration::from_nanos(ns))?,
                // The deadline spin: look for the answer without sleeping.
                None => std::hint::spin_loop(),
            }
        }
    }

    /// With a poll window: sleeps on a timer until the window before `due_ns`, rehearses
    /// (`warm_up`: the code and data of what follows back in the caches), then polls until the
    /// input comes or the window after `due_ns` is over (the caller then waits on the input's
    /// event, so a late input is still taken). Without one: `None` at once.
    pub fn poll_around<T, E>(
        &mut self,
        due_ns: u64,
        warm_up: &mut dyn FnMut(),
        stop: &AtomicBool,
        poll: impl FnMut() -> Result<Option<T>, E>,
    ) -> Result<Option<T>, E> {
        let spin_ns = self.deadline_spin_ns;
        let Some(window) = self.poll_window.as_mut() else {
            return Ok(None);
        };
        let window_ns = window.window_ns();
        let start = due_ns.saturating_sub(window_ns);
        let slice_ns = WINDOW_SLICE.as_nanos() as u64;
        while !stop.load(Ordering::SeqCst) && !deadline::wait_for(start, spin_ns, slice_ns) {}
        warm_up();
        window.poll(due_ns + window_ns, poll)
    }

    /// What the poll windows cost, if this waiter polls.
    pub fn report(&self) -> Option<SpinReport> {
        self.poll_window.as_ref().map(PollWindow::report)
    }

    /// Prints the `spin: {json}` line for whoever started this process, if this waiter polls.
    pub fn print_report(&self) {
        if let Some(report) = self.report() {
            report.print();
        }
    }
}
