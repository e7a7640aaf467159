//! What the `monitor` shows, with no transport in it: the latest samples of a run, round-trip
//! latency and controller compute time over the last second, what to conclude when samples stop,
//! and the text of both views (the full-screen table and the plain one-line log).

use std::collections::VecDeque;
use std::time::Duration;

use crate::run::stats::{DurationHistogram, Percentiles};
use crate::wire::samples::{
    Pose, RUN_DIVERGED, RUN_FAILED, RUN_FINISHED, RUN_INTERRUPTED, RUN_RUNNING, Reference,
    RunState, Status,
};

/// Name of every monitor's node (monitors do not count as a run being there).
pub const NODE_NAME: &str = "monitor";
/// Name of the node whose presence means the run is going.
const PLANT_NODE: &str = "plant";
/// Span of the windowed statistics, in CLOCK_MONOTONIC ns of the samples' stamps.
pub const WINDOW_NS: u64 = 1_000_000_000;
/// No sample for this long: time to look whether the run is still there.
pub const SILENCE_LIMIT: Duration = Duration::from_secs(2);
/// How long a run whose processes are still starting may stay silent (the supervisor's own
/// limit for a child to become ready).
pub const STARTUP_LIMIT: Duration = Duration::from_secs(20);
/// References kept to find the one of the shown pose's tick (they come one tick ahead).
const REFERENCES_KEPT: usize = 8;

/// Durations stamped with CLOCK_MONOTONIC, kept while their stamp is within the window before the
/// newest stamp.
#[derive(Debug, Clone)]
pub struct RecentDurations {
    span_ns: u64,
    entries: VecDeque<(u64, u64)>,
}

impl Default for RecentDurations {
    fn default() -> Self {
        RecentDurations {
            span_ns: WINDOW_NS,
            entries: VecDeque::new(),
        }
    }
}

impl RecentDurations {
    pub fn push(&mut self, stamp_ns: u64, duration_ns: u64) {
        self.entries.push_back((stamp_ns, duration_ns));
        let newest = self.entries.iter().map(|e| e.0).max().unwrap_or(stamp_ns);
        while self
            .entries
            .front()
            .is_some_and(|&(stamp, _)| stamp + self.span_ns <= newest)
        {
            self.entries.pop_front();
        }
    }

    /// Percentiles in µs of what is in the window; None when it is empty.
    pub fn percentiles_us(&self) -> Option<Percentiles> {
        let mut histogram = DurationHistogram::default();
        for &(_, duration) in &self.entries {
            histogram.record_ns(duration);
        }
        histogram.percentiles_us()
    }
}

/// Which processes of a run are alive, from their node names (monitors left out).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Presence {
    /// No process of the run (monitors aside).
    Absent,
    /// Some of the run's processes, but no plant (starting up, or ending).
    WithoutPlant,
    PlantAlive,
}

impl Presence {
    pub fn of<'a>(node_names: impl IntoIterator<Item = &'a str>) -> Self {
        let mut presence = Presence::Absent;
        for name in node_names {
            if name == PLANT_NODE {
                return Presence::PlantAlive;
            }
            if name != NODE_NAME {
                presence = Presence::WithoutPlant;
            }
        }
        presence
    }
}

/// What the monitor makes of the run right now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Health {
    /// Samples are arriving.
    Live,
    /// Nothing received yet while the run's processes start.
    Starting,
    /// No sample for this long although the plant is alive.
    Stalled(Duration),
    /// Samples stopped this long ago and the plant is gone without a final state.
    Vanished(Duration),
    /// There is no run of this name.
    NoRun,
}

impl Health {
    /// Whether the monitor has nothing left to watch (and fails).
    pub fn is_fatal(&self) -> bool {
        matches!(self, Health::Vanished(_) | Health::NoRun)
    }

    fn describe(&self) -> String {
        match self {
            Health::Live => "live".into(),
            Health::Starting => "starting: waiting for the first samples".into(),
            Health::Stalled(silent) => format!(
                "stalled: no sample for {:.1} s (the plant is alive)",
                silent.as_secs_f64()
            ),
            Health::Vanished(silent) => {
                format!("gone: no sample for {:.1} s", silent.as_secs_f64())
            }
            Health::NoRun => "no such run".into(),
        }
    }
}

