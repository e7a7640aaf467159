//! `sim`: the paper's closed loop in one process. One run, or a Monte-Carlo study over seeds
//! and a grid of scenario fields (`--set`), compact, resumable and in shards (`sim merge`); the
//! program is `neuroadaptive::program::sim`.

use std::process::ExitCode;

use clap::Parser;
use neuroadaptive::process::cli::exit_with;
use neuroadaptive::program::sim::{self, SimArgs};

fn main() -> ExitCode {
    exit_with("sim", sim::run(SimArgs::parse()))
}
