//! The `sim` program: the paper's closed loop in one process ([`crate::run::sim`]). One run,
//! or a Monte-Carlo study over seeds and a grid of scenario fields (`--set`), compact, resumable
//! and in shards (`sim merge`).

use std::num::NonZeroUsize;
use std::path::{Path, PathBuf};

use crate::config::Scenario;
use crate::process::cli::{Failure, load_scenario};
use crate::run::replay::{self, ReplayError};
use crate::run::run_folder::{self, OutFolder};
use crate::run::sim;
use crate::run::summary::Summary;
use crate::run::sweep::folder::{self, SweepError};
use crate::run::sweep::merge;
use crate::run::sweep::plan::{self, Axis, Keep, Plan, Shard};
use crate::run::sweep::report::Report;
use crate::say;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// Runs a scenario in one process and writes its run folder (trace.csv, summary.json,
/// scenario.toml, weights.csv, figure.png, run.mcap); or a Monte-Carlo study over seeds and a
/// grid of scenario fields, compact (sweep.csv, sweep.png, a few run folders), resumable and
/// in shards (`sim merge` combines them).
#[derive(clap::Parser, Debug)]
#[command(
    name = "sim",
    version,
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true
)]
pub struct SimArgs {
    #[command(subcommand)]
    pub command: Option<Command>,
    /// Scenario file, e.g. configs/paper.toml.
    #[arg(required = true)]
    pub config: Option<PathBuf>,
    /// Seed of every random draw (default: the scenario's `seed`).
    #[arg(long, conflicts_with = "seeds", allow_negative_numbers = true)]
    pub seed: Option<u64>,
    /// Monte-Carlo sweep over an inclusive range of seeds, e.g. 0-19 (or one seed, e.g. 3).
    #[arg(long, value_parser = plan::parse_seed_range)]
    pub seeds: Option<(u64, u64)>,
    /// Sweep a scenario field over values, by its dotted path, e.g.
    /// `plant.model_changes[0].period_scale=1.25,1.5,2` (repeatable: the cartesian grid).
    #[arg(long = "set", value_name = "FIELD=V1,V2,...", requires = "seeds")]
    pub set: Vec<String>,
    /// Run folders a sweep writes: the first seeds (half) and the worst runs by post-change error.
    #[arg(
        long,
        default_value_t = 4,
        requires = "seeds",
        conflicts_with = "keep_all"
    )]
    pub keep: u64,
    /// Write every run's folder (about 1.9 MB each).
    #[arg(long, requires = "seeds")]
    pub keep_all: bool,
    /// Run only share I of N of the study (0 <= I < N); `sim merge` combines the N folders.
    #[arg(long, value_parser = Shard::parse, requires = "seeds")]
    pub shard: Option<Shard>,
    /// Continue the sweep in --out: run only what is missing.
    #[arg(long, requires_all = ["seeds", "out"])]
    pub resume: bool,
    /// Threads a sweep runs on (default: the CPUs this process may use, at most
    /// SLURM_CPUS_PER_TASK when Slurm set it).
    #[arg(long, requires = "seeds")]
    pub threads: Option<NonZeroUsize>,
    /// Run folder (default: runs/<timestamp>-sim-<config>); a new or empty folder.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// --out may hold an earlier run or sweep: its files are removed first (anything else
    /// there is still refused).
    #[arg(long, requires = "out", conflicts_with = "resume")]
    pub replace: bool,
}

#[derive(clap::Subcommand, Debug)]
pub enum Command {
    /// Combines the shard folders of one study into what one machine would have written.
    Merge {
        /// The shard folders (all N of them, in any order).
        #[arg(required = true)]
        shards: Vec<PathBuf>,
        /// The merged sweep folder (a merged folder of the same study there is replaced).
        #[arg(long)]
        out: PathBuf,
        /// Threads that write the kept run folders (default as for a sweep).
        #[arg(long)]
        threads: Option<NonZeroUsize>,
    },
    /// Replays a process-set run's controller from its run folder (the inputs it answered, from
    /// run.mcap) and checks that every command and status it sent is reproduced bit for bit;
    /// exits 1 at the first that is not, naming its tick and field.
    Replay {
        /// The run folder of a real-time or lockstep run.
        folder: PathBuf,
    },
}

