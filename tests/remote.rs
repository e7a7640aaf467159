//! Remote monitors over Zenoh, two machines on one host: the run on side A (this namespace), the
//! remote monitor on side B in a mount namespace of its own with a private /dev/shm (no iceoryx2
//! there), Zenoh over loopback only. B sees A's trace; a peer putting on the run's keys changes
//! nothing; killing the bridge leaves the run alone and B says the link is lost (and back when the
//! supervisor restarts it); a controller killed while the bridge runs is still restarted.
#![cfg(feature = "remote")]

mod common;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use common::{TestRun, binary, repo_file, run_bounded, send_signal, sim_trace, text, wait_until};
use neuroadaptive::process::bus::RunName;
use neuroadaptive::process::remote::keys::{RemoteTopic, bridge_token};
use neuroadaptive::process::remote::session::{self, Side};
use neuroadaptive::wire::samples::{self, Command as CommandSample, Pose, RunPhase, RunState};
use zenoh::Wait;

const PAPER: &str = "configs/paper.toml";
const RUN_LIMIT: Duration = Duration::from_secs(90);

/// A loopback endpoint on a port free right now.
fn free_endpoint() -> String {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    format!("tcp/127.0.0.1:{}", listener.local_addr().unwrap().port())
}

/// `supervisor` of the test's run with its bridge on `endpoint`; output to `supervisor.*`.
fn start_run(test: &TestRun, config: &Path, endpoint: &str, extra: &[&str]) -> Child {
    test.spawn_logged(
        binary("supervisor")
            .arg(config)
            .args(["--run", &test.name, "--remote", endpoint, "--out"])
            .arg(test.out())
            .args(extra),
        "supervisor",
    )
}

/// Side B: `monitor --plain --remote` as on another machine (a private /dev/shm).
fn start_side_b(test: &TestRun, endpoint: &str) -> Child {
    let mut command =
        common::side_b_monitor(&["--plain", "--run", &test.name, "--remote", endpoint]);
    test.spawn_logged(&mut command, "side-b")
}

fn wait_for_line(test: &TestRun, label: &str, wanted: &str, timeout: Duration) {
    wait_until(timeout, &format!("{label} says `{wanted}`"), || {
        test.log(label).0.contains(wanted)
    });
}

/// Asserts that a process's output `text` says `wanted` (showing all of it when not).
fn assert_says(text: &str, wanted: &str) {
    assert!(text.contains(wanted), "`{wanted}` not in:\n{text}");
}

/// trace.csv as rows of named values, by tick.
fn trace_rows(test: &TestRun) -> HashMap<u64, HashMap<String, f64>> {
    let trace = test.read("trace.csv");
    let mut lines = trace.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    lines
        .map(|line| {
            let row: HashMap<String, f64> = header
                .iter()
                .zip(line.split(','))
                .map(|(name, value)| (name.to_string(), value.parse().unwrap()))
                .collect();
            (row["tick"] as u64, row)
        })
        .collect()
}

/// Poses read remotely, as (tick, [x, y, θ]): every tick from the first read to `last` is there
/// once, each bit for bit the pose in trace.csv, and reading began in the first half of the run.
fn assert_logged_poses(test: &TestRun, read: &[(u64, [f64; 3])], last: u64) {
    let trace = trace_rows(test);
    let first = read.first().expect("poses were read").0;
    let ticks: Vec<u64> = read.iter().map(|(tick, _)| *tick).collect();
    assert_eq!(
        ticks,
        (first..=last).collect::<Vec<_>>(),
        "none lost, none repeated"
    );
    assert!(first <= last / 2, "read from tick {first} on");
    for (tick, pose) in read {
        let row = &trace[tick];
        assert_eq!(
            pose.map(f64::to_bits),
            [row["x"], row["y"], row["theta"]].map(f64::to_bits),
            "tick {tick}"
        );
    }
}

/// A Zenoh peer on side B's network position (loopback, scouting off), as another tool would be.
fn peer(endpoint: &str) -> zenoh::Session {
    let config = session::config(Side::Monitor, "--remote", endpoint, None).unwrap();
    zenoh::open(config).wait().unwrap()
}

