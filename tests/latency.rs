//! The latency harness against the real controller process: every period works, the figures
//! are complete, `--echo` removes the controller's work, and nothing is left behind.

mod common;

use std::path::Path;

use common::{
    TestRun, assert_refusal, binary, json_written, names_starting_with, run, text,
    with_closed_stdout,
};

fn harness(test: &TestRun, extra: &[&str]) -> serde_json::Value {
    let json = test.dir.path().join("latency.json");
    let out = run(binary("latency")
        .args(["configs/paper.toml", "--run", &test.name, "--json"])
        .arg(&json)
        .args(extra));
    let report = json_written(&out, &json);
    assert!(
        text(&out.stdout).contains("round trip"),
        "{}",
        text(&out.stdout)
    );
    test.assert_left_nothing();
    report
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
    assert_refusal(&out, 2, "--period-ms");
}

#[test]
fn zero_ticks_are_refused() {
    let out = run(binary("latency").args(["--ticks", "0", "--run", "lat-zero"]));
    assert_refusal(&out, 2, "--ticks 0");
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

#[test]
fn the_floor_is_measured_both_ways_and_the_round_trip_given_over_it() {
    let test = TestRun::new("lat-floor");
    let report = harness(&test, &["--ticks", "50", "--floor", "--floor-ticks", "100"]);
    let floor = &report["floor"];
    for wait in ["polled_us", "woken_us"] {
        assert_eq!(floor[wait]["count"], 100, "{floor}");
    }
    let round_trip = &report["round_trip_us"];
    let ratio = report["round_trip_over_floor"][0].as_f64().unwrap();
    let expected =
        round_trip["p50"].as_f64().unwrap() / floor["polled_us"]["p50"].as_f64().unwrap();
    assert!((ratio - expected).abs() < 1e-9, "{report}");
    assert_eq!(
        files_of_runs_under(&test.name, "floor"),
        Vec::<String>::new()
    );
}

/// Files of iceoryx2 left under /dev/shm by the runs `<name>-<suffix>...`.
fn files_of_runs_under(name: &str, suffix: &str) -> Vec<String> {
    names_starting_with(Path::new("/dev/shm"), &format!("na_{name}-{suffix}"))
}

#[test]
fn tune_measures_every_candidate_and_writes_the_best_as_a_block_that_loads() {
    let test = TestRun::new("lat-tune");
    let json = test.dir.path().join("tune.json");
    let block_file = test.dir.path().join("realtime.toml");
    let out = run(binary("latency")
        .args([
            "configs/paper.toml",
            "--run",
            &test.name,
            "--tune",
            "--ticks",
            "40",
        ])
        .arg("--json")
        .arg(&json)
        .arg("--tune-out")
        .arg(&block_file));
    let report = json_written(&out, &json);
    let candidates = report["candidates"].as_array().unwrap();
    let names: Vec<&str> = candidates
        .iter()
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    for expected in ["off (no knob)", "the scenario's profile", "spin 200 µs"] {
        assert!(
            names.iter().any(|n| n.starts_with(expected)),
            "{expected}: {names:?}"
        );
    }
    for candidate in candidates {
        let answered = candidate["round_trip_us"]["count"].as_u64().unwrap_or(0);
        assert!(answered <= 40 && answered > 0, "{candidate}");
        assert!(candidate["controller_cpu_percent"].as_f64().unwrap() > 0.0);
    }
    // The best: every tick in time and every knob applied, then the lowest p99.
    let eligible = |c: &&serde_json::Value| {
        c["deadline_misses"] == 0
            && c["unanswered_ticks"] == 0
            && c["not_applied"].is_null()
            && c["round_trip_us"].is_object()
    };
    let p99 = |c: &serde_json::Value| c["round_trip_us"]["p99"].as_f64().unwrap();
    let lowest = candidates
        .iter()
        .filter(eligible)
        .map(p99)
        .fold(f64::INFINITY, f64::min);
    let best = candidates
        .iter()
        .find(|c| c["name"] == report["best"])
        .expect("the best is a candidate");
    assert!(eligible(&best) && p99(best) == lowest, "{report}");
    // The block written is the one reported, and it loads as a scenario's [realtime].
    let block = std::fs::read_to_string(&block_file).unwrap();
    assert_eq!(report["block"], block.as_str());
    let original = std::fs::read_to_string("configs/paper.toml").unwrap();
    let (head, rest) = original.split_once("[realtime]").unwrap();
    let (_, tail) = rest.split_once("[supervision]").unwrap();
    let pasted = test.dir.path().join("pasted.toml");
    std::fs::write(&pasted, format!("{head}{block}\n[supervision]{tail}")).unwrap();
    let check_run = format!("{}-check", test.name);
    let check = run(binary("latency").arg(&pasted).args([
        "--run",
        &check_run,
        "--ticks",
        "5",
        "--period-ms",
        "0",
        "--no-realtime",
    ]));
    assert!(check.status.success(), "{}", text(&check.stderr));
    assert!(
        text(&out.stdout).contains("machine: "),
        "{}",
        text(&out.stdout)
    );
    // Every candidate's run and scenario file is gone.
    assert_eq!(
        files_of_runs_under(&test.name, "tune"),
        Vec::<String>::new()
    );
    let temp_left = names_starting_with(
        &std::env::temp_dir(),
        &format!("latency-tune-{}-", test.name),
    );
    assert!(temp_left.is_empty(), "{temp_left:?}");
    test.assert_left_nothing();
}

#[test]
fn tune_needs_a_period() {
    let out = run(binary("latency").args(["--tune", "--period-ms", "0", "--run", "lat-tune-0"]));
    assert_refusal(&out, 2, "--period-ms 0");
}
