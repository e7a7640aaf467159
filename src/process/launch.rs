//! Starting and watching the processes of a run. Each child runs in its own process group (so a
//! Ctrl-C at the terminal reaches only the supervisor, which stops the set in order), says
//! [`crate::process::cli::READY_LINE`] on stdout once its ports are open, and is reaped with wait4, which
//! gives its exit status and peak RSS.

use std::ffi::OsString;
use std::io::{BufRead, BufReader};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use crate::process::cli::{Failure, READY_LINE};
use crate::process::realtime::{ProcessReport, REPORT_PREFIX};
use crate::process::wait::{SPIN_REPORT_PREFIX, SpinReport};

/// How a child ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Exit {
    pub status: ExitStatus,
    /// Peak resident set size in KiB (ru_maxrss).
    pub peak_rss_kib: u64,
}

impl Exit {
    /// "exit status 1", "killed by SIGKILL", ...
    pub fn describe(&self) -> String {
        describe_status(self.status)
    }
}

pub fn describe_status(status: ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(code), _) => format!("exit status {code}"),
        (None, Some(signal)) => format!("killed by signal {signal} ({})", signal_name(signal)),
        _ => format!("{status}"),
    }
}

fn signal_name(signal: i32) -> &'static str {
    match signal {
        libc::SIGINT => "SIGINT",
        libc::SIGKILL => "SIGKILL",
        libc::SIGTERM => "SIGTERM",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGABRT => "SIGABRT",
        libc::SIGHUP => "SIGHUP",
        libc::SIGBUS => {
            "SIGBUS: a page of shared memory or of a mapped file could not be had; /dev/shm is probably full"
        }
        _ => "other",
    }
}

/// A child that could not be started, or did not get ready.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// The project's program is not next to the running one.
    #[error("{} not found next to {} (build all binaries: cargo build --release)", .path.display(), .exe.display())]
    MissingSibling { path: PathBuf, exe: PathBuf },
    /// The project's program is there, but this user may not reach it.
    #[error(
        "{}: permission denied: this user (uid {uid}) cannot enter {} (give it search permission, e.g. chmod o+x, or install the programs where it can)",
        .path.display(), .folder.display()
    )]
    SiblingDenied {
        path: PathBuf,
        folder: PathBuf,
        uid: u32,
    },
    #[error("finding the running program: {0}")]
    CurrentExe(std::io::Error),
    #[error("starting {name} ({}): {source}", .program.display())]
    Spawn {
        name: &'static str,
        program: PathBuf,
        source: std::io::Error,
    },
    #[error("{name}: no stdout pipe")]
    NoStdout { name: &'static str },
    #[error("{name} exited before it was ready ({})", .exit.describe())]
    ExitedBeforeReady { name: &'static str, exit: Exit },
    #[error("{name} was not ready within {timeout:?}")]
    NotReady {
        name: &'static str,
        timeout: Duration,
    },
}

/// A child that could not start is a failure while running.
impl From<LaunchError> for Failure {
    fn from(e: LaunchError) -> Self {
        Failure::runtime(e.to_string())
    }
}

fn put<T>(slot: &std::sync::Mutex<Option<T>>, value: Option<T>) {
    if let Ok(mut slot) = slot.lock() {
        *slot = value;
    }
}

/// The program `name` next to the running executable (how the supervisor finds its siblings).
pub fn sibling_binary(name: &str) -> Result<PathBuf, LaunchError> {
    let exe = std::env::current_exe().map_err(LaunchError::CurrentExe)?;
    let path = exe
        .parent()
        .map(|dir| dir.join(name))
        .unwrap_or_else(|| PathBuf::from(name));
    match std::fs::metadata(&path) {
        Ok(metadata) if metadata.is_file() => Ok(path),
        Err(e) if e.kind() == std::io::ErrorKind::PermissionDenied => {
            // A link to the program: the folder denied is on the way to what it points at.
            let target = match std::fs::read_link(&path) {
                Ok(link) => path.parent().map_or(link.clone(), |dir| dir.join(&link)),
                Err(_) => path.clone(),
            };
            let folder = first_folder_denied(&target).unwrap_or_else(|| target.clone());
            Err(LaunchError::SiblingDenied {
                path,
                folder,
                uid: crate::process::bus::current_uid(),
            })
        }
        _ => Err(LaunchError::MissingSibling { path, exe }),
    }
}

/// The first folder on the way to `path` that this user may not search (enter).
fn first_folder_denied(path: &Path) -> Option<PathBuf> {
    use std::os::unix::ffi::OsStrExt;
    let mut folders: Vec<&Path> = path.ancestors().skip(1).collect();
    folders.reverse();
    folders.into_iter().find_map(|folder| {
        let name = std::ffi::CString::new(folder.as_os_str().as_bytes()).ok()?;
        // SAFETY: access() reads a NUL-terminated path and touches nothing.
        let searchable = unsafe { libc::access(name.as_ptr(), libc::X_OK) } == 0;
        (!searchable).then(|| folder.to_path_buf())
    })
}

/// What runs in a slot of the set: a program, the arguments it is always given first, and how
/// long it may take to say `ready`. The caller appends the slot's own arguments.
#[derive(Debug, Clone, PartialEq)]
pub struct Program {
    pub path: PathBuf,
    pub leading_args: Vec<OsString>,
    pub ready_timeout: Duration,
}

/// How long one of the project's own binaries may take to say `ready`.
pub const SIBLING_READY_TIMEOUT: Duration = Duration::from_secs(20);
/// How long a scenario's own program may take: its first start may build its environment (the
/// Python example creates a virtual environment, about a minute on a busy machine).
pub const COMMAND_READY_TIMEOUT: Duration = Duration::from_secs(300);

impl Program {
    /// The project's binary `name`, next to the running executable.
    pub fn sibling(name: &str) -> Result<Self, LaunchError> {
        Ok(Program {
            path: sibling_binary(name)?,
            leading_args: Vec::new(),
            ready_timeout: SIBLING_READY_TIMEOUT,
        })
    }

    /// A scenario's `command = ["program", "arg", ...]` (already resolved, see `Scenario::load`).
    pub fn command(command: &[String]) -> Self {
        let (program, args) = command.split_first().map_or(("", &[][..]), |(p, a)| (p, a));
        Program {
            path: PathBuf::from(program),
            leading_args: args.iter().map(OsString::from).collect(),
            ready_timeout: COMMAND_READY_TIMEOUT,
        }
    }

    /// What runs in slot `name`: the scenario's `command` for it if there is one (only the
    /// controller slot takes one), else the project's binary of that name.
    pub fn for_slot(name: &str, command: Option<&[String]>) -> Result<Self, LaunchError> {
        match command {
            Some(command) => Ok(Program::command(command)),
            None => Program::sibling(name),
        }
    }

    /// Starts it with `args` after its leading arguments, and waits for its `ready`.
    pub fn start(
        &self,
        name: &'static str,
        args: &[OsString],
    ) -> Result<ChildProcess, LaunchError> {
        let all: Vec<OsString> = self.leading_args.iter().chain(args).cloned().collect();
        ChildProcess::start(name, &self.path, &all, self.ready_timeout)
    }
}

/// The child gets SIGTERM when this process ends, however it ends (a SIGKILLed supervisor
/// included), and ends its part of the run as on Ctrl-C: the plant announces the run
/// interrupted, the logger writes the summary. Linux sends it when the thread that started the
/// child ends: children are started from the supervisor's main thread, which lives as long as
/// the supervisor. If the supervisor died between fork and exec, the child never starts.
fn end_with_this_process(command: &mut Command) {
    let parent = std::process::id();
    // SAFETY: the closure runs in the child between fork and exec and calls only prctl(2) and
    // getppid(2), which are async-signal-safe, and allocates nothing.
    unsafe {
        command.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            if libc::getppid() as u32 != parent {
                // The supervisor is gone already: the child ends here, before exec.
                return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
            }
            Ok(())
        });
    }
}

