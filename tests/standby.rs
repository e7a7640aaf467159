//! The standby controller, through the real process set: the controller frozen (SIGSTOP) for 2 s
//! mid-run, with `configs/paper-standby.toml` the plant applies the standby's command on each of
//! those ticks and goes back to the controller when it answers again; without a standby it holds
//! and then brakes, as before (and the run may diverge when the controller comes back). And a chaos soak of a minute (`supervisor --chaos`) that kills and
//! freezes the controller, the standby, the logger and the bridge while monitors come and go and
//! bursts of load hit the machine.

mod common;

use std::path::Path;
use std::time::Duration;

use common::{TestRun, free_port, freeze, repo_file, wait_bounded};

const START_TIMEOUT: Duration = Duration::from_secs(20);
const RUN_TIMEOUT: Duration = Duration::from_secs(90);
const COMMAND_LATE: u64 = 1 << 9;
const STANDBY_COMMAND: u64 = 1 << 13;
/// `command_source` of trace.csv.
const FROM_CONTROLLER: u64 = 0;
const FROM_STANDBY: u64 = 1;

/// PID of the run's controller, or of its standby (`--standby`): both are `controller` programs.
fn controller_pid(test: &TestRun, standby: bool) -> Option<u32> {
    test.named_processes()
        .into_iter()
        .filter(|(_, program)| program == "controller")
        .map(|(pid, _)| pid)
        .find(|pid| {
            let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
            cmdline.split(|b| *b == 0).any(|a| a == b"--standby") == standby
        })
}

/// (tick, flags, command_source) of every row of trace.csv.
fn trace_rows(test: &TestRun) -> Vec<(u64, u64, u64)> {
    let trace = test.read("trace.csv");
    let mut lines = trace.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let column = |name| header.iter().position(|c| *c == name).unwrap();
    let (flags, source) = (column("flags"), column("command_source"));
    lines
        .map(|line| {
            let cells: Vec<&str> = line.split(',').collect();
            (
                cells[0].parse().unwrap(),
                cells[flags].parse().unwrap(),
                cells[source].parse().unwrap(),
            )
        })
        .collect()
}

/// An 8 s real-time run of `config` whose controller is frozen 3 s in, for 2 s.
fn run_with_the_controller_frozen(test: &TestRun, config: &str, with_standby: bool) {
    let mut supervisor = test.spawn_logged(
        &mut test.supervisor_of(repo_file(config), &["--duration", "8"]),
        "supervisor",
    );
    common::wait_until(START_TIMEOUT, "the set running", || {
        test.process("plant").is_some() && controller_pid(test, with_standby).is_some()
    });
    std::thread::sleep(Duration::from_secs(3));
    let controller = controller_pid(test, false).expect("the controller runs");
    freeze(controller, Duration::from_secs(2));
    test.assert_supervisor_succeeds(&mut supervisor, RUN_TIMEOUT);
}

