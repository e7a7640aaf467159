//! Processes killed with SIGKILL mid-run and restarted by the supervisor. The controller: the
//! plant holds, then brakes; the new controller resumes from the last checkpoint of weights and
//! P, so tracking goes on without relearning. The logger: the new one continues the run folder
//! and records the ticks it missed. Either way the run completes.

mod common;

use std::time::{Duration, Instant};

use common::{TestRun, binary, text};

#[test]
fn a_killed_controller_is_restarted_from_its_checkpoint() {
    let test = TestRun::new("restart");
    // Kill the controller about 2 s into the run (after the learning phase).
    let out = run_killing(&test, "5", Duration::from_secs(2), "controller");
    let stderr = text(&out.stderr);
    assert!(out.status.success(), "{}{stderr}", text(&out.stdout));
    assert!(
        stderr.contains("killed by signal 9 (SIGKILL); restarting it"),
        "{stderr}"
    );
    assert!(stderr.contains("resumed from the checkpoint"), "{stderr}");
    let summary: serde_json::Value = serde_json::from_str(&test.read("summary.json")).unwrap();
    let restarts = summary["restarts"].as_array().unwrap();
    assert_eq!(restarts.len(), 1, "{summary}");
    assert_eq!(restarts[0]["process"], "controller");
    let checkpoint = restarts[0]["checkpoint_tick"]
        .as_u64()
        .expect("a checkpoint was handed over");
    // The latest checkpoint before the kill: a multiple of 10 ticks, within 20 ticks of the last
    // tick the supervisor saw reported (how far the run got by then depends on the load).
    let after_tick = restarts[0]["after_tick"]
        .as_u64()
        .expect("the controller had reported");
    assert!(
        checkpoint > 0 && checkpoint.is_multiple_of(10),
        "checkpoint of tick {checkpoint}"
    );
    assert!(
        checkpoint.abs_diff(after_tick) <= 20,
        "checkpoint {checkpoint}, last tick {after_tick}"
    );
    assert_eq!(summary["run_state"], "finished");
    assert_eq!(summary["completed"], true);
    // The plant had no command for a while and said so.
    let misses = summary["deadline_misses"].as_u64().unwrap();
    assert!(misses >= 1, "{summary}");
    assert!(summary["flag_counts"]["command_held"].as_u64().unwrap() >= 1);
    // Tracking resumed without relearning: the errors stay small after the restart.
    let max = summary["max_abs_e_after_2s"].as_array().unwrap();
    assert!(
        max[0].as_f64().unwrap() < 0.3 && max[1].as_f64().unwrap() < 0.3,
        "{summary}"
    );
    // The folder keeps the checkpoint handed over, and the run replays across the restart:
    // the restarted controller computed from it exactly what it sent.
    assert!(
        test.out()
            .join(format!("checkpoint-{checkpoint}.json"))
            .exists()
    );
    let replayed = replayed(&test);
    assert!(
        replayed.contains("two controller instances (a restart)"),
        "{replayed}"
    );
    assert!(replayed.contains("reproduced bit for bit"), "{replayed}");
    test.assert_left_nothing();
}

/// Runs the paper's scenario for `duration` seconds in real time, SIGKILLs the run's `program`
/// after `after`, and waits (bounded) for the supervisor to end.
fn run_killing(
    test: &TestRun,
    duration: &str,
    after: Duration,
    program: &str,
) -> std::process::Output {
    let mut supervisor = test
        .supervisor(duration)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(after);
    let pid =
        find_process(test, program).unwrap_or_else(|| panic!("a {program} process of the run"));
    let killed = std::process::Command::new("kill")
        .args(["-9", &pid.to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let started = Instant::now();
    while supervisor.try_wait().unwrap().is_none() {
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "the run did not end"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    supervisor.wait_with_output().unwrap()
}

fn find_process(test: &TestRun, program: &str) -> Option<u32> {
    test.processes().into_iter().find(|pid| {
        std::fs::read(format!("/proc/{pid}/cmdline"))
            .map(|c| {
                c.split(|b| *b == 0)
                    .next()
                    .is_some_and(|exe| exe.ends_with(program.as_bytes()))
            })
            .unwrap_or(false)
    })
}

/// What `sim replay` said of the test's run folder (it must succeed).
fn replayed(test: &TestRun) -> String {
    let replay = common::run_bounded(
        binary("sim").arg("replay").arg(test.out()),
        Duration::from_secs(60),
    );
    let said = text(&replay.stdout);
    assert!(replay.status.success(), "{said}{}", text(&replay.stderr));
    said
}

#[test]
fn a_killed_logger_is_restarted_and_loses_no_row() {
    let test = TestRun::new("logger-kill");
    let out = run_killing(&test, "4", Duration::from_millis(1500), "logger");
    assert!(
        out.status.success(),
        "{}{}",
        text(&out.stdout),
        text(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_str(&test.read("summary.json")).unwrap();
    assert_eq!(summary["restarts"][0]["process"], "logger", "{summary}");
    assert_eq!(summary["logger_resumes"], 1);
    assert_eq!(summary["run_state"], "finished");
    // The restarted logger got what was sent while it was down from the services' history:
    // every tick has its row, in order, and none is missing.
    assert_eq!(summary["missing_ticks"], 0, "{summary}");
    assert_eq!(summary["missing_tick_ranges"], serde_json::json!([]));
    let ticks: Vec<u64> = test
        .read("trace.csv")
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(ticks, (0..400).collect::<Vec<u64>>());
    let end = text(&out.stdout);
    assert!(end.lines().any(|l| l.contains("(400/400 ticks")), "{end}");
    // And its logs hold every input the controller answered: the replay checks every tick.
    let replay_out = replayed(&test);
    assert!(
        replay_out.contains("every command and status reproduced bit for bit"),
        "{replay_out}"
    );
    assert!(!replay_out.contains("not checked"), "{replay_out}");
    assert!(
        test.out().join("run.1.mcap").exists(),
        "the resumed logger writes the next MCAP file"
    );
    // The loop itself was not disturbed: the controller was never restarted.
    assert_eq!(summary["restarts"].as_array().unwrap().len(), 1);
    test.assert_left_nothing();
}
