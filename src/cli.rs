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
