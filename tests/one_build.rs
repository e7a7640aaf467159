//! `cargo test` right after `cargo run` compiles only what the tests add: no crate the programs
//! use gets other features from the tests' and benches' dependencies (which would rebuild it and
//! everything above it). Asked of cargo itself: the features of every package with and without
//! the dev-dependencies must be the same (Cargo.toml turns on in the programs' build what the
//! dev-dependencies would add).

use std::collections::{BTreeMap, BTreeSet};
use std::process::Command;

/// Each package of `cargo tree` over `edges`, with its features.
fn features(edges: &str) -> BTreeMap<String, BTreeSet<String>> {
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
    let mut packages: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let Some((package, list)) = line.trim_end_matches(" (*)").split_once('|') else {
            continue;
        };
        packages
            .entry(package.trim().to_string())
            .or_default()
            .extend(list.split(',').filter(|f| !f.is_empty()).map(String::from));
    }
    packages
}

#[test]
fn the_tests_dependencies_change_no_feature_of_the_programs_build() {
    let programs = features("normal,build");
    let with_tests = features("normal,build,dev");
    assert!(programs.len() > 100, "{} packages", programs.len());
    let changed: Vec<String> = programs
        .iter()
        .filter_map(|(package, own)| {
            let added: Vec<&String> = with_tests.get(package)?.difference(own).collect();
            (!added.is_empty()).then(|| format!("{package}: {added:?}"))
        })
        .collect();
    assert!(
        changed.is_empty(),
        "the dev-dependencies add features to crates the programs use (turn them on in \
         Cargo.toml's [dependencies] too): {changed:#?}"
    );
}
