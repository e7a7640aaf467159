//! `monitor --foxglove` against real runs, read by a real client of the Foxglove WebSocket
//! protocol: every channel of `run.mcap` is served with its schema, and the messages a client
//! receives are those of `run.mcap` byte for byte (so trace.csv's numbers bit for bit) for the
//! ticks it saw, whether it came at the start or mid-run; a client that stops reading costs the
//! run nothing; what clients send is refused and counted; a remote source serves the same.
#![cfg(feature = "foxglove")]

mod common;
#[path = "common/foxglove_client.rs"]
mod foxglove_client;

use std::collections::{BTreeMap, HashMap};
use std::net::SocketAddr;
use std::path::Path;
use std::process::{Child, Command};
use std::time::Duration;

use common::{TestRun, binary, wait_until};
use foxglove_client::{FoxgloveClient, Received};

const RUN_LIMIT: Duration = Duration::from_secs(90);
/// The channels of run.mcap, one per logged sample type.
const LOGGED: [&str; 6] = [
    "/pose",
    "/reference",
    "/status",
    "/run_state",
    "/command",
    "/applied",
];
/// The scene's channels, for the 3D panel.
const SCENE: [&str; 5] = [
    "/scene/robot",
    "/scene/reference",
    "/scene/robot_path",
    "/scene/reference_path",
    "/tf",
];

/// The address the monitor said it serves (`serving Foxglove on ws://ADDR`).
fn served_address(test: &TestRun, label: &str) -> SocketAddr {
    let mut address = None;
    wait_until(Duration::from_secs(30), "the monitor serves", || {
        let (out, _) = test.log(label);
        address = out
            .split("serving Foxglove on ws://")
            .nth(1)
            .and_then(|rest| rest.split_whitespace().next())
            .and_then(|a| a.parse().ok());
        address.is_some()
    });
    address.unwrap()
}

/// A monitor serving Foxglove on a port the system picks; its output goes to `label.*`.
fn start_foxglove_monitor(test: &TestRun, label: &str, extra: &[&str]) -> Child {
    test.spawn_logged(
        binary("monitor")
            .args([
                "--run",
                &test.name,
                "--wait",
                "30",
                "--foxglove",
                "127.0.0.1:0",
            ])
            .args(extra),
        label,
    )
}

/// run.mcap's messages but the run states, by (topic, tick): their log time and bytes.
fn mcap_messages(dir: &Path) -> HashMap<(String, u64), (u64, Vec<u8>)> {
    let bytes = std::fs::read(dir.join("run.mcap")).expect("run.mcap");
    mcap::MessageStream::new(&bytes)
        .expect("an MCAP file")
        .map(|m| m.expect("a readable message"))
        .filter(|m| m.channel.topic != "/run_state")
        .map(|m| {
            let json: serde_json::Value = serde_json::from_slice(&m.data).expect("JSON");
            let tick = json["tick"].as_u64().expect("a tick");
            (
                (m.channel.topic.clone(), tick),
                (m.log_time, m.data.to_vec()),
            )
        })
        .collect()
}

/// run.mcap's channels: topic → (schema name, schema encoding, schema, message encoding).
fn mcap_channels(dir: &Path) -> BTreeMap<String, (String, String, Vec<u8>, String)> {
    let bytes = std::fs::read(dir.join("run.mcap")).expect("run.mcap");
    let summary = mcap::Summary::read(&bytes)
        .expect("a readable summary")
        .expect("a summary");
    summary
        .channels
        .values()
        .map(|c| {
            let schema = c.schema.as_ref().expect("a schema");
            (
                c.topic.clone(),
                (
                    schema.name.clone(),
                    schema.encoding.clone(),
                    schema.data.to_vec(),
                    c.message_encoding.clone(),
                ),
            )
        })
        .collect()
}

