//! `monitor --ros2` against real runs, read by real ROS 2 nodes (rclpy of Kilted over Fast DDS,
//! from PyPI, examples/ros2/mirror_listener.py): the mirror's node and topics are in the graph
//! with their standard types, and every Odometry, PoseStamped and TwistStamped a listener
//! receives is the run's own numbers for its tick, bit for bit (trace.csv, and run.mcap for the
//! controller's commands and the stamps), whether it listened from the start or joined mid-run;
//! a listener frozen for the whole run costs the run nothing; `ROS_DOMAIN_ID` keeps two runs
//! apart; a remote source (`--remote`) mirrors the same; `supervisor --ros2` starts the mirror
//! with the run; bad flags are refused at once.
#![cfg(feature = "ros2")]

mod common;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::Duration;

use common::{TestRun, binary, repo_file, ros2_python, wait_bounded};
use neuroadaptive::program::monitor::ros2::{TOPICS, node_name};
use neuroadaptive::run::mcap_read::read_run_logs;
use neuroadaptive::run::trace::{TraceRow, parse_row};
use serde_json::Value;

const RUN_LIMIT: Duration = Duration::from_secs(120);

/// A DDS domain of this test's own, so that tests running side by side never see each other.
fn domain_of(test: &TestRun, offset: u16) -> u16 {
    let hash = test
        .name
        .bytes()
        .fold(7u32, |h, b| h.wrapping_mul(31).wrapping_add(u32::from(b)));
    20 + (hash % 180) as u16 + offset
}

/// `monitor --ros2` on `domain` for this test's run, its output as `label.*`.
fn start_mirror(test: &TestRun, label: &str, domain: u16, extra: &[&str]) -> Child {
    test.spawn_logged(
        binary("monitor")
            .args(["--run", &test.name, "--wait", "60", "--ros2"])
            .args(extra)
            .env("ROS_DOMAIN_ID", domain.to_string()),
        label,
    )
}

/// An rclpy (Kilted) listener on `domain` of the mirror in `namespace`, writing what it got to
/// `label.json` in the test's folder.
fn start_listener(test: &TestRun, label: &str, domain: u16, namespace: &str) -> (Child, PathBuf) {
    start_listener_in(&ros2_python(), test, label, domain, namespace)
}

/// The same with the rclpy of `python`'s environment.
fn start_listener_in(
    python: &Path,
    test: &TestRun,
    label: &str,
    domain: u16,
    namespace: &str,
) -> (Child, PathBuf) {
    let out = test.dir.path().join(format!("{label}.json"));
    let child = test.spawn_logged(
        Command::new(python)
            .arg(repo_file("examples/ros2/mirror_listener.py"))
            .args(["--seconds", "90", "--namespace", namespace])
            .arg(&out)
            .env("ROS_DOMAIN_ID", domain.to_string()),
        label,
    );
    (child, out)
}

fn listened(test: &TestRun, mut listener: Child, out: &Path, label: &str) -> Value {
    let status = wait_bounded(&mut listener, RUN_LIMIT, label);
    assert!(
        status.success(),
        "{label}: {status:?} {:?}",
        test.log(label)
    );
    serde_json::from_str(&std::fs::read_to_string(out).expect("the listener's file"))
        .expect("the listener's JSON")
}

/// The run's numbers: trace.csv's rows by tick, and run.mcap's samples by their stamps.
struct RunRecord {
    rows: HashMap<u64, TraceRow>,
    pose_ticks: HashMap<u64, u64>,
    /// A stamp's ticks (the reference process sends a few under one stamp).
    reference_ticks: HashMap<u64, Vec<u64>>,
    applied_ticks: HashMap<u64, u64>,
    commands: HashMap<u64, (f64, f64)>,
}

impl RunRecord {
    fn of(test: &TestRun) -> RunRecord {
        let rows = test
            .read("trace.csv")
            .lines()
            .skip(1)
            .map(|line| {
                let row = parse_row(line).expect("a trace row");
                (row.tick, row)
            })
            .collect();
        let logs = read_run_logs(&test.out()).expect("run.mcap");
        RunRecord {
            rows,
            pose_ticks: logs.poses.iter().map(|p| (p.stamp_ns, p.tick)).collect(),
            reference_ticks: logs
                .references
                .iter()
                .fold(HashMap::new(), |mut by_stamp, r| {
                    by_stamp
                        .entry(r.stamp_ns)
                        .or_insert_with(Vec::new)
                        .push(r.tick);
                    by_stamp
                }),
            applied_ticks: logs.applied.iter().map(|a| (a.stamp_ns, a.tick)).collect(),
            commands: logs
                .commands
                .iter()
                .map(|c| (c.stamp_ns, (c.v, c.w)))
                .collect(),
        }
    }
}

