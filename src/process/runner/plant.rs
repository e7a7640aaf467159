//! The plant's runner: publishes pose k, waits for command k (until the next deadline in real
//! time, until it arrives in lockstep), has the [`PlantNode`] apply it and publishes what was
//! applied; announces the run's state at the start, every second and at the end.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::config::Role;
use crate::node::plant::PlantNode;
use crate::process::bus::{self, Publisher, Subscriber};
use crate::process::cli::{Failure, ProcessSetup};
use crate::process::clock::{TickClock, monotonic_ns};
use crate::process::pacing::{Pacing, await_command, receive_command};
use crate::process::runner::Timing;
use crate::process::spin::SpinMeter;
use crate::wire::samples::{self, RunPhase};

/// What the plant's command line chooses besides the common flags.
#[derive(Debug, Clone, Copy)]
pub struct PlantOptions {
    pub timing: Timing,
    /// Lockstep: keep within `bus::LOGGER_WINDOW` ticks of the logger's progress.
    pub paced_by_logger: bool,
    pub ticks: u64,
}

/// Waits until tick `tick` is within the window of the logger's progress (`logged` = ticks it has
/// taken in). False when the logger made no progress for `timeout`.
fn keep_within_logger_window(
    progress: &Subscriber<samples::LoggerProgress>,
    tick: u64,
    logged: &mut u64,
    timeout: Duration,
    stop: &AtomicBool,
) -> Result<bool, Failure> {
    let started = Instant::now();
    loop {
        while let Some(p) = progress.receive()? {
            *logged = (*logged).max(p.tick + 1);
        }
        if tick < *logged + bus::LOGGER_WINDOW || stop.load(Ordering::SeqCst) {
            return Ok(true);
        }
        if started.elapsed() > timeout {
            return Ok(false);
        }
        progress.wait(Duration::from_millis(50))?;
    }
}

/// The plant of a run, for `options.ticks` ticks or until a stop, a divergence or (lockstep) a
/// command that never comes.
pub fn run(setup: &ProcessSetup, options: PlantOptions, stop: &AtomicBool) -> Result<(), Failure> {
    let scenario = &setup.scenario;
    let period = scenario.timing.period_s;
    let node = bus::node(&setup.run, Role::Plant.as_str())?;
    let poses = Publisher::open(&node, &bus::POSE)?;
    let states = Publisher::open(&node, &bus::RUN_STATE)?;
    let applied_commands = Publisher::open(&node, &bus::APPLIED)?;
    let commands = Subscriber::open(&node, &bus::COMMAND)?;
    let command_wake = bus::waitset()?;
    let _command_guard = commands.attach_to(&command_wake)?;
    let mut logger_progress = if options.paced_by_logger {
        Some(Subscriber::open(&node, &bus::LOGGER_PROGRESS)?)
    } else {
        None
    };
    let mut logged = 0u64;
    let mut plant = PlantNode::new(scenario, setup.seed, options.ticks);
    // `realtime.late_command = "standby"`: the standby's commands, taken on a late tick.
    let standby_commands = match plant.takes_standby() && options.timing == Timing::Realtime {
        true => Some(Subscriber::open_polled(&node, &bus::STANDBY_COMMAND)?),
        false => None,
    };
    let lockstep_timeout = Duration::from_secs_f64(scenario.realtime.lockstep_timeout_s);
    let ticks_per_second = (1.0 / period).round().max(1.0) as u64;
    setup.announce_ready(Role::Plant.as_str());

    let mut clock = TickClock::starting_now(Duration::from_secs_f64(period));
    if setup.realtime {
        let spin = u64::from(scenario.realtime.deadline_spin_us);
        clock = clock.spinning(Duration::from_micros(spin));
    }
    // `wait = "spin"`: poll for the command right after each pose, for the window.
    let mut spin = setup
        .realtime
        .then(|| scenario.realtime.plant.spin_window())
        .flatten()
        .map(SpinMeter::new);
    let (mut outcome, mut last_tick) = (RunPhase::Finished, 0);
    states.send(plant.run_state(0, RunPhase::Running, monotonic_ns()))?;
    while plant.tick() < plant.ticks_planned() {
        let tick = plant.tick();
        if stop.load(Ordering::SeqCst) {
            outcome = RunPhase::Interrupted;
            break;
        }
        if let Some(progress) = &logger_progress
            && !keep_within_logger_window(progress, tick, &mut logged, lockstep_timeout, stop)?
        {
            eprintln!(
                "plant: no progress from the logger for {lockstep_timeout:?}; no longer waiting for it"
            );
            logger_progress = None;
        }
        let pose = plant.pose(monotonic_ns());
        poses.send(pose)?;
        last_tick = tick;
        if tick.is_multiple_of(ticks_per_second) && tick > 0 {
            states.send(plant.run_state(tick, RunPhase::Running, monotonic_ns()))?;
        }
        let pacing = match options.timing {
            Timing::Lockstep => Pacing::Arrival {
                timeout: lockstep_timeout,
            },
            Timing::Realtime => Pacing::Deadline {
                clock: &clock,
                next_tick: tick + 1,
            },
        };
        let arrival = await_command(
            &commands,
            &command_wake,
            tick,
            pose.stamp_ns,
            pacing,
            spin.as_mut(),
            stop,
        )?;
        if options.timing == Timing::Lockstep && arrival.is_none() {
            outcome = if stop.load(Ordering::SeqCst) {
                RunPhase::Interrupted
            } else {
                RunPhase::Failed
            };
            break;
        }
        // The standby's answer is drained every tick, so that an old one is never taken.
        let standby = match &standby_commands {
            Some(commands) => receive_command(commands, tick, pose.stamp_ns)?,
            None => None,
        };
        let applied = plant.apply(arrival.as_ref(), standby.as_ref(), monotonic_ns());
        applied_commands.send_quietly(applied.sample)?;
        if applied.diverged {
            outcome = RunPhase::Diverged;
            break;
        }
    }
    states.send(plant.run_state(last_tick, outcome, monotonic_ns()))?;
    if let Some(meter) = &spin {
        meter.print_report();
    }
    match outcome {
        RunPhase::Failed => Err(Failure::runtime(format!(
            "no command for tick {last_tick} within {} s (lockstep): is the controller running for run `{}`?",
            scenario.realtime.lockstep_timeout_s, setup.run
        ))),
        _ => Ok(()),
    }
}
