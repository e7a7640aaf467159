//! The charts' memory: one point per tick over the longest chart window, in rings of fixed size,
//! so that an hour-long run costs the monitor no more memory than its first minute. A monitor
//! that attaches mid-run starts from what it receives; [`History::span`] says how much of the
//! window that fills.

use std::collections::VecDeque;

use crate::paper::flags;
use crate::wire::samples::{Pose, Reference, Status};

/// The chart windows one can step through, in seconds of simulated time.
pub const WINDOWS_S: [f64; 6] = [2.0, 5.0, 10.0, 20.0, 30.0, 60.0];
/// The window a monitor starts with.
pub const DEFAULT_WINDOW_S: f64 = 10.0;
/// Most points one ring holds whatever the tick period (the longest window at 1 kHz).
const MAX_POINTS: usize = 60_000;

/// A point of a chart, placed by its tick.
pub trait Ticked {
    fn tick(&self) -> u64;
}

/// A bounded FIFO of points in tick order: the oldest falls out when it is full, and a point
/// whose tick does not come after the newest one is ignored.
#[derive(Debug, Clone)]
pub struct Ring<T> {
    points: VecDeque<T>,
    capacity: usize,
}

impl<T: Ticked> Ring<T> {
    pub fn with_capacity(capacity: usize) -> Self {
        Ring {
            points: VecDeque::with_capacity(capacity),
            capacity,
        }
    }

    pub fn push(&mut self, point: T) {
        if self
            .points
            .back()
            .is_some_and(|last| point.tick() <= last.tick())
        {
            return;
        }
        if self.points.len() == self.capacity {
            self.points.pop_front();
        }
        self.points.push_back(point);
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    pub fn first(&self) -> Option<&T> {
        self.points.front()
    }

    pub fn last(&self) -> Option<&T> {
        self.points.back()
    }

    /// The ticks of the oldest and the newest point.
    pub fn ticks(&self) -> Option<(u64, u64)> {
        Some((self.first()?.tick(), self.last()?.tick()))
    }

    /// The points from tick `from` on, oldest first.
    pub fn since(&self, from: u64) -> impl Iterator<Item = &T> {
        let start = self.points.partition_point(|p| p.tick() < from);
        self.points.range(start..)
    }
}

/// What the controller reported on one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerPoint {
    pub tick: u64,
    pub e: [f64; 3],
    pub v: f64,
    pub w: f64,
    pub p_mean_diag: f64,
    pub compute_us: f64,
}

/// A position of the robot or of the reference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathPoint {
    pub tick: u64,
    pub x: f64,
    pub y: f64,
}

/// The round trip pose → command of one tick; None when the command missed the deadline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoundTrip {
    pub tick: u64,
    pub us: Option<f64>,
}

impl Ticked for ControllerPoint {
    fn tick(&self) -> u64 {
        self.tick
    }
}

impl Ticked for PathPoint {
    fn tick(&self) -> u64 {
        self.tick
    }
}

impl Ticked for RoundTrip {
    fn tick(&self) -> u64 {
        self.tick
    }
}

/// The stretch of simulated time the charts show, and how much of it holds data.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Span {
    pub start_s: f64,
    /// `start_s` + the window (the right edge of the charts).
    pub end_s: f64,
    /// Time of the newest tick received.
    pub newest_s: f64,
    /// Share of the window covered from the first tick received to the newest, in [0, 1].
    pub filled: f64,
}

impl Span {
    pub fn window_s(&self) -> f64 {
        self.end_s - self.start_s
    }

    pub fn contains(&self, t: f64) -> bool {
        (self.start_s..=self.end_s).contains(&t)
    }
}

/// Every chart's points over the longest window.
#[derive(Debug, Clone)]
pub struct History {
    period_s: f64,
    pub controller: Ring<ControllerPoint>,
    pub robot: Ring<PathPoint>,
    pub reference: Ring<PathPoint>,
    pub round_trips: Ring<RoundTrip>,
    /// Ticks on which the plant's model changed (the MODEL_CHANGED bit toggled), oldest first.
    changes: VecDeque<u64>,
    /// Whether the model change is in force at the newest pose.
    model_changed: Option<bool>,
}

