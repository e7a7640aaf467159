//! `logger`: subscribes to every topic of a run and writes its run folder (trace.csv,
//! weights.csv, summary.json, scenario.toml, run.mcap, figure.png), the same contract as `sim`,
//! plus what only a process-set run has (`neuroadaptive::process::runner::logger`, the
//! recorder `neuroadaptive::run::recorder`; its flags: `neuroadaptive::process::role_args::LoggerArgs`).

use std::io::Write;
use std::process::ExitCode;

use clap::Parser;
use neuroadaptive::config::Role;
use neuroadaptive::process::cli::{Failure, exit_with, stop_flag};
use neuroadaptive::process::role_args::LoggerArgs;
use neuroadaptive::process::runner::logger;

fn run(args: LoggerArgs) -> Result<(), Failure> {
    let (setup, out) = args.prepare()?;
    let written = logger::run(&setup, &out, args.options(), &*stop_flag()?)?;
    let _ = writeln!(
        std::io::stdout().lock(),
        "run folder written: {}",
        written.display()
    );
    Ok(())
}

fn main() -> ExitCode {
    exit_with(Role::Logger.as_str(), run(LoggerArgs::parse()))
}
