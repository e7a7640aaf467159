//! `[ros2]`: slots of the loop filled through ROS 2. `[ros2.controller]`: the controller slot is
//! a ROS 2 node (the project's controller hands it each tick and takes its answer);
//! `[ros2.robot]`: the plant drives a ROS 2 robot (`cmd_vel` out, `odom` in) instead of the
//! simulated one. Left out: the loop is the project's own. `sim` always runs the scenario in one
//! process, with the scenario's law and the simulated robot.

use serde::{Deserialize, Serialize};

use super::value::{Invalid, at_most, check};

/// How long a slot waits at most for its ROS 2 counterpart to appear, by default.
pub const DEFAULT_WAIT_S: f64 = 30.0;
/// The longest wait a scenario may ask for.
pub const MAX_WAIT_S: f64 = 600.0;
/// How old the robot's newest odometry may be at a tick, by default (5 ticks at 10 ms).
pub const DEFAULT_ODOMETRY_TIMEOUT_S: f64 = 0.05;

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2Config {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub controller: Option<Ros2ControllerSlot>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robot: Option<Ros2Robot>,
}

/// `[ros2.controller]`: a ROS 2 node in the controller slot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ros2ControllerSlot {
    /// Where the slot's topics are (`odom`, `reference`, `heading` out, `cmd_vel` in).
    #[serde(default = "Ros2ControllerSlot::default_namespace")]
    pub namespace: String,
    /// How long the slot waits at start for the node (a publisher on `cmd_vel`, a subscriber
    /// on each of its inputs) before it gives up.
    #[serde(default = "default_wait_s")]
    pub wait_s: f64,
}

impl Ros2ControllerSlot {
    fn default_namespace() -> String {
        "/neuroadaptive/controller".into()
    }
}

/// How the robot takes its velocity command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CmdVel {
    /// `geometry_msgs/msg/Twist` (Gazebo's diff drive, most robot drivers).
    Twist,
    /// `geometry_msgs/msg/TwistStamped` (ros2_control's diff_drive_controller from Jazzy on).
    TwistStamped,
}

/// `[ros2.robot]`: the plant drives a ROS 2 robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ros2Robot {
    /// Where the robot's `cmd_vel` and `odom` are.
    #[serde(default = "Ros2Robot::default_namespace")]
    pub namespace: String,
    #[serde(default = "Ros2Robot::default_cmd_vel")]
    pub cmd_vel: CmdVel,
    /// A tick whose newest odometry is older than this is flagged `odometry_stale`: its pose is
    /// not trusted, the controller does not answer it, the plant holds then brakes.
    #[serde(default = "Ros2Robot::default_odometry_timeout_s")]
    pub odometry_timeout_s: f64,
    /// How long the plant waits at start for the robot's first odometry.
    #[serde(default = "default_wait_s")]
    pub wait_s: f64,
}

impl Ros2Robot {
    fn default_namespace() -> String {
        "/robot".into()
    }

    fn default_cmd_vel() -> CmdVel {
        CmdVel::Twist
    }

    fn default_odometry_timeout_s() -> f64 {
        DEFAULT_ODOMETRY_TIMEOUT_S
    }
}

fn default_wait_s() -> f64 {
    DEFAULT_WAIT_S
}

/// A ROS 2 namespace as a user writes it (`/`, `robot1`, `/lab/robot1`) made absolute, or why
/// it is not one: names of letters, digits and single `_`, separated by `/`, none starting with
/// a digit.
pub fn absolute_namespace(text: &str) -> Result<String, &'static str> {
    let absolute = format!("/{}", text.trim_matches('/'));
    let ok_token = |t: &str| {
        !t.is_empty()
            && !t.starts_with(|c: char| c.is_ascii_digit())
            && !t.contains("__")
            && t.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
    };
    if absolute == "/" || absolute[1..].split('/').all(ok_token) {
        Ok(absolute)
    } else {
        Err(
            "not a ROS 2 namespace (names of letters, digits and single _ separated by /, none \
             starting with a digit, e.g. /robot1)",
        )
    }
}

