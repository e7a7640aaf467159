//! The ROS 2 side of a run (cargo feature `ros2`): a participant in the ROS 2 graph over DDS
//! and the standard messages the run's samples become. The mirror (`monitor --ros2`) publishes
//! through it; ROS 2 programs in the run's slots are to share the same layer and mapping.
//!
//! - [`participant`]: the DDS participant, its node, publishers with the QoS of each kind of
//!   topic, `ROS_DOMAIN_ID` and namespaces checked
//! - [`msgs`]: the standard messages (geometry, nav, tf2, diagnostics) as serde types
//! - [`answers`]: the controller slot's rule for a ROS 2 node's answers
//! - [`robot`]: a ROS 2 robot as the plant's robot (`cmd_vel` out, `odom` in)
//! - [`mapping`]: samples → messages (REP 103/105 frames and units, the run's stamps as ROS time)

pub mod answers;
pub mod mapping;
pub mod msgs;
pub mod participant;
pub mod robot;

/// "p50 X µs, p99 Y µs, max Z µs (n N)" of durations in ns, for a process's last words.
pub fn percentiles(values_ns: &mut [i64]) -> String {
    values_ns.sort_unstable();
    let Some(&max) = values_ns.last() else {
        return "none".into();
    };
    let at = |q: f64| values_ns[((values_ns.len() - 1) as f64 * q).round() as usize] as f64 / 1e3;
    format!(
        "p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs (n {})",
        at(0.5),
        at(0.99),
        max as f64 / 1e3,
        values_ns.len()
    )
}