/// The same in Zenoh's client mode: the peer it links to routes for it.
fn client(endpoint: &str) -> zenoh::Session {
    let mut config = session::config(Side::Monitor, "--remote", endpoint, None).unwrap();
    config.insert_json5("mode", r#""client""#).unwrap();
    zenoh::open(config).wait().unwrap()
}

#[test]
fn a_remote_monitor_sees_exactly_what_the_run_logged() {
    let test = TestRun::new("remote-view");
    let endpoint = free_endpoint();
    let run = RunName::new(&test.name).unwrap();
    // A reader of the documented layouts, as zenoh-python or a browser would be.
    let reader = peer(&endpoint);
    let poses = reader
        .declare_subscriber(RemoteTopic::Pose.key(&run))
        .with(zenoh::handlers::FifoChannel::new(1024))
        .wait()
        .unwrap();
    let mut supervisor = start_run(&test, &repo_file(PAPER), &endpoint, &["--duration", "4"]);
    test.wait_for_processes(&["bridge"], Duration::from_secs(20));
    let mut side_b = start_side_b(&test, &endpoint);
    let status = common::wait_bounded(&mut supervisor, RUN_LIMIT, "the run");
    assert!(status.success(), "{:?}", test.log("supervisor"));
    let b_status = common::wait_bounded(&mut side_b, Duration::from_secs(20), "side B");
    let (b_out, b_err) = test.log("side-b");
    assert!(b_status.success(), "side B: {b_status:?}\n{b_out}\n{b_err}");

    let trace = trace_rows(&test);
    assert_eq!(trace.len(), 400);
    // The reader: every pose from the first it got to the last, bit for bit the logged one.
    let mut received = Vec::new();
    while let Ok(Some(sample)) = poses.try_recv() {
        assert_eq!(*sample.encoding(), RemoteTopic::Pose.encoding());
        let pose: Pose = samples::from_bytes(&sample.payload().to_bytes()).expect("a Pose.v1");
        received.push((pose.tick, [pose.x, pose.y, pose.theta]));
    }
    assert_logged_poses(&test, &received, 399);
    // Side B shows the same numbers as a local monitor would, from the same ticks.
    let lines: Vec<&str> = b_out.lines().filter(|l| l.contains("| tick ")).collect();
    assert!(lines.len() >= 2, "{b_out}");
    for line in &lines {
        let tick: u64 = line
            .split("| tick ")
            .nth(1)
            .unwrap()
            .split(['/', ' '])
            .next()
            .unwrap()
            .parse()
            .unwrap();
        let row = &trace[&tick];
        let pose = format!(
            "pose x {:+.4} y {:+.4} θ {:+.4}",
            row["x"], row["y"], row["theta"]
        );
        assert!(line.contains(&pose), "tick {tick}: `{pose}` not in {line}");
        let error = format!(
            "error e1 {:+.4} e2 {:+.4} e3 {:+.4}",
            row["e1"], row["e2"], row["e3"]
        );
        assert!(
            line.contains(&error),
            "tick {tick}: `{error}` not in {line}"
        );
    }
    assert_says(&b_out, "through its bridge at tcp/127.0.0.1:");
    assert_says(
        &b_out,
        &format!("run `{}` finished after 400 of 400 ticks", test.name),
    );
    assert_says(&b_out, "pose age from the plant's stamp: on arrival p50");
    assert!(!b_err.contains("ignored"), "{b_err}");
    let (sup_out, _) = test.log("supervisor");
    assert_says(&sup_out, "[bridge] bridge: forwarded");
    assert_says(&sup_out, "0 dropped");
    test.assert_left_nothing();
}

/// Waits until `session` sees the run's bridge (its liveliness token): the link is up.
fn wait_for_bridge(session: &zenoh::Session, run: &RunName) {
    let started = Instant::now();
    loop {
        let replies = session
            .liveliness()
            .get(bridge_token(run))
            .timeout(Duration::from_millis(500))
            .wait()
            .unwrap();
        if replies.recv().is_ok() {
            return;
        }
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "no link to the bridge"
        );
    }
}

