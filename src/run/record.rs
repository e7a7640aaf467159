//! The logger's bookkeeping: assembles trace rows from the samples of one tick (pose from the
//! plant, reference, status from the controller), whatever order they arrive in, and accounts
//! for ticks that never completed. Pure logic, no transport.

use std::collections::BTreeMap;

use crate::paper::robot::Command;
use crate::run::trace::TraceRow;
use crate::wire::samples;

/// A tick whose row is still incomplete is given up once a tick this much later is complete.
const GIVE_UP_AFTER_TICKS: u64 = 200;

#[derive(Debug, Clone, Default)]
struct Partial {
    pose: Option<samples::Pose>,
    reference: Option<samples::Reference>,
    status: Option<samples::Status>,
}

/// One tick, complete: its trace row and what the run folder keeps besides.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AssembledTick {
    pub row: TraceRow,
    pub pose: samples::Pose,
    pub status: samples::Status,
}

/// Collects samples by tick and hands out rows in tick order.
#[derive(Debug, Clone)]
pub struct TickAssembler {
    period_s: f64,
    next_tick: u64,
    pending: BTreeMap<u64, Partial>,
    missing_ticks: u64,
    /// Inclusive ranges of the ticks given up as missing.
    missing_ranges: Vec<[u64; 2]>,
}

impl TickAssembler {
    pub fn new(period_s: f64) -> Self {
        Self::starting_at(period_s, 0)
    }

    /// An assembler whose next row is `tick` (a logger resuming a run folder).
    pub fn starting_at(period_s: f64, tick: u64) -> Self {
        TickAssembler {
            period_s,
            next_tick: tick,
            pending: BTreeMap::new(),
            missing_ticks: 0,
            missing_ranges: Vec::new(),
        }
    }

    fn slot(&mut self, tick: u64) -> Option<&mut Partial> {
        (tick >= self.next_tick).then(|| self.pending.entry(tick).or_default())
    }

    pub fn push_pose(&mut self, pose: samples::Pose) {
        if let Some(slot) = self.slot(pose.tick) {
            slot.pose = Some(pose);
        }
    }

    pub fn push_reference(&mut self, reference: samples::Reference) {
        if let Some(slot) = self.slot(reference.tick) {
            slot.reference = Some(reference);
        }
    }

    pub fn push_status(&mut self, status: samples::Status) {
        if let Some(slot) = self.slot(status.tick) {
            slot.status = Some(status);
        }
    }

    fn is_complete(partial: &Partial) -> bool {
        partial.pose.is_some() && partial.reference.is_some() && partial.status.is_some()
    }

    /// The next row in tick order, once complete. A tick still incomplete when one
    /// `GIVE_UP_AFTER_TICKS` later is complete is counted missing and skipped.
    pub fn pop_ready(&mut self) -> Option<AssembledTick> {
        loop {
            if let Some(row) = self.take_if_complete(self.next_tick) {
                return Some(row);
            }
            let newest_complete = self
                .pending
                .iter()
                .rev()
                .find(|(_, p)| Self::is_complete(p))
                .map(|(k, _)| *k)?;
            if newest_complete < self.next_tick + GIVE_UP_AFTER_TICKS {
                return None;
            }
            self.skip_next();
        }
    }

    /// Ends the run at `last_tick`: the rows still to come, in order; what never completed is
    /// counted missing.
    pub fn finish(&mut self, last_tick: Option<u64>) -> Vec<AssembledTick> {
        let mut rows = Vec::new();
        let Some(last) = last_tick else { return rows };
        while self.next_tick <= last {
            match self.take_if_complete(self.next_tick) {
                Some(row) => rows.push(row),
                None => self.skip_next(),
            }
        }
        rows
    }

