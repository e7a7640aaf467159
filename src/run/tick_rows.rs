//! The logger's bookkeeping: assembles trace rows from the samples of one tick (pose and the
//! command applied from the plant, reference, status from the controller), whatever order they
//! arrive in, and accounts for ticks that never completed. Pure logic, no transport.
//!
//! Every tick the plant ran gets its row, whoever else did not deliver:
//! - the controller did not answer it (no status): the row has the pose and reference as they
//!   were, the command the plant actually applied, `e` from the pose and reference (eq 2, exactly
//!   as the controller computes it) and NaN in the estimator's columns, flagged
//!   [`flags::CONTROLLER_SILENT`];
//! - its reference sample never came (the reference process was late and skipped it): the
//!   reference columns are the trajectory's own sample for the tick (eq 37, computed here from the
//!   scenario, the same numbers the reference process computes), flagged
//!   [`flags::REFERENCE_NOT_RECEIVED`].
//!
//! Only ticks whose plant samples (pose, applied command) the logger never received are missing:
//! it was down longer than the services keep history for, or it fell a subscriber buffer behind.

use std::collections::BTreeMap;

use crate::config::ReferenceConfig;
use crate::paper::flags;
use crate::paper::reference::{ReferenceGenerator, ReferenceSample};
use crate::paper::robot::{Command, tracking_error};
use crate::run::trace::{CommandSource, TraceRow};
use crate::wire::samples;

/// A tick still incomplete is given up once a tick this much later is complete; a status or a
/// reference still missing is given up once the pose this much later has arrived.
const GIVE_UP_AFTER_TICKS: u64 = 200;
/// After a resume, the ticks whose samples may have gone out before the logger subscribed and
/// beyond the services' history: the reference runs 2 ticks ahead, `Applied` comes at a tick's
/// end.
const RESUME_HORIZON_TICKS: u64 = 4;

#[derive(Debug, Clone, Default)]
struct Partial {
    pose: Option<samples::Pose>,
    reference: Option<samples::Reference>,
    applied: Option<samples::Applied>,
    status: Option<samples::Status>,
}

/// One tick, complete: its trace row and what the run folder keeps besides.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AssembledTick {
    pub row: TraceRow,
    pub pose: samples::Pose,
    /// What the controller reported; None when it did not answer this tick.
    pub status: Option<samples::Status>,
}

/// Ticks in tick order, counted and kept as inclusive ranges.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TickRanges {
    count: u64,
    ranges: Vec<[u64; 2]>,
}

impl TickRanges {
    /// Adds `tick`, which is after every tick added before.
    pub fn push(&mut self, tick: u64) {
        self.count += 1;
        match self.ranges.last_mut() {
            Some(range) if range[1] + 1 == tick => range[1] = tick,
            _ => self.ranges.push([tick, tick]),
        }
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    /// The ticks as inclusive ranges, in order.
    pub fn ranges(&self) -> &[[u64; 2]] {
        &self.ranges
    }
}

/// The trajectory's own samples, for rows whose reference never came: one generator that only
/// moves forward, as the rows do (eq 37 with the heading unwrapped tick by tick).
#[derive(Debug, Clone)]
struct Trajectory {
    shape: ReferenceConfig,
    period_s: f64,
    generator: ReferenceGenerator,
}

impl Trajectory {
    fn new(shape: &ReferenceConfig, period_s: f64) -> Self {
        Trajectory {
            shape: shape.clone(),
            period_s,
            generator: ReferenceGenerator::new(shape, period_s),
        }
    }