/// Judges the run from how long no sample came and whether one ever did. `presence` (a look at
/// the run's nodes) is only taken once the silence reaches [`SILENCE_LIMIT`].
pub fn judge<E>(
    silent: Duration,
    received_any: bool,
    presence: impl FnOnce() -> Result<Presence, E>,
) -> Result<Health, E> {
    if silent < SILENCE_LIMIT {
        return Ok(if received_any {
            Health::Live
        } else {
            Health::Starting
        });
    }
    Ok(match (presence()?, received_any) {
        (Presence::PlantAlive, _) => Health::Stalled(silent),
        (Presence::WithoutPlant, false) if silent < STARTUP_LIMIT => Health::Starting,
        (_, false) => Health::NoRun,
        (_, true) => Health::Vanished(silent),
    })
}

/// Why a monitor finds nothing to attach to.
pub fn no_run_message(run: &str) -> String {
    format!("no run named `{run}` is running (start one with: supervisor --run {run})")
}

/// Why a monitor gives up on a run whose samples stopped without a final state.
pub fn vanished_message(run: &str, silent: Duration, last_tick: Option<u64>) -> String {
    let at = last_tick.map_or(String::new(), |tick| format!(" after tick {tick}"));
    format!(
        "run `{run}` stopped without a final state{at}: no sample for {:.1} s and no plant alive (were its processes killed?)",
        silent.as_secs_f64()
    )
}

/// How the monitor announces the end of a run (any state but running).
pub fn ending_message(run: &str, state: &RunState) -> String {
    let how = match state.state {
        RUN_FINISHED => "finished",
        RUN_DIVERGED => "diverged",
        RUN_INTERRUPTED => "was interrupted",
        RUN_FAILED => "failed (the plant got no command in time)",
        _ => "ended",
    };
    format!(
        "run `{run}` {how} at tick {} of {}; {} deadline miss(es)",
        state.last_tick, state.ticks_planned, state.deadline_misses
    )
}

/// The latest of everything a monitor received from one run.
#[derive(Debug, Clone)]
pub struct RunView {
    run: String,
    period_s: f64,
    pose: Option<Pose>,
    references: VecDeque<Reference>,
    status: Option<Status>,
    state: Option<RunState>,
    deadline_misses: u64,
    latency: RecentDurations,
    compute: RecentDurations,
}

impl RunView {
    /// A view of run `run` whose tick period is `period_s` (for the simulated time shown).
    pub fn new(run: &str, period_s: f64) -> Self {
        RunView {
            run: run.to_string(),
            period_s,
            pose: None,
            references: VecDeque::new(),
            status: None,
            state: None,
            deadline_misses: 0,
            latency: RecentDurations::default(),
            compute: RecentDurations::default(),
        }
    }

    pub fn push_pose(&mut self, pose: Pose) {
        // Pose k carries the round trip of tick k−1; 0 means that command came too late.
        if pose.command_latency_ns > 0 {
            self.latency.push(pose.stamp_ns, pose.command_latency_ns);
        }
        self.deadline_misses = self.deadline_misses.max(pose.deadline_misses);
        self.pose = Some(pose);
    }

    pub fn push_reference(&mut self, reference: Reference) {
        if self.references.len() == REFERENCES_KEPT {
            self.references.pop_front();
        }
        self.references.push_back(reference);
    }

    pub fn push_status(&mut self, status: Status) {
        self.compute.push(status.stamp_ns, status.compute_ns);
        self.status = Some(status);
    }

    pub fn push_run_state(&mut self, state: RunState) {
        self.deadline_misses = self.deadline_misses.max(state.deadline_misses);
        self.state = Some(state);
    }

    /// The run's final state, once the plant announced one.
    pub fn ended(&self) -> Option<&RunState> {
        self.state.as_ref().filter(|s| s.state != RUN_RUNNING)
    }

    pub fn last_tick(&self) -> Option<u64> {
        self.pose.map(|p| p.tick)
    }

    /// The reference of the shown pose's tick (or the latest one, before any pose).
    fn reference(&self) -> Option<&Reference> {
        match self.pose {
            Some(pose) => self.references.iter().find(|r| r.tick == pose.tick),
            None => self.references.back(),
        }
    }

