//! The controller's flags (the standby's too: the controller program with `--standby`), and the
//! controller the latency harness starts and measures.

use std::ffi::OsString;

use clap::Parser;
use clap::builder::PossibleValue;

use super::{Argv, ChildArgs};
use crate::config::value::positive_finite;
use crate::config::{ControllerKind, Role};
use crate::node::controller::Mode;
use crate::process::cli::{Failure, ProcessArgs};
use crate::process::launch::{ChildProcess, Program};
use crate::process::runner::controller::ControllerOptions;

/// Tracking controller of a run: pose + reference in, command out, one tick at a time.
#[derive(Parser, Debug, Clone, PartialEq)]
#[command(name = Role::Controller.as_str(), version)]
pub struct ControllerArgs {
    #[command(flatten)]
    pub process: ProcessArgs,
    /// Answer every pose at once with the reference's own velocities, skipping the controller's
    /// work: what iceoryx2 and the wake-up path alone cost (for the latency harness).
    #[arg(long)]
    pub echo: bool,
    /// Resume from the latest estimator checkpoint of the run (a restart mid-run).
    #[arg(long)]
    pub resume: bool,
    /// The wall-clock period of the poses in ms, when it is not the scenario's T (the latency
    /// harness's --period-ms): where a spinning controller expects the next pose.
    #[arg(long, value_name = "MS", allow_negative_numbers = true)]
    pub wall_period_ms: Option<f64>,
    /// Run as the run's standby controller: answer every pose on the standby's command service,
    /// which the plant reads only when the controller's command is late (docs/protocol.md).
    #[arg(long)]
    pub standby: bool,
    /// The law to run instead of the scenario's controller.kind.
    #[arg(long, value_enum, value_name = "LAW")]
    pub law: Option<ControllerKind>,
}

/// `--law`: the project's two laws, by their names in the scenario.
impl clap::ValueEnum for ControllerKind {
    fn value_variants<'a>() -> &'a [Self] {
        &[ControllerKind::Adaptive, ControllerKind::Nominal]
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        Some(PossibleValue::new(self.as_str()))
    }
}

impl ControllerArgs {
    /// The controller with no flag but the common ones.
    pub fn new(process: ProcessArgs) -> Self {
        ControllerArgs {
            process,
            echo: false,
            resume: false,
            wall_period_ms: None,
            standby: false,
            law: None,
        }
    }

    /// What the controller's runner is to do; a `--wall-period-ms` that is not a number > 0 is
    /// bad input.
    pub fn check(&self) -> Result<ControllerOptions, Failure> {
        let wall_period_s = match self.wall_period_ms {
            Some(ms) if positive_finite(ms).is_some() => Some(ms / 1e3),
            Some(ms) => {
                return Err(Failure::bad_input(format!(
                    "--wall-period-ms {ms}: must be a number > 0"
                )));
            }
            None => None,
        };
        Ok(ControllerOptions {
            mode: if self.echo { Mode::Echo } else { Mode::Control },
            resume: self.resume,
            wall_period_s,
            standby: self.standby,
            law: self.law,
        })
    }

    /// The controller the latency harness measures, poses every `period_ms` (0: as fast as it
    /// answers): with `--echo` when asked, which only the project's controller has (a scenario's
    /// `command` is bad input then), and for the project's controller `--wall-period-ms`, so that
    /// it predicts the next pose from the poses' wall period (a spinning one polls where it is
    /// due; the scenario's T stays the model's).
    pub fn measured(
        process: ProcessArgs,
        echo: bool,
        period_ms: f64,
        command: Option<&[String]>,
    ) -> Result<Self, Failure> {
        if echo && command.is_some() {
            return Err(Failure::bad_input(
                "--echo: the scenario's controller command is not the project's controller",
            ));
        }
        Ok(ControllerArgs {
            echo,
            wall_period_ms: (command.is_none() && period_ms > 0.0).then_some(period_ms),
            ..ControllerArgs::new(process)
        })
    }
}

/// Starts the program of the controller slot as the supervisor fills it (the scenario's
/// `command`, or the project's controller) with `args` (the harness's: [`ControllerArgs::measured`]).
pub fn start_in_slot(
    command: Option<&[String]>,
    args: &ControllerArgs,
) -> Result<ChildProcess, Failure> {
    let program = Program::for_slot(Role::Controller.as_str(), command)?;
    Ok(program.start(Role::Controller.as_str(), &args.to_args())?)
}

impl ChildArgs for ControllerArgs {
    const PROGRAM: Role = Role::Controller;

    /// `--echo` comes before `--realtime`, as the latency harness has always written it.
    fn to_args(&self) -> Vec<OsString> {
        let mut argv = Argv::head(&self.process);
        argv.flag(self.echo, "--echo");
        argv.flag(self.process.realtime, "--realtime");
        argv.option(
            "--wall-period-ms",
            self.wall_period_ms.map(|ms| ms.to_string()),
        );
        argv.flag(self.standby, "--standby");
        argv.option("--law", self.law.map(ControllerKind::as_str));
        argv.flag(self.resume, "--resume");
        argv.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::process::role_args::{assert_round_trips, parsed, process};

    fn strings(args: &[OsString]) -> Vec<&str> {
        args.iter().map(|a| a.to_str().unwrap()).collect()
    }

    #[test]
    fn the_controller_reads_what_it_is_given() {
        for law in [
            None,
            Some(ControllerKind::Adaptive),
            Some(ControllerKind::Nominal),
        ] {
            assert_round_trips(|process, all| ControllerArgs {
                process,
                echo: all,
                resume: all,
                wall_period_ms: all.then_some(-2.5),
                standby: all,
                law,
            });
        }
    }

    #[test]
    fn a_wall_period_must_be_a_number_above_zero() {
        let with = |ms: f64| ControllerArgs {
            wall_period_ms: Some(ms),
            ..ControllerArgs::new(process(false))
        };
        assert_eq!(with(2.5).check().unwrap().wall_period_s, Some(2.5e-3));
        for ms in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let failure = with(ms).check().unwrap_err();
            assert_eq!(failure.status.code(), 2);
            assert_eq!(
                failure.message,
                format!("--wall-period-ms {ms}: must be a number > 0")
            );
        }
        let options = ControllerArgs::new(process(false)).check().unwrap();
        assert_eq!((options.mode, options.wall_period_s), (Mode::Control, None));
    }

    #[test]
    fn the_harness_gives_the_controller_the_command_line_it_always_had() {
        let measured = ControllerArgs::measured(process(true), true, 2.5, None).unwrap();
        let args = measured.to_args();
        assert_eq!(
            strings(&args),
            [
                "runs/x/scenario.toml",
                "--run",
                "x-1",
                "--seed",
                "18446744073709551615",
                "--echo",
                "--realtime",
                "--wall-period-ms",
                "2.5"
            ]
        );
        assert_eq!(parsed::<ControllerArgs>(&args), measured);
        // A scenario's program gets neither --echo nor --wall-period-ms; --period-ms 0 no period.
        let command = ["/opt/my/ctl".to_string()];
        let own = ControllerArgs::measured(process(false), false, 2.5, Some(&command)).unwrap();
        assert_eq!(
            strings(&own.to_args()),
            ["runs/x/scenario.toml", "--run", "main"]
        );
        let flat_out = ControllerArgs::measured(process(false), false, 0.0, None).unwrap();
        assert_eq!(
            parsed::<ControllerArgs>(&flat_out.to_args()).wall_period_ms,
            None
        );
        let refused = ControllerArgs::measured(process(false), true, 2.5, Some(&command));
        assert_eq!(refused.unwrap_err().status.code(), 2);
    }
}