#[test]
fn puts_from_a_remote_peer_reach_nothing_in_the_run() {
    let test = TestRun::new("remote-puts");
    let endpoint = free_endpoint();
    let run = RunName::new(&test.name).unwrap();
    let mut supervisor = start_run(
        &test,
        &repo_file(PAPER),
        &endpoint,
        &["--lockstep", "--seed", "0"],
    );
    // A lockstep run takes half a second: hold its logger (started right after the bridge)
    // before its first tick while the peer connects and starts putting.
    test.wait_for_processes(&["bridge", "logger"], Duration::from_secs(20));
    let logger = test.process("logger").unwrap();
    send_signal(logger, libc::SIGSTOP);
    let attacker = peer(&endpoint);
    wait_for_bridge(&attacker, &run);
    // Well-formed samples that would steer or end the run if anything took them in, and garbage.
    let command = CommandSample {
        tick: 5,
        v: 3.0,
        w: -3.0,
        ..CommandSample::default()
    };
    let finished = RunState {
        state: RunPhase::Finished.code(),
        ..RunState::default()
    };
    let key = |suffix: &str| format!("neuroadaptive/{}/{suffix}", test.name);
    let puts = [
        (key("command"), samples::to_bytes(&command).to_vec()),
        (key("applied"), samples::to_bytes(&command).to_vec()),
        (key("checkpoint"), vec![0xff; 64]),
        (
            RemoteTopic::RunState.key(&run),
            samples::to_bytes(&finished).to_vec(),
        ),
        (RemoteTopic::Pose.key(&run), vec![1, 2, 3]),
    ];
    let put_all = || {
        for (key, bytes) in &puts {
            attacker.put(key, bytes.clone()).wait().unwrap();
        }
    };
    for _ in 0..50 {
        put_all();
        std::thread::sleep(Duration::from_millis(5));
    }
    send_signal(logger, libc::SIGCONT);
    let started = Instant::now();
    while supervisor.try_wait().unwrap().is_none() {
        assert!(started.elapsed() < RUN_LIMIT, "the run did not end");
        put_all();
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(
        supervisor.wait().unwrap().success(),
        "{:?}",
        test.log("supervisor")
    );
    // Nothing reached the loop: the lockstep trace is `sim`'s, bit for bit.
    assert!(
        test.read("trace.csv") == sim_trace(PAPER, "0"),
        "the trace differs from sim's"
    );
    test.assert_left_nothing();
}

/// The run's end a rogue peer claims: far beyond the real run's 400 ticks.
const SPOOFED_TICK: u64 = 999_999;

/// Puts a well-formed `finished` run state and a pose of tick [`SPOOFED_TICK`] on `run`'s keys
/// from `rogue`, with `attachment` (a copy of the bridge's id, say) when given.
fn put_spoofed_end(rogue: &zenoh::Session, run: &RunName, attachment: Option<&str>) {
    let finished = RunState {
        stamp_ns: 1,
        last_tick: SPOOFED_TICK,
        ticks_planned: SPOOFED_TICK + 1,
        deadline_misses: 12_345,
        state: RunPhase::Finished.code(),
        ..RunState::default()
    };
    let pose = Pose {
        tick: SPOOFED_TICK,
        x: 42.0,
        y: -42.0,
        ..Pose::default()
    };
    let puts = [
        (RemoteTopic::Pose, samples::to_bytes(&pose).to_vec()),
        (RemoteTopic::RunState, samples::to_bytes(&finished).to_vec()),
    ];
    for (topic, bytes) in puts {
        let put = rogue.put(topic.key(run), bytes).encoding(topic.encoding());
        match attachment {
            Some(id) => put.attachment(id).wait().unwrap(),
            None => put.wait().unwrap(),
        }
    }
}

/// Runs `put` every few milliseconds until `supervisor` ends (within [`RUN_LIMIT`]).
fn keep_putting_until_the_end(supervisor: &mut Child, mut put: impl FnMut()) {
    let started = Instant::now();
    while supervisor.try_wait().unwrap().is_none() {
        assert!(started.elapsed() < RUN_LIMIT, "the run did not end");
        put();
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// A monitor's output of a 400-tick run: the real end, never the spoofed one.
fn assert_shows_the_real_end(test: &TestRun, label: &str, monitor: &mut Child) {
    let status = common::wait_bounded(monitor, Duration::from_secs(20), label);
    let (out, err) = test.log(label);
    assert!(status.success(), "{label}: {status:?}\n{out}\n{err}");
    assert_says(
        &out,
        &format!("run `{}` finished after 400 of 400 ticks", test.name),
    );
    assert!(
        !out.contains(&SPOOFED_TICK.to_string()) && !out.contains("12345"),
        "{label} showed the spoofed samples:\n{out}"
    );
}

#[test]
fn a_peer_putting_a_finished_state_through_the_bridge_shows_remote_monitors_nothing() {
    let test = TestRun::new("remote-spoof");
    let endpoint = free_endpoint();
    let run = RunName::new(&test.name).unwrap();
    let mut supervisor = start_run(&test, &repo_file(PAPER), &endpoint, &["--duration", "4"]);
    test.wait_for_processes(&["bridge"], Duration::from_secs(20));
    // A witness with no check of its own: what the bridge passes on to any reader.
    let witness = peer(&endpoint);
    let channel = || zenoh::handlers::FifoChannel::new(4096);
    let states = witness
        .declare_subscriber(RemoteTopic::RunState.key(&run))
        .with(channel())
        .wait()
        .unwrap();
    let poses = witness
        .declare_subscriber(RemoteTopic::Pose.key(&run))
        .with(channel())
        .wait()
        .unwrap();
    wait_for_bridge(&witness, &run);
    let bridge_id = witness
        .info()
        .peers_zid()
        .wait()
        .next()
        .unwrap()
        .to_string();
    let mut side_b = start_side_b(&test, &endpoint);
    // The rogues: a client and a peer on the bridge's endpoint, which also claim to be bridges
    // of the run (their tokens) and copy the bridge's id onto half of their samples.
    let rogues = [client(&endpoint), peer(&endpoint)];
    let mut tokens = Vec::new();
    for rogue in &rogues {
        wait_for_bridge(rogue, &run);
        for key in [
            bridge_token(&run),
            format!("{}/{}", bridge_token(&run), rogue.zid()),
        ] {
            tokens.push(rogue.liveliness().declare_token(key).wait().unwrap());
        }
    }
    // Another reader asking which sessions hold the run's bridge-id tokens hears of the bridge
    // alone.
    std::thread::sleep(Duration::from_millis(500));
    let ids = witness
        .liveliness()
        .get(format!("{}/*", bridge_token(&run)))
        .timeout(Duration::from_secs(2))
        .wait()
        .unwrap();
    let holders: Vec<String> = std::iter::from_fn(|| ids.recv().ok())
        .filter_map(|reply| Some(reply.result().ok()?.key_expr().to_string()))
        .collect();
    assert_eq!(holders, [format!("{}/{bridge_id}", bridge_token(&run))]);
    keep_putting_until_the_end(&mut supervisor, || {
        for rogue in &rogues {
            put_spoofed_end(rogue, &run, None);
            put_spoofed_end(rogue, &run, Some(&bridge_id));
        }
    });
    let status = supervisor.wait().unwrap();
    assert!(status.success(), "{:?}", test.log("supervisor"));
    assert_shows_the_real_end(&test, "side-b", &mut side_b);
    let (_, b_err) = test.log("side-b");
    assert!(!b_err.contains("not put by"), "none came this far: {b_err}");
    // The bridge passed none of the rogue's samples, or its tokens, on.
    let states: Vec<RunState> = std::iter::from_fn(|| states.try_recv().ok().flatten())
        .map(|s| samples::from_bytes(&s.payload().to_bytes()).expect("a RunState.v1"))
        .collect();
    assert_eq!(states.last().map(|s| s.last_tick), Some(399), "{states:?}");
    assert!(states.iter().all(|s| s.last_tick < 400), "{states:?}");
    let poses: Vec<Pose> = std::iter::from_fn(|| poses.try_recv().ok().flatten())
        .map(|s| samples::from_bytes(&s.payload().to_bytes()).expect("a Pose.v1"))
        .collect();
    assert!(!poses.is_empty() && poses.iter().all(|p| p.tick < 400));
    let (_, sup_err) = test.log("supervisor");
    assert!(!sup_err.contains("panicked"), "{sup_err}");
    test.assert_left_nothing();
}

#[test]
fn a_remote_monitor_ignores_samples_its_bridge_did_not_put() {
    // A monitor whose own Zenoh file also listens: a peer that links to it there, past the
    // bridge and its access control, puts the spoofed end straight to it.
    let test = TestRun::new("remote-origin");
    let endpoint = free_endpoint();
    let side_door = free_endpoint();
    let run = RunName::new(&test.name).unwrap();
    let file = test.dir.path().join("monitor-listens.json5");
    std::fs::write(
        &file,
        format!(
            r#"{{ mode: "peer", listen: {{ endpoints: ["{side_door}"] }},
  scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }},
  connect: {{ timeout_ms: -1, exit_on_failure: false,
    retry: {{ period_init_ms: 250, period_max_ms: 1000, period_increase_factor: 2 }} }} }}"#
        ),
    )
    .unwrap();
    let mut supervisor = start_run(&test, &repo_file(PAPER), &endpoint, &["--duration", "4"]);
    test.wait_for_processes(&["bridge"], Duration::from_secs(20));
    let mut monitor = test.spawn_logged(
        binary("monitor")
            .args(["--plain", "--run", &test.name, "--remote", &endpoint])
            .arg("--zenoh-config")
            .arg(&file),
        "monitor",
    );
    wait_for_line(&test, "monitor", "state live", Duration::from_secs(20));
    let rogue = peer(&side_door);
    wait_until(Duration::from_secs(20), "the rogue's link", || {
        rogue.info().peers_zid().wait().next().is_some()
    });
    keep_putting_until_the_end(&mut supervisor, || {
        put_spoofed_end(&rogue, &run, None);
        put_spoofed_end(&rogue, &run, Some("not an id"));
    });
    let status = supervisor.wait().unwrap();
    assert!(status.success(), "{:?}", test.log("supervisor"));
    assert_shows_the_real_end(&test, "monitor", &mut monitor);
    let (_, err) = test.log("monitor");
    assert_says(&err, "not put by the run's bridge");
    test.assert_left_nothing();
}

