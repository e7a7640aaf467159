//! The controller's runner: woken by a WaitSet when a pose, a reference or a run state arrives
//! (or, with `wait = "spin"`, polling from the window before the next pose is due), it feeds the
//! [`ControllerNode`], sends the command the moment it is decided, then publishes the status and
//! checkpoints after the node's deferred work.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::config::{ControllerKind, Role};
use crate::node::controller::{ControllerNode, Mode};
use crate::process::bus::{self, CheckpointPublisher, CheckpointSubscriber, Publisher, Subscriber};
use crate::process::cli::{Failure, ProcessSetup};
use crate::process::clock::{monotonic_ns, sleep_until_ns};
use crate::process::spin::SpinMeter;
use crate::wire::samples;

/// How long a resuming controller waits for the checkpoint.
const CHECKPOINT_WAIT: Duration = Duration::from_secs(2);

/// What the controller's command line chooses besides the common flags.
#[derive(Debug, Clone, Copy)]
pub struct ControllerOptions {
    pub mode: Mode,
    /// Resume from the latest checkpoint the supervisor hands over (a restart mid-run).
    pub resume: bool,
    /// The wall-clock period of the poses when it is not the scenario's T (the latency harness's
    /// `--period-ms`): where a spinning controller expects the next pose.
    pub wall_period_s: Option<f64>,
    /// Run as the standby (`--standby`): publish on the standby's command service, no status
    /// and no checkpoints, and learn from whatever the plant applied.
    pub standby: bool,
    /// The law to run instead of the scenario's `controller.kind` (`--law`).
    pub law: Option<ControllerKind>,
}

