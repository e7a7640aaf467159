//! `plant`: the simulated robot of a run. Paces the ticks (real time on absolute deadlines, or
//! lockstep on the commands), applies the latest command, integrates, publishes the pose
//! (`neuroadaptive::process::runner::plant`).

use std::process::ExitCode;

use clap::Parser;
use neuroadaptive::config::{MAX_TICKS, run_ticks};
use neuroadaptive::process::cli::{Failure, ProcessArgs, exit_with, stop_flag};
use neuroadaptive::process::runner::{
    Cadence,
    plant::{self, PlantOptions},
};

/// Simulated unicycle: publishes pose k on tick k, applies command k over [k, k+1).
#[derive(Parser, Debug)]
#[command(name = "plant", version)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
    /// Wait for command k instead of the clock (as fast as the loop goes, deterministic).
    #[arg(long)]
    lockstep: bool,
    /// Lockstep: keep within `bus::LOGGER_WINDOW` ticks of the logger's progress, so that its
    /// buffers never overflow (the supervisor sets this; a plant started by hand need not).
    #[arg(long, requires = "lockstep")]
    paced_by_logger: bool,
    /// Run length in seconds (default: the scenario's timing.duration_s).
    #[arg(long, allow_negative_numbers = true)]
    duration: Option<f64>,
}

fn run(args: Args) -> Result<(), Failure> {
    let setup = args.process.setup()?;
    let period = setup.scenario.timing.period_s;
    let ticks = match args.duration {
        Some(d) => run_ticks(d, period).ok_or_else(|| {
            Failure::bad_input(format!(
                "--duration {d}: must be at least one period ({period} s) and at most {MAX_TICKS} periods"
            ))
        })?,
        None => setup.scenario.ticks(),
    };
    let options = PlantOptions {
        cadence: Cadence::lockstep(args.lockstep),
        paced_by_logger: args.paced_by_logger,
        ticks,
    };
    plant::run(&setup, options, &*stop_flag()?)
}

fn main() -> ExitCode {
    exit_with("plant", run(Args::parse()))
}
