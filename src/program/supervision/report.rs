//! What the supervisor reports: its progress line, and the fields only it knows, added to the
//! logger's `summary.json` (adding fields, changing none).

use std::path::Path;

use super::process_set::ProcessSet;
use crate::process::cli::Failure;
use crate::process::realtime::{KnobReport, ProcessReport};
use crate::process::wait::SpinReport;
use crate::run::run_folder;
use crate::run::trace::CommandSource;
use crate::wire::samples;

/// A restart the supervisor performed, as recorded in summary.json.
#[derive(Debug, serde::Serialize)]
pub struct Restart {
    pub process: &'static str,
    pub exit: String,
    /// Last tick the controller had reported before the failure.
    pub after_tick: Option<u64>,
    /// Tick of the checkpoint handed to a restarted controller.
    pub checkpoint_tick: Option<u64>,
    /// From noticing the failure to the new instance being ready.
    pub restart_ms: f64,
}

/// The line printed each second while the run goes on; the restarts so far, per process.
pub fn progress_line(
    status: &samples::Status,
    plant: Option<&samples::Applied>,
    ticks: u64,
    period: f64,
    restarts: &[Restart],
) -> String {
    let [e1, e2, e3] = status.e;
    let mut per_process: Vec<(&str, usize)> = Vec::new();
    for restart in restarts {
        match per_process.iter_mut().find(|(p, _)| *p == restart.process) {
            Some((_, n)) => *n += 1,
            None => per_process.push((restart.process, 1)),
        }
    }
    let restarts = if per_process.is_empty() {
        "0".to_string()
    } else {
        let named: Vec<String> = per_process
            .iter()
            .map(|(p, n)| format!("{p} {n}"))
            .collect();
        named.join(", ")
    };
    // The plant past the controller's newest answer: the loop is stalled, and the line says
    // what the plant does instead of repeating the last status.
    if let Some(applied) = plant.filter(|a| a.tick > status.tick + STALL_TICKS) {
        return format!(
            "[{:6.2} s] tick {:>5}/{ticks}  the controller silent since tick {} ({:.2} s): the plant {}  restarts {restarts}",
            applied.tick as f64 * period,
            applied.tick,
            status.tick + 1,
            (applied.tick - status.tick) as f64 * period,
            what_the_plant_applies(applied.flags)
        );
    }
    format!(
        "[{:6.2} s] tick {:>5}/{ticks}  e = ({e1:+.4}, {e2:+.4}, {e3:+.4})  v = {:+.3} w = {:+.3}  mean diag(P) = {:.4}  restarts {restarts}",
        status.tick as f64 * period,
        status.tick,
        status.v,
        status.w,
        status.p_mean_diag
    )
}

/// Ticks the plant may be ahead of the controller's newest status before the progress line
/// calls the controller silent (a status follows its command by the deferred work).
const STALL_TICKS: u64 = 2;

/// What the plant did on a tick, by its `Applied` flags.
fn what_the_plant_applies(bits: u32) -> &'static str {
    match CommandSource::of_applied_flags(bits) {
        CommandSource::Standby => "applies the standby's command",
        CommandSource::Braked => "brakes",
        CommandSource::Held => "holds the last command",
        CommandSource::Controller => "applies the controller's command",
    }
}

/// What the real-time profile of a run took effect as: `summary.json`'s `realtime`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RealtimeSummary {
    /// "applied" (real time: each knob below says whether it took effect) or "off".
    pub profile: &'static str,
    /// With "applied": how many of the knobs asked for took effect, "all", "partly" or "none"
    /// (not root, every knob refused), or "nothing asked".
    #[serde(skip_serializing_if = "Option::is_none")]
    pub took_effect: Option<&'static str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<&'static str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cpu_dma_latency_us: Option<KnobReport>,
    /// Per process, the knobs it applied to itself (its latest instance, after a restart).
    pub processes: std::collections::BTreeMap<&'static str, ProcessReport>,
    /// Per process that waited by spinning (`wait = "spin"`), what the polling cost.
    #[serde(skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub spin: std::collections::BTreeMap<&'static str, SpinReport>,
}

impl RealtimeSummary {
    /// A lockstep run: the system is not touched.
    pub fn off() -> Self {
        RealtimeSummary {
            profile: "off",
            took_effect: None,
            reason: Some("lockstep runs never touch the system"),
            cpu_dma_latency_us: None,
            processes: Default::default(),
            spin: Default::default(),
        }
    }