impl History {
    /// Rings sized for the longest window at tick period `period_s`.
    pub fn new(period_s: f64) -> Self {
        let longest = WINDOWS_S[WINDOWS_S.len() - 1];
        let capacity = ((longest / period_s).ceil() as usize).clamp(1, MAX_POINTS) + 1;
        History {
            period_s,
            controller: Ring::with_capacity(capacity),
            robot: Ring::with_capacity(capacity),
            reference: Ring::with_capacity(capacity),
            round_trips: Ring::with_capacity(capacity),
            changes: VecDeque::new(),
            model_changed: None,
        }
    }

    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    pub fn time_of(&self, tick: u64) -> f64 {
        tick as f64 * self.period_s
    }

    pub fn push_pose(&mut self, pose: &Pose) {
        if self.robot.last().is_some_and(|last| pose.tick <= last.tick) {
            return;
        }
        self.robot.push(PathPoint {
            tick: pose.tick,
            x: pose.x,
            y: pose.y,
        });
        // Pose k carries the round trip of tick k−1; 0 means that command came too late.
        if let Some(previous) = pose.tick.checked_sub(1) {
            let us = (pose.command_latency_ns > 0).then(|| pose.command_latency_ns as f64 / 1e3);
            self.round_trips.push(RoundTrip { tick: previous, us });
        }
        let changed = pose.flags & flags::MODEL_CHANGED != 0;
        if self.model_changed.is_some_and(|before| before != changed) {
            self.changes.push_back(pose.tick);
        }
        self.model_changed = Some(changed);
        let oldest = self.robot.first().map_or(0, |p| p.tick);
        while self
            .changes
            .front()
            .is_some_and(|&tick| tick < oldest || self.changes.len() > self.robot.capacity())
        {
            self.changes.pop_front();
        }
    }

    pub fn push_reference(&mut self, reference: &Reference) {
        self.reference.push(PathPoint {
            tick: reference.tick,
            x: reference.x,
            y: reference.y,
        });
    }

    pub fn push_status(&mut self, status: &Status) {
        self.controller.push(ControllerPoint {
            tick: status.tick,
            e: status.e,
            v: status.v,
            w: status.w,
            p_mean_diag: status.p_mean_diag,
            compute_us: status.compute_ns as f64 / 1e3,
        });
    }

    /// Times (s) of the model changes seen, oldest first.
    pub fn changes_s(&self) -> impl Iterator<Item = f64> + '_ {
        self.changes.iter().map(|&tick| self.time_of(tick))
    }

    /// Whether the model change is in force at the newest pose (None before any pose).
    pub fn model_changed(&self) -> Option<bool> {
        self.model_changed
    }

    /// The window of `window_s` seconds ending at the newest tick (starting at 0 early in a
    /// run); None before any pose or status.
    pub fn span(&self, window_s: f64) -> Option<Span> {
        let (first, newest) = [self.controller.ticks(), self.robot.ticks()]
            .into_iter()
            .flatten()
            .reduce(|a, b| (a.0.min(b.0), a.1.max(b.1)))?;
        let newest_s = self.time_of(newest);
        let start_s = (newest_s - window_s).max(0.0);
        let covered = newest_s - self.time_of(first).max(start_s);
        Some(Span {
            start_s,
            end_s: start_s + window_s,
            newest_s,
            filled: (covered / window_s).clamp(0.0, 1.0),
        })
    }
}

