//! `monitor`: a live view of a running set, on the run's machine or, with `--remote`, from
//! another one through the run's bridge over Zenoh; read-only, it ends with the run (exit 0 on
//! the plant's final state, 1 when there is no such run or its processes vanish without one).
//! The program is [`neuroadaptive::program::monitor`]; this main checks its flags.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use neuroadaptive::config::value::{non_negative_finite, positive_finite};
use neuroadaptive::process::bus::{self, RunName};
use neuroadaptive::process::cli::{Failure, exit_with};
use neuroadaptive::program::monitor::{self, MonitorOptions, Ros2Options, watch};

/// `--namespace` and `ROS_DOMAIN_ID` checked, before any run is waited for (a build without
/// ROS 2 refuses `--ros2` itself).
#[cfg(feature = "ros2")]
fn ros2_options(namespace: &str) -> Result<Ros2Options, Failure> {
    use neuroadaptive::process::ros2::participant;
    Ok(Ros2Options {
        domain: participant::domain_from_environment()?,
        namespace: participant::namespace(namespace)?,
    })
}

#[cfg(not(feature = "ros2"))]
fn ros2_options(namespace: &str) -> Result<Ros2Options, Failure> {
    Ok(Ros2Options {
        domain: 0,
        namespace: namespace.to_string(),
    })
}

/// Live view of a running set: charts of the errors, command, mean diag(P) and timing, the
/// x-y path against the reference, and the latest numbers.
#[derive(Parser, Debug)]
#[command(name = "monitor", version)]
struct Args {
    /// Name of the run to watch.
    #[arg(long, default_value = bus::DEFAULT_RUN)]
    run: String,
    /// One line per second on stdout instead of the full-screen view (for logs and tests).
    #[arg(long)]
    plain: bool,
    /// How long to wait for a run that is not there yet (locally: its processes; remotely: its
    /// bridge), in seconds; 0 gives up at once [default: as long as it takes].
    #[arg(long, value_name = "SECONDS")]
    wait: Option<f64>,
    /// Tick period of the run's scenario (timing.period_s), for the simulated time shown
    /// [default: the run's own, which a local run's services carry; else 0.01].
    #[arg(long)]
    period: Option<f64>,
    /// Watch from another machine: the Zenoh endpoint of the run's bridge
    /// (`supervisor --remote`), e.g. tcp/robot.local:7447. Needs no iceoryx2 here.
    #[arg(long, value_name = "ENDPOINT")]
    remote: Option<String>,
    /// Zenoh's own configuration file (JSON5) for --remote, passed through unchanged: TLS,
    /// access control, ... (docs/remote.md). The endpoint of --remote is set over it.
    #[arg(long, value_name = "FILE", requires = "remote")]
    zenoh_config: Option<PathBuf>,
    /// Serve the run over the Foxglove WebSocket protocol on ADDR:PORT instead of showing it
    /// (open `ws://ADDR:PORT` in Foxglove or Lichtblick); one line a second on stdout, as --plain.
    #[arg(long, value_name = "ADDR:PORT", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    foxglove: Option<String>,
    /// Mirror the run into the ROS 2 graph instead of showing it: standard topics (odom, /tf,
    /// the reference, the commands, the paths, /diagnostics) on the domain ROS_DOMAIN_ID names
    /// (docs/ros2.md); one line a second on stdout, as --plain.
    #[arg(long, conflicts_with = "foxglove")]
    ros2: bool,
    /// The ROS 2 namespace of the mirror's node and relative topics, e.g. /robot1.
    #[arg(long, value_name = "NS", requires = "ros2", default_value = "/")]
    namespace: String,
}

fn options(args: Args) -> Result<MonitorOptions, Failure> {
    let run = RunName::new(&args.run).map_err(Failure::bad_input)?;
    if let Some(period) = args.period.filter(|p| positive_finite(*p).is_none()) {
        return Err(Failure::bad_input(format!(
            "--period {period}: must be a positive number of seconds"
        )));
    }
    let wait = match args.wait {
        Some(s) if non_negative_finite(s).is_some() => Some(Duration::from_secs_f64(s)),
        Some(s) => {
            return Err(Failure::bad_input(format!(
                "--wait {s}: must be a number of seconds, 0 or more"
            )));
        }
        None => None,
    };
    let foxglove = args
        .foxglove
        .map(|a| monitor::listen_address(&a).map_err(Failure::bad_input))
        .transpose()?;
    let ros2 = match args.ros2 {
        true => Some(ros2_options(&args.namespace)?),
        false => None,
    };
    Ok(MonitorOptions {
        run,
        foxglove,
        ros2,
        plain: args.plain,
        wait,
        period: args.period,
        remote: args.remote,
        zenoh_config: args.zenoh_config,
    })
}

fn main() -> ExitCode {
    exit_with("monitor", options(Args::parse()).and_then(|o| watch(&o)))
}
