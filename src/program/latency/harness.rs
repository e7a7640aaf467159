//! The measured loop: the harness plays the plant and the reference with their nodes, the
//! controller answers, and every tick's round trip, compute and deferred time is kept.

use std::collections::BTreeMap;
use std::sync::atomic::Ordering;
use std::time::Duration;

use crate::config::Role;
use crate::node::plant::PlantNode;
use crate::node::reference::ReferenceNode;
use crate::process::bus::{self, Publisher, RunName, Subscriber};
use crate::process::cli::{Failure, ProcessArgs, load_scenario, stop_flag};
use crate::process::clock::{TickClock, monotonic_ns};
use crate::process::machine::{CpuTimes, MachineFacts};
use crate::process::pacing::{Pacing, await_command};
use crate::process::realtime::{DmaLatencyHold, apply_process_profile};
use crate::process::role_args::controller::{ControllerArgs, start_in_slot};
use crate::process::spin::{SpinMeter, SpinReport};
use crate::program::latency::floor::{self, FloorWait};
use crate::program::supervision::report::RealtimeSummary;
use crate::run::stats::DurationHistogram;
use crate::say;
use crate::wire::samples::RunPhase;

use super::LatencyArgs as Args;
use super::floor_first::measure_floor;
use super::load::{BusyLoad, busy};
use super::report::*;
use super::tuning::tune;

