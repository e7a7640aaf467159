//! `supervisor`: runs the paper's experiment through the real process set. Creates the run's
//! services, starts logger, controller, reference and plant (each ready before the first tick),
//! watches and reaps them, reports progress every second, and on Ctrl-C or SIGTERM stops the set
//! in order. Leaves no process and no iceoryx2 file of the run behind. The supervision itself is
//! `neuroadaptive::process::supervision`; this is its main: flags, the run's set-up and exit codes.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::Parser;
use neuroadaptive::config::{MAX_TICKS, run_ticks};
use neuroadaptive::process::bus::{self, RunDescription, RunName, Subscriber};
use neuroadaptive::process::cli::{Failure, exit_with, load_scenario, stop_flag};
use neuroadaptive::process::machine::{CpuTimes, MachineFacts};
use neuroadaptive::process::realtime::DmaLatencyHold;
use neuroadaptive::process::supervision::checkpoints::CheckpointKeeper;
use neuroadaptive::process::supervision::report::{
    RealtimeSummary, add_supervisor_fields, print_human_summary,
};
use neuroadaptive::process::supervision::{Ending, LaunchPlan, ProcessSet, RemoteLink, Watch};
use neuroadaptive::run::run_folder;
use neuroadaptive::say;

/// Runs a scenario through the process set (plant, reference, controller, logger) over iceoryx2.
#[derive(Parser, Debug)]
#[command(version)]
struct Args {
    /// Scenario file.
    #[arg(default_value = "configs/paper.toml")]
    config: PathBuf,
    /// Name of the run; distinct names isolate concurrent runs.
    #[arg(long, default_value = bus::DEFAULT_RUN)]
    run: String,
    /// Seed of every random draw (default: the scenario's `seed`).
    #[arg(long)]
    seed: Option<u64>,
    /// Run folder (default: runs/<timestamp>-<run>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// The plant waits for command k instead of the clock.
    #[arg(long)]
    lockstep: bool,
    /// Run length in seconds (default: the scenario's timing.duration_s).
    #[arg(long)]
    duration: Option<f64>,
    /// Let other machines watch the run: start its bridge, listening on this Zenoh endpoint,
    /// e.g. tcp/0.0.0.0:7447 (then `monitor --run NAME --remote tcp/HOST:7447` there).
    #[arg(long, value_name = "ENDPOINT")]
    remote: Option<String>,
    /// Zenoh's own configuration file (JSON5) for the bridge, passed through unchanged (TLS,
    /// access control, ...; docs/remote.md).
    #[arg(long, value_name = "FILE", requires = "remote")]
    zenoh_config: Option<PathBuf>,
}

/// Exit status after Ctrl-C / SIGTERM (128 + SIGINT, the shell's convention).
const EXIT_INTERRUPTED: u8 = 130;
/// At the end, how long attached monitors get to leave before the run's files are removed.
const MONITOR_GRACE: Duration = Duration::from_millis(1500);

/// "plant (pid 12), logger (pid 13)".
fn describe_nodes(nodes: &[(String, u32)]) -> String {
    let named: Vec<String> = nodes
        .iter()
        .map(|(name, pid)| format!("{name} (pid {pid})"))
        .collect();
    named.join(", ")
}