    /// A real-time run: the hold of `/dev/cpu_dma_latency` and what each process reported.
    pub fn applied(
        cpu_dma_latency_us: Option<KnobReport>,
        processes: impl IntoIterator<Item = (&'static str, ProcessReport)>,
    ) -> Self {
        let mut summary = RealtimeSummary {
            profile: "applied",
            took_effect: None,
            reason: None,
            cpu_dma_latency_us,
            processes: processes.into_iter().collect(),
            spin: Default::default(),
        };
        let (asked, refused) = (summary.knobs().count(), summary.not_applied().len());
        summary.took_effect = Some(match (asked, refused) {
            (0, _) => "nothing asked",
            (_, 0) => "all",
            (asked, refused) if refused == asked => "none",
            _ => "partly",
        });
        summary
    }

    /// Every knob asked for, the idle-state hold first.
    fn knobs(&self) -> impl Iterator<Item = &KnobReport> {
        self.cpu_dma_latency_us
            .iter()
            .chain(self.processes.values().flat_map(|knobs| knobs.values()))
    }

    /// The same, with what the processes that spun spent on it (known once they ended).
    pub fn with_spin(mut self, spin: impl IntoIterator<Item = (&'static str, SpinReport)>) -> Self {
        self.spin = spin.into_iter().collect();
        self
    }

    /// Not applied on request (the latency harness's `--no-realtime`).
    pub fn not_requested() -> Self {
        RealtimeSummary {
            reason: Some("turned off on the command line"),
            ..Self::off()
        }
    }

    /// The one line the supervisor prints at the start.
    pub fn line(&self) -> String {
        if let Some(reason) = self.reason {
            return format!("real-time profile off: {reason}");
        }
        let mut parts: Vec<String> = self
            .cpu_dma_latency_us
            .iter()
            .map(|k| k.describe("cpu_dma_latency_us"))
            .collect();
        for (process, knobs) in &self.processes {
            if !knobs.is_empty() {
                let described: Vec<String> = knobs.iter().map(|(n, k)| k.describe(n)).collect();
                parts.push(format!("{process}: {}", described.join(", ")));
            }
        }
        let refused = self.not_applied().len();
        let asked = self.knobs().count();
        if parts.is_empty() {
            "real-time profile: the scenario asks for nothing".into()
        } else if refused == 0 {
            format!("real-time profile: {}", parts.join("; "))
        } else {
            format!(
                "real-time profile ({} of {asked} knobs took effect): {}",
                asked - refused,
                parts.join("; ")
            )
        }
    }

    /// The knobs that did not take effect, as `process.knob` (or `cpu_dma_latency_us`).
    pub fn not_applied(&self) -> Vec<String> {
        let dma = self
            .cpu_dma_latency_us
            .iter()
            .filter(|k| !k.applied)
            .map(|_| "cpu_dma_latency_us".to_string());
        let knobs = self.processes.iter().flat_map(|(process, knobs)| {
            knobs
                .iter()
                .filter(|(_, k)| !k.applied)
                .map(move |(name, _)| format!("{process}.{name}"))
        });
        dma.chain(knobs).collect()
    }
}

/// What only the supervisor knows of a run, for `summary.json`.
pub struct SupervisorFacts<'a> {
    pub restarts: &'a [Restart],
    pub realtime: &'a RealtimeSummary,
    pub steal_percent: Option<f64>,
    /// Why the run was stopped, when a process failed.
    pub failure: Option<&'a str>,
}

/// The summary a run gets when its logger wrote none (it died and could not be restarted, or its
/// disk filled up): what the supervisor knows, so that every run folder says what happened.
fn summary_without_logger() -> serde_json::Value {
    serde_json::json!({
        "completed": false,
        "interrupted": false,
        "run_state": "failed",
        "written_by": "supervisor (the logger wrote no summary)",
    })
}

/// Adds each process's peak RSS, its RSS at the first and last report, the restarts, what the
/// real-time profile took effect as, the machine, the CPU time the hypervisor stole from it
/// while the run went (`steal_percent`, real-time runs) and why the run was stopped (`failure`)
/// to the logger's summary.json, or to one of its own when the logger wrote none; returns the
/// summary (None when there is no run folder).
pub fn add_supervisor_fields(
    out: &Path,
    set: &ProcessSet,
    facts: &SupervisorFacts,
) -> Result<Option<serde_json::Value>, Failure> {
    let path = out.join(run_folder::SUMMARY_FILE);
    let mut summary = match std::fs::read_to_string(&path) {
        Ok(text) => serde_json::from_str::<serde_json::Value>(&text)
            .map_err(|e| Failure::runtime(format!("{}: {e}", path.display())))?,
        Err(_) if !out.is_dir() => return Ok(None),
        Err(_) => summary_without_logger(),
    };
    if let Some(failure) = facts.failure {
        summary["failure"] = failure.into();
    }
    let rss: serde_json::Map<String, serde_json::Value> = set
        .slots
        .iter()
        .map(|s| (s.role().to_string(), s.peak_rss_kib.into()))
        .collect();
    summary["peak_rss_kib"] = rss.into();
    let samples: serde_json::Map<String, serde_json::Value> = set
        .slots
        .iter()
        .map(|s| {
            (
                s.role().to_string(),
                serde_json::json!({ "first": s.rss_first_kib, "last": s.rss_last_kib }),
            )
        })
        .collect();
    summary["rss_kib"] = samples.into();
    summary["restarts"] =
        serde_json::to_value(facts.restarts).map_err(|e| Failure::runtime(e.to_string()))?;
    summary["realtime"] =
        serde_json::to_value(facts.realtime).map_err(|e| Failure::runtime(e.to_string()))?;
    // The machine the run's timing figures hold for.
    summary["machine"] = serde_json::to_value(crate::process::machine::MachineFacts::read())
        .map_err(|e| Failure::runtime(e.to_string()))?;
    if let Some(steal) = facts.steal_percent {
        summary["steal_percent"] = steal.into();
    }
    run_folder::write_summary(out, &summary)?;
    Ok(Some(summary))
}

/// "585/600 ticks; the logger missed ticks 200-214; the reference did not deliver ticks 77-84
/// (rows from the trajectory)": the rows written, and which process did not deliver what: ticks
/// with no row because the logger never received their plant samples (`missing_tick_ranges`),
/// rows whose reference never came (`reference_not_received_ranges`) and ticks the controller
/// never answered (`controller_silent_ranges`).
fn ticks_logged(summary: &serde_json::Value) -> String {
    let mut line = format!("{}/{} ticks", summary["ticks"], summary["ticks_planned"]);
    let gaps = [
        ("missing_tick_ranges", "the logger missed", ""),
        (
            "reference_not_received_ranges",
            "the reference did not deliver",
            " (rows from the trajectory)",
        ),
        (
            "controller_silent_ranges",
            "the controller did not answer",
            "",
        ),
    ];
    for (key, who, rows) in gaps {
        if let Some(ticks) = tick_ranges_text(&summary[key]) {
            line.push_str(&format!("; {who} {ticks}{rows}"));
        }
    }
    line
}

/// Ranges shown on the end line before the rest are counted.
const RANGES_SHOWN: usize = 4;

/// "tick 7", "ticks 200-213, 400", "ticks 1-2, 4, 6, 8 and 3 more ranges (12 ticks)"; None for
/// no range.
fn tick_ranges_text(ranges: &serde_json::Value) -> Option<String> {
    let ranges: Vec<(u64, u64)> = ranges
        .as_array()?
        .iter()
        .filter_map(|range| Some((range[0].as_u64()?, range[1].as_u64()?)))
        .collect();
    let text = |&(from, to): &(u64, u64)| match from == to {
        true => from.to_string(),
        false => format!("{from}-{to}"),
    };
    let shown: Vec<String> = ranges.iter().take(RANGES_SHOWN).map(text).collect();
    match ranges.as_slice() {
        [] => None,
        [(from, to)] if from == to => Some(format!("tick {from}")),
        _ if ranges.len() <= RANGES_SHOWN => Some(format!("ticks {}", shown.join(", "))),
        _ => {
            let ticks: u64 = ranges.iter().map(|(from, to)| to - from + 1).sum();
            Some(format!(
                "ticks {} and {} more ranges ({ticks} ticks)",
                shown.join(", "),
                ranges.len() - RANGES_SHOWN
            ))
        }
    }
}

/// " (covered: the standby's command on 200 ticks, held 5, braked 0)": what the plant applied
/// on the ticks whose command was late (`command_sources`); nothing when none was.
fn misses_covered(summary: &serde_json::Value) -> String {
    let count = |source: &str| summary["command_sources"][source].as_u64().unwrap_or(0);
    if summary["deadline_misses"].as_u64().unwrap_or(0) == 0 {
        return String::new();
    }
    format!(
        " (covered: the standby's command on {} ticks, held {}, braked {})",
        count("standby"),
        count("held"),
        count("braked")
    )
}

/// The few lines printed at the end of a completed run.
pub fn print_human_summary(summary: &serde_json::Value, out: &Path) {
    let num = |v: &serde_json::Value| v.as_f64().map_or("-".into(), |x| format!("{x:.4}"));
    let triple = |v: &serde_json::Value| match v.as_array() {
        Some(a) => format!("[{}]", a.iter().map(num).collect::<Vec<_>>().join(", ")),
        None => "-".into(),
    };
    // The logger's words; a summary the supervisor wrote itself has none.
    let verdict = summary["verdict"].as_str().unwrap_or("no verdict");
    crate::say!(
        "{} seed {}: {verdict}; run {} ({})",
        summary["controller"].as_str().unwrap_or("?"),
        summary["seed"],
        summary["run_state"].as_str().unwrap_or("?"),
        ticks_logged(summary)
    );
    crate::say!(
        "rms e before change {}, after {}",
        triple(&summary["rms_e_before_change"]),
        triple(&summary["rms_e_after_change"])
    );
    let latency = &summary["latency_us"];
    crate::say!(
        "deadline misses {}{}; pose->command latency p50 {} us, p99 {} us, max {} us",
        summary["deadline_misses"],
        misses_covered(summary),
        num(&latency["p50"]),
        num(&latency["p99"]),
        num(&latency["max"])
    );
    crate::say!("run folder: {}", out.display());
}

#[cfg(test)]
mod tests {
    use super::*;

