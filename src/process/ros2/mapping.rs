//! The run's samples as standard ROS 2 messages, their numbers copied, never recomputed, in the
//! conventions of REP 103 (SI units, x forward, z up, angles about z counter-clockwise) and
//! REP 105 (the robot's pose in `odom`, its own frame `base_link`). A unicycle moves in the
//! plane: z = 0, θ is a rotation about z, v is along the robot's x and w about its z.
//!
//! Stamps: the run stamps every sample with its machine's CLOCK_MONOTONIC when the sample was
//! taken; ROS time is the system clock. [`StampClock`] adds one offset to every stamp, fixed
//! when the mirror starts, so differences between stamps are the run's own to the nanosecond and
//! a stamp minus the offset is the sample's stamp in `run.mcap`.

use super::msgs::{
    Header, Odometry, Path, Pose as RosPose, PoseStamped, PoseWithCovariance, TfMessage, Time,
    Transform, TransformStamped, Twist, TwistStamped, TwistWithCovariance, Vector3, Vector3Stamped,
};
use crate::process::clock::monotonic_ns;
use crate::wire::samples::{Applied, Command, Pose, Reference};

/// The fixed frame the robot moves in (REP 105).
pub const ODOM_FRAME: &str = "odom";
/// The robot's own frame (REP 105).
pub const BASE_FRAME: &str = "base_link";

/// How the run's CLOCK_MONOTONIC stamps become ROS time: one offset for every stamp.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StampClock {
    offset_ns: i64,
}

/// The system clock now, ns since the epoch (ROS time).
pub fn system_time_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
}

/// The system clock now, as ROS time (the stamp of what is not a sample of the run).
pub fn system_time_now() -> Time {
    Time::from_ns(system_time_ns().max(0) as u64)
}

impl StampClock {
    /// For stamps of this machine's CLOCK_MONOTONIC: the system clock minus the monotonic one,
    /// read now.
    pub fn of_this_machine() -> StampClock {
        let monotonic = monotonic_ns() as i64;
        StampClock {
            offset_ns: system_time_ns() - monotonic,
        }
    }

    /// For stamps of another machine's clock: `stamp_ns` (a sample just received) taken to be
    /// now, so stamps are late by the link's delay at that moment and no more.
    pub fn anchored_at(stamp_ns: u64) -> StampClock {
        StampClock {
            offset_ns: system_time_ns() - stamp_ns as i64,
        }
    }

    /// A clock with a given offset (ns added to every stamp).
    pub fn with_offset(offset_ns: i64) -> StampClock {
        StampClock { offset_ns }
    }

    pub fn offset_ns(&self) -> i64 {
        self.offset_ns
    }

    /// The run's `stamp_ns` as ROS time.
    pub fn time(&self, stamp_ns: u64) -> Time {
        Time::from_ns((stamp_ns as i64).saturating_add(self.offset_ns).max(0) as u64)
    }

    fn header(&self, stamp_ns: u64, frame: &str) -> Header {
        Header {
            stamp: self.time(stamp_ns),
            frame_id: frame.into(),
        }
    }
}

/// The robot at tick k: the plant's pose of tick k (in `odom`, stamped when the plant took it)
/// and the command it applied from it (in `base_link`): the numbers of one row of `trace.csv`.
/// The pose is exact (a simulation): its covariance is zero.
pub fn odometry(pose: &Pose, applied: &Applied, clock: &StampClock) -> Odometry {
    planar_odometry(
        clock.time(pose.stamp_ns),
        (pose.x, pose.y, pose.theta),
        (applied.v, applied.w),
    )
}

/// A unicycle's odometry in `odom` → `base_link` under `stamp`: at (x, y) heading θ, moving at
/// (v, w); exact numbers, so a zero covariance.
fn planar_odometry(stamp: Time, (x, y, theta): (f64, f64, f64), (v, w): (f64, f64)) -> Odometry {
    Odometry {
        header: Header {
            stamp,
            frame_id: ODOM_FRAME.into(),
        },
        child_frame_id: BASE_FRAME.into(),
        pose: PoseWithCovariance {
            pose: RosPose::planar(x, y, theta),
            covariance: [0.0; 36],
        },
        twist: TwistWithCovariance {
            twist: Twist::unicycle(v, w),
            covariance: [0.0; 36],
        },
    }
}

/// Tick k's reference as the controller slot hands it to a ROS 2 node, under the tick's
/// `stamp`: the pose (x_r, y_r, θ_r) in `odom`, and the velocities (v_r, w_r) along it in the
/// twist (eq 37).
pub fn reference_odometry(reference: &Reference, stamp: Time) -> Odometry {
    planar_odometry(
        stamp,
        (reference.x, reference.y, reference.theta),
        (reference.v, reference.w),
    )
}

