//! Real time, through the real process set: every planned tick has its row in trace.csv even when
//! the controller freezes mid-run, and the real-time profile reports what took effect.

mod common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use common::{TestRun, binary, freeze, repo_file, run, text, wait_bounded};

const PAPER: &str = "configs/paper.toml";
const CHILDREN: [&str; 4] = ["plant", "reference", "controller", "logger"];
const START_TIMEOUT: Duration = Duration::from_secs(20);
const RUN_TIMEOUT: Duration = Duration::from_secs(60);
const CONTROLLER_SILENT: u64 = 1 << 10;
const COMMAND_LATE: u64 = 1 << 9;
const BRAKING: u64 = 1 << 8;
const LEARNING_SKIPPED: u64 = 1 << 11;
const COMMAND_LIMITED: u64 = 1 << 12;
const REFERENCE_NOT_RECEIVED: u64 = 1 << 14;

/// trace.csv as rows of named numbers.
fn rows(test: &TestRun) -> Vec<std::collections::HashMap<String, f64>> {
    let trace = test.read("trace.csv");
    let mut lines = trace.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    lines
        .map(|line| {
            header
                .iter()
                .cloned()
                .zip(line.split(',').map(|c| c.parse::<f64>().unwrap()))
                .collect()
        })
        .collect()
}

fn flags(row: &std::collections::HashMap<String, f64>) -> u64 {
    row["flags"] as u64
}

/// A real-time run of `config` for `duration` s whose `child` (one of [`CHILDREN`]) is frozen
/// (SIGSTOP) `after` the set started, for `frozen`; returns once the supervisor has ended the
/// run, successfully.
fn run_with_a_frozen(
    test: &TestRun,
    child: &str,
    config: &Path,
    duration: &str,
    after: Duration,
    frozen: Duration,
) {
    let mut supervisor = test.spawn_logged(
        &mut test.supervisor_of(config, &["--duration", duration]),
        "supervisor",
    );
    test.wait_for_processes(&CHILDREN, START_TIMEOUT);
    std::thread::sleep(after);
    let pid = test
        .process(child)
        .unwrap_or_else(|| panic!("{child} running"));
    freeze(pid, frozen);
    test.assert_supervisor_succeeds(&mut supervisor, RUN_TIMEOUT);
}

#[test]
fn a_frozen_controller_leaves_no_tick_out_of_the_log() {
    let test = TestRun::new("freeze");
    run_with_a_frozen(
        &test,
        "controller",
        &repo_file(PAPER),
        "4",
        Duration::from_millis(1500),
        Duration::from_millis(300),
    );
    let summary: serde_json::Value = serde_json::from_str(&test.read("summary.json")).unwrap();
    assert_eq!(summary["run_state"], "finished", "{summary}");
    assert_eq!(summary["missing_ticks"], 0, "{summary}");
    let rows = rows(&test);
    assert_eq!(rows.len(), 400, "every planned tick has its row");
    assert!(
        rows.iter().enumerate().all(|(i, r)| r["tick"] == i as f64),
        "ticks 0..400 in order"
    );
    // The frozen stretch: the controller's columns NaN, e still the tracking error.
    let silent: Vec<usize> = (0..rows.len())
        .filter(|&i| flags(&rows[i]) & CONTROLLER_SILENT != 0)
        .collect();
    assert!(
        silent.len() >= 20,
        "{} silent ticks in a 0.3 s freeze",
        silent.len()
    );
    for &i in &silent {
        let row = &rows[i];
        assert!(row["p_mean_diag"].is_nan(), "tick {i}: {row:?}");
        assert!(
            row["e1"].is_finite() && row["e2"].is_finite(),
            "tick {i}: {row:?}"
        );
        assert!(flags(row) & COMMAND_LATE != 0, "tick {i}: no command came");
    }
    // The plant held the last command, then braked: the rows show zero commands applied.
    let braked: Vec<&_> = rows.iter().filter(|r| flags(r) & BRAKING != 0).collect();
    assert!(!braked.is_empty(), "the plant braked");
    assert!(
        silent
            .iter()
            .any(|&i| rows[i]["v"] == 0.0 && rows[i]["w"] == 0.0)
    );
    // Once thawed, the controller answers the newest tick, not the backlog: it is heard again
    // right after the silent stretch and to the end of the run.
    let last_silent = *silent.last().unwrap();
    assert!(
        last_silent < 350,
        "the controller caught up: last silent tick {last_silent}"
    );
    assert!(
        rows[last_silent + 1..]
            .iter()
            .all(|r| flags(r) & CONTROLLER_SILENT == 0),
        "answered after the freeze"
    );
    assert!(summary["deadline_misses"].as_u64().unwrap() >= silent.len() as u64);
    assert_eq!(summary["bounded"], true, "{summary}");
    // The estimator skipped exactly the ticks that were no measurement of its one-step model:
    // those after a tick the controller did not answer or whose command came late (the first
    // one after the freeze among them); every other tick was learnt from.
    for k in 1..rows.len() {
        if flags(&rows[k]) & CONTROLLER_SILENT != 0 {
            continue;
        }
        let stale_pair = flags(&rows[k - 1]) & (CONTROLLER_SILENT | COMMAND_LATE) != 0;
        let skipped = flags(&rows[k]) & LEARNING_SKIPPED != 0;
        assert_eq!(
            skipped,
            stale_pair,
            "tick {k}: {:?} after {:?}",
            rows[k],
            rows[k - 1]
        );
    }
    assert_ne!(flags(&rows[last_silent + 1]) & LEARNING_SKIPPED, 0);
    test.assert_left_nothing();
}

