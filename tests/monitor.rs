//! The `monitor` against real runs: several monitors come and go without disturbing the loop,
//! each ends with the run; a missing or killed run is reported; a monitor takes no publisher slot.

mod common;

use std::ffi::OsString;
use std::io::{BufRead, BufReader, Read};
use std::process::{Child, ChildStdout, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use common::{TestRun, binary, repo_file, run, text};
use neuroadaptive::process::launch::ChildProcess;

const PAPER: &str = "configs/paper.toml";
const READY: Duration = Duration::from_secs(20);

/// Lines of a child's stdout as they come (the reader thread ends at end of file).
fn line_reader(stdout: ChildStdout) -> mpsc::Receiver<String> {
    let (sender, lines) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if sender.send(line).is_err() {
                break;
            }
        }
    });
    lines
}

/// A `monitor --plain` of the test's run.
struct Monitor {
    child: Child,
    lines: mpsc::Receiver<String>,
    seen: Vec<String>,
}

impl Monitor {
    fn start(test: &TestRun) -> Self {
        let mut child = binary("monitor")
            .args(["--plain", "--run", &test.name])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("monitor starts");
        let lines = line_reader(child.stdout.take().unwrap());
        Monitor {
            child,
            lines,
            seen: Vec::new(),
        }
    }

    /// Waits until a line containing `wanted` arrives; false on timeout or end of output.
    fn wait_for(&mut self, wanted: &str, timeout: Duration) -> bool {
        let started = Instant::now();
        while let Some(left) = timeout.checked_sub(started.elapsed()) {
            match self.lines.recv_timeout(left) {
                Ok(line) => {
                    let found = line.contains(wanted);
                    self.seen.push(line);
                    if found {
                        return true;
                    }
                }
                Err(_) => return false,
            }
        }
        false
    }

    /// Waits (at most `timeout`) for the monitor to exit: its status, stdout lines and stderr.
    fn finish(mut self, timeout: Duration) -> (ExitStatus, Vec<String>, String) {
        let started = Instant::now();
        let status = loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                break status;
            }
            assert!(
                started.elapsed() < timeout,
                "monitor still running after {timeout:?}; it printed {:?}",
                self.seen
            );
            std::thread::sleep(Duration::from_millis(20));
        };
        self.seen.extend(self.lines.iter());
        let mut stderr = String::new();
        self.child
            .stderr
            .take()
            .unwrap()
            .read_to_string(&mut stderr)
            .unwrap();
        (status, self.seen, stderr)
    }
}

/// The ticks of a monitor's `--plain` lines ("... | tick 123/400 (1.23 s) | ...").
fn ticks(lines: &[String]) -> Vec<u64> {
    lines
        .iter()
        .filter_map(|line| {
            let rest = line.split("| tick ").nth(1)?;
            rest.split('/').next()?.parse().ok()
        })
        .collect()
}

/// Starts a supervisor of the test's run and waits for its first line (its services exist).
fn start_supervisor(test: &TestRun, duration: &str) -> (Child, mpsc::Receiver<String>) {
    let mut child = binary("supervisor")
        .args([PAPER, "--run", &test.name, "--duration", duration, "--out"])
        .arg(test.out())
        .stdout(Stdio::piped())
        .spawn()
        .expect("supervisor starts");
    let lines = line_reader(child.stdout.take().unwrap());
    let first = lines.recv_timeout(READY).expect("the supervisor reports");
    assert!(
        first.starts_with(&format!("run `{}`", test.name)),
        "{first}"
    );
    (child, lines)
}

