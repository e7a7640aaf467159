//! Neuro-adaptive trajectory tracking of a unicycle (Bugeja & Fabri, ICINCO 2005): the library
//! shared by every process, in layers, each using only the ones listed before it.
//!
//! - [`config`]: the scenario (`configs/*.toml`), validated; every layer reads it
//! - [`paper`]: the algorithm — kinematics, reference, networks, EKF, control law, plant. It knows
//!   nothing of processes, clocks or files.
//! - [`wire`]: the fixed-layout samples the processes exchange
//! - [`node`]: each process role as a plain state machine, samples in and out, no clock or
//!   transport inside
//! - [`run`]: one run and what it leaves on disk — the in-process loop and the replay, trace, summary, figure, MCAP
//! - [`process`]: the process set — iceoryx2 topology, pacing, pairing, launching and supervising

pub mod config;
pub mod node;
pub mod paper;
pub mod process;
pub mod run;
pub mod wire;