/// The first commands after a freeze answer the error that grew while nothing steered; with
/// `[controller.limits]` they stay inside them, and so does every other command of the run.
#[test]
fn a_frozen_controller_with_limits_comes_back_inside_them() {
    let test = TestRun::new("freeze-limits");
    let config = paper_with(test.dir.path(), "[controller.limits]\nv = 3.0\nw = 3.0\n");
    run_with_a_frozen(
        &test,
        "controller",
        &config,
        "5",
        Duration::from_millis(2500),
        Duration::from_millis(600),
    );
    let rows = rows(&test);
    assert_eq!(rows.len(), 500, "every planned tick has its row");
    let silent: Vec<usize> = (0..rows.len())
        .filter(|&i| flags(&rows[i]) & CONTROLLER_SILENT != 0)
        .collect();
    assert!(silent.len() >= 40, "{} silent ticks", silent.len());
    for row in &rows {
        assert!(row["v"].abs() <= 3.0 && row["w"].abs() <= 3.0, "{row:?}");
    }
    let thawed = &rows[*silent.last().unwrap() + 1];
    assert_ne!(flags(thawed) & LEARNING_SKIPPED, 0, "{thawed:?}");
    // The robot stood still for 0.6 s: the way back is at the limit.
    assert!(
        rows.iter().any(|r| flags(r) & COMMAND_LIMITED != 0),
        "no command reached the limits"
    );
    let summary: serde_json::Value = serde_json::from_str(&test.read("summary.json")).unwrap();
    assert_eq!(summary["run_state"], "finished", "{summary}");
    test.assert_left_nothing();
}

/// A reference process frozen for 1 s mid-run costs the loop nothing: the controller and the
/// logger hold its samples 200 ticks ahead (`reference.horizon_ticks`), so every tick is
/// answered and every row has its reference.
#[test]
fn a_reference_frozen_for_a_second_costs_no_tick() {
    let test = TestRun::new("freeze-reference");
    run_with_a_frozen(
        &test,
        "reference",
        &repo_file(PAPER),
        "4",
        Duration::from_millis(1500),
        Duration::from_secs(1),
    );
    let summary: serde_json::Value = serde_json::from_str(&test.read("summary.json")).unwrap();
    assert_eq!(summary["run_state"], "finished", "{summary}");
    assert_eq!(summary["missing_ticks"], 0, "{summary}");
    assert_eq!(summary["reference_not_received_ticks"], 0, "{summary}");
    let rows = rows(&test);
    assert_eq!(rows.len(), 400, "every planned tick has its row");
    let silent = rows
        .iter()
        .filter(|r| flags(r) & CONTROLLER_SILENT != 0)
        .count();
    assert_eq!(silent, 0, "the controller answered every tick: {summary}");
    // The loop read the ahead topic: about one sample per tick, plus the horizon at start.
    let ahead = summary["samples_received"]["reference_ahead"]
        .as_u64()
        .unwrap();
    assert!((400..=601).contains(&ahead), "{summary}");
    // Thawed, it sent the monitors' topic every sample it owed, late: run.mcap has every tick's.
    let logged = summary["samples_received"]["reference"].as_u64().unwrap();
    assert!((400..=403).contains(&logged), "{summary}");
    test.assert_left_nothing();
}

