//! Bad input of every kind: scenario text mutated at random (no panic, every error one line that
//! names the file), command-line misuse of every binary (exit 2 with a usage or run-name error),
//! and bad samples fed to the real controller process (rejected and counted, loop intact).

mod common;

use std::path::Path;
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use common::{TestRun, binary, run_bounded, text};
use neuroadaptive::config::Scenario;
use proptest::prelude::*;
use proptest::test_runner::{Config as ProptestConfig, TestCaseError, TestRunner};

const PAPER_TEXT: &str = include_str!("../configs/paper.toml");
const FUZZED_FILE: &str = "fuzzed/paper.toml";
const TIMEOUT: Duration = Duration::from_secs(30);

/// Inputs tried and how many were rejected, over every fuzz test of this file.
static TRIED: AtomicUsize = AtomicUsize::new(0);
static REJECTED: AtomicUsize = AtomicUsize::new(0);

/// The property for any text: parsing returns (never panics); an error renders as one line that
/// starts with the file name; an accepted scenario survives the round trip through scenario.toml
/// (what the supervisor hands its children) and its timing converts without a panic.
fn parses_without_panic(text: &str) -> Result<(), TestCaseError> {
    TRIED.fetch_add(1, Ordering::Relaxed);
    match Scenario::from_toml(text, Path::new(FUZZED_FILE)) {
        Err(error) => {
            REJECTED.fetch_add(1, Ordering::Relaxed);
            let line = error.to_string();
            prop_assert!(
                !line.contains('\n') && !line.contains('\r'),
                "not one line: {line:?}"
            );
            prop_assert!(line.starts_with(FUZZED_FILE), "file not named: {line}");
            prop_assert!(line.len() > FUZZED_FILE.len() + 2, "no reason: {line}");
        }
        Ok(scenario) => {
            let written = toml::to_string(&scenario);
            prop_assert!(
                written.is_ok(),
                "{scenario:?} cannot be written back: {written:?}"
            );
            let again = Scenario::from_toml(&written.unwrap(), Path::new("again.toml"));
            prop_assert_eq!(again.as_ref(), Ok(&scenario), "round trip");
            prop_assert!(Duration::try_from_secs_f64(scenario.timing.period_s).is_ok());
            prop_assert!(Duration::try_from_secs_f64(scenario.realtime.lockstep_timeout_s).is_ok());
            prop_assert!(scenario.ticks() <= neuroadaptive::config::MAX_TICKS);
        }
    }
    Ok(())
}

fn runner(cases: u32) -> TestRunner {
    TestRunner::new(ProptestConfig {
        cases,
        failure_persistence: None,
        ..ProptestConfig::default()
    })
}

/// Bytes worth inserting into TOML: its syntax, digits, signs, whitespace, and anything at all.
fn interesting_byte() -> impl Strategy<Value = u8> {
    prop_oneof![
        3 => prop::sample::select(b"[]{}=\"'.,#\n\r\t -+_0123456789eEinfa\\".to_vec()),
        1 => any::<u8>(),
    ]
}

#[derive(Debug, Clone)]
enum ByteEdit {
    Replace(usize, u8),
    Insert(usize, u8),
    Delete(usize),
}

fn byte_edit() -> impl Strategy<Value = ByteEdit> {
    let at = 0..PAPER_TEXT.len();
    prop_oneof![
        (at.clone(), interesting_byte()).prop_map(|(i, b)| ByteEdit::Replace(i, b)),
        (at.clone(), interesting_byte()).prop_map(|(i, b)| ByteEdit::Insert(i, b)),
        at.prop_map(ByteEdit::Delete),
    ]
}

