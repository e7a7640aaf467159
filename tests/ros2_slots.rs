//! The loop's slots filled through ROS 2, against real rclpy nodes (Kilted over Fast DDS, from
//! PyPI, examples/ros2/): the nominal law as a ROS 2 node in the controller slot
//! (`[ros2.controller]`, configs/nominal-ros2.toml) gives, in lockstep, the trace of `sim` (and so
//! of the Python controller in the iceoryx2 slot) bit for bit; NaN, stale, unknown-stamp,
//! undecodable and repeated answers of the node, and any answer of another node, are refused,
//! counted by why, and never applied; it drives a run in real time; answers that come after
//! their tick are counted late and never applied. The adaptive controller drives the rclpy
//! robot (`[ros2.robot]`, configs/paper-ros2-robot.toml) through a run, bounded, and stops it at
//! the end; a robot whose odometry goes silent or comes late has those ticks flagged, not
//! answered, held then braked.
#![cfg(feature = "ros2")]

mod common;

use std::path::PathBuf;
use std::process::{Child, Command};
use std::time::Duration;

use common::{TestRun, repo_file, ros2_python, sim_trace, wait_bounded};
use neuroadaptive::paper::flags;
use neuroadaptive::run::trace::{CommandSource, TraceRow, parse_row};
use serde_json::Value;

const CONTROLLER_CONFIG: &str = "configs/nominal-ros2.toml";
const ROBOT_CONFIG: &str = "configs/paper-ros2-robot.toml";
const RUN_LIMIT: Duration = Duration::from_secs(180);

/// A DDS domain of this test's own, so that tests running side by side never see each other
/// (nor the mirror's tests, which start at 20).
fn domain_of(test: &TestRun) -> u16 {
    let hash = test
        .name
        .bytes()
        .fold(7u32, |h, b| h.wrapping_mul(31).wrapping_add(u32::from(b)));
    (hash % 230) as u16
}

/// An rclpy node of examples/ros2/ on `domain`, its report to `label.json`, logged as `label.*`.
fn start_node(
    test: &TestRun,
    label: &str,
    domain: u16,
    script: &str,
    args: &[&str],
) -> (Child, PathBuf) {
    let report = test.dir.path().join(format!("{label}.json"));
    let child = test.spawn_logged(
        Command::new(ros2_python())
            .arg(repo_file(&format!("examples/ros2/{script}")))
            .args(args)
            .arg("--report")
            .arg(&report)
            .args(["--idle-end", "3", "--seconds", "170"])
            .env("ROS_DOMAIN_ID", domain.to_string()),
        label,
    );
    (child, report)
}

/// Waits for the node to end (it does, a few seconds after the run stops talking to it) and
/// reads its report.
fn report_of(test: &TestRun, mut node: Child, report: &PathBuf, label: &str) -> Value {
    let status = wait_bounded(&mut node, RUN_LIMIT, label);
    assert!(
        status.success(),
        "{label}: {status:?} {:?}",
        test.log(label)
    );
    serde_json::from_str(&std::fs::read_to_string(report).expect("the node's report"))
        .expect("the node's report is JSON")
}

/// Runs the supervisor of `config` with `flags` on `domain` to its end; asserts it succeeded
/// and returns its stderr (where the slot's and the plant's last words are).
fn run_set(test: &TestRun, config: &str, domain: u16, flags: &[&str]) -> String {
    let mut supervisor = test.spawn_logged(
        test.supervisor_of(config, flags)
            .env("ROS_DOMAIN_ID", domain.to_string()),
        "supervisor",
    );
    test.assert_supervisor_succeeds(&mut supervisor, RUN_LIMIT);
    test.log("supervisor").1
}

/// The number before `what` in the slot's line "controller: ROS 2 answers: N applied; refused:
/// N late, ...".
fn answers(stderr: &str, what: &str) -> u64 {
    let line = stderr
        .lines()
        .find(|l| l.starts_with("controller: ROS 2 answers:"))
        .unwrap_or_else(|| panic!("no answers line in {stderr}"));
    let at = line
        .find(&format!(" {what}"))
        .unwrap_or_else(|| panic!("no `{what}` in {line}"));
    let number = line[..at].rsplit([' ', ':']).next().unwrap();
    number
        .parse()
        .unwrap_or_else(|_| panic!("`{what}` in {line}"))
}

fn count(report: &Value, path: &[&str]) -> u64 {
    path.iter()
        .fold(report, |v, key| &v[key])
        .as_u64()
        .unwrap_or_else(|| panic!("{path:?} in {report}"))
}