/// The next longer (`longer`) or shorter window of [`WINDOWS_S`] after `window_s`.
pub fn step_window(window_s: f64, longer: bool) -> f64 {
    let position = WINDOWS_S
        .iter()
        .position(|&w| w >= window_s)
        .unwrap_or(WINDOWS_S.len() - 1);
    let next = if longer {
        (position + 1).min(WINDOWS_S.len() - 1)
    } else {
        position.saturating_sub(1)
    };
    WINDOWS_S[next]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(tick: u64, changed: bool) -> Pose {
        Pose {
            tick,
            command_latency_ns: if tick.is_multiple_of(7) { 0 } else { 90_000 },
            flags: if changed { flags::MODEL_CHANGED } else { 0 },
            ..Pose::default()
        }
    }

    fn status(tick: u64) -> Status {
        Status {
            tick,
            compute_ns: 40_000,
            ..Status::default()
        }
    }

    #[test]
    fn an_hour_at_100_hz_keeps_one_minute() {
        let mut history = History::new(0.01);
        let capacity = history.controller.capacity();
        assert_eq!(capacity, 6001);
        for tick in 0..360_000 {
            history.push_pose(&pose(tick, (tick / 1000) % 2 == 1));
            history.push_status(&status(tick));
            history.push_reference(&Reference {
                tick: tick + 1,
                ..Reference::default()
            });
        }
        for len in [
            history.controller.len(),
            history.robot.len(),
            history.reference.len(),
            history.round_trips.len(),
        ] {
            assert_eq!(len, capacity);
        }
        assert_eq!(history.controller.first().unwrap().tick, 360_000 - 6001);
        // The model toggles every 10 s: only the changes still in the rings are kept.
        let changes: Vec<f64> = history.changes_s().collect();
        assert_eq!(changes.len(), 6, "{changes:?}");
        assert!((changes[0] - 3540.0).abs() < 1e-6, "{changes:?}");
        assert!(history.changes.capacity() < 64);
    }

    #[test]
    fn round_trips_belong_to_the_previous_tick_and_misses_have_none() {
        let mut history = History::new(0.01);
        for tick in 0..8 {
            history.push_pose(&pose(tick, false));
        }
        let trips: Vec<_> = history.round_trips.since(0).copied().collect();
        assert_eq!(trips.len(), 7);
        assert_eq!(
            trips[0],
            RoundTrip {
                tick: 0,
                us: Some(90.0)
            }
        );
        assert_eq!(trips[6], RoundTrip { tick: 6, us: None });
        // A repeated or older tick is ignored.
        history.push_pose(&pose(3, false));
        assert_eq!(history.robot.len(), 8);
    }

    #[test]
    fn a_change_is_a_toggle_seen_not_the_state_found_on_attaching() {
        let mut history = History::new(0.01);
        for tick in 1000..1010 {
            history.push_pose(&pose(tick, true));
        }
        assert_eq!(history.changes_s().count(), 0);
        assert_eq!(history.model_changed(), Some(true));
        let mut history = History::new(0.01);
        for tick in 1240..1260 {
            history.push_pose(&pose(tick, tick >= 1250));
        }
        let changes: Vec<f64> = history.changes_s().collect();
        assert_eq!(changes, vec![12.5]);
    }

    #[test]
    fn the_span_follows_the_newest_tick_and_says_how_much_is_filled() {
        let mut history = History::new(0.01);
        assert!(history.span(10.0).is_none());
        for tick in 0..=300 {
            history.push_status(&status(tick));
        }
        let early = history.span(10.0).unwrap();
        assert_eq!((early.start_s, early.end_s), (0.0, 10.0));
        assert!((early.filled - 0.3).abs() < 1e-9, "{early:?}");
        // Attached at 20 s, now at 24 s: 4 of the 10 s window.
        let mut history = History::new(0.01);
        for tick in 2000..=2400 {
            history.push_status(&status(tick));
        }
        let late = history.span(10.0).unwrap();
        assert!((late.start_s - 14.0).abs() < 1e-9 && (late.end_s - 24.0).abs() < 1e-9);
        assert!((late.filled - 0.4).abs() < 1e-9, "{late:?}");
        assert!((history.span(2.0).unwrap().filled - 1.0).abs() < 1e-9);
    }

    #[test]
    fn windows_step_through_the_list_and_stop_at_its_ends() {
        assert_eq!(step_window(10.0, true), 20.0);
        assert_eq!(step_window(10.0, false), 5.0);
        assert_eq!(step_window(60.0, true), 60.0);
        assert_eq!(step_window(2.0, false), 2.0);
    }
}
