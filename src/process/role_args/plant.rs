//! The plant's flags: lockstep (paced by the logger) or real time, and the run's length.

use std::ffi::OsString;

use clap::Parser;

use super::{Argv, ChildArgs};
use crate::config::{MAX_TICKS, Role, Scenario, run_ticks};
use crate::process::cli::{Failure, ProcessArgs};
use crate::process::runner::{Cadence, plant::PlantOptions};

/// Simulated unicycle: publishes pose k on tick k, applies command k over [k, k+1).
#[derive(Parser, Debug, Clone, PartialEq)]
#[command(name = Role::Plant.as_str(), version)]
pub struct PlantArgs {
    #[command(flatten)]
    pub process: ProcessArgs,
    /// Wait for command k instead of the clock (as fast as the loop goes, deterministic).
    #[arg(long)]
    pub lockstep: bool,
    /// Lockstep: keep within `bus::LOGGER_WINDOW` ticks of the logger's progress, so that its
    /// buffers never overflow (the supervisor sets this; a plant started by hand need not).
    #[arg(long, requires = "lockstep")]
    pub paced_by_logger: bool,
    /// Run length in seconds (default: the scenario's timing.duration_s).
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
}

impl PlantArgs {
    /// What the plant's runner is to do with `scenario`: the run's ticks are `--duration`'s
    /// (bad input unless it is at least one period and at most `MAX_TICKS` periods) or the
    /// scenario's.
    pub fn check(&self, scenario: &Scenario) -> Result<PlantOptions, Failure> {
        let period = scenario.timing.period_s;
        let ticks = match self.duration {
            Some(d) => run_ticks(d, period).ok_or_else(|| {
                Failure::bad_input(format!(
                    "--duration {d}: must be at least one period ({period} s) and at most {MAX_TICKS} periods"
                ))
            })?,
            None => scenario.ticks(),
        };
        Ok(PlantOptions {
            cadence: Cadence::lockstep(self.lockstep),
            paced_by_logger: self.paced_by_logger,
            ticks,
        })
    }
}

impl ChildArgs for PlantArgs {
    const PROGRAM: Role = Role::Plant;

    fn to_args(&self) -> Vec<OsString> {
        let mut argv = Argv::new(&self.process);
        argv.flag(self.lockstep, "--lockstep");
        argv.flag(self.paced_by_logger, "--paced-by-logger");
        argv.option("--duration", self.duration.map(|s| s.to_string()));
        argv.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::process::role_args::{assert_round_trips, parsed, process};

    #[test]
    fn the_plant_reads_what_it_is_given() {
        assert_round_trips(|process, all| PlantArgs {
            process,
            lockstep: all,
            paced_by_logger: all,
            duration: all.then_some(-0.125),
        });
    }

    fn scenario() -> Scenario {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/paper.toml");
        Scenario::load(&path).unwrap()
    }

    #[test]
    fn a_duration_sets_the_ticks_within_their_bounds() {
        let scenario = scenario();
        let plant = |duration: &str| {
            let args = [
                process(false).config.into(),
                "--duration".into(),
                duration.into(),
            ];
            parsed::<PlantArgs>(&args).check(&scenario)
        };
        let period = scenario.timing.period_s;
        assert_eq!(plant("1").unwrap().ticks, run_ticks(1.0, period).unwrap());
        let failure = plant("-1").unwrap_err();
        assert_eq!(failure.status.code(), 2);
        assert_eq!(
            failure.message,
            format!(
                "--duration -1: must be at least one period ({period} s) and at most {MAX_TICKS} periods"
            )
        );
        let none = parsed::<PlantArgs>(&[process(false).config.into()]);
        assert_eq!(none.check(&scenario).unwrap().ticks, scenario.ticks());
    }
}
