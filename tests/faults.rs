//! Faults injected into the real process set: a child killed with SIGKILL mid-run, everything
//! killed and the run started again under the same name, a second controller for a running run,
//! a damaged transport file. What other users can do to a run: tests/adversary.rs.

mod common;

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use common::{TestRun, binary, repo_file, run_bounded, send_signal, text, wait_bounded};

const PAPER: &str = "configs/paper.toml";
/// Every wait on a process of these tests is bounded by one of these.
const STOP_TIMEOUT: Duration = Duration::from_secs(15);
const START_TIMEOUT: Duration = Duration::from_secs(30);
const RUN_TIMEOUT: Duration = Duration::from_secs(90);
const CHILDREN: [&str; 4] = ["logger", "controller", "reference", "plant"];

fn supervisor(test: &TestRun, out: &Path, extra: &[&str]) -> Command {
    let mut command = binary("supervisor");
    command
        .arg(PAPER)
        .args(["--run", &test.name, "--out"])
        .arg(out)
        .args(extra);
    command
}

/// A real-time run of `duration` seconds with its four children up, `settle_ms` after they are.
fn running_set(test: &TestRun, duration: &str, settle_ms: u64) -> std::process::Child {
    let mut command = supervisor(test, &test.out(), &["--duration", duration]);
    let child = test.spawn_logged(&mut command, "supervisor");
    test.wait_for_processes(&CHILDREN, START_TIMEOUT);
    std::thread::sleep(Duration::from_millis(settle_ms));
    child
}

/// trace.csv parses: the header, then rows of 19 numeric cells with ticks 0, 1, 2, ...
fn trace_rows(test: &TestRun) -> usize {
    let trace = test.read("trace.csv");
    let mut lines = trace.lines();
    let header = lines.next().expect("trace.csv has a header");
    assert!(header.starts_with("tick,t,x,y,theta"), "{header}");
    let mut rows = 0;
    for (i, line) in lines.enumerate() {
        let cells: Vec<&str> = line.split(',').collect();
        assert_eq!(cells.len(), 19, "row {i}: {line}");
        assert_eq!(cells[0].parse::<usize>().ok(), Some(i), "row {i}: {line}");
        for cell in &cells {
            assert!(cell.parse::<f64>().is_ok(), "row {i}: `{cell}` in {line}");
        }
        rows += 1;
    }
    rows
}