    fn skip_next(&mut self) {
        let tick = self.next_tick;
        self.pending.remove(&tick);
        self.missing_ticks += 1;
        match self.missing_ranges.last_mut() {
            Some(range) if range[1] + 1 == tick => range[1] = tick,
            _ => self.missing_ranges.push([tick, tick]),
        }
        self.next_tick += 1;
    }

    /// The ticks given up as missing, as inclusive ranges.
    pub fn missing_ranges(&self) -> &[[u64; 2]] {
        &self.missing_ranges
    }

    fn take_if_complete(&mut self, tick: u64) -> Option<AssembledTick> {
        if !self.pending.get(&tick).is_some_and(Self::is_complete) {
            return None;
        }
        let partial = self.pending.remove(&tick)?;
        let (pose, reference, status) = (partial.pose?, partial.reference?, partial.status?);
        self.next_tick = tick + 1;
        Some(AssembledTick {
            row: TraceRow {
                tick,
                t: tick as f64 * self.period_s,
                pose: pose.pose(),
                reference: reference.sample(),
                e: status.e,
                command: Command {
                    v: status.v,
                    w: status.w,
                },
                p_mean_diag: status.p_mean_diag,
                weight_max_abs: status.weight_min.abs().max(status.weight_max.abs()),
                flags: status.flags | pose.flags,
            },
            pose,
            status,
        })
    }

    /// The tick whose row comes next.
    pub fn next_tick(&self) -> u64 {
        self.next_tick
    }

    /// Ticks given up as missing so far.
    pub fn missing_ticks(&self) -> u64 {
        self.missing_ticks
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

    fn feed(assembler: &mut TickAssembler, tick: u64, with_status: bool) {
        assembler.push_pose(samples::Pose {
            tick,
            x: tick as f64,
            ..Default::default()
        });
        assembler.push_reference(samples::Reference {
            tick,
            ..Default::default()
        });
        if with_status {
            assembler.push_status(samples::Status {
                tick,
                weight_min: -3.0,
                weight_max: 2.0,
                flags: 2,
                ..Default::default()
            });
        }
    }

    #[test]
    fn rows_come_out_in_tick_order_whatever_the_arrival_order() {
        let mut assembler = TickAssembler::new(0.01);
        assembler.push_status(samples::Status {
            tick: 1,
            ..Default::default()
        });
        feed(&mut assembler, 1, false);
        assert!(assembler.pop_ready().is_none(), "tick 0 comes first");
        feed(&mut assembler, 0, true);
        let first = assembler.pop_ready().unwrap();
        assert_eq!(
            (first.row.tick, first.row.weight_max_abs, first.row.flags),
            (0, 3.0, 2)
        );
        assert_eq!(assembler.pop_ready().unwrap().row.tick, 1);
        assert!(assembler.pop_ready().is_none());
        assert_eq!(assembler.missing_ticks(), 0);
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
    };

    #[test]
    fn incomplete_ticks_are_counted_missing() {
        let mut assembler = TickAssembler::new(0.01);
        feed(&mut assembler, 0, true);
        feed(&mut assembler, 1, false); // the controller never answered tick 1
        for tick in 2..=GIVE_UP_AFTER_TICKS + 1 {
            feed(&mut assembler, tick, true);
        }
        let ticks: Vec<u64> = std::iter::from_fn(|| assembler.pop_ready())
            .map(|a| a.row.tick)
            .collect();
        assert_eq!(ticks.first(), Some(&0));
        assert_eq!(ticks[1], 2, "tick 1 skipped");
        assert_eq!(assembler.missing_ticks(), 1);
        feed(&mut assembler, GIVE_UP_AFTER_TICKS + 2, false);
        assert!(assembler.finish(Some(GIVE_UP_AFTER_TICKS + 2)).is_empty());
        assert_eq!(assembler.missing_ticks(), 2);
        assert_eq!(
            assembler.missing_ranges(),
            [[1, 1], [GIVE_UP_AFTER_TICKS + 2, GIVE_UP_AFTER_TICKS + 2]]
        );
    }
}