/// Past its horizon a frozen reference costs the ticks it was late by, as a missing input does:
/// those poses are not answered (the plant holds, then brakes), their rows are flagged, and the
/// loop answers again once the reference is back.
#[test]
fn past_its_horizon_a_frozen_reference_leaves_its_ticks_unanswered_and_flagged() {
    let test = TestRun::new("freeze-reference-short");
    let text = std::fs::read_to_string(repo_file(PAPER)).unwrap();
    let edited: Vec<String> = text
        .lines()
        .map(|line| match line.starts_with("[reference]") {
            true => format!("{line}\nhorizon_ticks = 10"),
            false => line.to_string(),
        })
        .collect();
    let config = test.dir.path().join("short-horizon.toml");
    std::fs::write(&config, edited.join("\n")).unwrap();
    run_with_a_frozen(
        &test,
        "reference",
        &config,
        "4",
        Duration::from_millis(1500),
        Duration::from_secs(1),
    );
    let summary: serde_json::Value = serde_json::from_str(&test.read("summary.json")).unwrap();
    assert_eq!(summary["run_state"], "finished", "{summary}");
    let rows = rows(&test);
    assert_eq!(rows.len(), 400, "every planned tick has its row");
    let unreferenced: Vec<usize> = (0..rows.len())
        .filter(|&i| flags(&rows[i]) & REFERENCE_NOT_RECEIVED != 0)
        .collect();
    // 1 s frozen, 10 ticks ahead: some 90 ticks without their sample.
    assert!(unreferenced.len() >= 50, "{summary}");
    assert_eq!(
        summary["reference_not_received_ticks"],
        unreferenced.len(),
        "{summary}"
    );
    for &i in &unreferenced {
        let row = &rows[i];
        assert_ne!(flags(row) & CONTROLLER_SILENT, 0, "tick {i}: {row:?}");
        assert_ne!(flags(row) & COMMAND_LATE, 0, "tick {i}: {row:?}");
    }
    assert!(
        rows.iter().any(|r| flags(r) & BRAKING != 0),
        "the plant braked"
    );
    // The unanswered ticks are one stretch: the freeze past the horizon, the last ticks of
    // which the thawed process sent late on `neuroadaptive/reference` (their rows have that
    // sample; the controller, reading the ahead topic, never had it), and the tick it came
    // back in (its sample came after its pose and woke no one). Every tick after is answered.
    let silent = |i: usize| flags(&rows[i]) & CONTROLLER_SILENT != 0;
    let (first, mut last) = (unreferenced[0], unreferenced[0]);
    while last + 1 < rows.len() && silent(last + 1) {
        last += 1;
    }
    assert!(
        (first..=last).contains(unreferenced.last().unwrap()),
        "one stretch from tick {first} to {last}: {unreferenced:?}"
    );
    assert!(
        last - unreferenced.last().unwrap() <= 11,
        "at most the horizon sent late, and the tick it came back in: {first}..={last}"
    );
    assert!(
        last < 350,
        "the reference came back: last unanswered tick {last}"
    );
    // Elsewhere a tick goes unanswered only when the machine stalls the controller: rarely.
    let elsewhere = (0..rows.len())
        .filter(|&i| silent(i) && !(first - 1..=last).contains(&i))
        .count();
    assert!(
        elsewhere <= 4,
        "{elsewhere} ticks unanswered outside the freeze"
    );
    test.assert_left_nothing();
}

