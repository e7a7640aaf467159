//! `supervisor`: runs the paper's experiment through the real process set. Creates the run's
//! services, starts logger, controller, reference and plant (each ready before the first tick),
//! watches and reaps them, reports progress every second, and on Ctrl-C or SIGTERM stops the set
//! in order. Leaves no process and no iceoryx2 file of the run behind.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use clap::Parser;
use iceoryx2::prelude::{Node, ipc};
use neuroadaptive::bus::{self, CheckpointPublisher, CheckpointSubscriber, RunName, Subscriber};
use neuroadaptive::cli::{Failure, exit_with, load_scenario, stop_flag};
use neuroadaptive::config::{FailureAction, MAX_TICKS, SupervisionConfig, run_ticks};
use neuroadaptive::launch::{ChildProcess, sibling_binary};
use neuroadaptive::run_folder;
use neuroadaptive::samples;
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
}

/// Exit status after Ctrl-C / SIGTERM (128 + SIGINT, the shell's convention).
const EXIT_INTERRUPTED: u8 = 130;
const READY_TIMEOUT: Duration = Duration::from_secs(20);
const STOP_GRACE: Duration = Duration::from_secs(3);
/// At the end, how long attached monitors get to leave before the run's files are removed.
const MONITOR_GRACE: Duration = Duration::from_millis(1500);
/// After the plant is done, how long the logger may take to write the run folder.
const LOGGER_GRACE: Duration = Duration::from_secs(10);

enum Ending {
    Completed,
    Interrupted,
    ChildFailed(String),
}

fn progress_line(status: &samples::Status, ticks: u64, period: f64, restarts: usize) -> String {
    let [e1, e2, e3] = status.e;
    format!(
        "[{:6.2} s] tick {:>5}/{ticks}  e = ({e1:+.4}, {e2:+.4}, {e3:+.4})  v = {:+.3} w = {:+.3}  mean diag(P) = {:.4}  restarts {restarts}",
        status.tick as f64 * period,
        status.tick,
        status.v,
        status.w,
        status.p_mean_diag
    )
}

/// One process of the run: how to start it, the running instance, and its history.
struct Slot {
    name: &'static str,
    args: Vec<OsString>,
    child: ChildProcess,
    restarts: u32,
    /// Largest peak RSS over every instance so far.
    peak_rss_kib: u64,
    /// Resident set size at the first and the latest progress report (memory flat over a run?).
    rss_first_kib: Option<u64>,
    rss_last_kib: Option<u64>,
}

/// A restart the supervisor performed, as recorded in summary.json.
#[derive(serde::Serialize)]
struct Restart {
    process: &'static str,
    exit: String,
    /// Last tick the controller had reported before the failure.
    after_tick: Option<u64>,
    /// Tick of the checkpoint handed to a restarted controller.
    checkpoint_tick: Option<u64>,
    /// From noticing the failure to the new instance being ready.
    restart_ms: f64,
}

/// The processes of the run, in start order.
struct ProcessSet {
    slots: Vec<Slot>,
}

fn start_child(name: &'static str, args: &[OsString]) -> Result<ChildProcess, Failure> {
    let program = sibling_binary(name).map_err(|e| Failure::runtime(e.to_string()))?;
    ChildProcess::start(name, &program, args, READY_TIMEOUT).map_err(Failure::runtime)
}

