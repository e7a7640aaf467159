//! The plant's node: the simulated robot (eq 7 with the scheduled model changes) behind the
//! plant's rule for commands: pose k out, then command k in (or its deadline passed), held or
//! braked ([`CommandHold`]), applied over [k, k+1), and its [`TickOutcome`]: the `Applied` sample
//! that says which.

use crate::config::{LateCommand, Scenario};
use crate::paper::flags;
use crate::paper::plant::{CommandHold, Plant};
use crate::wire::samples::{self, RunPhase};

/// Command k as it arrived, with its round trip from pose k's stamp to its receipt.
#[derive(Debug, Clone, Copy)]
pub struct Arrival {
    pub command: samples::Command,
    pub round_trip_ns: u64,
}

/// What the plant did with tick k's command: the outcome of applying it over [k, k+1).
#[derive(Debug, Clone, Copy)]
pub struct TickOutcome {
    /// The `Applied` sample of tick k (sent before pose k+1).
    pub sample: samples::Applied,
    /// The command carried [`flags::DIVERGED`]: the run stops here.
    pub diverged: bool,
}

/// The plant's own flags for its current tick.
pub fn plant_flags(plant: &Plant) -> u32 {
    if plant.period_scale() != 1.0 {
        flags::MODEL_CHANGED
    } else {
        0
    }
}

/// The robot and its command rule, one tick at a time.
#[derive(Debug, Clone)]
pub struct PlantNode {
    plant: Plant,
    hold: CommandHold,
    /// Whether a late command is replaced by the standby's (when it has answered the tick).
    takes_standby: bool,
    /// Ticks the standby's command was applied on.
    standby_ticks: u64,
    ticks_planned: u64,
    /// The hold's bits for the interval that just ended, reported on the next pose.
    interval_flags: u32,
    /// Round trip of the last tick's command (0 when it did not arrive in time).
    latency_ns: u64,
}

impl PlantNode {
    pub fn new(scenario: &Scenario, seed: u64, ticks_planned: u64) -> Self {
        let policy = scenario.late_command();
        let held_ticks = match policy {
            LateCommand::Brake => 0,
            LateCommand::HoldThenBrake | LateCommand::Standby => {
                scenario.realtime.max_consecutive_misses
            }
        };
        PlantNode {
            plant: Plant::new(scenario, seed),
            hold: CommandHold::new(held_ticks),
            takes_standby: policy == LateCommand::Standby,
            standby_ticks: 0,
            ticks_planned,
            interval_flags: 0,
            latency_ns: 0,
        }
    }

    /// The tick whose pose comes next.
    pub fn tick(&self) -> u64 {
        self.plant.tick()
    }

    pub fn ticks_planned(&self) -> u64 {
        self.ticks_planned
    }

    pub fn deadline_misses(&self) -> u64 {
        self.hold.total_misses()
    }

    /// Whether the plant applies the standby's command on a tick the controller's is late.
    pub fn takes_standby(&self) -> bool {
        self.takes_standby
    }

    /// Ticks the standby's command was applied on so far.
    pub fn standby_ticks(&self) -> u64 {
        self.standby_ticks
    }

    /// Pose k, stamped `stamp_ns`, with what the plant knows of the interval before it.
    pub fn pose(&self, stamp_ns: u64) -> samples::Pose {
        let q = self.plant.pose();
        samples::Pose {
            tick: self.plant.tick(),
            stamp_ns,
            x: q.x,
            y: q.y,
            theta: q.theta,
            command_latency_ns: self.latency_ns,
            deadline_misses: self.hold.total_misses(),
            flags: self.interval_flags | plant_flags(&self.plant),
            _pad: 0,
        }
    }

