//! The standard ROS 2 messages the run is seen through, as serde types in the field order of
//! their `.msg` definitions (the order is their CDR encoding). Each names its ROS type
//! ([`RosMessage`]); they are written here rather than generated because the set is small and
//! fixed: `builtin_interfaces`, `std_msgs/Header`, `geometry_msgs`, `nav_msgs`, `tf2_msgs` and
//! `diagnostic_msgs`.

use serde::{Deserialize, Serialize};
use serde_big_array::BigArray;

/// A message type of ROS 2: its package and name (`geometry_msgs/msg/TwistStamped` is
/// `("geometry_msgs", "TwistStamped")`).
pub trait RosMessage: Serialize + 'static {
    const PACKAGE: &'static str;
    const NAME: &'static str;

    /// `package/msg/Name`, as `ros2 topic list -t` shows it.
    fn type_name() -> String {
        format!("{}/msg/{}", Self::PACKAGE, Self::NAME)
    }
}

macro_rules! ros_message {
    ($type:ty, $package:literal, $name:literal) => {
        impl RosMessage for $type {
            const PACKAGE: &'static str = $package;
            const NAME: &'static str = $name;
        }
    };
}

/// `builtin_interfaces/msg/Time`: seconds and nanoseconds of a clock.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// `ns` nanoseconds of the clock (saturating at the largest second ROS's 32 bits hold).
    pub fn from_ns(ns: u64) -> Time {
        Time {
            sec: i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX),
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// `std_msgs/msg/Header`: when a sample was taken, and the frame its numbers are in.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `geometry_msgs/msg/Vector3` (also the layout of `Point`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Quaternion {
    /// The rotation by `theta` about z (a heading in the plane).
    pub fn yaw(theta: f64) -> Quaternion {
        let [x, y, z, w] = crate::paper::robot::heading_quaternion(theta);
        Quaternion { x, y, z, w }
    }
}

/// `geometry_msgs/msg/Pose`: a position (`Point`) and an orientation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

impl Pose {
    /// A pose in the plane: at (x, y), heading `theta` (z = 0).
    pub fn planar(x: f64, y: f64, theta: f64) -> Pose {
        Pose {
            position: Vector3 { x, y, z: 0.0 },
            orientation: Quaternion::yaw(theta),
        }
    }
}

/// `geometry_msgs/msg/Twist`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}

impl Twist {
    /// A unicycle's velocity in its own frame: `v` forward (x), `w` about z.
    pub fn unicycle(v: f64, w: f64) -> Twist {
        Twist {
            linear: Vector3 {
                x: v,
                y: 0.0,
                z: 0.0,
            },
            angular: Vector3 {
                x: 0.0,
                y: 0.0,
                z: w,
            },
        }
    }
}

/// A row-major 6×6 covariance (x, y, z, rotation about x, y, z).
pub type Covariance = [f64; 36];

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    pub pose: Pose,
    #[serde(with = "BigArray")]
    pub covariance: Covariance,
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    pub twist: Twist,
    #[serde(with = "BigArray")]
    pub covariance: Covariance,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    pub header: Header,
    pub pose: Pose,
}
ros_message!(PoseStamped, "geometry_msgs", "PoseStamped");

ros_message!(Twist, "geometry_msgs", "Twist");

/// `geometry_msgs/msg/Vector3Stamped`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Vector3Stamped {
    pub header: Header,
    pub vector: Vector3,
}
ros_message!(Vector3Stamped, "geometry_msgs", "Vector3Stamped");

/// `geometry_msgs/msg/TwistStamped`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TwistStamped {
    pub header: Header,
    pub twist: Twist,
}
ros_message!(TwistStamped, "geometry_msgs", "TwistStamped");

/// `geometry_msgs/msg/Transform`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`: `child_frame_id`'s pose in `header.frame_id`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`, what `/tf` carries.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}
ros_message!(TfMessage, "tf2_msgs", "TFMessage");

/// `nav_msgs/msg/Odometry`: the pose in `header.frame_id`, the twist in `child_frame_id`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    pub header: Header,
    pub child_frame_id: String,
    pub pose: PoseWithCovariance,
    pub twist: TwistWithCovariance,
}
ros_message!(Odometry, "nav_msgs", "Odometry");

/// `nav_msgs/msg/Path`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Path {
    pub header: Header,
    pub poses: Vec<PoseStamped>,
}
ros_message!(Path, "nav_msgs", "Path");

/// `diagnostic_msgs/msg/KeyValue`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeyValue {
    pub key: String,
    pub value: String,
}

/// The levels of `diagnostic_msgs/msg/DiagnosticStatus`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Level {
    Ok = 0,
    Warn = 1,
    Error = 2,
    Stale = 3,
}

/// `diagnostic_msgs/msg/DiagnosticStatus`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    /// A [`Level`] (`byte` in the `.msg`).
    pub level: u8,
    pub name: String,
    pub message: String,
    pub hardware_id: String,
    pub values: Vec<KeyValue>,
}

/// `diagnostic_msgs/msg/DiagnosticArray`, what `/diagnostics` carries.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticArray {
    pub header: Header,
    pub status: Vec<DiagnosticStatus>,
}
ros_message!(DiagnosticArray, "diagnostic_msgs", "DiagnosticArray");

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stamp_keeps_every_nanosecond() {
        assert_eq!(
            Time::from_ns(1_766_400_000_123_456_789),
            Time {
                sec: 1_766_400_000,
                nanosec: 123_456_789
            }
        );
        assert_eq!(Time::from_ns(u64::MAX).sec, i32::MAX);
    }

    #[test]
    fn a_heading_is_a_rotation_about_z() {
        let q = Quaternion::yaw(std::f64::consts::FRAC_PI_2);
        assert_eq!((q.x, q.y), (0.0, 0.0));
        assert!((q.z - q.w).abs() < 1e-15 && (q.z * q.z + q.w * q.w - 1.0).abs() < 1e-15);
        assert_eq!(
            PoseStamped::type_name(),
            "geometry_msgs/msg/PoseStamped".to_string()
        );
    }
}