fn f(value: &Value) -> f64 {
    value.as_f64().expect("a number")
}

fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits()
}

/// A message's stamp (sec, nanosec) back on the run's clock, by the mirror's offset.
fn run_stamp(message: &[Value], offset_ns: i64) -> u64 {
    let ns = message[0].as_i64().unwrap() * 1_000_000_000 + message[1].as_i64().unwrap();
    (ns - offset_ns) as u64
}

/// A planar pose (x, y, z, qx, qy, qz, qw) is exactly (x, y, θ) of the run.
fn is_pose(p: &[Value], x: f64, y: f64, theta: f64) -> bool {
    let half = theta / 2.0;
    same(f(&p[0]), x)
        && same(f(&p[1]), y)
        && f(&p[2]) == 0.0
        && (f(&p[3]), f(&p[4])) == (0.0, 0.0)
        && same(f(&p[5]), half.sin())
        && same(f(&p[6]), half.cos())
}

/// A unicycle twist (vx, vy, vz, wx, wy, wz) is exactly (v, w).
fn is_twist(t: &[Value], v: f64, w: f64) -> bool {
    same(f(&t[0]), v) && same(f(&t[5]), w) && [1, 2, 3, 4].iter().all(|&i| f(&t[i]) == 0.0)
}

/// Asserts that everything `got` received is the run's, for its tick; the ticks of its odometry.
fn assert_messages_are_the_runs(got: &Value, record: &RunRecord, label: &str) -> Vec<u64> {
    let messages = &got["messages"];
    let last_report = messages["/diagnostics"]
        .as_array()
        .and_then(|d| d.last())
        .unwrap_or_else(|| panic!("{label}: no /diagnostics"));
    let offset: i64 = last_report["values"]["stamp_offset_ns"]
        .as_str()
        .unwrap()
        .parse()
        .unwrap();
    let rows = |topic: &str| messages[topic].as_array().unwrap().clone();
    let mut odometry_ticks = Vec::new();
    for m in rows("odom") {
        let m = m.as_array().unwrap();
        let stamp = run_stamp(m, offset);
        let tick = record.pose_ticks[&stamp];
        let row = &record.rows[&tick];
        assert_eq!(
            (m[2].as_str(), m[3].as_str()),
            (Some("odom"), Some("base_link"))
        );
        assert!(
            is_pose(&m[4..11], row.pose.x, row.pose.y, row.pose.theta),
            "{label}: odom of tick {tick}: {m:?} against {row:?}"
        );
        assert!(
            is_twist(&m[11..17], row.command.v, row.command.w),
            "{label}: odom of tick {tick}: {m:?} against {row:?}"
        );
        assert_eq!(f(&m[17]), 0.0, "an exact pose: no covariance");
        odometry_ticks.push(tick);
    }
    for m in rows("reference/pose") {
        let m = m.as_array().unwrap();
        // The reference process sends a few ticks ahead at once, under one stamp: the message is
        // one of them.
        let ticks = &record.reference_ticks[&run_stamp(m, offset)];
        let is_one = ticks.iter().any(|tick| {
            record.rows.get(tick).is_none_or(|row| {
                let r = &row.reference.pose;
                is_pose(&m[3..10], r.x, r.y, r.theta)
            })
        });
        assert_eq!(m[2].as_str(), Some("odom"));
        assert!(
            is_one,
            "{label}: reference {m:?}, of one of the ticks {ticks:?}"
        );
    }
    for m in rows("command/applied") {
        let m = m.as_array().unwrap();
        let tick = record.applied_ticks[&run_stamp(m, offset)];
        let row = &record.rows[&tick];
        assert_eq!(m[2].as_str(), Some("base_link"));
        assert!(
            is_twist(&m[3..9], row.command.v, row.command.w),
            "{label}: applied {tick}"
        );
    }
    for m in rows("command/controller") {
        let m = m.as_array().unwrap();
        let (v, w) = record.commands[&run_stamp(m, offset)];
        assert!(is_twist(&m[3..9], v, w), "{label}: command {m:?}");
    }
    assert!(
        !rows("path/robot").is_empty() && !rows("path/reference").is_empty(),
        "{label}: the paths"
    );
    assert!(
        !odometry_ticks.is_empty() && odometry_ticks.windows(2).all(|w| w[0] < w[1]),
        "{label}: odometry, in order"
    );
    odometry_ticks
}

