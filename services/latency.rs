//! `latency`: the controller in isolation. Runs the real `controller` process (starting it, or
//! attaching to one started by hand with the same `--run`), plays the plant and the reference in
//! closed loop (the paper's scenario, so the controller sees realistic inputs), and measures per
//! tick the pose-publish to command-receive round trip, the controller's own compute time (from
//! its status samples) and missed deadlines.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use clap::Parser;
use neuroadaptive::config::Scenario;
use neuroadaptive::node::plant::PlantNode;
use neuroadaptive::node::reference::ReferenceNode;
use neuroadaptive::process::bus::{self, Publisher, RunName, Subscriber};
use neuroadaptive::process::cli::{Failure, exit_with, load_scenario, stop_flag};
use neuroadaptive::process::clock::{TickClock, monotonic_ns};
use neuroadaptive::process::floor::{self, Floor, FloorWait};
use neuroadaptive::process::launch::{ChildProcess, Program};
use neuroadaptive::process::machine::{CpuTimes, MachineFacts};
use neuroadaptive::process::pacing::{Pacing, await_command};
use neuroadaptive::process::realtime::{DmaLatencyHold, apply_process_profile};
use neuroadaptive::process::spin::{SpinMeter, SpinReport};
use neuroadaptive::process::supervision::report::RealtimeSummary;
use neuroadaptive::process::tune;
use neuroadaptive::run::stats::{DurationHistogram, Percentiles};
use neuroadaptive::say;
use neuroadaptive::wire::samples::{RUN_FINISHED, RUN_RUNNING};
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
    /// Ticks to measure [default: 10000; with --tune, 2000 per candidate].
    #[arg(long)]
    ticks: Option<u64>,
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
    /// First measure the transport's floor on this machine (two bare processes, ping and pong
    /// every period, once polling and once woken by events, `--floor-ticks` each), then give the
    /// controller's round trip also as a ratio to it.
    #[arg(long)]
    floor: bool,
    /// Pings per floor measurement.
    #[arg(long, default_value_t = 2000, requires = "floor")]
    floor_ticks: u64,
    /// Measure the candidate real-time profiles on this machine (no knob, the scenario's, each
    /// knob alone, the spin windows), each by a harness and a controller of its own, print them
    /// side by side and the best as a `[realtime]` block to paste into a scenario.
    #[arg(long, conflicts_with_all = ["echo", "no_realtime"])]
    tune: bool,
    /// With --tune: the most CPU a spin window may cost each spinning process, in % of one CPU.
    #[arg(long, default_value_t = 5.0, requires = "tune")]
    cpu_budget: f64,
    /// With --tune: also write the best `[realtime]` block to this file.
    #[arg(long, requires = "tune")]
    tune_out: Option<PathBuf>,
    /// Keep this many CPUs busy while measuring: as many processes that only spin, at the
    /// priority the harness was started with (what a profile must hold up under: other work).
    #[arg(long, default_value_t = 0)]
    load: usize,
    /// One of the `--load` processes (started by `--load`).
    #[arg(long, hide = true)]
    busy: bool,
    /// The answering side of a floor measurement (started by `--floor`).
    #[arg(long, hide = true, value_name = "polled|woken")]
    floor_pong: Option<String>,
}