#[test]
fn a_frozen_controller_is_replaced_by_the_standby_and_taken_back() {
    // What this tests is timing: that the standby answers every tick of the freeze in time
    // (no braking, one switch each way). So the run has the machine to itself, no other test's
    // run beside it, and paper-standby.toml's real-time profile.
    let test = TestRun::alone("standby-freeze");
    run_with_the_controller_frozen(&test, "configs/paper-standby.toml", true);
    let summary = test.summary();
    assert_eq!(summary["run_state"], "finished", "{summary}");
    assert_eq!(summary["bounded"], true, "{summary}");
    assert_eq!(summary["ticks"], 800, "every tick a row: {summary}");
    assert_eq!(summary["flag_counts"]["braking"], 0, "{summary}");
    let standby = &summary["standby"];
    let standby_ticks = standby["ticks"].as_u64().unwrap();
    assert!(
        standby_ticks >= 100,
        "a 2 s freeze is about 200 ticks: {standby}"
    );
    assert_eq!(summary["flag_counts"]["standby_command"], standby_ticks);
    // The plant held a command only when the standby was late too: rarely if ever.
    let held = summary["flag_counts"]["command_held"].as_u64().unwrap();
    assert!(
        held * 20 <= standby_ticks,
        "{held} held of {standby_ticks}: {summary}"
    );
    // One switch to the standby, one back, both listed with their jumps.
    let switches: Vec<(&str, u64)> = standby["switches"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| (s["to"].as_str().unwrap(), s["tick"].as_u64().unwrap()))
        .collect();
    assert_eq!(switches.len(), 2, "{standby}");
    assert_eq!((switches[0].0, switches[1].0), ("standby", "controller"));
    assert!(standby["max_jump_v"].as_f64().unwrap().is_finite());
    // The trace says so tick by tick: the standby's rows are late commands, flagged, between
    // the two switches; the controller's before and after.
    let rows = trace_rows(&test);
    let (to_standby, back) = (switches[0].1, switches[1].1);
    for &(tick, flags, source) in &rows {
        match source {
            FROM_STANDBY => {
                assert_eq!(
                    flags & (COMMAND_LATE | STANDBY_COMMAND),
                    COMMAND_LATE | STANDBY_COMMAND
                );
                assert!((to_standby..back).contains(&tick), "tick {tick}");
            }
            FROM_CONTROLLER => {
                assert_eq!(flags & STANDBY_COMMAND, 0, "tick {tick}");
            }
            _ => assert!((to_standby..back).contains(&tick), "held at {tick}"),
        }
    }
    assert!(
        rows.iter()
            .filter(|r| r.0 >= back)
            .all(|r| r.2 == FROM_CONTROLLER)
    );
    assert_standby_rows_are_the_logged_standby_commands(&test, standby_ticks);
    // Back from the freeze, the controller learnt from the ticks the standby served before it
    // answered (`[controller.catch_up]`): its first row is flagged, and `sim replay` repeats
    // that catch-up bit for bit.
    let caught_up = u64::from(neuroadaptive::paper::flags::CAUGHT_UP);
    let first_back = rows
        .iter()
        .find(|r| r.0 == back)
        .expect("the switch back's row");
    assert_ne!(first_back.1 & caught_up, 0, "{first_back:?}");
    assert_eq!(summary["flag_counts"]["caught_up"], 1, "{summary}");
    let replayed = neuroadaptive::run::replay::replay(&test.out()).expect("replayable");
    assert_eq!(replayed.first_difference, None);
    assert_eq!(replayed.replayed, replayed.answered);
    test.assert_left_nothing();
}

/// run.mcap's `/standby_command` holds the standby's commands, one per tick it answered, and
/// each row the standby's command was applied on has exactly that command.
fn assert_standby_rows_are_the_logged_standby_commands(test: &TestRun, standby_ticks: u64) {
    let logged = neuroadaptive::run::mcap_read::read_run_logs(&test.out()).expect("run.mcap");
    let by_tick: std::collections::BTreeMap<u64, (f64, f64)> = logged
        .standby_commands
        .iter()
        .map(|c| (c.tick, (c.v, c.w)))
        .collect();
    assert_eq!(by_tick.len(), logged.standby_commands.len(), "one per tick");
    // The standby answers every tick of the run, not only those it was applied on.
    assert!(by_tick.len() >= 700, "{} standby commands", by_tick.len());
    let summary = test.summary();
    assert_eq!(
        summary["samples_received"]["standby_command"],
        logged.standby_commands.len() as u64
    );
    let trace = test.read("trace.csv");
    let mut applied_from_standby = 0;
    for line in trace.lines().skip(1) {
        let cells: Vec<&str> = line.split(',').collect();
        if cells[18].parse::<u64>().unwrap() != FROM_STANDBY {
            continue;
        }
        let tick: u64 = cells[0].parse().unwrap();
        let (v, w): (f64, f64) = (cells[13].parse().unwrap(), cells[14].parse().unwrap());
        assert_eq!(by_tick.get(&tick), Some(&(v, w)), "tick {tick}");
        applied_from_standby += 1;
    }
    assert_eq!(applied_from_standby, standby_ticks);
}

#[test]
fn without_a_standby_a_frozen_controller_is_held_then_braked() {
    let test = TestRun::new("no-standby-freeze");
    run_with_the_controller_frozen(&test, "configs/paper.toml", false);
    let summary = test.summary();
    // Held 5 ticks, then braked for the rest of the freeze. (The robot, stopped while the
    // reference went on, is far off when the controller comes back: without
    // `[controller.limits]` the run may diverge there, docs/stalls.md.)
    assert!(
        ["finished", "diverged"].contains(&summary["run_state"].as_str().unwrap()),
        "{summary}"
    );
    assert!(
        summary["flag_counts"]["braking"].as_u64().unwrap() > 100,
        "{summary}"
    );
    assert_eq!(summary["flag_counts"]["standby_command"], 0);
    assert!(
        summary.get("standby").is_none(),
        "no standby, no section: {summary}"
    );
    let rows = trace_rows(&test);
    assert!(rows.iter().all(|r| r.2 != FROM_STANDBY));
    assert!(rows.iter().any(|r| r.2 == 3), "braked rows");
}