/// `configs/paper.toml` with the bridge's supervision policy replaced by `policy`.
fn paper_with_bridge_policy(dir: &Path, policy: &str) -> PathBuf {
    let text = std::fs::read_to_string(repo_file(PAPER)).unwrap();
    let default = "bridge = { action = \"restart\", max_restarts = 3 }";
    assert!(
        text.contains(default),
        "paper.toml states the bridge's policy"
    );
    let path = dir.join("bridge-policy.toml");
    std::fs::write(&path, text.replace(default, &format!("bridge = {policy}"))).unwrap();
    path
}

/// Starts a real-time run of `config` for `duration` s with its bridge, watches it from side B,
/// and SIGKILLs the bridge once B shows the run live; returns the supervisor and side B.
fn kill_the_bridge_while_watched(test: &TestRun, config: &Path, duration: &str) -> (Child, Child) {
    let endpoint = free_endpoint();
    let supervisor = start_run(test, config, &endpoint, &["--duration", duration]);
    test.wait_for_processes(&["bridge"], Duration::from_secs(20));
    let side_b = start_side_b(test, &endpoint);
    wait_for_line(test, "side-b", "state live", Duration::from_secs(20));
    send_signal(test.process("bridge").unwrap(), libc::SIGKILL);
    (supervisor, side_b)
}

