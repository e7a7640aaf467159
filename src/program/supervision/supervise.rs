//! A supervised run from start to end, what the `supervisor` program does: the run's set-up
//! (scenario, run name, stale files, run folder, services), starting the set, watching it, and
//! the ending (the set stopped, the run's files released, `summary.json` completed).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use iceoryx2::prelude::{Node, ipc};

use super::chaos::{self, ChaosOptions};
use super::checkpoints::CheckpointKeeper;
use super::process_set::{
    LaunchPlan, MirrorPlan, ProcessSet, RemoteLink, ResolvedScenario, StandbyPlan,
};
use super::report::{
    RealtimeSummary, Restart, SupervisorFacts, add_supervisor_fields, print_human_summary,
};
use super::run_files::{claim_run, discard_run_folder, release_run};
use super::soak::ChaosSoak;
use super::space::{self, SummaryReserve};
use super::watcher::{EndedRun, SetWatcher, WatchedRun};
use super::{Ending, Watch};
use crate::config::{MAX_TICKS, Scenario, run_ticks};
use crate::process::bus::{self, RunDescription, RunName, Subscriber};
use crate::process::cli::{Failure, ProgramExit, load_scenario, stop_flag};
use crate::process::machine::{CpuTimes, MachineFacts};
use crate::process::realtime::DmaLatencyHold;
use crate::run::run_folder::{self, OutFolder};
use crate::say;
use crate::wire::samples;

/// The supervisor's flags.
#[derive(clap::Args, Debug, Clone)]
pub struct SupervisorArgs {
    /// Scenario file.
    #[arg(default_value = "configs/paper.toml")]
    pub config: PathBuf,
    /// Name of the run; distinct names isolate concurrent runs.
    #[arg(long, default_value = bus::DEFAULT_RUN)]
    pub run: String,
    /// Seed of every random draw (default: the scenario's `seed`).
    #[arg(long, allow_negative_numbers = true)]
    pub seed: Option<u64>,
    /// Run folder (default: runs/<timestamp>-<run>); a new or empty folder.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// --out may hold an earlier run: its files are removed first (anything else there is
    /// still refused).
    #[arg(long, requires = "out")]
    pub replace: bool,
    /// The plant waits for command k instead of the clock.
    #[arg(long)]
    pub lockstep: bool,
    /// Run length in seconds (default: the scenario's timing.duration_s).
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Let other machines watch the run: start its bridge, listening on this Zenoh endpoint,
    /// e.g. tcp/127.0.0.1:7447 (reached through an SSH tunnel), or tls/0.0.0.0:7447 with
    /// --zenoh-config for TLS (then `monitor --run NAME --remote tls/HOST:7447` there).
    #[arg(long, value_name = "ENDPOINT")]
    pub remote: Option<String>,
    /// Zenoh's own configuration file (JSON5) for the bridge (TLS, buffers, ...); the endpoint
    /// and the bridge's access control are set over it (docs/remote.md).
    #[arg(long, value_name = "FILE", requires = "remote")]
    pub zenoh_config: Option<PathBuf>,
    /// Mirror the run into ROS 2 (docs/ros2.md): start `monitor --ros2` with it, on the DDS
    /// domain ROS_DOMAIN_ID names (node mirror_of_RUN: odom, /tf, the reference, the commands,
    /// the paths, /diagnostics).
    #[arg(long)]
    pub ros2: bool,
    /// The ROS 2 namespace of the mirror's node and relative topics (--ros2), e.g. /robot1.
    #[arg(long, value_name = "NS", requires = "ros2", default_value = "/")]
    pub ros2_namespace: String,
    /// A chaos soak: while the run goes, SIGKILL or SIGSTOP (up to 1 s) the controller, the
    /// standby, the logger and the bridge, and attach and end monitors, at moments drawn from
    /// this seed; at the end check the run's invariants (chaos.json; exit 1 if one failed).
    #[arg(long, value_name = "SEED", conflicts_with = "lockstep")]
    pub chaos: Option<u64>,
    /// Seconds between two faults of --chaos, drawn uniformly from MIN-MAX.
    #[arg(
        long,
        value_name = "MIN-MAX",
        default_value = "2-5",
        requires = "chaos"
    )]
    pub chaos_every: String,
}

