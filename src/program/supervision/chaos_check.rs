//! What a chaos soak must leave true, checked from the run folder and what the supervisor saw:
//! every tick the plant ran has its row (a killed logger's successor gets what it missed from
//! the services' history), each restart as the
//! policy says, the robot bounded, no tick held or braked while the standby could answer, no
//! file of the run left in shared memory, and every process's memory flat. Pure functions of
//! their inputs, so each rule is unit-tested; `chaos.json` is their report.

use std::collections::BTreeMap;

use serde::Serialize;

use std::path::Path;

use super::chaos::{ChaosOptions, Fault, FaultKind, TARGET_ROLES};
use super::process_set::ProcessSet;
use super::report::Restart;
use crate::config::{FailureAction, Role, SupervisionConfig};
use crate::process::cli::Failure;
use crate::run::run_folder::{self, Open};
use crate::run::trace::{CommandSource, parse_row};

/// Rows a killed logger may lose before the kill: those received but not written yet (it
/// writes every 10 ticks, and a row waits for its tick's samples).
const LOGGER_ROWS_BEFORE: u64 = 40;
/// Ticks after a process is back in which its absence may still show (a restarted logger
/// subscribes, a thawed standby catches up with its queue).
const SETTLE_TICKS: u64 = 10;
/// A process's resident memory is flat when its last sample is at most this much above the
/// first: a quarter, or 4 MiB, whichever is more.
const RSS_GROWTH_FRACTION: f64 = 0.25;
const RSS_GROWTH_KIB: u64 = 4096;

/// One invariant: its name, whether it held, and what was found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Check {
    pub name: &'static str,
    pub held: bool,
    pub detail: String,
}

/// What the checks are given.
pub struct SoakRecord<'a> {
    pub faults: &'a [Fault],
    /// (tick, whose command) of every row of trace.csv.
    pub rows: &'a [(u64, CommandSource)],
    /// The ticks the plant ran (its last tick + 1).
    pub ticks_run: u64,
    pub restarts: &'a [Restart],
    pub supervision: &'a SupervisionConfig,
    /// `summary.json`'s `bounded`, `completed` and `diverged_at_s`.
    pub bounded: bool,
    pub completed: bool,
    pub diverged_at_s: Option<f64>,
    /// Files of the run left in /dev/shm or under the transport's root after the run.
    pub leftover_files: &'a [String],
    /// (process, first, last) resident memory in KiB of each process's latest instance.
    pub rss_kib: &'a [(&'static str, u64, u64)],
}

/// Inclusive tick ranges of a sorted list of ticks.
pub fn ranges(ticks: &[u64]) -> Vec<[u64; 2]> {
    let mut out: Vec<[u64; 2]> = Vec::new();
    for &tick in ticks {
        match out.last_mut() {
            Some(last) if last[1] + 1 == tick => last[1] = tick,
            _ => out.push([tick, tick]),
        }
    }
    out
}

fn ranges_text(ranges: &[[u64; 2]]) -> String {
    let shown: Vec<String> = ranges
        .iter()
        .take(20)
        .map(|[a, b]| {
            if a == b {
                a.to_string()
            } else {
                format!("{a}-{b}")
            }
        })
        .collect();
    let more = ranges.len().saturating_sub(shown.len());
    let mut text = shown.join(", ");
    if more > 0 {
        text += &format!(" and {more} more");
    }
    if text.is_empty() { "none".into() } else { text }
}

/// The tick windows in which `target` was down by a fault of one of `kinds`, widened by
/// `before` and [`SETTLE_TICKS`]; a window never closed runs to `end`.
fn windows(
    faults: &[Fault],
    target: Role,
    kinds: impl Fn(&FaultKind) -> bool,
    before: u64,
    end: u64,
) -> Vec<[u64; 2]> {
    faults
        .iter()
        .filter(|f| f.target == target.as_str() && kinds(&f.kind))
        .map(|f| {
            let back = f.back_at_tick.map_or(end, |t| t + SETTLE_TICKS);
            [f.tick.saturating_sub(before), back]
        })
        .collect()
}

