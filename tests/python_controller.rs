//! The controller slot filled by a program of the user's: the Python nominal controller of
//! examples/python/ (on the iceoryx2 wheel from PyPI) started by the real supervisor through
//! configs/nominal-python.toml. In lockstep its trace equals `sim`'s with the Rust controller bit
//! for bit; it runs in real time; SIGKILLed, it is restarted like the project's own controller.
//! The first test to run creates the pinned virtual environment under target/ (once; the others
//! wait on its lock).

mod common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{
    TestRun, assert_refusal, binary, repo_file, run, run_bounded, sim_trace, text, venv_python,
    wait_until,
};

const CONFIG: &str = "configs/nominal-python.toml";
/// The same scenario with the project's own controller.
const NOMINAL: &str = "configs/nominal.toml";

fn supervisor(test: &TestRun, extra: &[&str]) -> Command {
    venv_python();
    test.supervisor_of(CONFIG, extra)
}

/// Runs the set to its end (bounded) and asserts that it succeeded.
fn run_supervisor(test: &TestRun, extra: &[&str]) {
    let out = run_bounded(&mut supervisor(test, extra), Duration::from_secs(120));
    assert!(
        out.status.success(),
        "{}{}",
        text(&out.stdout),
        text(&out.stderr)
    );
}

#[test]
fn lockstep_with_the_python_controller_equals_sim_bit_for_bit() {
    let test = TestRun::new("py-lockstep");
    run_supervisor(&test, &["--lockstep", "--seed", "3"]);
    assert_eq!(
        test.read("trace.csv"),
        sim_trace(NOMINAL, "3"),
        "the Python controller's lockstep trace differs from sim's"
    );
    let s = test.summary();
    assert_eq!(
        s["run_state"], "diverged",
        "the nominal law goes unstable after the change"
    );
    assert_eq!(s["missing_ticks"], 0);
    // The run folder's scenario names the program by an absolute path, so it runs from anywhere.
    let scenario = test.read("scenario.toml");
    let resolved = repo_file("examples/python/run-controller.sh");
    assert!(
        scenario.contains(&format!("command = [\"{}\"]", resolved.display())),
        "{scenario}"
    );
    test.assert_left_nothing();
}

#[test]
fn the_python_controller_runs_the_set_in_real_time() {
    let test = TestRun::new("py-realtime");
    run_supervisor(&test, &["--duration", "3"]);
    let s = test.summary();
    assert_eq!(s["mode"], "realtime");
    assert_eq!(s["run_state"], "finished");
    // Every tick has its row, also one whose pose the next overtook before the controller woke
    // (a loaded machine does that now and then): it is flagged silent, not left out.
    let (rows, missing) = (
        s["ticks"].as_u64().unwrap(),
        s["missing_ticks"].as_u64().unwrap(),
    );
    assert_eq!((rows, missing), (300, 0), "{s}");
    // Every row has the controller's status, but for the ticks it left silent (flagged so).
    let silent = s["flag_counts"]["controller_silent"].as_u64().unwrap_or(0);
    assert_eq!(
        s["controller_compute_us"]["count"].as_u64().unwrap() + silent,
        rows,
        "{s}"
    );
    // Without a miss or a gap, the trace is sim's.
    if s["deadline_misses"] == 0 && missing == 0 {
        let sim: Vec<String> = sim_trace(NOMINAL, "0")
            .lines()
            .take(301)
            .map(String::from)
            .collect();
        let trace: Vec<String> = test.read("trace.csv").lines().map(String::from).collect();
        assert_eq!(trace, sim);
    }
    test.assert_left_nothing();
}

