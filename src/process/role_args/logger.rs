//! The logger's flags: its run folder, the run's planned length, lockstep, and continuing the
//! folder of a logger that died.

use std::ffi::OsString;
use std::path::PathBuf;

use clap::Parser;

use super::{Argv, ChildArgs};
use crate::config::Role;
use crate::process::cli::{Failure, ProcessArgs, ProcessSetup};
use crate::process::runner::{Cadence, logger::LoggerOptions};
use crate::run::run_folder::{self, OutFolder};

/// Records a run of the process set into a run folder.
#[derive(Parser, Debug, Clone, PartialEq)]
#[command(name = Role::Logger.as_str(), version)]
pub struct LoggerArgs {
    #[command(flatten)]
    pub process: ProcessArgs,
    /// Run folder (default: runs/<timestamp>-<run>): a new or empty folder, or the folder
    /// whose scenario.toml is CONFIG (the supervisor's run folder).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Planned run length in seconds, as given to the plant (default: the scenario's).
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// The plant runs in lockstep (the tick period is then not measured).
    #[arg(long)]
    pub lockstep: bool,
    /// Continue the run folder of a logger that died (the supervisor's restart): append to its
    /// trace, count the ticks it missed, write the samples to the next free run.N.mcap.
    #[arg(long, requires = "out")]
    pub resume: bool,
}

impl LoggerArgs {
    /// The logger's scenario (its duration `--duration`'s when given) and its run folder: the
    /// supervisor's, which holds the scenario, or the one a logger restarted with `--resume`
    /// continues; otherwise a folder this logger claims (bad input when it holds something).
    pub fn prepare(&self) -> Result<(ProcessSetup, PathBuf), Failure> {
        let mut setup = self.process.setup()?;
        if let Some(duration) = self.duration {
            setup.scenario.timing.duration_s = duration;
        }
        let out = match &self.out {
            Some(out) if self.resume || run_folder::holds_scenario(out, &self.process.config) => {
                out.clone()
            }
            out => {
                OutFolder::new(out.clone(), false, setup.run.as_str())
                    .claim()?
                    .dir
            }
        };
        Ok((setup, out))
    }

    /// What the logger's runner is to do.
    pub fn options(&self) -> LoggerOptions {
        LoggerOptions {
            cadence: Cadence::lockstep(self.lockstep),
            resume: self.resume,
        }
    }
}

impl ChildArgs for LoggerArgs {
    const PROGRAM: Role = Role::Logger;

    fn to_args(&self) -> Vec<OsString> {
        let mut argv = Argv::new(&self.process);
        argv.option("--out", self.out.as_ref());
        argv.option("--duration", self.duration.map(|s| s.to_string()));
        argv.flag(self.lockstep, "--lockstep");
        argv.flag(self.resume, "--resume");
        argv.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::process::role_args::{assert_round_trips, parsed, process};

    #[test]
    fn the_logger_reads_what_it_is_given() {
        assert_round_trips(|process, all| LoggerArgs {
            process,
            out: all.then(|| "runs/x y".into()),
            duration: all.then_some(1e-3),
            lockstep: all,
            resume: all,
        });
    }

    #[test]
    fn resume_needs_the_folder() {
        let args: [OsString; 2] = [process(false).config.into(), "--resume".into()];
        let error = LoggerArgs::try_parse_from(["logger".into()].iter().chain(&args)).unwrap_err();
        assert_eq!(
            error.kind(),
            clap::error::ErrorKind::MissingRequiredArgument
        );
        let args = [
            args[0].clone(),
            "--out".into(),
            "d".into(),
            "--resume".into(),
        ];
        assert_eq!(parsed::<LoggerArgs>(&args).out, Some("d".into()));
    }
}