impl ProcessSet {
    fn start(config: &Path, args: &Args, out: &Path) -> Result<Self, Failure> {
        let common: Vec<OsString> = vec![config.into(), "--run".into(), args.run.clone().into()];
        let with = |extra: &[&str]| -> Vec<OsString> {
            common
                .iter()
                .cloned()
                .chain(extra.iter().map(OsString::from))
                .collect()
        };
        let out_text = out.to_string_lossy().into_owned();
        let lockstep: &[&str] = if args.lockstep { &["--lockstep"] } else { &[] };
        let plan: [(&'static str, Vec<OsString>); 4] = [
            (
                "logger",
                with(&[&["--out", out_text.as_str()], lockstep].concat()),
            ),
            ("controller", with(&[])),
            ("reference", with(&[])),
            (
                "plant",
                with(if args.lockstep {
                    &["--lockstep", "--paced-by-logger"]
                } else {
                    &[]
                }),
            ),
        ];
        let mut set = ProcessSet { slots: Vec::new() };
        for (name, args) in plan {
            match start_child(name, &args) {
                Ok(child) => set.slots.push(Slot {
                    name,
                    args,
                    child,
                    restarts: 0,
                    peak_rss_kib: 0,
                    rss_first_kib: None,
                    rss_last_kib: None,
                }),
                Err(failure) => {
                    set.stop_all();
                    return Err(failure);
                }
            }
        }
        Ok(set)
    }

    fn get(&mut self, name: &str) -> &mut ChildProcess {
        &mut self
            .slots
            .iter_mut()
            .find(|s| s.name == name)
            .expect("known child")
            .child
    }

    fn sample_rss(&mut self) {
        for slot in self.slots.iter_mut() {
            if let Some(rss) = slot.child.rss_kib() {
                slot.rss_first_kib.get_or_insert(rss);
                slot.rss_last_kib = Some(rss);
            }
        }
    }

    fn reap_all(&mut self) {
        for slot in self.slots.iter_mut() {
            if let Some(exit) = slot.child.try_reap() {
                slot.peak_rss_kib = slot.peak_rss_kib.max(exit.peak_rss_kib);
            }
        }
    }

    /// Ends every child still running (SIGTERM, then SIGKILL).
    fn stop_all(&mut self) {
        for slot in self.slots.iter_mut().rev() {
            let exit = slot.child.stop(STOP_GRACE);
            slot.peak_rss_kib = slot.peak_rss_kib.max(exit.peak_rss_kib);
        }
    }
}

/// The latest estimator checkpoint, kept for a controller restart.
struct CheckpointKeeper {
    subscriber: CheckpointSubscriber,
    publisher: Option<CheckpointPublisher>,
    state: Vec<f64>,
    header: Option<samples::CheckpointHeader>,
}

impl CheckpointKeeper {
    fn poll(&mut self) -> Result<(), Failure> {
        if let Some(header) = self.subscriber.latest(&mut self.state)? {
            self.header = Some(header);
        }
        Ok(())
    }

    /// Publishes the kept checkpoint (history 1), so the restarted controller finds it.
    fn hand_over(&mut self, node: &Node<ipc::Service>) -> Result<Option<u64>, Failure> {
        self.poll()?;
        let Some(header) = self.header else {
            return Ok(None);
        };
        if self.publisher.is_none() {
            self.publisher = Some(CheckpointPublisher::open(node, self.state.len())?);
        }
        if let Some(publisher) = &self.publisher {
            publisher.send(header, &self.state)?;
        }
        Ok(Some(header.tick))
    }
}

/// What `watch` needs besides the processes.
struct Watch<'a> {
    run: &'a RunName,
    node: &'a Node<ipc::Service>,
    stop: &'a std::sync::atomic::AtomicBool,
    statuses: &'a Subscriber<samples::Status>,
    run_states: Subscriber<samples::RunState>,
    /// The plant has announced the end of the run (the others may exit before it is reaped).
    final_seen: bool,
    checkpoints: CheckpointKeeper,
    supervision: &'a SupervisionConfig,
    ticks: u64,
    period: f64,
    restarts: Vec<Restart>,
}