    fn knob(requested: &str, reason: Option<&str>) -> KnobReport {
        KnobReport {
            requested: requested.into(),
            applied: reason.is_none(),
            reason: reason.map(String::from),
        }
    }

    #[test]
    fn the_start_line_names_every_knob_and_what_became_of_it() {
        let summary = RealtimeSummary::applied(
            Some(knob("0", None)),
            [
                (
                    "controller",
                    [(
                        "scheduler".to_string(),
                        knob("fifo:50", Some("EPERM: Operation not permitted")),
                    )]
                    .into(),
                ),
                ("logger", ProcessReport::new()),
            ],
        );
        assert_eq!(
            summary.line(),
            "real-time profile (1 of 2 knobs took effect): cpu_dma_latency_us=0 ok; controller: scheduler=fifo:50 NOT APPLIED (EPERM: Operation not permitted)"
        );
        assert_eq!(summary.took_effect, Some("partly"));
        let json = serde_json::to_value(&summary).unwrap();
        assert_eq!(
            json["processes"]["controller"]["scheduler"]["applied"],
            false
        );
        assert_eq!(json["cpu_dma_latency_us"]["requested"], "0");
    }

    #[test]
    fn the_end_line_names_the_process_that_did_not_deliver() {
        let summary = serde_json::json!({
            "ticks": 400, "ticks_planned": 400, "missing_tick_ranges": [],
            "reference_not_received_ranges": [[77, 84]],
            "controller_silent_ranges": [[1, 2], [4, 4], [6, 6], [8, 8], [10, 12], [20, 24]],
        });
        assert_eq!(
            ticks_logged(&summary),
            "400/400 ticks; the reference did not deliver ticks 77-84 (rows from the trajectory); \
             the controller did not answer ticks 1-2, 4, 6, 8 and 2 more ranges (13 ticks)"
        );
    }

