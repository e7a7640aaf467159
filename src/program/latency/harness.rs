//! The measured loop: the harness plays the plant (the plant's own tick, [`PlantTick`]) and the
//! reference with its node, the controller answers, and every tick's round trip, compute and
//! deferred time is kept.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use crate::config::value::finite_in;
use crate::config::{Role, Scenario};
use crate::node::plant::{Arrival, PlantNode};
use crate::node::reference::ReferenceNode;
use crate::process::bus::{self, BusError, Publisher, RunName, Subscriber};
use crate::process::cli::{Failure, ProcessArgs, load_scenario, stop_flag};
use crate::process::clock::{TickClock, monotonic_ns};
use crate::process::launch::ChildProcess;
use crate::process::machine::{CpuTimes, MachineFacts};
use crate::process::realtime::{DmaLatencyHold, apply_process_profile};
use crate::process::role_args::controller::{ControllerArgs, start_in_slot};
use crate::process::runner::Cadence;
use crate::process::runner::plant::tick::{PlantPorts, PlantTick, TickPace};
use crate::process::wait::{self, Events, SpinReport, Waiter};
use crate::program::latency::floor::{self, Floor, FloorWait};
use crate::program::supervision::report::RealtimeSummary;
use crate::run::stats::DurationHistogram;
use crate::say;
use crate::wire::samples::{self, RunPhase};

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
    check(&args)?;
    let stop = stop_flag()?;
    let _load = BusyLoad::start(args.load)?;
    if args.tune {
        return tune(&args, &scenario, &run, &stop);
    }
    measure_once(&args, &scenario, &run, &stop)
}

/// The flags a measurement refuses.
fn check(args: &Args) -> Result<(), Failure> {
    if finite_in(args.period_ms, 0.0..=60_000.0).is_none() {
        return Err(Failure::bad_input(format!(
            "--period-ms {}: must be a number from 0 to 60000",
            args.period_ms
        )));
    }
    if args.ticks == Some(0) {
        return Err(Failure::bad_input("--ticks 0: measure at least one tick"));
    }
    Ok(())
}

/// One measurement: the floor first if asked, the controller started unless one is attached,
/// the measured loop, then the report printed (and written with `--json`).
fn measure_once(
    args: &Args,
    scenario: &Scenario,
    run: &RunName,
    stop: &AtomicBool,
) -> Result<(), Failure> {
    let session = Session {
        args,
        scenario,
        run,
        seed: args.seed.unwrap_or(scenario.seed),
        ticks: args.ticks.unwrap_or(10_000),
        realtime: !args.no_realtime,
        period: Duration::from_secs_f64(args.period_ms / 1e3),
    };
    let realtime = session.realtime;
    let dma_hold = scenario
        .realtime
        .cpu_dma_latency_us
        .filter(|_| realtime)
        .map(|us| DmaLatencyHold::hold(us, "latency"));
    // The floor in the same session, under the same idle-state hold, before the loop starts.
    let floor = if args.floor {
        Some(measure_floor(args, run, stop)?)
    } else {
        None
    };
    let attached = bus::alive_nodes(run)?
        .iter()
        .any(|(name, _)| name == Role::Controller.as_str());
    let controller = start_controller(args, scenario, run, attached, realtime)?;
    let measured = session.measure(controller, dma_hold.as_ref(), stop)?;
    if !attached {
        let _ = bus::cleanup_dead_nodes(run);
        bus::remove_run_files(run)?;
    }
    let report = session.report(measured, floor, attached);
    drop(dma_hold);
    report.print(args.load);
    if let Some(path) = &args.json {
        write_json(path, &report)?;
    }
    Ok(())
}

/// Starts the controller the harness measures, unless one is `attached` already.
fn start_controller(
    args: &Args,
    scenario: &Scenario,
    run: &RunName,
    attached: bool,
    realtime: bool,
) -> Result<Option<ChildProcess>, Failure> {
    let mut controller = None;
    if !attached {
        crate::process::cargo_run::build_siblings("latency").map_err(Failure::runtime)?;
        let _ = bus::cleanup_dead_nodes(run);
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
    Ok(controller)
}

/// What one measurement runs with.
struct Session<'a> {
    args: &'a Args,
    scenario: &'a Scenario,
    run: &'a RunName,
    seed: u64,
    ticks: u64,
    realtime: bool,
    /// The ticks' wall period (zero: as fast as possible).
    period: Duration,
}