    /// The view as (label, value) rows, the same for both views.
    pub fn rows(&self, health: &Health) -> Vec<(&'static str, String)> {
        let dash = || "-".to_string();
        let planned = self
            .state
            .map_or(String::new(), |s| format!("/{}", s.ticks_planned));
        let triple = |names: [&str; 3], values: [f64; 3], decimals: usize| {
            names
                .iter()
                .zip(values)
                .map(|(name, value)| format!("{name} {value:+.decimals$}"))
                .collect::<Vec<_>>()
                .join(" ")
        };
        let pose_like = |x: f64, y: f64, theta: f64| triple(["x", "y", "θ"], [x, y, theta], 4);
        vec![
            ("run", self.run.clone()),
            ("state", health.describe()),
            (
                "tick",
                self.pose.map_or_else(dash, |p| {
                    format!(
                        "{}{planned} ({:.2} s)",
                        p.tick,
                        p.tick as f64 * self.period_s
                    )
                }),
            ),
            (
                "pose",
                self.pose
                    .map_or_else(dash, |p| pose_like(p.x, p.y, p.theta)),
            ),
            (
                "reference",
                self.reference()
                    .map_or_else(dash, |r| pose_like(r.x, r.y, r.theta)),
            ),
            (
                "error",
                self.status
                    .map_or_else(dash, |s| triple(["e1", "e2", "e3"], s.e, 4)),
            ),
            (
                "command",
                self.status
                    .map_or_else(dash, |s| format!("v {:+.3} w {:+.3}", s.v, s.w)),
            ),
            (
                "mean diag(P)",
                self.status
                    .map_or_else(dash, |s| format!("{:.4}", s.p_mean_diag)),
            ),
            ("deadline misses", self.deadline_misses.to_string()),
            (
                "round trip (1 s)",
                percentiles_text(self.latency.percentiles_us()),
            ),
            (
                "compute (1 s)",
                percentiles_text(self.compute.percentiles_us()),
            ),
        ]
    }

    /// The rows on one line, for `--plain`.
    pub fn plain_line(&self, health: &Health) -> String {
        self.rows(health)
            .into_iter()
            .map(|(label, value)| format!("{label} {value}"))
            .collect::<Vec<_>>()
            .join(" | ")
    }
}

