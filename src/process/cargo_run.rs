//! `cargo run` builds only the program it runs, but the supervisor and the latency harness start
//! the project's other programs from next to their own executable. Started by `cargo run`, they
//! first build those with the same cargo, profile, features and target folder: a fresh clone's
//! `cargo run --release` then runs the whole set, and an edited checkout never starts a stale
//! sibling. Started any other way (the built binary by hand, a test), nothing is built.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The cargo that started this program with `cargo run`, and the manifest it ran.
#[derive(Debug, Clone, PartialEq)]
pub struct CargoRun {
    cargo: PathBuf,
    manifest: PathBuf,
    /// The variables `cargo run` set for us, by name.
    added_by_cargo_run: Vec<OsString>,
}

/// Where a cargo build puts its programs: `<target dir>[/<triple>]/<profile folder>`.
#[derive(Debug, Clone, PartialEq)]
pub struct BuildOutput {
    pub target_dir: PathBuf,
    pub triple: Option<String>,
    /// The profile's name as cargo's `--profile` takes it (`dev` builds into `debug/`).
    pub profile: String,
}

/// The file cargo writes at the top of every target folder.
const TARGET_DIR_MARK: &str = "CACHEDIR.TAG";

impl CargoRun {
    /// From the environment of this process (`var` reads one variable): `cargo run` of this
    /// package sets `CARGO`, `CARGO_MANIFEST_PATH` and `CARGO_PKG_NAME`. Under `cargo test` or
    /// nextest (which also set `CARGO_BIN_EXE_<name>` or `NEXTEST`) every program is built
    /// already, and a nested build would fight the test build's features: none then.
    pub fn from_env(var: impl Fn(&str) -> Option<OsString>, names: &[OsString]) -> Option<Self> {
        let under_tests = var("NEXTEST").is_some()
            || names
                .iter()
                .any(|name| name.to_string_lossy().starts_with("CARGO_BIN_EXE_"));
        let ours = var("CARGO_PKG_NAME").is_some_and(|name| name == env!("CARGO_PKG_NAME"));
        if under_tests || !ours {
            return None;
        }
        Some(CargoRun {
            cargo: PathBuf::from(var("CARGO")?),
            manifest: PathBuf::from(var("CARGO_MANIFEST_PATH")?),
            added_by_cargo_run: names
                .iter()
                .filter(|name| set_by_cargo_run(&name.to_string_lossy()))
                .cloned()
                .collect(),
        })
    }

    /// This process's own environment.
    pub fn detect() -> Option<Self> {
        let names: Vec<OsString> = std::env::vars_os().map(|(name, _)| name).collect();
        Self::from_env(|name| std::env::var_os(name), &names)
    }

    /// `cargo build --bins` for the folder `exe_dir` was built into, with this build's features.
    pub fn build_command(&self, exe_dir: &Path) -> Result<Command, String> {
        let output = BuildOutput::of(exe_dir)?;
        let mut command = Command::new(&self.cargo);
        command
            .arg("build")
            .arg("--manifest-path")
            .arg(&self.manifest)
            .args(["--bins", "--profile", &output.profile])
            .arg("--target-dir")
            .arg(&output.target_dir)
            .arg("--no-default-features");
        if let Some(triple) = &output.triple {
            command.args(["--target", triple]);
        }
        let features = enabled_features();
        if !features.is_empty() {
            command.args(["--features", &features.join(",")]);
        }
        // Without what `cargo run` added to our environment: build scripts that watch those
        // variables (ring's watches CARGO_PKG_NAME, CARGO_MANIFEST_DIR, ...) would otherwise see
        // them change and rebuild their crate and everything above it, here and again in the
        // user's next cargo command.
        for name in &self.added_by_cargo_run {
            command.env_remove(name);
        }
        Ok(command)
    }
}

/// Whether `cargo run` sets the variable `name` for the program it runs (the package's
/// metadata and the cargo that ran it; the user's own environment has none of them).
fn set_by_cargo_run(name: &str) -> bool {
    name == "CARGO"
        || name == "CARGO_MANIFEST_DIR"
        || name == "CARGO_MANIFEST_PATH"
        || name.starts_with("CARGO_PKG_")
}

