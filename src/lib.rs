//! Neuro-adaptive trajectory tracking of a unicycle (Bugeja & Fabri, ICINCO 2005): the library
//! shared by every process, in eight layers, each using only the ones listed before it.
//!
//! - [`config`]: the scenario (`configs/*.toml`), validated; every layer reads it
//! - [`paper`]: the algorithm — kinematics, reference, networks, EKF, control law, plant. It knows
//!   nothing of processes, clocks or files.
//! - [`wire`]: the fixed-layout samples the processes exchange
//! - [`node`]: each process role as a plain state machine, samples in and out, no clock or
//!   transport inside
//! - [`run`]: one run and what it leaves on disk — the in-process loop and the replay, trace,
//!   summary, figure, MCAP
//! - [`view`]: what the `monitor` program shows, fed samples from any source (no transport)
//! - [`process`]: the process set's mechanisms — the runners of the nodes over iceoryx2, pacing,
//!   launching, the machine's real-time profile
//! - [`program`]: the whole programs built from them — supervisor, latency harness, monitor,
//!   bridge, sim

pub mod config;
pub mod node;
pub mod paper;
pub mod process;
pub mod program;
pub mod run;
pub mod view;
pub mod wire;