    /// Applies what arrived for the current tick (None: its deadline passed) over [k, k+1): the
    /// command; or, when it is late, the standby's command for the tick (`standby`, when the
    /// policy takes it and it came), the last one held, or the braking step; then moves to
    /// tick k+1.
    pub fn apply(
        &mut self,
        arrival: Option<&Arrival>,
        standby: Option<&Arrival>,
        stamp_ns: u64,
    ) -> TickOutcome {
        let tick = self.plant.tick();
        let standby = standby.filter(|_| arrival.is_none() && self.takes_standby);
        let (applied, bits, late) = match (arrival, standby) {
            (Some(arrival), _) => {
                let (applied, bits) = self.hold.resolve(Some(arrival.command.command()));
                (applied, bits, 0)
            }
            (None, Some(standby)) => {
                self.standby_ticks += 1;
                let applied = self.hold.substitute(standby.command.command());
                // The next pose says so too (for monitors, which get no `Applied`).
                let bits = flags::STANDBY_COMMAND;
                (applied, bits, flags::COMMAND_LATE | bits)
            }
            (None, None) => {
                let (applied, bits) = self.hold.resolve(None);
                (applied, bits, flags::COMMAND_LATE)
            }
        };
        let used = arrival.or(standby);
        self.interval_flags = bits;
        self.latency_ns = arrival.map_or(0, |a| a.round_trip_ns);
        self.plant.step(applied);
        TickOutcome {
            sample: samples::Applied {
                tick,
                stamp_ns,
                v: applied.v,
                w: applied.w,
                flags: late | bits,
                _pad: 0,
            },
            diverged: used.is_some_and(|a| a.command.flags & flags::DIVERGED != 0),
        }
    }