#[test]
fn random_byte_mutations_of_the_paper_config_never_panic() {
    let mut runner = runner(10_000);
    runner
        .run(&prop::collection::vec(byte_edit(), 1..8), |edits| {
            let mut bytes = PAPER_TEXT.as_bytes().to_vec();
            for edit in edits {
                let last = bytes.len() - 1;
                match edit {
                    ByteEdit::Replace(i, b) => bytes[i.min(last)] = b,
                    ByteEdit::Insert(i, b) => bytes.insert(i.min(last + 1), b),
                    ByteEdit::Delete(i) => {
                        bytes.remove(i.min(last));
                    }
                }
            }
            parses_without_panic(&String::from_utf8_lossy(&bytes))
        })
        .unwrap();
}

#[derive(Debug, Clone)]
enum LineEdit {
    Delete(usize),
    Duplicate(usize),
    Swap(usize, usize),
    Replace(usize, String),
    Truncate(usize),
}

#[test]
fn random_line_mutations_of_the_paper_config_never_panic() {
    let lines = PAPER_TEXT.lines().count();
    let line = || 0..lines;
    let edit = prop_oneof![
        line().prop_map(LineEdit::Delete),
        line().prop_map(LineEdit::Duplicate),
        (line(), line()).prop_map(|(a, b)| LineEdit::Swap(a, b)),
        (line(), "[ -~]{0,40}").prop_map(|(a, s)| LineEdit::Replace(a, s)),
        (line(), "[a-z_.]{1,12} = [-+0-9.eE]{1,10}").prop_map(|(a, s)| LineEdit::Replace(a, s)),
        (line(), "\\[{1,2}[a-z_.]{0,20}\\]{1,2}").prop_map(|(a, s)| LineEdit::Replace(a, s)),
        line().prop_map(LineEdit::Truncate),
    ];
    let mut runner = runner(10_000);
    runner
        .run(&prop::collection::vec(edit, 1..5), |edits| {
            let mut lines: Vec<String> = PAPER_TEXT.lines().map(String::from).collect();
            for edit in edits {
                let n = lines.len().max(1);
                match edit {
                    LineEdit::Delete(i) if !lines.is_empty() => {
                        lines.remove(i % n);
                    }
                    LineEdit::Duplicate(i) if !lines.is_empty() => {
                        let copy = lines[i % n].clone();
                        lines.insert(i % n, copy);
                    }
                    LineEdit::Swap(a, b) if !lines.is_empty() => lines.swap(a % n, b % n),
                    LineEdit::Replace(i, s) if !lines.is_empty() => lines[i % n] = s,
                    LineEdit::Truncate(i) => lines.truncate(i),
                    _ => {}
                }
            }
            parses_without_panic(&lines.join("\n"))
        })
        .unwrap();
}

/// Every leaf of the paper's config as a path of keys and array indices.
#[derive(Debug, Clone, PartialEq)]
enum Step {
    Key(String),
    Index(usize),
}

fn leaves(value: &toml::Value, path: Vec<Step>, out: &mut Vec<Vec<Step>>) {
    match value {
        toml::Value::Table(table) => {
            for (key, inner) in table {
                let mut next = path.clone();
                next.push(Step::Key(key.clone()));
                leaves(inner, next, out);
            }
        }
        toml::Value::Array(items) => {
            for (i, inner) in items.iter().enumerate() {
                let mut next = path.clone();
                next.push(Step::Index(i));
                leaves(inner, next, out);
            }
        }
        _ => {}
    }
    // Every table, array and scalar is itself a place to put a wrong value.
    if !path.is_empty() {
        out.push(path);
    }
}

fn at_path<'a>(root: &'a mut toml::Value, path: &[Step]) -> &'a mut toml::Value {
    path.iter().fold(root, |value, step| match step {
        Step::Key(key) => &mut value[key.as_str()],
        Step::Index(i) => &mut value[*i],
    })
}

