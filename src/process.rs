//! The process set over iceoryx2 (and Zenoh beyond the machine): the only layer that knows about
//! processes, clocks and transport.
//!
//! - [`bus`]: the topology (services, limits, per-run prefix) and its open helpers
//! - [`clock`], [`pacing`]: monotonic stamps, absolute deadlines, command pacing; [`spin`]:
//!   polling windows where an input is due, and their cost; [`floor`]: the transport's round trip
//!   between two bare processes, polled and woken
//! - [`cli`], [`launch`]: the programs' shared flags, exit codes and child processes;
//!   [`cargo_run`]: under `cargo run`, the sibling programs built before they are started
//! - [`monitor`]: the `monitor` program; [`monitor_source`]: where it gets what it shows (the
//!   view is [`crate::view`])
//! - `remote` (cargo feature `remote`): the run over Zenoh, for monitors on other machines
//! - `foxglove` (cargo feature `foxglove`): a monitor that serves the run to Foxglove
//! - [`realtime`]: the real-time profile applied to the machine, and what took effect;
//!   [`machine`]: what the machine is (CPU, hypervisor, idle states, kernel), named with every figure
//! - [`supervision`]: starting, watching, restarting and stopping the set (the `supervisor`)

pub mod bus;
pub mod cargo_run;
pub mod cli;
pub mod clock;
pub mod floor;
#[cfg(feature = "foxglove")]
pub mod foxglove;
pub mod latency;
pub mod launch;
pub mod machine;
pub mod monitor;
pub mod monitor_source;
pub mod pacing;
pub mod realtime;
#[cfg(feature = "remote")]
pub mod remote;
pub mod runner;
pub mod sim_program;
pub mod spin;
pub mod supervision;
pub mod tune;
