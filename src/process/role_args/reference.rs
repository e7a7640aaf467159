//! The reference's flags: whether it follows a lockstep plant.

use std::ffi::OsString;

use clap::Parser;

use super::{Argv, ChildArgs};
use crate::config::Role;
use crate::process::cli::ProcessArgs;

/// Reference generator of a run (eq 37).
#[derive(Parser, Debug, Clone, PartialEq)]
#[command(name = Role::Reference.as_str(), version)]
pub struct ReferenceArgs {
    #[command(flatten)]
    pub process: ProcessArgs,
    /// The plant runs in lockstep: follow its poses as they come.
    #[arg(long)]
    pub lockstep: bool,
}

impl ChildArgs for ReferenceArgs {
    const PROGRAM: Role = Role::Reference;

    fn to_args(&self) -> Vec<OsString> {
        let mut argv = Argv::new(&self.process);
        argv.flag(self.lockstep, "--lockstep");
        argv.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::process::role_args::assert_round_trips;

    #[test]
    fn the_reference_reads_what_it_is_given() {
        assert_round_trips(|process, all| ReferenceArgs {
            process,
            lockstep: all,
        });
    }
}
