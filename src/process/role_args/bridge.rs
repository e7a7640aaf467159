//! The bridge's flags: where it listens for remote monitors, and Zenoh's own configuration.

use std::ffi::OsString;
use std::path::PathBuf;

use clap::Parser;

use super::{Argv, ChildArgs};
use crate::config::Role;
use crate::process::cli::ProcessArgs;

/// Puts a run's pose, reference, status and run state on Zenoh (read-only: nothing comes back).
#[derive(Parser, Debug, Clone, PartialEq)]
#[command(name = Role::Bridge.as_str(), version)]
pub struct BridgeArgs {
    #[command(flatten)]
    pub process: ProcessArgs,
    /// Zenoh endpoint to listen on for remote monitors, e.g. tcp/127.0.0.1:7447.
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: String,
    /// Zenoh's own configuration file (JSON5); --listen and the bridge's access control are
    /// set over it.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
}

impl ChildArgs for BridgeArgs {
    const PROGRAM: Role = Role::Bridge;

    fn to_args(&self) -> Vec<OsString> {
        let mut argv = Argv::new(&self.process);
        argv.value("--listen", &self.listen);
        argv.option("--zenoh-config", self.zenoh_config.as_ref());
        argv.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::process::role_args::assert_round_trips;

    #[test]
    fn the_bridge_reads_what_it_is_given() {
        assert_round_trips(|process, all| BridgeArgs {
            process,
            listen: "tls/[::1]:7447".into(),
            zenoh_config: all.then(|| "my tls.json5".into()),
        });
    }
}