#[test]
fn a_bridge_let_go_leaves_the_run_alone_and_side_b_says_the_link_is_lost() {
    let test = TestRun::new("remote-letgo");
    let config = paper_with_bridge_policy(test.dir.path(), "{ action = \"let_go\" }");
    let (mut supervisor, mut side_b) = kill_the_bridge_while_watched(&test, &config, "4");
    wait_for_line(&test, "side-b", "link to run", Duration::from_secs(10));
    let status = common::wait_bounded(&mut supervisor, RUN_LIMIT, "the run");
    let (sup_out, sup_err) = test.log("supervisor");
    assert!(status.success(), "{sup_out}\n{sup_err}");
    assert_says(&sup_err, "bridge (pid");
    assert_says(&sup_err, "the run goes on without it");
    let summary = test.assert_every_tick_logged_and_only_the_runs_commands_applied(400);
    assert_eq!(
        summary["restarts"].as_array().map(Vec::len),
        Some(0),
        "{summary}"
    );
    // B waits for the link; it leaves on SIGTERM, having said the link was lost.
    send_signal(test.process("monitor").unwrap(), libc::SIGTERM);
    common::wait_bounded(&mut side_b, Duration::from_secs(10), "side B");
    let (b_out, _) = test.log("side-b");
    assert_says(&b_out, &format!("link to run `{}` lost", test.name));
    assert!(
        b_out.contains("state link lost"),
        "the line says so too: {b_out}"
    );
    test.assert_left_nothing();
}

#[test]
fn a_restarted_bridge_brings_the_link_back() {
    let test = TestRun::new("remote-back");
    let (mut supervisor, mut side_b) = kill_the_bridge_while_watched(&test, &repo_file(PAPER), "5");
    let status = common::wait_bounded(&mut supervisor, RUN_LIMIT, "the run");
    assert!(status.success(), "{:?}", test.log("supervisor"));
    let b_status = common::wait_bounded(&mut side_b, Duration::from_secs(20), "side B");
    let (b_out, b_err) = test.log("side-b");
    assert!(b_status.success(), "{b_out}\n{b_err}");
    let lost = b_out.find("lost: its bridge is not reachable");
    let back = b_out.find(&format!("link to run `{}` back", test.name));
    let finished = b_out.find("finished after 500 of 500 ticks");
    assert!(lost.is_some() && lost < back && back < finished, "{b_out}");
    // The restarted bridge is another session, known by its own token.
    assert!(!b_err.contains("ignored"), "{b_err}");
    let summary = test.assert_every_tick_logged_and_only_the_runs_commands_applied(500);
    assert_eq!(summary["restarts"][0]["process"], "bridge", "{summary}");
    test.assert_left_nothing();
}

#[test]
fn a_controller_killed_while_the_bridge_runs_is_restarted() {
    // What iceoryx2's own tunnel broke: it took the freed publisher slot of the controller.
    let test = TestRun::new("remote-ctl");
    let endpoint = free_endpoint();
    let mut supervisor = start_run(&test, &repo_file(PAPER), &endpoint, &["--duration", "4"]);
    test.wait_for_processes(&["bridge", "plant"], Duration::from_secs(20));
    std::thread::sleep(Duration::from_millis(1000));
    send_signal(test.process("controller").unwrap(), libc::SIGKILL);
    let status = common::wait_bounded(&mut supervisor, RUN_LIMIT, "the run");
    assert!(status.success(), "{:?}", test.log("supervisor"));
    let summary = test.summary();
    assert_eq!(summary["run_state"], "finished", "{summary}");
    assert_eq!(summary["restarts"][0]["process"], "controller", "{summary}");
    test.assert_left_nothing();
}

/// Runs `command` and asserts it refused its input (exit 2) with a message naming `named`.
fn assert_refused(command: &mut Command, named: &str) {
    let out = run_bounded(command, RUN_LIMIT);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert_says(&stderr, named);
}

