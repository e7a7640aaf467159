//! The `bridge` program: carries a run's read-only topics to other machines over Zenoh, for
//! remote monitors (`monitor --remote`). Started by `supervisor --remote ENDPOINT` as one more
//! process of the set.
//!
//! On the iceoryx2 side it is a plain polled subscriber of pose, reference, status, run state,
//! command and applied: it opens no publisher, and the loop's publishers notify nobody for it. It wakes once a tick, at
//! the middle of the tick (away from the loop's critical instant: pose out, command back), takes
//! what is new and queues it for a sending thread; a slow network costs samples (oldest first),
//! never the loop. On the Zenoh side it declares only publishers and liveliness tokens: no
//! subscriber, no queryable, so nothing a remote peer puts can reach the run; and its access
//! control (session.rs) drops every put and token a remote peer sends, so none reaches another
//! monitor either. Its samples carry its session's id, which its token
//! `neuroadaptive/<run>/bridge/<id>` names: what monitors check. It ends once it has forwarded
//! the run's final state, or on SIGTERM. See docs/remote.md.

use std::fmt::Debug;
use std::path::Path;
use std::sync::atomic::Ordering;
use std::time::Duration;

use iceoryx2::prelude::ZeroCopySend;
use zenoh::Wait;

use crate::process::bus::{self, Subscriber};
use crate::process::cli::{Failure, ProcessSetup, stop_flag};
use crate::process::clock::{monotonic_ns, next_mid_phase_ns, sleep_until_ns};
use crate::process::remote::forwarder::Forwarder;
use crate::process::remote::keys::{RemoteTopic, bridge_id_token, bridge_token, period_token};
use crate::process::remote::session::{self, Side};
use crate::say;
use crate::wire::samples::{self, Applied, Command, Pose, Reference, RunState, Status};

/// Longest sleep, so that SIGTERM is seen promptly whatever the tick period.
const LONGEST_SLEEP_NS: u64 = 100_000_000;
/// At the end, how long the link gets to take what is queued, and then to carry the last samples
/// out before the session closes (well inside the supervisor's 3 s between SIGTERM and SIGKILL).
const LINGER: Duration = Duration::from_millis(200);

/// The run's topics it forwards, polled.
struct Feeds {
    poses: Subscriber<Pose>,
    references: Subscriber<Reference>,
    statuses: Subscriber<Status>,
    states: Subscriber<RunState>,
    commands: Subscriber<Command>,
    applied: Subscriber<Applied>,
}

/// Queues every pending sample of one topic; returns the newest.
fn forward<T: Debug + Copy + ZeroCopySend + bytemuck::Pod + 'static>(
    subscriber: &Subscriber<T>,
    topic: RemoteTopic,
    forwarder: &Forwarder,
) -> Result<Option<T>, Failure> {
    let mut newest = None;
    while let Some(sample) = subscriber.receive()? {
        forwarder.offer(topic, samples::to_bytes(&sample));
        newest = Some(sample);
    }
    Ok(newest)
}

/// Runs the bridge of `setup`'s run, listening on the Zenoh endpoint `listen` (with Zenoh's own
/// configuration file `zenoh_config` under it), until the run's final state is forwarded or
/// SIGTERM.
pub fn serve(
    setup: &ProcessSetup,
    listen: &str,
    zenoh_config: Option<&Path>,
) -> Result<(), Failure> {
    let stop = stop_flag()?;
    let node = bus::node(&setup.run, "bridge")?;
    let feeds = Feeds {
        poses: Subscriber::open_polled(&node, &bus::POSE)?,
        references: Subscriber::open_polled(&node, &bus::REFERENCE)?,
        statuses: Subscriber::open_polled(&node, &bus::STATUS)?,
        states: Subscriber::open_polled(&node, &bus::RUN_STATE)?,
        commands: Subscriber::open_polled(&node, &bus::COMMAND)?,
        applied: Subscriber::open_polled(&node, &bus::APPLIED)?,
    };
    let session = session::open(Side::Bridge, "--listen", listen, zenoh_config)?;
    let forwarder = Forwarder::start(&session, &setup.run).map_err(Failure::runtime)?;
    let tokens = [
        bridge_token(&setup.run),
        // Who the bridge is: the id its samples carry.
        bridge_id_token(&setup.run, &session.zid()),
        // The run's period, for the simulated time a remote monitor shows.
        period_token(&setup.run, setup.scenario.timing.period_s),
    ]
    .into_iter()
    .map(|key| {
        let declared = session.liveliness().declare_token(&key).wait();
        declared.map_err(|e| Failure::runtime(format!("declaring the liveliness token {key}: {e}")))
    })
    .collect::<Result<Vec<_>, _>>()?;
    setup.announce_ready("bridge");

    let period_ns = (setup.scenario.timing.period_s * 1e9) as u64;
    let mut newest_pose: Option<Pose> = None;
    while !stop.load(Ordering::SeqCst) {
        newest_pose = forward(&feeds.poses, RemoteTopic::Pose, &forwarder)?.or(newest_pose);
        forward(&feeds.references, RemoteTopic::Reference, &forwarder)?;
        forward(&feeds.statuses, RemoteTopic::Status, &forwarder)?;
        forward(&feeds.commands, RemoteTopic::Command, &forwarder)?;
        forward(&feeds.applied, RemoteTopic::Applied, &forwarder)?;
        // The run state last: the final state follows the run's last samples.
        let state = forward(&feeds.states, RemoteTopic::RunState, &forwarder)?;
        if state.is_some_and(|s| !s.is_running()) {
            break;
        }
        // Next look: the middle of the next tick (of the pose grid once a pose has come).
        let now = monotonic_ns();
        let anchor = newest_pose.map_or(now, |p| p.stamp_ns);
        let wake = next_mid_phase_ns(anchor, period_ns, now + 1);
        sleep_until_ns(wake.min(now + LONGEST_SLEEP_NS));
    }
    let totals = forwarder.finish(LINGER);
    std::thread::sleep(LINGER);
    drop(tokens);
    let _ = session.close().wait();
    say!("bridge: {}", totals.line());
    Ok(())
}
