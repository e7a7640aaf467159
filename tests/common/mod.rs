//! Helpers shared by the integration tests: paths of the built binaries and of the configs.
#![allow(dead_code)] // each test crate uses its own subset

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn repo_file(relative: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(relative)
}

/// A command for one of the package's binaries, run from the repository root.
pub fn binary(name: &str) -> Command {
    let path = match name {
        "sim" => env!("CARGO_BIN_EXE_sim"),
        other => panic!("unknown binary {other}"),
    };
    let mut command = Command::new(path);
    command.current_dir(env!("CARGO_MANIFEST_DIR"));
    command
}

pub fn run(command: &mut Command) -> Output {
    command.output().expect("the binary starts")
}

pub fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}
