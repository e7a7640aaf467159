//! `bridge`: carries a run's read-only topics (pose, reference, status, run state) to other
//! machines over Zenoh, for remote monitors; started by `supervisor --remote ENDPOINT`. Nothing a
//! remote peer puts reaches the run or another monitor. The program is [`neuroadaptive::program::bridge`];
//! this main reads its flags. See docs/remote.md.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use neuroadaptive::process::cli::{ProcessArgs, exit_with};
use neuroadaptive::program::bridge;

/// Puts a run's pose, reference, status and run state on Zenoh (read-only: nothing comes back).
#[derive(Parser, Debug)]
#[command(name = "bridge", version)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
    /// Zenoh endpoint to listen on for remote monitors, e.g. tcp/127.0.0.1:7447.
    #[arg(long, value_name = "ENDPOINT")]
    listen: String,
    /// Zenoh's own configuration file (JSON5); --listen and the bridge's access control are
    /// set over it.
    #[arg(long, value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let served = (args.process.setup())
        .and_then(|setup| bridge::serve(&setup, &args.listen, args.zenoh_config.as_deref()));
    exit_with("bridge", served)
}
