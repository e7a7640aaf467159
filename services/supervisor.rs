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
use neuroadaptive::bus::{self, RunName, Subscriber};
use neuroadaptive::cli::{Failure, exit_with, load_scenario, stop_flag};
use neuroadaptive::config::{MAX_TICKS, run_ticks};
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
/// After the plant is done, how long the logger may take to write the run folder.
const LOGGER_GRACE: Duration = Duration::from_secs(10);

enum Ending {
    Completed,
    Interrupted,
    ChildFailed(String),
}

/// The processes of the run, in start order.
struct ProcessSet {
    children: Vec<ChildProcess>,
}

impl ProcessSet {
    fn get(&mut self, name: &str) -> &mut ChildProcess {
        self.children
            .iter_mut()
            .find(|c| c.name == name)
            .expect("known child")
    }

    /// Ends every child still running (SIGTERM, then SIGKILL).
    fn stop_all(&mut self) {
        for child in self.children.iter_mut().rev() {
            child.stop(STOP_GRACE);
        }
    }
}

fn progress_line(status: &samples::Status, ticks: u64, period: f64, misses: u64) -> String {
    let [e1, e2, e3] = status.e;
    format!(
        "[{:6.2} s] tick {:>5}/{ticks}  e = ({e1:+.4}, {e2:+.4}, {e3:+.4})  v = {:+.3} w = {:+.3}  mean diag(P) = {:.4}  misses {misses}",
        status.tick as f64 * period,
        status.tick,
        status.v,
        status.w,
        status.p_mean_diag
    )
}

fn start_set(config: &Path, args: &Args, out: &Path) -> Result<ProcessSet, Failure> {
    let common: Vec<OsString> = vec![config.into(), "--run".into(), args.run.clone().into()];
    let with = |extra: &[&str]| -> Vec<OsString> {
        common
            .iter()
            .cloned()
            .chain(extra.iter().map(OsString::from))
            .collect()
    };
    let out_text = out.to_string_lossy().into_owned();
    let plan: [(&'static str, Vec<OsString>); 4] = [
        (
            "logger",
            with(&if args.lockstep {
                vec!["--out", &out_text, "--lockstep"]
            } else {
                vec!["--out", &out_text]
            }),
        ),
        ("controller", with(&[])),
        ("reference", with(&[])),
        (
            "plant",
            with(if args.lockstep { &["--lockstep"] } else { &[] }),
        ),
    ];
    let mut set = ProcessSet {
        children: Vec::new(),
    };
    for (name, child_args) in plan {
        let started = sibling_binary(name)
            .map_err(|e| e.to_string())
            .and_then(|program| ChildProcess::start(name, &program, &child_args, READY_TIMEOUT));
        match started {
            Ok(child) => set.children.push(child),
            Err(message) => {
                set.stop_all();
                return Err(Failure::runtime(message));
            }
        }
    }
    Ok(set)
}

/// Watches the running set until it ends one way or another.
fn watch(
    set: &mut ProcessSet,
    stop: &std::sync::atomic::AtomicBool,
    statuses: &Subscriber<samples::Status>,
    ticks: u64,
    period: f64,
) -> Result<Ending, Failure> {
    let mut latest: Option<samples::Status> = None;
    let mut last_report = Instant::now();
    let mut plant_done_at: Option<Instant> = None;
    loop {
        std::thread::sleep(Duration::from_millis(50));
        while let Some(status) = statuses.receive()? {
            latest = Some(status);
        }
        if last_report.elapsed() >= Duration::from_secs(1) {
            last_report = Instant::now();
            if let Some(status) = &latest {
                say!("{}", progress_line(status, ticks, period, 0));
            }
        }
        if stop.load(Ordering::SeqCst) {
            // The plant first: it announces the interruption, so the logger writes a partial folder.
            set.get("plant").stop(STOP_GRACE);
            if set.get("logger").wait_exit(LOGGER_GRACE).is_none() {
                set.get("logger").stop(STOP_GRACE);
            }
            return Ok(Ending::Interrupted);
        }
        for child in set.children.iter_mut() {
            child.try_reap();
        }
        let plant_ok = set.get("plant").exit().map(|exit| exit.status.success());
        if plant_ok == Some(true) {
            plant_done_at.get_or_insert_with(Instant::now);
        }
        for child in set.children.iter() {
            let Some(exit) = child.exit() else { continue };
            // Once the plant has finished, the others end by themselves when they see it.
            let expected =
                exit.status.success() && (child.name == "plant" || plant_ok == Some(true));
            if !expected {
                return Ok(Ending::ChildFailed(format!(
                    "{} (pid {}) ended unexpectedly: {}",
                    child.name,
                    child.pid(),
                    exit.describe()
                )));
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

/// Adds each process's peak RSS to the logger's summary.json (adding fields, changing none).
fn add_peak_rss(out: &Path, set: &ProcessSet) -> Result<Option<serde_json::Value>, Failure> {
    let path = out.join(run_folder::SUMMARY_FILE);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(None);
    };
    let mut summary: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| Failure::runtime(format!("{}: {e}", path.display())))?;
    let rss: serde_json::Map<String, serde_json::Value> = set
        .children
        .iter()
        .filter_map(|c| {
            c.exit()
                .map(|e| (c.name.to_string(), e.peak_rss_kib.into()))
        })
        .collect();
    summary["peak_rss_kib"] = rss.into();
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
    let mut set = start_set(&config, &args, &out)?;
    let ending = watch(
        &mut set,
        &stop,
        &statuses,
        scenario.ticks(),
        scenario.timing.period_s,
    );
    set.stop_all();
    drop((statuses, services, node));
    let _ = bus::cleanup_dead_nodes(&run);
    bus::remove_run_files(&run)?;
    let summary = add_peak_rss(&out, &set)?;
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
