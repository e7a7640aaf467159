//! `controller`: the adaptive (or nominal) controller of a run. Woken by a WaitSet when a pose or
//! reference arrives, pairs them by tick, steps the library's controller, publishes the command,
//! then does the step's deferred work (the EKF's pass over P) and publishes a status sample.

use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::Duration;

use clap::Parser;
use neuroadaptive::paper::control::{ControlOutput, Controller, Decision, TickInput};
use neuroadaptive::process::bus::{
    self, CheckpointPublisher, CheckpointSubscriber, Publisher, Subscriber,
};
use neuroadaptive::process::cli::{Failure, ProcessArgs, exit_with, stop_flag};
use neuroadaptive::process::clock::{monotonic_ns, sleep_until_ns};
use neuroadaptive::process::pairing::TickPairer;
use neuroadaptive::process::spin::SpinMeter;
use neuroadaptive::wire::samples::{self, RUN_RUNNING};
use neuroadaptive::{paper::flags, run::summary};

/// Tracking controller of a run: pose + reference in, command out, one tick at a time.
#[derive(Parser, Debug)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
    /// Answer every pose at once with the reference's own velocities, skipping the controller's
    /// work: what iceoryx2 and the wake-up path alone cost (for the latency harness).
    #[arg(long)]
    echo: bool,
    /// Resume from the latest estimator checkpoint of the run (a restart mid-run).
    #[arg(long)]
    resume: bool,
    /// The wall-clock period of the poses in ms, when it is not the scenario's T (the latency
    /// harness's --period-ms): where a spinning controller expects the next pose.
    #[arg(long, value_name = "MS")]
    wall_period_ms: Option<f64>,
}

/// How long a resuming controller waits for the checkpoint.
const CHECKPOINT_WAIT: Duration = Duration::from_secs(2);

