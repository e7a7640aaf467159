//! The `sim` binary: run folder contract, determinism, sweeps and config errors.

mod common;

use common::{binary, repo_file, run, text};

fn read(path: &std::path::Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn same_seed_gives_a_byte_identical_run_folder() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["a", "b"] {
        let out = run(binary("sim")
            .args(["configs/paper.toml", "--seed", "3", "--out"])
            .arg(dir.path().join(name)));
        assert!(out.status.success(), "{}", text(&out.stderr));
    }
    for file in ["trace.csv", "summary.json", "scenario.toml"] {
        let (a, b) = (
            read(&dir.path().join("a").join(file)),
            read(&dir.path().join("b").join(file)),
        );
        assert!(!a.is_empty());
        assert_eq!(a, b, "{file} differs between two runs of seed 3");
    }
    // A different seed draws different noise and weights.
    let other = run(binary("sim")
        .args(["configs/paper.toml", "--seed", "4", "--out"])
        .arg(dir.path().join("c")));
    assert!(other.status.success());
    assert_ne!(
        read(&dir.path().join("a/trace.csv")),
        read(&dir.path().join("c/trace.csv"))
    );
}

#[test]
fn run_folder_follows_the_contract() {
    let dir = tempfile::tempdir().unwrap();
    let out = run(binary("sim")
        .args(["configs/paper.toml", "--out"])
        .arg(dir.path()));
    assert!(out.status.success(), "{}", text(&out.stderr));
    let trace = read(&dir.path().join("trace.csv"));
    let mut lines = trace.lines();
    assert_eq!(
        lines.next(),
        Some(
            "tick,t,x,y,theta,x_r,y_r,theta_r,v_r,w_r,e1,e2,e3,v,w,p_mean_diag,weight_max_abs,flags,command_source"
        )
    );
    assert_eq!(lines.count(), 2500);
    let summary: serde_json::Value =
        serde_json::from_str(&read(&dir.path().join("summary.json"))).unwrap();
    for field in [
        "controller",
        "seed",
        "ticks",
        "bounded",
        "diverged_at_s",
        "rms_e_before_change",
        "rms_e_after_change",
        "max_abs_e_after_2s",
        "weights_min",
        "weights_max",
        "p_mean_diag_first",
        "p_mean_diag_last",
    ] {
        assert!(summary.get(field).is_some(), "summary.json lacks {field}");
    }
    assert_eq!(summary["controller"], "adaptive");
    assert_eq!(summary["ticks"], 2500);
    assert_eq!(summary["p_mean_diag_first"], 5.0);
    // The scenario as run reloads as a valid scenario with the seed used.
    let again = run(binary("sim")
        .arg(dir.path().join("scenario.toml"))
        .arg("--out")
        .arg(dir.path().join("again")));
    assert!(again.status.success(), "{}", text(&again.stderr));
    assert_eq!(trace, read(&dir.path().join("again/trace.csv")));
}

#[test]
fn nominal_trace_has_nan_estimator_columns_and_stops_at_divergence() {
    let dir = tempfile::tempdir().unwrap();
    let out = run(binary("sim")
        .args(["configs/nominal.toml", "--out"])
        .arg(dir.path()));
    assert!(out.status.success(), "{}", text(&out.stderr));
    let trace = read(&dir.path().join("trace.csv"));
    let last = trace.lines().last().unwrap();
    let cells: Vec<&str> = last.split(',').collect();
    assert_eq!(&cells[15..17], ["NaN", "NaN"]);
    let flags: u32 = cells[17].parse().unwrap();
    assert_ne!(
        flags & neuroadaptive::paper::flags::DIVERGED,
        0,
        "the last row is the divergence"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&read(&dir.path().join("summary.json"))).unwrap();
    let t = summary["diverged_at_s"].as_f64().unwrap();
    assert!((12.5..15.0).contains(&t), "diverged at {t}");
    assert!(summary["weights_min"].is_null());
}

#[test]
fn sweep_writes_one_row_per_seed_and_a_table() {
    let dir = tempfile::tempdir().unwrap();
    let out = run(binary("sim")
        .args(["configs/nominal.toml", "--seeds", "2-5", "--out"])
        .arg(dir.path()));
    assert!(out.status.success(), "{}", text(&out.stderr));
    let sweep = read(&dir.path().join("sweep.csv"));
    let seeds: Vec<&str> = sweep
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap())
        .collect();
    assert_eq!(seeds, ["2", "3", "4", "5"]);
    let stdout = text(&out.stdout);
    assert!(stdout.contains("diverged: 4/4"), "{stdout}");
    assert!(dir.path().join("seed-4/trace.csv").exists());
}

/// Writes `configs/paper.toml` with one line replaced, runs `sim` on it, returns (status, stderr).
fn run_mutated(find: &str, replace: &str) -> (Option<i32>, String) {
    let original = read(&repo_file("configs/paper.toml"));
    assert!(original.contains(find), "paper.toml has no `{find}`");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("broken.toml");
    std::fs::write(&path, original.replacen(find, replace, 1)).unwrap();
    let out = run(binary("sim")
        .arg(&path)
        .arg("--out")
        .arg(dir.path().join("out")));
    assert!(
        !dir.path().join("out").exists(),
        "no run folder for a broken config"
    );
    (out.status.code(), text(&out.stderr))
}

