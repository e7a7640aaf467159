//! A ROS 2 robot as the plant's [`Robot`] (`[ros2.robot]`): each tick's command goes to the
//! robot's `cmd_vel` the moment it comes (the plant's hold, braking step or the standby's at the
//! tick's deadline, when it did not), and the pose of a tick is the robot's newest `odom` when the tick
//! starts. Odometry the tick cannot trust leaves the pose where it was and flags the tick
//! [`flags::ODOMETRY_STALE`] (the controller does not answer it, so the estimator never learns
//! from it; the plant holds, then brakes): older than `odometry_timeout_s` by its stamp (late:
//! measured long ago; ROS 2 clocks are synchronised), or taken from DDS that long ago (silent:
//! nothing new came), or stamped before the last command was sent (it cannot show that
//! command's effect: the robot or the link was slower than a tick). The robot is the first
//! writer of `odom` whose odometry was used: another's is refused (as the controller slot
//! refuses a foreign answer), unless the robot has been silent for a second. The heading is unwrapped across ticks (odometry gives it in
//! (−π, π]; the estimator learns from its differences). When the plant ends, the robot is told
//! to stop.

use std::time::{Duration, Instant};

use crate::config::ros2::{CmdVel, Ros2Robot as RobotConfig};
use crate::node::plant::Robot;
use crate::paper::flags;
use crate::paper::robot::{Command, Pose, wrap_angle};
use crate::process::bus::RunName;
use crate::process::cli::Failure;
use crate::process::clock::monotonic_ns;

use super::answers::WriterBinding;
use super::mapping::{self, BASE_FRAME, StampClock};
use super::msgs::{Header, Odometry, Twist, TwistStamped};
use super::participant::{self, Participant, Publisher, Qos, Received, Subscription};

pub const CMD_VEL_TOPIC: &str = "cmd_vel";
pub const ODOM_TOPIC: &str = "odom";
/// How many times the stop is sent when the plant ends (best effort against a lost message).
const STOP_REPEATS: usize = 3;

/// The robot's velocity input, in the type it takes.
enum CmdVelPublisher {
    Twist(Publisher<Twist>),
    Stamped(Publisher<TwistStamped>),
}

impl CmdVelPublisher {
    fn send(&mut self, command: Command, clock: &StampClock) {
        let twist = Twist::unicycle(command.v, command.w);
        match self {
            CmdVelPublisher::Twist(publisher) => publisher.publish(twist),
            CmdVelPublisher::Stamped(publisher) => publisher.publish(TwistStamped {
                header: Header {
                    stamp: clock.time(monotonic_ns()),
                    frame_id: BASE_FRAME.into(),
                },
                twist,
            }),
        }
    }
}

/// The newest odometry: when it was taken from DDS (this machine's CLOCK_MONOTONIC; within a
/// tick of its arrival, as odometry is taken at every tick) and its stamp (the robot's clock).
#[derive(Debug, Clone, Copy)]
struct Fix {
    x: f64,
    y: f64,
    yaw: f64,
    received_ns: u64,
    stamp_ns: i64,
}

/// What the robot's link did over the run, for the plant's report.
#[derive(Debug, Default)]
struct LinkRecord {
    odometry: u64,
    refused: u64,
    stale_ticks: u64,
    /// Age of the odometry used, per tick: the system clock minus its stamp (ns; the robot's
    /// clock, so a link's delay only when the robot is on this machine or its clock is synced).
    ages_ns: Vec<i64>,
    /// From a command sent to the stamp of the first odometry after it (ns; the robot's
    /// reaction and the link's delay, on the same two clocks).
    reactions_ns: Vec<i64>,
    /// The command whose reaction is not measured yet.
    awaiting_reaction: bool,
}

/// A robot on ROS 2, one tick at a time.
pub struct Ros2Robot {
    participant: Participant,
    cmd_vel: CmdVelPublisher,
    odom: Subscription<Odometry>,
    clock: StampClock,
    timeout_ns: u64,
    tick: u64,
    newest: Option<Fix>,
    pose: Pose,
    stale: bool,
    /// The robot's odometry writer (another one's odometry is refused).
    odometry_writer: WriterBinding,
    /// The last command sent to the robot, and when (system clock, ns): a tick's odometry must
    /// be stamped after it.
    last_sent: Option<(Command, i64)>,
    record: LinkRecord,
}