fn rows(test: &TestRun) -> Vec<TraceRow> {
    test.read("trace.csv")
        .lines()
        .skip(1)
        .map(|line| parse_row(line).expect("a trace row"))
        .collect()
}

#[test]
fn lockstep_with_an_rclpy_controller_equals_sim_bit_for_bit() {
    let test = TestRun::new("ros2-slot-lockstep");
    let domain = domain_of(&test);
    let (node, report) = start_controller_node(&test, domain, &[]);
    let stderr = run_set(
        &test,
        CONTROLLER_CONFIG,
        domain,
        &["--lockstep", "--seed", "3"],
    );
    assert_eq!(
        test.read("trace.csv"),
        sim_trace("configs/nominal.toml", "3"),
        "the ROS 2 controller's lockstep trace differs from sim's"
    );
    let summary = test.summary();
    assert_eq!(summary["run_state"], "diverged", "{summary}");
    assert_eq!(summary["missing_ticks"], 0);
    let ticks = summary["ticks"].as_u64().unwrap();
    // Every tick asked was answered once, by the node, and applied.
    assert_eq!(answers(&stderr, "applied"), ticks, "{stderr}");
    assert_eq!(answers(&stderr, "ticks unanswered"), 0, "{stderr}");
    let node = report_of(&test, node, &report, "node");
    assert_eq!(count(&node, &["answered"]), ticks);
    test.assert_left_nothing();
}

#[test]
fn answers_not_the_controllers_for_the_open_tick_are_refused_counted_and_never_applied() {
    let test = TestRun::new("ros2-slot-refusals");
    let domain = domain_of(&test);
    // Every 10th tick the node also sends, before its answer, one with NaN, one under a stamp
    // no tick has, one for a tick 3 back, undecodable bytes; and after it, a repeat.
    let (node, node_report) = start_controller_node(&test, domain, &["--misbehave", "10"]);
    // Another node answers every tick after the first 50, under the right stamp.
    let (rogue, rogue_report) = start_node(
        &test,
        "rogue",
        domain,
        "rogue_answers.py",
        &["--namespace", "/neuroadaptive/controller", "--after", "50"],
    );
    let stderr = run_set(
        &test,
        CONTROLLER_CONFIG,
        domain,
        &["--lockstep", "--seed", "3"],
    );
    assert_eq!(
        test.read("trace.csv"),
        sim_trace("configs/nominal.toml", "3"),
        "an answer that is not the controller's for the open tick reached the plant"
    );
    let node = report_of(&test, node, &node_report, "node");
    let rogue = report_of(&test, rogue, &rogue_report, "rogue");
    let sent = |kind| count(&node, &["misbehaved", kind]);
    assert!(sent("nan") > 100, "{node}");
    // The last tick's misbehaviour may come after the slot has stopped reading.
    let about = |refused: u64, sent: u64, what: &str| {
        assert!(
            refused <= sent && refused + 2 >= sent,
            "{what}: {refused} refused of {sent} sent\n{stderr}"
        );
    };
    about(answers(&stderr, "non-finite"), sent("nan"), "non-finite");
    about(
        answers(&stderr, "unknown stamp"),
        sent("unknown_stamp"),
        "unknown stamp",
    );
    about(
        answers(&stderr, "undecodable"),
        sent("garbage"),
        "undecodable",
    );
    about(
        answers(&stderr, "stale"),
        sent("stale") + sent("repeated"),
        "stale and repeated",
    );
    let foreign = count(&rogue, &["sent"]);
    assert!(foreign > 1000, "{rogue}");
    about(answers(&stderr, "foreign"), foreign, "foreign");
    assert_eq!(answers(&stderr, "late"), 0, "{stderr}");
    assert_eq!(
        test.summary()["command_sources"]["controller"],
        test.summary()["ticks"]
    );
    test.assert_left_nothing();
}

#[test]
fn the_rclpy_controller_drives_a_run_in_real_time() {
    let test = TestRun::new("ros2-slot-realtime");
    let domain = domain_of(&test);
    let (node, report) = start_controller_node(&test, domain, &[]);
    let stderr = run_set(&test, CONTROLLER_CONFIG, domain, &["--duration", "3"]);
    // Every tick has its row, and every command applied is one the slot sent for that very
    // tick (or the plant's hold on a late one).
    let summary = test.assert_every_tick_logged_and_only_the_runs_commands_applied(300);
    assert_eq!(summary["mode"], "realtime");
    let node = report_of(&test, node, &report, "node");
    let applied = answers(&stderr, "applied");
    assert!(
        applied > 150 && applied <= count(&node, &["answered"]),
        "{stderr}"
    );
    // The status's compute time is the DDS round trip, one per tick answered.
    assert_eq!(
        summary["controller_compute_us"]["count"].as_u64().unwrap(),
        applied,
        "{summary}"
    );
    test.assert_left_nothing();
}

