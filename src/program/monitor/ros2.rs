//! `monitor --ros2`: the run mirrored into the ROS 2 graph, as standard messages a ROS 2 user's
//! tools take as they come (`rviz2`, `ros2 topic echo`, `ros2 bag record`, any node). A tap of a
//! monitor like the Foxglove server: read-only towards the run (the monitor's polled
//! subscribers, no publisher of the run), and nothing it does with DDS reaches the loop: a
//! reader that stalls or floods costs this process, which never waits for one either.
//!
//! The node is `mirror_of_<run>` (a `-` of the run's name as `_`) in `--namespace`; its topics
//! (relative ones in that namespace) are in [`TOPICS`], and docs/ros2.md has them with their
//! rates and frames. Odometry pairs the plant's pose of tick k with the command the plant applied
//! from it, so it goes out when that command has come (microseconds after the pose).

pub mod diagnostics;

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use diagnostics::MirrorCounts;

use crate::process::bus::RunName;
use crate::process::cli::Failure;
use crate::process::ros2::mapping::{self, StampClock};
use crate::process::ros2::msgs::{
    DiagnosticArray, Header, Odometry, Path, PoseStamped, RosMessage, TfMessage, TwistStamped,
};
use crate::process::ros2::participant::{Participant, Publisher, Qos};
use crate::program::monitor::source::{AnySample, SampleTap};
use crate::view::trail::Trail;
use crate::view::{Health, RunView};
use crate::wire::samples::{Applied, Pose};

/// A topic of the mirror: its name, its ROS type, its QoS, how often, and in which frame.
#[derive(Debug, Clone, Copy)]
pub struct Topic {
    pub name: &'static str,
    pub type_name: fn() -> String,
    pub qos: Qos,
    pub rate: &'static str,
    pub frame: &'static str,
    pub what: &'static str,
}

/// Every topic the mirror publishes (docs/ros2.md's table is checked against it).
pub const TOPICS: [Topic; 8] = [
    Topic {
        name: "odom",
        type_name: Odometry::type_name,
        qos: Qos::SensorData,
        rate: "every tick",
        frame: "odom → base_link",
        what: "the plant's pose of the tick, and the command it applied from it",
    },
    Topic {
        name: "/tf",
        type_name: TfMessage::type_name,
        qos: TF_QOS,
        rate: "every tick",
        frame: "odom → base_link",
        what: "the transform at the plant's pose",
    },
    Topic {
        name: "reference/pose",
        type_name: PoseStamped::type_name,
        qos: Qos::SensorData,
        rate: "every tick",
        frame: "odom",
        what: "the reference of the tick (the figure of eight)",
    },
    Topic {
        name: "command/controller",
        type_name: TwistStamped::type_name,
        qos: Qos::SensorData,
        rate: "every tick answered",
        frame: "base_link",
        what: "the controller's command (v, w)",
    },
    Topic {
        name: "command/applied",
        type_name: TwistStamped::type_name,
        qos: Qos::SensorData,
        rate: "every tick",
        frame: "base_link",
        what: "the command the plant applied (the controller's, the standby's, held or braking)",
    },
    Topic {
        name: "path/robot",
        type_name: Path::type_name,
        qos: Qos::Latched,
        rate: "2 Hz",
        frame: "odom",
        what: "the robot's path so far (at most 512 poses, thinned evenly)",
    },
    Topic {
        name: "path/reference",
        type_name: Path::type_name,
        qos: Qos::Latched,
        rate: "2 Hz",
        frame: "odom",
        what: "the reference's path so far (at most 512 poses, thinned evenly)",
    },
    Topic {
        name: "/diagnostics",
        type_name: DiagnosticArray::type_name,
        qos: Qos::Reliable { depth: 10 },
        rate: "1 Hz",
        frame: "",
        what: "the run's health (its levels and values below)",
    },
];