/// Runs both floor measurements, each against a pong process of its own.
fn measure_floor(args: &Args, run: &RunName, stop: &AtomicBool) -> Result<Floor, Failure> {
    let floor_run = RunName::new(&format!("{}-floor", run.as_str()))
        .map_err(|e| Failure::bad_input(format!("--run {run}: {e}")))?;
    let exe = std::env::current_exe().map_err(|e| Failure::runtime(e.to_string()))?;
    let period = Duration::from_secs_f64(args.period_ms.max(1.0) / 1e3);
    let mut figures = Vec::new();
    for wait in [FloorWait::Polled, FloorWait::Woken] {
        let _ = bus::cleanup_dead_nodes(&floor_run);
        let pong_args: Vec<std::ffi::OsString> = vec![
            "--run".into(),
            floor_run.as_str().into(),
            "--floor-pong".into(),
            wait.as_str().into(),
        ];
        let mut pong = ChildProcess::start("floor-pong", &exe, &pong_args, Duration::from_secs(10))
            .map_err(Failure::runtime)?;
        let round_trips = floor::ping(&floor_run, wait, args.floor_ticks, period, stop);
        pong.stop(Duration::from_secs(2));
        let round_trips = round_trips?;
        say!(
            "floor, {} ({} pings every {:?}): round trip {}",
            wait.as_str(),
            round_trips.len(),
            period,
            round_trips.percentiles_us().map_or("-".into(), |p| format!(
                "p50 {:.1} µs, p99 {:.1} µs",
                p.p50, p.p99
            ))
        );
        figures.push(round_trips.percentiles_us());
    }
    let _ = bus::cleanup_dead_nodes(&floor_run);
    bus::remove_run_files(&floor_run)?;
    Ok(Floor {
        polled_us: figures[0],
        woken_us: figures[1],
    })
}

/// The `--load` processes: each spins until it is stopped, which dropping this does.
struct BusyLoad(Vec<std::process::Child>);

impl BusyLoad {
    /// Starts `count` of them (before any knob is applied here, so they inherit none).
    fn start(count: usize) -> Result<Self, Failure> {
        let exe = std::env::current_exe().map_err(|e| Failure::runtime(e.to_string()))?;
        let mut load = BusyLoad(Vec::new());
        for _ in 0..count {
            let child = std::process::Command::new(&exe)
                .arg("--busy")
                .stdin(std::process::Stdio::null())
                .stdout(std::process::Stdio::null())
                .spawn()
                .map_err(|e| Failure::runtime(format!("starting a --load process: {e}")))?;
            load.0.push(child);
        }
        Ok(load)
    }
}