#[test]
fn answers_that_come_after_their_tick_are_counted_late_and_never_applied() {
    let test = TestRun::new("ros2-slot-late");
    let domain = domain_of(&test);
    // 15 ms after each question, at a 10 ms tick: every answer comes after the next pose.
    let (node, report) = start_controller_node(&test, domain, &["--answer-delay-ms", "15"]);
    let stderr = run_set(&test, CONTROLLER_CONFIG, domain, &["--duration", "2"]);
    let node = report_of(&test, node, &report, "node");
    assert!(count(&node, &["answered"]) > 20, "{node}");
    let late = answers(&stderr, "late");
    assert!(late > 20, "{stderr}");
    assert_eq!(answers(&stderr, "applied"), 0, "{stderr}");
    let summary = test.summary();
    assert_eq!(summary["run_state"], "finished", "{summary}");
    assert_eq!(summary["deadline_misses"], summary["ticks"], "{summary}");
    for row in rows(&test) {
        assert_ne!(
            row.command_source,
            CommandSource::Controller,
            "tick {}",
            row.tick
        );
        assert_ne!(row.flags & flags::COMMAND_LATE, 0, "tick {}", row.tick);
    }
    test.assert_left_nothing();
}

#[test]
fn a_standby_takes_the_ticks_a_late_ros2_node_leaves() {
    let test = TestRun::new("ros2-slot-standby");
    let domain = domain_of(&test);
    // The same scenario with a standby running the project's own nominal law.
    let scenario = std::fs::read_to_string(repo_file(CONTROLLER_CONFIG)).unwrap()
        + "\n[supervision.standby]\nlaw = \"nominal\"\n";
    let config = test.dir.path().join("with-standby.toml");
    std::fs::write(&config, scenario).unwrap();
    let (node, report) = start_controller_node(&test, domain, &["--answer-delay-ms", "15"]);
    let stderr = run_set(
        &test,
        config.to_str().unwrap(),
        domain,
        &["--duration", "2"],
    );
    assert!(answers(&stderr, "late") > 20, "{stderr}");
    let summary = test.summary();
    assert_eq!(summary["run_state"], "finished", "{summary}");
    // Every answer of the node is late: the standby's command is what the plant applied.
    let sources = &summary["command_sources"];
    assert_eq!(sources["controller"], 0, "{summary}");
    assert!(sources["standby"].as_u64().unwrap() > 150, "{summary}");
    report_of(&test, node, &report, "node");
    test.assert_left_nothing();
}

/// The rclpy nominal controller node on `domain`, with `extra` flags, as `node.*`.
fn start_controller_node(test: &TestRun, domain: u16, extra: &[&str]) -> (Child, PathBuf) {
    let mut args = vec![CONTROLLER_CONFIG];
    args.extend_from_slice(extra);
    start_node(test, "node", domain, "nominal_controller_node.py", &args)
}

/// The rclpy robot on `domain`, with `extra` flags.
fn start_robot(test: &TestRun, domain: u16, extra: &[&str]) -> (Child, PathBuf) {
    let mut args = vec![ROBOT_CONFIG];
    args.extend_from_slice(extra);
    start_node(test, "robot", domain, "unicycle_robot.py", &args)
}

#[test]
fn the_adaptive_controller_drives_the_rclpy_robot_bounded_and_stops_it_at_the_end() {
    let test = TestRun::new("ros2-robot");
    let domain = domain_of(&test);
    let (robot, report) = start_robot(&test, domain, &[]);
    let stderr = run_set(&test, ROBOT_CONFIG, domain, &["--duration", "6"]);
    let summary = test.summary();
    assert_eq!(summary["run_state"], "finished", "{summary}\n{stderr}");
    assert_eq!(
        (summary["ticks"].as_u64(), summary["missing_ticks"].as_u64()),
        (Some(600), Some(0))
    );
    assert_eq!(summary["bounded"], true, "{summary}");
    let robot = report_of(&test, robot, &report, "robot");
    // The robot got every command the controller gave on time (a hold sends nothing: a robot
    // goes on with its last command), and was told to stop when the run ended.
    let answered = summary["command_sources"]["controller"].as_u64().unwrap();
    assert!(answered > 300, "{summary}");
    assert!(count(&robot, &["cmd_vel_received"]) > answered, "{robot}");
    assert_eq!(
        robot["last_cmd_vel"],
        serde_json::json!([0.0, 0.0]),
        "{robot}"
    );
    // The trace's poses are the robot's: its last one is where the robot ended, to the bit
    // of the odometry it published (the stop moved it no more).
    let last = rows(&test).pop().unwrap();
    let end = &robot["final_pose"];
    let distance =
        (last.pose.x - end[0].as_f64().unwrap()).hypot(last.pose.y - end[1].as_f64().unwrap());
    assert!(
        distance < 0.05,
        "trace ends at {:?}, the robot at {end}",
        last.pose
    );
    assert!(stderr.contains("plant: ROS 2 robot:"), "{stderr}");
    test.assert_left_nothing();
}