/// Any TOML value: every scalar kind with edge cases, and arrays and tables of them.
fn toml_value() -> impl Strategy<Value = toml::Value> {
    let float = prop_oneof![
        any::<f64>(),
        prop::sample::select(vec![
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.999_999_999,
            1.000_000_001,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MIN_POSITIVE,
            f64::MAX,
            f64::MIN,
            1e-300,
            1e300,
        ]),
    ];
    let integer = prop_oneof![
        any::<i64>(),
        prop::sample::select(vec![
            0i64,
            1,
            -1,
            1024,
            1025,
            i64::MAX,
            i64::MIN,
            u32::MAX as i64 + 1
        ]),
    ];
    let leaf = prop_oneof![
        float.prop_map(toml::Value::Float),
        integer.prop_map(toml::Value::Integer),
        any::<bool>().prop_map(toml::Value::Boolean),
        ".{0,12}".prop_map(toml::Value::String),
        prop::sample::select(vec!["adaptive", "nominal", "Adaptive", ""])
            .prop_map(|s| toml::Value::String(s.into())),
        Just(toml::Value::Datetime(
            "1979-05-27T07:32:00Z".parse().unwrap()
        )),
    ];
    leaf.prop_recursive(3, 16, 4, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..4).prop_map(toml::Value::Array),
            prop::collection::btree_map("[a-z_]{1,8}", inner, 0..3)
                .prop_map(|m| toml::Value::Table(m.into_iter().collect())),
        ]
    })
}

#[test]
fn random_values_for_every_field_never_panic() {
    let paper: toml::Value = toml::from_str(PAPER_TEXT).unwrap();
    let mut paths = Vec::new();
    leaves(&paper, Vec::new(), &mut paths);
    assert!(paths.len() >= 38, "{} paths", paths.len());
    for path in &paths {
        let mut runner = runner(500);
        runner
            .run(&toml_value(), |value| {
                let mut edited = paper.clone();
                *at_path(&mut edited, path) = value;
                let Ok(text) = toml::to_string(&edited) else {
                    return Ok(()); // not writable as TOML (e.g. a table after a value)
                };
                parses_without_panic(&text)
            })
            .unwrap_or_else(|e| panic!("{path:?}: {e}"));
        // And without the field, and with an unknown key beside it.
        let mut edited = paper.clone();
        let (last, parent) = path.split_last().unwrap();
        if let (Step::Key(key), toml::Value::Table(table)) = (last, at_path(&mut edited, parent)) {
            table.remove(key);
            parses_without_panic(&toml::to_string(&edited).unwrap()).unwrap();
            let mut edited = paper.clone();
            if let toml::Value::Table(table) = at_path(&mut edited, parent) {
                table.insert(format!("{key}_typo"), toml::Value::Integer(1));
            }
            parses_without_panic(&toml::to_string(&edited).unwrap()).unwrap();
        }
    }
}

#[test]
fn pathological_texts_never_panic() {
    let deep_array = format!("seed = {}", "[".repeat(100_000));
    let deep_table = format!("seed = {}", "{a=".repeat(100_000));
    let huge = "x".repeat(5_000_000);
    let cases: Vec<String> = vec![
        String::new(),
        "\u{feff}".into(),
        "\0\0\0".into(),
        "seed = 0\n".into(),
        deep_array,
        deep_table,
        huge,
        format!("{PAPER_TEXT}\n{PAPER_TEXT}"),
        PAPER_TEXT.replace("seed = 0", "seed = 99999999999999999999"),
        PAPER_TEXT.replace("seed = 0", "seed = -1"),
        PAPER_TEXT.replace("period_s = 0.01", "period_s = 1e-300"),
        PAPER_TEXT.replace("period_s = 0.01", "period_s = 1e300"),
        PAPER_TEXT.replace("duration_s = 25.0", "duration_s = 1e300"),
        PAPER_TEXT.replace("lockstep_timeout_s = 5.0", "lockstep_timeout_s = 1e300"),
        PAPER_TEXT.replace("hidden_f = 18", "hidden_f = 1e3"),
        PAPER_TEXT.replace("poles = [-0.4, 0.95, 0.95]", "poles = [-0.4, 0.95]"),
        PAPER_TEXT.replace(
            "poles = [-0.4, 0.95, 0.95]",
            "poles = [-0.4, 0.95, 0.95, 0.1]",
        ),
        PAPER_TEXT.replace("[timing]", "[timing]\n[timing]"),
        PAPER_TEXT.replace("[[plant.model_changes]]", "[plant.model_changes]"),
        PAPER_TEXT.replace("\n", "\r\n"),
        PAPER_TEXT.replace("\n", "\r"),
        PAPER_TEXT.replace("kind = \"adaptive\"", "kind = \"ad\u{e9}aptive\u{2028}\""),
    ];
    for case in &cases {
        parses_without_panic(case).unwrap_or_else(|e| panic!("{e}"));
    }
}