#[test]
fn config_errors_name_the_file_the_field_and_the_value() {
    let cases = [
        (
            "period_s = 0.01",
            "period_s = -0.01",
            "timing.period_s",
            "-0.01",
        ),
        (
            "poles = [-0.4, 0.95, 0.95]",
            "poles = [-0.4, 1.2, 0.95]",
            "controller.poles[1]",
            "1.2",
        ),
        (
            "hidden_f = 18",
            "hidden_f = 0",
            "controller.network.hidden_f",
            "0",
        ),
        ("p0 = 5.0", "p0 = 0.0", "controller.ekf.p0", "0"),
        ("p0 = 5.0", "p0 = \"five\"", "controller.ekf.p0", "five"),
        (
            "min_factor = 0.25",
            "min_factor = 0.25\nsurprise = 1",
            "controller.t_hat_guard",
            "surprise",
        ),
        (
            "kind = \"adaptive\"",
            "kind = \"fuzzy\"",
            "controller.kind",
            "fuzzy",
        ),
        (
            "noise_variance = 1e-5",
            "noise_variance = nan",
            "plant.noise_variance",
            "NaN",
        ),
        (
            "divergence_limit_m = 5.0",
            "divergence_limit_m = 0.1",
            "evaluation.divergence_limit_m",
            "0.1",
        ),
        // Wrong types.
        ("seed = 0", "seed = \"zero\"", "seed", "zero"),
        ("seed = 0", "seed = -1", "seed", "-1"),
        (
            "period_s = 0.01",
            "period_s = \"fast\"",
            "timing.period_s",
            "fast",
        ),
        (
            "hidden_f = 18",
            "hidden_f = 1.5",
            "controller.network.hidden_f",
            "1.5",
        ),
        ("kind = \"adaptive\"", "kind = 7", "controller.kind", "7"),
        (
            "poles = [-0.4, 0.95, 0.95]",
            "poles = [-0.4, 0.95]",
            "controller.poles",
            "[-0.4, 0.95]",
        ),
        (
            "max_consecutive_misses = 5",
            "max_consecutive_misses = -5",
            "realtime.max_consecutive_misses",
            "-5",
        ),
        // Out of range.
        ("period_s = 0.01", "period_s = 0", "timing.period_s", "0"),
        (
            "period_s = 0.01",
            "period_s = 120.0",
            "timing.period_s",
            "120",
        ),
        (
            "duration_s = 25.0",
            "duration_s = 1e12",
            "timing.duration_s",
            "1000000000000",
        ),
        (
            "poles = [-0.4, 0.95, 0.95]",
            "poles = [-1.0, 0.95, 0.95]",
            "controller.poles[0]",
            "-1",
        ),
        (
            "poles = [-0.4, 0.95, 0.95]",
            "poles = [-0.4, 0.95, 1.0]",
            "controller.poles[2]",
            "1",
        ),
        (
            "poles = [-0.4, 0.95, 0.95]",
            "poles = [-0.4, inf, 0.95]",
            "controller.poles[1]",
            "inf",
        ),
        (
            "hidden_g = 1 ",
            "hidden_g = 0 ",
            "controller.network.hidden_g",
            "0",
        ),
        (
            "hidden_f = 18",
            "hidden_f = 1025",
            "controller.network.hidden_f",
            "1025",
        ),
        ("p0 = 5.0", "p0 = -1.0", "controller.ekf.p0", "-1"),
        (
            "initial_weight_sigma = 0.01",
            "initial_weight_sigma = -0.01",
            "controller.network.initial_weight_sigma",
            "-0.01",
        ),
        (
            "min_factor = 0.25",
            "min_factor = 1.5",
            "controller.t_hat_guard.min_factor",
            "1.5",
        ),
        (
            "max_factor = 4.0",
            "max_factor = 0.5",
            "controller.t_hat_guard.max_factor",
            "0.5",
        ),
        (
            "period_scale = 1.5",
            "period_scale = 1.5\n\n[[plant.model_changes]]\nat_s = 5.0\nperiod_scale = 2.0",
            "plant.model_changes[1].at_s",
            "5",
        ),
        (
            "at_s = 12.5",
            "at_s = -1.0",
            "plant.model_changes[0].at_s",
            "-1",
        ),
        (
            "period_scale = 1.5",
            "period_scale = 0.0",
            "plant.model_changes[0].period_scale",
            "0",
        ),
        (
            "lockstep_timeout_s = 5.0",
            "lockstep_timeout_s = 0.0",
            "realtime.lockstep_timeout_s",
            "0",
        ),
        (
            "lockstep_timeout_s = 5.0",
            "lockstep_timeout_s = -1.0",
            "realtime.lockstep_timeout_s",
            "-1",
        ),
        (
            "lockstep_timeout_s = 5.0",
            "lockstep_timeout_s = 1e300",
            "realtime.lockstep_timeout_s",
            "1000000",
        ),
        // Unknown keys, at the top level and in a section (a misspelt section is one too).
        ("seed = 0", "seed = 0\nsurprise = 1", "surprise", "surprise"),
        ("[timing]", "[timingz]", "timingz", "timingz"),
        (
            "noise_variance = 1e-5",
            "noise_variance = 1e-5\nnoise_varaince = 1e-5",
            "plant",
            "noise_varaince",
        ),
        // Missing fields: the section is named, and the field in the message.
        ("p0 = 5.0", "", "controller.ekf", "p0"),
        ("seed = 0", "", "missing field", "seed"),
        // Not TOML at all: the line and column instead.
        (
            "period_s = 0.01",
            "period_s = 0.01.5",
            "line 6",
            "invalid float",
        ),
        ("[timing]", "[timing", "line 5", "unclosed table"),
    ];
    for (find, replace, field, value) in cases {
        let (status, stderr) = run_mutated(find, replace);
        assert_eq!(status, Some(2), "`{replace}`: {stderr}");
        assert!(
            stderr.contains("broken.toml"),
            "`{replace}` does not name the file: {stderr}"
        );
        assert!(
            stderr.contains(field),
            "`{replace}` does not name `{field}`: {stderr}"
        );
        assert!(
            stderr.contains(value),
            "`{replace}` does not show the value {value}: {stderr}"
        );
        assert_eq!(stderr.trim().lines().count(), 1, "one line: {stderr}");
        assert!(!stderr.contains("panicked"), "`{replace}`: {stderr}");
    }
    assert!(cases.len() >= 40, "{} bad configs", cases.len());
}

