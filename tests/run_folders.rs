//! Run folders are never clobbered: `--out` on a folder that holds a run or a sweep is refused
//! (exit 2, the folder named, the old files untouched) unless `--replace` asks for its files to go
//! first, and no file of a run folder is written through a symbolic link planted in it.

mod common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use common::{TestRun, assert_same_folder, binary, contents, run_bounded, text};

const TIMEOUT: Duration = Duration::from_secs(60);

/// `sim ARGS --out OUT`; returns (exit code, stderr).
fn sim(args: &[&str], out: &Path) -> (Option<i32>, String) {
    let output = run_bounded(binary("sim").args(args).arg("--out").arg(out), TIMEOUT);
    (output.status.code(), text(&output.stderr))
}

/// Exit 2 with one line that names `folder` and says each of `expected`.
fn assert_refused((status, stderr): (Option<i32>, String), folder: &Path, expected: &[&str]) {
    assert_eq!(status, Some(2), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(stderr.contains(&folder.display().to_string()), "{stderr}");
    for part in expected {
        assert!(stderr.contains(part), "{part:?} not said: {stderr}");
    }
}

/// A file outside the run folder, root-owned and private as in the attack: it must never change.
fn private_file(dir: &Path) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let path = dir.join("private");
    std::fs::write(&path, "nobody writes here\n").unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
    path
}

#[test]
fn sim_refuses_a_folder_that_holds_a_run_and_replace_leaves_nothing_old() {
    let dir = tempfile::tempdir().unwrap();
    let (old, fresh) = (dir.path().join("old"), dir.path().join("fresh"));
    let (status, stderr) = sim(&["configs/nominal.toml"], &old);
    assert_eq!(status, Some(0), "{stderr}");
    // What a process-set run would add, which a sim run never writes over.
    std::fs::write(old.join("checkpoint-120.json"), "{}\n").unwrap();
    std::fs::write(old.join("run.1.mcap"), "old").unwrap();
    let before = contents(&old);

    let refused = sim(&["configs/paper.toml"], &old);
    assert_refused(
        refused,
        &old,
        &["holds a run", "--replace", "another --out"],
    );
    assert!(contents(&old) == before, "the old run was touched");

    let (status, stderr) = sim(&["configs/paper.toml", "--replace"], &old);
    assert_eq!(status, Some(0), "{stderr}");
    let (status, stderr) = sim(&["configs/paper.toml"], &fresh);
    assert_eq!(status, Some(0), "{stderr}");
    assert_same_folder(&fresh, &old);
}

#[test]
fn a_symlink_planted_in_a_run_folder_is_never_written_through() {
    let dir = tempfile::tempdir().unwrap();
    let private = private_file(dir.path());
    let out = dir.path().join("planted");
    std::fs::create_dir(&out).unwrap();
    std::os::unix::fs::symlink(&private, out.join("summary.json")).unwrap();

    assert_refused(
        sim(&["configs/nominal.toml"], &out),
        &out,
        &["summary.json"],
    );
    let (status, stderr) = sim(&["configs/nominal.toml", "--replace"], &out);
    assert_eq!(status, Some(0), "{stderr}");
    assert_eq!(
        std::fs::read_to_string(&private).unwrap(),
        "nobody writes here\n"
    );
    let summary = std::fs::symlink_metadata(out.join("summary.json")).unwrap();
    assert!(
        summary.is_file(),
        "the link went, a file of the run is there"
    );

    // A sweep resumed in its folder: its sweep.csv swapped for a link is not written through.
    let study = ["configs/nominal.toml", "--seeds", "0-1"];
    let sweep = dir.path().join("sweep");
    let (status, stderr) = sim(&study, &sweep);
    assert_eq!(status, Some(0), "{stderr}");
    std::fs::write(&private, "").unwrap();
    std::fs::remove_file(sweep.join("sweep.csv")).unwrap();
    std::os::unix::fs::symlink(&private, sweep.join("sweep.csv")).unwrap();
    let (status, stderr) = sim(&[&study[..], &["--resume"]].concat(), &sweep);
    assert_eq!(status, Some(1), "{stderr}");
    assert!(
        stderr.contains("sweep.csv") && stderr.contains("symbolic link"),
        "{stderr}"
    );
    assert_eq!(std::fs::read_to_string(&private).unwrap(), "");
}

#[test]
fn a_single_run_is_not_dropped_into_a_sweep_folder() {
    let dir = tempfile::tempdir().unwrap();
    let sweep = dir.path().join("sweep");
    let (status, stderr) = sim(&["configs/nominal.toml", "--seeds", "0-1"], &sweep);
    assert_eq!(status, Some(0), "{stderr}");
    let before = contents(&sweep);
    let refused = sim(&["configs/paper.toml"], &sweep);
    assert_refused(refused, &sweep, &["holds a sweep", "sweep.csv"]);
    // Another sweep is refused too, and told that --resume is for the same study.
    let refused = sim(&["configs/paper.toml", "--seeds", "0-1"], &sweep);
    assert_refused(refused, &sweep, &["--resume", "--replace"]);
    assert!(contents(&sweep) == before, "the sweep was touched");
}

#[test]
fn the_supervisor_and_a_logger_refuse_a_folder_that_holds_a_run() {
    let test = TestRun::new("held-out");
    let out = test.out();
    let (status, stderr) = sim(&["configs/nominal.toml"], &out);
    assert_eq!(status, Some(0), "{stderr}");
    std::fs::write(out.join("checkpoint-7.json"), "{}\n").unwrap();
    let before = contents(&out);

    let refused = run_bounded(test.supervisor("1").arg("--lockstep"), TIMEOUT);
    let refused = (refused.status.code(), text(&refused.stderr));
    assert_refused(refused, &out, &["holds a run", "--replace"]);
    let logger = run_bounded(
        binary("logger")
            .args(["configs/paper.toml", "--run", &test.name, "--out"])
            .arg(&out),
        TIMEOUT,
    );
    let logger = (logger.status.code(), text(&logger.stderr));
    assert_refused(logger, &out, &["holds a run"]);
    assert!(contents(&out) == before, "the old run was touched");
    test.assert_left_nothing();

    let replaced = run_bounded(
        test.supervisor("1").args(["--lockstep", "--replace"]),
        TIMEOUT,
    );
    assert_eq!(
        replaced.status.code(),
        Some(0),
        "{}",
        text(&replaced.stderr)
    );
    assert!(
        !out.join("checkpoint-7.json").exists(),
        "an old file stayed"
    );
    assert_eq!(test.summary()["run_state"], "finished");
    test.assert_left_nothing();
}