/// The bridge's endpoint and Zenoh file, checked before anything of the run exists. The bridge
/// gets the file by an absolute path: its working folder need not be ours.
#[cfg(feature = "remote")]
fn remote_link(endpoint: &str, zenoh_config: Option<&Path>) -> Result<RemoteLink, Failure> {
    use crate::process::remote::session::{self, Side};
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

/// The mirror's namespace and `ROS_DOMAIN_ID`, checked before anything of the run exists (the
/// mirror inherits the domain).
#[cfg(feature = "ros2")]
fn mirror_plan(namespace: &str) -> Result<MirrorPlan, Failure> {
    let (_, namespace) = crate::process::ros2::participant::place(namespace)?;
    Ok(MirrorPlan { namespace })
}

#[cfg(not(feature = "ros2"))]
fn mirror_plan(_: &str) -> Result<MirrorPlan, Failure> {
    Err(Failure::bad_input(
        "--ros2: this build has no ROS 2 mirror (build with the cargo feature `ros2`)",
    ))
}

/// The scenario as this run goes: `--seed` and `--duration` applied (bad input when out of range).
fn scenario_of(args: &SupervisorArgs) -> Result<Scenario, Failure> {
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
    Ok(scenario)
}

/// A soak's verdict needs a run that can be judged (boundedness from
/// `evaluation.bounded_after_s` on) and time for a fault (none in the last
/// [`chaos::QUIET_END`]): a shorter `--duration` is refused rather than failed at the end.
fn long_enough_for_chaos(scenario: &Scenario) -> Result<(), Failure> {
    let judged_from = scenario.evaluation.bounded_after_s;
    let quiet = chaos::QUIET_END.as_secs_f64();
    let shortest = judged_from.max(quiet);
    let duration = scenario.timing.duration_s;
    match duration > shortest {
        true => Ok(()),
        false => Err(Failure::bad_input(format!(
            "--chaos needs a run longer than {shortest} s, this one is {duration} s: the robot's \
             boundedness is judged from evaluation.bounded_after_s = {judged_from} s on, and no \
             fault comes in the last {quiet} s (give --duration, e.g. 60)"
        ))),
    }
}

/// What the flags ask for, checked before anything of the run exists.
struct Checked {
    run: RunName,
    remote: Option<RemoteLink>,
    mirror: Option<MirrorPlan>,
    scenario: Scenario,
    chaos: Option<ChaosOptions>,
}

fn check(args: &SupervisorArgs) -> Result<Checked, Failure> {
    let run = RunName::new(&args.run).map_err(Failure::bad_input)?;
    let remote = args
        .remote
        .as_ref()
        .map(|endpoint| remote_link(endpoint, args.zenoh_config.as_deref()))
        .transpose()?;
    let mirror = args
        .ros2
        .then(|| mirror_plan(&args.ros2_namespace))
        .transpose()?;
    let scenario = scenario_of(args)?;
    let chaos = args
        .chaos
        .map(|seed| {
            let every_s = chaos::parse_every(&args.chaos_every).map_err(Failure::bad_input)?;
            long_enough_for_chaos(&scenario)?;
            Ok::<_, Failure>(ChaosOptions { seed, every_s })
        })
        .transpose()?;
    Ok(Checked {
        run,
        remote,
        mirror,
        scenario,
        chaos,
    })
}

/// Runs the scenario through the process set until it ends; `Done` when it finished or
/// diverged, `Interrupted` after Ctrl-C or SIGTERM, a failure when a child failed. With
/// `--chaos`, the soak is the watcher the run is given.
pub fn supervise(args: &SupervisorArgs) -> Result<ProgramExit, Failure> {
    let checked = check(args)?;
    let mut watchers: Vec<Box<dyn SetWatcher>> = Vec::new();
    if let Some(options) = checked.chaos {
        watchers.push(Box::new(ChaosSoak::new(options)));
    }
    let outside = (checked.remote.clone(), checked.mirror.clone());
    let (run, mut set) = Prepared::prepare(args, checked)?.start_set(outside)?;
    let watched = run.watch(&mut set, &mut watchers)?;
    run.conclude(set, watched, &watchers)
}

/// A run claimed and its services created, its set not yet started.
struct Prepared<'a> {
    args: &'a SupervisorArgs,
    run: RunName,
    scenario: Scenario,
    resolved: ResolvedScenario,
    out: PathBuf,
    created_out: bool,
    reserve: SummaryReserve,
    stop: Arc<AtomicBool>,
    bus: RunBus,
    dma_hold: Option<DmaLatencyHold>,
    started: Instant,
}

