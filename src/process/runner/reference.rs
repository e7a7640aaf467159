//! The reference's runner: publishes the [`ReferenceNode`]'s samples ahead of their ticks.
//!
//! - Real time: [`LEAD`] ticks ahead, at the middle of each tick (half a period after the newest
//!   pose), without waking anyone: it never runs at the loop's critical instant, when the pose has
//!   gone out and the command is on its way back, and the controller reads it with the next pose.
//! - Lockstep: sample k+1 as soon as pose k is out, waking the controller, since the next pose
//!   follows at once.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use crate::config::Role;
use crate::node::reference::ReferenceNode;
use crate::process::bus::{self, Publisher, Subscriber};
use crate::process::cli::{Failure, ProcessSetup};
use crate::process::clock::{monotonic_ns, next_mid_phase_ns};
use crate::process::runner::{Cadence, Skeleton, run_over};
use crate::wire::samples;

/// Real time: how many ticks ahead of the newest pose the reference is published (a late wake-up
/// of up to a period and a half costs nothing).
const LEAD: u64 = 2;
/// Longest single sleep, so that a stop request is seen promptly.
const SLICE: Duration = Duration::from_millis(100);

/// The reference of a run, until the plant announces the end or a stop is requested.
pub fn run(setup: &ProcessSetup, cadence: Cadence, stop: &AtomicBool) -> Result<(), Failure> {
    let skeleton = Skeleton::open(setup, Role::Reference)?;
    let (node, period_ns) = (skeleton.node(), skeleton.period_ns());
    let mut reference = ReferenceNode::new(&setup.scenario);
    let references = Publisher::open(node, &bus::REFERENCE)?;
    let lockstep = cadence == Cadence::Lockstep;
    let publish = |samples: Vec<samples::Reference>| -> Result<(), Failure> {
        for sample in samples {
            if lockstep {
                references.send(sample)?;
            } else {
                references.send_quietly(sample)?;
            }
        }
        Ok(())
    };
    let poses = if lockstep {
        Subscriber::open(node, &bus::POSE)?
    } else {
        Subscriber::open_polled(node, &bus::POSE)?
    };
    let states = Subscriber::open_polled(node, &bus::RUN_STATE)?;
    let lead = if lockstep { 1 } else { LEAD };
    publish(reference.through(lead - 1, LEAD, monotonic_ns()))?;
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
            publish(reference.through(pose.tick + lead, LEAD, monotonic_ns()))?;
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