    /// Sample `tick` (ticks are asked for in increasing order; an earlier one starts over).
    fn at(&mut self, tick: u64) -> ReferenceSample {
        if self.generator.next_tick() > tick {
            self.generator = ReferenceGenerator::new(&self.shape, self.period_s);
        }
        loop {
            let sample = self.generator.next_sample();
            if sample.tick == tick {
                return sample;
            }
        }
    }
}

/// Collects samples by tick and hands out rows in tick order.
#[derive(Debug, Clone)]
pub struct TickAssembler {
    period_s: f64,
    next_tick: u64,
    pending: BTreeMap<u64, Partial>,
    /// Statuses come in tick order (one controller at a time, each answering newer ticks), so one
    /// for a later tick means the earlier ones will never come. References likewise (the
    /// reference process only ever skips forward).
    newest_status: Option<u64>,
    newest_reference: Option<u64>,
    newest_pose: Option<u64>,
    /// Ticks given up as missing: their plant samples never came.
    missing: TickRanges,
    trajectory: Trajectory,
    /// Ticks before this are given up as soon as a later one is complete (see
    /// [`TickAssembler::resumed_at`]).
    quick_give_up_before: u64,
}

impl TickAssembler {
    pub fn new(reference: &ReferenceConfig, period_s: f64) -> Self {
        TickAssembler {
            period_s,
            next_tick: 0,
            pending: BTreeMap::new(),
            newest_status: None,
            newest_reference: None,
            newest_pose: None,
            missing: TickRanges::default(),
            trajectory: Trajectory::new(reference, period_s),
            quick_give_up_before: 0,
        }
    }

    /// An assembler whose rows so far are those of `written` (a logger resuming a run folder, in
    /// tick order): the next row is the one after the last, and the ticks between them that have
    /// no row are missing.
    pub fn after_rows(
        reference: &ReferenceConfig,
        period_s: f64,
        written: impl IntoIterator<Item = u64>,
    ) -> Self {
        let mut assembler = Self::new(reference, period_s);
        for tick in written {
            while assembler.next_tick < tick {
                assembler.skip_next();
            }
            assembler.next_tick = tick + 1;
        }
        assembler
    }

    fn slot(&mut self, tick: u64) -> Option<&mut Partial> {
        (tick >= self.next_tick).then(|| self.pending.entry(tick).or_default())
    }

    /// Puts a sample of `tick` into its row with `put` (unless the row was written already).
    fn fill(&mut self, tick: u64, put: impl FnOnce(&mut Partial)) {
        if let Some(slot) = self.slot(tick) {
            put(slot);
        }
    }

    pub fn push_pose(&mut self, pose: samples::Pose) {
        self.newest_pose = self.newest_pose.max(Some(pose.tick));
        self.fill(pose.tick, |slot| slot.pose = Some(pose));
    }

    pub fn push_reference(&mut self, reference: samples::Reference) {
        self.newest_reference = self.newest_reference.max(Some(reference.tick));
        self.fill(reference.tick, |slot| slot.reference = Some(reference));
    }

    pub fn push_applied(&mut self, applied: samples::Applied) {
        self.fill(applied.tick, |slot| slot.applied = Some(applied));
    }

    pub fn push_status(&mut self, status: samples::Status) {
        self.newest_status = self.newest_status.max(Some(status.tick));
        self.fill(status.tick, |slot| slot.status = Some(status));
    }

    /// The plant's samples of the tick are in: its row can be written.
    fn has_plant_side(partial: &Partial) -> bool {
        partial.pose.is_some() && partial.applied.is_some()
    }

    /// A sample of `tick` that is in, or will never come: one of a later tick came (`newest`), or
    /// the pose `GIVE_UP_AFTER_TICKS` later did.
    fn settled(&self, tick: u64, present: bool, newest: Option<u64>) -> bool {
        present
            || newest.is_some_and(|n| n > tick)
            || self
                .newest_pose
                .is_some_and(|p| p >= tick + GIVE_UP_AFTER_TICKS)
    }

    /// The row of `tick` can be written: its plant side is in, and its reference and status are
    /// in or will never come.
    fn is_ready(&self, tick: u64, partial: &Partial) -> bool {
        Self::has_plant_side(partial)
            && self.settled(tick, partial.reference.is_some(), self.newest_reference)
            && self.settled(tick, partial.status.is_some(), self.newest_status)
    }

    /// The next row in tick order, once ready. A tick still incomplete when one
    /// `GIVE_UP_AFTER_TICKS` later is ready gets its row with what is in, or, without its plant
    /// side, is counted missing and skipped.
    pub fn pop_ready(&mut self) -> Option<AssembledTick> {
        loop {
            if let Some(row) = self.take_if(self.next_tick, Self::is_ready) {
                return Some(row);
            }
            let newest_ready = self
                .pending
                .iter()
                .rev()
                .find(|(tick, p)| self.is_ready(**tick, p))
                .map(|(k, _)| *k)?;
            let patience = match self.next_tick < self.quick_give_up_before {
                true => 1,
                false => GIVE_UP_AFTER_TICKS,
            };
            if newest_ready < self.next_tick + patience {
                return None;
            }
            if let Some(row) = self.take_if(self.next_tick, |_, _, p| Self::has_plant_side(p)) {
                return Some(row);
            }
            self.skip_next();
        }
    }

