//! `sim replay`: a process-set run's controller computed again from the inputs it answered
//! (run.mcap), every command and status compared bit for bit.

mod common;

use std::time::Duration;

use common::{TestRun, binary, run_bounded, text};

/// Runs the paper's scenario through the process set for `duration` s into the test's folder.
fn process_set_run(test: &TestRun, duration: &str, lockstep: bool) {
    let mut supervisor = test.supervisor(duration);
    if lockstep {
        supervisor.arg("--lockstep");
    }
    let out = run_bounded(&mut supervisor, Duration::from_secs(60));
    assert!(out.status.success(), "{}", text(&out.stderr));
}

fn replay(folder: &std::path::Path) -> std::process::Output {
    run_bounded(
        binary("sim").arg("replay").arg(folder),
        Duration::from_secs(60),
    )
}

#[test]
fn a_real_time_run_is_reproduced_bit_for_bit_and_an_altered_one_is_not() {
    let test = TestRun::new("replay");
    process_set_run(&test, "3", false);
    let out = replay(&test.out());
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", text(&out.stderr));
    // Every tick the controller answered is replayed (a loaded machine may leave a few
    // unanswered in real time: those are skipped, as they were in the run).
    let replayed_line = stdout
        .lines()
        .find(|line| line.contains("ticks answered by one controller"))
        .unwrap_or_else(|| panic!("{stdout}"));
    let numbers: Vec<u64> = replayed_line
        .rsplit(':')
        .next()
        .unwrap()
        .split(|c: char| !c.is_ascii_digit())
        .filter_map(|n| n.parse().ok())
        .collect();
    assert_eq!(numbers[0], numbers[1], "{replayed_line}");
    assert!((250..=300).contains(&numbers[0]), "{replayed_line}");
    assert!(stdout.contains("reproduced bit for bit"), "{stdout}");

    // The same inputs through another controller (its first pole moved): the replay names the
    // first tick and field that differ, and fails.
    let scenario = test.out().join("scenario.toml");
    let text_before = std::fs::read_to_string(&scenario).unwrap();
    let poles = text_before
        .lines()
        .find(|line| line.starts_with("poles"))
        .expect("the resolved scenario names its poles")
        .to_string();
    let altered = text_before.replacen(&poles, "poles = [0.6, 0.8, 0.8]", 1);
    assert_ne!(altered, text_before);
    std::fs::write(&scenario, altered).unwrap();
    let out = replay(&test.out());
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("the replay differs from the run at tick "),
        "{stderr}"
    );
    assert!(stderr.contains("command.v was"), "{stderr}");
}

#[test]
fn a_lockstep_run_replays_too_and_a_sim_folder_is_refused() {
    let test = TestRun::new("replay-lockstep");
    process_set_run(&test, "2", true);
    let out = replay(&test.out());
    assert!(out.status.success(), "{}", text(&out.stderr));

    let sim_folder = test.dir.path().join("sim");
    let out = run_bounded(
        binary("sim")
            .args(["configs/paper.toml", "--out"])
            .arg(&sim_folder),
        Duration::from_secs(60),
    );
    assert!(out.status.success());
    let out = replay(&sim_folder);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("a folder of `sim`"),
        "{}",
        text(&out.stderr)
    );
    // A folder no run wrote is named as such, its path once.
    let not_a_run = test.dir.path().join("photos");
    std::fs::create_dir(&not_a_run).unwrap();
    let out = replay(&not_a_run);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("not a run folder"), "{stderr}");
    assert_eq!(
        stderr.matches(&*not_a_run.to_string_lossy()).count(),
        1,
        "{stderr}"
    );
}