/// The supervisor's hold on the run's services (dropped in this order: its subscriber, the
/// services it created, its node).
struct RunBus {
    statuses: Subscriber<samples::Status>,
    /// Held, never read: the services live as long as this handle.
    _services: bus::ServiceHandles,
    node: Node<ipc::Service>,
}

impl RunBus {
    /// Let go of the services, then release the run's files.
    fn close(self, run: &RunName) -> Result<(), Failure> {
        drop(self);
        release_run(run)
    }
}

/// What the watch left: how the run ended and what the supervisor did meanwhile.
struct Watched {
    ending: Result<Ending, Failure>,
    restarts: Vec<Restart>,
    cpu_times_at_start: Option<CpuTimes>,
}

impl<'a> Prepared<'a> {
    /// The siblings built, the run name and its folder claimed, room checked, the resolved
    /// scenario written, the run's services created.
    fn prepare(args: &'a SupervisorArgs, checked: Checked) -> Result<Self, Failure> {
        let Checked { run, scenario, .. } = checked;
        crate::process::cargo_run::build_siblings(bus::SUPERVISOR_NODE)
            .map_err(Failure::runtime)?;
        claim_run(&run)?;
        let stop = stop_flag()?;
        let out_root = args
            .out
            .as_deref()
            .unwrap_or(Path::new(run_folder::RUNS_DIR));
        space::check_start(out_root, scenario.ticks()).map_err(Failure::runtime)?;
        let claimed = OutFolder::new(args.out.clone(), args.replace, run.as_str()).claim()?;
        let reserve = SummaryReserve::hold(&claimed.dir)?;
        let resolved = ResolvedScenario::write(&claimed.dir, &scenario, scenario.seed)?;
        let node = bus::node(&run, bus::SUPERVISOR_NODE)?;
        let services = bus::create_services(
            &node,
            &RunDescription {
                run: run.to_string(),
                scenario: args.config.display().to_string(),
                seed: resolved.seed(),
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
            resolved.seed(),
            scenario.timing.duration_s,
            claimed.dir.display()
        );
        // Real time: keep the CPUs out of deep idle states for as long as the run goes.
        let dma_hold = scenario
            .realtime
            .cpu_dma_latency_us
            .filter(|_| !args.lockstep)
            .map(|us| DmaLatencyHold::hold(us, bus::SUPERVISOR_NODE));
        Ok(Prepared {
            args,
            run,
            scenario,
            resolved,
            out: claimed.dir,
            created_out: claimed.created,
            reserve,
            stop,
            bus: RunBus {
                statuses,
                _services: services,
                node,
            },
            dma_hold,
            started: Instant::now(),
        })
    }

    /// The set started in order; a set that did not start leaves no run files and no folder.
    /// Starts the set, with the bridge and the mirror that let the run be seen from outside.
    fn start_set(
        self,
        (remote, mirror): (Option<RemoteLink>, Option<MirrorPlan>),
    ) -> Result<(Self, ProcessSet), Failure> {
        let scenario = &self.scenario;
        let started_set = ProcessSet::start(&LaunchPlan {
            scenario: self.resolved.clone(),
            run: self.run.clone(),
            out: self.out.clone(),
            lockstep: self.args.lockstep,
            controller_command: scenario.supervision.controller.command.clone(),
            ros2: scenario.ros2.clone(),
            remote,
            mirror,
            standby: scenario
                .supervision
                .standby
                .as_ref()
                .map(|standby| StandbyPlan {
                    law: standby.law,
                    command: standby.command.clone(),
                }),
        });
        match started_set {
            Ok(set) => Ok((self, set)),
            Err(failure) => {
                // What was started is stopped already; the run's files go too, and so does
                // what was written of its folder: a run that never started has none.
                let Prepared {
                    run,
                    out,
                    created_out,
                    reserve,
                    bus,
                    ..
                } = self;
                bus.close(&run)?;
                reserve.release();
                discard_run_folder(&out, created_out);
                Err(failure)
            }
        }
    }

    /// The real-time profile as it took effect (off in lockstep).
    fn realtime_summary(&self, set: &ProcessSet) -> RealtimeSummary {
        match self.args.lockstep {
            true => RealtimeSummary::off(),
            false => RealtimeSummary::applied(
                self.dma_hold.as_ref().map(|h| h.report.clone()),
                set.realtime_reports(),
            ),
        }
    }

    /// Watches the set until the run ends, its watchers stepped meanwhile and stopped at the end.
    fn watch(
        &self,
        set: &mut ProcessSet,
        watchers: &mut [Box<dyn SetWatcher>],
    ) -> Result<Watched, Failure> {
        say!("{}", self.realtime_summary(set).line());
        if !self.args.lockstep {
            say!("machine: {}", MachineFacts::read().line());
        }
        let cpu_times_at_start = CpuTimes::read();
        let watched_run = WatchedRun {
            run: &self.run,
            node: &self.bus.node,
            length: Duration::from_secs_f64(self.scenario.timing.duration_s),
        };
        for watcher in watchers.iter_mut() {
            watcher.start(&watched_run)?;
        }
        let mut watch = Watch {
            run: &self.run,
            node: &self.bus.node,
            stop: &self.stop,
            statuses: &self.bus.statuses,
            applied: Subscriber::open_polled(&self.bus.node, &bus::APPLIED)?,
            run_states: Subscriber::open_polled(&self.bus.node, &bus::RUN_STATE)?,
            final_seen: false,
            checkpoints: CheckpointKeeper::open(&self.bus.node, &self.out)?,
            supervision: &self.scenario.supervision,
            ticks: self.scenario.ticks(),
            period: self.scenario.timing.period_s,
            restarts: Vec::new(),
            watchers,
        };
        let ending = watch.watch(set);
        let restarts = std::mem::take(&mut watch.restarts);
        drop(watch);
        for watcher in watchers.iter_mut() {
            watcher.stop();
        }
        Ok(Watched {
            ending,
            restarts,
            cpu_times_at_start,
        })
    }

    /// The set stopped, the run's files released, `summary.json` completed, the watchers'
    /// verdicts taken, and the end said.
    fn conclude(
        self,
        mut set: ProcessSet,
        watched: Watched,
        watchers: &[Box<dyn SetWatcher>],
    ) -> Result<ProgramExit, Failure> {
        set.stop_all();
        let realtime_summary = self.realtime_summary(&set).with_spin(set.spin_reports());
        let Prepared {
            args,
            run,
            scenario,
            out,
            reserve,
            bus,
            dma_hold,
            started,
            ..
        } = self;
        bus.close(&run)?;
        let leftover_files = bus::run_file_paths(&run)?;
        drop(dma_hold);
        let steal_percent = match (args.lockstep, watched.cpu_times_at_start, CpuTimes::read()) {
            (false, Some(start), Some(end)) => end.steal_percent_since(&start),
            _ => None,
        };
        reserve.release();
        let Watched {
            ending, restarts, ..
        } = watched;
        let failure = match &ending {
            Ok(Ending::ChildFailed(message)) => Some(message.as_str()),
            Err(failure) => Some(failure.message.as_str()),
            _ => None,
        };
        let summary = add_supervisor_fields(
            &out,
            &set,
            &SupervisorFacts {
                restarts: &restarts,
                realtime: &realtime_summary,
                steal_percent,
                failure,
            },
        )?;
        let elapsed = started.elapsed().as_secs_f64();
        if let Some(summary) = &summary {
            let ended = EndedRun {
                out: &out,
                summary,
                restarts: &restarts,
                set: &set,
                supervision: &scenario.supervision,
                leftover_files: &leftover_files,
            };
            for watcher in watchers {
                watcher.verdict(&ended)?;
            }
        }
        say_the_end(ending?, summary.as_ref(), &out, elapsed)
    }
}

/// The run's last lines, and the program's exit.
fn say_the_end(
    ending: Ending,
    summary: Option<&serde_json::Value>,
    out: &Path,
    elapsed: f64,
) -> Result<ProgramExit, Failure> {
    match ending {
        Ending::Completed => {
            if let Some(summary) = summary {
                print_human_summary(summary, out);
            }
            say!("took {elapsed:.2} s");
            Ok(ProgramExit::Done)
        }
        Ending::Interrupted => {
            say!(
                "interrupted after {elapsed:.2} s; partial run folder: {}",
                out.display()
            );
            Ok(ProgramExit::Interrupted)
        }
        Ending::ChildFailed(message) => Err(Failure::runtime(format!(
            "{message}; the run was stopped (folder: {})",
            out.display()
        ))),
    }
}
