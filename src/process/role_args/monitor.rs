//! The monitor's flags: which run, how it is shown, from where, and whether it serves the run to
//! Foxglove or mirrors it into ROS 2. The supervisor starts one as the run's mirror
//! (`supervisor --ros2`): `--run NAME --wait S --ros2 --namespace NS --supervised`.

use std::ffi::OsString;
use std::path::PathBuf;

use clap::Parser;

use super::{Argv, ChildArgs};
use crate::config::Role;
use crate::process::bus;

/// Live view of a running set: charts of the errors, command, mean diag(P) and timing, the
/// x-y path against the reference, and the latest numbers.
#[derive(Parser, Debug, Clone, PartialEq)]
#[command(name = "monitor", version)]
pub struct MonitorArgs {
    /// Name of the run to watch.
    #[arg(long, default_value = bus::DEFAULT_RUN)]
    pub run: String,
    /// One line per second on stdout instead of the full-screen view (for logs and tests).
    #[arg(long)]
    pub plain: bool,
    /// How long to wait for a run that is not there yet (locally: its processes; remotely: its
    /// bridge), in seconds; 0 gives up at once [default: as long as it takes].
    #[arg(long, value_name = "SECONDS")]
    pub wait: Option<f64>,
    /// Tick period of the run's scenario (timing.period_s), for the simulated time shown
    /// [default: the run's own, which a local run's services carry; else 0.01].
    #[arg(long)]
    pub period: Option<f64>,
    /// Watch from another machine: the Zenoh endpoint of the run's bridge
    /// (`supervisor --remote`), e.g. tcp/robot.local:7447. Needs no iceoryx2 here.
    #[arg(long, value_name = "ENDPOINT")]
    pub remote: Option<String>,
    /// Zenoh's own configuration file (JSON5) for --remote, passed through unchanged: TLS,
    /// access control, ... (docs/remote.md). The endpoint of --remote is set over it.
    #[arg(long, value_name = "FILE", requires = "remote")]
    pub zenoh_config: Option<PathBuf>,
    /// Serve the run over the Foxglove WebSocket protocol on ADDR:PORT instead of showing it
    /// (open `ws://ADDR:PORT` in Foxglove or Lichtblick); one line a second on stdout, as --plain.
    #[arg(long, value_name = "ADDR:PORT", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    pub foxglove: Option<String>,
    /// Mirror the run into the ROS 2 graph instead of showing it: standard topics (odom, /tf,
    /// the reference, the commands, the paths, /diagnostics) on the domain ROS_DOMAIN_ID names
    /// (docs/ros2.md); one line a second on stdout, as --plain.
    #[arg(long, conflicts_with = "foxglove")]
    pub ros2: bool,
    /// The ROS 2 namespace of the mirror's node and relative topics, e.g. /robot1.
    #[arg(long, value_name = "NS", requires = "ros2", default_value = "/")]
    pub namespace: String,
    /// Started by the supervisor as the run's mirror: says `ready` once it mirrors, and prints
    /// no line a second (the supervisor echoes what its children print).
    #[arg(long, requires = "ros2", hide = true)]
    pub supervised: bool,
}

impl ChildArgs for MonitorArgs {
    const PROGRAM: Role = Role::Mirror;

    fn to_args(&self) -> Vec<OsString> {
        let mut argv = Argv(Vec::new());
        argv.value("--run", &self.run);
        argv.flag(self.plain, "--plain");
        argv.option("--wait", self.wait.map(|s| s.to_string()));
        argv.option("--period", self.period.map(|s| s.to_string()));
        argv.option("--remote", self.remote.as_ref());
        argv.option("--zenoh-config", self.zenoh_config.as_ref());
        if let Some(address) = &self.foxglove {
            argv.value("--foxglove", address);
        }
        argv.flag(self.ros2, "--ros2");
        if self.ros2 {
            argv.value("--namespace", &self.namespace);
        }
        argv.flag(self.supervised, "--supervised");
        argv.0
    }
}

impl MonitorArgs {
    /// The run's mirror into ROS 2 in `namespace`, as the supervisor starts it: it waits up to
    /// `wait_s` for the run.
    pub fn mirror(run: &str, namespace: &str, wait_s: f64) -> MonitorArgs {
        MonitorArgs {
            run: run.into(),
            plain: false,
            wait: Some(wait_s),
            period: None,
            remote: None,
            zenoh_config: None,
            foxglove: None,
            ros2: true,
            namespace: namespace.into(),
            supervised: true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::process::role_args::parsed;

    #[test]
    fn the_monitor_reads_what_it_is_given() {
        let mirror = MonitorArgs::mirror("x-1", "/lab/r1", 30.0);
        assert_eq!(parsed::<MonitorArgs>(&mirror.to_args()), mirror);
        let viewer = MonitorArgs {
            plain: true,
            period: Some(0.001),
            remote: Some("tls/[::1]:7447".into()),
            zenoh_config: Some("my tls.json5".into()),
            foxglove: Some("127.0.0.1:0".into()),
            ros2: false,
            namespace: "/".into(),
            supervised: false,
            ..mirror
        };
        assert_eq!(parsed::<MonitorArgs>(&viewer.to_args()), viewer);
    }
}