#[test]
fn a_bad_endpoint_or_zenoh_file_is_refused_before_the_run_starts() {
    let test = TestRun::new("remote-bad");
    let supervisor = || {
        let mut command = binary("supervisor");
        command
            .args([PAPER, "--run", &test.name, "--out"])
            .arg(test.out());
        command
    };
    assert_refused(supervisor().args(["--remote", "nonsense"]), "nonsense");
    let missing = test.dir.path().join("no-such.json5");
    assert_refused(
        supervisor()
            .args(["--remote", "tcp/127.0.0.1:1", "--zenoh-config"])
            .arg(&missing),
        "no-such.json5",
    );
    // A bridge's file may not bring access control of its own: the bridge sets it.
    let own = test.dir.path().join("own-acl.json5");
    std::fs::write(&own, "{ access_control: { enabled: true } }").unwrap();
    assert_refused(
        supervisor()
            .args(["--remote", "tcp/127.0.0.1:1", "--zenoh-config"])
            .arg(&own),
        "own-acl.json5: access_control/enabled is true",
    );
    assert_refused(
        binary("monitor").args(["--plain", "--run", &test.name, "--remote", "nonsense"]),
        "nonsense",
    );
    // Endpoints Zenoh would refuse with its own internals (a JSON5 error, its source paths):
    // one line naming the flag, the value and the forms accepted.
    for (flag, endpoint, why) in [
        ("--remote", "0.0.0.0:7447", "no protocol"),
        (
            "--remote",
            "udp/127.0.0.1:7447",
            "`udp` is not a protocol a link takes",
        ),
    ] {
        let out = run_bounded(supervisor().args([flag, endpoint]), RUN_LIMIT);
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{stderr}");
        assert!(
            stderr.contains(&format!(
                "{flag} {endpoint}: {why}; an endpoint is tcp/HOST:PORT or tls/HOST:PORT"
            )),
            "{stderr}"
        );
        assert!(
            !stderr.contains("Json5Err") && !stderr.contains(".rs:"),
            "{stderr}"
        );
        assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    }
    let out = run_bounded(
        binary("monitor").args([
            "--plain",
            "--run",
            &test.name,
            "--remote",
            "udp/127.0.0.1:7447",
        ]),
        RUN_LIMIT,
    );
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    assert!(text(&out.stderr).contains("--remote udp/127.0.0.1:7447: `udp`"));
    assert!(
        !test.out().exists(),
        "a refused set left {}",
        test.out().display()
    );
    test.assert_left_nothing();
}

/// Runs openssl with `args` in `dir`; panics with its stderr when it fails.
fn openssl(dir: &Path, args: &[&str]) {
    let out = common::run(Command::new("openssl").current_dir(dir).args(args));
    assert!(
        out.status.success(),
        "openssl {args:?}: {}",
        text(&out.stderr)
    );
}

/// A CA, a bridge certificate for `localhost` and a monitor (client) certificate, made as
/// docs/remote.md says, in `dir`.
fn make_certificates(dir: &Path) {
    let ec = [
        "-newkey",
        "ec",
        "-pkeyopt",
        "ec_paramgen_curve:prime256v1",
        "-nodes",
    ];
    openssl(
        dir,
        &[
            &["req", "-x509"][..],
            &ec,
            &[
                "-days",
                "2",
                "-keyout",
                "ca-key.pem",
                "-out",
                "ca.pem",
                "-subj",
                "/CN=test-ca",
            ],
        ]
        .concat(),
    );
    for who in ["bridge", "monitor"] {
        let (key, csr, subject) = (
            format!("{who}-key.pem"),
            format!("{who}.csr"),
            format!("/CN={who}"),
        );
        openssl(
            dir,
            &[
                &["req"][..],
                &ec,
                &["-keyout", &key, "-out", &csr, "-subj", &subject],
            ]
            .concat(),
        );
    }
    let extensions = [
        (
            "bridge",
            "subjectAltName=DNS:localhost,IP:127.0.0.1\nextendedKeyUsage=serverAuth\n",
        ),
        ("monitor", "extendedKeyUsage=clientAuth\n"),
    ];
    for (who, text) in extensions {
        let (csr, pem, ext) = (
            format!("{who}.csr"),
            format!("{who}.pem"),
            format!("{who}.ext"),
        );
        std::fs::write(dir.join(&ext), text).unwrap();
        let sign = [
            "x509",
            "-req",
            "-in",
            &csr,
            "-CA",
            "ca.pem",
            "-CAkey",
            "ca-key.pem",
        ];
        let rest = [
            "-CAcreateserial",
            "-days",
            "2",
            "-extfile",
            &ext,
            "-out",
            &pem,
        ];
        openssl(dir, &[&sign[..], &rest].concat());
    }
}

/// One of docs/zenoh's example files with its `certs/` paths pointing into `dir`.
fn example_zenoh_config(dir: &Path, name: &str) -> PathBuf {
    let text = std::fs::read_to_string(repo_file(&format!("docs/zenoh/{name}"))).unwrap();
    let certs = format!("{}/", dir.join("certs").display());
    let path = dir.join(name);
    std::fs::write(&path, text.replace("\"certs/", &format!("\"{certs}"))).unwrap();
    path
}

