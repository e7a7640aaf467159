//! Helpers shared by the integration tests: paths of the built binaries and of the configs.
#![allow(dead_code)] // each test crate uses its own subset

pub mod protocol;

use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};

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
        "latency" => env!("CARGO_BIN_EXE_latency"),
        "monitor" => env!("CARGO_BIN_EXE_monitor"),
        "bridge" => env!("CARGO_BIN_EXE_bridge"),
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

/// The JSON a program that succeeded wrote to `json` (panics with its output otherwise).
pub fn json_written(out: &Output, json: &Path) -> serde_json::Value {
    assert!(
        out.status.success(),
        "{}{}",
        text(&out.stdout),
        text(&out.stderr)
    );
    let written =
        std::fs::read_to_string(json).unwrap_or_else(|e| panic!("{}: {e}", json.display()));
    serde_json::from_str(&written).unwrap_or_else(|e| panic!("{}: {e}", json.display()))
}

/// The ticks and simulated times of `monitor --plain` lines (`| tick 61/150 (1.22 s) |`).
pub fn shown_ticks_and_times(lines: &[String]) -> Vec<(u64, f64)> {
    lines
        .iter()
        .filter_map(|line| {
            let rest = line.split("| tick ").nth(1)?;
            let tick = rest.split('/').next()?.parse().ok()?;
            let seconds = rest.split('(').nth(1)?.split(' ').next()?.parse().ok()?;
            Some((tick, seconds))
        })
        .collect()
}

/// `configs/paper.toml` with a tick period of 20 ms, written into `dir`.
pub fn paper_at_20_ms(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(repo_file("configs/paper.toml")).unwrap();
    let slow = text.replace("period_s = 0.01 ", "period_s = 0.02 ");
    assert_ne!(slow, text, "paper.toml's period moved");
    let config = dir.join("period20.toml");
    std::fs::write(&config, slow).unwrap();
    config
}

/// The names in `dir` that start with `prefix`.
pub fn names_starting_with(dir: &Path, prefix: &str) -> Vec<String> {
    std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|name| name.starts_with(prefix))
        .collect()
}

/// A unique run name for one test, and cleanup when the test ends (even by a panic): every
/// process of the run is killed and its iceoryx2 files are removed. While it lives, the test
/// holds its [`MachineShare`].
pub struct TestRun {
    pub name: String,
    pub dir: tempfile::TempDir,
    _share: MachineShare,
}

/// How the tests that start process sets share the machine, across the threads of one test
/// binary and across binaries: a run of [`TestRun::new`] shares it with the others (the test
/// threads, two on a 2-CPU machine, bound how many run side by side); a run of
/// [`TestRun::alone`], whose assertions need what an idle machine gives (a deadline test), has
/// it to itself: no other test's run starts until it ends. A lock file under the target
/// folder, held with flock (released by the kernel even when the test process dies); a
/// turnstile in front of it, so that a test waiting to be alone is not starved by others
/// coming and going.
pub struct MachineShare {
    _held: std::fs::File,
}

impl MachineShare {
    fn take(alone: bool) -> Self {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR"));
        let open = |name: &str| {
            std::fs::OpenOptions::new()
                .create(true)
                .truncate(false)
                .write(true)
                .open(dir.join(name))
                .unwrap_or_else(|e| panic!("{}: {e}", dir.join(name).display()))
        };
        let lock = |file: &std::fs::File, how: libc::c_int| {
            use std::os::fd::AsRawFd;
            // SAFETY: flock on a file this process holds open; it blocks until granted.
            while unsafe { libc::flock(file.as_raw_fd(), how) } != 0 {
                let error = std::io::Error::last_os_error();
                assert_eq!(
                    error.kind(),
                    std::io::ErrorKind::Interrupted,
                    "flock: {error}"
                );
            }
        };
        let turnstile = open("process-sets.turnstile");
        lock(&turnstile, libc::LOCK_EX);
        let held = open("process-sets.lock");
        lock(
            &held,
            match alone {
                true => libc::LOCK_EX,
                false => libc::LOCK_SH,
            },
        );
        drop(turnstile);
        MachineShare { _held: held }
    }
}

