//! `controller`: the adaptive (or nominal) controller of a run. Woken when a pose or reference
//! arrives, it pairs them by tick, sends the command, then does the step's deferred work (the
//! EKF's pass over P) and publishes a status sample (`neuroadaptive::process::runner::controller`;
//! its flags: `neuroadaptive::process::role_args::ControllerArgs`).

use std::process::ExitCode;

use clap::Parser;
use neuroadaptive::config::Role;
use neuroadaptive::process::cli::{Failure, exit_with, stop_flag};
use neuroadaptive::process::role_args::ControllerArgs;
use neuroadaptive::process::runner::controller;

fn run(args: ControllerArgs) -> Result<(), Failure> {
    let options = args.check()?;
    let setup = args.process.setup()?;
    controller::run(&setup, options, &*stop_flag()?)
}

fn main() -> ExitCode {
    exit_with(Role::Controller.as_str(), run(ControllerArgs::parse()))
}