fn fmt3(v: Option<[f64; 3]>) -> String {
    v.map_or("-".into(), |[a, b, c]| format!("[{a:.4}, {b:.4}, {c:.4}]"))
}

fn describe(s: &Summary) -> String {
    let mut line = format!(
        "{} seed {}: {}; rms e before change {}, after {}",
        s.controller,
        s.seed,
        s.verdict,
        fmt3(s.rms_e_before_change),
        fmt3(s.rms_e_after_change)
    );
    if let (Some(lo), Some(hi), Some(p0), Some(p1)) = (
        s.weights_min,
        s.weights_max,
        s.p_mean_diag_first,
        s.p_mean_diag_last,
    ) {
        line += &format!("; weights in [{lo:.3}, {hi:.3}]; mean diag(P) {p0:.3} -> {p1:.4}");
    }
    line
}

fn config_stem(path: &Path) -> String {
    path.file_stem()
        .map_or("run".into(), |s| s.to_string_lossy().into_owned())
}

fn single(scenario: &Scenario, seed: u64, out: &OutFolder) -> Result<(), Failure> {
    let out = out.claim()?.dir;
    let outcome = sim::run(scenario, seed);
    run_folder::write_run(&out, scenario, &outcome)?;
    say!("{}", describe(&outcome.summary));
    say!("run folder: {}", out.display());
    Ok(())
}

fn sweep_failure(e: SweepError) -> Failure {
    match e {
        SweepError::Refused(message) => Failure::bad_input(message),
        SweepError::Io(e) => Failure::runtime(e.to_string()),
    }
}

