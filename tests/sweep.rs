//! Monte-Carlo studies with the real `sim`: shards merged equal one machine's sweep byte for
//! byte, a SIGKILLed sweep resumes to the same folder, `--set` is validated before any run,
//! a large sweep stays compact, and `sim` survives a closed stdout.

mod common;

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

use common::{
    assert_same_folder, binary, contents, data_rows, run_bounded, send_signal, text, wait_bounded,
    wait_until, with_closed_stdout,
};

const LIMIT: Duration = Duration::from_secs(600);

/// `sim ARGS --out OUT`, to its end; returns (exit code, stdout, stderr).
fn sim(args: &[&str], out: &Path) -> (Option<i32>, String, String) {
    let output = run_bounded(binary("sim").args(args).arg("--out").arg(out), LIMIT);
    (
        output.status.code(),
        text(&output.stdout),
        text(&output.stderr),
    )
}

/// Asserts that `sim ARGS --out OUT` is refused (exit 2) with a message that says each of `says`.
fn assert_sim_refuses(args: &[&str], out: &Path, says: &[&str]) {
    let (status, _, stderr) = sim(args, out);
    assert_eq!(status, Some(2), "{stderr}");
    for said in says {
        assert!(stderr.contains(said), "no `{said}` in: {stderr}");
    }
}

/// The printed table, without the last line (which names the folder).
fn table(stdout: &str) -> String {
    let lines: Vec<&str> = stdout.lines().collect();
    assert!(
        lines.last().is_some_and(|l| l.starts_with("sweep folder:")),
        "{stdout}"
    );
    lines[..lines.len() - 1].join("\n")
}

fn run_folders(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap())
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

const GRID: [&str; 6] = [
    "configs/nominal.toml",
    "--seeds",
    "0-9",
    "--set",
    "plant.model_changes[0].period_scale=1.25,2",
    "--keep",
];

