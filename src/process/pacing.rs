//! Waiting for the answer to a tick: the plant (and the latency harness that plays it) publishes
//! pose k and then waits for command k, until the next deadline in real time or until it arrives
//! (up to a timeout) in lockstep.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::node::plant::Arrival;
use iceoryx2::prelude::{WaitSet, ipc};

use crate::process::bus::{self, BusError, Subscriber};
use crate::process::clock::{TickClock, monotonic_ns};
use crate::process::spin::SpinMeter;
use crate::wire::samples;

/// Longest single wait, so that a stop request is seen promptly.
const POLL: Duration = Duration::from_millis(50);

/// When to stop waiting for command k.
#[derive(Debug, Clone, Copy)]
pub enum Pacing<'a> {
    /// Real time: return at the deadline of tick `next_tick`, so that it starts on time.
    Deadline {
        clock: &'a TickClock,
        next_tick: u64,
    },
    /// Lockstep / as fast as possible: return as soon as the command arrives, or after `timeout`.
    Arrival { timeout: Duration },
}

/// Command `tick` if it is among the commands received now (older ones are drained).
pub fn receive_command(
    commands: &Subscriber<samples::Command>,
    tick: u64,
    pose_stamp_ns: u64,
) -> Result<Option<Arrival>, BusError> {
    let mut arrival = None;
    while let Some(command) = commands.receive()? {
        if command.tick == tick && arrival.is_none() {
            arrival = Some(Arrival {
                command,
                round_trip_ns: monotonic_ns().saturating_sub(pose_stamp_ns),
            });
        }
    }
    Ok(arrival)
}

/// Waits for command `tick` (older commands are drained and ignored). Returns `None` when it did
/// not arrive in time or a stop was requested. In real time with a `spin` meter, it first polls
/// for the meter's window from the pose's stamp (the command follows the pose within µs when
/// the controller is awake), then sleeps on the command's event as without.
///
/// `wake` is a WaitSet with `commands` attached: its timed wait ends on time (select(2), a
/// high-resolution timer), where the listener's own timed wait is rounded up to the kernel's
/// tick (SO_RCVTIMEO: up to 4 ms at HZ = 250), which started every tick after a late command
/// that much late.
pub fn await_command(
    commands: &Subscriber<samples::Command>,
    wake: &WaitSet<ipc::Service>,
    tick: u64,
    pose_stamp_ns: u64,
    pacing: Pacing<'_>,
    spin: Option<&mut SpinMeter>,
    stop: &AtomicBool,
) -> Result<Option<Arrival>, BusError> {
    let started = Instant::now();
    let mut arrival = None;
    if let (Some(meter), Pacing::Deadline { .. }) = (spin, pacing) {
        let until = pose_stamp_ns + meter.window_ns();
        arrival = meter.spin(until, || receive_command(commands, tick, pose_stamp_ns))?;
    }
    loop {
        if let Some(found) = receive_command(commands, tick, pose_stamp_ns)?
            && arrival.is_none()
        {
            arrival = Some(found);
        }
        let (remaining, spin) = match pacing {
            Pacing::Deadline { clock, next_tick } => {
                if arrival.is_some() {
                    // Answered: sleep (and spin) to the next deadline, looking at `stop` now and then.
                    if clock.sleep_until(next_tick, POLL) || stop.load(Ordering::SeqCst) {
                        return Ok(arrival);
                    }
                    continue;
                }
                (clock.until(next_tick), clock.spin())
            }
            Pacing::Arrival { .. } if arrival.is_some() => return Ok(arrival),
            Pacing::Arrival { timeout } => {
                (timeout.saturating_sub(started.elapsed()), Duration::ZERO)
            }
        };
        if remaining.is_zero() || stop.load(Ordering::SeqCst) {
            return Ok(arrival);
        }
        if remaining > spin {
            bus::wait_for_wakeup(wake, (remaining - spin).min(POLL))?;
            commands.drain_events()?;
        } else {
            // The last moments before the deadline: look for the command without sleeping.
            std::hint::spin_loop();
        }
    }
}