/// The final report: the run finished, with the run's own counts.
fn assert_final_report(got: &Value, test: &TestRun, planned: u64) {
    let report = got["messages"]["/diagnostics"]
        .as_array()
        .unwrap()
        .last()
        .unwrap();
    let summary = test.summary();
    assert_eq!(report["values"]["state"], "finished", "{report}");
    assert_eq!(report["values"]["tick"], (planned - 1).to_string());
    assert_eq!(report["values"]["ticks_planned"], planned.to_string());
    assert_eq!(
        report["values"]["deadline_misses"],
        summary["deadline_misses"].to_string(),
        "{report}"
    );
    assert_eq!(report["hardware_id"], test.name.as_str());
    // OK and "finished", or WARN for misses since the report before (timing: either may be).
    let message = report["message"].as_str().unwrap();
    match report["level"].as_u64() {
        Some(0) => assert_eq!(message, "finished", "{report}"),
        Some(1) => assert!(message.contains("deadline miss"), "{report}"),
        _ => panic!("neither OK nor WARN: {report}"),
    }
}

/// The mirror's node and every topic of [`TOPICS`] with its type, in `namespace`.
fn assert_graph(got: &Value, test: &TestRun, namespace: &str) {
    let nodes = got["graph"]["nodes"].as_array().expect("the graph's nodes");
    let run = neuroadaptive::process::bus::RunName::new(&test.name).unwrap();
    assert!(
        nodes.contains(&serde_json::json!([node_name(&run), namespace])),
        "{nodes:?}"
    );
    for topic in TOPICS {
        let name = match topic.name.starts_with('/') {
            true => topic.name.to_string(),
            false => format!("{}/{}", namespace.trim_end_matches('/'), topic.name),
        };
        assert_eq!(
            got["graph"]["topics"][&name],
            serde_json::json!([(topic.type_name)()]),
            "{name}: {}",
            got["graph"]["topics"]
        );
    }
}

#[test]
fn listeners_from_the_start_and_mid_run_get_the_runs_numbers_and_a_frozen_one_costs_nothing() {
    ros2_python();
    let test = TestRun::new("ros2");
    let domain = domain_of(&test, 0);
    let (first, first_out) = start_listener(&test, "first", domain, "/lab/r1");
    let (frozen, frozen_out) = start_listener(&test, "frozen", domain, "/lab/r1");
    let mut monitor = start_mirror(&test, "monitor", domain, &["--namespace", "/lab/r1"]);
    let mut supervisor = test.spawn_logged(&mut test.supervisor("8"), "supervisor");
    // The frozen listener: once it has the mirror's first report, stopped (its DDS threads
    // too) until the run is over.
    common::wait_until(
        Duration::from_secs(60),
        "the frozen listener's first report",
        || test.log("frozen").0.contains("first report"),
    );
    common::send_signal(frozen.id(), libc::SIGSTOP);
    std::thread::sleep(Duration::from_secs(1));
    let (second, second_out) = start_listener(&test, "second", domain, "/lab/r1");

    test.assert_supervisor_succeeds(&mut supervisor, RUN_LIMIT);
    let status = wait_bounded(&mut monitor, Duration::from_secs(30), "the mirror");
    let (out, err) = test.log("monitor");
    assert!(status.success(), "{status:?}\n{out}\n{err}");
    let run = neuroadaptive::process::bus::RunName::new(&test.name).unwrap();
    assert!(
        out.contains(&format!(
            "as node /lab/r1/{} on domain {domain}",
            node_name(&run)
        )),
        "{out}"
    );
    common::send_signal(frozen.id(), libc::SIGCONT);

    let planned = 800;
    let summary = test.assert_every_tick_logged_and_only_the_runs_commands_applied(planned);
    let record = RunRecord::of(&test);
    // The namespace holds the relative topics, as ROS resolves them.
    let got_first = listened(&test, first, &first_out, "first");
    let got_second = listened(&test, second, &second_out, "second");
    let got_frozen = listened(&test, frozen, &frozen_out, "frozen");
    assert_graph(&got_first, &test, "/lab/r1");
    let first_ticks = assert_messages_are_the_runs(&got_first, &record, "first");
    let second_ticks = assert_messages_are_the_runs(&got_second, &record, "second");
    assert_messages_are_the_runs(&got_frozen, &record, "frozen");
    assert_final_report(&got_first, &test, planned);
    assert_final_report(&got_second, &test, planned);
    // Best effort on one machine: most ticks arrive (a busy machine may drop some).
    for (label, ticks) in [("first", &first_ticks), ("second", &second_ticks)] {
        assert!(
            ticks.len() as u64 * 2 >= planned - ticks[0],
            "{label}: {} of ticks {}..={}",
            ticks.len(),
            ticks[0],
            ticks.last().unwrap()
        );
    }
    assert!(
        second_ticks[0] > first_ticks[0],
        "the second listener joined later: from tick {} (the first from {})",
        second_ticks[0],
        first_ticks[0]
    );
    eprintln!(
        "deadline misses with 3 ROS 2 listeners, one frozen: {}",
        summary["deadline_misses"]
    );
    test.assert_left_nothing();
}

