//! The run as Foxglove's 3D panel shows it: the robot and the reference as poses in the
//! `world` frame, their paths so far, and the transform `world` → `robot`. Made from the pose
//! and reference samples; sent on channels of their own (`/scene/...`, `/tf`) next to the
//! log's, which they do not change. A unicycle moves in the plane: z = 0, and θ is a rotation
//! about z.

use std::sync::Arc;

use foxglove::messages::{
    FrameTransform, FrameTransforms, Pose as ScenePose, PoseInFrame, PosesInFrame, Quaternion,
    Timestamp, Vector3,
};
use foxglove::{Channel, Context};

use crate::view::trail::Trail;
use crate::wire::json::sec_nsec;
use crate::wire::samples::{Pose, Reference};

/// The fixed frame the robot moves in.
pub const WORLD_FRAME: &str = "world";
/// The robot's own frame.
pub const ROBOT_FRAME: &str = "robot";
/// Points a path keeps at most: when full, every other one goes (the path stays whole, coarser).
pub const PATH_POINTS: usize = 2048;
/// A path is sent every this many poses (twice a second at the paper's 100 Hz): a full path is
/// about 140 kB, so that a client gets at most about 600 kB/s of paths.
const PATH_EVERY: u64 = 50;

/// The rotation by `theta` about z.
pub fn yaw(theta: f64) -> Quaternion {
    let [x, y, z, w] = crate::paper::robot::heading_quaternion(theta);
    Quaternion { x, y, z, w }
}

/// A CLOCK_MONOTONIC ns stamp as Foxglove's timestamp.
pub fn timestamp(ns: u64) -> Timestamp {
    let (sec, nsec) = sec_nsec(ns);
    Timestamp::new(u32::try_from(sec).unwrap_or(u32::MAX), nsec as u32)
}

fn scene_pose(x: f64, y: f64, theta: f64) -> ScenePose {
    ScenePose {
        position: Some(Vector3 { x, y, z: 0.0 }),
        orientation: Some(yaw(theta)),
    }
}

/// A pose at `stamp_ns` in the `world` frame.
fn in_world(stamp_ns: u64, x: f64, y: f64, theta: f64) -> PoseInFrame {
    PoseInFrame {
        timestamp: Some(timestamp(stamp_ns)),
        frame_id: WORLD_FRAME.into(),
        pose: Some(scene_pose(x, y, theta)),
    }
}

/// A trail's points as one message in the `world` frame.
fn path_message(trail: &Trail, stamp_ns: u64) -> PosesInFrame {
    PosesInFrame {
        timestamp: Some(timestamp(stamp_ns)),
        frame_id: WORLD_FRAME.into(),
        poses: trail
            .points()
            .iter()
            .map(|&(x, y, theta)| scene_pose(x, y, theta))
            .collect(),
    }
}

/// The scene's channels and the paths so far.
pub struct Scene {
    robot: Channel<PoseInFrame>,
    reference: Channel<PoseInFrame>,
    robot_path: Channel<PosesInFrame>,
    reference_path: Channel<PosesInFrame>,
    transforms: Channel<FrameTransforms>,
    robot_points: Trail,
    reference_points: Trail,
}

impl Scene {
    pub fn new(context: &Arc<Context>) -> Scene {
        Scene {
            robot: context.channel_builder("/scene/robot").build(),
            reference: context.channel_builder("/scene/reference").build(),
            robot_path: context.channel_builder("/scene/robot_path").build(),
            reference_path: context.channel_builder("/scene/reference_path").build(),
            transforms: context.channel_builder("/tf").build(),
            robot_points: Trail::new(PATH_POINTS),
            reference_points: Trail::new(PATH_POINTS),
        }
    }

    pub fn pose(&mut self, pose: &Pose) {
        let stamp = pose.stamp_ns;
        self.robot
            .log_with_time(&in_world(stamp, pose.x, pose.y, pose.theta), stamp);
        let transform = FrameTransform {
            timestamp: Some(timestamp(stamp)),
            parent_frame_id: WORLD_FRAME.into(),
            child_frame_id: ROBOT_FRAME.into(),
            translation: Some(Vector3 {
                x: pose.x,
                y: pose.y,
                z: 0.0,
            }),
            rotation: Some(yaw(pose.theta)),
        };
        self.transforms.log_with_time(
            &FrameTransforms {
                transforms: vec![transform],
            },
            stamp,
        );
        // The paths go out with the first pose and every PATH_EVERY-th after it.
        let paths_due = self.robot_points.offered().is_multiple_of(PATH_EVERY);
        self.robot_points.push(pose.x, pose.y, pose.theta);
        if paths_due {
            self.robot_path
                .log_with_time(&path_message(&self.robot_points, stamp), stamp);
            self.reference_path
                .log_with_time(&path_message(&self.reference_points, stamp), stamp);
        }
    }

    pub fn reference(&mut self, reference: &Reference) {
        let stamp = reference.stamp_ns;
        let in_frame = in_world(stamp, reference.x, reference.y, reference.theta);
        self.reference.log_with_time(&in_frame, stamp);
        self.reference_points
            .push(reference.x, reference.y, reference.theta);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_heading_is_a_rotation_about_z() {
        let q = yaw(std::f64::consts::PI);
        assert_eq!((q.x, q.y), (0.0, 0.0));
        assert!((q.z - 1.0).abs() < 1e-15 && q.w.abs() < 1e-15, "{q:?}");
        let q = yaw(0.0);
        assert_eq!((q.z, q.w), (0.0, 1.0));
    }

    #[test]
    fn a_timestamp_splits_ns_exactly() {
        assert_eq!(timestamp(12_345_678_901), Timestamp::new(12, 345_678_901));
    }
}