/// The cargo features this build was made with (the nested build must match, or it rebuilds).
fn enabled_features() -> Vec<&'static str> {
    let mut features = Vec::new();
    if cfg!(feature = "remote") {
        features.push("remote");
    }
    if cfg!(feature = "foxglove") {
        features.push("foxglove");
    }
    features
}

impl BuildOutput {
    /// Reads the profile, triple and target folder off the folder holding an executable.
    pub fn of(exe_dir: &Path) -> Result<Self, String> {
        let unknown = || {
            format!(
                "{}: not a cargo profile folder (no {TARGET_DIR_MARK} one or two folders up)",
                exe_dir.display()
            )
        };
        let folder_name = |dir: &Path| dir.file_name().map(|n| n.to_string_lossy().into_owned());
        let profile_dir = folder_name(exe_dir).ok_or_else(unknown)?;
        let profile = match profile_dir.as_str() {
            "debug" => "dev".to_string(),
            other => other.to_string(),
        };
        let parent = exe_dir.parent().ok_or_else(unknown)?;
        if parent.join(TARGET_DIR_MARK).is_file() {
            return Ok(BuildOutput {
                target_dir: parent.to_path_buf(),
                triple: None,
                profile,
            });
        }
        let grandparent = parent.parent().ok_or_else(unknown)?;
        if grandparent.join(TARGET_DIR_MARK).is_file() {
            return Ok(BuildOutput {
                target_dir: grandparent.to_path_buf(),
                triple: Some(folder_name(parent).ok_or_else(unknown)?),
                profile,
            });
        }
        Err(unknown())
    }
}

/// When `cargo run` started `program`: builds the project's programs next to it (a no-op taking
/// well under a second when they are up to date). Cargo's own output goes to our stderr.
pub fn build_siblings(program: &str) -> Result<(), String> {
    let Some(cargo_run) = CargoRun::detect() else {
        return Ok(());
    };
    let exe =
        std::env::current_exe().map_err(|e| format!("finding {program}'s executable: {e}"))?;
    let exe_dir = exe
        .parent()
        .ok_or_else(|| format!("{}: no folder", exe.display()))?;
    let mut command = cargo_run.build_command(exe_dir)?;
    eprintln!(
        "{program}: started by `cargo run`: building the other programs it starts ({})",
        describe(&command)
    );
    let status = command
        .status()
        .map_err(|e| format!("running {}: {e}", cargo_run.cargo.display()))?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("building the other programs failed ({status})"))
    }
}

