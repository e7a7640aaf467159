//! The state of a monitor: the latest samples of a run, round-trip latency and controller
//! compute time over the last second, the charts' [`History`], and the rows of numbers both views
//! show (`--plain` as one line).

use std::collections::{BTreeMap, BTreeSet, VecDeque};

use super::health::Health;
use super::history::History;
use crate::paper::flags;
use crate::run::stats::{DurationHistogram, Percentiles};
use crate::wire::samples::{Pose, Reference, RunState, Status};

/// Span of the windowed statistics, in CLOCK_MONOTONIC ns of the samples' stamps.
pub const WINDOW_NS: u64 = 1_000_000_000;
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
    /// Poses that said the interval before them had the standby's command.
    standby_ticks: u64,
    latency: RecentDurations,
    compute: RecentDurations,
    history: History,
    /// Each process of the run seen alive, by name, with every pid it has had; None where the
    /// source cannot see processes (a remote monitor).
    processes: Option<BTreeMap<String, BTreeSet<u32>>>,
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
            standby_ticks: 0,
            latency: RecentDurations::default(),
            compute: RecentDurations::default(),
            history: History::new(period_s),
            processes: None,
        }
    }

    /// The run's tick period learnt late (a remote monitor gets it with the link): the charts
    /// start over at the new period, the latest samples stay.
    pub fn set_period(&mut self, period_s: f64) {
        if period_s != self.period_s {
            self.period_s = period_s;
            self.history = History::new(period_s);
        }
    }

    pub fn push_pose(&mut self, pose: Pose) {
        // Pose k carries the round trip of tick k−1; 0 means that command came too late.
        if pose.command_latency_ns > 0 {
            self.latency.push(pose.stamp_ns, pose.command_latency_ns);
        }
        self.deadline_misses = self.deadline_misses.max(pose.deadline_misses);
        self.standby_ticks += u64::from(pose.flags & flags::STANDBY_COMMAND != 0);
        self.history.push_pose(&pose);
        self.pose = Some(pose);
    }

    pub fn push_reference(&mut self, reference: Reference) {
        if self.references.len() == REFERENCES_KEPT {
            self.references.pop_front();
        }
        self.history.push_reference(&reference);
        self.references.push_back(reference);
    }

    pub fn push_status(&mut self, status: Status) {
        self.compute.push(status.stamp_ns, status.compute_ns);
        self.history.push_status(&status);
        self.status = Some(status);
    }

    pub fn push_run_state(&mut self, state: RunState) {
        self.deadline_misses = self.deadline_misses.max(state.deadline_misses);
        self.state = Some(state);
    }

    /// The run's final state, once the plant announced one.
    pub fn ended(&self) -> Option<&RunState> {
        self.state.as_ref().filter(|s| !s.is_running())
    }

    pub fn last_tick(&self) -> Option<u64> {
        self.pose.map(|p| p.tick)
    }

    pub fn run(&self) -> &str {
        &self.run
    }

    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    pub fn pose(&self) -> Option<&Pose> {
        self.pose.as_ref()
    }

    pub fn status(&self) -> Option<&Status> {
        self.status.as_ref()
    }

    /// Ticks the plant plans to run, once it said.
    pub fn ticks_planned(&self) -> Option<u64> {
        self.state.map(|s| s.ticks_planned)
    }

    pub fn deadline_misses(&self) -> u64 {
        self.deadline_misses
    }

    /// Poses seen that said the interval before them had the standby's command.
    pub fn standby_ticks(&self) -> u64 {
        self.standby_ticks
    }

    /// The run's processes alive now, as (name, pid): a name seen with a new pid was restarted.
    pub fn see_processes(&mut self, alive: impl IntoIterator<Item = (String, u32)>) {
        let seen = self.processes.get_or_insert_with(BTreeMap::new);
        for (name, pid) in alive {
            seen.entry(name).or_default().insert(pid);
        }
    }

    /// The restarts seen so far, by process (those restarted only); None where the monitor
    /// cannot see the run's processes.
    pub fn restarts_seen(&self) -> Option<BTreeMap<&str, usize>> {
        self.processes.as_ref().map(|seen| {
            seen.iter()
                .filter(|(_, pids)| pids.len() > 1)
                .map(|(name, pids)| (name.as_str(), pids.len() - 1))
                .collect()
        })
    }

    /// The latest run state the plant announced.
    pub fn run_state(&self) -> Option<&RunState> {
        self.state.as_ref()
    }

    /// The deadline misses, with the standby's part when it had one: "12 (the standby's
    /// command on 10 ticks seen, now)"; "now" while the last interval was the standby's.
    pub fn misses_text(&self) -> String {
        let misses = self.deadline_misses.to_string();
        if self.standby_ticks == 0 {
            return misses;
        }
        let now = self
            .pose
            .is_some_and(|p| p.flags & flags::STANDBY_COMMAND != 0);
        format!(
            "{misses} (the standby's command on {} ticks seen{})",
            self.standby_ticks,
            if now { ", now" } else { "" }
        )
    }

    /// Round trip pose → command over the last second, in µs.
    pub fn round_trip_us(&self) -> Option<Percentiles> {
        self.latency.percentiles_us()
    }

    /// Controller compute time over the last second, in µs.
    pub fn compute_us(&self) -> Option<Percentiles> {
        self.compute.percentiles_us()
    }

    /// The charts' points.
    pub fn history(&self) -> &History {
        &self.history
    }

    /// The reference of the shown pose's tick (or the latest one, before any pose).
    pub fn reference(&self) -> Option<&Reference> {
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
            ("deadline misses", self.misses_text()),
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
    use crate::view::health::tests::state;
    use crate::wire::samples::RunPhase;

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

    #[test]
    fn the_standbys_ticks_are_counted_and_shown_while_they_last() {
        let mut view = RunView::new("r", 0.01);
        view.push_pose(pose(0, 40, 0));
        assert_eq!(view.misses_text(), "0");
        for tick in 1..4 {
            view.push_pose(Pose {
                flags: flags::STANDBY_COMMAND,
                ..pose(tick, 0, tick)
            });
        }
        assert_eq!(
            view.misses_text(),
            "3 (the standby's command on 3 ticks seen, now)"
        );
        view.push_pose(pose(4, 40, 3));
        assert_eq!(
            view.misses_text(),
            "3 (the standby's command on 3 ticks seen)"
        );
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
    fn the_run_ends_on_any_state_but_running() {
        let mut view = RunView::new("r", 0.01);
        view.push_run_state(state(RunPhase::Running.code(), 100, 2));
        assert!(view.ended().is_none());
        view.push_run_state(state(RunPhase::Finished.code(), 399, 3));
        assert_eq!(view.ended().map(|s| s.last_tick), Some(399));
        assert_eq!(view.deadline_misses, 3);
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
        view.push_run_state(state(RunPhase::Running.code(), 5, 0));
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