#[test]
fn a_missing_config_file_is_named() {
    let out = run(binary("sim").arg("configs/no-such-file.toml"));
    assert_eq!(out.status.code(), Some(2));
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("configs/no-such-file.toml") && stderr.contains("cannot read"),
        "{stderr}"
    );
}

#[test]
fn a_config_that_is_not_a_text_file_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let binary_file = dir.path().join("binary.toml");
    std::fs::write(&binary_file, [0xff, 0xfe, 0x00, 0x80]).unwrap();
    for path in [dir.path().to_path_buf(), binary_file, "/dev/null".into()] {
        let out = run(binary("sim")
            .arg(&path)
            .arg("--out")
            .arg(dir.path().join("out")));
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{}: {stderr}", path.display());
        assert!(
            stderr.contains(&*path.to_string_lossy()),
            "{}: {stderr}",
            path.display()
        );
        assert_eq!(stderr.trim().lines().count(), 1, "one line: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
}

#[test]
fn a_run_too_short_to_judge_is_not_judged_and_says_why() {
    // 1.5 s of the paper's scenario: no tick from evaluation.bounded_after_s = 2 s on.
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("short.toml");
    let paper = read(&repo_file("configs/paper.toml"));
    let short = paper.replace("duration_s = 25.0", "duration_s = 1.5");
    assert_ne!(short, paper, "paper.toml's duration moved");
    std::fs::write(&config, short).unwrap();
    let out = run(binary("sim")
        .arg(&config)
        .arg("--out")
        .arg(dir.path().join("run")));
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(
        stdout.contains("not judged: the run has no tick from evaluation.bounded_after_s = 2 s on"),
        "{stdout}"
    );
    assert!(!stdout.contains("not bounded"), "{stdout}");
    let summary: serde_json::Value =
        serde_json::from_str(&read(&dir.path().join("run/summary.json"))).unwrap();
    assert_eq!(summary["judged"], false);
    assert_eq!(summary["bounded"], false);
    assert!(
        summary["verdict"]
            .as_str()
            .unwrap()
            .starts_with("not judged"),
        "{summary}"
    );
    // The paper's own run is judged.
    let full = run(binary("sim")
        .args(["configs/paper.toml", "--out"])
        .arg(dir.path().join("paper")));
    let summary: serde_json::Value =
        serde_json::from_str(&read(&dir.path().join("paper/summary.json"))).unwrap();
    assert!(full.status.success());
    assert_eq!(
        (summary["judged"].as_bool(), summary["verdict"].as_str()),
        (Some(true), Some("bounded"))
    );
}

#[test]
fn a_bad_set_names_the_set_and_no_line_of_a_file_it_is_not_in() {
    for (set, names) in [
        ("timing.periodd=1", "periodd"),
        ("reference.amplitude_x_m=abc", "reference.amplitude_x_m"),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let out = run(binary("sim")
            .args([
                "configs/paper.toml",
                "--seeds",
                "0-1",
                "--set",
                set,
                "--out",
            ])
            .arg(dir.path().join("study")));
        let stderr = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{set}: {stderr}");
        assert!(stderr.contains(&format!("--set {set}")), "{set}: {stderr}");
        assert!(stderr.contains(names), "{set}: {stderr}");
        assert!(!stderr.contains("line "), "{set}: {stderr}");
    }
}