impl std::fmt::Debug for Ros2Robot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ros2Robot")
            .field("node", &self.participant.node_name())
            .field("tick", &self.tick)
            .field("pose", &self.pose)
            .field("stale", &self.stale)
            .finish()
    }
}

impl Ros2Robot {
    /// Joins the robot's namespace and waits (up to `config.wait_s`) for its first odometry and
    /// a reader of `cmd_vel`.
    pub fn connect(
        config: &RobotConfig,
        run: &RunName,
        stop: &std::sync::atomic::AtomicBool,
    ) -> Result<Self, Failure> {
        let (domain, namespace) = participant::place(&config.namespace)?;
        let mut participant =
            Participant::join(domain, &namespace, &participant::node_name("plant", run))?;
        let depth = Qos::Reliable { depth: 10 };
        let cmd_vel = match config.cmd_vel {
            CmdVel::Twist => CmdVelPublisher::Twist(participant.publisher(CMD_VEL_TOPIC, depth)?),
            CmdVel::TwistStamped => {
                CmdVelPublisher::Stamped(participant.publisher(CMD_VEL_TOPIC, depth)?)
            }
        };
        let odom = participant.subscription(ODOM_TOPIC, Qos::SensorData)?;
        let mut robot = Ros2Robot {
            participant,
            cmd_vel,
            odom,
            clock: StampClock::of_this_machine(),
            timeout_ns: (config.odometry_timeout_s * 1e9) as u64,
            tick: 0,
            newest: None,
            pose: Pose::default(),
            stale: true,
            last_sent: None,
            odometry_writer: WriterBinding::default(),
            record: LinkRecord::default(),
        };
        robot.wait_for_robot(config, domain, &namespace, stop)?;
        Ok(robot)
    }

