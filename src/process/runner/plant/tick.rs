//! One tick of the plant, in its order of sends: pose k out (and the run's state every second),
//! command k awaited, the standby's drained, the [`PlantNode`] applies what it has, applied out.
//! The plant's runner loops over it; so does the latency harness, which plays the plant.

use std::sync::atomic::AtomicBool;
use std::time::Duration;

use iceoryx2::prelude::{Node, ipc};

use crate::node::plant::{Arrival, PlantNode, TickOutcome};
use crate::process::bus::{self, BusError, Publisher, Subscriber};
use crate::process::clock::{TickClock, monotonic_ns};
use crate::process::runner::Cadence;
use crate::process::wait::{Events, Until, Waiter};
use crate::wire::samples::{self, RunPhase};

/// What the plant publishes, and the commands it takes.
pub struct PlantPorts {
    pub poses: Publisher<samples::Pose>,
    pub states: Publisher<samples::RunState>,
    pub applied: Publisher<samples::Applied>,
    /// Woken: attach it to the plant's [`Events`].
    pub commands: Subscriber<samples::Command>,
    /// `realtime.late_command = "standby"`: the standby's commands, taken on a late tick.
    standby: Option<Subscriber<samples::Command>>,
}

impl PlantPorts {
    /// The plant's ports on `node`; with `standby`, the standby's commands too (polled).
    pub fn open(node: &Node<ipc::Service>, standby: bool) -> Result<Self, BusError> {
        Ok(PlantPorts {
            poses: Publisher::open(node, &bus::POSE)?,
            states: Publisher::open(node, &bus::RUN_STATE)?,
            applied: Publisher::open(node, &bus::APPLIED)?,
            commands: Subscriber::open(node, &bus::COMMAND)?,
            standby: match standby {
                true => Some(Subscriber::open_polled(node, &bus::STANDBY_COMMAND)?),
                false => None,
            },
        })
    }

    /// Announces the run's state: `phase` as of tick `last_tick`.
    pub fn announce(
        &self,
        plant: &PlantNode,
        last_tick: u64,
        phase: RunPhase,
    ) -> Result<(), BusError> {
        self.states
            .send(plant.run_state(last_tick, phase, monotonic_ns()))
    }
}

/// How the plant's ticks keep time.
#[derive(Debug, Clone, Copy)]
pub struct TickPace {
    pub cadence: Cadence,
    /// Real time: the ticks' deadlines.
    pub clock: TickClock,
    /// Lockstep: how long a tick waits for its command.
    pub answer_timeout: Duration,
}

impl TickPace {
    /// Until when tick `tick` waits for its command: the next tick's deadline in real time.
    pub fn until(&self, tick: u64) -> Until {
        match self.cadence {
            Cadence::Realtime => Until::Deadline(self.clock.deadline_ns(tick + 1)),
            Cadence::Lockstep => Until::Answered {
                timeout: self.answer_timeout,
            },
        }
    }
}

/// How a run ends on a tick whose command did not come (`stopped`: a stop was requested): in
/// lockstep the run cannot go on without it; in real time the plant applies what it has.
pub fn end_of_unanswered(cadence: Cadence, stopped: bool) -> Option<RunPhase> {
    match (cadence, stopped) {
        (Cadence::Realtime, _) => None,
        (Cadence::Lockstep, true) => Some(RunPhase::Interrupted),
        (Cadence::Lockstep, false) => Some(RunPhase::Failed),
    }
}

/// Command `tick` if it is among the commands received now (older ones are drained).
pub fn receive_command(
    commands: &Subscriber<samples::Command>,
    tick: u64,
    pose_stamp_ns: u64,
) -> Result<Option<Arrival>, BusError> {
    let mut arrival = None;
    while let Some(command) = commands.receive()? {
        if command.tick == tick && arrival.is_none() {
            arrival = Some(Arrival {
                command,
                round_trip_ns: monotonic_ns().saturating_sub(pose_stamp_ns),
            });
        }
    }
    Ok(arrival)
}

