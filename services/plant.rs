//! `plant`: the simulated robot of a run. Paces the ticks (real time on absolute deadlines, or
//! lockstep on the commands), applies the latest command, integrates, publishes the pose
//! (`neuroadaptive::process::runner::plant`; its flags: `neuroadaptive::process::role_args::PlantArgs`).

use std::process::ExitCode;

use clap::Parser;
use neuroadaptive::config::Role;
use neuroadaptive::process::cli::{Failure, exit_with, stop_flag};
use neuroadaptive::process::role_args::PlantArgs;
use neuroadaptive::process::runner::plant;

fn run(args: PlantArgs) -> Result<(), Failure> {
    let setup = args.process.setup()?;
    let options = args.check(&setup.scenario)?;
    plant::run(&setup, options, &*stop_flag()?)
}

fn main() -> ExitCode {
    exit_with(Role::Plant.as_str(), run(PlantArgs::parse()))
}