#[test]
fn zz_report_how_many_inputs_were_tried() {
    // Runs last in name order when the tests run on one thread; otherwise a lower bound.
    eprintln!(
        "config fuzz: {} inputs tried so far, {} rejected",
        TRIED.load(Ordering::Relaxed),
        REJECTED.load(Ordering::Relaxed)
    );
}

// ---------------------------------------------------------------------------------------------
// Command lines.

const BINARIES: [&str; 7] = [
    "supervisor",
    "plant",
    "reference",
    "controller",
    "logger",
    "latency",
    "sim",
];
/// The binaries that join a run by name (`sim` has no `--run`).
const RUN_BINARIES: [&str; 6] = [
    "supervisor",
    "plant",
    "reference",
    "controller",
    "logger",
    "latency",
];

fn assert_usage_error(program: &str, args: &[&str], expect: &str) {
    let out = run_bounded(binary(program).args(args), TIMEOUT);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{program} {args:?}: {stderr}");
    assert!(
        stderr.contains(expect),
        "{program} {args:?}: no `{expect}` in {stderr}"
    );
    assert!(!stderr.contains("panicked"), "{program} {args:?}: {stderr}");
}

#[test]
fn an_unknown_flag_is_a_usage_error_for_every_binary() {
    for program in BINARIES {
        for flag in ["--no-such-flag", "-Z", "--run-name=x"] {
            assert_usage_error(
                program,
                &["configs/paper.toml", flag],
                &format!("unexpected argument '{}'", flag.split('=').next().unwrap()),
            );
        }
        // A usage error says how to call the program.
        assert_usage_error(program, &["configs/paper.toml", "--bogus"], "Usage:");
    }
    assert_usage_error(
        "sim",
        &["configs/paper.toml", "--run", "main"],
        "unexpected argument '--run'",
    );
}

#[test]
fn every_program_says_its_version() {
    for program in BINARIES.iter().chain(&["monitor", "bridge"]) {
        let out = run_bounded(binary(program).arg("--version"), TIMEOUT);
        assert!(
            out.status.success(),
            "{program} --version: {}",
            text(&out.stderr)
        );
        assert_eq!(
            text(&out.stdout).trim(),
            format!("{program} {}", env!("CARGO_PKG_VERSION")),
            "{program}"
        );
    }
}

/// `command` exits 2 with a message that names `rule`.
fn assert_refused(command: &mut Command, what: &str, rule: &str) {
    let out = run_bounded(command, TIMEOUT);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{what}: {stderr}");
    assert!(
        stderr.contains(rule),
        "{what}: the rule is not named: {stderr}"
    );
}

