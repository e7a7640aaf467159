//! The latency harness against the real controller process: every period works, the figures
//! are complete, `--echo` removes the controller's work, and nothing is left behind.

mod common;

use common::{TestRun, binary, run, text, with_closed_stdout};

fn harness(test: &TestRun, extra: &[&str]) -> serde_json::Value {
    let json = test.dir.path().join("latency.json");
    let out = run(binary("latency")
        .args(["configs/paper.toml", "--run", &test.name, "--json"])
        .arg(&json)
        .args(extra));
    assert!(
        out.status.success(),
        "{}{}",
        text(&out.stdout),
        text(&out.stderr)
    );
    assert!(
        text(&out.stdout).contains("round trip"),
        "{}",
        text(&out.stdout)
    );
    test.assert_left_nothing();
    serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap()
}

#[test]
fn as_fast_as_possible_answers_every_tick() {
    let test = TestRun::new("lat-fast");
    let report = harness(&test, &["--ticks", "500", "--period-ms", "0"]);
    assert_eq!(report["round_trip_us"]["count"], 500);
    assert_eq!(report["unanswered_ticks"], 0);
    assert_eq!(report["controller_started_by_harness"], true);
    // The adaptive controller does real work: its deferred pass over P is reported.
    assert!(report["controller_deferred_us"]["count"].as_u64().unwrap() >= 498);
    assert!(report["controller_compute_us"]["p50"].as_f64().unwrap() > 0.0);
}

#[test]
fn echo_skips_the_controllers_work() {
    let test = TestRun::new("lat-echo");
    let report = harness(&test, &["--ticks", "300", "--period-ms", "0", "--echo"]);
    assert_eq!(report["round_trip_us"]["count"], 300);
    assert!(
        report["controller_deferred_us"].is_null(),
        "echo has no deferred work: {report}"
    );
    assert!(
        report["controller_compute_us"]["p50"].as_f64().unwrap() < 1.0,
        "{report}"
    );
}

#[test]
fn real_time_periods_work() {
    for (period, ticks) in [("1", "300"), ("10", "60")] {
        let test = TestRun::new("lat-rt");
        let report = harness(&test, &["--ticks", ticks, "--period-ms", period]);
        let answered = report["round_trip_us"]["count"].as_u64().unwrap();
        let misses = report["deadline_misses"].as_u64().unwrap();
        assert_eq!(answered + misses, ticks.parse::<u64>().unwrap(), "{report}");
        assert!(answered > 0);
    }
}

#[test]
fn bad_period_is_rejected() {
    let out = run(binary("latency").args(["--period-ms=-1", "--ticks", "1"]));
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("--period-ms"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn latency_does_not_panic_on_a_closed_stdout() {
    // `latency | head -1`: the reader goes away; the measurement still ends cleanly.
    let test = TestRun::new("lat-pipe");
    let (status, stderr) = with_closed_stdout(
        binary("latency").args(["--ticks", "200", "--run", &test.name]),
        std::time::Duration::from_secs(120),
    );
    assert_eq!(status, Some(0), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    test.assert_left_nothing();
}