/// `/tf`'s QoS: as tf2's broadcasters (reliable, the last 100).
const TF_QOS: Qos = Qos::Reliable { depth: 100 };
/// Points a path keeps at most: a full `nav_msgs/Path` is then about 40 kB.
const PATH_POINTS: usize = 512;
/// How often the paths go out, in the run's time.
const PATH_EVERY_NS: u64 = 500_000_000;
/// How often `/diagnostics` goes out.
const DIAGNOSTICS_EVERY: Duration = Duration::from_secs(1);
/// How often the mirror looks for new samples: within this of a tick, the tick is in ROS 2.
pub const POLL_EVERY: Duration = Duration::from_millis(5);
/// How long the mirror stays in the graph after the run's final state, so that readers get the
/// last messages.
pub const FINAL_GRACE: Duration = Duration::from_millis(500);
/// Poses kept while their applied command has not come (a second of the paper's run).
const POSES_PENDING: usize = 128;

/// The ROS 2 node's name for a run: `mirror_of_<run>`, each run of `-` as one `_` (ROS names
/// have letters, digits and single underscores).
pub fn node_name(run: &RunName) -> String {
    crate::process::ros2::participant::node_name("mirror", run)
}

/// Where the stamps' offset comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StampSource {
    /// The run is on this machine: its clock's offset to the system clock.
    ThisMachine,
    /// The run is on another machine: the first sample is taken to be now.
    Remote,
}

struct Publishers {
    odom: Publisher<Odometry>,
    tf: Publisher<TfMessage>,
    reference: Publisher<PoseStamped>,
    command: Publisher<TwistStamped>,
    applied: Publisher<TwistStamped>,
    robot_path: Publisher<Path>,
    reference_path: Publisher<Path>,
    diagnostics: Publisher<DiagnosticArray>,
}

impl Publishers {
    fn open(participant: &mut Participant) -> Result<Publishers, Failure> {
        let [
            odom,
            tf,
            reference,
            command,
            applied,
            robot_path,
            reference_path,
            diagnostics,
        ] = TOPICS;
        Ok(Publishers {
            odom: participant.publisher(odom.name, odom.qos)?,
            tf: participant.publisher(tf.name, tf.qos)?,
            reference: participant.publisher(reference.name, reference.qos)?,
            command: participant.publisher(command.name, command.qos)?,
            applied: participant.publisher(applied.name, applied.qos)?,
            robot_path: participant.publisher(robot_path.name, robot_path.qos)?,
            reference_path: participant.publisher(reference_path.name, reference_path.qos)?,
            diagnostics: participant.publisher(diagnostics.name, diagnostics.qos)?,
        })
    }

    fn dropped(&self) -> u64 {
        self.odom.dropped()
            + self.tf.dropped()
            + self.reference.dropped()
            + self.command.dropped()
            + self.applied.dropped()
            + self.robot_path.dropped()
            + self.reference_path.dropped()
            + self.diagnostics.dropped()
    }
}

/// The mirror of one run: samples in ([`SampleTap`]), ROS 2 messages out.
pub struct Ros2Mirror {
    participant: Participant,
    publishers: Publishers,
    clock: Option<StampClock>,
    poses: VecDeque<Pose>,
    robot_trail: Trail,
    reference_trail: Trail,
    next_path_ns: u64,
    next_diagnostics: Instant,
    misses_reported: u64,
    final_reported: bool,
    published: u64,
}

impl Ros2Mirror {
    /// Joins `domain` as `run`'s mirror in `namespace` (absolute).
    pub fn start(
        run: &RunName,
        domain: u16,
        namespace: &str,
        stamps: StampSource,
    ) -> Result<Ros2Mirror, Failure> {
        let mut participant = Participant::join(domain, namespace, &node_name(run))?;
        let publishers = Publishers::open(&mut participant)?;
        Ok(Ros2Mirror {
            participant,
            publishers,
            clock: (stamps == StampSource::ThisMachine).then(StampClock::of_this_machine),
            poses: VecDeque::new(),
            robot_trail: Trail::new(PATH_POINTS),
            reference_trail: Trail::new(PATH_POINTS),
            next_path_ns: 0,
            next_diagnostics: Instant::now(),
            misses_reported: 0,
            final_reported: false,
            published: 0,
        })
    }

    /// What the monitor says once the node is up.
    pub fn serving_line(&self) -> String {
        format!(
            "mirroring into ROS 2 as node {} on domain {} ({} topics, docs/ros2.md)",
            self.participant.node_name(),
            self.participant.domain(),
            TOPICS.len()
        )
    }

    /// What the monitor says at the end.
    pub fn finish_line(&self) -> String {
        format!(
            "ROS 2: {} message(s) published, {} dropped",
            self.published,
            self.publishers.dropped()
        )
    }