/// A run of `test` for 3 s mirrored on `domain`: the supervisor and the mirror.
fn mirrored_run(test: &TestRun, domain: u16) -> (Child, Child) {
    let monitor = start_mirror(test, "monitor", domain, &[]);
    let supervisor = test.spawn_logged(&mut test.supervisor("3"), "supervisor");
    (supervisor, monitor)
}

#[test]
fn ros_domain_id_keeps_two_runs_apart() {
    ros2_python();
    let (a, b) = (TestRun::new("ros2-a"), TestRun::new("ros2-b"));
    let domain = domain_of(&a, 0);
    let (listener, listener_out) = start_listener(&a, "listener", domain, "/");
    let (mut supervisor_a, mut monitor_a) = mirrored_run(&a, domain);
    let (mut supervisor_b, mut monitor_b) = mirrored_run(&b, domain + 1);
    for (test, supervisor, monitor) in [
        (&a, &mut supervisor_a, &mut monitor_a),
        (&b, &mut supervisor_b, &mut monitor_b),
    ] {
        test.assert_supervisor_succeeds(supervisor, RUN_LIMIT);
        let status = wait_bounded(monitor, Duration::from_secs(30), "the mirror");
        assert!(status.success(), "{:?}", test.log("monitor"));
    }
    let got = listened(&a, listener, &listener_out, "listener");
    assert_graph(&got, &a, "/");
    let nodes = got["graph"]["nodes"].to_string();
    let run_b = neuroadaptive::process::bus::RunName::new(&b.name).unwrap();
    assert!(!nodes.contains(&node_name(&run_b)), "{nodes}");
    // Every message is run A's (a message of B's would find no stamp of A's).
    assert_messages_are_the_runs(&got, &RunRecord::of(&a), "listener");
    assert_final_report(&got, &a, 300);
    a.assert_left_nothing();
    b.assert_left_nothing();
}

#[test]
#[cfg(feature = "remote")]
fn a_remote_source_mirrors_the_same() {
    ros2_python();
    let test = TestRun::new("ros2-remote");
    let domain = domain_of(&test, 0);
    let endpoint = format!("tcp/127.0.0.1:{}", common::free_port());
    let (listener, listener_out) = start_listener(&test, "listener", domain, "/");
    let mut supervisor = test.spawn_logged(
        test.supervisor("4").args(["--remote", &endpoint]),
        "supervisor",
    );
    let mut side_b = common::side_b_monitor(&[
        "--run", &test.name, "--remote", &endpoint, "--wait", "60", "--ros2",
    ]);
    side_b.env("ROS_DOMAIN_ID", domain.to_string());
    let mut side_b = test.spawn_logged(&mut side_b, "side-b");
    test.assert_supervisor_succeeds(&mut supervisor, RUN_LIMIT);
    let status = wait_bounded(&mut side_b, Duration::from_secs(30), "side B");
    assert!(status.success(), "{status:?} {:?}", test.log("side-b"));
    test.assert_every_tick_logged_and_only_the_runs_commands_applied(400);
    let got = listened(&test, listener, &listener_out, "listener");
    assert_graph(&got, &test, "/");
    let ticks = assert_messages_are_the_runs(&got, &RunRecord::of(&test), "listener");
    assert!(ticks.len() > 50, "{} ticks mirrored", ticks.len());
    assert_final_report(&got, &test, 400);
    test.assert_left_nothing();
}