/// A child process of the run.
#[derive(Debug)]
pub struct ChildProcess {
    pub name: &'static str,
    child: Child,
    exit: Option<Exit>,
    /// What its real-time profile took effect as, from the line it printed before `ready`.
    realtime: std::sync::Arc<std::sync::Mutex<Option<ProcessReport>>>,
    /// What it spent spinning, from the line it printed as it ended (`wait = "spin"`).
    spin: std::sync::Arc<std::sync::Mutex<Option<SpinReport>>>,
    /// The thread echoing its stdout (done once the child has ended and its pipe closed).
    reader: Option<std::thread::JoinHandle<()>>,
}

impl ChildProcess {
    /// Starts `program` and waits until it says it is ready. Its further stdout lines are echoed
    /// with a `[name]` prefix; stderr is the supervisor's.
    pub fn start(
        name: &'static str,
        program: &Path,
        args: &[OsString],
        ready_timeout: Duration,
    ) -> Result<Self, LaunchError> {
        let mut command = Command::new(program);
        command
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .process_group(0);
        end_with_this_process(&mut command);
        let mut child = command.spawn().map_err(|source| LaunchError::Spawn {
            name,
            program: program.to_path_buf(),
            source,
        })?;
        let stdout = child.stdout.take().ok_or(LaunchError::NoStdout { name })?;
        let (ready_tx, ready_rx) = mpsc::channel();
        let realtime = std::sync::Arc::new(std::sync::Mutex::new(None));
        let spin = std::sync::Arc::new(std::sync::Mutex::new(None));
        let (report_slot, spin_slot) = (realtime.clone(), spin.clone());
        let reader = std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if line == READY_LINE {
                    let _ = ready_tx.send(());
                } else if let Some(json) = line.strip_prefix(REPORT_PREFIX) {
                    put(&report_slot, serde_json::from_str(json).ok());
                } else if let Some(json) = line.strip_prefix(SPIN_REPORT_PREFIX) {
                    put(&spin_slot, serde_json::from_str(json).ok());
                } else {
                    crate::say!("[{name}] {line}");
                }
            }
        });
        let mut process = ChildProcess {
            name,
            child,
            exit: None,
            realtime,
            spin,
            reader: Some(reader),
        };
        let started = Instant::now();
        loop {
            match ready_rx.recv_timeout(Duration::from_millis(20)) {
                Ok(()) => return Ok(process),
                Err(mpsc::RecvTimeoutError::Disconnected)
                | Err(mpsc::RecvTimeoutError::Timeout) => {}
            }
            if let Some(exit) = process.try_reap() {
                return Err(LaunchError::ExitedBeforeReady { name, exit });
            }
            if started.elapsed() > ready_timeout {
                process.stop(Duration::from_secs(1));
                return Err(LaunchError::NotReady {
                    name,
                    timeout: ready_timeout,
                });
            }
        }
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The real-time report the child gave before it said ready (None: it applied no profile).
    pub fn realtime_report(&self) -> Option<ProcessReport> {
        self.realtime.lock().ok()?.clone()
    }

    /// The spin report the child gave as it ended (None: it did not spin, or has not ended).
    /// Once it has ended, waits up to a second for its last lines to be read.
    pub fn spin_report(&mut self) -> Option<SpinReport> {
        if self.exit.is_some()
            && let Some(reader) = self.reader.take()
        {
            let started = Instant::now();
            while !reader.is_finished() && started.elapsed() < Duration::from_secs(1) {
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        *self.spin.lock().ok()?
    }

    /// Current resident set size in KiB (VmRSS), while the child runs.
    pub fn rss_kib(&self) -> Option<u64> {
        if self.exit.is_some() {
            return None;
        }
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.child.id())).ok()?;
        let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
        line.split_whitespace().nth(1)?.parse().ok()
    }

    /// The exit, once the child has ended (non-blocking).
    pub fn try_reap(&mut self) -> Option<Exit> {
        if self.exit.is_none() {
            let mut status = 0;
            // SAFETY: an all-zero rusage is valid; wait4 fills it in for our own child pid.
            let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
            let pid = self.child.id() as libc::pid_t;
            // SAFETY: plain syscall on our child's pid with valid out-pointers.
            let reaped = unsafe { libc::wait4(pid, &mut status, libc::WNOHANG, &mut usage) };
            if reaped == pid {
                self.exit = Some(Exit {
                    status: ExitStatus::from_raw(status),
                    peak_rss_kib: usage.ru_maxrss.max(0) as u64,
                });
            }
        }
        self.exit
    }

    pub fn exit(&self) -> Option<Exit> {
        self.exit
    }

    /// Sends `signal` unless the child has already been reaped.
    pub fn signal(&mut self, signal: i32) {
        if self.try_reap().is_none() {
            // SAFETY: kill on our own, not yet reaped child pid.
            unsafe { libc::kill(self.child.id() as libc::pid_t, signal) };
        }
    }

    /// Waits up to `timeout` for the child to end.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<Exit> {
        let started = Instant::now();
        loop {
            if let Some(exit) = self.try_reap() {
                return Some(exit);
            }
            if started.elapsed() >= timeout {
                return None;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// SIGTERM, then SIGKILL after `grace`; returns how it ended.
    pub fn stop(&mut self, grace: Duration) -> Exit {
        self.signal(libc::SIGTERM);
        if let Some(exit) = self.wait_exit(grace) {
            return exit;
        }
        self.signal(libc::SIGKILL);
        loop {
            if let Some(exit) = self.wait_exit(Duration::from_secs(1)) {
                return exit;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const READY: Duration = Duration::from_secs(20);

    #[test]
    fn a_program_that_cannot_start_is_named_with_its_path() {
        let missing = Path::new("no-such-folder/neuroadaptive-no-such-program");
        let error = ChildProcess::start("controller", missing, &[], READY).unwrap_err();
        assert!(
            matches!(
                error,
                LaunchError::Spawn {
                    name: "controller",
                    ..
                }
            ),
            "{error:?}"
        );
        let message = error.to_string();
        assert!(
            message.starts_with(
                "starting controller (no-such-folder/neuroadaptive-no-such-program): "
            ),
            "{message}"
        );
    }

    #[test]
    fn a_program_that_exits_before_ready_says_how_it_ended() {
        let error = ChildProcess::start("plant", Path::new("false"), &[], READY).unwrap_err();
        let LaunchError::ExitedBeforeReady { name, exit } = &error else {
            panic!("{error:?}");
        };
        assert_eq!((*name, exit.status.code()), ("plant", Some(1)));
        assert_eq!(
            error.to_string(),
            "plant exited before it was ready (exit status 1)"
        );
        let failure = Failure::from(error);
        assert_eq!(failure.status, crate::process::cli::ProgramExit::Failed);
    }

    #[test]
    fn a_missing_sibling_says_how_to_build_it() {
        let error = sibling_binary("neuroadaptive-no-such-sibling").unwrap_err();
        assert!(
            matches!(error, LaunchError::MissingSibling { .. }),
            "{error:?}"
        );
        assert!(error.to_string().contains("not found next to"), "{error}");
        assert!(
            error.to_string().contains("cargo build --release"),
            "{error}"
        );
    }
}
