//! `plant`: the simulated robot of a run. Paces the ticks (real time on absolute deadlines, or
//! lockstep on the commands), applies the latest command, integrates, publishes the pose.

use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::Duration;

use clap::Parser;
use neuroadaptive::config::{MAX_TICKS, run_ticks};
use neuroadaptive::paper::plant::{CommandHold, Plant};
use neuroadaptive::process::bus::{self, Publisher, Subscriber};
use neuroadaptive::process::cli::{Failure, ProcessArgs, exit_with, stop_flag};
use neuroadaptive::process::clock::{TickClock, monotonic_ns};
use neuroadaptive::process::pacing::{Pacing, await_command, resolve_applied};
use neuroadaptive::process::spin::SpinMeter;
use neuroadaptive::wire::samples::{
    self, RUN_DIVERGED, RUN_FAILED, RUN_FINISHED, RUN_INTERRUPTED, RUN_RUNNING,
};
use neuroadaptive::{paper::flags, run::sim};

/// Simulated unicycle: publishes pose k on tick k, applies command k over [k, k+1).
#[derive(Parser, Debug)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
    /// Wait for command k instead of the clock (as fast as the loop goes, deterministic).
    #[arg(long)]
    lockstep: bool,
    /// Lockstep: keep within `bus::LOGGER_WINDOW` ticks of the logger's progress, so that its
    /// buffers never overflow (the supervisor sets this; a plant started by hand need not).
    #[arg(long, requires = "lockstep")]
    paced_by_logger: bool,
    /// Run length in seconds (default: the scenario's timing.duration_s).
    #[arg(long)]
    duration: Option<f64>,
}

/// Waits until tick `tick` is within the window of the logger's progress (`logged` = ticks it has
/// taken in). False when the logger made no progress for `timeout`.
fn keep_within_logger_window(
    progress: &Subscriber<samples::LoggerProgress>,
    tick: u64,
    logged: &mut u64,
    timeout: Duration,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<bool, Failure> {
    let started = std::time::Instant::now();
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

fn run(args: Args) -> Result<(), Failure> {
    let setup = args.process.setup()?;
    let scenario = &setup.scenario;
    let period = scenario.timing.period_s;
    let ticks = match args.duration {
        Some(d) => run_ticks(d, period).ok_or_else(|| {
            Failure::bad_input(format!(
                "--duration {d}: must be at least one period ({period} s) and at most {MAX_TICKS} periods"
            ))
        })?,
        None => scenario.ticks(),
    };
    let stop = stop_flag()?;
    let node = bus::node(&setup.run, "plant")?;
    let poses = Publisher::open(&node, &bus::POSE)?;
    let states = Publisher::open(&node, &bus::RUN_STATE)?;
    let applied_commands = Publisher::open(&node, &bus::APPLIED)?;
    let commands = Subscriber::open(&node, &bus::COMMAND)?;
    let mut logger_progress = if args.paced_by_logger {
        Some(Subscriber::open(&node, &bus::LOGGER_PROGRESS)?)
    } else {
        None
    };
    let mut logged = 0u64;
    let mut plant = Plant::new(scenario, setup.seed);
    let mut hold = CommandHold::new(scenario.realtime.max_consecutive_misses);
    let lockstep_timeout = Duration::from_secs_f64(scenario.realtime.lockstep_timeout_s);
    let ticks_per_second = (1.0 / period).round().max(1.0) as u64;
    let publish_state = |last_tick: u64, misses: u64, state: u32| {
        states.send(samples::RunState {
            stamp_ns: monotonic_ns(),
            last_tick,
            ticks_planned: ticks,
            deadline_misses: misses,
            state,
            _pad: 0,
        })
    };
    setup.announce_ready("plant");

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
    let (mut interval_flags, mut latency_ns, mut outcome, mut last_tick) = (0, 0, RUN_FINISHED, 0);
    publish_state(0, 0, RUN_RUNNING)?;
    for tick in 0..ticks {
        if stop.load(Ordering::SeqCst) {
            outcome = RUN_INTERRUPTED;
            break;
        }
        if let Some(progress) = &logger_progress
            && !keep_within_logger_window(progress, tick, &mut logged, lockstep_timeout, &stop)?
        {
            eprintln!(
                "plant: no progress from the logger for {lockstep_timeout:?}; no longer waiting for it"
            );
            logger_progress = None;
        }
        let q = plant.pose();
        let pose = samples::Pose {
            tick,
            stamp_ns: monotonic_ns(),
            x: q.x,
            y: q.y,
            theta: q.theta,
            command_latency_ns: latency_ns,
            deadline_misses: hold.total_misses(),
            flags: interval_flags | sim::plant_flags(&plant),
            _pad: 0,
        };
        poses.send(pose)?;
        last_tick = tick;
        if tick % ticks_per_second == 0 && tick > 0 {
            publish_state(tick, hold.total_misses(), RUN_RUNNING)?;
        }
        let pacing = if args.lockstep {
            Pacing::Arrival {
                timeout: lockstep_timeout,
            }
        } else {
            Pacing::Deadline {
                clock: &clock,
                next_tick: tick + 1,
            }
        };
        let arrival = await_command(&commands, tick, pose.stamp_ns, pacing, spin.as_mut(), &stop)?;
        if args.lockstep && arrival.is_none() {
            outcome = if stop.load(Ordering::SeqCst) {
                RUN_INTERRUPTED
            } else {
                RUN_FAILED
            };
            break;
        }
        let (applied, bits, applied_sample) = resolve_applied(&mut hold, tick, arrival.as_ref());
        applied_commands.send_quietly(applied_sample)?;
        if arrival
            .as_ref()
            .is_some_and(|a| a.command.flags & flags::DIVERGED != 0)
        {
            outcome = RUN_DIVERGED;
            break;
        }
        interval_flags = bits;
        latency_ns = arrival.map_or(0, |a| a.round_trip_ns);
        plant.step(applied);
    }
    publish_state(last_tick, hold.total_misses(), outcome)?;
    if let Some(meter) = &spin {
        meter.print_report();
    }
    match outcome {
        RUN_FAILED => Err(Failure::runtime(format!(
            "no command for tick {last_tick} within {} s (lockstep): is the controller running for run `{}`?",
            scenario.realtime.lockstep_timeout_s, setup.run
        ))),
        _ => Ok(()),
    }
}

fn main() -> ExitCode {
    exit_with("plant", run(Args::parse()))
}