impl TestRun {
    /// The supervisor of this test's run of the paper's scenario, `duration` s long, writing its
    /// folder to [`TestRun::out`].
    pub fn supervisor(&self, duration: &str) -> Command {
        self.supervisor_of("configs/paper.toml", &["--duration", duration])
    }

    /// The supervisor of this test's run of `config` with `flags` (`--duration`, `--lockstep`,
    /// ...), writing its folder to [`TestRun::out`].
    pub fn supervisor_of(&self, config: impl AsRef<std::ffi::OsStr>, flags: &[&str]) -> Command {
        let mut supervisor = binary("supervisor");
        supervisor
            .arg(config)
            .args(["--run", &self.name])
            .args(flags)
            .arg("--out")
            .arg(self.out());
        supervisor
    }

    /// Waits at most `timeout` for the run's `supervisor` to end, and asserts that it succeeded
    /// (with its log, from [`TestRun::spawn_logged`] as "supervisor", otherwise).
    pub fn assert_supervisor_succeeds(&self, supervisor: &mut Child, timeout: Duration) {
        let status = wait_bounded(supervisor, timeout, "supervisor");
        assert!(status.success(), "{:?}", self.log("supervisor"));
    }

    /// A test's run, sharing the machine with the other tests' (see [`MachineShare`]).
    pub fn new(label: &str) -> Self {
        Self::with_share(label, false)
    }

    /// A test's run that has the machine to itself: for assertions on timing (deadlines met,
    /// no braking), which only an unshared machine can hold to (see [`MachineShare`]).
    pub fn alone(label: &str) -> Self {
        Self::with_share(label, true)
    }

    fn with_share(label: &str, alone: bool) -> Self {
        use std::sync::atomic::{AtomicU32, Ordering};
        static COUNTER: AtomicU32 = AtomicU32::new(0);
        let name = format!(
            "t{}-{}-{label}",
            std::process::id(),
            COUNTER.fetch_add(1, Ordering::SeqCst)
        );
        let share = MachineShare::take(alone);
        TestRun {
            name,
            dir: tempfile::tempdir().expect("temp dir"),
            _share: share,
        }
    }

    pub fn out(&self) -> PathBuf {
        self.dir.path().join("run")
    }

    /// PIDs of live processes started with `--run <name>`.
    pub fn processes(&self) -> Vec<u32> {
        self.named_processes()
            .into_iter()
            .map(|(pid, _)| pid)
            .collect()
    }

    /// PID of the run's live process whose program is `program` (supervisor, plant, ...).
    pub fn process(&self, program: &str) -> Option<u32> {
        self.named_processes()
            .into_iter()
            .find(|(_, name)| name == program)
            .map(|(pid, _)| pid)
    }