/// The plant's tick over its ports.
pub struct PlantTick<'a, 'e> {
    pub plant: PlantNode,
    ports: &'a PlantPorts,
    events: &'a Events<'e, 'e>,
    waiter: Waiter,
    pace: TickPace,
    /// Announce the run's state (running) every this many ticks.
    announce_every: Option<u64>,
}

impl<'a, 'e> PlantTick<'a, 'e> {
    /// `events` has the ports' commands attached.
    pub fn new(
        plant: PlantNode,
        ports: &'a PlantPorts,
        events: &'a Events<'e, 'e>,
        waiter: Waiter,
        pace: TickPace,
    ) -> Self {
        PlantTick {
            plant,
            ports,
            events,
            waiter,
            pace,
            announce_every: None,
        }
    }

    /// The same, announcing that the run goes on every `ticks` ticks.
    pub fn announcing_every(self, ticks: u64) -> Self {
        PlantTick {
            announce_every: Some(ticks),
            ..self
        }
    }

    pub fn waiter(&self) -> &Waiter {
        &self.waiter
    }

    /// Sends the pose of the tick (and, when it is time, the run's state); returns it.
    pub fn send_pose(&mut self) -> Result<samples::Pose, BusError> {
        self.plant.measure();
        let pose = self.plant.pose(monotonic_ns());
        self.ports.poses.send(pose)?;
        let tick = pose.tick;
        if let Some(every) = self.announce_every
            && tick.is_multiple_of(every)
            && tick > 0
        {
            self.ports.announce(&self.plant, tick, RunPhase::Running)?;
        }
        Ok(pose)
    }

    /// Waits for the command of `pose`'s tick (see [`Waiter::await_answer`]); the robot is
    /// handed it the moment it comes.
    pub fn await_command(
        &mut self,
        pose: &samples::Pose,
        stop: &AtomicBool,
    ) -> Result<Option<Arrival>, BusError> {
        let (commands, tick, plant) = (&self.ports.commands, pose.tick, &mut self.plant);
        self.waiter.await_answer(
            self.events,
            self.pace.until(tick),
            pose.stamp_ns,
            stop,
            || {
                let arrival = receive_command(commands, tick, pose.stamp_ns)?;
                if let Some(arrival) = &arrival {
                    plant.command_came(arrival);
                }
                Ok(arrival)
            },
        )
    }

    /// Applies the command that came (or the standby's, or what the plant holds) and sends what
    /// was applied.
    pub fn apply(
        &mut self,
        pose: &samples::Pose,
        arrival: Option<&Arrival>,
    ) -> Result<TickOutcome, BusError> {
        // The standby's answer is drained every tick, so that an old one is never taken.
        let standby = match &self.ports.standby {
            Some(commands) => receive_command(commands, pose.tick, pose.stamp_ns)?,
            None => None,
        };
        let applied = self.plant.apply(arrival, standby.as_ref(), monotonic_ns());
        self.ports.applied.send_quietly(applied.sample)?;
        Ok(applied)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_unanswered_lockstep_tick_ends_the_run_and_a_realtime_one_does_not() {
        assert_eq!(
            end_of_unanswered(Cadence::Lockstep, false),
            Some(RunPhase::Failed)
        );
        assert_eq!(
            end_of_unanswered(Cadence::Lockstep, true),
            Some(RunPhase::Interrupted)
        );
        assert_eq!(end_of_unanswered(Cadence::Realtime, false), None);
        assert_eq!(end_of_unanswered(Cadence::Realtime, true), None);
    }

    #[test]
    fn a_realtime_tick_waits_to_the_next_deadline_and_a_lockstep_one_for_its_answer() {
        let clock = TickClock::starting_now(Duration::from_millis(10));
        let pace = |cadence| TickPace {
            cadence,
            clock,
            answer_timeout: Duration::from_secs(5),
        };
        assert_eq!(
            pace(Cadence::Realtime).until(3),
            Until::Deadline(clock.deadline_ns(0) + 40_000_000)
        );
        assert_eq!(
            pace(Cadence::Lockstep).until(3),
            Until::Answered {
                timeout: Duration::from_secs(5)
            }
        );
    }
}