#[test]
fn three_shards_merged_equal_the_unsharded_sweep() {
    let dir = tempfile::tempdir().unwrap();
    let whole = dir.path().join("whole");
    let args: Vec<&str> = GRID.iter().copied().chain(["4"]).collect();
    let (status, whole_stdout, stderr) = sim(&args, &whole);
    assert_eq!(status, Some(0), "{stderr}");
    let csv = std::fs::read_to_string(whole.join("sweep.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(
        header.ends_with(",p_mean_diag_last,plant.model_changes[0].period_scale"),
        "{header}"
    );
    assert_eq!(csv.lines().count(), 1 + 20);
    assert!(whole_stdout.contains("point 1: plant.model_changes[0].period_scale=2"));
    // 2 first runs (the first seed of each point) and the 2 worst: 4 run folders.
    assert_eq!(run_folders(&whole).len(), 4, "{:?}", run_folders(&whole));
    assert!(whole.join("point-0-seed-0/trace.csv").exists());
    assert!(whole.join("point-1-seed-0/trace.csv").exists());

    let shards: Vec<PathBuf> = (0..3)
        .map(|i| dir.path().join(format!("shard{i}")))
        .collect();
    for (i, shard) in shards.iter().enumerate() {
        let index = format!("{i}/3");
        let args: Vec<&str> = GRID
            .iter()
            .copied()
            .chain(["4", "--shard", &index])
            .collect();
        let (status, _, stderr) = sim(&args, shard);
        assert_eq!(status, Some(0), "shard {i}: {stderr}");
    }
    let rows = |d: &Path| {
        std::fs::read_to_string(d.join("sweep.csv"))
            .unwrap()
            .lines()
            .count()
            - 1
    };
    assert_eq!(
        shards.iter().map(|s| rows(s)).collect::<Vec<_>>(),
        [7, 7, 6]
    );
    let merged = dir.path().join("merged");
    // The shards in any order.
    let output = run_bounded(
        binary("sim")
            .arg("merge")
            .args([&shards[2], &shards[0], &shards[1]])
            .arg("--out")
            .arg(&merged),
        LIMIT,
    );
    assert_eq!(output.status.code(), Some(0), "{}", text(&output.stderr));
    assert_same_folder(&whole, &merged);
    assert_eq!(table(&whole_stdout), table(&text(&output.stdout)));

    // Two shards of three are not the study.
    let output = run_bounded(
        binary("sim")
            .arg("merge")
            .args([&shards[0], &shards[1]])
            .arg("--out")
            .arg(dir.path().join("partial")),
        LIMIT,
    );
    assert_eq!(output.status.code(), Some(2), "{}", text(&output.stderr));
    assert!(
        text(&output.stderr).contains("shard"),
        "{}",
        text(&output.stderr)
    );
}

/// `sim merge SHARDS --out OUT`, to its end; returns (exit code, stderr).
fn merge(shards: &[PathBuf], out: &Path, env: &[(&str, &str)]) -> (Option<i32>, String) {
    let output = run_bounded(
        binary("sim")
            .arg("merge")
            .args(shards)
            .arg("--out")
            .arg(out)
            .envs(env.iter().copied()),
        LIMIT,
    );
    (output.status.code(), text(&output.stderr))
}

/// The names in `dir`, hidden ones included.
fn entries(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

#[test]
fn a_refused_merge_leaves_nothing_behind_and_a_rerun_replaces_only_its_own_study() {
    let dir = tempfile::tempdir().unwrap();
    let study = ["configs/nominal.toml", "--seeds", "0-7", "--keep", "2"];
    let whole = dir.path().join("whole");
    let (status, _, stderr) = sim(&study, &whole);
    assert_eq!(status, Some(0), "{stderr}");
    let shards: Vec<PathBuf> = (0..2)
        .map(|i| dir.path().join(format!("shard-{i}")))
        .collect();
    for (i, shard) in shards.iter().enumerate() {
        let index = format!("{i}/2");
        let args: Vec<&str> = study.iter().copied().chain(["--shard", &index]).collect();
        let (status, _, stderr) = sim(&args, shard);
        assert_eq!(status, Some(0), "{stderr}");
    }
    // Shard 1 as a killed task leaves it: its last row not written yet, no sweep.png.
    let csv = shards[1].join("sweep.csv");
    let rows = std::fs::read_to_string(&csv).unwrap();
    let cut = rows.trim_end().rfind('\n').unwrap() + 1;
    std::fs::write(&csv, &rows[..cut]).unwrap();
    std::fs::remove_file(shards[1].join("sweep.png")).unwrap();
    let before = entries(dir.path());
    let merged = dir.path().join("merged");
    let (status, stderr) = merge(&shards, &merged, &[]);
    assert_eq!(status, Some(2), "{stderr}");
    assert!(
        stderr.contains("shard-1") && stderr.contains("not finished"),
        "{stderr}"
    );
    assert_eq!(
        entries(dir.path()),
        before,
        "a refused merge leaves nothing"
    );

    // Resumed, the shard is finished, and the merge goes through; again, it replaces its own.
    let resumed: Vec<&str> = study
        .iter()
        .copied()
        .chain(["--shard", "1/2", "--resume"])
        .collect();
    let (status, _, stderr) = sim(&resumed, &shards[1]);
    assert_eq!(status, Some(0), "{stderr}");
    for _ in 0..2 {
        let (status, stderr) = merge(&shards, &merged, &[("SLURM_CPUS_PER_TASK", "1")]);
        assert_eq!(status, Some(0), "{stderr}");
        assert_same_folder(&whole, &merged);
    }
    let mut after = before.clone();
    after.push("merged".into());
    after.sort();
    assert_eq!(entries(dir.path()), after, "nothing else is left beside it");

    // Another study's folder, or one that is not a sweep's, is refused and left as it was.
    std::fs::write(dir.path().join("notes.txt"), "mine").unwrap();
    let other = dir.path().join("other");
    std::fs::create_dir(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "mine").unwrap();
    for (target, says) in [
        (&shards[0], "another sweep"),
        (&other, "not a sweep folder"),
    ] {
        let kept = contents(target);
        let (status, stderr) = merge(&shards, target, &[]);
        assert_eq!(status, Some(2), "{stderr}");
        assert!(stderr.contains(says), "{stderr}");
        assert!(contents(target) == kept, "{} untouched", target.display());
    }
    let (status, stderr) = merge(&shards, &merged, &[("SLURM_CPUS_PER_TASK", "two")]);
    assert_eq!(status, Some(2), "{stderr}");
    assert!(stderr.contains("SLURM_CPUS_PER_TASK=two"), "{stderr}");
}

#[test]
fn the_threads_a_sweep_runs_on_are_said_and_change_nothing_in_its_folder() {
    let dir = tempfile::tempdir().unwrap();
    let study = ["configs/nominal.toml", "--seeds", "0-5", "--keep", "2"];
    let (status, _, stderr) = sim(&study, &dir.path().join("default"));
    assert_eq!(status, Some(0), "{stderr}");
    for (extra, env, says) in [
        (
            vec!["--threads", "1"],
            ("SLURM_CPUS_PER_TASK", "2"),
            "on 1 thread (--threads)",
        ),
        (
            vec![],
            ("SLURM_CPUS_PER_TASK", "1"),
            "on 1 thread (SLURM_CPUS_PER_TASK=1",
        ),
    ] {
        let out = dir.path().join(format!("threads-{}", says.len()));
        let output = run_bounded(
            binary("sim")
                .args(study)
                .args(&extra)
                .arg("--out")
                .arg(&out)
                .env(env.0, env.1),
            LIMIT,
        );
        let stderr = text(&output.stderr);
        assert_eq!(output.status.code(), Some(0), "{stderr}");
        assert!(stderr.contains(says), "{stderr}");
        assert_same_folder(&dir.path().join("default"), &out);
    }
    assert_sim_refuses(
        &["configs/nominal.toml", "--seeds", "0-5", "--threads", "0"],
        &dir.path().join("zero"),
        &["--threads"],
    );
}

#[test]
fn a_sweep_killed_mid_way_and_resumed_equals_an_uninterrupted_one() {
    let dir = tempfile::tempdir().unwrap();
    let args = ["configs/paper.toml", "--seeds", "0-59"];
    let whole = dir.path().join("whole");
    let (status, whole_stdout, stderr) = sim(&args, &whole);
    assert_eq!(status, Some(0), "{stderr}");

    // SIGKILL, and SIGTERM (what stops a sim in the background of a shell that has it ignore
    // SIGINT): either way the rows written are flushed and --resume continues.
    for (signal, name) in [(libc::SIGKILL, "killed"), (libc::SIGTERM, "terminated")] {
        let killed = dir.path().join(name);
        let mut child = binary("sim")
            .args(args)
            .arg("--out")
            .arg(&killed)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("sim starts");
        let csv = killed.join("sweep.csv");
        wait_until(LIMIT, "the first rows", || data_rows(&csv) >= 3);
        send_signal(child.id(), signal);
        wait_bounded(&mut child, LIMIT, "the killed sim");
        let done = data_rows(&csv);
        assert!((3..60).contains(&done), "{name} mid-way: {done} of 60 rows");
        assert!(!killed.join("sweep.png").exists(), "{name} before the end");

        // The same folder without --resume is refused; another study is refused.
        assert_sim_refuses(&args, &killed, &["--resume"]);
        assert_sim_refuses(
            &["configs/paper.toml", "--seeds", "0-58", "--resume"],
            &killed,
            &["another study", "0-58"],
        );

        let resumed: Vec<&str> = args.iter().copied().chain(["--resume"]).collect();
        let (status, stdout, stderr) = sim(&resumed, &killed);
        assert_eq!(status, Some(0), "{stderr}");
        assert_same_folder(&whole, &killed);
        assert_eq!(table(&whole_stdout), table(&stdout));
    }
}

#[test]
fn an_invalid_set_value_fails_before_any_run_naming_field_and_value() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    for (set, field, value) in [
        ("controller.poles[0]=-0.4,1.5", "controller.poles[0]", "1.5"),
        (
            "plant.model_changes[0].period_scale=1.5,0",
            "plant.model_changes[0].period_scale",
            "0",
        ),
        ("controller.ekf.p0=5,five", "controller.ekf.p0", "five"),
        ("controller.kind=adaptive,fuzzy", "controller.kind", "fuzzy"),
        ("controller.polez=1", "polez", "polez"),
        (
            "plant.model_changes[4].at_s=1",
            "plant.model_changes[4]",
            "no such element",
        ),
    ] {
        let (status, stdout, stderr) = sim(
            &["configs/paper.toml", "--seeds", "0-99", "--set", set],
            &out,
        );
        assert_eq!(status, Some(2), "--set {set}: {stderr}");
        assert!(
            stderr.contains(field) && stderr.contains(value),
            "--set {set} does not name `{field}` and {value}: {stderr}"
        );
        assert_eq!(stderr.trim().lines().count(), 1, "one line: {stderr}");
        assert!(
            stdout.is_empty() && !out.exists(),
            "--set {set}: nothing ran"
        );
    }
}

#[test]
fn a_1000_seed_sweep_writes_at_most_keep_run_folders() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let (status, stdout, stderr) = sim(
        &["configs/nominal.toml", "--seeds", "0-999", "--keep", "3"],
        &out,
    );
    assert_eq!(status, Some(0), "{stderr}");
    assert_eq!(data_rows(&out.join("sweep.csv")), 1000);
    let folders = run_folders(&out);
    assert_eq!(folders.len(), 3, "{folders:?}");
    // The first two seeds, and the run that diverged first.
    assert!(folders.contains(&"seed-0".to_string()) && folders.contains(&"seed-1".to_string()));
    assert!(stdout.contains("diverged: 1000/1000"), "{stdout}");
    assert!(out.join("sweep.png").exists());
}

