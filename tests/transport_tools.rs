//! The transport's own tools work on a run: in a live run's folder, the upstream `iox2` command
//! line lists exactly that run's services, and `iox2 service details` explains each one with
//! the attributes the supervisor gave it. And a program of some other kind attached under a
//! run's prefix before the run (a tool waiting for it) does not stop the run from starting.

mod common;

use std::process::Stdio;
use std::time::Duration;

use common::{TestRun, assert_refusal, binary, iox2, run_bounded, text, wait_bounded, wait_until};
use neuroadaptive::process::bus::{self, RunName};

const TIMEOUT: Duration = Duration::from_secs(30);

/// `iox2 service ARGS` run in `dir`, its stdout parsed as JSON.
fn iox2_service(dir: &std::path::Path, args: &[&str]) -> serde_json::Value {
    let out = run_bounded(
        iox2()
            .args(["service", "--format", "JSON"])
            .args(args)
            .current_dir(dir),
        TIMEOUT,
    );
    assert!(
        out.status.success(),
        "iox2 service {args:?}: {}",
        text(&out.stderr)
    );
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("iox2 service {args:?}: {e}: {}", text(&out.stdout)))
}

#[test]
fn iox2_in_a_run_folder_lists_and_explains_that_runs_services() {
    // Installed (on a fresh machine) before the run starts, so the run is still going when it is
    // asked about its services.
    let _ = iox2();
    let test = TestRun::new("iox2");
    let mut supervisor = test.spawn_logged(
        &mut test.supervisor_of("configs/paper.toml", &["--seed", "7", "--duration", "20"]),
        "supervisor",
    );
    test.wait_for_processes(&["plant"], TIMEOUT);
    let folder = test.out();
    wait_until(TIMEOUT, "config/iceoryx2.toml written", || {
        folder.join(bus::TOOL_CONFIG_FILE).is_file()
    });

    let listed = iox2_service(&folder, &["list"]);
    let mut names: Vec<String> = listed
        .as_array()
        .expect("a list")
        .iter()
        .map(|entry| {
            let (pattern, name) = entry
                .as_object()
                .and_then(|o| o.iter().next())
                .expect("{pattern: name}");
            format!("{pattern} {}", name.as_str().expect("a name"))
        })
        .collect();
    names.sort();
    let mut expected = vec!["PublishSubscribe neuroadaptive/checkpoint".to_string()];
    for topic in [
        "applied",
        "command",
        "logger_progress",
        "pose",
        "reference",
        "reference_ahead",
        "run_state",
        "standby_command",
        "status",
    ] {
        expected.push(format!("Event neuroadaptive/{topic}"));
        expected.push(format!("PublishSubscribe neuroadaptive/{topic}"));
    }
    expected.sort();
    assert_eq!(names, expected, "only this run's services, all of them");
    // docs/inspecting.md says how many there are.
    let doc = std::fs::read_to_string(common::repo_file("docs/inspecting.md")).unwrap();
    let said = format!("this run's {} services", names.len());
    assert!(
        doc.contains(&said),
        "docs/inspecting.md should say `{said}`"
    );

    let details = iox2_service(
        &folder,
        &[
            "details",
            "--pattern",
            "PublishSubscribe",
            "neuroadaptive/pose",
        ],
    );
    let text_of = details.to_string();
    let attributes: std::collections::BTreeMap<String, String> = details["attributes"]
        .as_array()
        .unwrap_or_else(|| panic!("attributes in {text_of}"))
        .iter()
        .map(|a| {
            (
                a["key"].as_str().unwrap().to_string(),
                a["value"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    assert_eq!(
        attributes.keys().collect::<Vec<_>>(),
        [
            "about",
            "controller",
            "layout",
            "period",
            "run",
            "sample_type",
            "scenario",
            "seed"
        ]
    );
    assert!(
        attributes["about"].starts_with("pose q_k"),
        "{attributes:?}"
    );
    assert!(attributes["run"].starts_with(&test.name), "{attributes:?}");
    assert_eq!(attributes["scenario"], "configs/paper.toml");
    assert_eq!(attributes["seed"], "7");
    assert_eq!(attributes["period"], "0.01 s per tick, real time");
    assert!(attributes["controller"].starts_with("adaptive"));
    assert!(
        attributes["sample_type"].starts_with("neuroadaptive.Pose.v1: #[repr(C)] struct, 64 bytes"),
        "{attributes:?}"
    );
    assert!(attributes["layout"].contains("x f64 [m]"), "{attributes:?}");
    // The run's processes are the service's nodes.
    assert!(
        text_of.contains("\"plant\"") && text_of.contains("\"controller\""),
        "{text_of}"
    );
    let wake_up = iox2_service(
        &folder,
        &["details", "--pattern", "Event", "neuroadaptive/status"],
    );
    assert!(
        wake_up
            .to_string()
            .contains("wake-up for neuroadaptive/status"),
        "{wake_up}"
    );

    common::send_signal(supervisor.id(), libc::SIGINT);
    let status = wait_bounded(&mut supervisor, TIMEOUT, "the supervisor");
    assert_eq!(status.code(), Some(130), "{:?}", test.log("supervisor"));
    test.assert_left_nothing();
}

/// A lockstep run of the paper's scenario, `duration` s long, to its successful end; its stderr.
fn lockstep_run(test: &TestRun, duration: &str) -> String {
    let out = run_bounded(
        test.supervisor_of(
            "configs/paper.toml",
            &["--lockstep", "--duration", duration],
        )
        .stdout(Stdio::null()),
        TIMEOUT,
    );
    let stderr = text(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    stderr
}

#[test]
fn a_foreign_node_attached_early_does_not_make_the_run_look_running() {
    let test = TestRun::new("foreign");
    let run = RunName::new(&test.name).unwrap();
    // A program of some other kind (a script waiting for the run) attaches before the run.
    let waiting = bus::node(&run, "python-subscriber").expect("a node of the run's prefix");
    let stderr = lockstep_run(&test, "2");
    assert!(!stderr.contains("already running"), "{stderr}");
    let summary: serde_json::Value = serde_json::from_str(&test.read("summary.json")).unwrap();
    assert_eq!(summary["run_state"], "finished");
    assert_eq!(summary["ticks"], 200);
    // The foreign node is still there and untouched: the supervisor left its files to it.
    let names: Vec<String> = bus::alive_nodes(&run)
        .unwrap()
        .into_iter()
        .map(|(name, _)| name)
        .collect();
    assert_eq!(names, ["python-subscriber"]);
    drop(waiting);
    // With the run's own processes alive, a second supervisor is still refused.
    let plant = bus::node(&run, "plant").unwrap();
    let refused = run_bounded(
        binary("supervisor").args(["configs/paper.toml", "--run", &test.name]),
        TIMEOUT,
    );
    assert_refusal(&refused, 1, "is already running: plant (pid");
    drop(plant);
    bus::remove_run_files(&run).unwrap();
    test.assert_left_nothing();
}

#[test]
fn a_service_a_tool_created_first_is_warned_about_once() {
    let test = TestRun::new("early-svc");
    let run = RunName::new(&test.name).unwrap();
    // A tool waiting for the run opens the pose topic first: its samples and its events.
    let node = bus::node(&run, "early-tool").expect("a node of the run's prefix");
    let poses = bus::Subscriber::open_polled(&node, &bus::POSE).expect("the pose topic");
    let stderr = lockstep_run(&test, "1");
    let warning = format!(
        "service {} was created before the run by another program",
        bus::POSE.name
    );
    assert_eq!(stderr.matches(&warning).count(), 1, "{stderr}");
    assert_eq!(
        stderr.matches("was created before the run").count(),
        1,
        "{stderr}"
    );
    drop((poses, node));
    let _ = bus::cleanup_dead_nodes(&run);
    let _ = bus::remove_run_files(&run);
    test.assert_left_nothing();
}
