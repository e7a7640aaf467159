//! `latency`: the controller in isolation. Runs the real `controller` process (starting it, or
//! attaching to one started by hand with the same `--run`), plays the plant and the reference in
//! closed loop (the paper's scenario, so the controller sees realistic inputs), and measures per
//! tick the pose-publish to command-receive round trip, the controller's own compute time (from
//! its status samples) and missed deadlines.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::Duration;

use clap::Parser;
use neuroadaptive::paper::plant::{CommandHold, Plant};
use neuroadaptive::paper::reference::ReferenceGenerator;
use neuroadaptive::process::bus::{self, Publisher, RunName, Subscriber};
use neuroadaptive::process::cli::{Failure, exit_with, load_scenario, stop_flag};
use neuroadaptive::process::clock::{TickClock, monotonic_ns};
use neuroadaptive::process::launch::Program;
use neuroadaptive::process::pacing::{Pacing, await_command, resolve_applied};
use neuroadaptive::process::realtime::{DmaLatencyHold, apply_process_profile};
use neuroadaptive::process::supervision::report::RealtimeSummary;
use neuroadaptive::run::stats::{DurationHistogram, Percentiles};
use neuroadaptive::say;
use neuroadaptive::wire::samples::{self, RUN_FINISHED, RUN_RUNNING};
use serde::Serialize;

/// Measures the controller process's control-loop latency.
#[derive(Parser, Debug)]
#[command(version)]
struct Args {
    /// Scenario file.
    #[arg(default_value = "configs/paper.toml")]
    config: PathBuf,
    /// Run name; a controller already running under it is used instead of starting one.
    #[arg(long, default_value = "latency")]
    run: String,
    /// Seed (default: the scenario's).
    #[arg(long)]
    seed: Option<u64>,
    /// Ticks to measure.
    #[arg(long, default_value_t = 10_000)]
    ticks: u64,
    /// Tick period in ms; 0 = as fast as possible (the next tick as soon as the command is in).
    #[arg(long, default_value_t = 10.0)]
    period_ms: f64,
    /// Also write the figures as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Start the controller with --echo: it answers at once, so the figures are iceoryx2's and
    /// the wake-up path's alone.
    #[arg(long)]
    echo: bool,
    /// Leave the scenario's real-time profile off (for the figures without it): the harness and
    /// the controller it starts then run as started, and /dev/cpu_dma_latency is not held.
    #[arg(long)]
    no_realtime: bool,
}

/// How long the harness waits for a command when there is no deadline.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(2);

#[derive(Debug, Serialize)]
struct Report {
    config: String,
    run: String,
    ticks: u64,
    period_ms: f64,
    echo: bool,
    controller_started_by_harness: bool,
    round_trip_us: Option<Percentiles>,
    controller_compute_us: Option<Percentiles>,
    controller_deferred_us: Option<Percentiles>,
    deadline_misses: u64,
    unanswered_ticks: u64,
    cpu_features: &'static str,
    /// What the scenario's real-time profile took effect as (the harness plays the plant).
    realtime: RealtimeSummary,
}

/// The CPU features this binary was built for (see .cargo/config.toml).
fn cpu_features() -> &'static str {
    if cfg!(target_feature = "avx512f") {
        "avx512f (native)"
    } else if cfg!(target_feature = "avx2") && cfg!(target_feature = "fma") {
        "x86-64-v3 (avx2, fma)"
    } else {
        "portable x86-64 (sse2)"
    }
}

fn print_row(label: &str, p: &Option<Percentiles>) {
    match p {
        Some(p) => say!(
            "{label:<24} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}   (n = {})",
            p.p50,
            p.p90,
            p.p99,
            p.p999,
            p.max,
            p.count
        ),
        None => say!("{label:<24} no samples"),
    }
}

