//! The plant's runner: loops over its [`tick`] (pose k out, command k awaited until the next
//! deadline in real time or until it arrives in lockstep, the [`PlantNode`] applies it, applied
//! out); announces the run's state at the start, every second and at the end. In lockstep it
//! may keep within the logger's progress.

pub mod tick;

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::prelude::{Node, ipc};

use crate::config::Role;
use crate::node::plant::PlantNode;
use crate::process::bus::{self, BusError, Subscriber};
use crate::process::cli::{Failure, ProcessSetup};
use crate::process::clock::TickClock;
use crate::process::runner::{Cadence, Skeleton};
use crate::process::wait::Events;
use crate::wire::samples::{self, RunPhase};

use tick::{PlantPorts, PlantTick, TickPace, end_of_unanswered};

/// What the plant's command line chooses besides the common flags.
#[derive(Debug, Clone, Copy)]
pub struct PlantOptions {
    pub cadence: Cadence,
    /// Lockstep: keep within `bus::LOGGER_WINDOW` ticks of the logger's progress.
    pub paced_by_logger: bool,
    pub ticks: u64,
}

/// The logger's progress, which a lockstep plant keeps within `bus::LOGGER_WINDOW` ticks of.
struct LoggerWindow {
    progress: Subscriber<samples::LoggerProgress>,
    /// Ticks the logger has taken in.
    logged: u64,
}

/// Whether tick `tick` may go out when the logger has taken in `logged` ticks.
fn within_logger_window(tick: u64, logged: u64) -> bool {
    tick < logged + bus::LOGGER_WINDOW
}

impl LoggerWindow {
    fn open(node: &Node<ipc::Service>) -> Result<Self, BusError> {
        Ok(LoggerWindow {
            progress: Subscriber::open(node, &bus::LOGGER_PROGRESS)?,
            logged: 0,
        })
    }

    /// Waits until tick `tick` is within the window of the logger's progress. False when the
    /// logger made no progress for `timeout`.
    fn keep_within(
        &mut self,
        tick: u64,
        timeout: Duration,
        stop: &AtomicBool,
    ) -> Result<bool, BusError> {
        let started = Instant::now();
        loop {
            while let Some(p) = self.progress.receive()? {
                self.logged = self.logged.max(p.tick + 1);
            }
            if within_logger_window(tick, self.logged) || stop.load(Ordering::SeqCst) {
                return Ok(true);
            }
            if started.elapsed() > timeout {
                return Ok(false);
            }
            self.progress.wait(Duration::from_millis(50))?;
        }
    }
}

/// The plant of a run, for `options.ticks` ticks or until a stop, a divergence or (lockstep) a
/// command that never comes.
pub fn run(setup: &ProcessSetup, options: PlantOptions, stop: &AtomicBool) -> Result<(), Failure> {
    let skeleton = Skeleton::open(setup, Role::Plant)?;
    let scenario = skeleton.scenario();
    let plant = plant_node(setup, options, stop)?;
    let standby = plant.takes_standby() && options.cadence == Cadence::Realtime;
    let ports = PlantPorts::open(skeleton.node(), standby)?;
    let waitset = bus::waitset()?;
    let events = Events::attach(&waitset, &[&ports.commands])?;
    let logger = match options.paced_by_logger {
        true => Some(LoggerWindow::open(skeleton.node())?),
        false => None,
    };
    let lockstep_timeout = Duration::from_secs_f64(scenario.realtime.lockstep_timeout_s);
    let period = scenario.timing.period_s;
    let ticks_per_second = (1.0 / period).round().max(1.0) as u64;
    skeleton.announce_ready();

    let pace = TickPace {
        cadence: options.cadence,
        clock: TickClock::starting_now(Duration::from_secs_f64(period)),
        answer_timeout: lockstep_timeout,
    };
    // `wait = "spin"`: poll for the command right after each pose, for the window.
    let waiter = skeleton
        .waiter()
        .spinning_to_deadlines(skeleton.deadline_spin());
    let mut tick =
        PlantTick::new(plant, &ports, &events, waiter, pace).announcing_every(ticks_per_second);
    ports.announce(&tick.plant, 0, RunPhase::Running)?;
    let (outcome, last_tick) = drive(&mut tick, options.cadence, logger, lockstep_timeout, stop)?;
    ports.announce(&tick.plant, last_tick, outcome)?;
    tick.waiter().print_report();
    if let Some(report) = tick.plant.robot_report() {
        eprintln!("plant: {report}");
    }
    match outcome {
        RunPhase::Failed => Err(Failure::runtime(format!(
            "no command for tick {last_tick} within {} s (lockstep): is the controller running for run `{}`?",
            scenario.realtime.lockstep_timeout_s, setup.run
        ))),
        _ => Ok(()),
    }
}