#[test]
fn a_minute_of_chaos_keeps_the_runs_invariants() {
    let test = TestRun::new("chaos");
    let port = free_port();
    let remote = format!("tcp/127.0.0.1:{port}");
    let mut supervisor = test.spawn_logged(
        &mut test.supervisor_of(
            repo_file("configs/chaos.toml"),
            &["--duration", "60", "--chaos", "11", "--remote", &remote],
        ),
        "supervisor",
    );
    let status = wait_bounded(&mut supervisor, Duration::from_secs(150), "supervisor");
    let (stdout, stderr) = test.log("supervisor");
    let report: serde_json::Value = serde_json::from_str(&test.read("chaos.json")).unwrap();
    let checks = report["checks"].as_array().unwrap();
    assert_eq!(checks.len(), 6, "{report}");
    assert_eq!(
        status.success(),
        report["all_held"] == true,
        "{stdout}\n{stderr}"
    );
    // Faults went to the processes of the loop and to monitors, and were answered.
    let counts = &report["fault_counts"];
    let faults = report["faults"].as_array().unwrap().len();
    assert!(faults >= 10, "a fault every 2-5 s for a minute: {counts}");
    assert!(counts.as_object().unwrap().len() >= 3, "{counts}");
    // Seed 11 loads the machine too: each burst is listed with what it was, and it ended.
    let bursts: Vec<&serde_json::Value> = report["faults"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| f["target"] == "machine")
        .collect();
    assert!(!bursts.is_empty(), "{counts}");
    for burst in &bursts {
        let kind = &burst["kind"];
        let ms = kind["cpu_load"]["ms"]
            .as_u64()
            .or(kind["memory_pressure"]["ms"].as_u64())
            .unwrap_or_else(|| panic!("a burst of load: {burst}"));
        assert!((50..=300).contains(&ms), "{burst}");
        assert!(burst["back_at_tick"].as_u64().unwrap() >= burst["tick"].as_u64().unwrap());
        assert!(stderr.contains(&format!("chaos: machine at tick {}: ", burst["tick"])));
    }
    // One invariant depends on the machine's timing (both controllers late on the same tick
    // when the machine stalls them all, as a test suite running beside can): there, what
    // matters is that it is rare. The others hold whatever the load: every tick has its row,
    // the logger's kills included.
    let ticks = report["ticks_run"].as_u64().unwrap();
    assert_eq!(report["rows_lost"], 0, "{}", report["rows_lost_ranges"]);
    for check in checks {
        let name = check["name"].as_str().unwrap();
        let rare = |field: &str| report[field].as_u64().unwrap() * 100 <= ticks;
        if name.starts_with("no deadline missed") {
            assert!(rare("ticks_held_while_standby_up"), "{check}");
        } else {
            assert_eq!(check["held"], true, "{check}\n{stdout}\n{stderr}");
        }
    }
    assert!(
        stdout.contains("chaos: held: the robot bounded"),
        "{stdout}"
    );
    let restarted: Vec<&str> = report["faults"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| f["kind"] == "kill")
        .map(|f| f["target"].as_str().unwrap())
        .collect();
    let summary = test.summary();
    assert_eq!(
        summary["restarts"].as_array().map_or(0, Vec::len),
        restarted.len(),
        "every kill restarted: {summary}"
    );
    // A restarted controller or standby says, under its own name, which checkpoint it took.
    for role in ["controller", "standby"] {
        let resumed = summary["restarts"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| r["process"] == role && r["checkpoint_tick"].is_u64())
            .count();
        let said = stderr
            .lines()
            .filter(|l| l.starts_with(&format!("{role}: resumed from the checkpoint of tick ")))
            .count();
        // (A restarted process killed again at once may not have said it yet.)
        assert!(
            said <= resumed && (resumed == 0 || said > 0),
            "{role}: {said} said, {resumed} resumed: {stderr}"
        );
    }
    test.assert_left_nothing();
    assert!(Path::new(&test.out()).join("chaos.json").is_file());
}