/// "cargo build --bins --profile release ..." with the cargo and the paths shortened to names.
fn describe(command: &Command) -> String {
    let mut words = vec!["cargo".to_string()];
    let mut args = command.get_args().peekable();
    while let Some(arg) = args.next() {
        let arg = arg.to_string_lossy();
        if arg == "--manifest-path" || arg == "--target-dir" {
            args.next();
            continue;
        }
        words.push(arg.into_owned());
    }
    words.join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn env(pairs: &[(&str, &str)]) -> (HashMap<String, OsString>, Vec<OsString>) {
        let map: HashMap<String, OsString> = pairs
            .iter()
            .map(|(k, v)| (k.to_string(), OsString::from(v)))
            .collect();
        let names = map.keys().map(OsString::from).collect();
        (map, names)
    }

    fn detect(pairs: &[(&str, &str)]) -> Option<CargoRun> {
        let (map, names) = env(pairs);
        CargoRun::from_env(|name| map.get(name).cloned(), &names)
    }

    const CARGO_RUN: [(&str, &str); 3] = [
        ("CARGO", "/toolchain/bin/cargo"),
        ("CARGO_MANIFEST_PATH", "/src/neuroadaptive/Cargo.toml"),
        ("CARGO_PKG_NAME", env!("CARGO_PKG_NAME")),
    ];

    #[test]
    fn cargo_run_of_this_package_is_detected() {
        let mut env = CARGO_RUN.to_vec();
        env.extend([("CARGO_PKG_VERSION_MAJOR", "0"), ("HOME", "/root")]);
        let found = detect(&env).unwrap();
        assert_eq!(found.cargo, PathBuf::from("/toolchain/bin/cargo"));
        assert_eq!(
            found.manifest,
            PathBuf::from("/src/neuroadaptive/Cargo.toml")
        );
        let mut added: Vec<_> = found.added_by_cargo_run.clone();
        added.sort();
        assert_eq!(
            added,
            [
                "CARGO",
                "CARGO_MANIFEST_PATH",
                "CARGO_PKG_NAME",
                "CARGO_PKG_VERSION_MAJOR"
            ]
        );
    }

    #[test]
    fn tests_other_packages_and_plain_starts_build_nothing() {
        let mut under_test = CARGO_RUN.to_vec();
        under_test.push(("CARGO_BIN_EXE_supervisor", "/t/release/supervisor"));
        assert_eq!(detect(&under_test), None);
        let mut nextest = CARGO_RUN.to_vec();
        nextest.push(("NEXTEST", "1"));
        assert_eq!(detect(&nextest), None);
        let mut other_package = CARGO_RUN.to_vec();
        other_package[2] = ("CARGO_PKG_NAME", "someone-elses");
        assert_eq!(detect(&other_package), None);
        assert_eq!(detect(&[]), None);
    }

    #[test]
    fn the_build_matches_the_profile_triple_and_features_of_the_running_program() {
        let target = tempfile::tempdir().unwrap();
        std::fs::write(target.path().join(TARGET_DIR_MARK), "").unwrap();
        let release = target.path().join("release");
        let cross = target
            .path()
            .join("x86_64-unknown-linux-musl")
            .join("debug");
        std::fs::create_dir_all(&release).unwrap();
        std::fs::create_dir_all(&cross).unwrap();
        assert_eq!(
            BuildOutput::of(&release).unwrap(),
            BuildOutput {
                target_dir: target.path().to_path_buf(),
                triple: None,
                profile: "release".into()
            }
        );
        assert_eq!(
            BuildOutput::of(&cross).unwrap(),
            BuildOutput {
                target_dir: target.path().to_path_buf(),
                triple: Some("x86_64-unknown-linux-musl".into()),
                profile: "dev".into()
            }
        );
        let elsewhere = tempfile::tempdir().unwrap();
        let error = BuildOutput::of(elsewhere.path()).unwrap_err();
        assert!(error.contains("not a cargo profile folder"), "{error}");

        let command = detect(&CARGO_RUN).unwrap().build_command(&release).unwrap();
        assert_eq!(command.get_program(), "/toolchain/bin/cargo");
        let args: Vec<String> = command
            .get_args()
            .map(|a| a.to_string_lossy().into_owned())
            .collect();
        let mut expected = vec![
            "build".to_string(),
            "--manifest-path".into(),
            "/src/neuroadaptive/Cargo.toml".into(),
            "--bins".into(),
            "--profile".into(),
            "release".into(),
            "--target-dir".into(),
            target.path().display().to_string(),
            "--no-default-features".into(),
        ];
        match (cfg!(feature = "remote"), cfg!(feature = "foxglove")) {
            (true, true) => expected.extend(["--features".into(), "remote,foxglove".into()]),
            (true, false) => expected.extend(["--features".into(), "remote".into()]),
            (false, true) => expected.extend(["--features".into(), "foxglove".into()]),
            (false, false) => {}
        }
        assert_eq!(args, expected);
        // What cargo run set is taken out of the nested build's environment.
        let removed: Vec<_> = command
            .get_envs()
            .filter(|(_, value)| value.is_none())
            .map(|(name, _)| name.to_string_lossy().into_owned())
            .collect();
        assert_eq!(removed.len(), 3, "{removed:?}");
        assert!(removed.iter().all(|name| name.starts_with("CARGO")));
        assert!(describe(&command).starts_with("cargo build --bins --profile release"));
    }
}
