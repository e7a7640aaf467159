//! The plant's node: a [`Robot`] (the simulated one of eq 7 with the scheduled model changes,
//! or a real one reached over a link) behind the plant's rule for commands: pose k out, then
//! command k in (or its deadline passed), held or braked ([`CommandHold`]), applied over
//! [k, k+1), and its [`TickOutcome`]: the `Applied` sample that says which.

use crate::config::{LateCommand, Scenario};
use crate::paper::flags;
use crate::paper::plant::{CommandHold, Plant};
use crate::paper::robot::{Command, Pose};
use crate::wire::samples::{self, RunPhase};

/// What the plant drives, one tick at a time.
pub trait Robot: Send + std::fmt::Debug {
    /// At the start of each tick, before [`Robot::pose`]: a real robot takes its newest
    /// odometry here. The simulated robot has nothing to do.
    fn measure(&mut self) {}
    /// The pose at the start of the current tick.
    fn pose(&self) -> Pose;
    /// The tick whose pose comes next.
    fn tick(&self) -> u64;
    /// The robot's own flags for the current tick ([`flags::MODEL_CHANGED`],
    /// [`flags::ODOMETRY_STALE`]).
    fn flags(&self) -> u32;
    /// Command k has come on time: a real robot acts on it now, as soon as it can (the
    /// simulated one integrates it at the end of the tick, in [`Robot::step`]).
    fn command_came(&mut self, _command: Command) {}
    /// Applies `command` over [k, k+1) (the one that came, or the plant's hold, braking step or
    /// the standby's) and moves to tick k+1.
    fn step(&mut self, command: Command);
    /// What a real robot's link did over the run, for the plant's last words.
    fn report(&mut self) -> Option<String> {
        None
    }
}

impl Robot for Plant {
    fn pose(&self) -> Pose {
        Plant::pose(self)
    }

    fn tick(&self) -> u64 {
        Plant::tick(self)
    }

    fn flags(&self) -> u32 {
        plant_flags(self)
    }

    fn step(&mut self, command: Command) {
        Plant::step(self, command)
    }
}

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
#[derive(Debug)]
pub struct PlantNode {
    robot: Box<dyn Robot>,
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
    /// The tick whose command the robot was handed the moment it came.
    handed_over: Option<u64>,
}

impl PlantNode {
    /// The simulated robot of the scenario, its noise drawn from `seed`.
    pub fn new(scenario: &Scenario, seed: u64, ticks_planned: u64) -> Self {
        Self::driving(
            Box::new(Plant::new(scenario, seed)),
            scenario,
            ticks_planned,
        )
    }

    /// `robot` under the scenario's rule for commands.
    pub fn driving(robot: Box<dyn Robot>, scenario: &Scenario, ticks_planned: u64) -> Self {
        let policy = scenario.late_command();
        let held_ticks = match policy {
            LateCommand::Brake => 0,
            LateCommand::HoldThenBrake | LateCommand::Standby => {
                scenario.realtime.max_consecutive_misses
            }
        };
        PlantNode {
            robot,
            hold: CommandHold::new(held_ticks),
            takes_standby: policy == LateCommand::Standby,
            standby_ticks: 0,
            ticks_planned,
            interval_flags: 0,
            latency_ns: 0,
            handed_over: None,
        }
    }

    /// The tick whose pose comes next.
    pub fn tick(&self) -> u64 {
        self.robot.tick()
    }

    /// The robot's report on its link (a real robot's), at the end.
    pub fn robot_report(&mut self) -> Option<String> {
        self.robot.report()
    }