    fn clock(&mut self, stamp_ns: u64) -> StampClock {
        *self
            .clock
            .get_or_insert_with(|| StampClock::anchored_at(stamp_ns))
    }

    fn send<M: RosMessage>(publisher: &mut Publisher<M>, published: &mut u64, message: M) {
        publisher.publish(message);
        *published += 1;
    }

    fn pose(&mut self, pose: Pose) {
        let clock = self.clock(pose.stamp_ns);
        Self::send(
            &mut self.publishers.tf,
            &mut self.published,
            mapping::transform(&pose, &clock),
        );
        self.robot_trail.push(pose.x, pose.y, pose.theta);
        if pose.stamp_ns >= self.next_path_ns {
            self.next_path_ns = pose.stamp_ns + PATH_EVERY_NS;
            for (trail, publisher) in [
                (&self.robot_trail, &mut self.publishers.robot_path),
                (&self.reference_trail, &mut self.publishers.reference_path),
            ] {
                let path = mapping::path(trail.points(), pose.stamp_ns, &clock);
                Self::send(publisher, &mut self.published, path);
            }
        }
        if self.poses.len() == POSES_PENDING {
            self.poses.pop_front();
        }
        self.poses.push_back(pose);
    }

    fn applied(&mut self, applied: Applied) {
        let clock = self.clock(applied.stamp_ns);
        // Poses older than this tick will not get theirs (their tick's command never came).
        while self.poses.front().is_some_and(|p| p.tick < applied.tick) {
            self.poses.pop_front();
        }
        if let Some(pose) = self.poses.front().filter(|p| p.tick == applied.tick) {
            let odometry = mapping::odometry(pose, &applied, &clock);
            self.poses.pop_front();
            Self::send(&mut self.publishers.odom, &mut self.published, odometry);
        }
        Self::send(
            &mut self.publishers.applied,
            &mut self.published,
            mapping::applied(&applied, &clock),
        );
    }

    /// `/diagnostics`, when a second has passed since the last, and at once on the run's final
    /// state.
    pub fn report(&mut self, view: &RunView, health: &Health) {
        let first_final = view.ended().is_some() && !self.final_reported;
        if Instant::now() < self.next_diagnostics && !first_final {
            return;
        }
        self.final_reported |= first_final;
        self.next_diagnostics = Instant::now() + DIAGNOSTICS_EVERY;
        let counts = MirrorCounts {
            published: self.published,
            dropped: self.publishers.dropped(),
            stamp_offset_ns: self.clock.map_or(0, |c| c.offset_ns()),
        };
        let status = diagnostics::status(view, health, self.misses_reported, counts);
        self.misses_reported = view.deadline_misses();
        let array = DiagnosticArray {
            header: Header {
                stamp: mapping::system_time_now(),
                frame_id: String::new(),
            },
            status: vec![status],
        };
        Self::send(&mut self.publishers.diagnostics, &mut self.published, array);
    }
}

impl SampleTap for Ros2Mirror {
    fn take(&mut self, sample: AnySample) {
        match sample {
            AnySample::Pose(pose) => self.pose(pose),
            AnySample::Applied(applied) => self.applied(applied),
            AnySample::Reference(reference) => {
                let clock = self.clock(reference.stamp_ns);
                self.reference_trail
                    .push(reference.x, reference.y, reference.theta);
                Self::send(
                    &mut self.publishers.reference,
                    &mut self.published,
                    mapping::reference_pose(&reference, &clock),
                );
            }
            AnySample::Command(command) => {
                let clock = self.clock(command.stamp_ns);
                Self::send(
                    &mut self.publishers.command,
                    &mut self.published,
                    mapping::command(&command, &clock),
                );
            }
            AnySample::Status(_) | AnySample::RunState(_) => {}
        }
    }

    fn refresh(&mut self, view: &RunView, health: &Health) {
        self.report(view, health);
    }

    fn poll_every(&self) -> Option<Duration> {
        Some(POLL_EVERY)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_node_says_which_run_it_mirrors() {
        let name = |run: &str| node_name(&RunName::new(run).unwrap());
        assert_eq!(name("paper-run-3"), "mirror_of_paper_run_3");
        assert_eq!(name("a--b-"), "mirror_of_a_b");
    }
}