#[test]
fn the_tls_example_links_a_monitor_with_a_certificate_and_nobody_else() {
    let test = TestRun::new("remote-tls");
    let certs = test.dir.path().join("certs");
    std::fs::create_dir(&certs).unwrap();
    make_certificates(&certs);
    let bridge_config = example_zenoh_config(test.dir.path(), "bridge-tls.json5");
    let monitor_config = example_zenoh_config(test.dir.path(), "monitor-tls.json5");
    let port = free_endpoint().rsplit(':').next().unwrap().to_string();
    let run = RunName::new(&test.name).unwrap();
    // A peer with no certificate, on the same endpoint.
    let stranger = peer(&format!("tls/127.0.0.1:{port}"));
    let overheard = stranger
        .declare_subscriber(RemoteTopic::Pose.key(&run))
        .wait()
        .unwrap();
    let mut supervisor = start_run(
        &test,
        &repo_file(PAPER),
        &format!("tls/127.0.0.1:{port}"),
        &[
            "--duration",
            "6",
            "--zenoh-config",
            bridge_config.to_str().unwrap(),
        ],
    );
    let mut monitor = test.spawn_logged(
        binary("monitor")
            .args(["--plain", "--run", &test.name, "--remote"])
            .arg(format!("tls/127.0.0.1:{port}"))
            .arg("--zenoh-config")
            .arg(&monitor_config),
        "monitor",
    );
    // Another monitor reaches the TLS bridge with tcp/: told that the link is refused above TCP.
    let mut plain_tcp = test.spawn_logged(
        binary("monitor")
            .args(["--plain", "--run", &test.name, "--remote"])
            .arg(format!("tcp/127.0.0.1:{port}")),
        "monitor-tcp",
    );
    wait_for_line(
        &test,
        "monitor-tcp",
        "accepts connections but no Zenoh link comes up over tcp/: is the bridge on tls/?",
        Duration::from_secs(20),
    );
    send_signal(plain_tcp.id(), libc::SIGTERM);
    common::wait_bounded(&mut plain_tcp, Duration::from_secs(10), "the tcp monitor");
    let status = common::wait_bounded(&mut supervisor, RUN_LIMIT, "the run");
    assert!(status.success(), "{:?}", test.log("supervisor"));
    let monitor_status = common::wait_bounded(&mut monitor, Duration::from_secs(20), "monitor");
    let (out, err) = test.log("monitor");
    assert!(monitor_status.success(), "{out}\n{err}");
    assert_says(&out, "finished after 600 of 600 ticks");
    assert_says(&out, "| state live |");
    assert!(
        overheard.try_recv().unwrap().is_none(),
        "a peer without a certificate got a pose"
    );
    test.assert_left_nothing();
}

#[test]
fn a_remote_monitor_without_a_bridge_says_so_and_keeps_trying() {
    let test = TestRun::new("remote-none");
    let mut monitor = test.spawn_logged(
        binary("monitor").args(["--plain", "--run", &test.name, "--remote", &free_endpoint()]),
        "monitor",
    );
    // A free port: nothing listens there, and the monitor says so (and what to check).
    wait_for_line(
        &test,
        "monitor",
        "bridge not reached yet: nothing listens at 127.0.0.1:",
        Duration::from_secs(20),
    );
    assert_says(
        &test.log("monitor").0,
        "(connection refused): check the port",
    );
    assert_says(&test.log("monitor").0, "; still trying");
    assert!(monitor.try_wait().unwrap().is_none(), "it keeps trying");
    send_signal(monitor.id(), libc::SIGTERM);
    let status = common::wait_bounded(&mut monitor, Duration::from_secs(10), "monitor");
    assert!(status.success(), "{:?}", test.log("monitor"));
    test.assert_left_nothing();
}

#[test]
fn a_remote_monitor_of_another_run_is_told_which_runs_the_bridge_serves() {
    let test = TestRun::new("remote-which");
    let endpoint = free_endpoint();
    let mut supervisor = start_run(&test, &repo_file(PAPER), &endpoint, &["--duration", "6"]);
    test.wait_for_processes(&["bridge", "plant"], Duration::from_secs(20));
    let wrong = format!("{}-typo", test.name);
    let mut monitor = test.spawn_logged(
        binary("monitor").args(["--plain", "--run", &wrong, "--remote", &endpoint]),
        "monitor",
    );
    wait_for_line(
        &test,
        "monitor",
        &format!(
            "its bridge serves `{}`, not `{wrong}`: check --run",
            test.name
        ),
        Duration::from_secs(20),
    );
    send_signal(monitor.id(), libc::SIGTERM);
    let status = common::wait_bounded(&mut monitor, Duration::from_secs(10), "monitor");
    assert!(status.success(), "{:?}", test.log("monitor"));
    let status = common::wait_bounded(&mut supervisor, RUN_LIMIT, "the run");
    assert!(status.success(), "{:?}", test.log("supervisor"));
    test.assert_left_nothing();
}

