//! A ROS 2 controller node in Rust, on the same DDS stack as the slot (`ros2-client` on
//! `rustdds`), that answers every tick at once with the reference's own velocities: what DDS
//! alone adds to the controller slot's round trip, without an interpreter on the other side (the
//! floor the rclpy node's figures compare with, docs/ros2.md).
//!
//! `ROS_DOMAIN_ID=D cargo run --release --example ros2_echo_node -- [NAMESPACE] [SECONDS]`
//! (default `/neuroadaptive/controller`, 120 s), then `latency configs/nominal-ros2.toml`.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use neuroadaptive::process::cli::Failure;
use neuroadaptive::process::ros2::msgs::{
    Header, Odometry, Time, Twist, TwistStamped, Vector3Stamped,
};
use neuroadaptive::process::ros2::participant::{self, Participant, Qos, Received, Wakeup};

/// Ticks kept while waiting for their other input.
const KEPT: usize = 64;

/// A tick's inputs so far: the reference's velocities (v_r, w_r), and whether its pose came.
#[derive(Debug, Default, Clone, Copy)]
struct Inputs {
    velocities: Option<(f64, f64)>,
    posed: bool,
}

fn main() -> Result<(), String> {
    let mut args = std::env::args().skip(1);
    let namespace = args
        .next()
        .unwrap_or_else(|| "/neuroadaptive/controller".into());
    let seconds: f64 = match args.next() {
        Some(text) => text
            .parse()
            .map_err(|_| format!("SECONDS {text}: not a number"))?,
        None => 120.0,
    };
    echo(&namespace, Duration::from_secs_f64(seconds)).map_err(|e| e.message)
}

fn echo(namespace: &str, lifetime: Duration) -> Result<(), Failure> {
    let (domain, namespace) = participant::place(namespace)?;
    let mut node = Participant::join(domain, &namespace, "echo_controller")?;
    let depth = Qos::Reliable { depth: 10 };
    let mut odom = node.subscription::<Odometry>("odom", depth)?;
    let mut reference = node.subscription::<Odometry>("reference", depth)?;
    // The slot waits for a reader of each of its inputs.
    let _heading = node.subscription::<Vector3Stamped>("heading", depth)?;
    let mut answers = node.publisher::<TwistStamped>("cmd_vel", depth)?;
    let mut wakeup = Wakeup::new()?;
    wakeup.watch(&mut odom, 0)?;
    wakeup.watch(&mut reference, 1)?;
    println!("ros2_echo_node: ready in {namespace} on domain {domain}");
    let started = Instant::now();
    let mut ticks: BTreeMap<(i32, u32), Inputs> = BTreeMap::new();
    let mut answered = 0u64;
    while started.elapsed() < lifetime {
        wakeup.sleep(Duration::from_millis(100))?;
        while let Some(Received::Message(r, _)) = reference.take()? {
            let twist = r.twist.twist;
            ticks.entry(key(r.header.stamp)).or_default().velocities =
                Some((twist.linear.x, twist.angular.z));
        }
        while let Some(Received::Message(pose, _)) = odom.take()? {
            ticks.entry(key(pose.header.stamp)).or_default().posed = true;
        }
        let ready: Vec<_> = ticks
            .iter()
            .filter_map(|(&stamp, inputs)| {
                let velocities = inputs.velocities.filter(|_| inputs.posed);
                velocities.map(|vw| (stamp, vw))
            })
            .collect();
        for ((sec, nanosec), (v, w)) in ready {
            ticks.remove(&(sec, nanosec));
            answers.publish(TwistStamped {
                header: Header {
                    stamp: Time { sec, nanosec },
                    frame_id: "base_link".into(),
                },
                twist: Twist::unicycle(v, w),
            });
            answered += 1;
        }
        while ticks.len() > KEPT {
            ticks.pop_first();
        }
    }
    println!("ros2_echo_node: {answered} ticks answered");
    Ok(())
}

fn key(stamp: Time) -> (i32, u32) {
    (stamp.sec, stamp.nanosec)
}
