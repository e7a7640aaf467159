//! The real process set, started through the supervisor: lockstep reproduces the in-process loop
//! exactly, Ctrl-C stops it cleanly, and runs with different names do not see each other.

mod common;

use std::time::{Duration, Instant};

use common::{TestRun, assert_refusal, binary, run, sim_trace, text};

#[test]
fn lockstep_across_processes_equals_the_in_process_loop() {
    for (config, seed) in [
        ("configs/paper.toml", "0"),
        ("configs/nominal.toml", "3"),
        ("configs/paper-q.toml", "1"),
        ("configs/ukf.toml", "2"),
    ] {
        let test = TestRun::new("lockstep");
        let out = run(&mut test.supervisor_of(config, &["--lockstep", "--seed", seed]));
        assert!(
            out.status.success(),
            "{config}: {}{}",
            text(&out.stdout),
            text(&out.stderr)
        );
        let trace = test.read("trace.csv");
        assert_eq!(
            trace,
            sim_trace(config, seed),
            "{config} seed {seed}: lockstep trace differs from sim"
        );
        assert_eq!(
            test.read("weights.csv").lines().count(),
            trace.lines().count()
        );
        let s = test.summary();
        assert_eq!(s["mode"], "lockstep");
        assert_eq!(s["missing_ticks"], 0);
        assert!(s["peak_rss_kib"]["controller"].as_u64().unwrap() > 0);
        let expected_state = if config.contains("nominal") {
            "diverged"
        } else {
            "finished"
        };
        assert_eq!(s["run_state"], expected_state, "{config}");
        test.assert_left_nothing();
    }
}

#[test]
fn sigint_stops_the_set_cleanly_and_leaves_a_partial_run_folder() {
    let test = TestRun::new("sigint");
    let mut child = test
        .supervisor_of("configs/paper.toml", &[])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Let it run about 1.5 s of real time, then Ctrl-C.
    let started = Instant::now();
    while started.elapsed() < Duration::from_millis(1500) {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(child.try_wait().unwrap().is_none(), "the run ended early");
    let running = test.processes();
    assert!(
        running.len() >= 5,
        "supervisor and four children expected, saw {running:?}"
    );
    unsafe_kill(child.id(), "INT");
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(130),
        "{}{}",
        text(&out.stdout),
        text(&out.stderr)
    );
    test.assert_left_nothing();
    let s = test.summary();
    assert_eq!(s["interrupted"], true);
    assert_eq!(s["completed"], false);
    let rows = test.read("trace.csv").lines().count() - 1;
    assert!((50..2500).contains(&rows), "{rows} rows after ~1.5 s");
    assert_eq!(s["ticks"].as_u64(), Some(rows as u64));
}

fn unsafe_kill(pid: u32, signal: &str) {
    let status = std::process::Command::new("kill")
        .args([&format!("-{signal}"), &pid.to_string()])
        .status()
        .unwrap();
    assert!(status.success());
}

#[test]
fn two_runs_with_different_names_run_side_by_side() {
    let (a, b) = (TestRun::new("pair-a"), TestRun::new("pair-b"));
    let mut first = a
        .supervisor_of("configs/paper.toml", &["--lockstep", "--seed", "5"])
        .spawn()
        .unwrap();
    let mut second = b
        .supervisor_of("configs/paper.toml", &["--lockstep", "--seed", "6"])
        .spawn()
        .unwrap();
    assert!(first.wait().unwrap().success());
    assert!(second.wait().unwrap().success());
    assert_eq!(a.read("trace.csv"), sim_trace("configs/paper.toml", "5"));
    assert_eq!(b.read("trace.csv"), sim_trace("configs/paper.toml", "6"));
}

#[test]
fn a_second_supervisor_for_a_running_run_is_refused() {
    let test = TestRun::new("twice");
    let mut first = test
        .supervisor_of("configs/paper.toml", &["--duration", "3"])
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(800));
    let other = tempfile::tempdir().unwrap();
    let out = run(binary("supervisor")
        .args(["configs/paper.toml", "--run", &test.name, "--out"])
        .arg(other.path()));
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stderr).contains("already running"),
        "{}",
        text(&out.stderr)
    );
    assert!(
        first.wait().unwrap().success(),
        "the first run must not be disturbed"
    );
    // Every tick has its row, the other run beside it or not (a tick answered late is flagged,
    // not left out).
    let s = test.summary();
    assert_eq!(s["run_state"], "finished");
    assert_eq!(s["missing_ticks"], 0, "{s}");
    assert_eq!(s["ticks"], 300, "{s}");
}

#[test]
fn bad_run_names_are_rejected() {
    let out = run(binary("supervisor").args(["configs/paper.toml", "--run", "no_underscores"]));
    assert_refusal(&out, 2, "run name");
}