/// The headings of tick k to the bit, under the tick's `stamp`: x = θ (the plant's, not wrapped),
/// y = θ_r. A quaternion carries a heading only modulo 2π and rounded by sin and cos; a law that
/// is to give the numbers of the project's own takes them from here.
pub fn headings(theta: f64, theta_r: f64, stamp: Time) -> Vector3Stamped {
    Vector3Stamped {
        header: Header {
            stamp,
            frame_id: ODOM_FRAME.into(),
        },
        vector: Vector3 {
            x: theta,
            y: theta_r,
            z: 0.0,
        },
    }
}

/// The planar pose an odometry message gives: (x, y) and the heading about z, in (−π, π]
/// (from the quaternion, whatever its tilt).
pub fn planar_pose(odometry: &Odometry) -> (f64, f64, f64) {
    let p = &odometry.pose.pose;
    let q = p.orientation;
    let yaw = (2.0 * (q.w * q.z + q.x * q.y)).atan2(1.0 - 2.0 * (q.y * q.y + q.z * q.z));
    (p.position.x, p.position.y, yaw)
}

/// `odom` → `base_link` at the plant's pose, for `/tf`.
pub fn transform(pose: &Pose, clock: &StampClock) -> TfMessage {
    TfMessage {
        transforms: vec![TransformStamped {
            header: clock.header(pose.stamp_ns, ODOM_FRAME),
            child_frame_id: BASE_FRAME.into(),
            transform: Transform {
                translation: Vector3 {
                    x: pose.x,
                    y: pose.y,
                    z: 0.0,
                },
                rotation: RosPose::planar(pose.x, pose.y, pose.theta).orientation,
            },
        }],
    }
}

/// The reference of a tick, in `odom`, stamped when the reference process sent it.
pub fn reference_pose(reference: &Reference, clock: &StampClock) -> PoseStamped {
    PoseStamped {
        header: clock.header(reference.stamp_ns, ODOM_FRAME),
        pose: RosPose::planar(reference.x, reference.y, reference.theta),
    }
}

/// The controller's command of a tick, in `base_link`, stamped when it was sent.
pub fn command(command: &Command, clock: &StampClock) -> TwistStamped {
    TwistStamped {
        header: clock.header(command.stamp_ns, BASE_FRAME),
        twist: Twist::unicycle(command.v, command.w),
    }
}

/// The command the plant applied on a tick (the controller's, the standby's, held or braking),
/// in `base_link`, stamped when the plant applied it.
pub fn applied(applied: &Applied, clock: &StampClock) -> TwistStamped {
    TwistStamped {
        header: clock.header(applied.stamp_ns, BASE_FRAME),
        twist: Twist::unicycle(applied.v, applied.w),
    }
}

/// A path of poses (x, y, θ) in `odom`, stamped `stamp_ns` (each pose too).
pub fn path(points: &[(f64, f64, f64)], stamp_ns: u64, clock: &StampClock) -> Path {
    let header = clock.header(stamp_ns, ODOM_FRAME);
    Path {
        poses: points
            .iter()
            .map(|&(x, y, theta)| PoseStamped {
                header: header.clone(),
                pose: RosPose::planar(x, y, theta),
            })
            .collect(),
        header,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stamp_moves_by_the_offset_exactly() {
        let clock = StampClock::with_offset(1_700_000_000_000_000_000);
        assert_eq!(
            clock.time(12_345_678_901),
            Time {
                sec: 1_700_000_012,
                nanosec: 345_678_901
            }
        );
        let here = StampClock::of_this_machine();
        let now = here.time(monotonic_ns());
        assert!(now.sec > 1_700_000_000, "{now:?}: the system clock's epoch");
    }

    #[test]
    fn the_odometry_is_the_row_of_its_tick() {
        let pose = Pose {
            tick: 7,
            stamp_ns: 1_000,
            x: 0.25,
            y: -1.0 / 3.0,
            theta: 0.5,
            ..Pose::default()
        };
        let applied = Applied {
            tick: 7,
            stamp_ns: 1_050,
            v: 0.125,
            w: -0.75,
            ..Applied::default()
        };
        let odometry = odometry(&pose, &applied, &StampClock::with_offset(0));
        assert_eq!(odometry.header.stamp.nanosec, 1_000);
        assert_eq!(
            (
                odometry.header.frame_id.as_str(),
                odometry.child_frame_id.as_str()
            ),
            ("odom", "base_link")
        );
        let p = odometry.pose.pose;
        assert_eq!(
            (p.position.x, p.position.y, p.position.z),
            (0.25, -1.0 / 3.0, 0.0)
        );
        assert_eq!(
            (p.orientation.z, p.orientation.w),
            (0.25f64.sin(), 0.25f64.cos())
        );
        let t = odometry.twist.twist;
        assert_eq!((t.linear.x, t.angular.z), (0.125, -0.75));
        assert_eq!(
            (t.linear.y, t.linear.z, t.angular.x, t.angular.y),
            (0.0, 0.0, 0.0, 0.0)
        );
    }
}
