//! The controller slot filled by a ROS 2 node (`[ros2.controller]`): this process keeps the
//! slot's contract on the bus (pose k paired with reference k, `Command{k}` and `Status{k}` out,
//! the end of the run seen) and hands each tick to ROS 2 instead of computing it: `odom`,
//! `reference` and `heading` under the tick's own stamp, then the node's `cmd_vel`
//! (`TwistStamped`) naming that stamp, screened by the [`AnswerDesk`]. Waiting for an answer
//! ends when it comes, or when the next pose does (the tick is over; the plant has held or
//! braked by its own rule). The status's `compute_ns` is the DDS round trip: from the inputs
//! handed to DDS to the answer taken.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::config::Role;
use crate::config::ros2::Ros2ControllerSlot;
use crate::node::controller::diverged;
use crate::node::pairing::TickPairer;
use crate::paper::flags;
use crate::paper::robot::tracking_error;
use crate::process::bus;
use crate::process::cli::{Failure, ProcessSetup};
use crate::process::clock::monotonic_ns;
use crate::process::ros2::answers::AnswerDesk;
use crate::process::ros2::mapping::{self, StampClock};
use crate::process::ros2::msgs::{Odometry, TwistStamped, Vector3Stamped};
use crate::process::ros2::participant::{self, Participant, Publisher, Qos, Subscription, Wakeup};
use crate::process::runner::controller::ControllerPorts;
use crate::process::runner::{Skeleton, run_over};
use crate::process::wait::{Events, Waiter};
use crate::wire::samples;

/// The topics of the slot, in its namespace.
pub const ODOM_TOPIC: &str = "odom";
pub const REFERENCE_TOPIC: &str = "reference";
pub const HEADING_TOPIC: &str = "heading";
pub const ANSWER_TOPIC: &str = "cmd_vel";
/// What the node's inputs keep for a late reader (a tick's three messages and a few more).
const INPUT_DEPTH: usize = 10;
/// The longest sleep on DDS while an answer is awaited: how soon the next pose is seen when the
/// node does not answer.
const LONGEST_DDS_SLEEP: Duration = Duration::from_micros(200);

/// The slot's side of ROS 2: the node's inputs, its answers, and the waits on them.
struct Ros2Side {
    participant: Participant,
    odom: Publisher<Odometry>,
    reference: Publisher<Odometry>,
    heading: Publisher<Vector3Stamped>,
    answers: Subscription<TwistStamped>,
    wakeup: Wakeup,
    clock: StampClock,
}

impl Ros2Side {
    fn join(slot: &Ros2ControllerSlot, setup: &ProcessSetup) -> Result<Self, Failure> {
        let (domain, namespace) = participant::place(&slot.namespace)?;
        let name = participant::node_name("controller_slot", &setup.run);
        let mut participant = Participant::join(domain, &namespace, &name)?;
        let depth = Qos::Reliable { depth: INPUT_DEPTH };
        let odom = participant.publisher(ODOM_TOPIC, depth)?;
        let reference = participant.publisher(REFERENCE_TOPIC, depth)?;
        let heading = participant.publisher(HEADING_TOPIC, depth)?;
        let mut answers = participant.subscription(ANSWER_TOPIC, Qos::SensorData)?;
        let wakeup = Wakeup::new()?;
        wakeup.watch(&mut answers, 0)?;
        Ok(Ros2Side {
            participant,
            odom,
            reference,
            heading,
            answers,
            wakeup,
            clock: StampClock::of_this_machine(),
        })
    }

    /// Whether the node is there: a writer of answers, a reader of each input.
    fn node_found(&self) -> bool {
        let p = &self.participant;
        p.writers_on(ANSWER_TOPIC) > 0
            && [ODOM_TOPIC, REFERENCE_TOPIC, HEADING_TOPIC]
                .iter()
                .all(|topic| p.readers_of(topic) > 0)
    }

