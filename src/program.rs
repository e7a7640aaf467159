//! The whole programs, each built from the mechanisms below ([`crate::process`]) and the layers
//! under them; a program's `main` in `services/` parses its flags and calls in here.
//!
//! - [`supervision`]: the `supervisor`, which starts, watches, restarts and stops the set (and
//!   its chaos soak)
//! - [`latency`]: the `latency` harness (the controller measured alone), its `--floor` and its
//!   `--tune`
//! - [`monitor`]: the `monitor` program, its sources (the run's topics, or its bridge over
//!   Zenoh) and its servers (the terminal, Foxglove)
//! - `bridge` (cargo feature `remote`): the `bridge` program, the run's read-only topics on Zenoh
//! - [`sim`]: the `sim` program (the run in one process, sweeps, replay); it uses no transport

#[cfg(feature = "remote")]
pub mod bridge;
pub mod latency;
pub mod monitor;
pub mod sim;
pub mod supervision;