impl Watch<'_> {
    /// Restarts a failed child if its policy allows it; Err(message) when the run must stop.
    fn restart(
        &mut self,
        set: &mut ProcessSet,
        index: usize,
        after_tick: Option<u64>,
    ) -> Result<(), String> {
        let slot = &mut set.slots[index];
        let exit = slot
            .child
            .exit()
            .map_or_else(|| "unknown".into(), |e| e.describe());
        let failed = format!(
            "{} (pid {}) ended unexpectedly: {exit}",
            slot.name,
            slot.child.pid()
        );
        let policy = self.supervision.policy(slot.name);
        if policy.action != FailureAction::Restart || slot.restarts >= policy.max_restarts {
            return Err(failed);
        }
        let noticed = Instant::now();
        eprintln!(
            "supervisor: {failed}; restarting it ({} of {})",
            slot.restarts + 1,
            policy.max_restarts
        );
        // Free what the dead process held (its publisher slot above all) before the new one opens.
        bus::cleanup_dead_nodes(self.run).map_err(|e| e.0)?;
        let mut args = slot.args.clone();
        if matches!(slot.name, "controller" | "logger") {
            args.push("--resume".into());
        }
        slot.child = start_child(slot.name, &args)
            .map_err(|f| format!("{failed}; the restart failed: {}", f.message))?;
        // The new controller is subscribed now: hand it the latest checkpoint.
        let checkpoint_tick = if slot.name == "controller" {
            self.checkpoints
                .hand_over(self.node)
                .map_err(|f| f.message)?
        } else {
            None
        };
        slot.restarts += 1;
        self.restarts.push(Restart {
            process: slot.name,
            exit,
            after_tick,
            checkpoint_tick,
            restart_ms: noticed.elapsed().as_secs_f64() * 1e3,
        });
        Ok(())
    }

    /// Watches the running set until it ends one way or another.
    fn watch(&mut self, set: &mut ProcessSet) -> Result<Ending, Failure> {
        let mut latest: Option<samples::Status> = None;
        let mut last_report = Instant::now();
        let mut plant_done_at: Option<Instant> = None;
        loop {
            std::thread::sleep(Duration::from_millis(20));
            while let Some(status) = self.statuses.receive()? {
                latest = Some(status);
            }
            while let Some(state) = self.run_states.receive()? {
                self.final_seen |= state.state != samples::RUN_RUNNING;
            }
            self.checkpoints.poll()?;
            if last_report.elapsed() >= Duration::from_secs(1) {
                last_report = Instant::now();
                set.sample_rss();
                if let Some(status) = &latest {
                    say!(
                        "{}",
                        progress_line(status, self.ticks, self.period, self.restarts.len())
                    );
                }
            }
            if self.stop.load(Ordering::SeqCst) {
                // The plant first: it announces the interruption, so the logger writes a partial folder.
                set.get("plant").stop(STOP_GRACE);
                if set.get("logger").wait_exit(LOGGER_GRACE).is_none() {
                    set.get("logger").stop(STOP_GRACE);
                }
                return Ok(Ending::Interrupted);
            }
            set.reap_all();
            let plant_ok = set.get("plant").exit().map(|exit| exit.status.success());
            if plant_ok == Some(true) {
                plant_done_at.get_or_insert_with(Instant::now);
            }
            for index in 0..set.slots.len() {
                let Some(exit) = set.slots[index].child.exit() else {
                    continue;
                };
                // Once the plant has announced the end, the others end by themselves when they see it
                // (possibly before the plant itself has been reaped).
                let name = set.slots[index].name;
                let run_over = plant_ok == Some(true) || self.final_seen;
                if exit.status.success() && (name == "plant" || run_over) {
                    continue;
                }
                if let Err(message) = self.restart(set, index, latest.map(|s| s.tick)) {
                    return Ok(Ending::ChildFailed(message));
                }
            }
            if let Some(done) = plant_done_at {
                if set.get("logger").exit().is_some() {
                    return Ok(Ending::Completed);
                }
                if done.elapsed() > LOGGER_GRACE {
                    set.get("logger").stop(STOP_GRACE);
                    return Ok(Ending::ChildFailed(
                        "logger did not finish the run folder in time".into(),
                    ));
                }
            }
        }
    }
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