/// trace.csv's x, y, θ by tick.
fn traced_poses(test: &TestRun) -> HashMap<u64, [f64; 3]> {
    let trace = test.read("trace.csv");
    let mut lines = trace.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (tick, x, y, theta) = (column("tick"), column("x"), column("y"), column("theta"));
    lines
        .map(|line| {
            let cells: Vec<f64> = line.split(',').map(|c| c.parse().unwrap()).collect();
            (cells[tick] as u64, [cells[x], cells[y], cells[theta]])
        })
        .collect()
}

fn json(received: &Received) -> serde_json::Value {
    serde_json::from_slice(&received.payload).expect("a JSON message")
}

/// The client's logged messages are run.mcap's byte for byte, its poses trace.csv's bit for bit:
/// of each topic, every message the log has from the first tick the client saw to the end, once
/// each (a tick the controller did not answer, as a loaded machine makes happen, has no status
/// in the log either, and none is served); returns the first tick it saw.
fn assert_client_saw_the_log(client: &FoxgloveClient, test: &TestRun, planned: u64) -> u64 {
    let logged = mcap_messages(&test.out());
    for topic in ["/pose", "/reference", "/status", "/command", "/applied"] {
        // The reference generator runs a little ahead: its samples past the run's end are
        // served (they were published) but not logged.
        let messages: Vec<&Received> = client
            .on(topic)
            .into_iter()
            .filter(|m| json(m)["tick"].as_u64().expect("a tick") < planned)
            .collect();
        let ticks: Vec<u64> = messages
            .iter()
            .map(|m| json(m)["tick"].as_u64().unwrap())
            .collect();
        let first = *ticks
            .first()
            .unwrap_or_else(|| panic!("nothing on {topic}"));
        let mut expected: Vec<u64> = logged
            .keys()
            .filter(|(t, tick)| t == topic && (first..planned).contains(tick))
            .map(|(_, tick)| *tick)
            .collect();
        expected.sort_unstable();
        assert!(
            ticks == expected,
            "{topic}: every tick the log has from the first seen ({first}) to {} once ({} of them); got {} tick(s), {:?}..{:?}",
            planned - 1,
            expected.len(),
            ticks.len(),
            &ticks[..ticks.len().min(5)],
            &ticks[ticks.len().saturating_sub(5)..]
        );
        for (m, tick) in messages.iter().zip(ticks) {
            let (log_time, bytes) = &logged[&(topic.to_string(), tick)];
            assert_eq!(
                m.log_time, *log_time,
                "{topic} at tick {tick}: the log time"
            );
            assert!(
                m.payload == *bytes,
                "{topic} at tick {tick}: served {}\nlogged {}",
                String::from_utf8_lossy(&m.payload),
                String::from_utf8_lossy(bytes)
            );
        }
    }
    let traced = traced_poses(test);
    for m in client.on("/pose") {
        let pose = json(m);
        let tick = pose["tick"].as_u64().unwrap();
        let got = ["x", "y", "theta"].map(|f| pose[f].as_f64().unwrap().to_bits());
        assert_eq!(got, traced[&tick].map(f64::to_bits), "pose at tick {tick}");
    }
    let states: Vec<String> = client
        .on("/run_state")
        .iter()
        .map(|m| json(m)["state_name"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(
        states.last().map(String::as_str),
        Some("finished"),
        "the final state is sent: {states:?}"
    );
    let last_pose = client.on("/pose").last().unwrap().log_time;
    assert_eq!(client.times.last(), Some(&last_pose), "the run's time");
    json(client.on("/pose")[0])["tick"].as_u64().unwrap()
}

/// The channels are run.mcap's (topic, schema name, schema, encodings) plus the scene's.
fn assert_channels_are_the_logs(client: &FoxgloveClient, test: &TestRun) {
    let served: BTreeMap<&str, &foxglove_client::Channel> = client
        .channels
        .values()
        .map(|c| (c.topic.as_str(), c))
        .collect();
    let logged = mcap_channels(&test.out());
    assert_eq!(logged.keys().map(String::as_str).collect::<Vec<_>>(), {
        let mut topics = LOGGED.to_vec();
        topics.sort();
        topics
    });
    for (topic, (schema_name, schema_encoding, schema, encoding)) in &logged {
        let channel = served[topic.as_str()];
        assert_eq!(&channel.schema_name, schema_name, "{topic}");
        assert_eq!(&channel.schema_encoding, schema_encoding, "{topic}");
        assert_eq!(&channel.encoding, encoding, "{topic}");
        let served_schema: serde_json::Value = serde_json::from_str(&channel.schema).unwrap();
        let logged_schema: serde_json::Value = serde_json::from_slice(schema).unwrap();
        assert_eq!(
            served_schema, logged_schema,
            "{topic}: the same JSON Schema"
        );
    }
    for topic in SCENE {
        let channel = served
            .get(topic)
            .unwrap_or_else(|| panic!("{topic} served"));
        assert_eq!(channel.encoding, "protobuf", "{topic}");
        assert!(channel.schema_name.starts_with("foxglove."), "{topic}");
    }
    assert_eq!(
        served.len(),
        LOGGED.len() + SCENE.len(),
        "{:?}",
        served.keys()
    );
}

/// Every topic and field the shipped layout (docs/foxglove-layout.json) reads is served: its
/// plots' `/topic.field` paths name a served channel and a field of its schema.
fn assert_the_layout_reads_served_channels(client: &FoxgloveClient) {
    let layout: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(common::repo_file("docs/foxglove-layout.json")).unwrap(),
    )
    .expect("the layout is JSON");
    let channel = |topic: &str| {
        client
            .channels
            .values()
            .find(|c| c.topic == topic)
            .unwrap_or_else(|| panic!("the layout reads {topic}, which is not served"))
    };
    let mut read = 0;
    for (panel, config) in layout["configById"].as_object().unwrap() {
        for path in config["paths"].as_array().into_iter().flatten() {
            let path = path["value"].as_str().unwrap();
            let (topic, field) = path[1..]
                .split_once('.')
                .map(|(t, f)| (format!("/{t}"), f))
                .unwrap();
            let schema: serde_json::Value = serde_json::from_str(&channel(&topic).schema).unwrap();
            assert!(
                schema["properties"].get(field).is_some(),
                "{panel}: {path} is no field"
            );
            read += 1;
        }
        for topic in config["topics"]
            .as_object()
            .into_iter()
            .flat_map(|t| t.keys())
        {
            channel(topic);
            read += 1;
        }
        if let Some(topic) = config["topicPath"].as_str() {
            channel(topic);
            read += 1;
        }
    }
    assert!(read >= 10, "the layout reads {read} paths and topics");
}

#[test]
fn clients_at_the_start_and_mid_run_receive_the_log_and_a_stalled_one_costs_nothing() {
    let test = TestRun::new("foxglove");
    let (mut supervisor, mut monitor, address) = served_run(&test, "6");

    let first = std::thread::spawn(move || {
        let mut client = FoxgloveClient::connect(address, Duration::from_secs(10));
        client.await_channels(&LOGGED, Duration::from_secs(10));
        client.subscribe_all();
        client.read_to_end(RUN_LIMIT);
        client
    });
    // A client that subscribes to everything and then reads nothing until the run is over.
    let mut stalled = FoxgloveClient::connect(address, Duration::from_secs(10));
    stalled.await_channels(&LOGGED, Duration::from_secs(10));
    stalled.subscribe_all();
    std::thread::sleep(Duration::from_secs(2));
    let second = std::thread::spawn(move || {
        let mut client = FoxgloveClient::connect(address, Duration::from_secs(10));
        client.await_channels(&LOGGED, Duration::from_secs(10));
        client.get_parameters();
        client.subscribe_all();
        client.read_to_end(RUN_LIMIT);
        client
    });

    let status = common::wait_bounded(&mut supervisor, RUN_LIMIT, "the run");
    assert!(status.success(), "{:?}", test.log("supervisor"));
    let status = common::wait_bounded(&mut monitor, Duration::from_secs(20), "the monitor");
    let (out, err) = test.log("monitor");
    assert!(status.success(), "{status:?}\n{out}\n{err}");
    let (first, second) = (first.join().unwrap(), second.join().unwrap());
    stalled.read_to_end(Duration::from_secs(20));

    let planned = 600;
    let summary = test.assert_every_tick_logged_and_only_the_runs_commands_applied(planned);
    assert_channels_are_the_logs(&first, &test);
    assert_the_layout_reads_served_channels(&first);
    let first_tick = assert_client_saw_the_log(&first, &test, planned);
    let second_tick = assert_client_saw_the_log(&second, &test, planned);
    assert!(
        first_tick < 100 && second_tick > first_tick + 100,
        "the first client from tick {first_tick}, the second (2 s later) from {second_tick}"
    );
    // The stalled client: what it got is in order and of the log; it ends with the run's end.
    let stalled_poses: Vec<u64> = stalled
        .on("/pose")
        .iter()
        .map(|m| json(m)["tick"].as_u64().unwrap())
        .collect();
    assert!(stalled_poses.windows(2).all(|w| w[0] < w[1]), "in order");
    assert_eq!(
        stalled_poses.last(),
        Some(&(planned - 1)),
        "the newest kept"
    );
    // The run's description, read-only.
    let parameters = second
        .replies
        .iter()
        .find(|r| r["op"] == "parameterValues")
        .expect("parameter values answered");
    let named: HashMap<&str, &str> = parameters["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p["name"].as_str().unwrap(), p["value"].as_str().unwrap()))
        .collect();
    assert_eq!(named["run"], test.name, "{parameters}");
    assert!(named["scenario"].ends_with("paper.toml"), "{parameters}");
    assert!(named.contains_key("controller"), "{parameters}");
    assert!(
        out.contains("to 3 client(s), at most 3 at once; 0 client input(s) refused"),
        "{out}"
    );
    eprintln!(
        "deadline misses with 3 Foxglove clients: {}",
        summary["deadline_misses"]
    );
    test.assert_left_nothing();
}

/// A run of the paper's scenario, `duration` s long, and a monitor serving it (as "monitor"):
/// the supervisor, the monitor and the address it serves on.
fn served_run(test: &TestRun, duration: &str) -> (Child, Child, SocketAddr) {
    let supervisor = test.spawn_logged(&mut test.supervisor(duration), "supervisor");
    let monitor = start_foxglove_monitor(test, "monitor", &[]);
    (supervisor, monitor, served_address(test, "monitor"))
}

/// A 4 s run of the paper's scenario served by a monitor, and a client subscribed to everything
/// that has received `poses` poses: the supervisor, the monitor and the client.
fn watched_run(test: &TestRun, poses: usize) -> (Child, Child, FoxgloveClient) {
    let (supervisor, monitor, address) = served_run(test, "4");
    let mut client = FoxgloveClient::connect(address, Duration::from_secs(10));
    client.await_channels(&LOGGED, Duration::from_secs(10));
    client.subscribe_all();
    while client.on("/pose").len() < poses {
        assert!(!client.closed, "closed before {poses} poses");
        client.read_one();
    }
    (supervisor, monitor, client)
}

#[test]
fn a_client_offering_the_protocols_earlier_name_is_served_the_same() {
    // npm's @foxglove/ws-protocol client and older Lichtblick releases offer only
    // `foxglove.websocket.v1`; the SDK alone would answer them "400 Bad Request".
    let test = TestRun::new("foxglove-v1");
    let (mut supervisor, mut monitor, address) = served_run(&test, "4");
    let mut client =
        FoxgloveClient::connect_offering(address, "foxglove.websocket.v1", Duration::from_secs(10));
    client.await_channels(&LOGGED, Duration::from_secs(10));
    client.subscribe_all();
    client.read_to_end(RUN_LIMIT);
    common::wait_bounded(&mut supervisor, RUN_LIMIT, "the run");
    let status = common::wait_bounded(&mut monitor, Duration::from_secs(20), "the monitor");
    let (out, err) = test.log("monitor");
    assert!(status.success(), "{status:?}\n{out}\n{err}");
    assert_channels_are_the_logs(&client, &test);
    assert_client_saw_the_log(&client, &test, 400);
    test.assert_left_nothing();
}

#[test]
fn what_a_client_sends_is_refused_counted_and_never_reaches_the_run() {
    let test = TestRun::new("foxglove-refuse");
    let (mut supervisor, mut monitor, mut client) = watched_run(&test, 1);
    // While the run goes: a publish on the command's own topic, a parameter write, garbage text and binary frames.
    client.publish("/command", br#"{"tick": 5, "v": 100.0, "w": 100.0}"#);
    client.set_parameter("seed", "7");
    client.send_raw(tungstenite::Message::text("not the protocol"));
    client.send_raw(tungstenite::Message::binary(vec![0xee, 1, 2, 3]));
    client.read_to_end(RUN_LIMIT);
    common::wait_bounded(&mut supervisor, RUN_LIMIT, "the run");
    let status = common::wait_bounded(&mut monitor, Duration::from_secs(20), "the monitor");
    let (out, err) = test.log("monitor");
    assert!(status.success(), "{status:?}\n{out}\n{err}");

    // The parameter write was answered with the values unchanged.
    let values = client
        .replies
        .iter()
        .find(|r| r["op"] == "parameterValues" && r["id"] == "set-1")
        .expect("the write answered");
    assert_ne!(values["parameters"][0]["value"], "7", "{values}");
    // The advertisement, its message, the write and the two garbage frames: five refusals.
    assert!(out.contains("5 client input(s) refused"), "{out}");
    let errors = client
        .replies
        .iter()
        .filter(|r| r["op"] == "status")
        .count();
    assert!(
        errors >= 4,
        "the publish and the garbage answered with errors: {:?}",
        client.replies
    );
    // Nothing the client sent reached the run: every tick has the controller's one command,
    // and what the client received of it is what the run logged.
    test.assert_every_tick_logged_and_only_the_runs_commands_applied(400);
    assert_client_saw_the_log(&client, &test, 400);
    let commands = client.on("/command");
    assert!(
        commands.iter().all(|m| json(m)["v"] != 100.0),
        "the client's command is nowhere"
    );
    test.assert_left_nothing();
}

/// Side B: `monitor --remote --foxglove` as on another machine (a private /dev/shm).
fn start_remote_foxglove(test: &TestRun, endpoint: &str) -> Child {
    let mut command = common::side_b_monitor(&[
        "--run",
        &test.name,
        "--remote",
        endpoint,
        "--wait",
        "30",
        "--foxglove",
        "127.0.0.1:0",
    ]);
    test.spawn_logged(&mut command, "side-b")
}

#[test]
#[cfg(feature = "remote")]
fn a_remote_source_serves_the_same() {
    let test = TestRun::new("foxglove-remote");
    let endpoint = {
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        format!("tcp/127.0.0.1:{}", listener.local_addr().unwrap().port())
    };
    let mut supervisor = test.spawn_logged(
        test.supervisor("5").args(["--remote", &endpoint]),
        "supervisor",
    );
    let mut side_b = start_remote_foxglove(&test, &endpoint);
    let address = served_address(&test, "side-b");
    let mut client = FoxgloveClient::connect(address, Duration::from_secs(10));
    client.await_channels(&LOGGED, Duration::from_secs(10));
    client.subscribe_all();
    client.read_to_end(RUN_LIMIT);
    let status = common::wait_bounded(&mut supervisor, RUN_LIMIT, "the run");
    assert!(status.success(), "{:?}", test.log("supervisor"));
    let status = common::wait_bounded(&mut side_b, Duration::from_secs(20), "side B");
    let (out, err) = test.log("side-b");
    assert!(status.success(), "side B: {status:?}\n{out}\n{err}");
    assert!(
        out.contains("through its bridge at tcp/127.0.0.1:"),
        "{out}"
    );

    test.assert_every_tick_logged_and_only_the_runs_commands_applied(500);
    assert_channels_are_the_logs(&client, &test);
    let first = assert_client_saw_the_log(&client, &test, 500);
    assert!(first < 250, "served from tick {first}");
    test.assert_left_nothing();
}

#[test]
fn the_python_example_clients_count_every_pose_of_the_run() {
    // examples/python/foxglove_clients.py: another client, on the documented protocol alone.
    let python = common::venv_python();
    let test = TestRun::new("foxglove-py");
    let port = common::free_port();
    let address = format!("127.0.0.1:{port}");
    let mut supervisor = test.spawn_logged(&mut test.supervisor("3"), "supervisor");
    let mut monitor = test.spawn_logged(
        binary("monitor").args(["--run", &test.name, "--wait", "30", "--foxglove", &address]),
        "monitor",
    );
    let mut clients = test.spawn_logged(
        Command::new(python)
            .arg(common::repo_file("examples/python/foxglove_clients.py"))
            .arg(format!("ws://{address}"))
            .args(["--clients", "2"]),
        "clients",
    );
    assert!(common::wait_bounded(&mut supervisor, RUN_LIMIT, "the run").success());
    assert!(common::wait_bounded(&mut monitor, Duration::from_secs(20), "the monitor").success());
    let status = common::wait_bounded(&mut clients, Duration::from_secs(30), "the clients");
    let (out, err) = test.log("clients");
    assert!(status.success(), "{out}\n{err}");
    let report: serde_json::Value = serde_json::from_str(&out).expect("one JSON object");
    for client in report["clients"].as_array().unwrap() {
        let first = client["first_pose"].as_u64().expect("poses received");
        assert_eq!(client["last_pose"], 299, "{client}");
        assert_eq!(
            client["topics"]["/pose"]["messages"],
            300 - first,
            "{client}"
        );
        let topics = client["topics"].as_object().unwrap();
        for topic in LOGGED.iter().chain(&SCENE) {
            assert!(topics.contains_key(*topic), "{topic} in {client}");
        }
    }
    test.assert_left_nothing();
}

#[test]
fn an_address_that_cannot_be_served_is_refused_before_any_run() {
    let test = TestRun::new("foxglove-bad");
    let out = common::run(binary("monitor").args(["--run", &test.name, "--foxglove", "localhost"]));
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    let err = common::text(&out.stderr);
    assert!(
        err.contains("--foxglove localhost: not an ADDR:PORT"),
        "{err}"
    );
    // A port in use is said at once, though no run is there and --wait would wait for one.
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let address = taken.local_addr().unwrap().to_string();
    let out = common::run_bounded(
        binary("monitor").args(["--run", &test.name, "--wait", "60", "--foxglove", &address]),
        Duration::from_secs(20),
    );
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    let err = common::text(&out.stderr);
    assert!(
        err.contains(&format!("--foxglove {address}: cannot serve there")),
        "{err}"
    );
    test.assert_left_nothing();
}

#[test]
fn sigterm_ends_the_server_and_leaves_the_run_alone() {
    let test = TestRun::new("foxglove-term");
    let (mut supervisor, mut monitor, mut client) = watched_run(&test, 50);
    common::send_signal(monitor.id(), libc::SIGTERM);
    let status = common::wait_bounded(&mut monitor, Duration::from_secs(10), "the monitor");
    let (out, err) = test.log("monitor");
    assert!(status.success(), "{status:?}\n{out}\n{err}");
    assert!(out.contains("to 1 client(s), at most 1 at once"), "{out}");
    client.read_to_end(Duration::from_secs(10));
    assert!(common::wait_bounded(&mut supervisor, RUN_LIMIT, "the run").success());
    test.assert_every_tick_logged_and_only_the_runs_commands_applied(400);
    let last = json(client.on("/pose").last().unwrap())["tick"]
        .as_u64()
        .unwrap();
    assert!(
        last < 399,
        "the client's last pose ({last}) came before the run's end"
    );
    test.assert_left_nothing();
}