/// What the measured loop found.
struct Measured {
    figures: Figures,
    deadline_misses: u64,
    realtime: RealtimeSummary,
    spin: BTreeMap<&'static str, SpinReport>,
    cpu_percent: CpuShare,
    steal_percent: Option<f64>,
}

/// What the harness measures of the answers, tick by tick.
#[derive(Default)]
struct Figures {
    round_trip: DurationHistogram,
    compute: DurationHistogram,
    deferred: DurationHistogram,
    unanswered: u64,
}

impl Figures {
    fn answer(&mut self, arrival: Option<&Arrival>) {
        match arrival {
            Some(a) => self.round_trip.record_ns(a.round_trip_ns),
            None => self.unanswered += 1,
        }
    }

    /// The controller's compute and deferred time from the statuses received now.
    fn take_statuses(&mut self, statuses: &Subscriber<samples::Status>) -> Result<(), BusError> {
        while let Some(status) = statuses.receive()? {
            self.compute.record_ns(status.compute_ns);
            if status.deferred_ns > 0 {
                self.deferred.record_ns(status.deferred_ns);
            }
        }
        Ok(())
    }
}

impl Session<'_> {
    /// The harness on the bus: plays the plant and the reference for the ticks, then waits for
    /// the controller it started to end.
    fn measure(
        &self,
        controller: Option<ChildProcess>,
        dma_hold: Option<&DmaLatencyHold>,
        stop: &AtomicBool,
    ) -> Result<Measured, Failure> {
        let node = bus::node(self.run, "latency-harness")?;
        let ports = PlantPorts::open(&node, false)?;
        let references = [
            Publisher::open(&node, &bus::REFERENCE_AHEAD)?,
            Publisher::open(&node, &bus::REFERENCE)?,
        ];
        let statuses = Subscriber::open_polled(&node, &bus::STATUS)?;
        let waitset = bus::waitset()?;
        let events = Events::attach(&waitset, &[&ports.commands])?;
        let realtime = self.apply_profile(dma_hold, controller.as_ref());

        let plant = PlantNode::new(self.scenario, self.seed, self.ticks);
        ports.announce(&plant, 0, RunPhase::Running)?;
        let (loop_started_ns, harness_cpu_before) =
            (monotonic_ns(), cpu_time_ns(libc::RUSAGE_SELF));
        let machine_cpu_before = CpuTimes::read();
        let mut tick = PlantTick::new(plant, &ports, &events, self.waiter(), self.pace());
        let figures = self.play(&mut tick, &references, &statuses, stop)?;
        let harness_cpu_ns = cpu_time_ns(libc::RUSAGE_SELF) - harness_cpu_before;
        let loop_ns = (monotonic_ns() - loop_started_ns).max(1);
        let steal_percent = machine_cpu_before
            .zip(CpuTimes::read())
            .and_then(|(before, after)| after.steal_percent_since(&before));
        let last_tick = self.ticks.saturating_sub(1);
        ports.announce(&tick.plant, last_tick, RunPhase::Finished)?;
        let mut spin = BTreeMap::new();
        if let Some(report) = tick.waiter().report() {
            spin.insert("harness (as plant)", report);
        }
        let controller_cpu_before = cpu_time_ns(libc::RUSAGE_CHILDREN);
        let started_controller = controller.is_some();
        if let Some(report) = controller.and_then(await_end) {
            spin.insert("controller", report);
        }
        // The controller was waited for: its CPU time is now among the children's.
        let controller_cpu_ns = cpu_time_ns(libc::RUSAGE_CHILDREN) - controller_cpu_before;
        let share = |ns: u64| 100.0 * ns as f64 / loop_ns as f64;
        Ok(Measured {
            figures,
            deadline_misses: match self.period.is_zero() {
                true => 0,
                false => tick.plant.deadline_misses(),
            },
            realtime,
            spin,
            cpu_percent: CpuShare {
                harness: share(harness_cpu_ns),
                controller: started_controller.then(|| share(controller_cpu_ns)),
            },
            steal_percent,
        })
    }

    /// Applies the plant's real-time profile to the harness, which plays it; says what took
    /// effect, with the controller's.
    fn apply_profile(
        &self,
        dma_hold: Option<&DmaLatencyHold>,
        controller: Option<&ChildProcess>,
    ) -> RealtimeSummary {
        let harness_report = self
            .realtime
            .then(|| apply_process_profile(&self.scenario.realtime, Role::Plant.as_str()));
        let summary = match &harness_report {
            None => RealtimeSummary::not_requested(),
            Some(report) => RealtimeSummary::applied(
                dma_hold.map(|h| h.report.clone()),
                [("harness (as plant)", report.clone())]
                    .into_iter()
                    .chain(controller.and_then(|c| Some(("controller", c.realtime_report()?)))),
            ),
        };
        if self.realtime {
            say!("{}", summary.line());
        }
        summary
    }

    /// The plant's waits: its `wait = "spin"` polls for the command right after each pose (with
    /// a period), and its deadline spin.
    fn waiter(&self) -> Waiter {
        let config = &self.scenario.realtime;
        let window = (self.realtime && !self.period.is_zero())
            .then(|| wait::poll_window_of(config, Role::Plant))
            .flatten();
        let spin = match self.realtime {
            true => wait::deadline_spin_of(config),
            false => Duration::ZERO,
        };
        Waiter::new(window).spinning_to_deadlines(spin)
    }

    /// On the period's deadlines, or (period 0) each tick as soon as its command is in.
    fn pace(&self) -> TickPace {
        TickPace {
            cadence: match self.period.is_zero() {
                true => Cadence::Lockstep,
                false => Cadence::Realtime,
            },
            clock: TickClock::starting_now(self.period),
            answer_timeout: ANSWER_TIMEOUT,
        }
    }

    /// The measured ticks: the reference, then the plant's tick, measuring the answers.
    fn play(
        &self,
        tick: &mut PlantTick<'_, '_>,
        references: &[Publisher<samples::Reference>; 2],
        statuses: &Subscriber<samples::Status>,
        stop: &AtomicBool,
    ) -> Result<Figures, Failure> {
        let mut reference = ReferenceNode::new(self.scenario);
        let mut figures = Figures::default();
        for _ in 0..self.ticks {
            if stop.load(Ordering::SeqCst) {
                break;
            }
            // Sent just before the pose, which wakes the controller for both, on the topic the
            // project's controller reads and on the one other programs in the slot read.
            let sample = reference.next(monotonic_ns());
            for topic in references {
                topic.send_quietly(sample)?;
            }
            let pose = tick.send_pose()?;
            let arrival = tick.await_command(&pose, stop)?;
            figures.answer(arrival.as_ref());
            figures.take_statuses(statuses)?;
            // The controller learns from tick k only knowing what was applied over [k−1, k).
            tick.apply(&pose, arrival.as_ref())?;
        }
        Ok(figures)
    }

    /// The report of the measurement.
    fn report(&self, measured: Measured, floor: Option<Floor>, attached: bool) -> Report {
        let figures = &measured.figures;
        let round_trip_us = figures.round_trip.percentiles_us();
        Report {
            config: self.args.config.display().to_string(),
            run: self.run.to_string(),
            ticks: self.ticks,
            period_ms: self.args.period_ms,
            echo: self.args.echo,
            controller_started_by_harness: !attached,
            round_trip_us,
            controller_compute_us: figures.compute.percentiles_us(),
            controller_deferred_us: figures.deferred.percentiles_us(),
            deadline_misses: measured.deadline_misses,
            unanswered_ticks: figures.unanswered,
            cpu_features: cpu_features(),
            knobs_not_applied: measured.realtime.not_applied(),
            realtime: measured.realtime,
            spin: measured.spin,
            machine: MachineFacts::read(),
            round_trip_over_floor: floor
                .and_then(|f| Some((f.polled_us?, round_trip_us?)))
                .map(|(f, r)| [r.p50 / f.p50, r.p99 / f.p99]),
            floor,
            cpu_percent: measured.cpu_percent,
            steal_percent: measured.steal_percent,
            load_processes: self.args.load,
        }
    }
}

/// Waits for the controller the harness started to end (stopping it after 3 s); returns its
/// spin report.
fn await_end(mut child: ChildProcess) -> Option<SpinReport> {
    if child.wait_exit(Duration::from_secs(3)).is_none() {
        child.stop(Duration::from_secs(2));
    }
    child.spin_report()
}
