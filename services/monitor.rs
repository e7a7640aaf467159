//! `monitor`: a live view of a running set, on the run's machine or, with `--remote`, from
//! another one through the run's bridge over Zenoh; read-only, it ends with the run (exit 0 on
//! the plant's final state, 1 when there is no such run or its processes vanish without one).
//! The program is [`neuroadaptive::program::monitor`]; this main checks its flags.

use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use neuroadaptive::config::value::{non_negative_finite, positive_finite};
use neuroadaptive::process::bus::RunName;
use neuroadaptive::process::cli::{Failure, exit_with};
use neuroadaptive::process::role_args::MonitorArgs;
use neuroadaptive::program::monitor::{self, MonitorOptions, Ros2Options, watch};

/// `--namespace` and `ROS_DOMAIN_ID` checked, before any run is waited for (a build without
/// ROS 2 refuses `--ros2` itself).
#[cfg(feature = "ros2")]
fn ros2_options(namespace: &str) -> Result<Ros2Options, Failure> {
    let (domain, namespace) = neuroadaptive::process::ros2::participant::place(namespace)?;
    Ok(Ros2Options { domain, namespace })
}

#[cfg(not(feature = "ros2"))]
fn ros2_options(namespace: &str) -> Result<Ros2Options, Failure> {
    Ok(Ros2Options {
        domain: 0,
        namespace: namespace.to_string(),
    })
}

fn options(args: MonitorArgs) -> Result<MonitorOptions, Failure> {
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
        supervised: args.supervised,
        plain: args.plain,
        wait,
        period: args.period,
        remote: args.remote,
        zenoh_config: args.zenoh_config,
    })
}

fn main() -> ExitCode {
    exit_with(
        "monitor",
        options(MonitorArgs::parse()).and_then(|o| watch(&o)),
    )
}