    #[test]
    fn the_end_line_says_what_covered_the_deadline_misses() {
        let summary = |misses: u64| {
            serde_json::json!({
                "deadline_misses": misses,
                "command_sources": {"controller": 600, "standby": 198, "held": 2, "braked": 0},
            })
        };
        assert_eq!(misses_covered(&summary(0)), "");
        assert_eq!(
            misses_covered(&summary(200)),
            " (covered: the standby's command on 198 ticks, held 2, braked 0)"
        );
    }

    #[test]
    fn the_end_line_names_the_ticks_the_logger_missed() {
        let summary = |ranges: serde_json::Value| serde_json::json!({ "ticks": 585, "ticks_planned": 600, "missing_tick_ranges": ranges });
        assert_eq!(
            ticks_logged(&summary(serde_json::json!([]))),
            "585/600 ticks"
        );
        assert_eq!(
            ticks_logged(&summary(serde_json::json!([[200, 213], [400, 400]]))),
            "585/600 ticks; the logger missed ticks 200-213, 400"
        );
        assert_eq!(
            ticks_logged(&summary(serde_json::json!([[7, 7]]))),
            "585/600 ticks; the logger missed tick 7"
        );
    }

    #[test]
    fn the_progress_line_counts_restarts_per_process() {
        let restart = |process| Restart {
            process,
            exit: "killed by SIGKILL".into(),
            after_tick: None,
            checkpoint_tick: None,
            restart_ms: 1.0,
        };
        let status = samples::Status {
            tick: 150,
            ..Default::default()
        };
        let line = |restarts: &[Restart]| progress_line(&status, None, 400, 0.01, restarts);
        assert!(line(&[]).ends_with("restarts 0"), "{}", line(&[]));
        let both = [
            restart("controller"),
            restart("bridge"),
            restart("controller"),
        ];
        assert!(
            line(&both).ends_with("restarts controller 2, bridge 1"),
            "{}",
            line(&both)
        );
        assert!(line(&both).starts_with("[  1.50 s] tick   150/400"));
    }