fn run(args: Args) -> Result<(), Failure> {
    let run = RunName::new(&args.run).map_err(Failure::bad_input)?;
    let scenario = load_scenario(&args.config)?;
    let seed = args.seed.unwrap_or(scenario.seed);
    if !(args.period_ms.is_finite() && (0.0..=60_000.0).contains(&args.period_ms)) {
        return Err(Failure::bad_input(format!(
            "--period-ms {}: must be a number from 0 to 60000",
            args.period_ms
        )));
    }
    let stop = stop_flag()?;
    let realtime = !args.no_realtime;
    let dma_hold = scenario
        .realtime
        .cpu_dma_latency_us
        .filter(|_| realtime)
        .map(|us| DmaLatencyHold::hold(us, "latency"));
    let attached = bus::alive_nodes(&run)?
        .iter()
        .any(|(name, _)| name == "controller");
    let mut controller = None;
    if !attached {
        neuroadaptive::process::cargo_run::build_siblings("latency").map_err(Failure::runtime)?;
        let _ = bus::cleanup_dead_nodes(&run);
        let mut child_args = vec![
            args.config.clone().into_os_string(),
            "--run".into(),
            run.as_str().into(),
        ];
        child_args.extend(
            args.seed
                .map(|s| ["--seed".into(), s.to_string().into()])
                .into_iter()
                .flatten(),
        );
        let command = scenario.supervision.controller.command.as_deref();
        if args.echo {
            if command.is_some() {
                return Err(Failure::bad_input(
                    "--echo: the scenario's controller command is not the project's controller",
                ));
            }
            child_args.push("--echo".into());
        }
        if realtime {
            child_args.push("--realtime".into());
        }
        // The controller slot as the supervisor fills it: the scenario's own program, if any.
        let program = Program::for_slot("controller", command)?;
        controller = Some(
            program
                .start("controller", &child_args)
                .map_err(Failure::runtime)?,
        );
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

    let mut plant = Plant::new(&scenario, seed);
    let mut reference = ReferenceGenerator::new(&scenario.reference, scenario.timing.period_s);
    let mut hold = CommandHold::new(scenario.realtime.max_consecutive_misses);
    let (mut round_trip, mut compute, mut deferred) = (
        DurationHistogram::default(),
        DurationHistogram::default(),
        DurationHistogram::default(),
    );
    let mut unanswered = 0;
    let run_state = |state: u32, last_tick: u64, misses: u64| samples::RunState {
        stamp_ns: monotonic_ns(),
        last_tick,
        ticks_planned: args.ticks,
        deadline_misses: misses,
        state,
        _pad: 0,
    };
    states.send(run_state(RUN_RUNNING, 0, 0))?;
    let period = Duration::from_secs_f64(args.period_ms / 1e3);
    let mut clock = TickClock::starting_now(period);
    if realtime {
        let spin = u64::from(scenario.realtime.deadline_spin_us);
        clock = clock.spinning(Duration::from_micros(spin));
    }
    for tick in 0..args.ticks {
        if stop.load(Ordering::SeqCst) {
            break;
        }
        if !period.is_zero() {
            while !clock.sleep_until(tick, Duration::from_millis(50))
                && !stop.load(Ordering::SeqCst)
            {}
        }
        // Sent just before the pose, which wakes the controller for both.
        references.send_quietly(samples::Reference::from_sample(
            &reference.next_sample(),
            monotonic_ns(),
        ))?;
        let q = plant.pose();
        let stamp_ns = monotonic_ns();
        poses.send(samples::Pose {
            tick,
            stamp_ns,
            x: q.x,
            y: q.y,
            theta: q.theta,
            ..Default::default()
        })?;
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
        let arrival = await_command(&commands, tick, stamp_ns, pacing, &stop)?;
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
        let (applied, _, applied_sample) = resolve_applied(&mut hold, tick, arrival.as_ref());
        applied_commands.send_quietly(applied_sample)?;
        plant.step(applied);
    }
    states.send(run_state(
        RUN_FINISHED,
        args.ticks.saturating_sub(1),
        hold.total_misses(),
    ))?;
    if let Some(mut child) = controller
        && child.wait_exit(Duration::from_secs(3)).is_none()
    {
        child.stop(Duration::from_secs(2));
    }
    drop((
        poses,
        references,
        states,
        applied_commands,
        commands,
        statuses,
        node,
    ));
    if !attached {
        let _ = bus::cleanup_dead_nodes(&run);
        bus::remove_run_files(&run)?;
    }
    let report = Report {
        config: args.config.display().to_string(),
        run: run.to_string(),
        ticks: args.ticks,
        period_ms: args.period_ms,
        echo: args.echo,
        controller_started_by_harness: !attached,
        round_trip_us: round_trip.percentiles_us(),
        controller_compute_us: compute.percentiles_us(),
        controller_deferred_us: deferred.percentiles_us(),
        deadline_misses: if period.is_zero() {
            0
        } else {
            hold.total_misses()
        },
        unanswered_ticks: unanswered,
        cpu_features: cpu_features(),
        realtime: realtime_summary,
    };
    drop(dma_hold);
    say!(
        "controller latency, {} ticks at {} ms{} ({}); microseconds:",
        report.ticks,
        report.period_ms,
        if report.echo { ", --echo" } else { "" },
        report.cpu_features
    );
    say!(
        "{:<24} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "",
        "p50",
        "p90",
        "p99",
        "p99.9",
        "max"
    );
    print_row("round trip", &report.round_trip_us);
    print_row("controller compute", &report.controller_compute_us);
    print_row("controller deferred", &report.controller_deferred_us);
    say!(
        "deadline misses: {}   unanswered ticks: {}",
        report.deadline_misses,
        report.unanswered_ticks
    );
    if let Some(path) = &args.json {
        let text =
            serde_json::to_string_pretty(&report).map_err(|e| Failure::runtime(e.to_string()))?;
        std::fs::write(path, text + "\n")
            .map_err(|e| Failure::runtime(format!("{}: {e}", path.display())))?;
    }
    Ok(())
}

fn main() -> ExitCode {
    exit_with("latency", run(Args::parse()))
}