fn check_namespace(field: &str, text: &str) -> Result<(), Invalid> {
    let outcome = absolute_namespace(text);
    check(
        field,
        format!("{text:?}"),
        outcome.is_ok(),
        outcome.err().unwrap_or_default(),
    )
}

impl Ros2Config {
    /// No slot is filled through ROS 2.
    pub fn is_empty(&self) -> bool {
        self.controller.is_none() && self.robot.is_none()
    }

    /// `period_s`: the scenario's T (the odometry timeout is at least one tick).
    pub(super) fn check(&self, period_s: f64) -> Result<(), Invalid> {
        if let Some(slot) = &self.controller {
            check_namespace("ros2.controller.namespace", &slot.namespace)?;
            at_most("ros2.controller.wait_s", slot.wait_s, MAX_WAIT_S)?;
        }
        if let Some(robot) = &self.robot {
            check_namespace("ros2.robot.namespace", &robot.namespace)?;
            at_most("ros2.robot.wait_s", robot.wait_s, MAX_WAIT_S)?;
            at_most(
                "ros2.robot.odometry_timeout_s",
                robot.odometry_timeout_s,
                MAX_WAIT_S,
            )?;
            check(
                "ros2.robot.odometry_timeout_s",
                robot.odometry_timeout_s,
                robot.odometry_timeout_s >= period_s,
                "must be at least one period (timing.period_s): a robot's odometry is at best a tick old",
            )?;
        }
        Ok(())
    }

    /// How long the slot of `role` waits for its ROS 2 counterpart before it says ready (0: it
    /// has none).
    pub fn wait_s(&self, role: super::Role) -> f64 {
        match role {
            super::Role::Controller => self.controller.as_ref().map_or(0.0, |s| s.wait_s),
            super::Role::Plant => self.robot.as_ref().map_or(0.0, |r| r.wait_s),
            _ => 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_namespace_is_made_absolute_and_checked() {
        assert_eq!(absolute_namespace("/").unwrap(), "/");
        assert_eq!(absolute_namespace("").unwrap(), "/");
        assert_eq!(absolute_namespace("robot1").unwrap(), "/robot1");
        assert_eq!(absolute_namespace("/lab/robot_1/").unwrap(), "/lab/robot_1");
        for bad in ["1robot", "a b", "lab//r", "r-1", "a__b"] {
            assert!(absolute_namespace(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn the_sections_take_their_defaults_and_refuse_what_cannot_work() {
        let config: Ros2Config = toml::from_str("[controller]\n[robot]\n").unwrap();
        let (slot, robot) = (
            config.controller.clone().unwrap(),
            config.robot.clone().unwrap(),
        );
        assert_eq!(slot.namespace, "/neuroadaptive/controller");
        assert_eq!(
            (slot.wait_s, robot.wait_s),
            (DEFAULT_WAIT_S, DEFAULT_WAIT_S)
        );
        assert_eq!(
            (robot.namespace.as_str(), robot.cmd_vel),
            ("/robot", CmdVel::Twist)
        );
        assert!(config.check(0.01).is_ok());
        let bad: Ros2Config =
            toml::from_str("[robot]\nodometry_timeout_s = 0.005\ncmd_vel = \"twist_stamped\"\n")
                .unwrap();
        let e = bad.check(0.01).unwrap_err();
        assert_eq!(e.field, "ros2.robot.odometry_timeout_s");
        let bad: Ros2Config = toml::from_str("[controller]\nnamespace = \"a b\"\n").unwrap();
        assert_eq!(
            bad.check(0.01).unwrap_err().field,
            "ros2.controller.namespace"
        );
        assert!(toml::from_str::<Ros2Config>("[robot]\ncmd_vel = \"joy\"\n").is_err());
    }
}
