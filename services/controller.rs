//! `controller`: the adaptive (or nominal) controller of a run. Woken when a pose or reference
//! arrives, it pairs them by tick, sends the command, then does the step's deferred work (the
//! EKF's pass over P) and publishes a status sample (`neuroadaptive::process::runner::controller`).

use std::process::ExitCode;

use clap::Parser;
use neuroadaptive::config::ControllerKind;
use neuroadaptive::node::controller::Mode;
use neuroadaptive::process::cli::{Failure, ProcessArgs, exit_with, stop_flag};
use neuroadaptive::process::runner::controller::{self, ControllerOptions};

/// Tracking controller of a run: pose + reference in, command out, one tick at a time.
#[derive(Parser, Debug)]
#[command(name = "controller", version)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
    /// Answer every pose at once with the reference's own velocities, skipping the controller's
    /// work: what iceoryx2 and the wake-up path alone cost (for the latency harness).
    #[arg(long)]
    echo: bool,
    /// Resume from the latest estimator checkpoint of the run (a restart mid-run).
    #[arg(long)]
    resume: bool,
    /// The wall-clock period of the poses in ms, when it is not the scenario's T (the latency
    /// harness's --period-ms): where a spinning controller expects the next pose.
    #[arg(long, value_name = "MS", allow_negative_numbers = true)]
    wall_period_ms: Option<f64>,
    /// Run as the run's standby controller: answer every pose on the standby's command service,
    /// which the plant reads only when the controller's command is late (docs/protocol.md).
    #[arg(long)]
    standby: bool,
    /// The law to run instead of the scenario's controller.kind.
    #[arg(long, value_enum, value_name = "LAW")]
    law: Option<Law>,
}

/// `--law`: the project's two laws.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum Law {
    Adaptive,
    Nominal,
}

fn run(args: Args) -> Result<(), Failure> {
    let wall_period_s = match args.wall_period_ms {
        Some(ms) if ms.is_finite() && ms > 0.0 => Some(ms / 1e3),
        Some(ms) => {
            return Err(Failure::bad_input(format!(
                "--wall-period-ms {ms}: must be a number > 0"
            )));
        }
        None => None,
    };
    let setup = args.process.setup()?;
    let options = ControllerOptions {
        mode: if args.echo { Mode::Echo } else { Mode::Control },
        resume: args.resume,
        wall_period_s,
        standby: args.standby,
        law: args.law.map(|law| match law {
            Law::Adaptive => ControllerKind::Adaptive,
            Law::Nominal => ControllerKind::Nominal,
        }),
    };
    controller::run(&setup, options, &*stop_flag()?)
}

fn main() -> ExitCode {
    exit_with("controller", run(Args::parse()))
}
