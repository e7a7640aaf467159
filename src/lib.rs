//! Neuro-adaptive trajectory tracking of a unicycle (Bugeja & Fabri, ICINCO 2005): the library
//! shared by every process, in six layers, each using only the ones listed before it.
//!
//! - [`config`]: the scenario (`configs/*.toml`), validated; every layer reads it
//! - [`paper`]: the algorithm — kinematics, reference, networks, EKF, control law, plant. It knows
//!   nothing of processes, clocks or files.
//! - [`wire`]: the fixed-layout samples the processes exchange
//! - [`run`]: one run and what it leaves on disk — the in-process loop, trace, summary, figure, MCAP
//! - [`view`]: what the `monitor` program shows, fed samples from any source (no transport)
//! - [`process`]: the process set — iceoryx2 topology, pacing, pairing, launching and supervising

pub mod config;
pub mod paper;
pub mod process;
pub mod run;
pub mod view;
pub mod wire;