#[test]
fn a_run_name_iceoryx2_cannot_take_is_refused_by_every_binary() {
    let too_long = "x".repeat(41);
    let forty = "y".repeat(40);
    for program in RUN_BINARIES {
        for name in [
            "a_b",
            "a/b",
            too_long.as_str(),
            "",
            "a.b",
            "sp ace",
            "\u{e9}t\u{e9}",
            "a\nb",
        ] {
            let dir = tempfile::tempdir().unwrap();
            let out_dir = dir.path().join("out");
            let mut command = binary(program);
            command.args(["configs/paper.toml", "--run", name]);
            if matches!(program, "supervisor" | "logger") {
                command.arg("--out").arg(&out_dir);
            }
            let what = format!("{program} --run {name:?}");
            assert_refused(
                &mut command,
                &what,
                "is not valid: use 1 to 40 ASCII letters, digits and '-'",
            );
            assert!(
                !out_dir.exists(),
                "{program} made a run folder for a bad name"
            );
        }
        // A name that starts with '-' would read as a flag where it is passed on.
        for name in ["-x", "--lockstep", "-"] {
            let run = format!("--run={name}");
            let mut command = binary(program);
            command.args(["configs/paper.toml", &run]);
            assert_refused(
                &mut command,
                &format!("{program} {run}"),
                "not starting with '-'",
            );
        }
        // 40 characters is the limit, not past it: the name passes its check and the program
        // gets as far as the config (which is missing here).
        let out = run_bounded(
            binary(program).args(["configs/no-such.toml", "--run", &forty]),
            TIMEOUT,
        );
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{program}: {stderr}");
        assert!(
            stderr.contains("configs/no-such.toml"),
            "{program}: {stderr}"
        );
    }
}

#[test]
fn bad_flag_values_are_usage_errors() {
    let cases: &[(&str, &[&str], &str)] = &[
        ("plant", &[], "required"),
        ("sim", &[], "required"),
        // A negative number is the flag's value, refused as such (not clap's tip to pass it
        // after `--`, which would make it the CONFIG).
        (
            "sim",
            &["configs/paper.toml", "--seed", "-1"],
            "invalid value '-1' for '--seed",
        ),
        (
            "supervisor",
            &["configs/paper.toml", "--duration", "-5"],
            "at least one period",
        ),
        (
            "sim",
            &["configs/paper.toml", "--seed=-1"],
            "invalid value '-1' for '--seed",
        ),
        ("sim", &["configs/paper.toml", "--seed", "abc"], "--seed"),
        (
            "sim",
            &["configs/paper.toml", "--seeds", "5-2"],
            "larger than the last",
        ),
        (
            "sim",
            &["configs/paper.toml", "--seeds", "x"],
            "not a range",
        ),
        (
            "sim",
            &["configs/paper.toml", "--seed", "1", "--seeds", "1-2"],
            "cannot be used with",
        ),
        (
            "supervisor",
            &["configs/paper.toml", "--duration", "abc"],
            "--duration",
        ),
        (
            "supervisor",
            &["configs/paper.toml", "--duration", "0"],
            "at least one period",
        ),
        (
            "supervisor",
            &["configs/paper.toml", "--duration", "NaN"],
            "at least one period",
        ),
        (
            "plant",
            &["configs/paper.toml", "--duration=-1"],
            "at least one period",
        ),
        (
            "plant",
            &["configs/paper.toml", "--duration", "inf"],
            "at least one period",
        ),
        (
            "supervisor",
            &["configs/paper.toml", "--duration", "1e12"],
            "at most 10000000 periods",
        ),
        (
            "plant",
            &["configs/paper.toml", "--duration", "1e300"],
            "at most 10000000 periods",
        ),
        (
            "latency",
            &["configs/paper.toml", "--period-ms=-1"],
            "--period-ms",
        ),
        (
            "latency",
            &["configs/paper.toml", "--period-ms", "1e300"],
            "from 0 to 60000",
        ),
        (
            "latency",
            &["configs/paper.toml", "--run", "a_b", "--echo"],
            "run name",
        ),
        ("latency", &["configs/paper.toml", "--ticks=-5"], "--ticks"),
        (
            "controller",
            &["configs/paper.toml", "--seed", "1.5"],
            "--seed",
        ),
        // A soak too short to judge the robot (or to fault it) is refused, not failed at the end.
        (
            "supervisor",
            &["configs/chaos.toml", "--chaos", "1", "--duration", "2"],
            "--chaos needs a run longer than",
        ),
    ];
    for (program, args, expect) in cases {
        assert_usage_error(program, args, expect);
    }
}