#[test]
fn a_killed_python_controller_is_restarted_by_the_supervisor() {
    let test = TestRun::new("py-kill");
    let mut child = supervisor(&test, &["--duration", "6"])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(test.dir.path().join("supervisor.stderr")).unwrap())
        .spawn()
        .unwrap();
    // The controller is the venv's python (the launcher exec'd it), answering poses.
    wait_until(
        Duration::from_secs(60),
        "the Python controller runs",
        || test.process("python").is_some(),
    );
    let first = test.process("python").unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    common::send_signal(first, libc::SIGKILL);
    let stderr = || std::fs::read_to_string(test.dir.path().join("supervisor.stderr")).unwrap();
    let ended = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if ended.elapsed() > Duration::from_secs(90) {
            let _ = child.kill();
            panic!("the supervisor did not end within 90 s: {}", stderr());
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let stderr = stderr();
    assert!(status.success(), "{stderr}");
    assert!(
        stderr.contains("killed by signal 9 (SIGKILL); restarting it"),
        "{stderr}"
    );
    assert!(
        stderr.contains("resuming (the nominal law has no state)"),
        "{stderr}"
    );
    let s = test.summary();
    let restarts = s["restarts"].as_array().unwrap();
    assert_eq!(restarts.len(), 1, "{s}");
    assert_eq!(restarts[0]["process"], "controller");
    assert!(s["deadline_misses"].as_u64().unwrap() >= 1, "{s}");
    // The restarted controller commands the robot again: the run ends by the plant's word, with
    // rows after the last tick the killed one reported (the supervisor's `after_tick`). How far the robot drifted while the
    // plant held and braked depends on how long the restart took on a loaded machine; from far
    // enough off the nominal law can diverge, which is then the run's honest outcome.
    let ended = s["run_state"].as_str().unwrap();
    assert!(matches!(ended, "finished" | "diverged"), "{s}");
    let restarted_after = restarts[0]["after_tick"]
        .as_u64()
        .expect("a tick before the kill");
    let last_tick: u64 = test
        .read("trace.csv")
        .lines()
        .last()
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        last_tick > restarted_after,
        "last row {last_tick}, restart after {restarted_after}"
    );
    if ended == "finished" {
        assert_eq!(last_tick, 599, "{s}");
    }
    test.assert_left_nothing();
}

#[test]
fn latency_measures_the_program_in_the_slot() {
    venv_python();
    let test = TestRun::new("py-latency");
    let json = test.dir.path().join("latency.json");
    let out = run_bounded(
        binary("latency")
            .args([
                CONFIG,
                "--run",
                &test.name,
                "--ticks",
                "300",
                "--period-ms",
                "0",
            ])
            .arg("--json")
            .arg(&json),
        Duration::from_secs(120),
    );
    let report = common::json_written(&out, &json);
    assert_eq!(report["round_trip_us"]["count"], 300, "{report}");
    assert_eq!(report["unanswered_ticks"], 0);
    // The Python controller's own statuses report its compute time; it has no deferred work.
    assert!(report["controller_compute_us"]["count"].as_u64().unwrap() >= 299);
    assert!(report["controller_deferred_us"].is_null(), "{report}");
    test.assert_left_nothing();
    // --echo is the project controller's flag: refused for a program of the user's.
    let echo = run(binary("latency").args([CONFIG, "--run", &test.name, "--echo"]));
    assert_refusal(&echo, 2, "--echo");
}

/// The standby slot takes a program too: the Python nominal controller as the standby of the
/// project's adaptive controller, whose command the plant applies while the controller is
/// frozen.
#[test]
fn the_python_controller_stands_by_for_the_adaptive_one() {
    venv_python();
    let test = TestRun::new("py-standby");
    let launcher = repo_file("examples/python/run-controller.sh");
    let scenario = test.dir.path().join("standby.toml");
    let paper = std::fs::read_to_string(repo_file("configs/paper.toml")).unwrap();
    std::fs::write(
        &scenario,
        format!(
            "{paper}\n[supervision.standby]\ncommand = [\"{}\"]\n",
            launcher.display()
        ),
    )
    .unwrap();
    let mut supervisor = test.spawn_logged(
        &mut test.supervisor_of(&scenario, &["--duration", "6"]),
        "supervisor",
    );
    wait_until(
        Duration::from_secs(60),
        "the Python standby and the controller run",
        || test.process("python").is_some() && test.process("controller").is_some(),
    );
    std::thread::sleep(Duration::from_secs(2));
    let controller = test.process("controller").unwrap();
    common::freeze(controller, Duration::from_secs(1));
    test.assert_supervisor_succeeds(&mut supervisor, Duration::from_secs(90));
    let summary = test.summary();
    let standby_ticks = summary["standby"]["ticks"].as_u64().unwrap();
    assert!(standby_ticks >= 50, "a 1 s freeze: {summary}");
    assert_eq!(summary["flag_counts"]["braking"], 0, "{summary}");
    assert_eq!(summary["ticks"], 600, "{summary}");
    test.assert_left_nothing();
}