    #[test]
    fn the_progress_line_says_what_the_plant_does_while_the_controller_is_silent() {
        use crate::paper::flags;
        let status = samples::Status {
            tick: 150,
            ..Default::default()
        };
        let plant = |tick, flags| samples::Applied {
            tick,
            flags,
            ..Default::default()
        };
        let line =
            |applied: samples::Applied| progress_line(&status, Some(&applied), 400, 0.01, &[]);
        // Caught up (a status follows its command): the usual line.
        assert!(
            line(plant(151, 0)).contains("e = ("),
            "{}",
            line(plant(151, 0))
        );
        let braking = line(plant(250, flags::COMMAND_LATE | flags::BRAKING));
        assert_eq!(
            braking,
            "[  2.50 s] tick   250/400  the controller silent since tick 151 (1.00 s): the plant brakes  restarts 0"
        );
        assert!(
            line(plant(160, flags::COMMAND_LATE | flags::COMMAND_HELD))
                .contains("the plant holds the last command")
        );
        assert!(
            line(plant(160, flags::COMMAND_LATE | flags::STANDBY_COMMAND))
                .contains("the plant applies the standby's command")
        );
    }

    #[test]
    fn the_profile_says_whether_all_some_or_none_of_its_knobs_took_effect() {
        let refused = || knob("-20", Some("EACCES: Permission denied"));
        let process = |knobs: Vec<(&str, KnobReport)>| {
            knobs
                .into_iter()
                .map(|(n, k)| (n.to_string(), k))
                .collect::<ProcessReport>()
        };
        let none = RealtimeSummary::applied(
            Some(knob("0", Some("EACCES: Permission denied"))),
            [("controller", process(vec![("nice", refused())]))],
        );
        assert_eq!(none.took_effect, Some("none"));
        assert_eq!(
            none.not_applied(),
            ["cpu_dma_latency_us", "controller.nice"]
        );
        assert!(
            none.line()
                .starts_with("real-time profile (0 of 2 knobs took effect): ")
        );
        let json = serde_json::to_value(&none).unwrap();
        assert_eq!(
            (&json["profile"], &json["took_effect"]),
            (&"applied".into(), &"none".into())
        );
        let all =
            RealtimeSummary::applied(None, [("plant", process(vec![("nice", knob("-5", None))]))]);
        assert_eq!(all.took_effect, Some("all"));
        assert_eq!(all.line(), "real-time profile: plant: nice=-5 ok");
        let nothing = RealtimeSummary::applied(None, [("plant", ProcessReport::new())]);
        assert_eq!(nothing.took_effect, Some("nothing asked"));
        assert!(serde_json::to_value(RealtimeSummary::off()).unwrap()["took_effect"].is_null());
    }

    #[test]
    fn a_lockstep_run_says_the_profile_is_off_and_why() {
        let off = RealtimeSummary::off();
        assert_eq!(
            off.line(),
            "real-time profile off: lockstep runs never touch the system"
        );
        assert_eq!(serde_json::to_value(&off).unwrap()["profile"], "off");
    }
}