/// Restores the latest checkpoint of the run (which the supervisor hands over once this process
/// is ready); returns the tick it was taken at.
fn resume(
    checkpoints: &CheckpointSubscriber,
    controller: &mut Controller,
) -> Result<Option<u64>, Failure> {
    let mut state = Vec::with_capacity(controller.checkpoint_len());
    let started = std::time::Instant::now();
    while started.elapsed() < CHECKPOINT_WAIT {
        if let Some(header) = checkpoints.latest(&mut state)? {
            let last = neuroadaptive::paper::robot::Command {
                v: header.v,
                w: header.w,
            };
            controller
                .restore_checkpoint(&state, header.tick, last)
                .map_err(|e| {
                    Failure::runtime(format!("checkpoint of tick {}: {e}", header.tick))
                })?;
            eprintln!(
                "controller: resumed from the checkpoint of tick {}",
                header.tick
            );
            return Ok(Some(header.tick));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    eprintln!(
        "controller: no checkpoint within {CHECKPOINT_WAIT:?}; starting from the initial weights"
    );
    Ok(None)
}

/// The `--echo` reply: the reference velocities, no estimator.
fn echo_decision(reference: &samples::Reference) -> Decision {
    Decision {
        e: nalgebra::Vector3::zeros(),
        command: neuroadaptive::paper::robot::Command {
            v: reference.v,
            w: reference.w,
        },
        flags: 0,
    }
}

/// The `--echo` report: no estimator, so no figures of one.
fn echo_output(Decision { e, command, flags }: Decision) -> ControlOutput {
    ControlOutput {
        e,
        command,
        p_mean_diag: f64::NAN,
        weight_min: f64::NAN,
        weight_max: f64::NAN,
        tracked_weights: [f64::NAN; 3],
        t_hat_over_t: [f64::NAN; 2],
        flags,
    }
}

fn run(args: Args) -> Result<(), Failure> {
    let setup = args.process.setup()?;
    let scenario = &setup.scenario;
    let stop = stop_flag()?;
    let node = bus::node(&setup.run, "controller")?;
    let commands = Publisher::open(&node, &bus::COMMAND).map_err(|e| {
        Failure::runtime(format!(
            "run `{}` already has a controller (only one may command the plant): {e}",
            setup.run
        ))
    })?;
    let statuses = Publisher::open(&node, &bus::STATUS)?;
    let poses = Subscriber::open(&node, &bus::POSE)?;
    let references = Subscriber::open(&node, &bus::REFERENCE)?;
    let states = Subscriber::open(&node, &bus::RUN_STATE)?;
    // What the plant applied over each interval (sent before the next pose, waking nobody):
    // the estimator learns from a tick only when it is the command sent (see `TickInput`).
    let applied = Subscriber::open(&node, &bus::APPLIED)?;
    let mut latest_applied: Option<samples::Applied> = None;
    let waitset = bus::waitset()?;
    let _pose_guard = poses.attach_to(&waitset)?;
    let _reference_guard = references.attach_to(&waitset)?;
    let _state_guard = states.attach_to(&waitset)?;

    let mut controller = Controller::new(scenario, setup.seed);
    let checkpoint_source = if args.resume {
        Some(CheckpointSubscriber::open(&node)?)
    } else {
        None
    };
    setup.announce_ready("controller");
    let resumed_at = match &checkpoint_source {
        Some(source) => resume(source, &mut controller)?,
        None => None,
    };
    drop(checkpoint_source);
    let mut pairer = TickPairer::after(resumed_at);
    let checkpoint_len = controller.checkpoint_len();
    let checkpoints = if checkpoint_len > 0 && !args.echo {
        Some(CheckpointPublisher::open(&node, checkpoint_len)?)
    } else {
        None
    };
    let mut checkpoint = vec![0.0; checkpoint_len];
    let checkpoint_every = scenario.supervision.checkpoint_every_ticks;
    let mut rejected = 0u64;
    // `wait = "spin"`: the next pose is due a period after the last one; poll for it from the
    // window before that, on a timer, instead of waking on its event.
    let mut spin = setup
        .realtime
        .then(|| scenario.realtime.controller.spin_window())
        .flatten()
        .map(SpinMeter::new);
    let wall_period_s = match args.wall_period_ms {
        Some(ms) if ms.is_finite() && ms > 0.0 => ms / 1e3,
        Some(ms) => {
            return Err(Failure::bad_input(format!(
                "--wall-period-ms {ms}: must be a number > 0"
            )));
        }
        None => scenario.timing.period_s,
    };
    let period_ns = (wall_period_s * 1e9) as u64;
    // A window is less than half a period: the poll never reaches back to the last pose.
    if let Some(meter) = &mut spin {
        *meter = SpinMeter::new(
            meter
                .window()
                .min(Duration::from_nanos((period_ns / 2).saturating_sub(1))),
        );
    }
    let mut next_pose_due_ns: Option<u64> = None;
    while !stop.load(Ordering::SeqCst) {
        let spun = match (spin.as_mut(), next_pose_due_ns.take()) {
            (Some(meter), Some(due)) => {
                let mut warm_up = || {
                    if !args.echo {
                        controller.warm_up();
                    }
                };
                spin_for_pose(meter, due, &poses, &mut warm_up, &stop)?
            }
            _ => None,
        };
        if spun.is_none() {
            // Wakes on any of the three listeners (or after 100 ms, to see a stop request).
            bus::wait_for_wakeup(&waitset, Duration::from_millis(100))?;
            drain_wakeups(&poses, &references, &states)?;
        }
        let now = monotonic_ns();
        if let Some(pose) = spun {
            rejected += u64::from(pairer.offer_pose(pose, now).is_err());
        }
        while let Some(reference) = references.receive()? {
            rejected += u64::from(pairer.offer_reference(reference, now).is_err());
        }
        while let Some(pose) = poses.receive()? {
            rejected += u64::from(pairer.offer_pose(pose, now).is_err());
        }
        // After the poses: the plant sent Applied of tick k−1 before pose k.
        while let Some(sample) = applied.receive()? {
            if latest_applied.is_none_or(|latest| sample.tick > latest.tick) {
                latest_applied = Some(sample);
            }
        }
        while let Some((pose, reference)) = pairer.take_pair() {
            next_pose_due_ns = Some(pose.stamp_ns + period_ns);
            let started = monotonic_ns();
            let decision = if args.echo {
                echo_decision(&reference)
            } else {
                controller.decide(&TickInput {
                    tick: pose.tick,
                    pose: pose.pose(),
                    reference: reference.sample(),
                    applied_before: latest_applied
                        .filter(|a| a.tick.checked_add(1) == Some(pose.tick))
                        .map(|a| a.command()),
                })
            };
            // A non-finite pose or reference: the step held the last command.
            rejected += u64::from(decision.flags & flags::INPUT_REJECTED != 0);
            let e = [decision.e.x, decision.e.y, decision.e.z];
            let tick_flags = decision.flags
                | if summary::diverged(&e, &scenario.evaluation) {
                    flags::DIVERGED
                } else {
                    0
                };
            let sent = monotonic_ns();
            let command = samples::Command {
                tick: pose.tick,
                stamp_ns: sent,
                v: decision.command.v,
                w: decision.command.w,
                flags: tick_flags,
                _pad: 0,
            };
            commands.send(command)?;
            // The estimator's figures for the status, read after the command is out.
            let out = if args.echo {
                echo_output(decision)
            } else {
                controller.report(decision)
            };
            // The status goes out after the deferred work: whoever it wakes then does not
            // compete with the plant (woken by the command) or with that work for a CPU.
            let deferred_ns = if args.echo {
                0
            } else {
                let deferred_start = monotonic_ns();
                controller.finish_tick();
                monotonic_ns() - deferred_start
            };
            statuses.send(samples::Status {
                tick: pose.tick,
                stamp_ns: monotonic_ns(),
                pose_stamp_ns: pose.stamp_ns,
                e,
                v: out.command.v,
                w: out.command.w,
                p_mean_diag: out.p_mean_diag,
                weight_min: out.weight_min,
                weight_max: out.weight_max,
                tracked_weights: out.tracked_weights,
                t_hat_over_t: out.t_hat_over_t,
                compute_ns: sent - started,
                deferred_ns,
                rejected_inputs: rejected,
                flags: tick_flags,
                _pad: 0,
            })?;
            if let Some(publisher) = checkpoints
                .as_ref()
                .filter(|_| pose.tick % checkpoint_every == 0)
            {
                controller.write_checkpoint(&mut checkpoint);
                let header = samples::CheckpointHeader {
                    tick: pose.tick,
                    stamp_ns: monotonic_ns(),
                    v: out.command.v,
                    w: out.command.w,
                };
                publisher.send(header, &checkpoint)?;
            }
        }
        while let Some(state) = states.receive()? {
            if state.state != RUN_RUNNING {
                report_spin(spin.as_ref());
                return Ok(());
            }
        }
    }
    report_spin(spin.as_ref());
    Ok(())
}

/// Sleeps on a timer until the window before `due_ns`, rehearses the step (`warm_up`: its code
/// and data back in the caches), then polls for the pose until it comes or the window after
/// `due_ns` is over (then the caller waits on the pose's event, so a late pose is still
/// answered). Once per pose: a pose that never comes (a stopped plant) costs one window.
fn spin_for_pose(
    meter: &mut SpinMeter,
    due_ns: u64,
    poses: &Subscriber<samples::Pose>,
    warm_up: &mut dyn FnMut(),
    stop: &std::sync::atomic::AtomicBool,
) -> Result<Option<samples::Pose>, Failure> {
    let window = meter.window_ns();
    let start = due_ns.saturating_sub(window);
    loop {
        let now = monotonic_ns();
        if now >= start || stop.load(Ordering::SeqCst) {
            break;
        }
        sleep_until_ns(start.min(now + 100_000_000));
    }
    warm_up();
    Ok(meter.spin(due_ns + window, || poses.receive())?)
}

/// Consumes the pending wake-ups of the three listeners (or the WaitSet fires again at once).
fn drain_wakeups(
    poses: &Subscriber<samples::Pose>,
    references: &Subscriber<samples::Reference>,
    states: &Subscriber<samples::RunState>,
) -> Result<(), Failure> {
    poses.drain_events()?;
    references.drain_events()?;
    states.drain_events()?;
    Ok(())
}

fn report_spin(spin: Option<&SpinMeter>) {
    if let Some(meter) = spin {
        meter.print_report();
    }
}

fn main() -> ExitCode {
    exit_with("controller", run(Args::parse()))
}