/// Restores the latest checkpoint of the run (which the supervisor hands over once this process
/// is ready); returns the tick it was taken at. `role` names this process in what it prints.
fn resume(
    checkpoints: &CheckpointSubscriber,
    node: &mut ControllerNode,
    role: Role,
) -> Result<Option<u64>, Failure> {
    let mut state = Vec::with_capacity(node.checkpoint_len());
    let started = Instant::now();
    while started.elapsed() < CHECKPOINT_WAIT {
        if let Some(header) = checkpoints.latest(&mut state)? {
            node.restore(&header, &state)
                .map_err(|e| Failure::runtime(e.to_string()))?;
            eprintln!(
                "{role}: resumed from the checkpoint of tick {}",
                header.tick
            );
            return Ok(Some(header.tick));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    eprintln!(
        "{role}: no checkpoint within {CHECKPOINT_WAIT:?}; starting from the initial weights"
    );
    Ok(None)
}

/// The controller of a run, until the plant announces the end or a stop is requested.
pub fn run(
    setup: &ProcessSetup,
    options: ControllerOptions,
    stop: &AtomicBool,
) -> Result<(), Failure> {
    let mut scenario = setup.scenario.clone();
    if let Some(law) = options.law {
        scenario.controller.kind = law;
    }
    let scenario = &scenario;
    let role = match options.standby {
        true => Role::Standby,
        false => Role::Controller,
    };
    let node = bus::node(&setup.run, role.as_str())?;
    let topic = match options.standby {
        true => &bus::STANDBY_COMMAND,
        false => &bus::COMMAND,
    };
    let commands = Publisher::open(&node, topic).map_err(|e| match e.is_publisher_limit() {
        true => Failure::runtime(format!(
            "run `{}` already has a {role} (only one may publish on {}): {e}",
            setup.run, topic.name
        )),
        false => Failure::from(e),
    })?;
    // The standby reports nothing: the run's status and checkpoints are the controller's.
    let statuses = match options.standby {
        true => None,
        false => Some(Publisher::open(&node, &bus::STATUS)?),
    };
    let poses = Subscriber::open(&node, &bus::POSE)?;
    let references = Subscriber::open(&node, &bus::REFERENCE)?;
    let states = Subscriber::open(&node, &bus::RUN_STATE)?;
    // What the plant applied over each interval (sent before the next pose, waking nobody).
    let applied = Subscriber::open(&node, &bus::APPLIED)?;
    let waitset = bus::waitset()?;
    let _pose_guard = poses.attach_to(&waitset)?;
    let _reference_guard = references.attach_to(&waitset)?;
    let _state_guard = states.attach_to(&waitset)?;

    let mut controller = ControllerNode::new(scenario, setup.seed, options.mode);
    if options.standby {
        controller = controller.as_standby();
    }
    let checkpoint_source = if options.resume {
        Some(CheckpointSubscriber::open(&node)?)
    } else {
        None
    };
    setup.announce_ready(role.as_str());
    if let Some(source) = &checkpoint_source {
        resume(source, &mut controller, role)?;
    }
    drop(checkpoint_source);
    let checkpoints = match controller.checkpoint_len() {
        0 => None,
        len => Some(CheckpointPublisher::open(&node, len)?),
    };
    let wall_period_s = options.wall_period_s.unwrap_or(scenario.timing.period_s);
    let period_ns = (wall_period_s * 1e9) as u64;
    // `wait = "spin"`: the next pose is due a period after the last one; poll for it from the
    // window before that, on a timer, instead of waking on its event. A window is less than
    // half a period: the poll never reaches back to the last pose.
    let mut spin = setup
        .realtime
        .then(|| scenario.realtime.profile(role.as_str())?.spin_window())
        .flatten()
        .map(|window| {
            SpinMeter::new(window.min(Duration::from_nanos((period_ns / 2).saturating_sub(1))))
        });
    let clock = monotonic_ns;
    let mut next_pose_due_ns: Option<u64> = None;
    while !stop.load(Ordering::SeqCst) {
        let spun = match (spin.as_mut(), next_pose_due_ns.take()) {
            (Some(meter), Some(due)) => {
                spin_for_pose(meter, due, &poses, &mut || controller.warm_up(), stop)?
            }
            _ => None,
        };
        if spun.is_none() {
            // Wakes on any of the three listeners (or after 100 ms, to see a stop request).
            bus::wait_for_wakeup(&waitset, Duration::from_millis(100))?;
            poses.drain_events()?;
            references.drain_events()?;
            states.drain_events()?;
        }
        let now = monotonic_ns();
        if let Some(pose) = spun {
            controller.offer_pose(pose, now);
        }
        while let Some(reference) = references.receive()? {
            controller.offer_reference(reference, now);
        }
        while let Some(pose) = poses.receive()? {
            controller.offer_pose(pose, now);
        }
        // After the poses: the plant sent Applied of tick k−1 before pose k.
        while let Some(sample) = applied.receive()? {
            controller.offer_applied(sample);
        }
        while let Some(command) = controller.process(&clock) {
            commands.send(command)?;
            let Some(finished) = controller.postprocess(&clock) else {
                break;
            };
            next_pose_due_ns = Some(finished.status.pose_stamp_ns + period_ns);
            // The status goes out after the deferred work: whoever it wakes then does not
            // compete with the plant (woken by the command) or with that work for a CPU.
            if let Some(statuses) = &statuses {
                statuses.send(finished.status)?;
            }
            if let (Some(publisher), Some((header, state))) = (&checkpoints, finished.checkpoint) {
                publisher.send(header, state)?;
            }
        }
        while let Some(state) = states.receive()? {
            if !state.is_running() {
                report_spin(spin.as_ref());
                return Ok(());
            }
        }
    }
    report_spin(spin.as_ref());
    Ok(())
}

/// Sleeps on a timer until the window before `due_ns`, rehearses the step (`warm_up`: its code
/// and data back in the caches), then polls for the pose until it comes or the window after
/// `due_ns` is over (then the caller waits on the pose's event, so a late pose is still
/// answered). Once per pose: a pose that never comes (a stopped plant) costs one window.
fn spin_for_pose(
    meter: &mut SpinMeter,
    due_ns: u64,
    poses: &Subscriber<samples::Pose>,
    warm_up: &mut dyn FnMut(),
    stop: &AtomicBool,
) -> Result<Option<samples::Pose>, Failure> {
    let window = meter.window_ns();
    let start = due_ns.saturating_sub(window);
    loop {
        let now = monotonic_ns();
        if now >= start || stop.load(Ordering::SeqCst) {
            break;
        }
        sleep_until_ns(start.min(now + 100_000_000));
    }
    warm_up();
    Ok(meter.spin(due_ns + window, || poses.receive())?)
}

fn report_spin(spin: Option<&SpinMeter>) {
    if let Some(meter) = spin {
        meter.print_report();
    }
}
