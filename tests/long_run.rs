//! An hour of ticks (360 000, lockstep) through the real process set while monitors attach and
//! detach: the logger loses no sample, memory stays flat, no number goes non-finite, and the
//! trace is still the in-process loop's.

mod common;

use std::time::{Duration, Instant};

use common::{TestRun, binary, text};

#[test]
fn an_hour_of_ticks_loses_no_sample_and_keeps_memory_flat() {
    let test = TestRun::new("long");
    let mut supervisor = test
        .supervisor_of("configs/paper.toml", &["--lockstep", "--duration", "3600"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let started = Instant::now();
    let mut monitors_attached = 0;
    while supervisor.try_wait().unwrap().is_none() {
        assert!(
            started.elapsed() < Duration::from_secs(600),
            "the hour-long lockstep run took over 10 min"
        );
        // A monitor comes, watches for a moment, and goes.
        std::thread::sleep(Duration::from_millis(700));
        if let Ok(mut monitor) = binary("monitor")
            .args(["--plain", "--run", &test.name])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
        {
            std::thread::sleep(Duration::from_millis(1300));
            let _ = std::process::Command::new("kill")
                .args(["-TERM", &monitor.id().to_string()])
                .status();
            let _ = monitor.wait();
            monitors_attached += 1;
        }
    }
    let out = supervisor.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        monitors_attached >= 3,
        "only {monitors_attached} monitors came and went"
    );
    let summary: serde_json::Value = serde_json::from_str(&test.read("summary.json")).unwrap();
    assert_eq!(summary["run_state"], "finished");
    assert_eq!(summary["ticks"], 360_000);
    assert_eq!(summary["missing_ticks"], 0, "{summary}");
    for topic in ["pose", "command", "status", "applied"] {
        assert_eq!(
            summary["samples_received"][topic], 360_000,
            "{topic} samples lost: {summary}"
        );
    }
    // The reference runs one tick ahead: the sample of tick 360 000 (past the run) may or may not
    // arrive before the logger closes; every sample of the run's own ticks must.
    let references = summary["samples_received"]["reference"].as_u64().unwrap();
    assert!((360_000..=360_001).contains(&references), "{summary}");
    assert_eq!(summary["bounded"], true);
    // Memory flat: resident size at the last report within 4 MiB of the first, for every process.
    for process in ["plant", "reference", "controller", "logger"] {
        let rss = &summary["rss_kib"][process];
        let (first, last) = (
            rss["first"].as_u64().unwrap(),
            rss["last"].as_u64().unwrap(),
        );
        assert!(
            last <= first + 4096,
            "{process}: RSS {first} KiB -> {last} KiB"
        );
    }
    let trace = test.read("trace.csv");
    assert_eq!(trace.lines().count(), 360_001);
    // The adaptive controller's rows have no NaN or inf anywhere.
    assert!(
        !trace.contains("NaN") && !trace.contains("inf"),
        "a non-finite number in the trace"
    );
    test.assert_left_nothing();
}
