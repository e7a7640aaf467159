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
        "supervisor" => env!("CARGO_BIN_EXE_supervisor"),
        "plant" => env!("CARGO_BIN_EXE_plant"),
        "reference" => env!("CARGO_BIN_EXE_reference"),
        "controller" => env!("CARGO_BIN_EXE_controller"),
        "logger" => env!("CARGO_BIN_EXE_logger"),
        "monitor" => env!("CARGO_BIN_EXE_monitor"),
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

/// A unique run name for one test, and cleanup when the test ends (even by a panic): every
/// process of the run is killed and its iceoryx2 files are removed.
pub struct TestRun {
    pub name: String,
    pub dir: tempfile::TempDir,
}

impl TestRun {
    pub fn new(label: &str) -> Self {
        use std::sync::atomic::{AtomicU32, Ordering};
        static COUNTER: AtomicU32 = AtomicU32::new(0);
        let name = format!(
            "t{}-{}-{label}",
            std::process::id(),
            COUNTER.fetch_add(1, Ordering::SeqCst)
        );
        TestRun {
            name,
            dir: tempfile::tempdir().expect("temp dir"),
        }
    }

    pub fn out(&self) -> PathBuf {
        self.dir.path().join("run")
    }

    /// PIDs of live processes started with `--run <name>`.
    pub fn processes(&self) -> Vec<u32> {
        let mut pids = Vec::new();
        for entry in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
            let Some(pid) = entry
                .file_name()
                .to_str()
                .and_then(|s| s.parse::<u32>().ok())
            else {
                continue;
            };
            let Ok(cmdline) = std::fs::read(entry.path().join("cmdline")) else {
                continue;
            };
            let args: Vec<&[u8]> = cmdline.split(|b| *b == 0).collect();
            let is_ours = args
                .windows(2)
                .any(|w| w[0] == b"--run" && w[1] == self.name.as_bytes());
            let zombie = std::fs::read_to_string(entry.path().join("stat"))
                .is_ok_and(|s| s.contains(") Z "));
            if is_ours && !zombie {
                pids.push(pid);
            }
        }
        pids
    }

    /// iceoryx2 files of this run left in shared memory or under the root path.
    pub fn files(&self) -> Vec<PathBuf> {
        let prefix = format!("na_{}_", self.name);
        let mut found = Vec::new();
        let mut stack = vec![PathBuf::from("/dev/shm"), PathBuf::from("/tmp/iceoryx2")];
        while let Some(dir) = stack.pop() {
            for entry in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
                let path = entry.path();
                if entry.file_type().is_ok_and(|t| t.is_dir()) {
                    stack.push(path);
                } else if entry.file_name().to_string_lossy().starts_with(&prefix) {
                    found.push(path);
                }
            }
        }
        found
    }

    pub fn read(&self, file: &str) -> String {
        let path = self.out().join(file);
        std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    }
}

impl Drop for TestRun {
    fn drop(&mut self) {
        for pid in self.processes() {
            let _ = Command::new("kill").args(["-9", &pid.to_string()]).status();
        }
        for file in self.files() {
            let _ = std::fs::remove_file(file);
        }
    }
}
