//! The reference's runner: publishes the [`ReferenceNode`]'s samples ahead of their ticks, on
//! two topics.
//!
//! - `neuroadaptive/reference_ahead`, which the loop reads (controller, standby, logger):
//!   `reference.horizon_ticks` (H) ahead of the newest pose, each tick once and in order, so
//!   that this process stalled for fewer than H ticks costs the loop nothing.
//! - `neuroadaptive/reference`, for monitors and programs in the controller slot: [`LEAD`] ticks
//!   ahead, as sample k was always published (before pose k); late by less than H, this
//!   process then sends every sample it owes, so that the topic (and run.mcap) has every tick's.
//!
//! Real time: at the middle of each tick (half a period after the newest pose), without waking
//! anyone: it never runs at the loop's critical instant, when the pose has gone out and the
//! command is on its way back. Lockstep: on each pose at once, waking the controller, since the
//! next pose follows at once.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use crate::config::Role;
use crate::node::reference::ReferenceNode;
use crate::process::bus::{self, Publisher, Subscriber};
use crate::process::cli::{Failure, ProcessSetup};
use crate::process::clock::{monotonic_ns, next_mid_phase_ns};
use crate::process::runner::{Cadence, Skeleton, run_over};
use crate::wire::samples;

/// Real time: how many ticks ahead of the newest pose `neuroadaptive/reference` is published
/// (a late wake-up of up to a period and a half costs its readers nothing).
const LEAD: u64 = 2;
/// Longest single sleep, so that a stop request is seen promptly.
const SLICE: Duration = Duration::from_millis(100);

/// One topic's samples: its own [`ReferenceNode`], published `lead` ticks ahead of a pose.
struct Ahead {
    node: ReferenceNode,
    lead: u64,
    publisher: Publisher<samples::Reference>,
    /// Each sample wakes the readers (lockstep's ahead topic).
    wakes: bool,
    /// How far behind the samples may fall and still all be sent: `lead` at the start (a
    /// restarted process starts from the newest pose, not from tick 0), then the horizon (a
    /// process late by less sends every sample it owes, so that the topic and run.mcap have
    /// every tick's; lockstep, where nothing waits for this topic, is never further behind).
    catch_up: u64,
    horizon: u64,
}

impl Ahead {
    /// Publishes the samples through `newest_pose + lead` (through `lead` before any pose).
    fn publish(&mut self, newest_pose: Option<u64>) -> Result<(), Failure> {
        let through = newest_pose.map_or(self.lead, |tick| tick + self.lead);
        let samples = self.node.through(through, self.catch_up, monotonic_ns());
        self.catch_up = self.horizon;
        for sample in samples {
            match self.wakes {
                true => self.publisher.send(sample)?,
                false => self.publisher.send_quietly(sample)?,
            }
        }
        Ok(())
    }
}

/// The reference of a run, until the plant announces the end or a stop is requested.
pub fn run(setup: &ProcessSetup, cadence: Cadence, stop: &AtomicBool) -> Result<(), Failure> {
    let skeleton = Skeleton::open(setup, Role::Reference)?;
    let (node, period_ns) = (skeleton.node(), skeleton.period_ns());
    let lockstep = cadence == Cadence::Lockstep;
    let horizon = setup.scenario.reference.horizon_ticks;
    let topic = |lead: u64, topic, wakes| -> Result<Ahead, Failure> {
        Ok(Ahead {
            node: ReferenceNode::new(&setup.scenario),
            lead,
            publisher: Publisher::open(node, topic)?,
            wakes,
            catch_up: lead,
            horizon,
        })
    };
    let lead = if lockstep { 1 } else { LEAD };
    let mut topics = [
        topic(horizon, &bus::REFERENCE_AHEAD, lockstep)?,
        topic(lead, &bus::REFERENCE, false)?,
    ];
    let poses = if lockstep {
        Subscriber::open(node, &bus::POSE)?
    } else {
        Subscriber::open_polled(node, &bus::POSE)?
    };
    let states = Subscriber::open_polled(node, &bus::RUN_STATE)?;
    // A restarted reference starts from the run's newest pose (the subscriber's history).
    let mut newest = None;
    while let Some(pose) = poses.receive()? {
        newest = Some(pose);
    }
    for topic in &mut topics {
        topic.publish(newest.map(|p| p.tick))?;
    }
    skeleton.announce_ready();
    let waiter = skeleton.waiter();
    let mut wake_at = monotonic_ns() + period_ns;
    while !stop.load(Ordering::SeqCst) {
        if lockstep {
            poses.wait(Duration::from_millis(100))?;
        } else if !waiter.sleep_to(wake_at, SLICE) {
            continue;
        }
        let mut newest = None;
        while let Some(pose) = poses.receive()? {
            newest = Some(pose);
        }
        if let Some(pose) = newest {
            for topic in &mut topics {
                topic.publish(Some(pose.tick))?;
            }
            wake_at = next_mid_phase_ns(pose.stamp_ns, period_ns, monotonic_ns() + 1);
        } else {
            wake_at = monotonic_ns() + period_ns / 2;
        }
        if run_over(&states)? {
            return Ok(());
        }
    }
    Ok(())
}