fn within(tick: u64, windows: &[[u64; 2]]) -> bool {
    windows.iter().any(|[a, b]| (*a..=*b).contains(&tick))
}

/// The ticks in `0..ticks_run` without a row.
pub fn missing_ticks(rows: &[(u64, CommandSource)], ticks_run: u64) -> Vec<u64> {
    let mut present = vec![false; ticks_run as usize];
    for &(tick, _) in rows {
        if let Some(slot) = present.get_mut(tick as usize) {
            *slot = true;
        }
    }
    (0..ticks_run).filter(|&t| !present[t as usize]).collect()
}

/// Every check of a soak, in the order they are printed.
pub fn check(record: &SoakRecord) -> Vec<Check> {
    vec![
        rows_check(record),
        restarts_check(record),
        bounded_check(record),
        standby_check(record),
        files_check(record),
        memory_check(record),
    ]
}

/// The ticks without a row, the windows around the logger's kills, and the missing ticks
/// outside those windows.
/// The ticks outside every window.
fn outside(ticks: &[u64], windows: &[[u64; 2]]) -> Vec<u64> {
    ticks
        .iter()
        .copied()
        .filter(|&t| !within(t, windows))
        .collect()
}

fn lost_rows(record: &SoakRecord) -> (Vec<u64>, Vec<[u64; 2]>, Vec<u64>) {
    let missing = missing_ticks(record.rows, record.ticks_run);
    let logger_down = windows(
        record.faults,
        Role::Logger,
        |k| *k == FaultKind::Kill,
        LOGGER_ROWS_BEFORE,
        record.ticks_run,
    );
    let unexplained = outside(&missing, &logger_down);
    (missing, logger_down, unexplained)
}

/// Every tick has its row, the logger's kills included: a restarted logger first receives the
/// samples sent while it was down (each publisher keeps `bus::HISTORY` of them). The windows
/// around the kills are named, to tell a lost history from a loss elsewhere.
fn rows_check(record: &SoakRecord) -> Check {
    let (missing, logger_down, unexplained) = lost_rows(record);
    Check {
        name: "every tick has its row, the logger's kills included",
        held: missing.is_empty(),
        detail: format!(
            "{} of {} ticks without a row ({}); the logger down by a kill around ticks {}{}",
            missing.len(),
            record.ticks_run,
            ranges_text(&ranges(&missing)),
            ranges_text(&logger_down),
            if unexplained.is_empty() {
                String::new()
            } else {
                format!("; outside those: {}", ranges_text(&ranges(&unexplained)))
            }
        ),
    }
}

fn restarts_check(record: &SoakRecord) -> Check {
    let mut wrong = Vec::new();
    let mut told = Vec::new();
    for role in TARGET_ROLES {
        let name = role.as_str();
        let kills = record
            .faults
            .iter()
            .filter(|f| f.target == name && f.kind == FaultKind::Kill)
            .count() as u32;
        let restarts = record.restarts.iter().filter(|r| r.process == name).count() as u32;
        let policy = record.supervision.policy(role);
        let expected = match policy.action {
            FailureAction::Restart => kills.min(policy.max_restarts),
            FailureAction::Stop | FailureAction::LetGo => 0,
        };
        if kills > 0 || restarts > 0 {
            told.push(format!("{name} {kills} killed, {restarts} restarted"));
        }
        if restarts != expected {
            wrong.push(format!(
                "{name}: {restarts} restarts, the policy ({} up to {}) says {expected}",
                policy.action.as_str(),
                policy.max_restarts
            ));
        }
    }
    Check {
        name: "each restart as the policy says",
        held: wrong.is_empty(),
        detail: match wrong.is_empty() {
            true if told.is_empty() => "nothing was killed".into(),
            true => told.join("; "),
            false => wrong.join("; "),
        },
    }
}

fn bounded_check(record: &SoakRecord) -> Check {
    Check {
        name: "the robot bounded",
        held: record.bounded && record.completed && record.diverged_at_s.is_none(),
        detail: format!(
            "bounded {}, completed {}, diverged at {}",
            record.bounded,
            record.completed,
            record
                .diverged_at_s
                .map_or("-".into(), |t| format!("{t:.2} s"))
        ),
    }
}