/// The `latency` program: a `--busy` or `--floor-pong` child, `--tune`, or one measurement.
pub fn run(args: Args) -> Result<(), Failure> {
    if args.busy {
        busy(&*stop_flag()?);
        return Ok(());
    }
    let run = RunName::new(&args.run).map_err(Failure::bad_input)?;
    if let Some(mode) = &args.floor_pong {
        let wait = FloorWait::parse(mode)
            .ok_or_else(|| Failure::bad_input(format!("--floor-pong {mode}: polled or woken")))?;
        let stop = stop_flag()?;
        return Ok(floor::pong(&run, wait, &stop)?);
    }
    let scenario = load_scenario(&args.config)?;
    let seed = args.seed.unwrap_or(scenario.seed);
    if !(args.period_ms.is_finite() && (0.0..=60_000.0).contains(&args.period_ms)) {
        return Err(Failure::bad_input(format!(
            "--period-ms {}: must be a number from 0 to 60000",
            args.period_ms
        )));
    }
    if args.ticks == Some(0) {
        return Err(Failure::bad_input("--ticks 0: measure at least one tick"));
    }
    let stop = stop_flag()?;
    let _load = BusyLoad::start(args.load)?;
    if args.tune {
        return tune(&args, &scenario, &run, &stop);
    }
    let ticks = args.ticks.unwrap_or(10_000);
    let realtime = !args.no_realtime;
    let dma_hold = scenario
        .realtime
        .cpu_dma_latency_us
        .filter(|_| realtime)
        .map(|us| DmaLatencyHold::hold(us, "latency"));
    // The floor in the same session, under the same idle-state hold, before the loop starts.
    let floor = if args.floor {
        Some(measure_floor(&args, &run, &stop)?)
    } else {
        None
    };
    let attached = bus::alive_nodes(&run)?
        .iter()
        .any(|(name, _)| name == Role::Controller.as_str());
    let mut controller = None;
    if !attached {
        crate::process::cargo_run::build_siblings("latency").map_err(Failure::runtime)?;
        let _ = bus::cleanup_dead_nodes(&run);
        let process = ProcessArgs {
            config: args.config.clone(),
            run: run.as_str().into(),
            seed: args.seed,
            realtime,
        };
        let command = scenario.supervision.controller.command.as_deref();
        let flags = ControllerArgs::measured(process, args.echo, args.period_ms, command)?;
        controller = Some(start_in_slot(command, &flags)?);
    } else if args.echo {
        eprintln!(
            "latency: attached to a running controller; --echo only applies to a controller the harness starts"
        );
    }
    let node = bus::node(&run, "latency-harness")?;
    let poses = Publisher::open(&node, &bus::POSE)?;
    let references = Publisher::open(&node, &bus::REFERENCE)?;
    let states = Publisher::open(&node, &bus::RUN_STATE)?;
    let applied_commands = Publisher::open(&node, &bus::APPLIED)?;
    let commands = Subscriber::open(&node, &bus::COMMAND)?;
    let command_wake = bus::waitset()?;
    let _command_guard = commands.attach_to(&command_wake)?;
    let statuses = Subscriber::open_polled(&node, &bus::STATUS)?;
    // The harness plays the plant: it takes the plant's profile.
    let harness_report = realtime.then(|| apply_process_profile(&scenario.realtime, "plant"));
    let realtime_summary = match &harness_report {
        None => RealtimeSummary::not_requested(),
        Some(report) => RealtimeSummary::applied(
            dma_hold.as_ref().map(|h| h.report.clone()),
            [("harness (as plant)", report.clone())].into_iter().chain(
                controller
                    .as_ref()
                    .and_then(|c| Some(("controller", c.realtime_report()?))),
            ),
        ),
    };
    if realtime {
        say!("{}", realtime_summary.line());
    }

    // The harness plays the plant and the reference with their own nodes.
    let mut plant = PlantNode::new(&scenario, seed, ticks);
    let mut reference = ReferenceNode::new(&scenario);
    let (mut round_trip, mut compute, mut deferred) = (
        DurationHistogram::default(),
        DurationHistogram::default(),
        DurationHistogram::default(),
    );
    let mut unanswered = 0;
    states.send(plant.run_state(0, RunPhase::Running, monotonic_ns()))?;
    let (loop_started_ns, harness_cpu_before) = (monotonic_ns(), cpu_time_ns(libc::RUSAGE_SELF));
    let machine_cpu_before = CpuTimes::read();
    let period = Duration::from_secs_f64(args.period_ms / 1e3);
    let mut clock = TickClock::starting_now(period);
    if realtime {
        let spin = u64::from(scenario.realtime.deadline_spin_us);
        clock = clock.spinning(Duration::from_micros(spin));
    }
    // The plant's `wait = "spin"`: poll for the command right after each pose.
    let mut spin = (realtime && !period.is_zero())
        .then(|| scenario.realtime.plant.spin_window())
        .flatten()
        .map(SpinMeter::new);
    for tick in 0..ticks {
        if stop.load(Ordering::SeqCst) {
            break;
        }
        if !period.is_zero() {
            while !clock.sleep_until(tick, Duration::from_millis(50))
                && !stop.load(Ordering::SeqCst)
            {}
        }
        // Sent just before the pose, which wakes the controller for both.
        references.send_quietly(reference.next(monotonic_ns()))?;
        let pose = plant.pose(monotonic_ns());
        let stamp_ns = pose.stamp_ns;
        poses.send(pose)?;
        let pacing = if period.is_zero() {
            Pacing::Arrival {
                timeout: ANSWER_TIMEOUT,
            }
        } else {
            Pacing::Deadline {
                clock: &clock,
                next_tick: tick + 1,
            }
        };
        let arrival = await_command(
            &commands,
            &command_wake,
            tick,
            stamp_ns,
            pacing,
            spin.as_mut(),
            &stop,
        )?;
        match &arrival {
            Some(a) => round_trip.record_ns(a.round_trip_ns),
            None => unanswered += 1,
        }
        while let Some(status) = statuses.receive()? {
            compute.record_ns(status.compute_ns);
            if status.deferred_ns > 0 {
                deferred.record_ns(status.deferred_ns);
            }
        }
        // The controller learns from tick k only knowing what was applied over [k−1, k).
        applied_commands
            .send_quietly(plant.apply(arrival.as_ref(), None, monotonic_ns()).sample)?;
    }
    let harness_cpu_ns = cpu_time_ns(libc::RUSAGE_SELF) - harness_cpu_before;
    let loop_ns = (monotonic_ns() - loop_started_ns).max(1);
    let steal_percent = machine_cpu_before
        .zip(CpuTimes::read())
        .and_then(|(before, after)| after.steal_percent_since(&before));
    states.send(plant.run_state(ticks.saturating_sub(1), RunPhase::Finished, monotonic_ns()))?;
    let mut spin_reports: BTreeMap<&'static str, SpinReport> = BTreeMap::new();
    if let Some(meter) = &spin {
        spin_reports.insert("harness (as plant)", meter.report());
    }
    let controller_cpu_before = cpu_time_ns(libc::RUSAGE_CHILDREN);
    let started_controller = controller.is_some();
    if let Some(mut child) = controller {
        if child.wait_exit(Duration::from_secs(3)).is_none() {
            child.stop(Duration::from_secs(2));
        }
        if let Some(report) = child.spin_report() {
            spin_reports.insert("controller", report);
        }
    }
    drop(_command_guard);
    drop((
        poses,
        references,
        states,
        applied_commands,
        commands,
        command_wake,
        statuses,
        node,
    ));
    if !attached {
        let _ = bus::cleanup_dead_nodes(&run);
        bus::remove_run_files(&run)?;
    }
    // The controller was waited for: its CPU time is now among the children's.
    let controller_cpu_ns = cpu_time_ns(libc::RUSAGE_CHILDREN) - controller_cpu_before;
    let share = |ns: u64| 100.0 * ns as f64 / loop_ns as f64;
    let report = Report {
        config: args.config.display().to_string(),
        run: run.to_string(),
        ticks,
        period_ms: args.period_ms,
        echo: args.echo,
        controller_started_by_harness: !attached,
        round_trip_us: round_trip.percentiles_us(),
        controller_compute_us: compute.percentiles_us(),
        controller_deferred_us: deferred.percentiles_us(),
        deadline_misses: if period.is_zero() {
            0
        } else {
            plant.deadline_misses()
        },
        unanswered_ticks: unanswered,
        cpu_features: cpu_features(),
        knobs_not_applied: realtime_summary.not_applied(),
        realtime: realtime_summary,
        spin: spin_reports,
        machine: MachineFacts::read(),
        round_trip_over_floor: floor
            .and_then(|f| Some((f.polled_us?, round_trip.percentiles_us()?)))
            .map(|(f, r)| [r.p50 / f.p50, r.p99 / f.p99]),
        floor,
        cpu_percent: CpuShare {
            harness: share(harness_cpu_ns),
            controller: started_controller.then(|| share(controller_cpu_ns)),
        },
        steal_percent,
        load_processes: args.load,
    };
    drop(dma_hold);
    report.print(args.load);
    if let Some(path) = &args.json {
        write_json(path, &report)?;
    }
    Ok(())
}