/// Runs done, with the time left, on stderr (drawn only when stderr is a terminal).
fn progress_bar(runs: u64) -> ProgressBar {
    let bar = ProgressBar::with_draw_target(Some(runs), ProgressDrawTarget::stderr());
    let style =
        ProgressStyle::with_template("{bar:40} {pos}/{len} runs, {elapsed} elapsed, ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar());
    bar.set_style(style);
    bar
}

/// The threads a study runs on, and why that many.
struct Threads {
    count: usize,
    why: String,
}

/// `--threads`, else the CPUs this process may use (its CPU affinity and cgroup quota), at most
/// `SLURM_CPUS_PER_TASK` when Slurm set it: without a task plugin that confines it, a Slurm task
/// sees every CPU of the node whatever it was given.
fn threads(asked: Option<NonZeroUsize>) -> Result<Threads, Failure> {
    if let Some(n) = asked {
        return Ok(Threads {
            count: n.get(),
            why: "--threads".into(),
        });
    }
    let usable = std::thread::available_parallelism().map_or(1, |n| n.get());
    let Some(slurm) = std::env::var_os(SLURM_CPUS) else {
        return Ok(Threads {
            count: usable,
            why: "the CPUs this process may use".into(),
        });
    };
    let given = slurm
        .to_str()
        .and_then(|s| s.trim().parse::<NonZeroUsize>().ok())
        .ok_or_else(|| {
            Failure::bad_input(format!(
                "{SLURM_CPUS}={}: not a positive number of CPUs (give --threads N)",
                slurm.to_string_lossy()
            ))
        })?;
    Ok(Threads {
        count: usable.min(given.get()),
        why: format!("{SLURM_CPUS}={given}, {usable} usable"),
    })
}

/// The CPUs Slurm gave the task (set when the job asked for `--cpus-per-task`).
const SLURM_CPUS: &str = "SLURM_CPUS_PER_TASK";

/// Prints a finished sweep folder's table and what it holds.
fn print_finished(plan: &Plan, report: &Report, out: &Path) {
    say!("{}", report.table(plan).trim_end());
    let kept: Vec<String> = folder::kept_runs(plan, report)
        .iter()
        .map(|run| plan.folder_name(*run))
        .collect();
    let folders = match kept.len() {
        0 => "no run folders".to_string(),
        n @ 1..=8 => format!("{n} run folders: {}", kept.join(", ")),
        n => format!("{n} run folders: {}, ...", kept[..8].join(", ")),
    };
    say!(
        "sweep folder: {} (sweep.csv, {}, {folders})",
        out.display(),
        run_folder::SWEEP_FIGURE_FILE,
    );
}

fn sweep(plan: &Plan, out: &OutFolder, resume: bool, threads: &Threads) -> Result<(), Failure> {
    let opened = folder::open(plan, out, resume).map_err(sweep_failure)?;
    let out = opened.dir.clone();
    let left = plan.share() - opened.done;
    let plural = if threads.count == 1 { "" } else { "s" };
    eprintln!(
        "sim: {left} of {} runs to go, on {} thread{plural} ({})",
        plan.share(),
        threads.count,
        threads.why
    );
    let progress = progress_bar(left);
    folder::run_share(plan, opened, threads.count, || progress.inc(1)).map_err(sweep_failure)?;
    progress.finish_and_clear();
    let report = folder::finish(plan, &out, threads.count).map_err(sweep_failure)?;
    print_finished(plan, &report, &out);
    Ok(())
}

fn study(args: &SimArgs, config: &Path, seeds: (u64, u64)) -> Result<(), Failure> {
    let scenario = load_scenario(config)?;
    let axes = args
        .set
        .iter()
        .map(|s| Axis::parse(s))
        .collect::<Result<Vec<_>, _>>()
        .map_err(Failure::bad_input)?;
    let keep = if args.keep_all {
        Keep::All
    } else {
        Keep::Count(args.keep)
    };
    let shard = args.shard.unwrap_or(Shard::WHOLE);
    let plan = Plan::new(scenario, config, axes, seeds, shard, keep).map_err(Failure::bad_input)?;
    let name = format!("sweep-{}", config_stem(config));
    let out = OutFolder::new(args.out.clone(), args.replace, &name);
    sweep(&plan, &out, args.resume, &threads(args.threads)?)
}

/// The `sim` program: one run, a study, or the merge of a study's shards.
pub fn run(args: SimArgs) -> Result<(), Failure> {
    if let Some(Command::Merge {
        shards,
        out,
        threads: asked,
    }) = &args.command
    {
        let merged = merge::merge(shards, out, threads(*asked)?.count).map_err(sweep_failure)?;
        print_finished(&merged.plan, &merged.report, out);
        return Ok(());
    }
    if let Some(Command::Replay { folder }) = &args.command {
        return replay_folder(folder);
    }
    let config = args.config.as_deref().expect("clap requires CONFIG");
    if let Some(seeds) = args.seeds {
        return study(&args, config, seeds);
    }
    let scenario = load_scenario(config)?;
    let seed = args.seed.unwrap_or(scenario.seed);
    let name = format!("sim-{}-seed{seed}", config_stem(config));
    single(
        &scenario,
        seed,
        &OutFolder::new(args.out.clone(), args.replace, &name),
    )
}

/// `sim replay`: the run's controller computed again from its inputs.
fn replay_folder(folder: &Path) -> Result<(), Failure> {
    let found = replay::replay(folder).map_err(|e| match e {
        ReplayError::Log(_)
        | ReplayError::Checkpoint(_)
        | ReplayError::Restore(_)
        | ReplayError::Unpaired { .. } => Failure::runtime(e.to_string()),
        _ => Failure::bad_input(e.to_string()),
    })?;
    for file in &found.cut_short {
        say!(
            "{}: ends early (its logger was killed); replayed what it holds",
            file.display()
        );
    }
    let instances = match found.instances {
        1 => "one controller".to_string(),
        2 => "two controller instances (a restart)".to_string(),
        n => format!("{n} controller instances ({} restarts)", n - 1),
    };
    let unlogged = match found.commands_not_logged {
        0 => String::new(),
        n => format!("; {n} commands not in the log, their statuses compared"),
    };
    say!(
        "replay of {}: {} ticks answered by {instances}, {} replayed{unlogged}",
        folder.display(),
        found.answered,
        found.replayed
    );
    for unchecked in &found.unchecked {
        say!("{unchecked}; the controller's state after it is unknown until its next restart");
    }
    match found.first_difference {
        None if found.unchecked.is_empty() => {
            say!("every command and status reproduced bit for bit");
            Ok(())
        }
        None => {
            say!(
                "every command and status replayed reproduced bit for bit; {} answered ticks not checked",
                found.answered - found.replayed
            );
            Ok(())
        }
        Some(difference) => Err(Failure::runtime(format!(
            "the replay differs from the run at {difference}"
        ))),
    }
}