    /// Waits up to `slot.wait_s` for the node; an error that says where it was looked for.
    fn wait_for_node(&self, slot: &Ros2ControllerSlot, stop: &AtomicBool) -> Result<(), Failure> {
        let started = Instant::now();
        let patience = Duration::from_secs_f64(slot.wait_s);
        let where_ = format!(
            "in {} on ROS 2 domain {}",
            self.participant.namespace(),
            self.participant.domain()
        );
        eprintln!(
            "controller: waiting for the ROS 2 controller node {where_} (a publisher of {ANSWER_TOPIC}, subscribers of {ODOM_TOPIC}, {REFERENCE_TOPIC}, {HEADING_TOPIC})"
        );
        while !self.node_found() {
            if stop.load(Ordering::SeqCst) {
                return Ok(());
            }
            if started.elapsed() > patience {
                return Err(Failure::runtime(format!(
                    "no ROS 2 controller node {where_} within {} s (ros2.controller.wait_s): start yours, e.g. examples/ros2/run-node.sh nominal_controller_node.py SCENARIO",
                    slot.wait_s
                )));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        eprintln!(
            "controller: found the ROS 2 controller node {where_} after {:.1} s",
            started.elapsed().as_secs_f64()
        );
        Ok(())
    }

    /// Hands tick k's inputs to DDS under the tick's stamp.
    fn ask(
        &mut self,
        pose: &samples::Pose,
        reference: &samples::Reference,
        applied_before: &samples::Applied,
    ) -> crate::process::ros2::msgs::Time {
        let stamp = self.clock.time(pose.stamp_ns);
        self.reference
            .publish(mapping::reference_odometry(reference, stamp));
        self.heading
            .publish(mapping::headings(pose.theta, reference.theta, stamp));
        let mut odom = mapping::odometry(pose, applied_before, &self.clock);
        odom.header.stamp = stamp;
        self.odom.publish(odom);
        stamp
    }

    fn dropped(&self) -> u64 {
        self.odom.dropped() + self.reference.dropped() + self.heading.dropped()
    }
}

/// The slot of a run, until the plant announces the end or a stop is requested.
pub fn run(
    setup: &ProcessSetup,
    slot: &Ros2ControllerSlot,
    stop: &AtomicBool,
) -> Result<(), Failure> {
    let ros2 = Ros2Side::join(slot, setup)?;
    let skeleton = Skeleton::open(setup, Role::Controller)?;
    let ports = ControllerPorts::open(&skeleton, false)?;
    let waitset = bus::waitset()?;
    let events = Events::attach(&waitset, &[&ports.poses, &ports.references, &ports.states])?;
    ros2.wait_for_node(slot, stop)?;
    skeleton.announce_ready();
    let mut relay = Relay {
        ports: &ports,
        ros2,
        pairer: TickPairer::default(),
        desk: AnswerDesk::default(),
        rejected: 0,
        applied_before: samples::Applied::default(),
        last_sent: (0.0, 0.0),
        round_trips: Vec::new(),
        evaluation: setup.scenario.evaluation.clone(),
        over: false,
    };
    let outcome = relay.serve(&events, stop);
    relay.desk.close();
    eprintln!(
        "controller: ROS 2 answers: {}; DDS round trip {}; {} inputs rejected; {} messages to the node dropped",
        relay.desk.describe(),
        crate::process::ros2::percentiles(&mut relay.round_trips),
        relay.rejected,
        relay.ros2.dropped()
    );
    outcome
}

/// The slot's loop.
struct Relay<'a> {
    ports: &'a ControllerPorts,
    ros2: Ros2Side,
    pairer: TickPairer,
    desk: AnswerDesk,
    /// Inputs rejected by the pairing (bad stamps, stale ticks, untrusted poses, non-finite).
    rejected: u64,
    /// What the plant applied over the interval before the newest pose.
    applied_before: samples::Applied,
    /// The last command sent (held on a tick whose inputs are not finite).
    last_sent: (f64, f64),
    /// The DDS round trips of the ticks answered (ns), for the report at the end.
    round_trips: Vec<i64>,
    evaluation: crate::config::EvaluationConfig,
    /// The plant has announced the end of the run.
    over: bool,
}

impl Relay<'_> {
    fn serve(&mut self, events: &Events<'_, '_>, stop: &AtomicBool) -> Result<(), Failure> {
        let waiter = Waiter::new(None);
        while !stop.load(Ordering::SeqCst) {
            // Wakes on any of the three inputs (or after 100 ms, to see a stop request).
            waiter.sleep_on(events, Duration::from_millis(100))?;
            self.take_in()?;
            while let Some((pose, reference)) = self.pairer.take_pair() {
                self.answer(pose, reference, stop)?;
            }
            if self.over || run_over(&self.ports.states)? {
                return Ok(());
            }
        }
        Ok(())
    }