#[test]
fn a_robot_gone_silent_has_its_ticks_flagged_unanswered_held_then_braked() {
    let test = TestRun::new("ros2-robot-silent");
    let domain = domain_of(&test);
    // No odometry from 2 s after the first command, for 1 s; then it comes again.
    let (robot, report) = start_robot(&test, domain, &["--silent-after", "2", "--silent-for", "1"]);
    run_set(&test, ROBOT_CONFIG, domain, &["--duration", "5"]);
    let rows = rows(&test);
    assert_eq!(rows.len(), 500);
    let stale: Vec<&TraceRow> = rows
        .iter()
        .filter(|r| r.flags & flags::ODOMETRY_STALE != 0)
        .collect();
    // About 95 ticks (1 s less the 50 ms the odometry stays fresh).
    assert!(stale.len() > 50, "{} stale ticks", stale.len());
    for row in &stale {
        assert_ne!(row.flags & flags::CONTROLLER_SILENT, 0, "tick {}", row.tick);
        assert!(
            matches!(
                row.command_source,
                CommandSource::Held | CommandSource::Braked
            ),
            "tick {}: {:?}",
            row.tick,
            row.command_source
        );
    }
    assert!(
        stale
            .iter()
            .any(|r| r.command_source == CommandSource::Braked),
        "a second of silence outlasts the hold"
    );
    // Tracked again after it (it ends about tick 300).
    assert!(
        rows[350..]
            .iter()
            .any(|r| r.command_source == CommandSource::Controller),
        "never answered again after the silence"
    );
    let summary = test.summary();
    assert_eq!(summary["run_state"], "finished", "{summary}");
    assert_eq!(
        summary["flag_counts"]["odometry_stale"].as_u64(),
        Some(stale.len() as u64)
    );
    report_of(&test, robot, &report, "robot");
    test.assert_left_nothing();
}

#[test]
fn a_robot_whose_odometry_comes_late_is_never_answered_and_never_moved() {
    let test = TestRun::new("ros2-robot-late");
    let domain = domain_of(&test);
    // Each odometry 100 ms after its measurement, against a timeout of 50 ms.
    let (robot, report) = start_robot(&test, domain, &["--odom-delay-ms", "100"]);
    let stderr = run_set(&test, ROBOT_CONFIG, domain, &["--duration", "2"]);
    assert!(stderr.contains("s old by its stamp"), "{stderr}");
    let rows = rows(&test);
    assert_eq!(rows.len(), 200);
    for row in &rows {
        assert_ne!(row.flags & flags::ODOMETRY_STALE, 0, "tick {}", row.tick);
        assert_eq!(
            (row.command.v, row.command.w),
            (0.0, 0.0),
            "tick {}",
            row.tick
        );
    }
    let robot = report_of(&test, robot, &report, "robot");
    assert_eq!(robot["max_abs_v"], 0.0, "{robot}");
    test.assert_left_nothing();
}

#[test]
fn a_slot_with_no_node_gives_up_naming_where_it_looked() {
    let test = TestRun::new("ros2-slot-absent");
    let domain = domain_of(&test);
    let dir = test.dir.path();
    let scenario = std::fs::read_to_string(repo_file(CONTROLLER_CONFIG))
        .unwrap()
        .replace("wait_s = 30.0", "wait_s = 1.0");
    let config = dir.join("no-node.toml");
    std::fs::write(&config, scenario).unwrap();
    let out = common::run_bounded(
        test.supervisor_of(&config, &["--duration", "1"])
            .env("ROS_DOMAIN_ID", domain.to_string()),
        RUN_LIMIT,
    );
    assert!(!out.status.success());
    let stderr = common::text(&out.stderr);
    assert!(
        stderr.contains(&format!(
            "no ROS 2 controller node in /neuroadaptive/controller on ROS 2 domain {domain} within 1 s"
        )),
        "{stderr}"
    );
    test.assert_left_nothing();
}