/// `configs/paper.toml` with `lines` appended to its `[realtime]` section (or new tables).
fn paper_with(dir: &Path, extra: &str) -> PathBuf {
    let text = std::fs::read_to_string(repo_file(PAPER)).unwrap();
    let path = dir.join("rt.toml");
    std::fs::write(&path, format!("{text}\n{extra}\n")).unwrap();
    path
}

#[test]
fn a_knob_that_cannot_take_effect_warns_and_the_run_goes_on() {
    let test = TestRun::new("rt-knobs");
    let config = paper_with(test.dir.path(), "[realtime.logger]\ncpus = [1000]\n");
    let mut supervisor = test.spawn_logged(
        &mut test.supervisor_of(&config, &["--duration", "1"]),
        "supervisor",
    );
    let status = wait_bounded(&mut supervisor, RUN_TIMEOUT, "supervisor");
    let (stdout, stderr) = test.log("supervisor");
    assert!(status.success(), "{stdout}{stderr}");
    let summary: serde_json::Value = serde_json::from_str(&test.read("summary.json")).unwrap();
    assert_eq!(summary["run_state"], "finished");
    let realtime = &summary["realtime"];
    assert_eq!(realtime["profile"], "applied", "{realtime}");
    // One knob refused, timer slack (which anyone may set) among those applied: partly.
    assert_eq!(realtime["took_effect"], "partly", "{realtime}");
    let cpus = &realtime["processes"]["logger"]["cpus"];
    assert_eq!(cpus["requested"], "[1000]");
    assert_eq!(cpus["applied"], false);
    assert!(
        cpus["reason"].as_str().unwrap().starts_with("EINVAL"),
        "{cpus}"
    );
    // Warned once, by the process that could not apply it; the start line says so too.
    assert_eq!(stderr.matches("real-time knob cpus").count(), 1, "{stderr}");
    let line = stdout
        .lines()
        .find(|l| l.starts_with("real-time profile"))
        .expect("the start line");
    assert!(
        line.contains("logger: cpus=[1000] NOT APPLIED (EINVAL"),
        "{line}"
    );
    assert!(line.contains(" knobs took effect): "), "{line}");
    // Whatever the scenario asks of the others is reported per knob; the idle-state hold takes
    // effect exactly when this user may write /dev/cpu_dma_latency.
    for process in ["plant", "controller", "reference"] {
        assert!(realtime["processes"][process].is_object(), "{realtime}");
    }
    if let Some(hold) = realtime.get("cpu_dma_latency_us") {
        let writable = std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/cpu_dma_latency")
            .is_ok();
        assert_eq!(hold["applied"], writable, "{hold}");
    }
    test.assert_left_nothing();
}

#[test]
fn lockstep_runs_never_touch_the_system() {
    let test = TestRun::new("rt-lockstep");
    let out = run(binary("supervisor")
        .args([
            PAPER,
            "--run",
            &test.name,
            "--lockstep",
            "--duration",
            "1",
            "--out",
        ])
        .arg(test.out()));
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains("real-time profile off"));
    let summary: serde_json::Value = serde_json::from_str(&test.read("summary.json")).unwrap();
    assert_eq!(summary["realtime"]["profile"], "off");
    assert_eq!(summary["realtime"]["processes"], serde_json::json!({}));
    test.assert_left_nothing();
}

#[test]
fn the_latency_harness_reports_the_profile_with_and_without() {
    let test = TestRun::new("rt-harness");
    for (flag, profile) in [(None, "applied"), (Some("--no-realtime"), "off")] {
        let json = test.dir.path().join("latency.json");
        let out = run(binary("latency")
            .args([
                PAPER,
                "--run",
                &test.name,
                "--ticks",
                "100",
                "--period-ms",
                "2",
                "--json",
            ])
            .arg(&json)
            .args(flag));
        assert!(out.status.success(), "{}", text(&out.stderr));
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert_eq!(report["realtime"]["profile"], profile, "{report}");
        if flag.is_none() {
            assert!(
                report["realtime"]["processes"]["controller"].is_object(),
                "{report}"
            );
        }
        test.assert_left_nothing();
    }
}
