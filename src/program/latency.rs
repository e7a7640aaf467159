//! The `latency` harness: the controller in isolation. Runs the real `controller` process (starting it, or
//! attaching to one started by hand with the same `--run`), plays the plant and the reference in
//! closed loop (the paper's scenario, so the controller sees realistic inputs), and measures per
//! tick the pose-publish to command-receive round trip, the controller's own compute time (from
//! its status samples) and missed deadlines.
//!
//! - [`harness`]: the measured loop (the harness plays the plant and the reference with their
//!   nodes); [`floor_first`]: the transport's floor measured first, on request
//! - [`load`]: `--load`, processes that keep CPUs busy meanwhile
//! - [`tuning`]: `--tune`, the candidate profiles each measured by a harness of its own
//! - [`report`]: what a measurement writes and prints

mod floor;
mod floor_first;
mod harness;
mod load;
mod profiles;
mod report;
mod tuning;

use std::path::PathBuf;

pub use harness::run;

/// Measures the controller process's control-loop latency.
#[derive(clap::Parser, Debug)]
#[command(name = "latency", version)]
pub struct LatencyArgs {
    /// Scenario file.
    #[arg(default_value = "configs/paper.toml")]
    pub config: PathBuf,
    /// Run name; a controller already running under it is used instead of starting one.
    #[arg(long, default_value = "latency")]
    pub run: String,
    /// Seed (default: the scenario's).
    #[arg(long, allow_negative_numbers = true)]
    pub seed: Option<u64>,
    /// Ticks to measure [default: 10000; with --tune, 2000 per candidate].
    #[arg(long, allow_negative_numbers = true)]
    pub ticks: Option<u64>,
    /// Tick period in ms; 0 = as fast as possible (the next tick as soon as the command is in).
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
    pub period_ms: f64,
    /// Also write the figures as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Start the controller with --echo: it answers at once, so the figures are iceoryx2's and
    /// the wake-up path's alone.
    #[arg(long)]
    pub echo: bool,
    /// Leave the scenario's real-time profile off (for the figures without it): the harness and
    /// the controller it starts then run as started, and /dev/cpu_dma_latency is not held.
    #[arg(long)]
    pub no_realtime: bool,
    /// First measure the transport's floor on this machine (two bare processes, ping and pong
    /// every period, once polling and once woken by events, `--floor-ticks` each), then give the
    /// controller's round trip also as a ratio to it.
    #[arg(long)]
    pub floor: bool,
    /// Pings per floor measurement.
    #[arg(long, default_value_t = 2000, requires = "floor")]
    pub floor_ticks: u64,
    /// Measure the candidate real-time profiles on this machine (no knob, the scenario's, each
    /// knob alone, the spin windows), each by a harness and a controller of its own, print them
    /// side by side and the best as a `[realtime]` block to paste into a scenario.
    #[arg(long, conflicts_with_all = ["echo", "no_realtime"])]
    pub tune: bool,
    /// With --tune: the most CPU a spin window may cost each spinning process, in % of one CPU.
    #[arg(long, default_value_t = 5.0, requires = "tune")]
    pub cpu_budget: f64,
    /// With --tune: also write the best `[realtime]` block to this file.
    #[arg(long, requires = "tune")]
    pub tune_out: Option<PathBuf>,
    /// Keep this many CPUs busy while measuring: as many processes that only spin, at the
    /// priority the harness was started with (what a profile must hold up under: other work).
    #[arg(long, default_value_t = 0)]
    pub load: usize,
    /// One of the `--load` processes (started by `--load`).
    #[arg(long, hide = true)]
    pub busy: bool,
    /// The answering side of a floor measurement (started by `--floor`).
    #[arg(long, hide = true, value_name = "polled|woken")]
    pub floor_pong: Option<String>,
}