    /// Ends the run at `last_tick`: the rows still to come, in order (a status or a reference
    /// that has not come by now never will); a tick without its plant side is counted missing.
    pub fn finish(&mut self, last_tick: Option<u64>) -> Vec<AssembledTick> {
        let mut rows = Vec::new();
        let Some(last) = last_tick else { return rows };
        while self.next_tick <= last {
            match self.take_if(self.next_tick, |_, _, p| Self::has_plant_side(p)) {
                Some(row) => rows.push(row),
                None => self.skip_next(),
            }
        }
        rows
    }

    /// A resumed logger's first pose is of `tick`: every tick before it is given up at once
    /// (what was sent while the logger was down and is older than the services' history never
    /// comes), and the few after it, whose reference or `Applied` may have gone out before it
    /// subscribed, as soon as a later tick is complete, instead of `GIVE_UP_AFTER_TICKS` later.
    pub fn resumed_at(&mut self, tick: u64) {
        while self.next_tick < tick {
            self.skip_next();
        }
        self.quick_give_up_before = tick + RESUME_HORIZON_TICKS;
    }

    fn skip_next(&mut self) {
        let tick = self.next_tick;
        self.pending.remove(&tick);
        self.missing.push(tick);
        self.next_tick += 1;
    }

    /// Takes the row of `tick` when `ready` says it can be written; a reference that never came
    /// is the trajectory's own sample.
    fn take_if(
        &mut self,
        tick: u64,
        ready: impl Fn(&Self, u64, &Partial) -> bool,
    ) -> Option<AssembledTick> {
        if !self
            .pending
            .get(&tick)
            .is_some_and(|p| ready(self, tick, p))
        {
            return None;
        }
        let partial = self.pending.remove(&tick)?;
        let (pose, applied) = (partial.pose?, partial.applied?);
        self.next_tick = tick + 1;
        let reference = match partial.reference {
            Some(received) => Received(received.sample()),
            None => FromTrajectory(self.trajectory.at(tick)),
        };
        Some(AssembledTick {
            row: row_of(
                tick,
                tick as f64 * self.period_s,
                &pose,
                reference,
                &applied,
                partial.status.as_ref(),
            ),
            pose,
            status: partial.status,
        })
    }

    /// The tick whose row comes next.
    pub fn next_tick(&self) -> u64 {
        self.next_tick
    }

    /// Ticks given up as missing (no plant samples), as a count and ranges.
    pub fn missing(&self) -> &TickRanges {
        &self.missing
    }
}

/// Where a row's reference sample comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RowReference {
    /// The reference process's sample, as received.
    Received(ReferenceSample),
    /// The trajectory's own sample for the tick: the reference process's never came.
    FromTrajectory(ReferenceSample),
}
use RowReference::{FromTrajectory, Received};

/// The trace row of one tick: the command is what the plant applied; the controller's columns
/// come from its status, or (silent) `e` from pose and reference and NaN for the estimator.
pub fn row_of(
    tick: u64,
    t: f64,
    pose: &samples::Pose,
    reference: RowReference,
    applied: &samples::Applied,
    status: Option<&samples::Status>,
) -> TraceRow {
    let (reference_sample, reference_flags) = match reference {
        Received(sample) => (sample, 0),
        FromTrajectory(sample) => (sample, flags::REFERENCE_NOT_RECEIVED),
    };
    let pose_q = pose.pose();
    // STANDBY_COMMAND is this tick's (from `Applied`); the pose's copy is the tick before's.
    let this_tick = flags::COMMAND_LATE | flags::STANDBY_COMMAND;
    let plant_flags = (pose.flags & !flags::STANDBY_COMMAND) | (applied.flags & this_tick);
    let (e, p_mean_diag, weight_max_abs, controller_flags) = match status {
        Some(status) => (
            status.e,
            status.p_mean_diag,
            status.weight_min.abs().max(status.weight_max.abs()),
            status.flags,
        ),
        None => {
            let e = tracking_error(&pose_q, &reference_sample.pose);
            (
                [e.x, e.y, e.z],
                f64::NAN,
                f64::NAN,
                flags::CONTROLLER_SILENT,
            )
        }
    };
    TraceRow {
        tick,
        t,
        pose: pose_q,
        reference: reference_sample,
        e,
        command: Command {
            v: applied.v,
            w: applied.w,
        },
        p_mean_diag,
        weight_max_abs,
        flags: controller_flags | plant_flags | reference_flags,
        command_source: CommandSource::of_applied_flags(applied.flags),
    }
}

