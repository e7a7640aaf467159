//! What every program's command line shares: loading the scenario, the seed override, and
//! turning errors into a one-line message and one of the documented exit statuses
//! ([`ProgramExit`]: 0 done, 1 failure, 2 bad input, 130 interrupted).

use std::fmt;
use std::path::Path;
use std::process::ExitCode;

use crate::config::{ConfigError, Scenario};

/// How a program ends: every exit status the README documents (*Programs*), decided here and
/// nowhere else.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProgramExit {
    /// It did its job (a run that finished or diverged included).
    Done,
    /// A failure while running (I/O, a child process, a run already going, ...).
    Failed,
    /// Bad input (config, flags): the same status as clap's usage errors.
    BadInput,
    /// Stopped by Ctrl-C or SIGTERM (128 + SIGINT, the shell's convention).
    Interrupted,
}

impl ProgramExit {
    /// The process's exit status.
    pub const fn code(self) -> u8 {
        match self {
            ProgramExit::Done => 0,
            ProgramExit::Failed => 1,
            ProgramExit::BadInput => 2,
            ProgramExit::Interrupted => 130,
        }
    }
}

/// A body that returns nothing did its job.
impl From<()> for ProgramExit {
    fn from((): ()) -> Self {
        ProgramExit::Done
    }
}

impl From<ProgramExit> for ExitCode {
    fn from(exit: ProgramExit) -> Self {
        ExitCode::from(exit.code())
    }
}

/// A program's failure: the message to print and the exit status.
#[derive(Debug)]
pub struct Failure {
    pub message: String,
    pub status: ProgramExit,
}

/// Messages are text or typed errors (their `Display` is the message).
impl Failure {
    pub fn bad_input(message: impl fmt::Display) -> Self {
        Failure {
            message: message.to_string(),
            status: ProgramExit::BadInput,
        }
    }

    pub fn runtime(message: impl fmt::Display) -> Self {
        Failure {
            message: message.to_string(),
            status: ProgramExit::Failed,
        }
    }
}

impl From<std::io::Error> for Failure {
    fn from(e: std::io::Error) -> Self {
        Failure::runtime(e)
    }
}

/// A run folder that holds something is bad input.
impl From<crate::run::run_folder::FolderError> for Failure {
    fn from(e: crate::run::run_folder::FolderError) -> Self {
        match e {
            crate::run::run_folder::FolderError::Refused(message) => Failure::bad_input(message),
            crate::run::run_folder::FolderError::Io(e) => Failure::runtime(e),
        }
    }
}

/// A scenario that cannot be used is bad input.
impl From<ConfigError> for Failure {
    fn from(e: ConfigError) -> Self {
        Failure::bad_input(e)
    }
}

/// Loads a scenario; its errors are bad input.
pub fn load_scenario(path: &Path) -> Result<Scenario, Failure> {
    Ok(Scenario::load(path)?)
}

/// Maps a program's result to its exit status, printing `program: message` on a failure. A body
/// returning `()` exits 0; one that can end otherwise returns its [`ProgramExit`].
pub fn exit_with(program: &str, result: Result<impl Into<ProgramExit>, Failure>) -> ExitCode {
    match result {
        Ok(exit) => exit.into().into(),
        Err(failure) => {
            eprintln!("{program}: {}", failure.message);
            failure.status.into()
        }
    }
}

/// The arguments every process of the set takes: `CONFIG [--run NAME] [--seed N] [--realtime]`
/// (each role's own are in [`crate::process::role_args`]).
#[derive(clap::Args, Debug, Clone, PartialEq)]
pub struct ProcessArgs {
    /// Scenario file, e.g. configs/paper.toml.
    pub config: std::path::PathBuf,
    /// Name of the run to join; distinct names isolate concurrent runs.
    #[arg(long, default_value = crate::process::bus::DEFAULT_RUN)]
    pub run: String,
    /// Seed of every random draw (default: the scenario's `seed`).
    #[arg(long, allow_negative_numbers = true)]
    pub seed: Option<u64>,
    /// Apply the scenario's real-time profile ([realtime]) to this process (the supervisor
    /// passes it in real-time runs, never in lockstep).
    #[arg(long)]
    pub realtime: bool,
}

/// What a process of the set starts from: the scenario, its seed and the run.
pub struct ProcessSetup {
    pub scenario: Scenario,
    pub seed: u64,
    pub run: crate::process::bus::RunName,
    /// `--realtime`: apply the real-time profile before saying ready.
    pub realtime: bool,
}

impl ProcessSetup {
    /// Says this process is ready, having applied its real-time profile first when asked to
    /// (with `--realtime`); the report of what took effect goes on the line before `ready`.
    pub fn announce_ready(&self, process: &str) {
        if self.realtime {
            let report =
                crate::process::realtime::apply_process_profile(&self.scenario.realtime, process);
            let json = serde_json::to_string(&report).unwrap_or_default();
            crate::say!("{}{json}", crate::process::realtime::REPORT_PREFIX);
        }
        announce_ready();
    }
}

impl ProcessArgs {
    pub fn setup(&self) -> Result<ProcessSetup, Failure> {
        let run = crate::process::bus::RunName::new(&self.run).map_err(Failure::bad_input)?;
        let scenario = load_scenario(&self.config)?;
        let seed = self.seed.unwrap_or(scenario.seed);
        Ok(ProcessSetup {
            scenario,
            seed,
            run,
            realtime: self.realtime,
        })
    }
}

/// A flag that turns true on SIGINT, SIGTERM or SIGHUP (the process then stops in order).
pub fn stop_flag() -> Result<std::sync::Arc<std::sync::atomic::AtomicBool>, Failure> {
    let flag = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let setter = flag.clone();
    ctrlc::set_handler(move || setter.store(true, std::sync::atomic::Ordering::SeqCst))
        .map_err(|e| Failure::runtime(format!("installing the signal handler: {e}")))?;
    Ok(flag)
}

/// `println!` that ignores a closed stdout (`supervisor | head`): a run must not die, and leave
/// its processes behind, because nobody reads its progress any more.
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout().lock(), $($arg)*);
    }};
}

/// The line a process prints on stdout once its ports are open (the supervisor waits for it).
pub const READY_LINE: &str = "ready";

/// Tells a waiting supervisor that this process is ready.
pub fn announce_ready() {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{READY_LINE}");
    let _ = out.flush();
}

impl From<crate::process::bus::BusError> for Failure {
    fn from(e: crate::process::bus::BusError) -> Self {
        Failure::runtime(e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_exit_statuses_are_the_documented_ones() {
        let codes = [
            ProgramExit::Done,
            ProgramExit::Failed,
            ProgramExit::BadInput,
            ProgramExit::Interrupted,
        ]
        .map(ProgramExit::code);
        assert_eq!(codes, [0, 1, 2, 130]);
        assert_eq!(Failure::bad_input("x").status.code(), 2);
        assert_eq!(Failure::runtime("x").status.code(), 1);
        assert_eq!(ProgramExit::from(()), ProgramExit::Done);
    }

    #[test]
    fn a_scenario_error_is_bad_input_and_keeps_its_message() {
        let error = Scenario::from_toml("seed = \"x\"", Path::new("s.toml")).unwrap_err();
        let failure = Failure::from(error.clone());
        assert_eq!(failure.status, ProgramExit::BadInput);
        assert_eq!(failure.message, error.to_string());
        assert!(failure.message.starts_with("s.toml"), "{}", failure.message);
    }
}