#[test]
fn a_remote_monitor_shows_the_run_in_its_own_period() {
    let test = TestRun::new("remote-period");
    let endpoint = free_endpoint();
    let config = common::paper_at_20_ms(test.dir.path());
    let mut supervisor = start_run(&test, &config, &endpoint, &["--duration", "3"]);
    let mut side_b = start_side_b(&test, &endpoint);
    let status = common::wait_bounded(&mut supervisor, RUN_LIMIT, "the run");
    assert!(status.success(), "{:?}", test.log("supervisor"));
    let b_status = common::wait_bounded(&mut side_b, Duration::from_secs(20), "side B");
    let (b_out, b_err) = test.log("side-b");
    assert!(b_status.success(), "{b_out}\n{b_err}");
    let lines: Vec<String> = b_out.lines().map(String::from).collect();
    let shown = common::shown_ticks_and_times(&lines);
    assert!(shown.len() >= 2, "{b_out}");
    // No --period: the bridge's period token says 0.02 s. It comes with the link, as the first
    // samples do, so the first line may still be drawn before it.
    for &(tick, seconds) in &shown[1..] {
        assert!((seconds - tick as f64 * 0.02).abs() < 0.006, "{b_out}");
    }
    test.assert_left_nothing();
}

#[test]
fn zenoh_python_reads_the_documented_layouts() {
    // examples/python/remote_reader.py: another tool, on the layouts of docs/protocol.md alone.
    let python = common::venv_python();
    let test = TestRun::new("remote-py");
    let endpoint = free_endpoint();
    let mut reader = test.spawn_logged(
        Command::new(python)
            .arg(repo_file("examples/python/remote_reader.py"))
            .args([
                "--run",
                &test.name,
                "--connect",
                &endpoint,
                "--timeout",
                "60",
            ]),
        "reader",
    );
    let mut supervisor = start_run(&test, &repo_file(PAPER), &endpoint, &["--duration", "3"]);
    let status = common::wait_bounded(&mut supervisor, RUN_LIMIT, "the run");
    assert!(status.success(), "{:?}", test.log("supervisor"));
    let reader_status = common::wait_bounded(&mut reader, Duration::from_secs(30), "the reader");
    let (out, err) = test.log("reader");
    assert!(reader_status.success(), "{out}\n{err}");
    let read: Vec<(u64, [f64; 3])> = out
        .lines()
        .map(|line| {
            let v: Vec<f64> = line.split(',').map(|v| v.parse().unwrap()).collect();
            (v[0] as u64, [v[1], v[2], v[3]])
        })
        .collect();
    assert_logged_poses(&test, &read, 299);
    test.assert_left_nothing();
}

#[test]
fn an_endpoint_in_use_stops_the_start_and_leaves_nothing() {
    let test = TestRun::new("remote-busy");
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", taken.local_addr().unwrap().port());
    let out = run_bounded(
        binary("supervisor")
            .args([PAPER, "--run", &test.name, "--remote", &endpoint, "--out"])
            .arg(test.out()),
        RUN_LIMIT,
    );
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert_says(&stderr, "bridge");
    assert_says(&stderr, &endpoint);
    assert!(
        !test.out().exists(),
        "a set that never started left {}",
        test.out().display()
    );
    test.assert_left_nothing();
}

#[test]
fn a_stalled_link_costs_samples_oldest_first_never_the_loop() {
    // Side B stops reading (SIGSTOP) behind tiny socket buffers: the bridge's put blocks, its
    // queue drops the oldest samples, and the loop does not notice.
    let test = TestRun::new("remote-stall");
    let port = free_endpoint().rsplit(':').next().unwrap().to_string();
    let listen = format!("tcp/127.0.0.1:{port}#so_sndbuf=4096");
    let mut supervisor = start_run(&test, &repo_file(PAPER), &listen, &["--duration", "15"]);
    test.wait_for_processes(&["bridge"], Duration::from_secs(20));
    let mut side_b = start_side_b(&test, &format!("tcp/127.0.0.1:{port}#so_rcvbuf=4096"));
    wait_for_line(&test, "side-b", "state live", Duration::from_secs(20));
    let monitor = test.process("monitor").unwrap();
    send_signal(monitor, libc::SIGSTOP);
    std::thread::sleep(Duration::from_secs(11));
    send_signal(monitor, libc::SIGCONT);
    let status = common::wait_bounded(&mut supervisor, RUN_LIMIT, "the run");
    let (sup_out, sup_err) = test.log("supervisor");
    assert!(status.success(), "{sup_out}\n{sup_err}");
    let dropped: u64 = sup_out
        .split("[bridge] bridge: forwarded ")
        .nth(1)
        .and_then(|rest| rest.split("; ").nth(1))
        .and_then(|rest| rest.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("the bridge's closing line: {sup_out}"));
    assert!(dropped > 0, "nothing dropped: {sup_out}");
    test.assert_every_tick_logged_and_only_the_runs_commands_applied(1500);
    common::wait_bounded(&mut side_b, Duration::from_secs(20), "side B");
    test.assert_left_nothing();
}