    fn wait_for_robot(
        &mut self,
        config: &RobotConfig,
        domain: u16,
        namespace: &str,
        stop: &std::sync::atomic::AtomicBool,
    ) -> Result<(), Failure> {
        let started = Instant::now();
        let where_ = format!("in {namespace} on ROS 2 domain {domain}");
        eprintln!(
            "plant: waiting for the ROS 2 robot {where_} (odometry on {ODOM_TOPIC}, a subscriber of {CMD_VEL_TOPIC})"
        );
        loop {
            self.take_odometry()?;
            if let Some(fix) = self.newest
                && self.participant.readers_of(CMD_VEL_TOPIC) > 0
            {
                self.pose = Pose {
                    x: fix.x,
                    y: fix.y,
                    theta: fix.yaw,
                };
                eprintln!(
                    "plant: found the ROS 2 robot {where_} after {:.1} s, at x {:.3} m, y {:.3} m, θ {:.3} rad",
                    started.elapsed().as_secs_f64(),
                    fix.x,
                    fix.y,
                    fix.yaw
                );
                let age_s = (mapping::system_time_ns() - fix.stamp_ns) as f64 * 1e-9;
                if age_s.abs() > config.odometry_timeout_s {
                    eprintln!(
                        "plant: the robot's odometry is {age_s:.3} s old by its stamp (ros2.robot.odometry_timeout_s = {}): ticks will be flagged odometry_stale while it is; is the robot's clock synchronised with this machine's?",
                        config.odometry_timeout_s
                    );
                }
                return Ok(());
            }
            if stop.load(std::sync::atomic::Ordering::SeqCst) {
                return Err(Failure::runtime(
                    "stopped while waiting for the ROS 2 robot",
                ));
            }
            if started.elapsed() > Duration::from_secs_f64(config.wait_s) {
                return Err(Failure::runtime(format!(
                    "no ROS 2 robot {where_} within {} s (ros2.robot.wait_s): {}",
                    config.wait_s,
                    match self.newest {
                        None => format!("no odometry came on {ODOM_TOPIC}"),
                        Some(_) => format!("nothing subscribes to {CMD_VEL_TOPIC}"),
                    }
                )));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn send(&mut self, command: Command) {
        self.last_sent = Some((command, mapping::system_time_ns()));
        self.record.awaiting_reaction = true;
        self.cmd_vel.send(command, &self.clock);
    }

    /// Takes every odometry message that came; the newest finite one is kept.
    fn take_odometry(&mut self) -> Result<(), Failure> {
        while let Some(received) = self.odom.take()? {
            let now = monotonic_ns();
            let Received::Message(odometry, writer) = received else {
                self.record.refused += 1;
                continue;
            };
            let (x, y, yaw) = mapping::planar_pose(&odometry);
            let finite = x.is_finite() && y.is_finite() && yaw.is_finite();
            if !(finite && self.odometry_writer.admits(writer, now)) {
                self.record.refused += 1;
                continue;
            }
            self.odometry_writer.bind(writer, now);
            self.record.odometry += 1;
            self.newest = Some(Fix {
                x,
                y,
                yaw,
                received_ns: now,
                stamp_ns: i64::from(odometry.header.stamp.sec) * 1_000_000_000
                    + i64::from(odometry.header.stamp.nanosec),
            });
        }
        Ok(())
    }
}

impl Robot for Ros2Robot {
    fn measure(&mut self) {
        if let Err(e) = self.take_odometry() {
            eprintln!("plant: reading the robot's odometry: {}", e.message);
        }
        let (now, system_now) = (monotonic_ns(), mapping::system_time_ns());
        let fresh = self.newest.filter(|fix| {
            now.saturating_sub(fix.received_ns) <= self.timeout_ns
                && system_now - fix.stamp_ns <= self.timeout_ns as i64
                && self
                    .last_sent
                    .is_none_or(|(_, sent_ns)| fix.stamp_ns >= sent_ns)
        });
        self.stale = fresh.is_none();
        match fresh {
            Some(fix) => {
                self.record.ages_ns.push(system_now - fix.stamp_ns);
                if let Some((_, sent_ns)) = self.last_sent
                    && self.record.awaiting_reaction
                {
                    self.record.reactions_ns.push(fix.stamp_ns - sent_ns);
                    self.record.awaiting_reaction = false;
                }
                // The heading's turns are the run's own: odometry gives it in (−π, π].
                let theta = self.pose.theta + wrap_angle(fix.yaw - self.pose.theta);
                self.pose = Pose {
                    x: fix.x,
                    y: fix.y,
                    theta,
                };
            }
            None => self.record.stale_ticks += 1,
        }
    }

    fn pose(&self) -> Pose {
        self.pose
    }

    fn tick(&self) -> u64 {
        self.tick
    }

    fn flags(&self) -> u32 {
        match self.stale {
            true => flags::ODOMETRY_STALE,
            false => 0,
        }
    }

    fn command_came(&mut self, command: Command) {
        self.send(command);
    }

    /// What the plant applies over the interval goes to the robot at the interval's end only
    /// when it is not what the robot has (the braking step, the standby's): the robot goes on
    /// with its last command by itself (a hold sends nothing), and the next tick, measured at
    /// once, cannot show a command sent now (it is flagged, and the one after it is not).
    fn step(&mut self, command: Command) {
        if self.last_sent.is_none_or(|(sent, _)| sent != command) {
            self.send(command);
        }
        self.tick += 1;
    }

    fn report(&mut self) -> Option<String> {
        let record = &mut self.record;
        Some(format!(
            "ROS 2 robot: {} odometry messages ({} refused), {} ticks with stale odometry; odometry's age at its tick (system clock minus its stamp) {}; command sent to the next odometry's stamp {}",
            record.odometry,
            record.refused,
            record.stale_ticks,
            super::percentiles(&mut record.ages_ns),
            super::percentiles(&mut record.reactions_ns),
        ))
    }
}

impl Drop for Ros2Robot {
    /// Whatever ended the plant, the robot is told to stop.
    fn drop(&mut self) {
        for _ in 0..STOP_REPEATS {
            self.cmd_vel.send(Command::default(), &self.clock);
        }
        // Reliable writers hand over what they hold before the participant goes.
        std::thread::sleep(Duration::from_millis(50));
    }
}
