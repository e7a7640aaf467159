//! The floor of a round trip on this machine: two bare processes on the run's transport (the
//! pose and command topics of iceoryx2, as the loop uses them), a ping every period and its pong
//! at once, nothing else. Measured twice: with both sides polling their subscriber (the
//! transport alone, no scheduler in the way) and with both woken by the sample's event (the
//! transport plus two wake-ups). `latency --floor` runs it before its own measurement and gives
//! the loop's figures as a ratio to it.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use serde::Serialize;

use crate::process::bus::{self, BusError, Publisher, RunName, Subscriber};
use crate::process::clock::{TickClock, monotonic_ns};
use crate::process::wait::Waiter;
use crate::run::stats::{DurationHistogram, Percentiles};
use crate::wire::samples;

/// How both sides of the floor wait for their sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum FloorWait {
    /// Poll the subscriber (the pong side all the time, the ping side until its pong is in),
    /// and send without notifying.
    Polled,
    /// Sleep on the sample's event (and notify it when sending).
    Woken,
}

impl FloorWait {
    pub fn as_str(self) -> &'static str {
        match self {
            FloorWait::Polled => "polled",
            FloorWait::Woken => "woken",
        }
    }

    pub fn parse(text: &str) -> Option<Self> {
        match text {
            "polled" => Some(FloorWait::Polled),
            "woken" => Some(FloorWait::Woken),
            _ => None,
        }
    }
}

/// The floor as measured, both ways.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Floor {
    pub polled_us: Option<Percentiles>,
    pub woken_us: Option<Percentiles>,
}

/// A polled receiver needs no wake-up (whose system call would be most of the polled floor).
fn send<T: std::fmt::Debug + Copy + iceoryx2::prelude::ZeroCopySend>(
    publisher: &Publisher<T>,
    wait: FloorWait,
    sample: T,
) -> Result<(), BusError> {
    match wait {
        FloorWait::Polled => publisher.send_quietly(sample),
        FloorWait::Woken => publisher.send(sample),
    }
}

/// Longest wait for a pong before the ping counts as lost.
const PONG_TIMEOUT: Duration = Duration::from_millis(500);

/// The answering side: every ping (a pose) answered with a pong (a command of its tick) until
/// `stop`.
pub fn pong(run: &RunName, wait: FloorWait, stop: &AtomicBool) -> Result<(), BusError> {
    let node = bus::node(run, "floor-pong")?;
    let pings = Subscriber::open(&node, &bus::POSE)?;
    let pongs = Publisher::open(&node, &bus::COMMAND)?;
    crate::say!("{}", crate::process::cli::READY_LINE);
    while !stop.load(Ordering::Relaxed) {
        match pings.receive()? {
            Some(ping) => send(
                &pongs,
                wait,
                samples::Command {
                    tick: ping.tick,
                    stamp_ns: monotonic_ns(),
                    ..Default::default()
                },
            )?,
            None if wait == FloorWait::Woken => pings.wait(Duration::from_millis(100))?,
            None => std::hint::spin_loop(),
        }
    }
    Ok(())
}

/// The pinging side: `ticks` pings, one every `period`, each waiting for its pong; returns the
/// round trips.
pub fn ping(
    run: &RunName,
    wait: FloorWait,
    ticks: u64,
    period: Duration,
    stop: &AtomicBool,
) -> Result<DurationHistogram, BusError> {
    let node = bus::node(run, "floor-ping")?;
    let pings = Publisher::open(&node, &bus::POSE)?;
    let pongs = Subscriber::open(&node, &bus::COMMAND)?;
    let clock = TickClock::starting_now(period);
    let mut round_trips = DurationHistogram::default();
    for tick in 1..=ticks {
        while !Waiter::default().sleep_to(clock.deadline_ns(tick), Duration::from_millis(50)) {
            if stop.load(Ordering::Relaxed) {
                return Ok(round_trips);
            }
        }
        let sent = monotonic_ns();
        send(
            &pings,
            wait,
            samples::Pose {
                tick,
                stamp_ns: sent,
                ..Default::default()
            },
        )?;
        let deadline = sent + PONG_TIMEOUT.as_nanos() as u64;
        'answer: while monotonic_ns() < deadline {
            while let Some(pong) = pongs.receive()? {
                if pong.tick == tick {
                    round_trips.record_ns(monotonic_ns() - sent);
                    break 'answer;
                }
            }
            match wait {
                FloorWait::Woken => pongs.wait(Duration::from_millis(10))?,
                FloorWait::Polled => std::hint::spin_loop(),
            }
        }
    }
    Ok(round_trips)
}
