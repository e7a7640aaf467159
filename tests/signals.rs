//! Every program ends promptly on SIGTERM and SIGINT, whatever it waits on: processes with no
//! data to wake them (logger, controller, reference, a monitor on a run without samples) and a
//! lockstep plant waiting for a command that never comes (with a 10 min timeout). The bound is
//! generous (a loaded machine is no failure); what it catches is a wait that never ends.

mod common;

use std::time::Duration;

use common::{TestRun, binary, send_signal, wait_bounded, wait_until};

const PAPER_TEXT: &str = include_str!("../configs/paper.toml");
/// Far more than a prompt exit needs, far less than a hang.
const PROMPT: Duration = Duration::from_secs(5);
const TIMEOUT: Duration = Duration::from_secs(30);

/// Starts `program ARGS` as `label`, waits until its stdout contains `sign`.
fn start_waiting(
    test: &TestRun,
    program: &str,
    args: &[&str],
    label: &str,
    sign: &str,
) -> std::process::Child {
    let child = test.spawn_logged(binary(program).args(args), label);
    wait_until(TIMEOUT, &format!("{label} says {sign}"), || {
        test.log(label).0.contains(sign)
    });
    // Let it settle into its wait.
    std::thread::sleep(Duration::from_millis(300));
    child
}

fn assert_ends_promptly(test: &TestRun, mut child: std::process::Child, label: &str, signal: i32) {
    send_signal(child.id(), signal);
    let status = wait_bounded(&mut child, PROMPT, label);
    assert!(
        status.code().is_some(),
        "{label} died by the signal: {status:?} {:?}",
        test.log(label)
    );
}

/// Programs started by hand leave iceoryx2's node counter of the run (the supervisor removes it).
fn remove_node_counter(test: &TestRun) {
    let run = neuroadaptive::process::bus::RunName::new(&test.name).unwrap();
    neuroadaptive::process::bus::remove_run_files(&run).unwrap();
}

#[test]
fn processes_without_data_end_promptly_on_sigterm_and_sigint() {
    let test = TestRun::new("quiet");
    let out = test.out();
    let base = ["configs/paper.toml", "--run", &test.name];
    let logger = start_waiting(
        &test,
        "logger",
        &[&base[..], &["--out", out.to_str().unwrap()]].concat(),
        "logger",
        "ready",
    );
    let monitor = start_waiting(
        &test,
        "monitor",
        &["--plain", "--run", &test.name],
        "monitor",
        "attached",
    );
    let controller = start_waiting(&test, "controller", &base, "controller", "ready");
    let reference = start_waiting(&test, "reference", &base, "reference", "ready");
    assert_ends_promptly(&test, monitor, "monitor", libc::SIGTERM);
    assert_ends_promptly(&test, controller, "controller", libc::SIGTERM);
    assert_ends_promptly(&test, reference, "reference", libc::SIGINT);
    assert_ends_promptly(&test, logger, "logger", libc::SIGTERM);
    remove_node_counter(&test);
    test.assert_left_nothing();
}

#[test]
fn a_lockstep_plant_waiting_for_a_command_ends_promptly_on_sigterm() {
    let test = TestRun::new("plant-waits");
    let config = test.dir.path().join("patient.toml");
    assert!(PAPER_TEXT.contains("lockstep_timeout_s = 5.0"));
    std::fs::write(
        &config,
        PAPER_TEXT.replace("lockstep_timeout_s = 5.0", "lockstep_timeout_s = 600.0"),
    )
    .unwrap();
    let config = config.to_str().unwrap().to_string();
    let plant = start_waiting(
        &test,
        "plant",
        &[&config, "--run", &test.name, "--lockstep"],
        "plant",
        "ready",
    );
    assert_ends_promptly(&test, plant, "plant", libc::SIGTERM);
    remove_node_counter(&test);
    test.assert_left_nothing();
}
