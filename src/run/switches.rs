//! The standby's part of a run, from its rows: the ticks the standby's command was applied on,
//! each switch between the controller and the standby, and how much the applied command jumped
//! there, beside the largest tick-to-tick change anywhere else (what a jump is compared with).

use serde::Serialize;

use crate::paper::robot::Command;
use crate::run::trace::{CommandSource, TraceRow};

/// Switches kept in `summary.json` by tick (the count goes on past them).
pub const SWITCHES_KEPT: usize = 256;

/// One switch: on `tick` the applied command came from `to` after coming from the other.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Switch {
    pub tick: u64,
    /// "standby" or "controller".
    pub to: &'static str,
    /// |v_k − v_{k−1}| [m/s] and |w_k − w_{k−1}| [rad/s] of the applied command.
    pub jump_v: f64,
    pub jump_w: f64,
}

/// `summary.json`'s `standby`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StandbySummary {
    /// Ticks the standby's command was applied on.
    pub ticks: u64,
    /// Switches to the standby and back, in all.
    pub switch_count: u64,
    /// The first [`SWITCHES_KEPT`] of them.
    pub switches: Vec<Switch>,
    /// The largest jump in v and w at a switch (null: no switch).
    pub max_jump_v: Option<f64>,
    pub max_jump_w: Option<f64>,
    /// The largest |Δv|, |Δw| between two consecutive rows that are not a switch, from
    /// `evaluation.bounded_after_s` on (the learning phase's commands swing much more).
    pub max_step_v_elsewhere: Option<f64>,
    pub max_step_w_elsewhere: Option<f64>,
}

/// Follows the rows of a run (in tick order, with gaps) for [`StandbySummary`].
#[derive(Debug, Clone, Default)]
pub struct SwitchTracker {
    /// The first tick whose step counts in `max_step` (`evaluation.bounded_after_s`).
    steps_from_tick: u64,
    ticks: u64,
    switch_count: u64,
    switches: Vec<Switch>,
    /// The last row's tick, whether the standby's command was applied, and the command.
    last: Option<(u64, bool, Command)>,
    max_jump: Option<(f64, f64)>,
    max_step: Option<(f64, f64)>,
}

fn raise(max: &mut Option<(f64, f64)>, v: f64, w: f64) {
    let (mv, mw) = max.get_or_insert((v, w));
    *mv = mv.max(v);
    *mw = mw.max(w);
}

impl SwitchTracker {
    /// A tracker whose steps elsewhere count from `steps_from_tick` on.
    pub fn new(steps_from_tick: u64) -> Self {
        SwitchTracker {
            steps_from_tick,
            ..Default::default()
        }
    }

    pub fn push(&mut self, row: &TraceRow) {
        let on_standby = row.command_source == CommandSource::Standby;
        self.ticks += u64::from(on_standby);
        if let Some((tick, was_on_standby, command)) = self.last
            && tick + 1 == row.tick
        {
            let (dv, dw) = (
                (row.command.v - command.v).abs(),
                (row.command.w - command.w).abs(),
            );
            // A switch is between the two controllers' commands; to or from a held or braked
            // command it is no switch of the standby's.
            let standby_switch = on_standby != was_on_standby
                && matches!(
                    row.command_source,
                    CommandSource::Standby | CommandSource::Controller
                );
            if standby_switch {
                self.switch_count += 1;
                raise(&mut self.max_jump, dv, dw);
                if self.switches.len() < SWITCHES_KEPT {
                    self.switches.push(Switch {
                        tick: row.tick,
                        to: if on_standby { "standby" } else { "controller" },
                        jump_v: dv,
                        jump_w: dw,
                    });
                }
            } else if row.tick >= self.steps_from_tick && dv.is_finite() && dw.is_finite() {
                raise(&mut self.max_step, dv, dw);
            }
        }
        let on_standby_or_held = on_standby
            || (row.command_source != CommandSource::Controller
                && self.last.is_some_and(|(_, was, _)| was));
        self.last = Some((row.tick, on_standby_or_held, row.command));
    }

    pub fn finish(&self) -> StandbySummary {
        StandbySummary {
            ticks: self.ticks,
            switch_count: self.switch_count,
            switches: self.switches.clone(),
            max_jump_v: self.max_jump.map(|m| m.0),
            max_jump_w: self.max_jump.map(|m| m.1),
            max_step_v_elsewhere: self.max_step.map(|m| m.0),
            max_step_w_elsewhere: self.max_step.map(|m| m.1),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(tick: u64, v: f64, source: CommandSource) -> TraceRow {
        TraceRow {
            tick,
            t: tick as f64 * 0.01,
            pose: Default::default(),
            reference: Default::default(),
            e: [0.0; 3],
            command: Command { v, w: -v },
            p_mean_diag: f64::NAN,
            weight_max_abs: f64::NAN,
            flags: 0,
            command_source: source,
        }
    }

    #[test]
    fn switches_are_listed_with_their_jumps_and_steps_elsewhere_apart() {
        use CommandSource::{Controller, Held, Standby};
        let mut tracker = SwitchTracker::new(2);
        for (tick, v, source) in [
            // The step into tick 1 is before the first judged tick: it does not count.
            (0, 9.00, Controller),
            (1, 0.50, Controller),
            (2, 0.52, Controller),
            (3, 0.60, Standby),
            (4, 0.61, Standby),
            (5, 0.40, Controller),
            (6, 0.41, Controller),
            // A gap (rows missing) is no step and no switch.
            (10, 0.90, Standby),
            (11, 0.90, Held),
            (12, 0.70, Controller),
        ] {
            tracker.push(&row(tick, v, source));
        }
        let summary = tracker.finish();
        assert_eq!((summary.ticks, summary.switch_count), (3, 3));
        let ticks: Vec<(u64, &str)> = summary.switches.iter().map(|s| (s.tick, s.to)).collect();
        assert_eq!(
            ticks,
            [(3, "standby"), (5, "controller"), (12, "controller")]
        );
        let close = |a: Option<f64>, b: f64| (a.unwrap() - b).abs() < 1e-12;
        assert!(close(summary.max_jump_v, 0.21), "{summary:?}");
        assert!(close(summary.max_jump_w, 0.21));
        assert!(close(summary.max_step_v_elsewhere, 0.02), "{summary:?}");
    }

    #[test]
    fn a_run_without_the_standby_has_no_switch() {
        let mut tracker = SwitchTracker::default();
        for tick in 0..5 {
            tracker.push(&row(tick, 0.5, CommandSource::Controller));
        }
        let summary = tracker.finish();
        assert_eq!((summary.ticks, summary.switch_count), (0, 0));
        assert_eq!(summary.max_jump_v, None);
        assert_eq!(summary.max_step_v_elsewhere, Some(0.0));
    }
}
