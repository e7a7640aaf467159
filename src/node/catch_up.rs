//! What a controller node keeps of recent ticks so that, after a gap, it can learn from the
//! ticks it missed ([`Controller::catch_up`]): the poses it was offered and what the plant said
//! it applied over each interval, by tick. The reference samples are the pairer's. Before the
//! first tick answered following a gap, the newest of the missed ticks are replayed, as many as
//! `controller.catch_up.max_ticks` allows and as fit before `controller.catch_up.budget` of a
//! period after that tick's pose at what a replayed tick cost the last time: its command then
//! leaves in time for the plant's deadline. The number is decided before the replay starts, and
//! the status says it, so that `sim replay` can repeat the catch-up; a catch-up that overran
//! (the process preempted) makes that command late, and the plant applies the standby's (the
//! only ticks learnt from are ones a standby served, so there is one).

use crate::config::CatchUpConfig;
use crate::node::Clock;
use crate::node::pairing::TickPairer;
use crate::paper::control::{Controller, MissedTick, TickInput};
use crate::wire::samples;

/// What a catch-up did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CatchUp {
    /// This many missed ticks were learnt from (0: none to learn from, or no time).
    Replayed(usize),
    /// There are missed ticks to learn from but no time left in this tick's budget: the tick
    /// is not answered (the standby's command is applied), and the next one catches up.
    NoTime,
}

/// The poses and applied commands of the last ticks, and the catch-ups made from them.
#[derive(Debug, Clone)]
pub struct Backlog {
    /// Pose k in slot k mod len (len = max_ticks + 2: the missed ticks, the one before them
    /// whose applied command the first needs, the answered one).
    poses: Box<[Option<samples::Pose>]>,
    applied: Box<[Option<samples::Applied>]>,
    /// The missed ticks of a catch-up, allocated once.
    missed: Vec<MissedTick>,
    max_ticks: u64,
    /// The share of a period a catch-up may take after the answered pose's stamp, and as ns.
    budget: f64,
    budget_ns: u64,
    /// What replaying one tick costs: the last catch-up's mean, or before any the last step's
    /// command and deferred work (0 until measured: no tick is left out for time).
    tick_cost_ns: u64,
    /// The number of ticks the next catch-up replays, when it is given.
    exactly: Option<u64>,
    /// The gap (the tick answered before it) a tick was already left for lack of time in.
    deferred_after: Option<Option<u64>>,
    catch_ups: u64,
    ticks_replayed: u64,
    longest_ns: u64,
}

impl Backlog {
    /// A backlog for catch-ups as `config` says, at a period of `period_ns`.
    pub fn new(config: CatchUpConfig, period_ns: u64) -> Self {
        let slots = match config.max_ticks {
            0 => 0,
            max => max as usize + 2,
        };
        Backlog {
            poses: vec![None; slots].into_boxed_slice(),
            applied: vec![None; slots].into_boxed_slice(),
            missed: Vec::with_capacity(config.max_ticks as usize),
            max_ticks: u64::from(config.max_ticks),
            budget: config.budget,
            budget_ns: (config.budget * period_ns as f64) as u64,
            tick_cost_ns: 0,
            exactly: None,
            deferred_after: None,
            catch_ups: 0,
            ticks_replayed: 0,
            longest_ns: 0,
        }
    }

    /// The same backlog at another wall-clock period than the scenario's (the latency
    /// harness's `--period-ms`).
    pub fn at_period(mut self, period_ns: u64) -> Self {
        self.budget_ns = (self.budget * period_ns as f64) as u64;
        self
    }

    fn slot(&self, tick: u64) -> Option<usize> {
        match self.poses.len() {
            0 => None,
            len => Some((tick % len as u64) as usize),
        }
    }

    /// Keeps a pose the pairer took.
    pub fn record_pose(&mut self, pose: samples::Pose) {
        if let Some(slot) = self.slot(pose.tick) {
            self.poses[slot] = Some(pose);
        }
    }

    /// Keeps what the plant applied over an interval.
    pub fn record_applied(&mut self, applied: samples::Applied) {
        if let Some(slot) = self.slot(applied.tick) {
            self.applied[slot] = Some(applied);
        }
    }

