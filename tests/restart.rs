//! A controller killed with SIGKILL mid-run: the plant holds, then brakes; the supervisor cleans
//! the dead node and restarts the controller, which resumes from its last checkpoint of weights
//! and P, so tracking goes on without relearning. The run completes.

mod common;

use std::time::{Duration, Instant};

use common::{TestRun, binary, text};

#[test]
fn a_killed_controller_is_restarted_from_its_checkpoint() {
    let test = TestRun::new("restart");
    let mut supervisor = binary("supervisor")
        .args([
            "configs/paper.toml",
            "--run",
            &test.name,
            "--duration",
            "5",
            "--out",
        ])
        .arg(test.out())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Kill the controller about 2 s into the run (after the learning phase).
    std::thread::sleep(Duration::from_secs(2));
    let controller = find_controller(&test).expect("a controller process of the run");
    let killed = std::process::Command::new("kill")
        .args(["-9", &controller.to_string()])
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
    let out = supervisor.wait_with_output().unwrap();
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
    assert!(
        checkpoint >= 150,
        "checkpoint of tick {checkpoint}, the kill came at ~200"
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
    test.assert_left_nothing();
}

fn find_controller(test: &TestRun) -> Option<u32> {
    test.processes().into_iter().find(|pid| {
        std::fs::read(format!("/proc/{pid}/cmdline"))
            .map(|c| {
                c.split(|b| *b == 0)
                    .next()
                    .is_some_and(|exe| exe.ends_with(b"controller"))
            })
            .unwrap_or(false)
    })
}