    /// Takes the robot's measurement of the tick that starts (before [`Self::pose`]).
    pub fn measure(&mut self) {
        self.robot.measure();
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

    /// Command k has come on time: the robot gets it at once (once per tick; not on a tick
    /// whose pose it does not trust). The plant's rule still decides, in [`Self::apply`], what
    /// is applied over the interval.
    pub fn command_came(&mut self, arrival: &Arrival) {
        let tick = self.robot.tick();
        if arrival.command.tick == tick
            && self.handed_over != Some(tick)
            && self.robot.flags() & flags::ODOMETRY_STALE == 0
        {
            self.handed_over = Some(tick);
            self.robot.command_came(arrival.command.command());
        }
    }

    /// Pose k, stamped `stamp_ns`, with what the plant knows of the interval before it.
    pub fn pose(&self, stamp_ns: u64) -> samples::Pose {
        let q = self.robot.pose();
        samples::Pose {
            tick: self.robot.tick(),
            stamp_ns,
            x: q.x,
            y: q.y,
            theta: q.theta,
            command_latency_ns: self.latency_ns,
            deadline_misses: self.hold.total_misses(),
            flags: self.interval_flags | self.robot.flags(),
            _pad: 0,
        }
    }

    /// Applies what arrived for the current tick (None: its deadline passed) over [k, k+1): the
    /// command; or, when it is late, the standby's command for the tick (`standby`, when the
    /// policy takes it and it came), the last one held, or the braking step; then moves to
    /// tick k+1. On a tick whose pose the robot did not trust ([`flags::ODOMETRY_STALE`]) no
    /// command is taken: the last one is held, then the robot brakes.
    pub fn apply(
        &mut self,
        arrival: Option<&Arrival>,
        standby: Option<&Arrival>,
        stamp_ns: u64,
    ) -> TickOutcome {
        let tick = self.robot.tick();
        let untrusted = self.robot.flags() & flags::ODOMETRY_STALE;
        let (arrival, standby) = match untrusted {
            0 => (arrival, standby),
            _ => (None, None),
        };
        let standby = standby.filter(|_| arrival.is_none() && self.takes_standby);
        let (applied, bits, late) = match (arrival, standby) {
            (None, None) if untrusted != 0 => {
                let (applied, bits) = self.hold.without_command();
                (applied, bits, untrusted)
            }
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
        self.robot.step(applied);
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

    /// What a robot was handed: (tick, "came" or "step", the command).
    type Handed = std::sync::Arc<std::sync::Mutex<Vec<(u64, &'static str, Command)>>>;

    /// A robot that records what it is handed, and when its odometry is stale.
    #[derive(Debug, Default)]
    struct Recorder {
        tick: u64,
        stale_at: Vec<u64>,
        handed: Handed,
    }

    impl Robot for Recorder {
        fn pose(&self) -> Pose {
            Pose::default()
        }
        fn tick(&self) -> u64 {
            self.tick
        }
        fn flags(&self) -> u32 {
            match self.stale_at.contains(&self.tick) {
                true => flags::ODOMETRY_STALE,
                false => 0,
            }
        }
        fn command_came(&mut self, command: Command) {
            self.handed
                .lock()
                .unwrap()
                .push((self.tick, "came", command));
        }
        fn step(&mut self, command: Command) {
            self.handed
                .lock()
                .unwrap()
                .push((self.tick, "step", command));
            self.tick += 1;
        }
    }

    #[test]
    fn a_real_robot_gets_its_command_when_it_comes_and_nothing_on_a_tick_it_cannot_see() {
        let handed = std::sync::Arc::default();
        let robot = Recorder {
            stale_at: vec![1],
            handed: std::sync::Arc::clone(&handed),
            ..Default::default()
        };
        let mut node = PlantNode::driving(Box::new(robot), &scenario(), 10);
        let go = arrival(0, 0.3, 0.1, 0);
        node.command_came(&go);
        node.command_came(&go);
        node.command_came(&arrival(5, 9.0, 9.0, 0));
        node.apply(Some(&go), None, 1);
        // Tick 1's odometry is stale: a command that came is neither handed over nor applied,
        // and the tick is not a deadline miss.
        let late_eyes = arrival(1, 0.5, 0.0, 0);
        assert_eq!(
            node.pose(2).flags & flags::ODOMETRY_STALE,
            flags::ODOMETRY_STALE
        );
        node.command_came(&late_eyes);
        let held = node.apply(Some(&late_eyes), None, 3).sample;
        assert_eq!((held.v, held.w), (0.3, 0.1));
        assert_eq!(held.flags, flags::ODOMETRY_STALE | flags::COMMAND_HELD);
        assert_eq!(node.deadline_misses(), 0);
        let c = |v, w| Command { v, w };
        assert_eq!(
            *handed.lock().unwrap(),
            [
                (0, "came", c(0.3, 0.1)),
                (0, "step", c(0.3, 0.1)),
                (1, "step", c(0.3, 0.1)),
            ]
        );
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