/// Ticks whose command was held or braked, and those of them outside every window in which a
/// fault had the standby down (all of them without a standby).
fn substitutions(record: &SoakRecord) -> (Vec<u64>, Vec<u64>) {
    let substituted: Vec<u64> = record
        .rows
        .iter()
        .filter(|(_, source)| matches!(source, CommandSource::Held | CommandSource::Braked))
        .map(|&(tick, _)| tick)
        .collect();
    let standby_down = windows(
        record.faults,
        Role::Standby,
        |k| matches!(k, FaultKind::Kill | FaultKind::Stop { .. }),
        0,
        record.ticks_run,
    );
    let uncovered = outside(&substituted, &standby_down);
    (substituted, uncovered)
}

fn standby_check(record: &SoakRecord) -> Check {
    let (substituted, uncovered) = substitutions(record);
    let name = "no deadline missed by a command the standby could give";
    if record.supervision.standby.is_none() {
        return Check {
            name,
            held: true,
            detail: format!(
                "no standby: {} ticks held or braked, as the policy says",
                substituted.len()
            ),
        };
    }
    Check {
        name,
        held: uncovered.is_empty(),
        detail: format!(
            "{} ticks held or braked ({}){}",
            substituted.len(),
            ranges_text(&ranges(&substituted)),
            if uncovered.is_empty() {
                ", all while the standby was down".to_string()
            } else {
                format!(
                    "; NOT while the standby was down (it was late too): {}",
                    ranges_text(&ranges(&uncovered))
                )
            }
        ),
    }
}

fn files_check(record: &SoakRecord) -> Check {
    Check {
        name: "no file of the run left in /dev/shm",
        held: record.leftover_files.is_empty(),
        detail: match record.leftover_files {
            [] => "none".into(),
            files => files.join(", "),
        },
    }
}

fn memory_check(record: &SoakRecord) -> Check {
    let mut grown = Vec::new();
    let mut told = Vec::new();
    for &(process, first, last) in record.rss_kib {
        let allowed = first + ((first as f64 * RSS_GROWTH_FRACTION) as u64).max(RSS_GROWTH_KIB);
        told.push(format!("{process} {first} -> {last} KiB"));
        if last > allowed {
            grown.push(format!("{process} grew {first} -> {last} KiB"));
        }
    }
    Check {
        name: "memory of every process flat",
        held: grown.is_empty(),
        detail: match grown.is_empty() {
            true => told.join(", "),
            false => grown.join(", "),
        },
    }
}

/// How many faults of each kind went to each target: "controller": {"kill": 3, "stop": 2}.
pub fn fault_counts(faults: &[Fault]) -> BTreeMap<&'static str, BTreeMap<&'static str, u64>> {
    let mut counts: BTreeMap<&'static str, BTreeMap<&'static str, u64>> = BTreeMap::new();
    for fault in faults {
        let kind = match fault.kind {
            FaultKind::Kill => "kill",
            FaultKind::Stop { .. } => "stop",
            FaultKind::MonitorAttach => "attach",
            FaultKind::MonitorLeave { .. } => "leave",
            FaultKind::CpuLoad { .. } => "cpu_load",
            FaultKind::MemoryPressure { .. } => "memory_pressure",
        };
        *counts
            .entry(fault.target)
            .or_default()
            .entry(kind)
            .or_default() += 1;
    }
    counts
}