impl Drop for BusyLoad {
    fn drop(&mut self) {
        for child in &mut self.0 {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// A `--load` process's body.
fn busy(stop: &AtomicBool) {
    let mut x = 0u64;
    while !stop.load(Ordering::Relaxed) {
        for _ in 0..10_000 {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
        }
    }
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
    /// The knobs of it that did not take effect, as `process.knob`.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    knobs_not_applied: Vec<String>,
    /// Per process that waited by spinning, what the polling cost.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    spin: BTreeMap<&'static str, SpinReport>,
    /// The machine these figures hold for.
    machine: MachineFacts,
    /// The transport's floor measured just before (`--floor`).
    #[serde(skip_serializing_if = "Option::is_none")]
    floor: Option<Floor>,
    /// The round trip's p50 and p99 over the polled floor's (`--floor`).
    #[serde(skip_serializing_if = "Option::is_none")]
    round_trip_over_floor: Option<[f64; 2]>,
    /// CPU time over the measured ticks, in % of one CPU.
    cpu_percent: CpuShare,
    /// CPU time the hypervisor gave to others over the measured ticks, in % of all CPUs' time.
    #[serde(skip_serializing_if = "Option::is_none")]
    steal_percent: Option<f64>,
    /// Processes kept spinning meanwhile (`--load`).
    load_processes: usize,
}

/// CPU time of the harness (its loop) and of the controller it started (its whole run), over
/// the wall time of the loop, in % of one CPU.
#[derive(Debug, Clone, Copy, Serialize, serde::Deserialize)]
struct CpuShare {
    harness: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    controller: Option<f64>,
}

/// CPU time (user + system) of this process or of its waited-for children so far, in ns.
fn cpu_time_ns(who: i32) -> u64 {
    // SAFETY: getrusage writes the rusage we own.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(who, &mut usage) } != 0 {
        return 0;
    }
    let ns = |t: libc::timeval| t.tv_sec as u64 * 1_000_000_000 + t.tv_usec as u64 * 1000;
    ns(usage.ru_utime) + ns(usage.ru_stime)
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
        // The project's controller predicts the next pose from the poses' wall period (a
        // spinning one polls where it is due); the scenario's T stays the model's.
        if command.is_none() && args.period_ms > 0.0 {
            child_args.push("--wall-period-ms".into());
            child_args.push(args.period_ms.to_string().into());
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

    // The harness plays the plant and the reference with their own nodes.
    let mut plant = PlantNode::new(&scenario, seed, ticks);
    let mut reference = ReferenceNode::new(&scenario);
    let (mut round_trip, mut compute, mut deferred) = (
        DurationHistogram::default(),
        DurationHistogram::default(),
        DurationHistogram::default(),
    );
    let mut unanswered = 0;
    states.send(plant.run_state(0, RUN_RUNNING, monotonic_ns()))?;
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
        let arrival = await_command(&commands, tick, stamp_ns, pacing, spin.as_mut(), &stop)?;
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
        applied_commands.send_quietly(plant.apply(arrival.as_ref(), monotonic_ns()).sample)?;
    }
    let harness_cpu_ns = cpu_time_ns(libc::RUSAGE_SELF) - harness_cpu_before;
    let loop_ns = (monotonic_ns() - loop_started_ns).max(1);
    let steal_percent = machine_cpu_before
        .zip(CpuTimes::read())
        .and_then(|(before, after)| after.steal_percent_since(&before));
    states.send(plant.run_state(ticks.saturating_sub(1), RUN_FINISHED, monotonic_ns()))?;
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
    say!("machine: {}", report.machine.line());
    say!(
        "controller latency, {} ticks at {} ms{}{} ({}); microseconds:",
        report.ticks,
        report.period_ms,
        if report.echo { ", --echo" } else { "" },
        load_note(args.load),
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
    for (process, spin) in &report.spin {
        print_row(&format!("{process} spin"), &spin.spin_us);
        say!(
            "{:<24} window {} µs, {} of {} windows caught, {:.2} % of a CPU",
            "",
            spin.window_us,
            spin.caught,
            spin.windows,
            spin.cpu_percent
        );
    }
    say!(
        "deadline misses: {}   unanswered ticks: {}",
        report.deadline_misses,
        report.unanswered_ticks
    );
    say!(
        "CPU over the loop: harness {:.2} %, controller {} of one CPU; stolen by the hypervisor {}",
        report.cpu_percent.harness,
        report
            .cpu_percent
            .controller
            .map_or("-".into(), |c| format!("{c:.2} %")),
        report
            .steal_percent
            .map_or("-".into(), |s| format!("{s:.2} % of all CPUs"))
    );
    if let Some([p50, p99]) = report.round_trip_over_floor {
        say!("round trip over the polled floor: p50 {p50:.1}x, p99 {p99:.1}x");
    }
    if let Some(path) = &args.json {
        write_json(path, &report)?;
    }
    Ok(())
}

fn load_note(load: usize) -> String {
    match load {
        0 => String::new(),
        n => format!(", {n} busy processes (--load)"),
    }
}

fn write_json(path: &Path, value: &impl Serialize) -> Result<(), Failure> {
    let text = serde_json::to_string_pretty(value).map_err(|e| Failure::runtime(e.to_string()))?;
    std::fs::write(path, text + "\n")
        .map_err(|e| Failure::runtime(format!("{}: {e}", path.display())))
}

/// Ticks each candidate of `--tune` is measured for, unless `--ticks` says.
const TUNE_TICKS: u64 = 2000;

/// A folder of its own for the candidates' scenario files and reports, removed however the
/// tuning ends.
struct TuneFolder(PathBuf);

impl TuneFolder {
    fn create(run: &RunName) -> Result<Self, Failure> {
        let path = std::env::temp_dir().join(format!(
            "latency-tune-{}-{}",
            run.as_str(),
            std::process::id()
        ));
        std::fs::create_dir_all(&path)
            .map_err(|e| Failure::runtime(format!("{}: {e}", path.display())))?;
        Ok(TuneFolder(path))
    }
}

impl Drop for TuneFolder {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// What `--tune --json` writes.
#[derive(Debug, Serialize)]
struct TuneReport {
    config: String,
    period_ms: f64,
    ticks_per_candidate: u64,
    cpu_budget_percent: f64,
    load_processes: usize,
    cpu_features: &'static str,
    machine: MachineFacts,
    #[serde(skip_serializing_if = "Option::is_none")]
    floor: Option<Floor>,
    candidates: Vec<tune::Measured>,
    best: Option<String>,
    /// The best candidate's `[realtime]` block.
    block: Option<String>,
}

/// Measures one candidate by a `latency` process of its own (so no knob of one candidate stays
/// on the harness for the next), with a controller of its own.
fn measure_candidate(
    args: &Args,
    scenario: &Scenario,
    candidate: &tune::Candidate,
    run: &RunName,
    folder: &Path,
    ticks: u64,
) -> Result<tune::Measured, Failure> {
    let config = folder.join(format!("{run}.toml"));
    let text = tune::scenario_text(scenario, &candidate.realtime).map_err(Failure::runtime)?;
    std::fs::write(&config, text)
        .map_err(|e| Failure::runtime(format!("{}: {e}", config.display())))?;
    let json = folder.join(format!("{run}.json"));
    let exe = std::env::current_exe().map_err(|e| Failure::runtime(e.to_string()))?;
    let mut command = std::process::Command::new(exe);
    command
        .arg(&config)
        .args(["--run", run.as_str(), "--ticks", &ticks.to_string()])
        .args(["--period-ms", &args.period_ms.to_string(), "--json"])
        .arg(&json)
        .stdin(std::process::Stdio::null());
    if let Some(seed) = args.seed {
        command.args(["--seed", &seed.to_string()]);
    }
    let out = command
        .output()
        .map_err(|e| Failure::runtime(format!("starting latency: {e}")))?;
    if !out.status.success() {
        return Err(Failure::runtime(format!(
            "candidate \"{}\": latency {}: {}",
            candidate.name,
            neuroadaptive::process::launch::describe_status(out.status),
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    let report: serde_json::Value = std::fs::read_to_string(&json)
        .ok()
        .and_then(|text| serde_json::from_str(&text).ok())
        .ok_or_else(|| Failure::runtime(format!("{}: no report", json.display())))?;
    let number = |v: &serde_json::Value| v.as_u64().unwrap_or(u64::MAX);
    Ok(tune::Measured {
        name: candidate.name.clone(),
        round_trip_us: serde_json::from_value(report["round_trip_us"].clone()).ok(),
        deadline_misses: number(&report["deadline_misses"]),
        unanswered_ticks: number(&report["unanswered_ticks"]),
        harness_cpu_percent: report["cpu_percent"]["harness"]
            .as_f64()
            .unwrap_or(f64::NAN),
        controller_cpu_percent: report["cpu_percent"]["controller"]
            .as_f64()
            .unwrap_or(f64::NAN),
        not_applied: serde_json::from_value(report["knobs_not_applied"].clone())
            .unwrap_or_default(),
        steal_percent: report["steal_percent"].as_f64(),
    })
}

fn print_tune_row(m: &tune::Measured, best: bool) {
    let p = m.round_trip_us;
    let cell = |f: fn(&Percentiles) -> f64| p.map_or("-".into(), |p| format!("{:.1}", f(&p)));
    say!(
        "{} {:<38} {:>7} {:>7} {:>7} {:>7} {:>7} {:>6} {:>7.2} {:>7.2} {:>6}{}",
        if best { "*" } else { " " },
        m.name,
        cell(|p| p.p50),
        cell(|p| p.p90),
        cell(|p| p.p99),
        cell(|p| p.p999),
        cell(|p| p.max),
        m.deadline_misses + m.unanswered_ticks,
        m.harness_cpu_percent,
        m.controller_cpu_percent,
        m.steal_percent.map_or("-".into(), |s| format!("{s:.2}")),
        if m.not_applied.is_empty() {
            String::new()
        } else {
            format!("   not applied: {}", m.not_applied.join(", "))
        }
    );
}

/// `--tune`: every candidate measured in turn, the table, the best as a `[realtime]` block.
fn tune(args: &Args, scenario: &Scenario, run: &RunName, stop: &AtomicBool) -> Result<(), Failure> {
    if args.period_ms <= 0.0 {
        return Err(Failure::bad_input(
            "--tune --period-ms 0: the profiles are compared on a period (a wait strategy needs one)",
        ));
    }
    if !(args.cpu_budget.is_finite() && (0.0..=100.0).contains(&args.cpu_budget)) {
        return Err(Failure::bad_input(format!(
            "--cpu-budget {}: must be a number from 0 to 100 (% of one CPU)",
            args.cpu_budget
        )));
    }
    let ticks = args.ticks.unwrap_or(TUNE_TICKS);
    let machine = MachineFacts::read();
    say!("machine: {}", machine.line());
    let floor = if args.floor {
        Some(measure_floor(args, run, stop)?)
    } else {
        None
    };
    neuroadaptive::process::cargo_run::build_siblings("latency").map_err(Failure::runtime)?;
    let candidates = tune::candidates(
        &scenario.realtime,
        args.period_ms / 1e3,
        machine.cpus_online,
        args.cpu_budget,
    );
    let folder = TuneFolder::create(run)?;
    let mut measured = Vec::new();
    for (i, candidate) in candidates.iter().enumerate() {
        if stop.load(Ordering::SeqCst) {
            return Err(Failure::runtime(
                "stopped before every candidate was measured",
            ));
        }
        let candidate_run = RunName::new(&format!("{}-tune{i}", run.as_str()))
            .map_err(|e| Failure::bad_input(format!("--run {run}: {e}")))?;
        let m = measure_candidate(args, scenario, candidate, &candidate_run, &folder.0, ticks)?;
        say!(
            "[{}/{}] {}: round trip {}, {} missed",
            i + 1,
            candidates.len(),
            m.name,
            m.round_trip_us.map_or("-".into(), |p| format!(
                "p50 {:.1} µs, p99 {:.1} µs",
                p.p50, p.p99
            )),
            m.deadline_misses + m.unanswered_ticks
        );
        measured.push(m);
    }
    let best = tune::best(&measured);
    say!(
        "real-time profiles, {ticks} ticks each at {} ms{} ({}); round trip in µs, CPU in % of one, steal in % of all:",
        args.period_ms,
        load_note(args.load),
        cpu_features()
    );
    say!(
        "  {:<38} {:>7} {:>7} {:>7} {:>7} {:>7} {:>6} {:>7} {:>7} {:>6}",
        "candidate",
        "p50",
        "p90",
        "p99",
        "p99.9",
        "max",
        "missed",
        "harness",
        "control",
        "steal"
    );
    for (i, m) in measured.iter().enumerate() {
        print_tune_row(m, best == Some(i));
    }
    let block = match best {
        Some(i) => Some(tune::realtime_block(&candidates[i].realtime).map_err(Failure::runtime)?),
        None => None,
    };
    if let (Some(i), Some(block)) = (best, &block) {
        say!(
            "best (* above: every tick in time, every knob applied, lowest p99): {}\n{block}",
            measured[i].name
        );
        if let Some(path) = &args.tune_out {
            std::fs::write(path, block)
                .map_err(|e| Failure::runtime(format!("{}: {e}", path.display())))?;
        }
    }
    if let Some(path) = &args.json {
        write_json(
            path,
            &TuneReport {
                config: args.config.display().to_string(),
                period_ms: args.period_ms,
                ticks_per_candidate: ticks,
                cpu_budget_percent: args.cpu_budget,
                load_processes: args.load,
                cpu_features: cpu_features(),
                machine,
                floor,
                best: best.map(|i| measured[i].name.clone()),
                block,
                candidates: measured,
            },
        )?;
    }
    match best {
        Some(_) => Ok(()),
        None => Err(Failure::runtime(
            "no candidate answered every tick in time with every knob applied",
        )),
    }
}

fn main() -> ExitCode {
    exit_with("latency", run(Args::parse()))
}
