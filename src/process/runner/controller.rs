//! The controller's runner: woken when a pose, a reference or a run state arrives (or, with
//! `wait = "spin"`, polling in a window around the moment the next pose is due), it feeds the
//! [`ControllerNode`], sends the command the moment it is decided, then publishes the status and
//! checkpoints after the node's deferred work.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::config::{ControllerKind, Role};
use crate::node::controller::{ControllerNode, Mode};
use crate::process::bus::{self, CheckpointPublisher, CheckpointSubscriber, Publisher, Subscriber};
use crate::process::cli::{Failure, ProcessSetup};
use crate::process::clock::monotonic_ns;
use crate::process::runner::{Skeleton, run_over};
use crate::process::wait::{Events, Waiter, poll_window};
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

/// The controller's ports: the command it sends, the status and checkpoints it publishes (the
/// standby none), the samples it takes in.
pub(super) struct ControllerPorts {
    pub(super) commands: Publisher<samples::Command>,
    pub(super) statuses: Option<Publisher<samples::Status>>,
    pub(super) poses: Subscriber<samples::Pose>,
    /// `neuroadaptive/reference_ahead`: the horizon of reference samples ahead of the poses.
    pub(super) references: Subscriber<samples::Reference>,
    pub(super) states: Subscriber<samples::RunState>,
    /// What the plant applied over each interval (sent before the next pose, waking nobody).
    pub(super) applied: Subscriber<samples::Applied>,
}

impl ControllerPorts {
    pub(super) fn open(skeleton: &Skeleton<'_>, standby: bool) -> Result<Self, Failure> {
        let (node, role) = (skeleton.node(), skeleton.role());
        let topic = match standby {
            true => &bus::STANDBY_COMMAND,
            false => &bus::COMMAND,
        };
        // Only the publisher limit means another one holds the slot; any other failure says
        // what it was.
        let commands = Publisher::open(node, topic).map_err(|e| match e.is_publisher_limit() {
            true => Failure::runtime(format!(
                "run `{}` already has a {role} (only one may publish on {}): {e}",
                skeleton.setup().run,
                topic.name
            )),
            false => Failure::from(e),
        })?;
        Ok(ControllerPorts {
            commands,
            // The standby reports nothing: the run's status and checkpoints are the controller's.
            statuses: match standby {
                true => None,
                false => Some(Publisher::open(node, &bus::STATUS)?),
            },
            poses: Subscriber::open(node, &bus::POSE)?,
            // The horizon sent before it joined too (a restart, a standby started later).
            references: Subscriber::open_with_history(
                node,
                &bus::REFERENCE_AHEAD,
                skeleton.setup().scenario.reference.horizon_ticks as usize + 1,
            )?,
            states: Subscriber::open(node, &bus::RUN_STATE)?,
            applied: Subscriber::open(node, &bus::APPLIED)?,
        })
    }
}

/// The controller of a run, until the plant announces the end or a stop is requested.
pub fn run(
    setup: &ProcessSetup,
    options: ControllerOptions,
    stop: &AtomicBool,
) -> Result<(), Failure> {
    // `[ros2.controller]`: a ROS 2 node decides; the standby and the harness's echo run the
    // project's own law.
    if let Some(slot) = &setup.scenario.ros2.controller
        && !options.standby
        && options.law.is_none()
        && options.mode == Mode::Control
    {
        return ros2_slot(setup, slot, stop);
    }
    let mut scenario = setup.scenario.clone();
    if let Some(law) = options.law {
        scenario.controller.kind = law;
    }
    let role = match options.standby {
        true => Role::Standby,
        false => Role::Controller,
    };
    let skeleton = Skeleton::open(setup, role)?;
    let ports = ControllerPorts::open(&skeleton, options.standby)?;
    let waitset = bus::waitset()?;
    let events = Events::attach(&waitset, &[&ports.poses, &ports.references, &ports.states])?;
    let wall_period_s = options.wall_period_s.unwrap_or(scenario.timing.period_s);
    let period_ns = (wall_period_s * 1e9) as u64;
    let mut node =
        ControllerNode::new(&scenario, setup.seed, options.mode).at_wall_period(period_ns);
    if options.standby {
        node = node.as_standby();
    }
    let checkpoints = start(&skeleton, &mut node, options.resume)?;
    // `wait = "spin"`: the next pose is due a period after the last one; poll for it from the
    // window before that, on a timer, instead of waking on its event.
    let window = skeleton.poll_window();
    let waiter = Waiter::new(window.map(|w| poll_window::under_half_period(w, period_ns)));
    let mut serving = Serving {
        ports: &ports,
        events: &events,
        waiter,
        node,
        checkpoints,
        period_ns,
    };
    serving.serve(stop)?;
    serving.waiter.print_report();
    if let Some(report) = serving.node.catch_up_report() {
        eprintln!("{role}: {report}");
    }
    Ok(())
}

