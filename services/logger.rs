//! `logger`: subscribes to every topic of a run and writes its run folder (trace.csv,
//! weights.csv, summary.json, scenario.toml), the same contract as `sim`, plus what only a
//! process-set run has (deadline misses, latency, jitter, missing ticks).
//!
//! In real time it wakes on its own, every [`DRAIN_EVERY_TICKS`] ticks at the middle of a tick,
//! and drains every topic: no sample of the loop wakes it, so it never competes with the loop's
//! critical instant. In lockstep it is woken by each status, and the plant keeps within its
//! progress.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use clap::Parser;
use neuroadaptive::process::bus::{self, Publisher, Subscriber};
use neuroadaptive::process::cli::{Failure, ProcessArgs, exit_with, stop_flag};
use neuroadaptive::process::clock::{monotonic_ns, next_mid_phase_ns, sleep_until_ns};
use neuroadaptive::run::figure;
use neuroadaptive::run::mcap_log::{McapLog, Stamps};
use neuroadaptive::run::record::{AssembledTick, FigureRows, TickAssembler};
use neuroadaptive::run::run_folder;
use neuroadaptive::run::stats::DurationHistogram;
use neuroadaptive::run::summary::{ProcessSetSummary, SummaryBuilder};
use neuroadaptive::wire::samples::{self, RUN_RUNNING, run_state_name};

/// Records a run of the process set into a run folder.
#[derive(Parser, Debug)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
    /// Run folder (default: runs/<timestamp>-<run>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Planned run length in seconds, as given to the plant (default: the scenario's).
    #[arg(long)]
    duration: Option<f64>,
    /// The plant runs in lockstep (the tick period is then not measured).
    #[arg(long)]
    lockstep: bool,
    /// Continue the run folder of a logger that died (the supervisor's restart): append to its
    /// trace, count the ticks it missed, write the samples to the next free run.N.mcap.
    #[arg(long)]
    resume: bool,
}

/// Rows kept for figure.png (about 1 MB; longer runs are thinned evenly).
const FIGURE_ROWS: usize = 5000;

/// Real time: the logger drains its topics every this many ticks (100 ms at T = 10 ms; the
/// subscriber buffers hold 10 s).
const DRAIN_EVERY_TICKS: u64 = 10;

/// After the plant's final word, how long to wait for the last samples.
const DRAIN_GRACE: Duration = Duration::from_secs(2);

/// The run folder being written and everything the logger accumulates.
struct Recorder {
    trace: neuroadaptive::run::trace::TraceWriter<std::io::BufWriter<std::fs::File>>,
    weights: std::io::BufWriter<std::fs::File>,
    summary: SummaryBuilder,
    period_ns: i64,
    lockstep: bool,
    latency: DurationHistogram,
    period_deviation: DurationHistogram,
    compute: DurationHistogram,
    last_pose_stamp: Option<u64>,
    received: BTreeMap<&'static str, u64>,
    final_state: Option<samples::RunState>,
    deadline_misses: u64,
    mcap: McapLog,
    figure: FigureRows,
}

impl Recorder {
    fn count(&mut self, topic: &'static str) {
        *self.received.entry(topic).or_insert(0) += 1;
    }

    fn record(&mut self, tick: &AssembledTick) -> std::io::Result<()> {
        self.trace.write(&tick.row)?;
        let tracked_weights = tick.status.map_or([f64::NAN; 3], |s| s.tracked_weights);
        run_folder::write_weights_row(&mut self.weights, tick.row.tick, &tracked_weights)?;
        self.summary
            .push(&tick.row, tick.status.map(|s| (s.weight_min, s.weight_max)));
        if let Some(status) = &tick.status {
            self.summary.push_t_hat(status.t_hat_over_t);
            self.compute.record_ns(status.compute_ns);
        }
        if let (Some(previous), false) = (self.last_pose_stamp, self.lockstep) {
            let deviation =
                (tick.pose.stamp_ns as i64 - previous as i64 - self.period_ns).unsigned_abs();
            self.period_deviation.record_ns(deviation);
        }
        self.last_pose_stamp = Some(tick.pose.stamp_ns);
        self.figure.push(&tick.row, tracked_weights);
        Ok(())
    }
}