/// Adds what only the supervisor knows to the logger's summary.json (adding fields, changing
/// none): each process's peak RSS and the restarts.
fn add_supervisor_fields(
    out: &Path,
    set: &ProcessSet,
    restarts: &[Restart],
) -> Result<Option<serde_json::Value>, Failure> {
    let path = out.join(run_folder::SUMMARY_FILE);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(None);
    };
    let mut summary: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| Failure::runtime(format!("{}: {e}", path.display())))?;
    let rss: serde_json::Map<String, serde_json::Value> = set
        .slots
        .iter()
        .map(|s| (s.name.to_string(), s.peak_rss_kib.into()))
        .collect();
    summary["peak_rss_kib"] = rss.into();
    let samples: serde_json::Map<String, serde_json::Value> = set
        .slots
        .iter()
        .map(|s| {
            (
                s.name.to_string(),
                serde_json::json!({ "first": s.rss_first_kib, "last": s.rss_last_kib }),
            )
        })
        .collect();
    summary["rss_kib"] = samples.into();
    summary["restarts"] =
        serde_json::to_value(restarts).map_err(|e| Failure::runtime(e.to_string()))?;
    run_folder::write_summary(out, &summary)?;
    Ok(Some(summary))
}

fn print_human_summary(summary: &serde_json::Value, out: &Path) {
    let num = |v: &serde_json::Value| v.as_f64().map_or("-".into(), |x| format!("{x:.4}"));
    let triple = |v: &serde_json::Value| match v.as_array() {
        Some(a) => format!("[{}]", a.iter().map(num).collect::<Vec<_>>().join(", ")),
        None => "-".into(),
    };
    let verdict = if let Some(t) = summary["diverged_at_s"].as_f64() {
        format!("DIVERGED at {t:.2} s")
    } else if summary["bounded"].as_bool() == Some(true) {
        "bounded".into()
    } else {
        "not bounded".into()
    };
    say!(
        "{} seed {}: {verdict}; run {} ({}/{} ticks)",
        summary["controller"].as_str().unwrap_or("?"),
        summary["seed"],
        summary["run_state"].as_str().unwrap_or("?"),
        summary["ticks"],
        summary["ticks_planned"]
    );
    say!(
        "rms e before change {}, after {}",
        triple(&summary["rms_e_before_change"]),
        triple(&summary["rms_e_after_change"])
    );
    let latency = &summary["latency_us"];
    say!(
        "deadline misses {}; pose->command latency p50 {} us, p99 {} us, max {} us",
        summary["deadline_misses"],
        num(&latency["p50"]),
        num(&latency["p99"]),
        num(&latency["max"])
    );
    say!("run folder: {}", out.display());
}

fn run(args: Args) -> Result<u8, Failure> {
    let run = RunName::new(&args.run).map_err(Failure::bad_input)?;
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
    let alive = bus::alive_nodes(&run)?;
    if !alive.is_empty() {
        let who: Vec<String> = alive
            .iter()
            .map(|(name, pid)| format!("{name} (pid {pid})"))
            .collect();
        return Err(Failure::runtime(format!(
            "run `{run}` is already running: {}; pick another --run",
            who.join(", ")
        )));
    }
    // A previous run of this name may have been killed: clear what it left.
    let stale = bus::cleanup_dead_nodes(&run)? + bus::remove_run_files(&run)?;
    if stale > 0 {
        eprintln!("supervisor: removed {stale} stale resource(s) of an earlier run `{run}`");
    }
    let stop = stop_flag()?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| run_folder::default_run_dir(run.as_str()));
    run_folder::create(&out)?;
    run_folder::write_scenario(&out, &scenario, scenario.seed)?;
    let config = out.join(run_folder::SCENARIO_FILE);

    let node = bus::node(&run, "supervisor")?;
    let services = bus::create_services(&node)?;
    let statuses = Subscriber::open(&node, &bus::STATUS)?;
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
    let started = Instant::now();
    let mut set = ProcessSet::start(&config, &args, &out)?;
    let mut watch = Watch {
        run: &run,
        node: &node,
        stop: &stop,
        statuses: &statuses,
        run_states: Subscriber::open(&node, &bus::RUN_STATE)?,
        final_seen: false,
        checkpoints: CheckpointKeeper {
            subscriber: CheckpointSubscriber::open(&node)?,
            publisher: None,
            state: Vec::new(),
            header: None,
        },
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
    wait_for_monitors_to_leave(&run);
    let _ = bus::cleanup_dead_nodes(&run);
    bus::remove_run_files(&run)?;
    let summary = add_supervisor_fields(&out, &set, &restarts)?;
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
