//! The mechanisms of the process set over iceoryx2 (and Zenoh beyond the machine): the only
//! layer below the programs that knows about processes, clocks and transport. The whole programs
//! built from them are [`crate::program`].
//!
//! - [`bus`]: the topology (services, limits, per-run prefix) and its open helpers
//! - [`clock`]: monotonic stamps, absolute sleeps, the ticks' absolute deadlines
//! - [`wait`]: every wait of a process in one [`wait::Waiter`]: on events, in poll windows where
//!   an input is due (and their cost), to deadlines (with the deadline spin)
//! - [`runner`]: each role's node driven over the bus, every runner built on one skeleton
//! - [`cli`], [`launch`]: the programs' shared flags, exit codes and child processes;
//!   [`role_args`]: each child's own flags, one type that writes and reads its command line;
//!   [`cargo_run`]: under `cargo run`, the sibling programs built before they are started
//! - `remote` (cargo feature `remote`): the Zenoh side of a run, for monitors on other machines
//! - `ros2` (cargo feature `ros2`): the run in the ROS 2 graph, over DDS, in standard messages
//! - [`realtime`]: the real-time profile applied to the machine, and what took effect;
//!   [`machine`]: what the machine is (CPU, hypervisor, idle states, kernel), named with every figure

pub mod bus;
pub mod cargo_run;
pub mod cli;
pub mod clock;
pub mod launch;
pub mod machine;
pub mod realtime;
#[cfg(feature = "remote")]
pub mod remote;
pub mod role_args;
#[cfg(feature = "ros2")]
pub mod ros2;
pub mod runner;
pub mod wait;