// ---------------------------------------------------------------------------------------------
// Samples: the real controller process, fed by this test playing plant and reference.

#[test]
fn the_controller_rejects_and_counts_bad_samples_and_keeps_its_loop() {
    use neuroadaptive::process::bus::{self, Publisher, RunName, Subscriber};
    use neuroadaptive::process::clock::monotonic_ns;
    use neuroadaptive::wire::samples::{self, RunPhase};

    let test = TestRun::new("bad-samples");
    let mut controller = test.spawn_logged(
        binary("controller").args(["configs/paper.toml", "--run", &test.name]),
        "controller",
    );
    // Ready: its subscribers are open (history is one sample deep, so this matters).
    common::wait_until(TIMEOUT, "controller ready", || {
        test.log("controller").0.contains("ready")
    });
    let run = RunName::new(&test.name).unwrap();
    let node = bus::node(&run, "test-harness").unwrap();
    let poses = Publisher::open(&node, &bus::POSE).unwrap();
    // The topic the project's controller pairs its poses with.
    let references = Publisher::open(&node, &bus::REFERENCE_AHEAD).unwrap();
    let states = Publisher::open(&node, &bus::RUN_STATE).unwrap();
    let statuses = Subscriber::open(&node, &bus::STATUS).unwrap();
    let state = |phase: RunPhase| samples::RunState {
        stamp_ns: monotonic_ns(),
        state: phase.code(),
        ..Default::default()
    };
    states.send(state(RunPhase::Running)).unwrap();

    let scenario = Scenario::load(&common::repo_file("configs/paper.toml")).unwrap();
    let mut generator = neuroadaptive::paper::reference::ReferenceGenerator::new(
        &scenario.reference,
        scenario.timing.period_s,
    );
    let start = neuroadaptive::paper::plant::initial_pose(&scenario);
    let pose = |tick, stamp_ns| samples::Pose {
        tick,
        stamp_ns,
        x: start.x,
        y: start.y,
        theta: start.theta,
        ..Default::default()
    };
    let next_status = |tick: u64| -> samples::Status {
        let started = std::time::Instant::now();
        loop {
            while let Some(status) = statuses.receive().unwrap() {
                assert!(status.tick <= tick, "status for tick {}", status.tick);
                if status.tick == tick {
                    return status;
                }
            }
            assert!(
                started.elapsed() < Duration::from_secs(10),
                "no status for tick {tick}: {:?}",
                test.log("controller")
            );
            std::thread::sleep(Duration::from_millis(2));
        }
    };
    // Reference `tick`, then the `bad` poses (each must be rejected), then `good`: the
    // controller answers `good`, and its count of rejected inputs has gone up by `rejected`.
    let mut rejected_so_far = 0;
    let mut feed = |bad: &[samples::Pose], good: samples::Pose, rejected: u64| {
        let reference = generator.next_sample();
        assert_eq!(reference.tick, good.tick);
        references
            .send(samples::Reference::from_sample(&reference, monotonic_ns()))
            .unwrap();
        for sample in bad {
            poses.send(*sample).unwrap();
        }
        std::thread::sleep(Duration::from_millis(20));
        poses.send(good).unwrap();
        let status = next_status(good.tick);
        rejected_so_far += rejected;
        assert_eq!(
            status.rejected_inputs, rejected_so_far,
            "tick {}",
            good.tick
        );
        status
    };
    let now = monotonic_ns;
    let ahead = 5_000_000_000; // 5 s
    feed(&[], pose(0, now()), 0);
    feed(&[pose(1, 0)], pose(1, now()), 1); // never stamped
    feed(&[pose(2, now() + ahead)], pose(2, now()), 1); // stamped in the future
    feed(&[pose(1, now()), pose(2, now())], pose(3, now()), 2); // ticks already answered
    feed(&[pose(u64::MAX, 0)], pose(4, now()), 1); // a far-future tick, no stamp
    // A non-finite pose with a good stamp: answered with the last command held, and counted.
    let held = feed(
        &[],
        samples::Pose {
            x: f64::NAN,
            ..pose(5, now())
        },
        1,
    );
    assert_ne!(held.flags & neuroadaptive::paper::flags::INPUT_REJECTED, 0);
    // The loop goes on as if nothing had happened.
    for tick in 6..30 {
        let status = feed(&[], pose(tick, now()), 0);
        assert_eq!(
            status.flags & neuroadaptive::paper::flags::INPUT_REJECTED,
            0
        );
        assert!(status.e.iter().all(|e| e.is_finite()), "{status:?}");
    }
    states.send(state(RunPhase::Finished)).unwrap();
    let exit = common::wait_bounded(&mut controller, TIMEOUT, "controller");
    assert!(exit.success(), "{:?}", test.log("controller"));
}