    /// Offers the pairing what came on the bus; true when a new pose came.
    fn take_in(&mut self) -> Result<bool, Failure> {
        let now = monotonic_ns();
        while let Some(reference) = self.ports.references.receive()? {
            self.rejected += u64::from(self.pairer.offer_reference(reference, now).is_err());
        }
        let mut new_pose = false;
        while let Some(pose) = self.ports.poses.receive()? {
            new_pose = true;
            self.rejected += u64::from(self.pairer.offer_pose(pose, now).is_err());
        }
        while let Some(applied) = self.ports.applied.receive()? {
            if applied.tick >= self.applied_before.tick {
                self.applied_before = applied;
            }
        }
        Ok(new_pose)
    }

    /// Tick k: asks the node and waits for its answer (or the next pose); sends the command
    /// and the status when it came.
    fn answer(
        &mut self,
        pose: samples::Pose,
        reference: samples::Reference,
        stop: &AtomicBool,
    ) -> Result<(), Failure> {
        let e = tracking_error(&pose.pose(), &reference.sample().pose);
        let e = [e.x, e.y, e.z];
        let finite =
            e.iter().all(|c| c.is_finite()) && reference.v.is_finite() && reference.w.is_finite();
        let before = Some(self.applied_before).filter(|a| a.tick.checked_add(1) == Some(pose.tick));
        let applied_before = before.unwrap_or_default();
        let asked_ns = monotonic_ns();
        let (v, w, tick_flags) = match finite {
            // Not asked: the law has nothing to act on; the last command is held, as the
            // project's controller does.
            false => {
                self.rejected += 1;
                (self.last_sent.0, self.last_sent.1, flags::INPUT_REJECTED)
            }
            true => {
                let stamp = self.ros2.ask(&pose, &reference, &applied_before);
                self.desk.ask(pose.tick, stamp);
                match self.await_answer(pose.tick, stop)? {
                    Some((v, w)) => (v, w, 0),
                    None => return Ok(()),
                }
            }
        };
        let answered_ns = monotonic_ns();
        let tick_flags = tick_flags
            | match diverged(&e, &self.evaluation) {
                true => flags::DIVERGED,
                false => 0,
            };
        self.last_sent = (v, w);
        self.ports.commands.send(samples::Command {
            tick: pose.tick,
            stamp_ns: answered_ns,
            v,
            w,
            flags: tick_flags,
            _pad: 0,
        })?;
        let round_trip_ns = answered_ns.saturating_sub(asked_ns);
        if finite {
            self.round_trips.push(round_trip_ns as i64);
        }
        if let Some(statuses) = &self.ports.statuses {
            statuses.send(samples::Status {
                tick: pose.tick,
                stamp_ns: monotonic_ns(),
                pose_stamp_ns: pose.stamp_ns,
                e,
                v,
                w,
                p_mean_diag: f64::NAN,
                weight_min: f64::NAN,
                weight_max: f64::NAN,
                tracked_weights: [f64::NAN; 3],
                t_hat_over_t: [f64::NAN; 2],
                compute_ns: round_trip_ns,
                deferred_ns: 0,
                rejected_inputs: self.rejected + self.desk.refused_total(),
                flags: tick_flags,
                caught_up_ticks: 0,
            })?;
        }
        Ok(())
    }

    /// The node's answer to `tick` (v, w), or None when the next pose came first, the run
    /// ended or a stop was requested.
    fn await_answer(
        &mut self,
        tick: u64,
        stop: &AtomicBool,
    ) -> Result<Option<(f64, f64)>, Failure> {
        loop {
            while let Some(received) = self.ros2.answers.take()? {
                if let Ok(answer) = self.desk.screen(received, monotonic_ns())
                    && answer.tick == tick
                {
                    return Ok(Some((answer.v, answer.w)));
                }
            }
            self.over = self.over || run_over(&self.ports.states)?;
            if self.take_in()? || self.over || stop.load(Ordering::SeqCst) {
                self.desk.close();
                return Ok(None);
            }
            self.ros2.wakeup.sleep(LONGEST_DDS_SLEEP)?;
        }
    }
}
