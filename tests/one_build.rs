//! `cargo test` right after `cargo run` compiles only what the tests add: no crate the programs
//! use gets other features from the tests' and benches' dependencies (which would rebuild it and
//! everything above it). Asked of cargo itself: the features of every package with and without
//! the dev-dependencies must be the same (Cargo.toml turns on in the programs' build what the
//! dev-dependencies would add).

use std::collections::{BTreeMap, BTreeSet};
use std::process::Command;

/// Each package of `cargo tree` over `edges`, with the feature sets of its instances (a crate
/// built for the host, for a build script or a proc macro, and for the target is two).
fn features(edges: &str) -> BTreeMap<String, Vec<BTreeSet<String>>> {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let out = Command::new(cargo)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "tree",
            "--offline",
            "--prefix",
            "none",
            "--format",
            "{p}|{f}",
        ])
        .args(["--target", "x86_64-unknown-linux-gnu", "--edges", edges])
        .output()
        .expect("cargo runs");
    assert!(
        out.status.success(),
        "cargo tree: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: BTreeSet<String> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|line| line.trim_end_matches(" (*)").to_string())
        .collect();
    let mut packages: BTreeMap<String, Vec<BTreeSet<String>>> = BTreeMap::new();
    for line in &lines {
        let Some((package, list)) = line.split_once('|') else {
            continue;
        };
        packages
            .entry(package.trim().to_string())
            .or_default()
            .push(
                list.split(',')
                    .filter(|f| !f.is_empty())
                    .map(String::from)
                    .collect(),
            );
    }
    for instances in packages.values_mut() {
        instances.sort();
    }
    packages
}

#[test]
fn the_tests_dependencies_change_no_feature_of_the_programs_build() {
    for (programs_edges, tests_edges) in [
        ("normal,build", "normal,build,dev"),
        ("normal,no-proc-macro", "normal,dev,no-proc-macro"),
    ] {
        let programs = features(programs_edges);
        let with_tests = features(tests_edges);
        assert!(programs.len() > 100, "{} packages", programs.len());
        let changed: Vec<String> = programs
            .iter()
            .filter(|(package, own)| with_tests.get(*package).is_some_and(|t| t != *own))
            .map(|(package, own)| format!("{package}: {own:?} -> {:?}", with_tests[package]))
            .collect();
        assert!(
            changed.is_empty(),
            "the dev-dependencies change the features of crates the programs use (turn those \
             features on in Cargo.toml's [dependencies] too): {changed:#?}"
        );
    }
}
