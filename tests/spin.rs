//! `wait = "spin"`, with the real binaries: the run reports what the polling cost, a spinning
//! controller still answers a pose that comes outside its window, and a stopped plant leaves
//! nobody spinning. Behaviour only: how much latency the windows buy is measured, not tested
//! (docs/realtime.md, *Real time*).

mod common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use common::{TestRun, binary, repo_file, send_signal, wait_bounded};

const CHILDREN: [&str; 4] = ["plant", "reference", "controller", "logger"];
const TIMEOUT: Duration = Duration::from_secs(60);

/// `configs/paper.toml` with the plant and the controller spinning for `window_us`.
fn spinning_paper(dir: &Path, window_us: u32) -> PathBuf {
    let text = std::fs::read_to_string(repo_file("configs/paper.toml")).unwrap();
    let spin = format!("wait = \"spin\", spin_window_us = {window_us}");
    let text = text
        .replace(
            "plant = { scheduler = \"fifo\", priority = 50, timer_slack_ns = 1 }",
            &format!("plant = {{ {spin} }}"),
        )
        .replace(
            "controller = { nice = -20, timer_slack_ns = 1 }",
            &format!("controller = {{ {spin} }}"),
        );
    assert!(
        text.matches(&spin).count() == 2,
        "paper.toml's profile moved"
    );
    let path = dir.join("spin.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// CPU time (user + system) of a process so far, in clock ticks.
fn cpu_ticks(pid: u32) -> u64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    let after_name = &stat[stat.rfind(')').unwrap() + 2..];
    let fields: Vec<&str> = after_name.split(' ').collect();
    // Fields 14 and 15 of stat(5), counted from the state (field 3).
    fields[11].parse::<u64>().unwrap() + fields[12].parse::<u64>().unwrap()
}

#[test]
fn a_spinning_run_reports_its_spin_and_a_stopped_plant_leaves_nobody_spinning() {
    let test = TestRun::new("spin-set");
    let config = spinning_paper(test.dir.path(), 300);
    let mut supervisor = test.spawn_logged(
        &mut test.supervisor_of(&config, &["--duration", "3"]),
        "supervisor",
    );
    test.wait_for_processes(&CHILDREN, TIMEOUT);
    std::thread::sleep(Duration::from_millis(1000));
    let plant = test.process("plant").expect("plant running");
    let controller = test.process("controller").expect("controller running");
    // The plant stopped: no pose comes, and the controller spins one window at most, then
    // sleeps on the pose's event.
    send_signal(plant, libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(200));
    let before = cpu_ticks(controller);
    std::thread::sleep(Duration::from_millis(1500));
    let spent = cpu_ticks(controller) - before;
    send_signal(plant, libc::SIGCONT);
    // 1.5 s of spinning would be ~150 ticks of 10 ms.
    assert!(
        spent <= 5,
        "the controller used {spent} clock ticks of CPU while the plant was stopped"
    );
    // Thawed, the plant races through the ticks it owes with the robot braked, far behind the
    // reference: the run may end diverged (exit 0 all the same); what matters is the report.
    test.assert_supervisor_succeeds(&mut supervisor, TIMEOUT);
    let summary = test.summary();
    let ran = summary["ticks"].as_u64().unwrap() + summary["missing_ticks"].as_u64().unwrap();
    let spin = &summary["realtime"]["spin"];
    for process in ["controller", "plant"] {
        let report = &spin[process];
        assert_eq!(report["window_us"], 300.0, "{spin}");
        // The plant polls once per tick it ran; the controller once per pose it answered
        // (it takes the newest of a burst).
        let windows = report["windows"].as_u64().unwrap();
        let expected = if process == "plant" {
            ran..=ran
        } else {
            50..=ran
        };
        assert!(
            expected.contains(&windows),
            "{process}: {report} ({ran} ticks)"
        );
        assert_eq!(
            report["caught"].as_u64().unwrap() + report["missed"].as_u64().unwrap(),
            windows
        );
        assert_eq!(
            report["spin_us"]["count"].as_u64().unwrap(),
            windows,
            "{report}"
        );
        let cpu = report["cpu_percent"].as_f64().unwrap();
        assert!(cpu > 0.0 && cpu < 50.0, "{process}: {report}");
    }
    let knobs = &summary["realtime"]["processes"]["controller"]["wait"];
    assert_eq!(knobs["requested"], "spin:300us", "{knobs}");
    assert!(summary["machine"]["kernel"].is_string(), "{summary}");
    test.assert_left_nothing();
}

#[test]
fn a_spinning_controller_answers_a_pose_outside_its_window() {
    // The controller expects a pose every 4 ms; the harness sends one every 10 ms, so every
    // window but the first runs out before the pose comes: each is answered all the same.
    let test = TestRun::new("spin-late");
    let config = spinning_paper(test.dir.path(), 200);
    let mut controller = test.spawn_logged(
        binary("controller").arg(&config).args([
            "--run",
            &test.name,
            "--realtime",
            "--wall-period-ms",
            "4",
        ]),
        "controller",
    );
    common::wait_until(TIMEOUT, "the controller ready", || {
        test.log("controller").0.lines().any(|l| l == "ready")
    });
    let json = test.dir.path().join("latency.json");
    let harness = common::run_bounded(
        binary("latency")
            .arg(&config)
            .args(["--run", &test.name, "--ticks", "200", "--json"])
            .arg(&json),
        TIMEOUT,
    );
    assert!(
        harness.status.success(),
        "{}",
        common::text(&harness.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    // A controller that waited for a pose only inside its window would answer none of them.
    // Whether each answer beats its 10 ms deadline is timing (a loaded machine misses some),
    // so only most answers are asked to; the windows that ran out are counted below.
    let answered = report["round_trip_us"]["count"].as_u64().unwrap();
    assert!(answered >= 150, "{report}");
    let status = wait_bounded(&mut controller, TIMEOUT, "controller");
    assert!(status.success());
    let (stdout, _) = test.log("controller");
    let line = stdout
        .lines()
        .find_map(|l| l.strip_prefix("spin: "))
        .expect("the controller's spin report");
    let spin: serde_json::Value = serde_json::from_str(line).unwrap();
    // A window follows each step; all but the first pose's ran out before the pose came.
    let missed = spin["missed"].as_u64().unwrap();
    assert!(missed >= 190, "{spin}");
    assert!(test.processes().is_empty(), "{:?}", test.named_processes());
}