    /// A step's own cost (its command and its deferred work), the estimate of a replayed tick's
    /// until a catch-up measures one.
    pub fn note_step_cost(&mut self, ns: u64) {
        if self.catch_ups == 0 {
            self.tick_cost_ns = ns;
        }
    }

    fn pose(&self, tick: u64) -> Option<samples::Pose> {
        self.poses[self.slot(tick)?].filter(|p| p.tick == tick)
    }

    /// What the plant applied over [tick, tick+1), if it said.
    fn applied(&self, tick: u64) -> Option<samples::Applied> {
        self.applied[self.slot(tick)?].filter(|a| a.tick == tick)
    }

    /// Before tick `tick` (pose stamped `pose_stamp_ns`) is answered, the last answered before
    /// it being `after`: replays the newest missed ticks that can be learnt from, as many as
    /// fit in the budget at the measured cost of a replayed tick (or, [`Self::replay_exactly`],
    /// the number given). When there are some but the budget has none left (the process woke
    /// late in the tick), the first time in a gap: [`CatchUp::NoTime`], and the tick is better
    /// left to the standby that served the others.
    pub fn catch_up(
        &mut self,
        controller: &mut Controller,
        pairer: &TickPairer,
        (after, tick, pose_stamp_ns): (Option<u64>, u64, u64),
        clock: &impl Clock,
    ) -> CatchUp {
        let started = clock.now_ns();
        let exactly = self.exactly.take();
        let wanted = match (exactly, self.tick_cost_ns) {
            (Some(ticks), _) => ticks,
            (None, 0) => self.max_ticks,
            (None, cost) => {
                let deadline = pose_stamp_ns.saturating_add(self.budget_ns);
                (deadline.saturating_sub(started) / cost).min(self.max_ticks)
            }
        };
        self.gather(pairer, after, tick, wanted.max(1));
        if wanted == 0 {
            let defer =
                exactly.is_none() && !self.missed.is_empty() && self.deferred_after != Some(after);
            if defer {
                self.deferred_after = Some(after);
                return CatchUp::NoTime;
            }
            return CatchUp::Replayed(0);
        }
        let replayed = controller.catch_up(&self.missed);
        if replayed > 0 {
            let took = clock.now_ns().saturating_sub(started);
            self.tick_cost_ns = took / replayed as u64;
            self.catch_ups += 1;
            self.ticks_replayed += replayed as u64;
            self.longest_ns = self.longest_ns.max(took);
        }
        CatchUp::Replayed(replayed)
    }

    /// The newest `wanted` learnable ticks of the gap after `after` and before `tick`, within
    /// what the backlog holds, oldest first, into `self.missed`.
    fn gather(&mut self, pairer: &TickPairer, after: Option<u64>, tick: u64, wanted: u64) {
        let first_missed = after.map_or(0, |a| a + 1);
        let oldest = first_missed.max(tick.saturating_sub(self.max_ticks));
        self.missed.clear();
        for k in (oldest..tick).rev() {
            if self.missed.len() as u64 >= wanted {
                break;
            }
            let (Some(pose), Some(reference), Some(applied)) =
                (self.pose(k), pairer.held_reference(k), self.applied(k))
            else {
                continue;
            };
            let missed = MissedTick {
                input: TickInput {
                    tick: k,
                    pose: pose.pose(),
                    reference: reference.sample(),
                    applied_before: k
                        .checked_sub(1)
                        .and_then(|b| self.applied(b))
                        .map(|a| a.command()),
                },
                applied: applied.command(),
                plant_flags: applied.flags,
            };
            if missed.learnable() {
                self.missed.push(missed);
            }
        }
        self.missed.reverse();
    }

    /// The next catch-up replays exactly `ticks` of the newest learnable missed ticks, whatever
    /// the time (`sim replay`, which repeats what the run's controller did, as its status says).
    pub fn replay_exactly(&mut self, ticks: u64) {
        self.exactly = Some(ticks);
    }

    /// What the catch-ups did over the run, for the process's last words (None: none made).
    pub fn report(&self) -> Option<String> {
        (self.catch_ups > 0).then(|| {
            format!(
                "caught up after {} gaps: {} missed ticks learnt from, the longest catch-up {} µs",
                self.catch_ups,
                self.ticks_replayed,
                self.longest_ns / 1000
            )
        })
    }
}