/// The rows a run's figure is drawn from, in bounded memory: when full, every other row is
/// dropped and from then on only every second (fourth, ...) row is kept, so an hour-long run
/// still fits and its figure still spans the whole run.
#[derive(Debug, Clone)]
pub struct FigureRows {
    capacity: usize,
    stride: u64,
    seen: u64,
    kept: Vec<(TraceRow, [f64; 3])>,
}

impl FigureRows {
    pub fn new(capacity: usize) -> Self {
        FigureRows {
            capacity: capacity.max(2),
            stride: 1,
            seen: 0,
            kept: Vec::new(),
        }
    }

    pub fn push(&mut self, row: &TraceRow, tracked_weights: [f64; 3]) {
        let index = self.seen;
        self.seen += 1;
        if self.kept.len() == self.capacity && index.is_multiple_of(self.stride) {
            let mut i = 0;
            self.kept.retain(|_| {
                i += 1;
                i % 2 == 1
            });
            self.stride *= 2;
        }
        if index.is_multiple_of(self.stride) {
            self.kept.push((*row, tracked_weights));
        }
    }

    /// The kept rows and their tracked weights.
    pub fn into_parts(self) -> (Vec<TraceRow>, Vec<[f64; 3]>) {
        self.kept.into_iter().unzip()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> crate::config::Scenario {
        crate::node::paper_scenario()
    }

    fn assembler() -> TickAssembler {
        TickAssembler::new(&paper().reference, 0.01)
    }

    fn feed_plant_side(assembler: &mut TickAssembler, tick: u64, applied_flags: u32) {
        assembler.push_pose(samples::Pose {
            tick,
            x: tick as f64,
            theta: 0.1,
            ..Default::default()
        });
        assembler.push_reference(samples::Reference {
            tick,
            x: tick as f64 + 0.5,
            y: 0.25,
            ..Default::default()
        });
        assembler.push_applied(samples::Applied {
            tick,
            v: 0.5 + tick as f64,
            w: -0.25,
            flags: applied_flags,
            ..Default::default()
        });
    }

    fn status(tick: u64) -> samples::Status {
        samples::Status {
            tick,
            e: [0.1, 0.2, 0.3],
            v: 0.5 + tick as f64,
            w: -0.25,
            p_mean_diag: 4.0,
            weight_min: -3.0,
            weight_max: 2.0,
            flags: 2,
            ..Default::default()
        }
    }

    fn feed(assembler: &mut TickAssembler, tick: u64, with_status: bool) {
        feed_plant_side(assembler, tick, 0);
        if with_status {
            assembler.push_status(status(tick));
        }
    }

    fn drain(assembler: &mut TickAssembler) -> Vec<AssembledTick> {
        std::iter::from_fn(|| assembler.pop_ready()).collect()
    }

    #[test]
    fn rows_come_out_in_tick_order_whatever_the_arrival_order() {
        let mut assembler = assembler();
        assembler.push_status(status(1));
        feed(&mut assembler, 1, false);
        assert!(assembler.pop_ready().is_none(), "tick 0 comes first");
        feed(&mut assembler, 0, true);
        let first = assembler.pop_ready().unwrap();
        assert_eq!(
            (first.row.tick, first.row.weight_max_abs, first.row.flags),
            (0, 3.0, 2)
        );
        assert_eq!(first.row.e, [0.1, 0.2, 0.3]);
        assert_eq!(assembler.pop_ready().unwrap().row.tick, 1);
        assert!(assembler.pop_ready().is_none());
        assert_eq!(assembler.missing().count(), 0);
    }

    #[test]
    fn a_row_waits_for_its_status_while_it_may_still_come() {
        let mut assembler = assembler();
        feed(&mut assembler, 0, false);
        feed(&mut assembler, 1, false);
        assert!(
            assembler.pop_ready().is_none(),
            "the controller may be late"
        );
        assembler.push_status(status(0));
        assert_eq!(drain(&mut assembler).len(), 1);
    }

    #[test]
    fn a_tick_the_controller_never_answered_still_has_its_row() {
        let mut assembler = assembler();
        feed(&mut assembler, 0, true);
        feed(&mut assembler, 1, false); // frozen or dead controller: no status for tick 1
        feed(&mut assembler, 2, true); // it answers again, on a newer tick
        let rows = drain(&mut assembler);
        assert_eq!(
            rows.iter().map(|r| r.row.tick).collect::<Vec<_>>(),
            [0, 1, 2]
        );
        let silent = &rows[1];
        assert!(silent.status.is_none());
        assert_eq!(silent.row.flags, flags::CONTROLLER_SILENT);
        assert!(silent.row.p_mean_diag.is_nan() && silent.row.weight_max_abs.is_nan());
        assert_eq!(
            (silent.row.command.v, silent.row.command.w),
            (1.5, -0.25),
            "the command the plant applied"
        );
        let expected = tracking_error(&silent.pose.pose(), &silent.row.reference.pose);
        assert_eq!(silent.row.e, [expected.x, expected.y, expected.z]);
        assert_eq!(assembler.missing().count(), 0);
    }

    #[test]
    fn a_silent_controller_is_given_up_on_after_a_while_and_at_the_end() {
        let mut assembler = assembler();
        for tick in 0..GIVE_UP_AFTER_TICKS {
            feed(&mut assembler, tick, false);
        }
        assert!(assembler.pop_ready().is_none());
        feed(&mut assembler, GIVE_UP_AFTER_TICKS, false);
        assert_eq!(assembler.pop_ready().unwrap().row.tick, 0);
        let rest = assembler.finish(Some(GIVE_UP_AFTER_TICKS));
        assert_eq!(rest.len() as u64, GIVE_UP_AFTER_TICKS);
        assert!(
            rest.iter()
                .all(|r| r.row.flags & flags::CONTROLLER_SILENT != 0)
        );
        assert_eq!(assembler.missing().count(), 0);
    }

    #[test]
    fn a_late_command_shows_what_the_plant_applied() {
        let mut assembler = assembler();
        feed_plant_side(&mut assembler, 0, flags::COMMAND_LATE | flags::COMMAND_HELD);
        let late = samples::Status {
            v: 9.0,
            w: 9.0,
            ..status(0)
        };
        assembler.push_status(late);
        let row = assembler.pop_ready().unwrap().row;
        assert_eq!((row.command.v, row.command.w), (0.5, -0.25));
        assert_eq!(
            row.flags,
            2 | flags::COMMAND_LATE,
            "command_held belongs to the next row, as the plant reports it on the next pose"
        );
        assert_eq!(
            row.p_mean_diag, 4.0,
            "the late status is still the controller's"
        );
    }

    #[test]
    fn the_logger_computes_e_exactly_as_the_controller() {
        let scenario = crate::config::Scenario::from_toml(
            include_str!("../../configs/paper.toml"),
            std::path::Path::new("configs/paper.toml"),
        )
        .unwrap();
        let mut controller = crate::paper::control::Controller::new(&scenario, 3);
        let pose = samples::Pose {
            tick: 0,
            x: 2.01,
            y: -0.02,
            theta: 1.3,
            ..Default::default()
        };
        let reference = samples::Reference {
            tick: 0,
            x: 2.0,
            y: 0.01,
            theta: 1.2,
            v: 0.5,
            w: 0.1,
            ..Default::default()
        };
        let out = controller.step(&pose.pose(), &reference.sample());
        let mut assembler = assembler();
        assembler.push_pose(pose);
        assembler.push_reference(reference);
        assembler.push_applied(samples::Applied::default());
        let row = assembler.finish(Some(0))[0].row;
        assert_eq!(row.e, [out.e.x, out.e.y, out.e.z]);
    }

    #[test]
    fn figure_rows_stay_bounded_and_span_the_run() {
        let mut kept = FigureRows::new(100);
        for tick in 0..1000 {
            let row = TraceRow { tick, ..EMPTY_ROW };
            kept.push(&row, [0.0; 3]);
        }
        let (rows, weights) = kept.into_parts();
        assert!(rows.len() <= 100 && rows.len() >= 50, "{}", rows.len());
        assert_eq!(rows.len(), weights.len());
        assert_eq!(rows[0].tick, 0);
        assert!(
            rows.last().unwrap().tick >= 900,
            "the last part of the run is kept"
        );
        let step = rows[1].tick - rows[0].tick;
        assert!(
            rows.windows(2).all(|w| w[1].tick - w[0].tick == step),
            "evenly spaced"
        );
    }

    const EMPTY_ROW: TraceRow = TraceRow {
        tick: 0,
        t: 0.0,
        pose: crate::paper::robot::Pose {
            x: 0.0,
            y: 0.0,
            theta: 0.0,
        },
        reference: crate::paper::reference::ReferenceSample {
            tick: 0,
            pose: crate::paper::robot::Pose {
                x: 0.0,
                y: 0.0,
                theta: 0.0,
            },
            v: 0.0,
            w: 0.0,
        },
        e: [0.0; 3],
        command: Command { v: 0.0, w: 0.0 },
        p_mean_diag: 0.0,
        weight_max_abs: 0.0,
        flags: 0,
        command_source: CommandSource::Controller,
    };

    #[test]
    fn a_resumed_logger_gives_up_the_ticks_before_its_first_pose_at_once() {
        let mut assembler = TickAssembler::after_rows(&paper().reference, 0.01, 0..100);
        assembler.resumed_at(140);
        feed(&mut assembler, 140, true);
        assert_eq!(assembler.pop_ready().map(|t| t.row.tick), Some(140));
        assert_eq!(assembler.missing().count(), 40);
        assert_eq!(assembler.missing().ranges(), [[100, 139]]);
        // Tick 141's reference went out before the logger subscribed: given up as soon as 142
        // is complete, not 200 ticks later.
        assembler.push_pose(samples::Pose {
            tick: 141,
            ..Default::default()
        });
        feed(&mut assembler, 142, true);
        assert_eq!(assembler.pop_ready().map(|t| t.row.tick), Some(142));
        assert_eq!(assembler.missing().ranges(), [[100, 139], [141, 141]]);
        // Past the horizon, a gap waits as before.
        assembler.push_pose(samples::Pose {
            tick: 150,
            ..Default::default()
        });
        for tick in 151..160 {
            feed(&mut assembler, tick, true);
        }
        for tick in 143..150 {
            feed(&mut assembler, tick, true);
        }
        let written: Vec<u64> =
            std::iter::from_fn(|| assembler.pop_ready().map(|t| t.row.tick)).collect();
        assert_eq!(written, (143..150).collect::<Vec<_>>(), "150 is awaited");
    }

    #[test]
    fn ticks_the_logger_never_received_are_counted_missing() {
        let mut assembler = assembler();
        feed(&mut assembler, 0, true);
        // Tick 1: the logger was down, it has only the status (the plant side never came).
        assembler.push_status(status(1));
        for tick in 2..=GIVE_UP_AFTER_TICKS + 1 {
            feed(&mut assembler, tick, true);
        }
        let ticks: Vec<u64> = drain(&mut assembler).iter().map(|a| a.row.tick).collect();
        assert_eq!(ticks.first(), Some(&0));
        assert_eq!(ticks[1], 2, "tick 1 skipped");
        assert_eq!(assembler.missing().count(), 1);
        assembler.push_pose(samples::Pose {
            tick: GIVE_UP_AFTER_TICKS + 2,
            ..Default::default()
        });
        assert!(assembler.finish(Some(GIVE_UP_AFTER_TICKS + 2)).is_empty());
        assert_eq!(assembler.missing().count(), 2);
        assert_eq!(
            assembler.missing().ranges(),
            [[1, 1], [GIVE_UP_AFTER_TICKS + 2, GIVE_UP_AFTER_TICKS + 2]]
        );
    }
}