    /// Live processes started with `--run <name>`, with their program's file name.
    pub fn named_processes(&self) -> Vec<(u32, String)> {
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
                let program = std::path::Path::new(std::ffi::OsStr::from_bytes(args[0]))
                    .file_name()
                    .map_or(String::new(), |n| n.to_string_lossy().into_owned());
                pids.push((pid, program));
            }
        }
        pids
    }

    /// iceoryx2 files of this run left in shared memory or under the root path.
    pub fn files(&self) -> Vec<PathBuf> {
        let prefix = format!("na_{}_", self.name);
        let mut found = Vec::new();
        // SAFETY: geteuid has no preconditions.
        let root = format!("/tmp/neuroadaptive-iox2-{}", unsafe { libc::geteuid() });
        let mut stack = vec![PathBuf::from("/dev/shm"), PathBuf::from(root)];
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

    /// Starts `command` with its stdout and stderr going to `<label>.stdout` / `<label>.stderr`
    /// in the test's folder (no pipe to fill up, readable after the fact).
    pub fn spawn_logged(&self, command: &mut Command, label: &str) -> Child {
        let file = |ext: &str| {
            std::fs::File::create(self.dir.path().join(format!("{label}.{ext}"))).expect("log file")
        };
        command
            .stdin(Stdio::null())
            .stdout(file("stdout"))
            .stderr(file("stderr"))
            .spawn()
            .expect("the binary starts")
    }

    /// What a process started by [`TestRun::spawn_logged`] wrote: stdout + stderr.
    pub fn log(&self, label: &str) -> (String, String) {
        let read = |ext: &str| {
            std::fs::read_to_string(self.dir.path().join(format!("{label}.{ext}")))
                .unwrap_or_default()
        };
        (read("stdout"), read("stderr"))
    }

    /// Waits until every program in `programs` runs for this run (or panics after `timeout`).
    pub fn wait_for_processes(&self, programs: &[&str], timeout: Duration) {
        wait_until(timeout, &format!("{programs:?} running"), || {
            programs.iter().all(|p| self.process(p).is_some())
        });
    }

    /// Asserts that no process and no iceoryx2 file of the run is left.
    pub fn assert_left_nothing(&self) {
        assert!(
            self.processes().is_empty(),
            "processes left: {:?}",
            self.named_processes()
        );
        assert!(self.files().is_empty(), "files left: {:?}", self.files());
    }

    /// What the design guarantees of a run that a monitor, a bridge or a client watched: it
    /// finished, every one of its `planned` ticks has its row, and every command the plant
    /// applied was the run's own (the controller's for that very tick, as run.mcap logged it, or
    /// the plant's own hold or braking step on a late tick), so nothing a reader or a client
    /// sent reached the loop. Deadline misses are not judged: on a loaded machine a late
    /// wake-up is not the watcher's doing (the run's timing figures are in its summary); its
    /// summary.
    pub fn assert_every_tick_logged_and_only_the_runs_commands_applied(
        &self,
        planned: u64,
    ) -> serde_json::Value {
        let summary = self.summary();
        assert_eq!(summary["run_state"], "finished", "{summary}");
        assert_eq!(summary["ticks"], planned, "{summary}");
        assert_eq!(summary["missing_ticks"], 0, "{summary}");
        let logs = neuroadaptive::run::mcap_read::read_run_logs(&self.out()).expect("run.mcap");
        let commands: std::collections::HashMap<u64, (f64, f64)> =
            logs.commands.iter().map(|c| (c.tick, (c.v, c.w))).collect();
        let trace = self.read("trace.csv");
        let rows: Vec<_> = trace
            .lines()
            .skip(1)
            .map(|line| neuroadaptive::run::trace::parse_row(line).expect("a trace row"))
            .collect();
        assert_eq!(rows.len() as u64, planned);
        for row in &rows {
            use neuroadaptive::run::trace::CommandSource;
            match row.command_source {
                CommandSource::Controller => assert_eq!(
                    commands.get(&row.tick).copied(),
                    Some((row.command.v, row.command.w)),
                    "tick {}: the plant applied a command the controller did not send",
                    row.tick
                ),
                CommandSource::Held | CommandSource::Braked => assert_ne!(
                    row.flags & neuroadaptive::paper::flags::COMMAND_LATE,
                    0,
                    "tick {}: held or braked, but not late",
                    row.tick
                ),
                CommandSource::Standby => panic!("tick {}: no standby in this run", row.tick),
            }
        }
        summary
    }

    /// The run folder's summary.json.
    pub fn summary(&self) -> serde_json::Value {
        serde_json::from_str(&self.read("summary.json")).expect("summary.json is JSON")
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

/// The trace.csv `sim CONFIG --seed SEED` writes (what a lockstep run of the set must equal).
pub fn sim_trace(config: &str, seed: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let out = run(binary("sim")
        .args([config, "--seed", seed, "--out"])
        .arg(dir.path()));
    assert!(out.status.success(), "{}", text(&out.stderr));
    std::fs::read_to_string(dir.path().join("trace.csv")).unwrap()
}

/// The virtual environment's python, created on first use (network to PyPI the first time).
pub fn venv_python() -> PathBuf {
    ensured_python("python")
}

/// The python of the ROS 2 environment (rclpy of Kilted over Fast DDS, from PyPI), created on
/// first use; `.ci/install-tools` creates it before the tests.
pub fn ros2_python() -> PathBuf {
    ensured_python("ros2")
}

/// The python of the ROS 2 Jazzy environment (the same, of the distribution before Kilted).
pub fn ros2_jazzy_python() -> PathBuf {
    ensured_python("ros2-jazzy")
}

fn ensured_python(kind: &str) -> PathBuf {
    let out = run_bounded(
        Command::new("python3")
            .arg(repo_file("examples/python/ensure_venv.py"))
            .arg(kind),
        Duration::from_secs(900),
    );
    assert!(
        out.status.success(),
        "creating the Python environment {kind}: {}",
        text(&out.stderr)
    );
    PathBuf::from(text(&out.stdout).trim())
}

/// Runs `command` with its stdout a pipe whose reader is gone (as in `... | head -1`), at most
/// `limit`; its exit code and stderr.
pub fn with_closed_stdout(command: &mut Command, limit: Duration) -> (Option<i32>, String) {
    let mut child = command
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary starts");
    drop(child.stdout.take());
    let status = wait_bounded(&mut child, limit, "a program with a closed stdout");
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    (status.code(), stderr)
}

/// `monitor MONITOR_ARGS` as on another machine ("side B"): in a mount namespace of its own,
/// with a private, empty /dev/shm. The script fails (exit 97) unless that /dev/shm is still
/// empty after the monitor.
pub fn side_b_monitor(monitor_args: &[&str]) -> Command {
    let script = r#"mount -t tmpfs none /dev/shm || exit 98
"$@"; status=$?
[ -z "$(ls -A /dev/shm)" ] || { echo "side B /dev/shm: $(ls -A /dev/shm)" >&2; exit 97; }
exit $status"#;
    let mut command = Command::new("unshare");
    // As root a mount namespace is enough; otherwise map the user to root in a user namespace.
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        command.arg("--map-root-user");
    }
    command
        .args([
            "--mount",
            "--propagation",
            "private",
            "sh",
            "-c",
            script,
            "side-b",
        ])
        .arg(binary("monitor").get_program())
        .args(monitor_args);
    command
}

/// Polls `condition` every 20 ms; panics with `what` if it is not true within `timeout`.
pub fn wait_until(timeout: Duration, what: &str, mut condition: impl FnMut() -> bool) {
    let started = Instant::now();
    while !condition() {
        assert!(
            started.elapsed() < timeout,
            "timed out after {timeout:?}: {what}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Waits at most `timeout` for `child` to end; kills it and panics past that (no test hangs).
pub fn wait_bounded(child: &mut Child, timeout: Duration, what: &str) -> ExitStatus {
    let started = Instant::now();
    loop {
        if let Some(status) = child.try_wait().expect("try_wait") {
            return status;
        }
        if started.elapsed() > timeout {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what} did not end within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Runs `command` to its end, at most `timeout` (then kills it and panics). Output goes to
/// anonymous files, not pipes: a grandchild that inherits them cannot make the test wait.
pub fn run_bounded(command: &mut Command, timeout: Duration) -> Output {
    use std::io::{Read, Seek};
    let (mut out, mut err) = (tempfile::tempfile().unwrap(), tempfile::tempfile().unwrap());
    let mut child = command
        .stdin(Stdio::null())
        .stdout(out.try_clone().unwrap())
        .stderr(err.try_clone().unwrap())
        .spawn()
        .expect("the binary starts");
    let status = wait_bounded(&mut child, timeout, &format!("{command:?}"));
    let read = |file: &mut std::fs::File| {
        let mut buf = Vec::new();
        file.rewind().unwrap();
        file.read_to_end(&mut buf).unwrap();
        buf
    };
    Output {
        status,
        stdout: read(&mut out),
        stderr: read(&mut err),
    }
}

/// Freezes process `pid` (SIGSTOP) for `frozen`, then lets it go on (SIGCONT).
pub fn freeze(pid: u32, frozen: Duration) {
    send_signal(pid, libc::SIGSTOP);
    std::thread::sleep(frozen);
    send_signal(pid, libc::SIGCONT);
}

/// A loopback TCP port free at the time of asking.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Asserts that `out` is a program's refusal: exit code `code`, and a stderr that says `says`.
pub fn assert_refusal(out: &Output, code: i32, says: &str) {
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(code), "{stderr}");
    assert!(stderr.contains(says), "no `{says}` in: {stderr}");
}

/// Sends `signal` to `pid` (libc::kill).
pub fn send_signal(pid: u32, signal: i32) {
    // SAFETY: a plain syscall; the pid belongs to a process of this test's run.
    let result = unsafe { libc::kill(pid as libc::pid_t, signal) };
    assert_eq!(result, 0, "kill({pid}, {signal}) failed");
}

/// The version of the upstream iceoryx2 command line the tests use (the transport's own).
pub const IOX2_CLI_VERSION: &str = "0.10.0";

/// The upstream iceoryx2 command line (`iox2`, crate iceoryx2-cli) in `target/tools/bin`,
/// installed there on first use exactly as `.ci/install-tools` does (`IOX2` overrides the path).
/// Panics, saying how to install it, when it is absent and cannot be installed: a test of the
/// transport's tools must not pass without them.
pub fn iox2() -> Command {
    let path = std::env::var_os("IOX2")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo_file("target/tools/bin/iox2"));
    if !path.is_file() && std::env::var_os("IOX2").is_none() {
        install_iox2();
    }
    assert!(
        path.is_file(),
        "{} not found: install the iceoryx2 command line with \
         `cargo install --locked --root target/tools iceoryx2-cli --version {IOX2_CLI_VERSION}` \
         (what .ci/install-tools does), or point IOX2 at an iox2 binary",
        path.display()
    );
    let mut command = Command::new(&path);
    // `iox2 service` runs the `iox2-service` next to it.
    if let Some(dir) = path.parent() {
        let search = std::env::var_os("PATH").unwrap_or_default();
        let mut dirs = vec![dir.to_path_buf()];
        dirs.extend(std::env::split_paths(&search));
        command.env("PATH", std::env::join_paths(dirs).expect("a PATH"));
    }
    command
}

/// `cargo install --locked --root target/tools iceoryx2-cli --version IOX2_CLI_VERSION`
/// (about 4 minutes once; its output goes to the test's stderr).
fn install_iox2() {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let status = Command::new(cargo)
        .args(["install", "--locked", "--root"])
        .arg(repo_file("target/tools"))
        .args(["iceoryx2-cli", "--version", IOX2_CLI_VERSION])
        .stdout(Stdio::null())
        .status();
    eprintln!("installing iceoryx2-cli {IOX2_CLI_VERSION} into target/tools: {status:?}");
}

/// Every file under `dir` by its relative path, with its bytes.
pub fn contents(dir: &Path) -> std::collections::BTreeMap<PathBuf, Vec<u8>> {
    let mut files = std::collections::BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(folder) = stack.pop() {
        for entry in std::fs::read_dir(&folder).expect("a readable folder") {
            let path = entry.expect("an entry").path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let relative = path.strip_prefix(dir).unwrap().to_path_buf();
                files.insert(relative, std::fs::read(&path).unwrap());
            }
        }
    }
    files
}

/// Asserts that the two folders hold the same files with the same bytes.
pub fn assert_same_folder(a: &Path, b: &Path) {
    let (a_files, b_files) = (contents(a), contents(b));
    let names =
        |m: &std::collections::BTreeMap<PathBuf, Vec<u8>>| m.keys().cloned().collect::<Vec<_>>();
    assert_eq!(names(&a_files), names(&b_files), "the same files");
    for (name, bytes) in &a_files {
        assert!(bytes == &b_files[name], "{} differs", name.display());
    }
}

/// The data rows of a CSV file (its lines after the header); 0 if it is not there yet.
pub fn data_rows(csv: &Path) -> usize {
    std::fs::read_to_string(csv)
        .map(|t| t.lines().count().saturating_sub(1))
        .unwrap_or(0)
}