#[cfg(feature = "ros2")]
fn ros2_slot(
    setup: &ProcessSetup,
    slot: &crate::config::ros2::Ros2ControllerSlot,
    stop: &AtomicBool,
) -> Result<(), Failure> {
    crate::process::runner::ros2_slot::run(setup, slot, stop)
}

#[cfg(not(feature = "ros2"))]
fn ros2_slot(
    _setup: &ProcessSetup,
    _slot: &crate::config::ros2::Ros2ControllerSlot,
    _stop: &AtomicBool,
) -> Result<(), Failure> {
    Err(Failure::bad_input(
        "[ros2.controller]: this controller was built without the `ros2` feature (cargo build --release --features ros2)".to_string(),
    ))
}

/// Announces the controller ready, resuming first from the run's latest checkpoint with
/// `resume`; returns the publisher of its checkpoints, if its law has any.
fn start(
    skeleton: &Skeleton<'_>,
    node: &mut ControllerNode,
    resume: bool,
) -> Result<Option<CheckpointPublisher>, Failure> {
    let checkpoint_source = match resume {
        true => Some(CheckpointSubscriber::open(skeleton.node())?),
        false => None,
    };
    skeleton.announce_ready();
    if let Some(source) = &checkpoint_source {
        self::resume(source, node, skeleton.role())?;
    }
    drop(checkpoint_source);
    Ok(match node.checkpoint_len() {
        0 => None,
        len => Some(CheckpointPublisher::open(skeleton.node(), len)?),
    })
}

/// The controller's loop over its ports.
struct Serving<'a, 'e> {
    ports: &'a ControllerPorts,
    events: &'a Events<'e, 'e>,
    waiter: Waiter,
    node: ControllerNode,
    checkpoints: Option<CheckpointPublisher>,
    /// The wall-clock period of the poses.
    period_ns: u64,
}

impl Serving<'_, '_> {
    /// Answers every pose until the plant announces the end or a stop is requested.
    fn serve(&mut self, stop: &AtomicBool) -> Result<(), Failure> {
        let mut next_pose_due_ns: Option<u64> = None;
        while !stop.load(Ordering::SeqCst) {
            let polled = match next_pose_due_ns.take() {
                Some(due) => self.poll_for_pose(due, stop)?,
                None => None,
            };
            if polled.is_none() {
                // Wakes on any of the three inputs (or after 100 ms, to see a stop request).
                self.waiter
                    .sleep_on(self.events, Duration::from_millis(100))?;
            }
            self.take_in(polled)?;
            next_pose_due_ns = self.answer()?;
            if run_over(&self.ports.states)? {
                return Ok(());
            }
        }
        Ok(())
    }

    /// With a poll window: polls for the pose due at `due_ns` (see [`Waiter::poll_around`]),
    /// rehearsing the step first. Once per pose: a pose that never comes (a stopped plant)
    /// costs one window.
    fn poll_for_pose(
        &mut self,
        due_ns: u64,
        stop: &AtomicBool,
    ) -> Result<Option<samples::Pose>, Failure> {
        let (node, poses) = (&mut self.node, &self.ports.poses);
        Ok(self
            .waiter
            .poll_around(due_ns, &mut || node.warm_up(), stop, || poses.receive())?)
    }

    /// Offers the node what came: the polled pose, the references, the poses, then what the
    /// plant applied.
    fn take_in(&mut self, polled: Option<samples::Pose>) -> Result<(), Failure> {
        let now = monotonic_ns();
        if let Some(pose) = polled {
            self.node.offer_pose(pose, now);
        }
        while let Some(reference) = self.ports.references.receive()? {
            self.node.offer_reference(reference, now);
        }
        while let Some(pose) = self.ports.poses.receive()? {
            self.node.offer_pose(pose, now);
        }
        // After the poses: the plant sent Applied of tick k−1 before pose k.
        while let Some(sample) = self.ports.applied.receive()? {
            self.node.offer_applied(sample);
        }
        Ok(())
    }

    /// Sends each command the moment it is decided, then the status and checkpoint after the
    /// node's deferred work; returns when the next pose is due, if a step finished.
    fn answer(&mut self) -> Result<Option<u64>, Failure> {
        let clock = monotonic_ns;
        let mut next_pose_due_ns = None;
        while let Some(command) = self.node.process(&clock) {
            self.ports.commands.send(command)?;
            let Some(finished) = self.node.postprocess(&clock) else {
                break;
            };
            next_pose_due_ns = Some(finished.status.pose_stamp_ns + self.period_ns);
            // The status goes out after the deferred work: whoever it wakes then does not
            // compete with the plant (woken by the command) or with that work for a CPU.
            if let Some(statuses) = &self.ports.statuses {
                statuses.send(finished.status)?;
            }
            if let (Some(publisher), Some((header, state))) =
                (&self.checkpoints, finished.checkpoint)
            {
                publisher.send(header, state)?;
            }
        }
        Ok(next_pose_due_ns)
    }
}