/// The plant's node: driving the simulated robot, or (`[ros2.robot]`) a ROS 2 robot once it
/// is there.
fn plant_node(
    setup: &ProcessSetup,
    options: PlantOptions,
    stop: &AtomicBool,
) -> Result<PlantNode, Failure> {
    let scenario = &setup.scenario;
    let Some(robot) = &scenario.ros2.robot else {
        return Ok(PlantNode::new(scenario, setup.seed, options.ticks));
    };
    if options.cadence == Cadence::Lockstep {
        return Err(Failure::bad_input(
            "[ros2.robot]: a ROS 2 robot moves in real time; run it without --lockstep".to_string(),
        ));
    }
    ros2_robot(setup, robot, options.ticks, stop)
}

#[cfg(feature = "ros2")]
fn ros2_robot(
    setup: &ProcessSetup,
    robot: &crate::config::ros2::Ros2Robot,
    ticks: u64,
    stop: &AtomicBool,
) -> Result<PlantNode, Failure> {
    let robot = crate::process::ros2::robot::Ros2Robot::connect(robot, &setup.run, stop)?;
    Ok(PlantNode::driving(Box::new(robot), &setup.scenario, ticks))
}

#[cfg(not(feature = "ros2"))]
fn ros2_robot(
    _setup: &ProcessSetup,
    _robot: &crate::config::ros2::Ros2Robot,
    _ticks: u64,
    _stop: &AtomicBool,
) -> Result<PlantNode, Failure> {
    Err(Failure::bad_input(
        "[ros2.robot]: this plant was built without the `ros2` feature (cargo build --release --features ros2)".to_string(),
    ))
}

/// The plant's ticks until the last, a stop, a divergence or (lockstep) a command that never
/// comes; returns how the run ended and its last tick.
fn drive(
    tick: &mut PlantTick<'_, '_>,
    cadence: Cadence,
    mut logger: Option<LoggerWindow>,
    lockstep_timeout: Duration,
    stop: &AtomicBool,
) -> Result<(RunPhase, u64), Failure> {
    let mut last_tick = 0;
    while tick.plant.tick() < tick.plant.ticks_planned() {
        if stop.load(Ordering::SeqCst) {
            return Ok((RunPhase::Interrupted, last_tick));
        }
        if let Some(window) = &mut logger
            && !window.keep_within(tick.plant.tick(), lockstep_timeout, stop)?
        {
            eprintln!(
                "plant: no progress from the logger for {lockstep_timeout:?}; no longer waiting for it"
            );
            logger = None;
        }
        let pose = tick.send_pose()?;
        last_tick = pose.tick;
        let arrival = tick.await_command(&pose, stop)?;
        if arrival.is_none()
            && let Some(end) = end_of_unanswered(cadence, stop.load(Ordering::SeqCst))
        {
            return Ok((end, last_tick));
        }
        if tick.apply(&pose, arrival.as_ref())?.diverged {
            return Ok((RunPhase::Diverged, last_tick));
        }
    }
    Ok((RunPhase::Finished, last_tick))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lockstep_plant_keeps_within_the_window_of_the_loggers_progress() {
        let window = bus::LOGGER_WINDOW;
        assert!(window > 0);
        // Nothing logged yet: the first `window` ticks may go.
        assert!(within_logger_window(0, 0));
        assert!(within_logger_window(window - 1, 0));
        assert!(!within_logger_window(window, 0));
        // The logger has taken in ticks 0..=99: up to tick 99 + window.
        assert!(within_logger_window(99 + window, 100));
        assert!(!within_logger_window(100 + window, 100));
    }
}