fn percentiles_text(percentiles: Option<Percentiles>) -> String {
    percentiles.map_or("-".into(), |p| {
        format!(
            "p50 {:.0} µs p99 {:.0} µs max {:.0} µs (n {})",
            p.p50, p.p99, p.max, p.count
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn pose(tick: u64, latency_us: u64, misses: u64) -> Pose {
        Pose {
            tick,
            stamp_ns: tick * 10 * MS,
            x: 1.0,
            y: -2.0,
            theta: 0.5,
            command_latency_ns: latency_us * 1000,
            deadline_misses: misses,
            ..Pose::default()
        }
    }

    fn state(state: u32, last_tick: u64, misses: u64) -> RunState {
        RunState {
            last_tick,
            ticks_planned: 400,
            deadline_misses: misses,
            state,
            ..RunState::default()
        }
    }

    #[test]
    fn the_window_keeps_only_the_last_second() {
        let mut window = RecentDurations::default();
        assert!(window.percentiles_us().is_none());
        // Three seconds of 10 ms ticks: 1000 µs for the first two, then 1..=100 µs.
        for tick in 0..300u64 {
            let us = if tick < 200 { 1000 } else { tick - 199 };
            window.push(tick * 10 * MS, us * 1000);
        }
        let p = window.percentiles_us().unwrap();
        assert_eq!(p.count, 100, "{p:?}");
        assert!((p.max - 100.0).abs() < 0.1, "{p:?}");
        assert!((p.p50 - 50.0).abs() < 0.1, "{p:?}");
    }

    #[test]
    fn missed_round_trips_are_not_latencies() {
        let mut view = RunView::new("r", 0.01);
        view.push_pose(pose(1, 0, 1));
        view.push_pose(pose(2, 80, 1));
        let p = view.latency.percentiles_us().unwrap();
        assert_eq!(p.count, 1);
        assert!((p.p50 - 80.0).abs() < 0.1);
    }

    #[test]
    fn monitors_alone_are_no_run() {
        assert_eq!(Presence::of([]), Presence::Absent);
        assert_eq!(Presence::of(["monitor", "monitor"]), Presence::Absent);
        assert_eq!(
            Presence::of(["monitor", "supervisor", "logger"]),
            Presence::WithoutPlant
        );
        assert_eq!(
            Presence::of(["supervisor", "plant", "monitor"]),
            Presence::PlantAlive
        );
    }

    #[test]
    fn silence_is_judged_by_who_is_alive() {
        let short = Duration::from_millis(500);
        let long = Duration::from_secs(3);
        let never =
            || -> Result<Presence, ()> { panic!("no look at the nodes while samples come") };
        assert_eq!(judge(short, true, never), Ok(Health::Live));
        assert_eq!(judge(short, false, never), Ok(Health::Starting));
        let with = |p: Presence| move || Ok::<_, ()>(p);
        assert_eq!(
            judge(long, true, with(Presence::PlantAlive)),
            Ok(Health::Stalled(long))
        );
        assert_eq!(
            judge(long, true, with(Presence::WithoutPlant)),
            Ok(Health::Vanished(long))
        );
        assert_eq!(
            judge(long, true, with(Presence::Absent)),
            Ok(Health::Vanished(long))
        );
        assert_eq!(
            judge(long, false, with(Presence::WithoutPlant)),
            Ok(Health::Starting)
        );
        assert_eq!(
            judge(STARTUP_LIMIT, false, with(Presence::WithoutPlant)),
            Ok(Health::NoRun)
        );
        assert_eq!(
            judge(long, false, with(Presence::Absent)),
            Ok(Health::NoRun)
        );
        assert!(Health::NoRun.is_fatal() && Health::Vanished(long).is_fatal());
        assert!(!Health::Stalled(long).is_fatal() && !Health::Starting.is_fatal());
        assert_eq!(judge(long, true, || Err("io")), Err("io"));
    }

    #[test]
    fn the_run_ends_on_any_state_but_running() {
        let mut view = RunView::new("r", 0.01);
        view.push_run_state(state(RUN_RUNNING, 100, 2));
        assert!(view.ended().is_none());
        view.push_run_state(state(RUN_FINISHED, 399, 3));
        assert_eq!(view.ended().map(|s| s.last_tick), Some(399));
        assert_eq!(view.deadline_misses, 3);
    }

    #[test]
    fn ending_messages_name_the_state_and_tick() {
        let cases = [
            (
                RUN_FINISHED,
                "run `r` finished at tick 399 of 400; 3 deadline miss(es)",
            ),
            (
                RUN_DIVERGED,
                "run `r` diverged at tick 399 of 400; 3 deadline miss(es)",
            ),
            (RUN_INTERRUPTED, "run `r` was interrupted at tick 399"),
            (
                RUN_FAILED,
                "run `r` failed (the plant got no command in time) at tick 399",
            ),
            (99, "run `r` ended at tick 399"),
        ];
        for (code, expected) in cases {
            let message = ending_message("r", &state(code, 399, 3));
            assert!(message.starts_with(expected), "{message}");
        }
        assert_eq!(
            no_run_message("x1"),
            "no run named `x1` is running (start one with: supervisor --run x1)"
        );
        let gone = vanished_message("x1", Duration::from_millis(2500), Some(42));
        assert!(
            gone.contains("after tick 42") && gone.contains("2.5 s"),
            "{gone}"
        );
    }

    #[test]
    fn rows_show_the_pose_beside_the_reference_of_its_tick() {
        let mut view = RunView::new("demo", 0.01);
        assert!(
            view.rows(&Health::Starting)
                .iter()
                .filter(|(label, _)| *label != "run" && *label != "state")
                .all(|(label, value)| value == "-" || *label == "deadline misses"),
            "{:?}",
            view.rows(&Health::Starting)
        );
        for tick in [4u64, 5, 6] {
            view.push_reference(Reference {
                tick,
                x: tick as f64,
                ..Reference::default()
            });
        }
        view.push_pose(pose(5, 120, 0));
        view.push_run_state(state(RUN_RUNNING, 5, 0));
        view.push_status(Status {
            tick: 5,
            e: [0.1, -0.2, 0.3],
            v: 0.5,
            w: -0.25,
            p_mean_diag: 1.5,
            compute_ns: 40_000,
            ..Status::default()
        });
        let rows: std::collections::HashMap<_, _> = view.rows(&Health::Live).into_iter().collect();
        assert_eq!(rows["tick"], "5/400 (0.05 s)");
        assert_eq!(rows["pose"], "x +1.0000 y -2.0000 θ +0.5000");
        assert_eq!(rows["reference"], "x +5.0000 y +0.0000 θ +0.0000");
        assert_eq!(rows["error"], "e1 +0.1000 e2 -0.2000 e3 +0.3000");
        assert_eq!(rows["command"], "v +0.500 w -0.250");
        assert_eq!(rows["mean diag(P)"], "1.5000");
        assert_eq!(
            rows["round trip (1 s)"],
            "p50 120 µs p99 120 µs max 120 µs (n 1)"
        );
        assert_eq!(rows["compute (1 s)"], "p50 40 µs p99 40 µs max 40 µs (n 1)");
        let line = view.plain_line(&Health::Live);
        assert!(
            line.starts_with("run demo | state live | tick 5/400 (0.05 s) | pose x +1.0000"),
            "{line}"
        );
    }
}
