//! `reference`: publishes the figure-of-eight reference ahead of its ticks, so the controller
//! always has sample k when pose k arrives (`neuroadaptive::process::runner::reference`; its
//! flags: `neuroadaptive::process::role_args::ReferenceArgs`).

use std::process::ExitCode;

use clap::Parser;
use neuroadaptive::config::Role;
use neuroadaptive::process::cli::{Failure, exit_with, stop_flag};
use neuroadaptive::process::role_args::ReferenceArgs;
use neuroadaptive::process::runner::{Cadence, reference};

fn run(args: ReferenceArgs) -> Result<(), Failure> {
    let setup = args.process.setup()?;
    reference::run(&setup, Cadence::lockstep(args.lockstep), &*stop_flag()?)
}

fn main() -> ExitCode {
    exit_with(Role::Reference.as_str(), run(ReferenceArgs::parse()))
}
