//! The process set over iceoryx2: the only layer that knows about processes, clocks and transport.
//!
//! - [`bus`]: the topology (services, limits, per-run prefix) and its open helpers
//! - [`clock`], [`pacing`]: monotonic stamps, absolute deadlines, command pacing
//! - [`pairing`]: pose k with reference k, stale and repeated ticks rejected
//! - [`cli`], [`launch`]: the programs' shared flags, exit codes and child processes
//! - [`monitor_view`]: what the `monitor` program shows
//! - [`realtime`]: the real-time profile applied to the machine, and what took effect
//! - [`supervision`]: starting, watching, restarting and stopping the set (the `supervisor`)

pub mod bus;
pub mod cli;
pub mod clock;
pub mod launch;
pub mod monitor_view;
pub mod pacing;
pub mod pairing;
pub mod realtime;
pub mod supervision;
