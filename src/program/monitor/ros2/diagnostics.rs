//! The run's health as one `diagnostic_msgs/DiagnosticStatus`, about once a second: its state,
//! tick, deadline misses, round trip and compute percentiles over the last second, the
//! standby's ticks, the estimator's mean diag(P), the inputs the controller refused, and what
//! the mirror itself dropped. The numbers are the run's (those the terminal monitor shows).
//!
//! Level: ERROR when the run failed or diverged, or the monitor lost it; WARN when deadlines
//! were missed since the last report (or the mirror dropped messages); OK otherwise.

use crate::paper::flags;
use crate::process::ros2::msgs::{DiagnosticStatus, KeyValue, Level};
use crate::view::{Health, RunView};
use crate::wire::samples::RunPhase;

/// What the mirror adds of its own to a report.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MirrorCounts {
    /// Messages handed to DDS so far.
    pub published: u64,
    /// Messages DDS could not take without waiting (dropped).
    pub dropped: u64,
    /// ns added to every run stamp to make it ROS time.
    pub stamp_offset_ns: i64,
}

/// The report of `view` now; `misses_before`: the deadline misses at the previous report.
pub fn status(
    view: &RunView,
    health: &Health,
    misses_before: u64,
    mirror: MirrorCounts,
) -> DiagnosticStatus {
    let misses = view.deadline_misses();
    let new_misses = misses.saturating_sub(misses_before);
    let phase = view.run_state().and_then(|s| s.phase());
    let diverged = view
        .status()
        .is_some_and(|s| s.flags & flags::DIVERGED != 0);
    let (level, message) =
        if matches!(phase, Some(RunPhase::Failed | RunPhase::Diverged)) || diverged {
            (
                Level::Error,
                format!("run {}", phase.map_or("diverged", RunPhase::name)),
            )
        } else if health.is_fatal() || matches!(health, Health::Stalled(_) | Health::LinkLost(_)) {
            (Level::Error, health.describe())
        } else if new_misses > 0 {
            (
                Level::Warn,
                format!("{new_misses} deadline miss(es) since the last report ({misses} in all)"),
            )
        } else if mirror.dropped > 0 {
            (
                Level::Warn,
                format!("the mirror dropped {} message(s)", mirror.dropped),
            )
        } else {
            (
                Level::Ok,
                phase.map_or_else(|| health.describe(), |p| p.name().to_string()),
            )
        };
    let mut values = Values::default();
    values.put("state", phase.map_or("unknown", RunPhase::name));
    values.put("monitor", health.describe());
    values.put_some("tick", view.last_tick());
    values.put_some("ticks_planned", view.ticks_planned());
    values.put("deadline_misses", misses);
    for (name, percentiles) in [
        ("round_trip", view.round_trip_us()),
        ("compute", view.compute_us()),
    ] {
        values.put_some(&format!("{name}_p50_us"), percentiles.map(|p| p.p50));
        values.put_some(&format!("{name}_p99_us"), percentiles.map(|p| p.p99));
    }
    match view.restarts_seen() {
        Some(restarts) => {
            values.put("restarts", restarts.values().sum::<usize>());
            let each: Vec<String> = restarts.iter().map(|(p, n)| format!("{p} {n}")).collect();
            values.put("restarted", each.join(", "));
        }
        None => {
            values.put("restarts", "-");
            values.put("restarted", "-");
        }
    }
    values.put("standby_ticks", view.standby_ticks());
    values.put_some("p_mean_diag", view.status().map(|s| s.p_mean_diag));
    values.put_some("rejected_inputs", view.status().map(|s| s.rejected_inputs));
    values.put("mirror_published", mirror.published);
    values.put("mirror_dropped", mirror.dropped);
    values.put("stamp_offset_ns", mirror.stamp_offset_ns);
    DiagnosticStatus {
        level: level as u8,
        name: format!("neuroadaptive: run {}", view.run()),
        message,
        hardware_id: view.run().to_string(),
        values: values.0,
    }
}

/// Key-value pairs, numbers written in Rust's shortest round-trip form.
#[derive(Default)]
struct Values(Vec<KeyValue>);

impl Values {
    fn put(&mut self, key: &str, value: impl ToString) {
        self.0.push(KeyValue {
            key: key.into(),
            value: value.to_string(),
        });
    }

    /// `-` when the run has not said yet.
    fn put_some(&mut self, key: &str, value: Option<impl ToString>) {
        match value {
            Some(value) => self.put(key, value),
            None => self.put(key, "-"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::samples::{Pose, RunState};

    fn value<'a>(status: &'a DiagnosticStatus, key: &str) -> &'a str {
        &status.values.iter().find(|kv| kv.key == key).unwrap().value
    }

    fn view_with(misses: u64, phase: RunPhase) -> RunView {
        let mut view = RunView::new("r1", 0.01);
        view.push_pose(Pose {
            tick: 40,
            stamp_ns: 1,
            command_latency_ns: 20_000,
            deadline_misses: misses,
            ..Pose::default()
        });
        view.push_run_state(RunState {
            last_tick: 40,
            ticks_planned: 100,
            deadline_misses: misses,
            state: phase.code(),
            ..RunState::default()
        });
        view
    }

    #[test]
    fn the_level_says_what_went_wrong_since_the_last_report() {
        let cases = [
            (0, 0, RunPhase::Running, Level::Ok, "running"),
            (3, 0, RunPhase::Running, Level::Warn, "3 deadline miss(es)"),
            (3, 3, RunPhase::Running, Level::Ok, "running"),
            (0, 0, RunPhase::Failed, Level::Error, "run failed"),
            (0, 0, RunPhase::Diverged, Level::Error, "run diverged"),
        ];
        for (misses, before, phase, level, message) in cases {
            let status = status(
                &view_with(misses, phase),
                &Health::Live,
                before,
                MirrorCounts::default(),
            );
            assert_eq!(status.level, level as u8, "{misses} {before} {phase:?}");
            assert!(status.message.starts_with(message), "{}", status.message);
            assert_eq!(value(&status, "deadline_misses"), misses.to_string());
        }
    }

    #[test]
    fn the_values_are_the_runs_numbers() {
        let counts = MirrorCounts {
            published: 9,
            dropped: 0,
            stamp_offset_ns: -5,
        };
        let view = view_with(0, RunPhase::Running);
        let status = status(&view, &Health::Live, 0, counts);
        assert_eq!(status.name, "neuroadaptive: run r1");
        assert_eq!(status.hardware_id, "r1");
        assert_eq!(value(&status, "tick"), "40");
        assert_eq!(value(&status, "ticks_planned"), "100");
        let round_trip = view.round_trip_us().unwrap();
        assert!((round_trip.p50 - 20.0).abs() < 0.1, "{round_trip:?}");
        assert_eq!(
            value(&status, "round_trip_p50_us"),
            round_trip.p50.to_string()
        );
        assert_eq!(value(&status, "p_mean_diag"), "-");
        assert_eq!(value(&status, "stamp_offset_ns"), "-5");
        assert_eq!(value(&status, "mirror_published"), "9");
        assert_eq!(
            value(&status, "restarts"),
            "-",
            "a view that sees no process"
        );
        let mut view = view;
        view.see_processes([("controller".into(), 10), ("plant".into(), 11)]);
        view.see_processes([("controller".into(), 12), ("plant".into(), 11)]);
        let status = super::status(&view, &Health::Live, 0, counts);
        assert_eq!(value(&status, "restarts"), "1");
        assert_eq!(value(&status, "restarted"), "controller 1");
    }
}
