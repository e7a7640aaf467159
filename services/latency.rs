//! `latency`: the controller in isolation. Runs the real `controller` process (starting it, or
//! attaching to one started by hand with the same `--run`), plays the plant and the reference in
//! closed loop (the paper's scenario, so the controller sees realistic inputs), and measures per
//! tick the pose-publish to command-receive round trip, the controller's own compute time (from
//! its status samples) and missed deadlines.
//! The harness is `neuroadaptive::program::latency`.

use std::process::ExitCode;

use clap::Parser;
use neuroadaptive::process::cli::exit_with;
use neuroadaptive::program::latency::{self, LatencyArgs};

fn main() -> ExitCode {
    exit_with("latency", latency::run(LatencyArgs::parse()))
}
