//! `bridge`: carries a run's read-only topics (pose, reference, status, run state) to other
//! machines over Zenoh, for remote monitors; started by `supervisor --remote ENDPOINT`. Nothing a
//! remote peer puts reaches the run or another monitor. The program is [`neuroadaptive::program::bridge`];
//! its flags are [`neuroadaptive::process::role_args::BridgeArgs`]. See docs/remote.md.

use std::process::ExitCode;

use clap::Parser;
use neuroadaptive::config::Role;
use neuroadaptive::process::cli::exit_with;
use neuroadaptive::process::role_args::BridgeArgs;
use neuroadaptive::program::bridge;

fn main() -> ExitCode {
    let args = BridgeArgs::parse();
    let served = (args.process.setup())
        .and_then(|setup| bridge::serve(&setup, &args.listen, args.zenoh_config.as_deref()));
    exit_with(Role::Bridge.as_str(), served)
}
