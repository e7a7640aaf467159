//! `logger`: subscribes to every topic of a run and writes its run folder (trace.csv,
//! weights.csv, summary.json, scenario.toml, run.mcap, figure.png), the same contract as `sim`,
//! plus what only a process-set run has (`neuroadaptive::process::runner::logger`, the
//! recorder `neuroadaptive::run::recorder`).

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use neuroadaptive::process::cli::{Failure, ProcessArgs, exit_with, stop_flag};
use neuroadaptive::process::runner::{
    Cadence,
    logger::{self, LoggerOptions},
};
use neuroadaptive::run::run_folder::{self, OutFolder};

/// Records a run of the process set into a run folder.
#[derive(Parser, Debug)]
#[command(name = "logger", version)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
    /// Run folder (default: runs/<timestamp>-<run>): a new or empty folder, or the folder
    /// whose scenario.toml is CONFIG (the supervisor's run folder).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Planned run length in seconds, as given to the plant (default: the scenario's).
    #[arg(long, allow_negative_numbers = true)]
    duration: Option<f64>,
    /// The plant runs in lockstep (the tick period is then not measured).
    #[arg(long)]
    lockstep: bool,
    /// Continue the run folder of a logger that died (the supervisor's restart): append to its
    /// trace, count the ticks it missed, write the samples to the next free run.N.mcap.
    #[arg(long, requires = "out")]
    resume: bool,
}

fn run(args: Args) -> Result<(), Failure> {
    let mut setup = args.process.setup()?;
    if let Some(duration) = args.duration {
        setup.scenario.timing.duration_s = duration;
    }
    // The supervisor made the run folder and wrote the scenario there; a logger restarted with
    // --resume continues its folder. Otherwise the folder is this logger's to claim.
    let out = match args.out {
        Some(out) if args.resume || run_folder::holds_scenario(&out, &args.process.config) => out,
        out => OutFolder::new(out, false, setup.run.as_str()).claim()?.dir,
    };
    let options = LoggerOptions {
        cadence: Cadence::lockstep(args.lockstep),
        resume: args.resume,
    };
    let written = logger::run(&setup, &out, options, &*stop_flag()?)?;
    let _ = writeln!(
        std::io::stdout().lock(),
        "run folder written: {}",
        written.display()
    );
    Ok(())
}

fn main() -> ExitCode {
    exit_with("logger", run(Args::parse()))
}
