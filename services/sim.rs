//! `sim`: the paper's closed loop in one process. One run, or a Monte-Carlo sweep over seeds.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Parser;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use neuroadaptive::config::Scenario;
use neuroadaptive::process::cli::{Failure, exit_with, load_scenario};
use neuroadaptive::run::figure;
use neuroadaptive::run::run_folder;
use neuroadaptive::run::sim::{self, RunOutcome};
use neuroadaptive::run::summary::Summary;

/// Runs a scenario in one process and writes its run folder (trace.csv, summary.json,
/// scenario.toml, weights.csv, figure.png, run.mcap).
#[derive(Parser, Debug)]
#[command(version)]
struct Args {
    /// Scenario file, e.g. configs/paper.toml.
    config: PathBuf,
    /// Seed of every random draw (default: the scenario's `seed`).
    #[arg(long, conflicts_with = "seeds")]
    seed: Option<u64>,
    /// Monte-Carlo sweep over an inclusive range of seeds, e.g. 0-19.
    #[arg(long, value_parser = parse_seed_range)]
    seeds: Option<(u64, u64)>,
    /// Run folder (default: runs/<timestamp>-sim-<config>).
    #[arg(long)]
    out: Option<PathBuf>,
}

fn parse_seed_range(text: &str) -> Result<(u64, u64), String> {
    let (a, b) = text
        .split_once('-')
        .ok_or_else(|| format!("`{text}` is not a range A-B"))?;
    let parse = |s: &str| {
        s.trim()
            .parse::<u64>()
            .map_err(|e| format!("`{s}` in `{text}`: {e}"))
    };
    let (a, b) = (parse(a)?, parse(b)?);
    if a > b {
        return Err(format!("`{text}`: the first seed is larger than the last"));
    }
    Ok((a, b))
}

fn fmt3(v: Option<[f64; 3]>) -> String {
    v.map_or("-".into(), |[a, b, c]| format!("[{a:.4}, {b:.4}, {c:.4}]"))
}

fn describe(s: &Summary) -> String {
    let verdict = match s.diverged_at_s {
        Some(t) => format!("DIVERGED at {t:.2} s"),
        None if s.bounded => "bounded".to_string(),
        None => "not bounded".to_string(),
    };
    let mut line = format!(
        "{} seed {}: {verdict}; rms e before change {}, after {}",
        s.controller,
        s.seed,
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

fn single(scenario: &Scenario, seed: u64, out: PathBuf) -> Result<(), Failure> {
    let outcome = sim::run(scenario, seed);
    run_folder::write_run(&out, scenario, &outcome)?;
    println!("{}", describe(&outcome.summary));
    println!("run folder: {}", out.display());
    Ok(())
}

fn median(mut values: Vec<f64>) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let n = values.len();
    Some(if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    })
}

fn print_sweep_table(summaries: &[&Summary]) {
    let n = summaries.len();
    let count = |f: &dyn Fn(&Summary) -> bool| summaries.iter().filter(|s| f(s)).count();
    println!("seeds: {n}");
    println!("bounded:  {}/{n}", count(&|s| s.bounded));
    println!("diverged: {}/{n}", count(&|s| s.diverged_at_s.is_some()));
    let diverged_at: Vec<f64> = summaries.iter().filter_map(|s| s.diverged_at_s).collect();
    if let (Some(lo), Some(hi)) = (
        diverged_at.iter().copied().reduce(f64::min),
        diverged_at.iter().copied().reduce(f64::max),
    ) {
        println!(
            "diverged at: median {:.2} s, range [{lo:.2}, {hi:.2}] s",
            median(diverged_at.clone()).unwrap_or(f64::NAN)
        );
    }
    let column = |pick: &dyn Fn(&Summary) -> Option<f64>| {
        median(summaries.iter().filter_map(|s| pick(s)).collect())
    };
    let show = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.5}"));
    println!("median                  e1        e2        e3");
    for (label, pick) in [
        (
            "rms before change",
            (|s: &Summary| s.rms_e_before_change) as fn(&Summary) -> Option<[f64; 3]>,
        ),
        ("rms after change", |s: &Summary| s.rms_e_after_change),
        ("max |e| after 2 s", |s: &Summary| s.max_abs_e_after_2s),
    ] {
        let cells: Vec<String> = (0..3)
            .map(|i| show(column(&|s| pick(s).map(|v| v[i]))))
            .collect();
        println!("{label:<20} {}", cells.join("   "));
    }
    let extreme = |pick: fn(&Summary) -> Option<f64>, f: fn(f64, f64) -> f64| {
        summaries.iter().filter_map(|s| pick(s)).reduce(f)
    };
    if let (Some(lo), Some(hi)) = (
        extreme(|s| s.weights_min, f64::min),
        extreme(|s| s.weights_max, f64::max),
    ) {
        println!("weights over all seeds: [{lo:.3}, {hi:.3}]");
        println!(
            "mean diag(P): first {} -> last median {}",
            show(column(&|s| s.p_mean_diag_first)),
            show(column(&|s| s.p_mean_diag_last))
        );
    }
}

/// Seeds done, with the time left, on stderr (drawn only when stderr is a terminal).
fn progress_bar(seeds: u64) -> ProgressBar {
    let bar = ProgressBar::with_draw_target(Some(seeds), ProgressDrawTarget::stderr());
    let style =
        ProgressStyle::with_template("{bar:40} {pos}/{len} seeds, {elapsed} elapsed, ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar());
    bar.set_style(style);
    bar
}

fn sweep(scenario: &Scenario, (first, last): (u64, u64), out: PathBuf) -> Result<(), Failure> {
    run_folder::create(&out)?;
    let seeds: Vec<u64> = (first..=last).collect();
    let threads = std::thread::available_parallelism().map_or(2, |n| n.get());
    let failures = std::sync::Mutex::new(Vec::new());
    let progress = progress_bar(seeds.len() as u64);
    let outcomes: Vec<RunOutcome> = sim::sweep(scenario, &seeds, threads, |seed, outcome| {
        let dir = out.join(format!("seed-{seed}"));
        if let Err(e) = run_folder::write_run(&dir, scenario, outcome) {
            failures
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .push(e.to_string());
        }
        progress.inc(1);
    });
    progress.finish_and_clear();
    if let Some(first_error) = failures
        .into_inner()
        .unwrap_or_else(|p| p.into_inner())
        .into_iter()
        .next()
    {
        return Err(Failure::runtime(first_error));
    }
    let summaries: Vec<&Summary> = outcomes.iter().map(|o| &o.summary).collect();
    run_folder::write_sweep(&out, &summaries)?;
    figure::write_sweep_figure(&out.join(run_folder::SWEEP_FIGURE_FILE), &summaries)?;
    print_sweep_table(&summaries);
    println!(
        "sweep folder: {} (sweep.csv, {}, seed-N/)",
        out.display(),
        run_folder::SWEEP_FIGURE_FILE
    );
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    exit_with(
        "sim",
        (|| {
            let scenario = load_scenario(&args.config)?;
            let stem = config_stem(&args.config);
            match args.seeds {
                Some(range) => {
                    let out = args
                        .out
                        .clone()
                        .unwrap_or_else(|| run_folder::default_run_dir(&format!("sweep-{stem}")));
                    sweep(&scenario, range, out)
                }
                None => {
                    let seed = args.seed.unwrap_or(scenario.seed);
                    let out = args.out.clone().unwrap_or_else(|| {
                        run_folder::default_run_dir(&format!("sim-{stem}-seed{seed}"))
                    });
                    single(&scenario, seed, out)
                }
            }
        })(),
    )
}