/// `chaos.json`: the soak's settings, its faults, and what held.
#[derive(Debug, Clone, Serialize)]
pub struct ChaosReport<'a> {
    pub seed: u64,
    pub every_s: [f64; 2],
    pub fault_counts: BTreeMap<&'static str, BTreeMap<&'static str, u64>>,
    pub faults: &'a [Fault],
    pub ticks_run: u64,
    pub rows_lost: u64,
    pub rows_lost_ranges: Vec<[u64; 2]>,
    /// Of the rows lost, those outside every window around a logger kill.
    pub rows_lost_outside_logger_kills: u64,
    /// Rows whose command was held or braked, and the standby's (from trace.csv).
    pub ticks_held_or_braked: u64,
    /// Of the held or braked, those while no fault had the standby down (with a standby).
    pub ticks_held_while_standby_up: u64,
    pub ticks_standby: u64,
    /// The worst jump of the applied command at a switch (summary.json's `standby`).
    pub max_jump_v: Option<f64>,
    pub max_jump_w: Option<f64>,
    pub checks: Vec<Check>,
    pub all_held: bool,
}

impl<'a> ChaosReport<'a> {
    /// The report of a soak with `options` from its record; the summary gives the jumps.
    pub fn new(
        options: ChaosOptions,
        record: &SoakRecord<'a>,
        summary: &serde_json::Value,
    ) -> Self {
        let checks = check(record);
        let (missing, _, unexplained) = lost_rows(record);
        let count = |wanted: &[CommandSource]| {
            record
                .rows
                .iter()
                .filter(|(_, source)| wanted.contains(source))
                .count() as u64
        };
        ChaosReport {
            seed: options.seed,
            every_s: [options.every_s.0, options.every_s.1],
            fault_counts: fault_counts(record.faults),
            faults: record.faults,
            ticks_run: record.ticks_run,
            rows_lost: missing.len() as u64,
            rows_lost_ranges: ranges(&missing),
            rows_lost_outside_logger_kills: unexplained.len() as u64,
            ticks_held_or_braked: count(&[CommandSource::Held, CommandSource::Braked]),
            ticks_held_while_standby_up: match record.supervision.standby {
                Some(_) => substitutions(record).1.len() as u64,
                None => 0,
            },
            ticks_standby: count(&[CommandSource::Standby]),
            max_jump_v: summary["standby"]["max_jump_v"].as_f64(),
            max_jump_w: summary["standby"]["max_jump_w"].as_f64(),
            all_held: checks.iter().all(|c| c.held),
            checks,
        }
    }

    /// The lines printed at the soak's end.
    pub fn lines(&self) -> Vec<String> {
        let counts: Vec<String> = self
            .fault_counts
            .iter()
            .map(|(target, kinds)| {
                let kinds: Vec<String> = kinds.iter().map(|(k, n)| format!("{n} {k}")).collect();
                format!("{target} {}", kinds.join(" + "))
            })
            .collect();
        let jump = match (self.max_jump_v, self.max_jump_w) {
            (Some(v), Some(w)) => {
                format!("; worst jump at a switch |Δv| {v:.3} m/s, |Δω| {w:.3} rad/s")
            }
            _ => String::new(),
        };
        let mut lines = vec![
            format!(
                "chaos (seed {}, a fault every {}-{} s): {} faults: {}",
                self.seed,
                self.every_s[0],
                self.every_s[1],
                self.faults.len(),
                counts.join(", ")
            ),
            format!(
                "chaos: {} ticks, {} rows lost, {} on the standby's command, {} held or braked{jump}",
                self.ticks_run, self.rows_lost, self.ticks_standby, self.ticks_held_or_braked
            ),
        ];
        for check in &self.checks {
            let mark = if check.held { "held" } else { "FAILED" };
            lines.push(format!("chaos: {mark}: {}: {}", check.name, check.detail));
        }
        lines
    }
}

/// What the supervisor knows at a soak's end besides the run folder.
pub struct SoakEnd<'a> {
    pub faults: &'a [Fault],
    pub restarts: &'a [Restart],
    pub set: &'a ProcessSet,
    pub supervision: &'a SupervisionConfig,
    /// The run's files still in /dev/shm or under the transport's root after it was released.
    pub leftover_files: &'a [String],
}

