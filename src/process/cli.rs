//! What every program's command line shares: loading the scenario, the seed override, and
//! turning errors into a one-line message and an exit status (2: bad input, 1: failure).

use std::path::Path;
use std::process::ExitCode;

use crate::config::Scenario;

/// Exit status for bad input (config, flags): the same as clap's usage errors.
pub const EXIT_BAD_INPUT: u8 = 2;
/// Exit status for a failure while running (I/O, a child process, ...).
pub const EXIT_FAILURE: u8 = 1;

/// A program's failure: the message to print and the exit status.
#[derive(Debug)]
pub struct Failure {
    pub message: String,
    pub status: u8,
}

impl Failure {
    pub fn bad_input(message: impl Into<String>) -> Self {
        Failure {
            message: message.into(),
            status: EXIT_BAD_INPUT,
        }
    }

    pub fn runtime(message: impl Into<String>) -> Self {
        Failure {
            message: message.into(),
            status: EXIT_FAILURE,
        }
    }
}

impl From<std::io::Error> for Failure {
    fn from(e: std::io::Error) -> Self {
        Failure::runtime(e.to_string())
    }
}

/// Loads a scenario; its errors are bad input.
pub fn load_scenario(path: &Path) -> Result<Scenario, Failure> {
    Scenario::load(path).map_err(|e| Failure::bad_input(e.to_string()))
}

/// Runs a program's body and maps its result to an exit status, printing `program: message`.
pub fn exit_with(program: &str, result: Result<(), Failure>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(failure) => {
            eprintln!("{program}: {}", failure.message);
            ExitCode::from(failure.status)
        }
    }
}

/// The arguments every process of the set takes: `CONFIG [--run NAME] [--seed N]`.
#[derive(clap::Args, Debug, Clone)]
pub struct ProcessArgs {
    /// Scenario file, e.g. configs/paper.toml.
    pub config: std::path::PathBuf,
    /// Name of the run to join; distinct names isolate concurrent runs.
    #[arg(long, default_value = crate::process::bus::DEFAULT_RUN)]
    pub run: String,
    /// Seed of every random draw (default: the scenario's `seed`).
    #[arg(long)]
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
        Failure::runtime(e.0)
    }
}