fn run(args: Args) -> Result<(), Failure> {
    let setup = args.process.setup()?;
    let mut scenario = setup.scenario.clone();
    if let Some(duration) = args.duration {
        scenario.timing.duration_s = duration;
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| run_folder::default_run_dir(setup.run.as_str()));
    let stop = stop_flag()?;
    let node = bus::node(&setup.run, "logger")?;
    let poses = Subscriber::open_polled(&node, &bus::POSE)?;
    let references = Subscriber::open_polled(&node, &bus::REFERENCE)?;
    let commands = Subscriber::open_polled(&node, &bus::COMMAND)?;
    let applied = Subscriber::open_polled(&node, &bus::APPLIED)?;
    // Only a lockstep logger is woken, by the status and the run state.
    let (statuses, states) = if args.lockstep {
        (
            Subscriber::open(&node, &bus::STATUS)?,
            Subscriber::open(&node, &bus::RUN_STATE)?,
        )
    } else {
        (
            Subscriber::open_polled(&node, &bus::STATUS)?,
            Subscriber::open_polled(&node, &bus::RUN_STATE)?,
        )
    };
    let progress = Publisher::open(&node, &bus::LOGGER_PROGRESS)?;
    let mut newest_pose: Option<samples::Pose> = None;
    let waitset = bus::waitset()?;
    let _guards = if args.lockstep {
        Some((statuses.attach_to(&waitset)?, states.attach_to(&waitset)?))
    } else {
        None
    };

    run_folder::create(&out)?;
    // A restarted logger continues the folder: the rows so far feed the summary and the figure.
    let (trace, weights, earlier) = if args.resume {
        let resumed = run_folder::resume_run(&out)?;
        (
            resumed.trace,
            resumed.weights,
            Some((resumed.rows, resumed.tracked_weights)),
        )
    } else {
        run_folder::write_scenario(&out, &scenario, setup.seed)?;
        bus::write_tool_config(&setup.run, &out)?;
        (
            run_folder::trace_writer(&out)?,
            run_folder::weights_writer(&out)?,
            None,
        )
    };
    let mut recorder = Recorder {
        trace,
        weights,
        summary: SummaryBuilder::new(&scenario, setup.seed),
        period_ns: (scenario.timing.period_s * 1e9).round() as i64,
        lockstep: args.lockstep,
        latency: DurationHistogram::default(),
        period_deviation: DurationHistogram::default(),
        compute: DurationHistogram::default(),
        last_pose_stamp: None,
        received: BTreeMap::new(),
        final_state: None,
        deadline_misses: 0,
        mcap: McapLog::create(
            &run_folder::mcap_path(&out, args.resume),
            &scenario,
            setup.seed,
            Stamps::Monotonic,
        )?,
        figure: FigureRows::new(FIGURE_ROWS),
    };
    let mut next_tick = 0;
    if let Some((rows, tracked_weights)) = &earlier {
        for (row, tracked) in rows.iter().zip(tracked_weights) {
            // The weight extremes of the rows before the restart are not in the folder.
            recorder.summary.push(row, None);
            recorder.figure.push(row, *tracked);
            next_tick = row.tick + 1;
        }
    }
    let mut assembler = TickAssembler::starting_at(scenario.timing.period_s, next_tick);
    setup.announce_ready("logger");

    let period_ns = recorder.period_ns as u64;
    let mut drain_at = monotonic_ns();
    let mut final_seen_at: Option<Instant> = None;
    let interrupted_by_signal = loop {
        if stop.load(Ordering::SeqCst) {
            break true;
        }
        if args.lockstep {
            bus::wait_for_wakeup(&waitset, Duration::from_millis(100))?;
            statuses.drain_events()?;
            states.drain_events()?;
        } else {
            sleep_until_ns(drain_at.min(monotonic_ns() + 100_000_000));
            if monotonic_ns() < drain_at {
                continue;
            }
        }
        let last_pose = newest_pose;
        while let Some(pose) = poses.receive()? {
            recorder.count("pose");
            recorder.mcap.write(&pose)?;
            newest_pose = Some(pose);
            if pose.command_latency_ns > 0 {
                recorder.latency.record_ns(pose.command_latency_ns);
            }
            recorder.deadline_misses = recorder.deadline_misses.max(pose.deadline_misses);
            assembler.push_pose(pose);
        }
        while let Some(reference) = references.receive()? {
            recorder.count("reference");
            recorder.mcap.write(&reference)?;
            assembler.push_reference(reference);
        }
        while let Some(status) = statuses.receive()? {
            recorder.count("status");
            recorder.mcap.write(&status)?;
            assembler.push_status(status);
        }
        while let Some(command) = commands.receive()? {
            recorder.count("command");
            recorder.mcap.write(&command)?;
        }
        while let Some(sample) = applied.receive()? {
            recorder.count("applied");
            recorder.mcap.write(&sample)?;
            assembler.push_applied(sample);
        }
        while let Some(state) = states.receive()? {
            recorder.count("run_state");
            recorder.mcap.write(&state)?;
            recorder.deadline_misses = recorder.deadline_misses.max(state.deadline_misses);
            if state.state != RUN_RUNNING {
                recorder.final_state = Some(state);
                final_seen_at.get_or_insert_with(Instant::now);
            }
        }
        while let Some(tick) = assembler.pop_ready() {
            recorder.record(&tick)?;
        }
        // What is written is safe from a kill, and a lockstep plant may go on.
        recorder.trace.flush()?;
        recorder.weights.flush()?;
        if let Some(pose) = newest_pose.filter(|_| newest_pose != last_pose) {
            progress.send(samples::LoggerProgress {
                tick: pose.tick,
                stamp_ns: monotonic_ns(),
            })?;
        }
        // Real time: next at the middle of a tick, DRAIN_EVERY_TICKS from now.
        let anchor = newest_pose.map_or(monotonic_ns(), |p| p.stamp_ns);
        let not_before =
            monotonic_ns() + (DRAIN_EVERY_TICKS * period_ns).saturating_sub(period_ns / 2);
        drain_at = next_mid_phase_ns(anchor, period_ns, not_before);
        if let (Some(state), Some(seen)) = (recorder.final_state, final_seen_at)
            && (assembler.next_tick() > state.last_tick || seen.elapsed() > DRAIN_GRACE)
        {
            break false;
        }
    };
    let last_tick = recorder.final_state.map(|s| s.last_tick);
    for tick in assembler.finish(last_tick) {
        recorder.record(&tick)?;
    }
    recorder.trace.flush()?;
    recorder.weights.flush()?;
    let run_state = recorder
        .final_state
        .map_or("unknown", |s| run_state_name(s.state));
    let result = ProcessSetSummary {
        run: recorder.summary.finish(),
        mode: if args.lockstep {
            "lockstep"
        } else {
            "realtime"
        },
        run_state,
        interrupted: interrupted_by_signal || run_state == "interrupted",
        deadline_misses: recorder.deadline_misses,
        latency_us: recorder.latency.percentiles_us(),
        tick_period_deviation_us: recorder.period_deviation.percentiles_us(),
        controller_compute_us: recorder.compute.percentiles_us(),
        missing_ticks: assembler.missing_ticks(),
        missing_tick_ranges: assembler.missing_ranges().to_vec(),
        logger_resumes: u64::from(args.resume),
        samples_received: recorder.received,
    };
    run_folder::write_summary(&out, &result)?;
    recorder.mcap.finish()?;
    let (rows, tracked_weights) = recorder.figure.into_parts();
    figure::write_figure(
        &out.join(run_folder::FIGURE_FILE),
        &scenario,
        setup.seed,
        &rows,
        &tracked_weights,
    )?;
    let mut stdout = std::io::stdout().lock();
    let _ = writeln!(stdout, "run folder written: {}", out.display());
    Ok(())
}

fn main() -> ExitCode {
    exit_with("logger", run(Args::parse()))
}