/// Numbers no figure can draw (the axis of a 2e308 m wide figure of eight has no finite width)
/// and scenario files past 1 MiB are refused before anything runs, naming what was wrong.
#[test]
fn numbers_beyond_the_figure_and_oversized_files_are_refused_with_what_was_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        (
            "amplitude_x_m = 2.0",
            "amplitude_x_m = 1e308",
            "reference.amplitude_x_m",
            "at most 1000000",
        ),
        (
            "initial_weight_sigma = 0.01",
            "initial_weight_sigma = 1e308",
            "controller.network.initial_weight_sigma",
            "at most 1000",
        ),
    ];
    for (i, (line, replaced, field, rule)) in cases.into_iter().enumerate() {
        assert!(PAPER_TEXT.contains(line), "{line}");
        let config = dir.path().join(format!("case{i}.toml"));
        std::fs::write(&config, PAPER_TEXT.replace(line, replaced)).unwrap();
        sim_refuses(&config, &dir.path().join("run"), &[field, "1e308", rule]);
    }
    // The paper's scenario padded with a comment to just over 1 MiB.
    let padded = format!("{PAPER_TEXT}\n#{}\n", "x".repeat(1 << 20));
    let config = dir.path().join("long.toml");
    std::fs::write(&config, padded).unwrap();
    let expected = ["long.toml", "longer than the 1024 KiB a scenario may be"];
    sim_refuses(&config, &dir.path().join("run"), &expected);
}

/// `sim CONFIG --out OUT` exits 2 with one line that says each of `expected`, and runs nothing.
fn sim_refuses(config: &Path, out_dir: &Path, expected: &[&str]) {
    let out = run_bounded(binary("sim").arg(config).arg("--out").arg(out_dir), TIMEOUT);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    for expected in expected {
        assert!(stderr.contains(expected), "{expected} missing: {stderr}");
    }
    assert!(!out_dir.exists(), "nothing was run");
}

#[test]
fn networks_whose_covariance_would_exceed_the_bound_are_refused_with_the_field_named() {
    // a = 7·412 + 9·1 = 2893 weights: P takes 63.9 MiB, just within the bound.
    let largest = PAPER_TEXT.replace("hidden_f = 18", "hidden_f = 412");
    assert!(Scenario::from_toml(&largest, Path::new("big.toml")).is_ok());
    // a = 7·1000 + 9·1 = 7009: P would take 374 MiB.
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("huge.toml");
    std::fs::write(
        &config,
        PAPER_TEXT.replace("hidden_f = 18", "hidden_f = 1000"),
    )
    .unwrap();
    let expected = [
        "huge.toml",
        "controller.network.hidden_f",
        "1000",
        "374 MiB",
        "at most 64 MiB",
    ];
    sim_refuses(&config, &dir.path().join("run"), &expected);
}
