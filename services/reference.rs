//! `reference`: publishes the figure-of-eight reference ahead of its ticks, so the controller
//! always has sample k when pose k arrives (`neuroadaptive::process::runner::reference`).

use std::process::ExitCode;

use clap::Parser;
use neuroadaptive::process::cli::{Failure, ProcessArgs, exit_with, stop_flag};
use neuroadaptive::process::runner::{Cadence, reference};

/// Reference generator of a run (eq 37).
#[derive(Parser, Debug)]
#[command(name = "reference", version)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
    /// The plant runs in lockstep: follow its poses as they come.
    #[arg(long)]
    lockstep: bool,
}

fn run(args: Args) -> Result<(), Failure> {
    let setup = args.process.setup()?;
    reference::run(&setup, Cadence::lockstep(args.lockstep), &*stop_flag()?)
}

fn main() -> ExitCode {
    exit_with("reference", run(Args::parse()))
}