/// Monitors leave by themselves once the run has ended; give them a moment before the run's
/// files are removed from under them.
fn wait_for_monitors_to_leave(run: &RunName) {
    let started = Instant::now();
    while started.elapsed() < MONITOR_GRACE
        && bus::alive_nodes(run).is_ok_and(|nodes| !nodes.is_empty())
    {
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Once the supervisor's own ports are closed: lets attached monitors leave, then removes the
/// run's files, unless someone is still attached (then the files are theirs: iceoryx2 removes the
/// services when the last of them leaves).
fn release_run(run: &RunName) -> Result<(), Failure> {
    wait_for_monitors_to_leave(run);
    let _ = bus::cleanup_dead_nodes(run);
    let still_attached = bus::alive_nodes(run)?;
    if still_attached.is_empty() {
        bus::remove_run_files(run)?;
    } else {
        eprintln!(
            "supervisor: {} still attached to run `{run}`; leaving its files to them",
            describe_nodes(&still_attached)
        );
    }
    Ok(())
}

/// The bridge's endpoint and Zenoh file, checked before anything of the run exists. The bridge
/// gets the file by an absolute path: its working folder need not be ours.
#[cfg(feature = "remote")]
fn remote_link(endpoint: &str, zenoh_config: Option<&Path>) -> Result<RemoteLink, Failure> {
    use neuroadaptive::process::remote::session::{self, Side};
    let zenoh_config = zenoh_config
        .map(|file| {
            std::fs::canonicalize(file)
                .map_err(|e| Failure::bad_input(format!("--zenoh-config {}: {e}", file.display())))
        })
        .transpose()?;
    session::config(Side::Bridge, "--remote", endpoint, zenoh_config.as_deref())
        .map_err(Failure::bad_input)?;
    Ok(RemoteLink {
        endpoint: endpoint.to_string(),
        zenoh_config,
    })
}

#[cfg(not(feature = "remote"))]
fn remote_link(_: &str, _: Option<&Path>) -> Result<RemoteLink, Failure> {
    Err(Failure::bad_input(
        "--remote: this build has no bridge (build with the cargo feature `remote`)",
    ))
}

/// What a set that could not start wrote of its run folder, removed: the whole folder when this
/// supervisor created it, else the run's files in it (the folder and anything else stay).
fn discard_run_folder(out: &Path, created: bool) {
    if created {
        let _ = std::fs::remove_dir_all(out);
        return;
    }
    for file in [
        run_folder::SCENARIO_FILE,
        run_folder::TRACE_FILE,
        run_folder::WEIGHTS_FILE,
        run_folder::SUMMARY_FILE,
        run_folder::FIGURE_FILE,
        run_folder::MCAP_FILE,
    ] {
        let _ = std::fs::remove_file(out.join(file));
    }
}

fn run(args: Args) -> Result<u8, Failure> {
    let run = RunName::new(&args.run).map_err(Failure::bad_input)?;
    let remote = args
        .remote
        .as_ref()
        .map(|endpoint| remote_link(endpoint, args.zenoh_config.as_deref()))
        .transpose()?;
    let mut scenario = load_scenario(&args.config)?;
    scenario.seed = args.seed.unwrap_or(scenario.seed);
    if let Some(duration) = args.duration {
        if run_ticks(duration, scenario.timing.period_s).is_none() {
            return Err(Failure::bad_input(format!(
                "--duration {duration}: must be at least one period and at most {MAX_TICKS} periods"
            )));
        }
        scenario.timing.duration_s = duration;
    }
    neuroadaptive::process::cargo_run::build_siblings("supervisor").map_err(Failure::runtime)?;
    // Only the run's own processes count: a tool or a script that attached early does not.
    let running = bus::run_process_nodes(&run)?;
    if !running.is_empty() {
        return Err(Failure::runtime(format!(
            "run `{run}` is already running: {}; pick another --run",
            describe_nodes(&running)
        )));
    }
    // A previous run of this name may have been killed: clear what it left. Files are removed
    // wholesale only when no program at all is attached (another one's files stay its own).
    let mut stale = bus::cleanup_dead_nodes(&run)?;
    if bus::alive_nodes(&run)?.is_empty() {
        stale += bus::remove_run_files(&run)?;
    }
    if stale > 0 {
        eprintln!("supervisor: removed {stale} stale resource(s) of an earlier run `{run}`");
    }
    let stop = stop_flag()?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| run_folder::default_run_dir(run.as_str()));
    let created_out = !out.exists();
    run_folder::create(&out)?;
    run_folder::write_scenario(&out, &scenario, scenario.seed)?;
    let config = out.join(run_folder::SCENARIO_FILE);

    let node = bus::node(&run, "supervisor")?;
    let services = bus::create_services(
        &node,
        &RunDescription {
            run: run.to_string(),
            scenario: args.config.display().to_string(),
            seed: scenario.seed,
            period_s: scenario.timing.period_s,
            lockstep: args.lockstep,
            controller: scenario.controller.kind.as_str(),
        },
    )?;
    let statuses = Subscriber::open_polled(&node, &bus::STATUS)?;
    let mode = if args.lockstep {
        "lockstep"
    } else {
        "real time"
    };
    say!(
        "run `{run}`: {} controller, seed {}, {} s in {mode}; writing {}",
        scenario.controller.kind.as_str(),
        scenario.seed,
        scenario.timing.duration_s,
        out.display()
    );
    // Real time: keep the CPUs out of deep idle states for as long as the run goes.
    let dma_hold = scenario
        .realtime
        .cpu_dma_latency_us
        .filter(|_| !args.lockstep)
        .map(|us| DmaLatencyHold::hold(us, "supervisor"));
    let started = Instant::now();
    let started_set = ProcessSet::start(&LaunchPlan {
        scenario: config,
        run: args.run.clone(),
        out: out.clone(),
        lockstep: args.lockstep,
        controller_command: scenario.supervision.controller.command.clone(),
        remote,
    });
    let mut set = match started_set {
        Ok(set) => set,
        Err(failure) => {
            // What was started is stopped already; the run's files go too, and so does what
            // was written of its folder: a run that never started has none.
            drop((statuses, services, node));
            release_run(&run)?;
            discard_run_folder(&out, created_out);
            return Err(failure);
        }
    };
    let dma_report = dma_hold.as_ref().map(|h| h.report.clone());
    let realtime = |set: &ProcessSet| match args.lockstep {
        true => RealtimeSummary::off(),
        false => RealtimeSummary::applied(dma_report.clone(), set.realtime_reports()),
    };
    say!("{}", realtime(&set).line());
    if !args.lockstep {
        say!("machine: {}", MachineFacts::read().line());
    }
    let cpu_times_at_start = CpuTimes::read();
    let mut watch = Watch {
        run: &run,
        node: &node,
        stop: &stop,
        statuses: &statuses,
        run_states: Subscriber::open_polled(&node, &bus::RUN_STATE)?,
        final_seen: false,
        checkpoints: CheckpointKeeper::open(&node)?,
        supervision: &scenario.supervision,
        ticks: scenario.ticks(),
        period: scenario.timing.period_s,
        restarts: Vec::new(),
    };
    let ending = watch.watch(&mut set);
    set.stop_all();
    let restarts = std::mem::take(&mut watch.restarts);
    drop(watch);
    drop((statuses, services, node));
    release_run(&run)?;
    drop(dma_hold);
    let realtime_summary = realtime(&set).with_spin(set.spin_reports());
    let steal_percent = match (args.lockstep, cpu_times_at_start, CpuTimes::read()) {
        (false, Some(start), Some(end)) => end.steal_percent_since(&start),
        _ => None,
    };
    let summary = add_supervisor_fields(&out, &set, &restarts, &realtime_summary, steal_percent)?;
    let elapsed = started.elapsed().as_secs_f64();
    match ending? {
        Ending::Completed => {
            if let Some(summary) = summary {
                print_human_summary(&summary, &out);
            }
            say!("took {elapsed:.2} s");
            Ok(0)
        }
        Ending::Interrupted => {
            say!(
                "interrupted after {elapsed:.2} s; partial run folder: {}",
                out.display()
            );
            Ok(EXIT_INTERRUPTED)
        }
        Ending::ChildFailed(message) => Err(Failure::runtime(format!(
            "{message}; the run was stopped (folder: {})",
            out.display()
        ))),
    }
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(args) {
        Ok(0) => ExitCode::SUCCESS,
        Ok(code) => ExitCode::from(code),
        Err(failure) => exit_with("supervisor", Err(failure)),
    }
}