#[test]
fn a_sweep_that_would_not_fit_on_the_disk_is_refused_before_it_starts() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    assert_sim_refuses(
        &["configs/paper.toml", "--seeds", "0-999999999", "--keep-all"],
        &out,
        &["would write about", "free"],
    );
    assert!(!out.exists());
}

#[test]
fn sim_does_not_panic_on_a_closed_stdout() {
    let dir = tempfile::tempdir().unwrap();
    for args in [
        vec!["configs/nominal.toml", "--seeds", "0-3"],
        vec!["configs/nominal.toml"],
    ] {
        let (status, stderr) = with_closed_stdout(
            binary("sim")
                .args(&args)
                .arg("--out")
                .arg(dir.path().join(args.len().to_string())),
            LIMIT,
        );
        assert_eq!(status, Some(0), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
}

#[test]
fn a_field_set_twice_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let output = run_bounded(
        binary("sim")
            .args(["configs/paper.toml", "--seeds", "0-1"])
            .args(["--set", "controller.poles[0]=-0.4,-0.3"])
            .args(["--set", "controller.poles[0]=-0.2"])
            .arg("--out")
            .arg(dir.path().join("twice")),
        LIMIT,
    );
    assert_eq!(output.status.code(), Some(2), "{}", text(&output.stderr));
    let stderr = text(&output.stderr);
    assert!(
        stderr.contains("--set controller.poles[0]: the field is given twice"),
        "{stderr}"
    );
    assert!(!dir.path().join("twice").exists());
}
