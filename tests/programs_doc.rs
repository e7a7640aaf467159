//! docs/programs.md and the programs' own `--help` say the same: every flag a program's help
//! lists is in the program's row of docs/programs.md, every flag a row names is one of its
//! programs', and every flag that a command in any page of the docs gives a program is one that
//! program has.

mod common;

use std::collections::{BTreeMap, BTreeSet};

use common::{binary, repo_file, run, text};

/// Each program, and the subcommands whose help lists more flags.
const PROGRAMS: [(&str, &[&str]); 9] = [
    ("supervisor", &[]),
    ("plant", &[]),
    ("reference", &[]),
    ("controller", &[]),
    ("logger", &[]),
    ("monitor", &[]),
    ("bridge", &[]),
    ("latency", &[]),
    ("sim", &["merge", "replay"]),
];

/// `--name` flags in `text` (not `--help` and `--version`, which every program has).
fn flags_in(text: &str) -> BTreeSet<String> {
    let mut flags = BTreeSet::new();
    let bytes = text.as_bytes();
    let mut i = 0;
    while let Some(at) = text[i..].find("--") {
        let start = i + at;
        let preceded_ok =
            start == 0 || !(bytes[start - 1].is_ascii_alphanumeric() || bytes[start - 1] == b'-');
        let mut end = start + 2;
        while end < bytes.len()
            && (bytes[end].is_ascii_lowercase()
                || bytes[end].is_ascii_digit()
                || bytes[end] == b'-')
        {
            end += 1;
        }
        let name = &text[start + 2..end];
        if preceded_ok
            && name.starts_with(|c: char| c.is_ascii_lowercase())
            && !["help", "version"].contains(&name)
        {
            flags.insert(format!("--{}", name.trim_end_matches('-')));
        }
        i = end.max(start + 2);
    }
    flags
}

/// The flags each program's help lists (its subcommands' included).
fn help_flags() -> BTreeMap<&'static str, BTreeSet<String>> {
    PROGRAMS
        .iter()
        .map(|(program, subcommands)| {
            let mut flags = BTreeSet::new();
            for args in std::iter::once(&[][..]).chain(subcommands.iter().map(std::slice::from_ref))
            {
                let out = run(binary(program).args(args).arg("--help"));
                assert!(
                    out.status.success(),
                    "{program} {args:?} --help: {}",
                    text(&out.stderr)
                );
                // The options' own lines (`  -s, --seed <SEED>  what it is`), not what their
                // descriptions say of other programs' flags.
                for line in text(&out.stdout).lines() {
                    let option = line.trim_start();
                    if option.starts_with('-') {
                        flags.extend(flags_in(option.split("  ").next().unwrap_or(option)));
                    }
                }
            }
            (*program, flags)
        })
        .collect()
}

/// The program a code span is a command of (its first word, or a path ending in it).
fn program_of(span: &str) -> Option<&'static str> {
    let first = span.split_whitespace().next()?;
    let name = first.rsplit('/').next()?;
    PROGRAMS.iter().map(|(p, _)| *p).find(|p| *p == name)
}

/// The `code spans` of `markdown`.
fn code_spans(markdown: &str) -> Vec<&str> {
    markdown
        .split('`')
        .enumerate()
        .filter(|(i, _)| i % 2 == 1)
        .map(|(_, span)| span)
        .collect()
}

#[test]
fn every_flag_of_every_help_is_in_its_row_of_programs_md_and_back() {
    let help = help_flags();
    let doc = std::fs::read_to_string(repo_file("docs/programs.md")).unwrap();
    let mut documented: BTreeMap<&str, BTreeSet<String>> = BTreeMap::new();
    let mut problems = Vec::new();
    for row in doc.lines().filter(|l| l.starts_with("| `")) {
        let first_cell = row.split(" | ").next().unwrap();
        let programs: BTreeSet<&str> = code_spans(first_cell)
            .into_iter()
            .filter_map(program_of)
            .collect();
        // The row's own commands: every code span but those of another program (`started by
        // `supervisor --remote`` in the bridge's row).
        let row_flags: BTreeSet<String> = code_spans(row)
            .into_iter()
            .filter(|span| program_of(span).is_none_or(|p| programs.contains(p)))
            .flat_map(flags_in)
            .collect();
        let theirs: BTreeSet<String> = programs
            .iter()
            .flat_map(|p| help[p].iter().cloned())
            .collect();
        for flag in row_flags.difference(&theirs) {
            problems.push(format!(
                "docs/programs.md names {flag} for {programs:?}, whose --help has no such flag"
            ));
        }
        for program in programs {
            documented
                .entry(program)
                .or_default()
                .extend(row_flags.iter().cloned());
        }
    }
    for (program, flags) in &help {
        let in_doc = documented.get(program).cloned().unwrap_or_default();
        for flag in flags.difference(&in_doc) {
            problems.push(format!(
                "`{program} --help` lists {flag}, docs/programs.md does not"
            ));
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn every_command_in_the_docs_gives_its_program_flags_it_has() {
    let help = help_flags();
    let mut pages = vec![repo_file("README.md")];
    for entry in std::fs::read_dir(repo_file("docs")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "md") {
            pages.push(path);
        }
    }
    let mut problems = Vec::new();
    for page in &pages {
        let markdown = std::fs::read_to_string(page).unwrap();
        let mut spans = code_spans(&markdown);
        // Fenced blocks: every line is a command too.
        for block in markdown.split("```").skip(1).step_by(2) {
            spans.extend(block.lines());
        }
        for span in spans {
            let Some(program) = program_of(span) else {
                continue;
            };
            // Only the command's own flags: what follows a `|` or `#` is another command or prose.
            let command = span.split(['|', '#']).next().unwrap_or(span);
            for flag in flags_in(command).difference(&help[program]) {
                problems.push(format!(
                    "{}: `{}` gives {program} {flag}, which its --help does not list",
                    page.strip_prefix(repo_file("")).unwrap_or(page).display(),
                    command.trim()
                ));
            }
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}