/// SIGKILL to one child of a real-time run: the supervisor names it and how it ended, stops the
/// others, removes every file of the run and exits 1; the logger's partial trace is readable.
fn kill_one_child_mid_run(victim: &str) {
    let test = TestRun::new(&format!("kill-{victim}"));
    let mut supervisor = running_set(&test, "5", 1500);
    assert!(
        supervisor.try_wait().unwrap().is_none(),
        "the run ended before the fault: {:?}",
        test.log("supervisor")
    );
    let pid = test.process(victim).expect("victim running");
    send_signal(pid, libc::SIGKILL);
    let status = wait_bounded(&mut supervisor, STOP_TIMEOUT, "supervisor after the fault");
    let (stdout, stderr) = test.log("supervisor");
    assert_eq!(status.code(), Some(1), "{stdout}{stderr}");
    let expected = format!("{victim} (pid {pid}) ended unexpectedly: killed by signal 9 (SIGKILL)");
    assert!(stderr.contains(&expected), "no `{expected}` in: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    test.assert_left_nothing();
    let rows = trace_rows(&test);
    assert!((50..500).contains(&rows), "{rows} rows after ~1.5 s of 5 s");
    let summary: serde_json::Value = serde_json::from_str(&test.read("summary.json")).unwrap();
    assert_eq!(summary["completed"], false);
    assert_eq!(summary["ticks"].as_u64(), Some(rows as u64));
}

#[test]
fn plant_killed_mid_run_stops_the_run_cleanly() {
    kill_one_child_mid_run("plant");
}

#[test]
fn reference_killed_mid_run_stops_the_run_cleanly() {
    kill_one_child_mid_run("reference");
}

/// `configs/paper.toml` with `timing.duration_s` set, written into `dir`.
fn paper_with_duration(dir: &Path, duration_s: f64) -> std::path::PathBuf {
    let text = std::fs::read_to_string(repo_file(PAPER)).unwrap();
    assert!(text.contains("duration_s = 25.0"));
    let path = dir.join("short.toml");
    std::fs::write(
        &path,
        text.replacen(
            "duration_s = 25.0",
            &format!("duration_s = {duration_s:?}"),
            1,
        ),
    )
    .unwrap();
    path
}

#[test]
fn after_everything_is_killed_the_same_run_starts_clean_and_matches_sim() {
    let test = TestRun::new("killall");
    let first_out = test.dir.path().join("first");
    let mut first = test.spawn_logged(&mut supervisor(&test, &first_out, &[]), "first");
    test.wait_for_processes(&CHILDREN, START_TIMEOUT);
    std::thread::sleep(Duration::from_millis(1000));
    let mut victims = test.named_processes();
    assert_eq!(
        victims.len(),
        5,
        "supervisor and four children: {victims:?}"
    );
    // The supervisor last: killed first, it would have the kernel SIGTERM its children, which
    // would then end cleanly instead of being killed.
    victims.sort_by_key(|(pid, _)| *pid == first.id());
    for (pid, _) in &victims {
        send_signal(*pid, libc::SIGKILL);
    }
    let status = wait_bounded(&mut first, STOP_TIMEOUT, "killed supervisor");
    assert_eq!(
        std::os::unix::process::ExitStatusExt::signal(&status),
        Some(9)
    );
    common::wait_until(STOP_TIMEOUT, "every killed process gone", || {
        test.processes().is_empty()
    });
    let stale = test.files();
    assert!(
        !stale.is_empty(),
        "SIGKILL leaves the run's iceoryx2 files behind"
    );

    // The same run name again, in lockstep for 2 s.
    let second = run_bounded(
        &mut supervisor(
            &test,
            &test.out(),
            &["--lockstep", "--duration", "2", "--seed", "7"],
        ),
        RUN_TIMEOUT,
    );
    let stderr = text(&second.stderr);
    assert!(second.status.success(), "{}{stderr}", text(&second.stdout));
    assert!(
        stderr.contains("stale resource(s) of an earlier run"),
        "the supervisor says it cleaned up: {stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    let short = paper_with_duration(test.dir.path(), 2.0);
    let lines = assert_trace_is_sims(
        &test,
        &short,
        "7",
        "lockstep after the restart differs from sim",
    );
    assert_eq!(lines, 201);
    test.assert_left_nothing();
}

/// A SIGKILLed supervisor takes its set with it: each child gets SIGTERM from the kernel and
/// ends its part as on Ctrl-C (the plant announces the run interrupted, the logger writes the
/// summary), instead of running unsupervised to the planned end.
#[test]
fn children_end_with_their_supervisor_when_it_is_killed() {
    let test = TestRun::new("orphans");
    let mut supervisor = running_set(&test, "600", 1500);
    send_signal(supervisor.id(), libc::SIGKILL);
    wait_bounded(&mut supervisor, STOP_TIMEOUT, "killed supervisor");
    common::wait_until(
        STOP_TIMEOUT,
        "every child of the killed supervisor gone",
        || test.processes().is_empty(),
    );
    let summary = test.summary();
    assert_eq!(summary["interrupted"], true, "{summary}");
    assert_eq!(summary["completed"], false, "{summary}");
    // The logger waited for the plant's word, so the folder says how the run ended.
    assert_eq!(summary["run_state"], "interrupted", "{summary}");
    let rows = trace_rows(&test);
    assert!(
        rows > 100 && rows < 60_000,
        "{rows} rows: the run ended early"
    );
    // The folder ends as documented, with nothing of the machinery in it: the room the
    // supervisor kept back for the summary went to the summary.
    assert!(
        !test.out().join(".summary-reserve").exists(),
        "{:?}",
        common::names_starting_with(&test.out(), ".")
    );
}

/// Runs `sim` on `config` with `seed`; returns its trace.csv.
/// Asserts that the run's trace.csv is the one `sim CONFIG --seed SEED` writes (`what` when it
/// is not); its lines.
fn assert_trace_is_sims(test: &TestRun, config: &Path, seed: &str, what: &str) -> usize {
    let out = test.dir.path().join("sim");
    let sim = run_bounded(
        binary("sim")
            .arg(config)
            .args(["--seed", seed, "--out"])
            .arg(&out),
        RUN_TIMEOUT,
    );
    assert!(sim.status.success(), "{}", text(&sim.stderr));
    let sim_trace = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    assert_eq!(test.read("trace.csv"), sim_trace, "{what}");
    sim_trace.lines().count()
}

#[test]
fn a_second_controller_is_refused_and_the_run_goes_on() {
    // Lockstep, so that "not disturbed" can be checked to the bit: the trace must equal sim's.
    // 300 s of ticks take a few seconds, time enough for the intruder.
    let test = TestRun::new("two-ctl");
    let long = paper_with_duration(test.dir.path(), 300.0);
    let mut supervisor = binary("supervisor");
    supervisor
        .arg(&long)
        .args(["--run", &test.name, "--lockstep", "--seed", "3", "--out"])
        .arg(test.out());
    let mut supervisor = test.spawn_logged(&mut supervisor, "supervisor");
    test.wait_for_processes(&CHILDREN, START_TIMEOUT);
    let first = test.process("controller").unwrap();
    let intruder = run_bounded(
        binary("controller").args([PAPER, "--run", &test.name]),
        STOP_TIMEOUT,
    );
    let stderr = text(&intruder.stderr);
    assert!(
        supervisor.try_wait().unwrap().is_none(),
        "the run ended before the intruder was done; make it longer"
    );
    assert!(
        !intruder.status.success(),
        "the second controller must not run"
    );
    assert!(
        stderr.contains(&format!("run `{}` already has a controller", test.name)),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "one line: {stderr}");
    assert_eq!(
        test.process("controller"),
        Some(first),
        "the first one still runs"
    );

    let status = wait_bounded(&mut supervisor, RUN_TIMEOUT, "supervisor");
    let (stdout, stderr) = test.log("supervisor");
    assert!(status.success(), "{stdout}{stderr}");
    let summary: serde_json::Value = serde_json::from_str(&test.read("summary.json")).unwrap();
    assert_eq!(summary["run_state"], "finished");
    assert_eq!(summary["missing_ticks"], 0);
    assert_eq!(summary["ticks"], 30_000);
    assert_trace_is_sims(&test, &long, "3", "the run was disturbed");
    test.assert_left_nothing();
}

/// A damaged node counter (emptied: iceoryx2 then waits on it without end, deaf to signals)
/// stops the run within seconds of a restart that needs it, naming the file, and the folder
/// still gets its summary.
#[test]
fn a_damaged_node_counter_stops_the_run_naming_it_instead_of_hanging() {
    let test = TestRun::new("damaged");
    let mut supervisor = running_set(&test, "600", 1000);
    let counter = test
        .files()
        .into_iter()
        .find(|f| f.to_string_lossy().ends_with(".global_mgmt"))
        .expect("the run's node counter");
    std::fs::OpenOptions::new()
        .write(true)
        .open(&counter)
        .and_then(|file| file.set_len(0))
        .expect("the test empties the node counter");
    send_signal(test.process("controller").unwrap(), libc::SIGKILL);
    let status = wait_bounded(
        &mut supervisor,
        Duration::from_secs(45),
        "supervisor after a damaged node counter",
    );
    let (_, stderr) = test.log("supervisor");
    assert_eq!(status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!("{} is 0 bytes", counter.display())),
        "{stderr}"
    );
    assert!(test.processes().is_empty(), "{:?}", test.named_processes());
    let summary = test.summary();
    assert_eq!(summary["completed"], false, "{summary}");
}

#[test]
fn a_run_survives_its_stdout_being_closed() {
    // `supervisor | head -1`: the reader goes away after the first line.
    use std::io::BufRead;
    let test = TestRun::new("stdout-gone");
    let stderr = std::fs::File::create(test.dir.path().join("supervisor.stderr")).unwrap();
    let mut supervisor = supervisor(&test, &test.out(), &["--duration", "3"])
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(stderr)
        .spawn()
        .unwrap();
    let mut first = String::new();
    let mut stdout = std::io::BufReader::new(supervisor.stdout.take().unwrap());
    stdout.read_line(&mut first).unwrap();
    assert!(
        first.starts_with(&format!("run `{}`", test.name)),
        "{first}"
    );
    drop(stdout);
    let status = wait_bounded(&mut supervisor, RUN_TIMEOUT, "supervisor without a reader");
    let (_, stderr) = test.log("supervisor");
    assert!(status.success(), "{status:?}: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let summary: serde_json::Value = serde_json::from_str(&test.read("summary.json")).unwrap();
    assert_eq!(summary["run_state"], "finished");
    assert_eq!(summary["ticks"], 300);
    test.assert_left_nothing();
}

#[test]
fn a_controller_program_that_does_not_exist_stops_the_start_and_leaves_no_folder() {
    let test = TestRun::new("no-prog");
    let text_of = std::fs::read_to_string(repo_file(PAPER)).unwrap();
    let slot = "controller = { action = \"restart\", max_restarts = 3 }";
    assert!(text_of.contains(slot), "paper.toml's controller slot moved");
    let config = test.dir.path().join("no-prog.toml");
    std::fs::write(
        &config,
        text_of.replace(
            slot,
            "controller = { action = \"stop\", command = [\"no-such-program-of-this-test\"] }",
        ),
    )
    .unwrap();
    let out = run_bounded(
        binary("supervisor")
            .arg(&config)
            .args(["--run", &test.name, "--duration", "1", "--out"])
            .arg(test.out()),
        RUN_TIMEOUT,
    );
    let stderr = text(&out.stderr);
    assert_ne!(out.status.code(), Some(0), "{stderr}");
    assert!(stderr.contains("no-such-program-of-this-test"), "{stderr}");
    assert!(
        !test.out().exists(),
        "a set that never started left {:?}",
        std::fs::read_dir(test.out())
            .map(|d| d.flatten().map(|e| e.file_name()).collect::<Vec<_>>())
    );
    test.assert_left_nothing();
}
