//! What a sweep's table, `sweep.png` and kept folders are computed from: `sweep.csv` itself,
//! read once as a stream. So an uninterrupted sweep, a resumed one and merged shards, which
//! write the same `sweep.csv`, print and draw the same. Memory is bounded by the grid, not by
//! the runs: counts and extremes are exact, medians come from [`Median`] (exact up to 4096 runs
//! per grid point, then within 0.01 %), `sweep.png` draws at most [`MAX_DRAWN_SEEDS`] seeds.

use std::fmt::Write as _;
use std::io::{self, BufRead};
use std::path::Path;

use super::median::Median;
use super::plan::{Keep, Plan, RunId};
use crate::run::figure::SeedPoint;

/// Most seeds `sweep.png` draws one by one (every k-th beyond that).
pub const MAX_DRAWN_SEEDS: u64 = 20_000;

/// The figures of one grid point over its seeds.
#[derive(Debug, Clone, Default)]
pub struct Group {
    pub runs: u64,
    pub bounded: u64,
    pub diverged: u64,
    pub diverged_at: Median,
    pub diverged_range: Option<(f64, f64)>,
    pub rms_before: [Median; 3],
    pub rms_after: [Median; 3],
    pub max_abs_after: [Median; 3],
    pub weights: Option<(f64, f64)>,
    pub p_first: Median,
    pub p_last: Median,
    pub controller: String,
}

/// How bad a run went after the model change: a diverged run is worse than any other (the
/// earlier the worse), the others by the RMS of (e1, e2) after the change.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Badness(f64, f64);

impl Badness {
    fn cmp(&self, other: &Badness) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0).then(self.1.total_cmp(&other.1))
    }
}

/// What `sweep.csv` says, per grid point.
#[derive(Debug, Clone)]
pub struct Report {
    pub groups: Vec<Group>,
    /// The worst runs not kept as first runs, worst first, at most as many as `--keep` leaves.
    pub worst: Vec<RunId>,
    /// Seeds drawn in `sweep.png` (a sweep without a grid), every `drawn_every`-th row.
    pub seed_points: Vec<SeedPoint>,
    pub drawn_every: u64,
    pub rows: u64,
}

/// Where each figure is in `sweep.csv`'s header.
struct Columns {
    seed: usize,
    controller: usize,
    bounded: usize,
    diverged_at: usize,
    rms_before: [usize; 3],
    rms_after: [usize; 3],
    max_abs: [usize; 3],
    weights: [usize; 2],
    p: [usize; 2],
}

impl Columns {
    fn new(header: &str) -> io::Result<Columns> {
        let names: Vec<&str> = header.split(',').collect();
        let at = |name: &str| {
            names.iter().position(|n| *n == name).ok_or_else(|| {
                io::Error::new(io::ErrorKind::InvalidData, format!("no column `{name}`"))
            })
        };
        let triple = |pattern: &str| -> io::Result<[usize; 3]> {
            Ok([
                at(&pattern.replace('#', "1"))?,
                at(&pattern.replace('#', "2"))?,
                at(&pattern.replace('#', "3"))?,
            ])
        };
        Ok(Columns {
            seed: at("seed")?,
            controller: at("controller")?,
            bounded: at("bounded")?,
            diverged_at: at("diverged_at_s")?,
            rms_before: triple("rms_e#_before_change")?,
            rms_after: triple("rms_e#_after_change")?,
            max_abs: triple("max_abs_e#_after_2s")?,
            weights: [at("weights_min")?, at("weights_max")?],
            p: [at("p_mean_diag_first")?, at("p_mean_diag_last")?],
        })
    }
}

fn number(cells: &[&str], i: usize) -> Option<f64> {
    cells.get(i).and_then(|c| c.parse().ok())
}

fn triple(cells: &[&str], at: [usize; 3]) -> Option<[f64; 3]> {
    Some([
        number(cells, at[0])?,
        number(cells, at[1])?,
        number(cells, at[2])?,
    ])
}

fn widen(range: &mut Option<(f64, f64)>, lo: f64, hi: f64) {
    let r = range.get_or_insert((lo, hi));
    *r = (r.0.min(lo), r.1.max(hi));
}

impl Group {
    fn add(&mut self, cells: &[&str], c: &Columns) {
        self.runs += 1;
        if self.controller.is_empty() {
            self.controller = cells.get(c.controller).unwrap_or(&"").to_string();
        }
        self.bounded += u64::from(cells.get(c.bounded) == Some(&"true"));
        if let Some(t) = number(cells, c.diverged_at) {
            self.diverged += 1;
            self.diverged_at.add(t);
            widen(&mut self.diverged_range, t, t);
        }
        for i in 0..3 {
            for (median, at) in [
                (&mut self.rms_before[i], c.rms_before[i]),
                (&mut self.rms_after[i], c.rms_after[i]),
                (&mut self.max_abs_after[i], c.max_abs[i]),
            ] {
                if let Some(v) = number(cells, at) {
                    median.add(v);
                }
            }
        }
        if let (Some(lo), Some(hi)) = (number(cells, c.weights[0]), number(cells, c.weights[1])) {
            widen(&mut self.weights, lo, hi);
        }
        for (median, at) in [(&mut self.p_first, c.p[0]), (&mut self.p_last, c.p[1])] {
            if let Some(v) = number(cells, at) {
                median.add(v);
            }
        }
    }
}