/// Checks the soak of run folder `out` (its trace and `summary`), writes `chaos.json`, prints
/// the report's lines; the names of the invariants that failed, if any.
pub fn report(
    out: &Path,
    options: ChaosOptions,
    end: &SoakEnd,
    summary: &serde_json::Value,
) -> Result<Option<String>, Failure> {
    let rows = trace_sources(&out.join(run_folder::TRACE_FILE))?;
    // Each process's latest instance: its first sample against its last.
    let rss: Vec<(&'static str, u64, u64)> = end
        .set
        .slots
        .iter()
        .filter_map(|s| {
            Some((
                s.role().as_str(),
                s.instance_rss_first_kib?.1,
                s.rss_last_kib?,
            ))
        })
        .collect();
    let record = SoakRecord {
        faults: end.faults,
        rows: &rows,
        ticks_run: rows.iter().map(|r| r.0 + 1).max().unwrap_or(0),
        restarts: end.restarts,
        supervision: end.supervision,
        bounded: summary["bounded"].as_bool() == Some(true),
        completed: summary["completed"].as_bool() == Some(true),
        diverged_at_s: summary["diverged_at_s"].as_f64(),
        leftover_files: end.leftover_files,
        rss_kib: &rss,
    };
    let report = ChaosReport::new(options, &record, summary);
    let text = serde_json::to_string_pretty(&report).map_err(Failure::runtime)? + "\n";
    run_folder::write_file(&out.join(run_folder::CHAOS_FILE), Open::Replace, &text)?;
    for line in report.lines() {
        crate::say!("{line}");
    }
    let failed: Vec<&str> = report
        .checks
        .iter()
        .filter(|c| !c.held)
        .map(|c| c.name)
        .collect();
    Ok((!failed.is_empty()).then(|| failed.join("; ")))
}

/// (tick, whose command) of every complete row of the run folder's trace.
pub fn trace_sources(trace: &Path) -> std::io::Result<Vec<(u64, CommandSource)>> {
    let text = std::fs::read_to_string(trace)?;
    Ok(text
        .lines()
        .skip(1)
        .filter_map(parse_row)
        .map(|row| (row.tick, row.command_source))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{StandbyConfig, SupervisionConfig};

    fn fault(target: &'static str, kind: FaultKind, tick: u64, back: Option<u64>) -> Fault {
        Fault {
            at_s: tick as f64 * 0.01,
            tick,
            target,
            pid: 1,
            kind,
            back_at_tick: back,
        }
    }

    fn restart(process: &'static str) -> Restart {
        Restart {
            process,
            exit: "killed by signal 9".into(),
            after_tick: None,
            checkpoint_tick: None,
            restart_ms: 1.0,
        }
    }

    fn with_standby() -> SupervisionConfig {
        SupervisionConfig {
            standby: Some(StandbyConfig {
                law: None,
                command: None,
                action: FailureAction::Restart,
                max_restarts: 3,
            }),
            ..SupervisionConfig::default()
        }
    }

    struct Case {
        faults: Vec<Fault>,
        rows: Vec<(u64, CommandSource)>,
        restarts: Vec<Restart>,
        supervision: SupervisionConfig,
        leftover: Vec<String>,
        rss: Vec<(&'static str, u64, u64)>,
    }

    impl Case {
        fn new() -> Self {
            Case {
                faults: Vec::new(),
                rows: (0..1000).map(|t| (t, CommandSource::Controller)).collect(),
                restarts: Vec::new(),
                supervision: with_standby(),
                leftover: Vec::new(),
                rss: vec![("controller", 20_000, 20_500)],
            }
        }

        fn checks(&self) -> Vec<Check> {
            check(&SoakRecord {
                faults: &self.faults,
                rows: &self.rows,
                ticks_run: 1000,
                restarts: &self.restarts,
                supervision: &self.supervision,
                bounded: true,
                completed: true,
                diverged_at_s: None,
                leftover_files: &self.leftover,
                rss_kib: &self.rss,
            })
        }

        fn held(&self) -> Vec<bool> {
            self.checks().iter().map(|c| c.held).collect()
        }
    }

    #[test]
    fn a_clean_soak_holds_every_invariant() {
        assert_eq!(Case::new().held(), [true; 6]);
    }

    #[test]
    fn no_row_may_be_missing_not_even_around_a_logger_kill() {
        let mut case = Case::new();
        case.faults
            .push(fault("logger", FaultKind::Kill, 500, Some(520)));
        case.restarts.push(restart("logger"));
        assert_eq!(case.held(), [true; 6]);
        case.rows.retain(|(t, _)| !(480..=525).contains(t));
        let rows = &case.checks()[0];
        assert!(
            !rows.held,
            "the history should have given the restarted logger these"
        );
        assert!(
            rows.detail
                .contains("46 of 1000 ticks without a row (480-525)"),
            "{}",
            rows.detail
        );
        // A row missing away from every kill is named as such.
        case.rows.retain(|(t, _)| *t != 900);
        let rows = &case.checks()[0];
        assert!(!rows.held);
        assert!(
            rows.detail.contains("outside those: 900"),
            "{}",
            rows.detail
        );
        // A stopped logger loses nothing: its stop explains no gap.
        let mut stopped = Case::new();
        stopped
            .faults
            .push(fault("logger", FaultKind::Stop { ms: 500 }, 500, Some(550)));
        stopped.rows.retain(|(t, _)| *t != 510);
        assert!(!stopped.checks()[0].held);
    }

    #[test]
    fn restarts_must_follow_the_policy() {
        let mut case = Case::new();
        case.faults
            .push(fault("controller", FaultKind::Kill, 100, Some(110)));
        assert!(!case.checks()[1].held, "a kill and no restart");
        case.restarts.push(restart("controller"));
        assert!(case.checks()[1].held);
        case.restarts.push(restart("standby"));
        let restarts = &case.checks()[1];
        assert!(!restarts.held, "a restart no kill explains");
        assert!(
            restarts.detail.contains("standby: 1 restarts"),
            "{}",
            restarts.detail
        );
        // Spent: a fourth kill of the standby (at most 3) is let go, not restarted.
        let mut spent = Case::new();
        for k in 0..4 {
            spent.faults.push(fault(
                "standby",
                FaultKind::Kill,
                100 * k,
                Some(100 * k + 5),
            ));
        }
        spent.restarts = (0..3).map(|_| restart("standby")).collect();
        assert!(spent.checks()[1].held, "{:?}", spent.checks()[1]);
    }

    #[test]
    fn a_held_tick_is_allowed_only_while_the_standby_is_down() {
        let mut case = Case::new();
        case.faults.push(fault(
            "standby",
            FaultKind::Stop { ms: 300 },
            200,
            Some(230),
        ));
        case.rows[210].1 = CommandSource::Held;
        case.rows[238].1 = CommandSource::Braked;
        assert!(case.checks()[3].held, "{:?}", case.checks()[3]);
        case.rows[600].1 = CommandSource::Held;
        let standby = &case.checks()[3];
        assert!(!standby.held);
        assert!(
            standby
                .detail
                .contains("NOT while the standby was down (it was late too): 600"),
            "{}",
            standby.detail
        );
        // A standby never back (let go) covers the rest of the run.
        case.faults
            .push(fault("standby", FaultKind::Kill, 590, None));
        assert!(case.checks()[3].held);
        // Without a standby, holding is the policy.
        case.supervision = SupervisionConfig::default();
        case.faults.clear();
        assert!(case.checks()[3].held);
    }

    #[test]
    fn leftover_files_and_growing_memory_are_named() {
        let mut case = Case::new();
        case.leftover = vec!["/dev/shm/na_x_y".into()];
        case.rss.push(("logger", 10_000, 19_000));
        let held = case.held();
        assert_eq!(held, [true, true, true, true, false, false]);
        assert!(case.checks()[4].detail.contains("na_x_y"));
        assert!(
            case.checks()[5]
                .detail
                .contains("logger grew 10000 -> 19000")
        );
    }

    #[test]
    fn ranges_join_consecutive_ticks() {
        assert_eq!(ranges(&[1, 2, 3, 7, 9, 10]), [[1, 3], [7, 7], [9, 10]]);
        assert_eq!(ranges_text(&ranges(&[1, 2, 3, 7])), "1-3, 7");
        assert_eq!(ranges_text(&[]), "none");
    }
}
