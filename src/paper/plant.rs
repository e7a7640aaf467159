//! The robot simulator: unicycle pose integrated by Euler with process noise, eq (7) seen from
//! the pose, and the scheduled model changes ("replacing T by 1.5T in (7)": the robot moves
//! `period_scale` times as far per tick as commanded; the reference keeps its own timing).

use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::config::{Scenario, seconds_to_tick};
use crate::paper::reference::ReferenceGenerator;
use crate::paper::robot::{Command, Pose};
use crate::{paper::flags, paper::streams};

#[derive(Debug, Clone)]
pub struct Plant {
    pose: Pose,
    tick: u64,
    period: f64,
    /// (first tick, period scale), in tick order.
    changes: Vec<(u64, f64)>,
    noise: Normal<f64>,
    rng: ChaCha8Rng,
}

/// The pose the robot starts from: on the reference, so e_0 = 0 (docs/paper.md).
pub fn initial_pose(scenario: &Scenario) -> Pose {
    ReferenceGenerator::new(&scenario.reference, scenario.timing.period_s)
        .next_sample()
        .pose
}

impl Plant {
    /// Plant at tick 0 on the reference, drawing its noise from the `plant.noise` stream.
    pub fn new(scenario: &Scenario, seed: u64) -> Self {
        let period = scenario.timing.period_s;
        Plant {
            pose: initial_pose(scenario),
            tick: 0,
            period,
            changes: scenario
                .plant
                .model_changes
                .iter()
                .map(|c| (seconds_to_tick(c.at_s, period), c.period_scale))
                .collect(),
            noise: Normal::new(0.0, scenario.plant.noise_variance.sqrt())
                .expect("variance validated finite and >= 0"),
            rng: streams::stream(seed, streams::PLANT_NOISE),
        }
    }

    pub fn pose(&self) -> Pose {
        self.pose
    }

    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// The factor on T in force for the interval [k, k+1) of the current tick k (1 = nominal).
    pub fn period_scale(&self) -> f64 {
        self.changes
            .iter()
            .rev()
            .find(|(from, _)| *from <= self.tick)
            .map_or(1.0, |(_, scale)| *scale)
    }

    /// Applies u over [k, k+1): q_{k+1} = q_k + cT·[v cos θ, v sin θ, w] + ε, ε ~ N(0, R).
    pub fn step(&mut self, command: Command) {
        let scaled = self.period_scale() * self.period;
        let theta = self.pose.theta;
        let noise = [(); 3].map(|_| self.noise.sample(&mut self.rng));
        self.pose = Pose {
            x: self.pose.x + scaled * command.v * theta.cos() + noise[0],
            y: self.pose.y + scaled * command.v * theta.sin() + noise[1],
            theta: theta + scaled * command.w + noise[2],
        };
        self.tick += 1;
    }
}

/// The plant's rule for commands that miss their deadline: hold the last command, count the
/// misses, and after `max_consecutive_misses` in a row brake to a stop until commands come back.
#[derive(Debug, Clone)]
pub struct CommandHold {
    max_consecutive_misses: u32,
    consecutive_misses: u32,
    total_misses: u64,
    last: Command,
}

impl CommandHold {
    pub fn new(max_consecutive_misses: u32) -> Self {
        CommandHold {
            max_consecutive_misses,
            consecutive_misses: 0,
            total_misses: 0,
            last: Command::default(),
        }
    }

    /// The command to apply over the interval that is ending, given what arrived for it, and the
    /// flags to report on the next pose ([`flags::COMMAND_HELD`], [`flags::BRAKING`]).
    pub fn resolve(&mut self, arrived: Option<Command>) -> (Command, u32) {
        match arrived {
            Some(command) => {
                self.consecutive_misses = 0;
                self.last = command;
                (command, 0)
            }
            None => {
                self.total_misses += 1;
                self.without_command()
            }
        }
    }

    /// No command may be applied over the interval, though none missed its deadline (the
    /// tick's pose was not trusted): held or braked as after a miss, and counted in the same
    /// run of ticks without one, but not as a deadline miss.
    pub fn without_command(&mut self) -> (Command, u32) {
        self.consecutive_misses += 1;
        if self.consecutive_misses > self.max_consecutive_misses {
            (Command::default(), flags::COMMAND_HELD | flags::BRAKING)
        } else {
            (self.last, flags::COMMAND_HELD)
        }
    }

    /// The command's deadline passed and `substitute` (the standby's command for the tick) is
    /// applied instead: a miss, but the next miss holds `substitute` and starts a new count.
    pub fn substitute(&mut self, substitute: Command) -> Command {
        self.total_misses += 1;
        self.consecutive_misses = 0;
        self.last = substitute;
        substitute
    }

    pub fn total_misses(&self) -> u64 {
        self.total_misses
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn holds_then_brakes_then_recovers() {
        let mut hold = CommandHold::new(2);
        let go = Command { v: 1.0, w: 0.5 };
        assert_eq!(hold.resolve(Some(go)), (go, 0));
        assert_eq!(hold.resolve(None), (go, flags::COMMAND_HELD));
        assert_eq!(hold.resolve(None), (go, flags::COMMAND_HELD));
        let (braked, bits) = hold.resolve(None);
        assert_eq!(braked, Command::default());
        assert_eq!(bits, flags::COMMAND_HELD | flags::BRAKING);
        let back = Command { v: 0.2, w: 0.0 };
        assert_eq!(hold.resolve(Some(back)), (back, 0));
        assert_eq!(hold.total_misses(), 3);
    }

    #[test]
    fn ticks_without_a_trusted_pose_hold_and_brake_but_miss_no_deadline() {
        let mut hold = CommandHold::new(1);
        let go = Command { v: 1.0, w: 0.5 };
        hold.resolve(Some(go));
        assert_eq!(hold.without_command(), (go, flags::COMMAND_HELD));
        // A miss in the same run of ticks without a command brakes.
        assert_eq!(
            hold.resolve(None),
            (Command::default(), flags::COMMAND_HELD | flags::BRAKING)
        );
        assert_eq!(hold.total_misses(), 1);
    }

    #[test]
    fn a_substitute_counts_a_miss_and_is_what_a_later_miss_holds() {
        let mut hold = CommandHold::new(1);
        hold.resolve(Some(Command { v: 1.0, w: 0.5 }));
        assert_eq!(hold.resolve(None).1, flags::COMMAND_HELD);
        let standby = Command { v: 0.7, w: 0.1 };
        assert_eq!(hold.substitute(standby), standby);
        assert_eq!(hold.total_misses(), 2);
        // The count of misses in a row starts again: one hold, then braking.
        assert_eq!(hold.resolve(None), (standby, flags::COMMAND_HELD));
        assert_eq!(
            hold.resolve(None),
            (Command::default(), flags::COMMAND_HELD | flags::BRAKING)
        );
    }
}