fn invalid(path: &Path, line: u64, what: String) -> io::Error {
    io::Error::new(
        io::ErrorKind::InvalidData,
        format!("{}: line {line}: {what}", path.display()),
    )
}

impl Report {
    /// Reads a sweep folder's `sweep.csv` (all of this plan's share must be there).
    pub fn read(plan: &Plan, csv: &Path) -> io::Result<Report> {
        let file = std::fs::File::open(csv).map_err(|e| invalid(csv, 0, e.to_string()))?;
        let mut lines = io::BufReader::new(file).lines();
        let header = lines.next().transpose()?.unwrap_or_default();
        let columns = Columns::new(&header).map_err(|e| invalid(csv, 1, e.to_string()))?;
        let drawn_every = plan.share().div_ceil(MAX_DRAWN_SEEDS).max(1);
        let worst_wanted = match plan.keep {
            Keep::Count(n) => n - plan.keep.first_count(),
            Keep::All => 0,
        } as usize;
        let mut report = Report {
            groups: vec![Group::default(); plan.points.len()],
            worst: Vec::new(),
            seed_points: Vec::new(),
            drawn_every,
            rows: 0,
        };
        let mut worst: Vec<(Badness, RunId)> = Vec::new();
        for line in lines {
            let line = line?;
            let j = report.rows;
            report.rows += 1;
            if j >= plan.share() {
                return Err(invalid(csv, j + 2, "more rows than the study has".into()));
            }
            let run = plan.shard_run(j);
            let cells: Vec<&str> = line.split(',').collect();
            if cells.get(columns.seed) != Some(&run.seed.to_string().as_str()) {
                let what = format!("expected the row of seed {} here", run.seed);
                return Err(invalid(csv, j + 2, what));
            }
            report.groups[run.point].add(&cells, &columns);
            let diverged_at = number(&cells, columns.diverged_at);
            if plan.axes.is_empty() && j.is_multiple_of(drawn_every) {
                report.seed_points.push(SeedPoint {
                    seed: run.seed,
                    rms_before: triple(&cells, columns.rms_before),
                    rms_after: triple(&cells, columns.rms_after),
                    diverged_at_s: diverged_at,
                });
            }
            if worst_wanted > 0 && !plan.kept_first(run) {
                let after = triple(&cells, columns.rms_after)
                    .or_else(|| triple(&cells, columns.rms_before))
                    .map_or(0.0, |e| e[0].hypot(e[1]));
                let badness = diverged_at.map_or(Badness(0.0, after), |t| Badness(1.0, -t));
                let at = worst.partition_point(|(b, _)| b.cmp(&badness).is_ge());
                if at < worst_wanted {
                    worst.insert(at, (badness, run));
                    worst.truncate(worst_wanted);
                }
            }
        }
        if report.rows != plan.share() {
            let what = format!("{} of {} runs", report.rows, plan.share());
            return Err(invalid(csv, report.rows + 1, what));
        }
        report.worst = worst.into_iter().map(|(_, run)| run).collect();
        Ok(report)
    }

    /// The table `sim` prints: per grid point the bounded and diverged counts, divergence
    /// times and median errors.
    pub fn table(&self, plan: &Plan) -> String {
        let mut out = String::new();
        for (p, group) in self.groups.iter().enumerate() {
            let indent = if plan.axes.is_empty() {
                ""
            } else {
                let _ = writeln!(out, "point {p}: {}", plan.describe_point(p));
                "  "
            };
            for line in group.table().lines() {
                let _ = writeln!(out, "{indent}{line}");
            }
        }
        out
    }
}

fn show(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{v:.5}"))
}

impl Group {
    fn table(&self) -> String {
        let n = self.runs;
        let mut out = format!(
            "seeds: {n}\nbounded:  {}/{n}\ndiverged: {}/{n}\n",
            self.bounded, self.diverged
        );
        if let Some((lo, hi)) = self.diverged_range {
            let median = self.diverged_at.get().unwrap_or(f64::NAN);
            let _ = writeln!(
                out,
                "diverged at: median {median:.2} s, range [{lo:.2}, {hi:.2}] s"
            );
        }
        out += "median                  e1        e2        e3\n";
        for (label, medians) in [
            ("rms before change", &self.rms_before),
            ("rms after change", &self.rms_after),
            ("max |e| after 2 s", &self.max_abs_after),
        ] {
            let cells: Vec<String> = medians.iter().map(|m| show(m.get())).collect();
            let _ = writeln!(out, "{label:<20} {}", cells.join("   "));
        }
        if let Some((lo, hi)) = self.weights {
            let _ = writeln!(out, "weights over all seeds: [{lo:.3}, {hi:.3}]");
            let _ = writeln!(
                out,
                "mean diag(P): first {} -> last median {}",
                show(self.p_first.get()),
                show(self.p_last.get())
            );
        }
        out
    }
}
