//! `supervisor`: runs the paper's experiment through the real process set. Creates the run's
//! services, starts logger, controller, reference and plant (each ready before the first tick),
//! watches and reaps them, reports progress every second, and on Ctrl-C or SIGTERM stops the set
//! in order. Leaves no process and no iceoryx2 file of the run behind. The supervision itself is
//! `neuroadaptive::program::supervision` (`supervise`); this is its main: the flags and the exit
//! status.

use std::process::ExitCode;

use clap::Parser;
use neuroadaptive::process::cli::exit_with;
use neuroadaptive::program::supervision::{SupervisorArgs, supervise};

/// Runs a scenario through the process set (plant, reference, controller, logger) over iceoryx2.
#[derive(Parser, Debug)]
#[command(name = "supervisor", version)]
struct Cli {
    #[command(flatten)]
    args: SupervisorArgs,
}

fn main() -> ExitCode {
    exit_with("supervisor", supervise(&Cli::parse().args))
}