    /// The run's state after `last_tick`, for the controller, the logger and the supervisor.
    pub fn run_state(&self, last_tick: u64, phase: RunPhase, stamp_ns: u64) -> samples::RunState {
        samples::RunState {
            stamp_ns,
            last_tick,
            ticks_planned: self.ticks_planned,
            deadline_misses: self.hold.total_misses(),
            state: phase.code(),
            _pad: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{LateCommand, Scenario};

    fn scenario() -> Scenario {
        let mut s = crate::node::paper_scenario();
        s.realtime.max_consecutive_misses = 2;
        s
    }

    fn arrival(tick: u64, v: f64, w: f64, flags: u32) -> Arrival {
        Arrival {
            command: samples::Command {
                tick,
                stamp_ns: 1,
                v,
                w,
                flags,
                _pad: 0,
            },
            round_trip_ns: 40_000,
        }
    }

    #[test]
    fn a_late_command_is_held_then_braked_and_said_so_on_the_next_pose() {
        let mut node = PlantNode::new(&scenario(), 1, 10);
        let first = node.pose(5);
        assert_eq!((first.tick, first.stamp_ns, first.flags), (0, 5, 0));
        let applied = node.apply(Some(&arrival(0, 0.3, 0.1, 0)), None, 6);
        assert_eq!(
            (applied.sample.v, applied.sample.w, applied.sample.flags),
            (0.3, 0.1, 0)
        );
        let pose = node.pose(7);
        assert_eq!(
            (pose.tick, pose.command_latency_ns, pose.flags),
            (1, 40_000, 0)
        );

        // Two misses: the last command held, each flagged late and held.
        for tick in 1..3 {
            let held = node.apply(None, None, 8).sample;
            assert_eq!((held.tick, held.v, held.w), (tick, 0.3, 0.1));
            assert_eq!(held.flags, flags::COMMAND_LATE | flags::COMMAND_HELD);
            let pose = node.pose(9);
            assert_eq!(pose.flags & flags::COMMAND_HELD, flags::COMMAND_HELD);
            assert_eq!(pose.command_latency_ns, 0);
        }
        // The third in a row brakes to a stop.
        let braked = node.apply(None, None, 10).sample;
        assert_eq!((braked.v, braked.w), (0.0, 0.0));
        assert_eq!(
            braked.flags,
            flags::COMMAND_LATE | flags::COMMAND_HELD | flags::BRAKING
        );
        assert_eq!(node.pose(11).deadline_misses, 3);
        // A command that arrives again is applied at once, and the flags clear.
        let back = node.apply(Some(&arrival(4, 0.2, 0.0, 0)), None, 12).sample;
        assert_eq!((back.v, back.flags), (0.2, 0));
        assert_eq!(node.pose(13).flags, 0);
        assert_eq!(node.run_state(4, RunPhase::Running, 14).deadline_misses, 3);
    }

    fn with_standby(policy: Option<LateCommand>) -> Scenario {
        let mut s = scenario();
        s.supervision.standby =
            Some(toml::from_str("").expect("an empty [supervision.standby] takes the defaults"));
        s.realtime.late_command = policy;
        s
    }

    #[test]
    fn a_late_command_is_replaced_by_the_standbys_and_the_controller_taken_back() {
        let mut node = PlantNode::new(&with_standby(None), 1, 10);
        assert!(node.takes_standby(), "a standby makes it the default");
        node.apply(
            Some(&arrival(0, 0.3, 0.1, 0)),
            Some(&arrival(0, 9.0, 9.0, 0)),
            1,
        );
        let standby = node.apply(None, Some(&arrival(1, 0.25, 0.05, 0)), 2).sample;
        assert_eq!((standby.v, standby.w), (0.25, 0.05));
        assert_eq!(standby.flags, flags::COMMAND_LATE | flags::STANDBY_COMMAND);
        assert_eq!(
            node.pose(3).flags,
            flags::STANDBY_COMMAND,
            "the next pose says whose command the interval had; nothing held"
        );
        // The standby late too: its command is what is held.
        let held = node.apply(None, None, 4).sample;
        assert_eq!(
            (held.v, held.flags & flags::COMMAND_HELD),
            (0.25, flags::COMMAND_HELD)
        );
        let back = node
            .apply(
                Some(&arrival(3, 0.2, 0.0, 0)),
                Some(&arrival(3, 0.3, 0.0, 0)),
                5,
            )
            .sample;
        assert_eq!((back.v, back.flags), (0.2, 0));
        assert_eq!((node.standby_ticks(), node.deadline_misses()), (1, 2));
    }

    #[test]
    fn other_policies_never_take_the_standbys_command() {
        for (policy, braked_at_once) in [
            (LateCommand::HoldThenBrake, false),
            (LateCommand::Brake, true),
        ] {
            let mut node = PlantNode::new(&with_standby(Some(policy)), 1, 10);
            node.apply(Some(&arrival(0, 0.3, 0.1, 0)), None, 1);
            let late = node.apply(None, Some(&arrival(1, 0.25, 0.05, 0)), 2).sample;
            assert_eq!(late.flags & flags::STANDBY_COMMAND, 0, "{policy:?}");
            assert_eq!(
                late.flags & flags::BRAKING != 0,
                braked_at_once,
                "{policy:?}"
            );
            assert_eq!(node.standby_ticks(), 0);
        }
    }

    #[test]
    fn a_diverged_command_is_applied_and_ends_the_run() {
        let mut node = PlantNode::new(&scenario(), 1, 10);
        let applied = node.apply(Some(&arrival(0, 1.0, 0.0, flags::DIVERGED)), None, 1);
        assert!(applied.diverged);
        assert_eq!(applied.sample.v, 1.0);
        assert!(!node.apply(Some(&arrival(1, 1.0, 0.0, 0)), None, 2).diverged);
    }

    #[test]
    fn the_pose_moves_as_the_plant_integrates_the_applied_command() {
        let (scenario, seed) = (scenario(), 3);
        let mut node = PlantNode::new(&scenario, seed, 10);
        let mut plant = Plant::new(&scenario, seed);
        for tick in 0..5 {
            let pose = node.pose(tick + 1);
            let q = plant.pose();
            assert_eq!((pose.x, pose.y, pose.theta), (q.x, q.y, q.theta));
            node.apply(Some(&arrival(tick, 0.5, 0.2, 0)), None, tick + 1);
            plant.step(crate::paper::robot::Command { v: 0.5, w: 0.2 });
        }
    }
}