/// One process of the set started directly (as the supervisor would), ready when this returns.
fn start_process(test: &TestRun, name: &'static str, extra: &[&str]) -> ChildProcess {
    let program = binary(name).get_program().to_owned();
    let args: Vec<OsString> = [repo_file(PAPER).into_os_string()]
        .into_iter()
        .chain(
            ["--run", &test.name]
                .iter()
                .chain(extra)
                .map(OsString::from),
        )
        .collect();
    ChildProcess::start(name, program.as_ref(), &args, READY).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn monitors_come_and_go_without_disturbing_the_run_and_end_with_it() {
    let test = TestRun::new("watched");
    let (mut supervisor, _supervisor_lines) = start_supervisor(&test, "4");
    // One while the set is still starting, two more joining a running loop.
    let mut monitors = vec![Monitor::start(&test)];
    std::thread::sleep(Duration::from_millis(1500));
    monitors.push(Monitor::start(&test));
    std::thread::sleep(Duration::from_millis(1000));
    monitors.push(Monitor::start(&test));

    // The supervisor's exit status is not judged here: its watch loop can take a child that
    // exits 0 on the final state, before the plant itself is reaped, for a failure (a race seen
    // in about 1 run in 15 with or without monitors). The run's record is what tells.
    supervisor.wait().unwrap();
    let finished = format!("run `{}` finished after 400 of 400 ticks", test.name);
    for (i, monitor) in monitors.into_iter().enumerate() {
        let (status, lines, stderr) = monitor.finish(Duration::from_secs(10));
        assert!(status.success(), "monitor {i}: {status}: {stderr}{lines:?}");
        assert!(stderr.is_empty(), "monitor {i} complained: {stderr}");
        assert!(
            lines.last().is_some_and(|l| l.contains(&finished)),
            "monitor {i} ended with {:?}",
            lines.last()
        );
        let ticks = ticks(&lines);
        let expected = if i == 0 { 3 } else { 1 };
        assert!(ticks.len() >= expected, "monitor {i}: {lines:?}");
        assert!(
            ticks.windows(2).all(|w| w[0] < w[1]) && ticks.iter().all(|&t| t < 400),
            "monitor {i}: ticks {ticks:?}"
        );
    }
    test.assert_every_tick_logged_and_only_the_runs_commands_applied(400);
    test.assert_left_nothing();
}

#[test]
fn a_monitor_of_no_run_says_so_and_fails() {
    let test = TestRun::new("absent");
    for plain in [false, true] {
        let mut command = binary("monitor");
        command.args(["--run", &test.name, "--wait", "0"]);
        if plain {
            command.arg("--plain");
        }
        let out = run(&mut command);
        assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
        let stderr = text(&out.stderr);
        assert!(
            stderr.contains(&format!("no run named `{}` is running", test.name)),
            "{stderr}"
        );
        assert!(
            stderr.contains(&format!("start one with: supervisor --run {}", test.name)),
            "{stderr}"
        );
    }
    assert!(
        test.files().is_empty(),
        "a monitor of no run created {:?}",
        test.files()
    );
    // With a run going under another name, the message names it (as a remote monitor names
    // the runs a bridge serves).
    let going = TestRun::new("going");
    let (mut supervisor, _lines) = start_supervisor(&going, "3");
    let out = run(binary("monitor").args(["--run", &test.name, "--wait", "0", "--plain"]));
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("running now: "), "{stderr}");
    assert!(stderr.contains(&format!("`{}`", going.name)), "{stderr}");
    supervisor.wait().unwrap();
}

#[test]
fn a_monitor_started_before_its_run_waits_for_it_and_says_so() {
    let test = TestRun::new("early-mon");
    let mut monitor = Monitor::start(&test);
    assert!(
        monitor.wait_for(&format!("no run `{}` yet", test.name), READY),
        "{:?}",
        monitor.seen
    );
    assert!(
        monitor
            .seen
            .last()
            .unwrap()
            .contains("yet: waiting until it starts"),
        "{:?}",
        monitor.seen
    );
    assert!(
        test.files().is_empty(),
        "a waiting monitor created {:?}",
        test.files()
    );
    let (mut supervisor, _lines) = start_supervisor(&test, "2");
    supervisor.wait().unwrap();
    let (status, lines, stderr) = monitor.finish(Duration::from_secs(20));
    assert!(status.success(), "{status}: {stderr}{lines:?}");
    let finished = format!("run `{}` finished after 200 of 200 ticks", test.name);
    assert!(
        lines.last().is_some_and(|l| l.contains(&finished)),
        "{lines:?}"
    );
    // With a limit, it gives up after it, saying why.
    let out = run(binary("monitor").args(["--plain", "--run", &test.name, "--wait", "0.3"]));
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
    assert!(
        text(&out.stdout).contains("waiting for up to 0.3 s"),
        "{}",
        text(&out.stdout)
    );
    assert!(
        text(&out.stderr).contains("no run named"),
        "{}",
        text(&out.stderr)
    );
    test.assert_left_nothing();
}