/// `supervisor --ros2 --ros2-namespace /sup`, read by an rclpy of `python`'s environment; with
/// `kill_controller`, the controller SIGKILLed 2 s in (the supervisor restarts it, and the
/// mirror's report counts it).
fn supervised_mirror_read_by(python: &Path, label: &str, kill_controller: bool) {
    let test = TestRun::new(label);
    let domain = domain_of(&test, 0);
    let (listener, listener_out) = start_listener_in(python, &test, "listener", domain, "/sup");
    let mut supervisor = test.spawn_logged(
        test.supervisor("4")
            .args(["--ros2", "--ros2-namespace", "/sup"])
            .env("ROS_DOMAIN_ID", domain.to_string()),
        "supervisor",
    );
    if kill_controller {
        test.wait_for_processes(&["controller"], Duration::from_secs(30));
        std::thread::sleep(Duration::from_secs(2));
        let controller = test.process("controller").expect("the controller");
        common::send_signal(controller, libc::SIGKILL);
    }
    test.assert_supervisor_succeeds(&mut supervisor, RUN_LIMIT);
    let (out, _) = test.log("supervisor");
    let run = neuroadaptive::process::bus::RunName::new(&test.name).unwrap();
    assert!(
        out.contains(&format!(
            "[mirror] monitor: mirroring into ROS 2 as node /sup/{} on domain {domain}",
            node_name(&run)
        )),
        "{out}"
    );
    let summary = test.assert_every_tick_logged_and_only_the_runs_commands_applied(400);
    let restarts = summary["restarts"].as_array().unwrap();
    let got = listened(&test, listener, &listener_out, "listener");
    let report = &got["messages"]["/diagnostics"]
        .as_array()
        .unwrap()
        .last()
        .unwrap()["values"];
    if kill_controller {
        assert_eq!(restarts.len(), 1, "{summary}");
        assert_eq!(restarts[0]["process"], "controller");
        assert_eq!(
            (&report["restarts"], &report["restarted"]),
            (&"1".into(), &"controller 1".into())
        );
    } else {
        assert!(restarts.is_empty(), "{summary}");
        assert_eq!(
            (&report["restarts"], &report["restarted"]),
            (&"0".into(), &"".into())
        );
    }
    assert_graph(&got, &test, "/sup");
    let ticks = assert_messages_are_the_runs(&got, &RunRecord::of(&test), "listener");
    assert!(
        ticks.len() as u64 * 2 >= 400 - ticks[0],
        "{} of ticks {}..",
        ticks.len(),
        ticks[0]
    );
    assert_final_report(&got, &test, 400);
    test.assert_left_nothing();
}

#[test]
fn supervisor_ros2_starts_the_mirror_with_the_run_and_it_reports_a_restart() {
    supervised_mirror_read_by(&ros2_python(), "ros2-supervised", true);
}

#[test]
fn a_jazzy_rclpy_reads_the_same() {
    supervised_mirror_read_by(&common::ros2_jazzy_python(), "ros2-jazzy", false);
}

#[test]
fn a_bad_domain_or_namespace_is_refused_before_any_run() {
    let refused = |domain: &str, namespace: &str| {
        common::run_bounded(
            binary("monitor")
                .args(["--run", "nobody-here", "--ros2", "--namespace", namespace])
                .env("ROS_DOMAIN_ID", domain),
            Duration::from_secs(20),
        )
    };
    common::assert_refusal(
        &refused("300", "/"),
        2,
        "ROS_DOMAIN_ID=300: not a ROS 2 domain (a whole number from 0 to 232)",
    );
    common::assert_refusal(
        &refused("3", "/9lab"),
        2,
        "--namespace /9lab: not a ROS 2 namespace",
    );
    // The supervisor checks both before anything of the run exists.
    let supervisor = |domain: &str, namespace: &str| {
        common::run_bounded(
            binary("supervisor")
                .args(["--run", "nobody-here", "--duration", "1", "--ros2"])
                .args(["--ros2-namespace", namespace])
                .env("ROS_DOMAIN_ID", domain),
            Duration::from_secs(20),
        )
    };
    common::assert_refusal(
        &supervisor("x", "/"),
        2,
        "ROS_DOMAIN_ID=x: not a ROS 2 domain",
    );
    common::assert_refusal(
        &supervisor("0", "a__b"),
        2,
        "--namespace a__b: not a ROS 2 namespace",
    );
}

#[test]
fn the_docs_table_is_the_mirrors_topics() {
    let docs = std::fs::read_to_string(repo_file("docs/ros2.md")).unwrap();
    for topic in TOPICS {
        let row = format!(
            "| `{}` | `{}` | {} | {} | {} | {} |",
            topic.name,
            (topic.type_name)(),
            topic.qos.describe(),
            topic.rate,
            topic.frame,
            topic.what
        );
        let row = row.replace(" |  |", " | |");
        assert!(docs.contains(&row), "docs/ros2.md lacks the row\n{row}");
    }
}