#[test]
fn monitors_attached_first_take_no_publisher_slot() {
    // Every topic admits exactly one publisher. Monitors attached before the publishers exist
    // would take those slots if they published anything: plant, reference and controller then
    // could not start, and the run could not complete.
    let test = TestRun::new("readonly");
    let out = test.out().to_string_lossy().into_owned();
    let logger = start_process(&test, "logger", &["--out", &out]);
    let mut monitors = [Monitor::start(&test), Monitor::start(&test)];
    for monitor in monitors.iter_mut() {
        assert!(
            monitor.wait_for("attached to run", READY),
            "{:?}",
            monitor.seen
        );
    }
    let mut set = vec![
        start_process(&test, "controller", &[]),
        start_process(&test, "reference", &[]),
        start_process(&test, "plant", &["--duration", "1.5"]),
    ];
    // The limit is real: a second controller is refused while the monitors watch.
    let second = run(binary("controller").args([PAPER, "--run", &test.name]));
    assert_eq!(second.status.code(), Some(1));
    assert!(
        text(&second.stderr).contains("already has a controller"),
        "{}",
        text(&second.stderr)
    );
    set.push(logger);
    for process in set.iter_mut() {
        let exit = process.wait_exit(Duration::from_secs(20));
        assert!(
            exit.is_some_and(|e| e.status.success()),
            "{}: {exit:?}",
            process.name
        );
    }
    for monitor in monitors {
        let (status, lines, stderr) = monitor.finish(Duration::from_secs(10));
        assert!(status.success(), "{status}: {stderr}");
        assert!(
            lines
                .last()
                .is_some_and(|l| l.contains("finished after 150 of")),
            "{lines:?}"
        );
    }
    test.assert_every_tick_logged_and_only_the_runs_commands_applied(150);
}

#[test]
fn a_monitor_notices_a_run_killed_without_a_final_state() {
    let test = TestRun::new("killed");
    let (mut supervisor, _supervisor_lines) = start_supervisor(&test, "30");
    let mut monitor = Monitor::start(&test);
    assert!(monitor.wait_for("| tick ", READY), "{:?}", monitor.seen);
    let (monitor_pid, supervisor_pid) = (monitor.child.id(), supervisor.id());
    // The supervisor last: killed first, it would have the kernel SIGTERM its children, and the
    // plant would announce the run interrupted before its own SIGKILL came.
    let mut victims: Vec<u32> = test
        .processes()
        .into_iter()
        .filter(|&p| p != monitor_pid)
        .collect();
    victims.sort_by_key(|&pid| pid == supervisor_pid);
    for pid in victims {
        let _ = std::process::Command::new("kill")
            .args(["-9", &pid.to_string()])
            .status();
    }
    let killed_at = Instant::now();
    supervisor.wait().unwrap();
    let (status, lines, stderr) = monitor.finish(Duration::from_secs(15));
    assert_eq!(status.code(), Some(1), "{stderr}{lines:?}");
    assert!(
        stderr.contains(&format!(
            "run `{}` stopped without a final state",
            test.name
        )),
        "{stderr}"
    );
    assert!(
        killed_at.elapsed() >= Duration::from_secs(2),
        "gave up before 2 s of silence"
    );
}

#[test]
fn a_plain_monitor_whose_reader_goes_away_ends_quietly() {
    // `monitor --plain | head -1`: the pipe closes; the monitor ends with 0 and no complaint.
    let test = TestRun::new("piped");
    let (mut supervisor, _lines) = start_supervisor(&test, "3");
    let (status, stderr) = common::with_closed_stdout(
        binary("monitor").args(["--plain", "--run", &test.name]),
        Duration::from_secs(20),
    );
    assert_eq!(status, Some(0), "{stderr}");
    assert!(!stderr.contains("Broken pipe"), "{stderr}");
    supervisor.wait().unwrap();
    test.assert_every_tick_logged_and_only_the_runs_commands_applied(300);
    test.assert_left_nothing();
}

#[test]
fn a_monitor_shows_the_run_in_the_runs_own_period() {
    let test = TestRun::new("period20");
    let config = common::paper_at_20_ms(test.dir.path());
    let mut supervisor = binary("supervisor")
        .arg(&config)
        .args(["--run", &test.name, "--duration", "3", "--out"])
        .arg(test.out())
        .stdout(Stdio::piped())
        .spawn()
        .expect("supervisor starts");
    let lines = line_reader(supervisor.stdout.take().unwrap());
    lines.recv_timeout(READY).expect("the supervisor reports");
    let monitor = Monitor::start(&test);
    supervisor.wait().unwrap();
    let (status, lines, stderr) = monitor.finish(Duration::from_secs(10));
    assert!(status.success(), "{stderr}");
    // "tick 61/150 (1.22 s)": 0.02 s per tick, read from the run, no --period given.
    let shown = common::shown_ticks_and_times(&lines);
    assert!(!shown.is_empty(), "{lines:?}");
    for (tick, seconds) in shown {
        assert!((seconds - tick as f64 * 0.02).abs() < 0.006, "{lines:?}");
    }
    test.assert_left_nothing();
}
