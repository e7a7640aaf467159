//! What a sweep runs: a base scenario, a grid of field values (`--set FIELD=V1,V2,...`), a range
//! of seeds, and the share of one shard. Run `i` of the study is grid point `i / seeds` with seed
//! `first + i % seeds`; shard `I/N` runs every `i` with `i % N == I`, in increasing order.

use std::fmt;
use std::path::{Path, PathBuf};

use crate::config::{ConfigError, Scenario};

/// A study that cannot be planned: a flag (`--set`, `--seeds`, `--shard`, `--keep`), a grid
/// point the scenario refuses, or a `sweep.toml` that cannot be read. Names the flag or file, the
/// field and the value.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error("--set {text}: expected FIELD=V1,V2,...")]
    SetSyntax { text: String },
    #[error("--set {text}: `{field}` is not a field path such as controller.poles[0]")]
    NotAFieldPath { text: String, field: String },
    #[error("--set {text}: the seed is swept by --seeds")]
    SeedIsSwept { text: String },
    #[error(
        "--set {text}: field `{field}` = {written}: a swept value must be a number, a boolean or a word"
    )]
    NotASweptValue {
        text: String,
        field: String,
        written: String,
    },
    #[error(
        "--set {field}: the field is given twice ({first} and {again}); give all its values in one --set"
    )]
    FieldTwice {
        field: String,
        first: String,
        again: String,
    },
    #[error("the grid has more than {MAX_POINTS} points")]
    TooManyPoints,
    #[error("--set {field}: {}: field `{field}`: no such element in the scenario", .file.display())]
    NoSuchElement { field: String, file: PathBuf },
    /// A grid point the scenario's validation refuses; `culprit` is the `--set` at fault.
    #[error("{}{error}", .culprit.as_ref().map_or(String::new(), |c| format!("--set {c}: ")))]
    Point {
        culprit: Option<String>,
        error: ConfigError,
    },
    /// The scenario as TOML (it always is one: a failure here is a bug, still not a panic).
    #[error("the scenario as TOML: {0}")]
    Toml(String),
    #[error("`{text}` is not a shard I/N with 0 <= I < N (e.g. 0/3, 1/3, 2/3)")]
    Shard { text: String },
    #[error("`{text}` is not a range A-B nor one seed N")]
    SeedRange { text: String },
    #[error("`{seed}` in `{text}`: {error}")]
    Seed {
        seed: String,
        text: String,
        error: std::num::ParseIntError,
    },
    #[error("`{text}`: the first seed is larger than the last")]
    SeedOrder { text: String },
    #[error("`{text}` is not a number of run folders (or `all`)")]
    Keep { text: String },
    #[error("{}: {error}", .path.display())]
    ReadStudy {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{}: {message}", .path.display())]
    StudyFile { path: PathBuf, message: String },
}

/// One `--set`: a scenario field by its dotted path (as config errors name it) and its values.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// The field as given, e.g. `plant.model_changes[0].period_scale`.
    pub field: String,
    /// Each value as `sweep.csv` writes it, in the order given.
    pub values: Vec<String>,
    path: Vec<Segment>,
    parsed: Vec<toml::Value>,
}

#[derive(Debug, Clone, PartialEq)]
enum Segment {
    Key(String),
    Index(usize),
}

fn parse_path(field: &str) -> Option<Vec<Segment>> {
    let mut path = Vec::new();
    for part in field.split('.') {
        let (key, mut rest) = part.split_at(part.find('[').unwrap_or(part.len()));
        if key.is_empty() || !key.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return None;
        }
        path.push(Segment::Key(key.to_string()));
        while !rest.is_empty() {
            let close = rest.find(']')?;
            path.push(Segment::Index(rest.get(1..close)?.parse().ok()?));
            rest = &rest[close + 1..];
            if !rest.is_empty() && !rest.starts_with('[') {
                return None;
            }
        }
    }
    Some(path)
}

/// A value as TOML reads it (`1.5`, `true`, `"adaptive"`), or else as a bare word (`adaptive`).
fn parse_value(text: &str) -> toml::Value {
    toml::from_str::<toml::Table>(&format!("v = {text}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(text.to_string()))
}

fn value_text(value: &toml::Value) -> Option<String> {
    let text = match value {
        toml::Value::String(s) => s.clone(),
        toml::Value::Integer(_) | toml::Value::Float(_) | toml::Value::Boolean(_) => {
            value.to_string()
        }
        _ => return None,
    };
    (!text.is_empty() && !text.contains([',', '"', '\n', '\r'])).then_some(text)
}

impl Axis {
    /// Parses `FIELD=V1,V2,...`.
    pub fn parse(text: &str) -> Result<Axis, PlanError> {
        let (field, values) = text.split_once('=').ok_or_else(|| PlanError::SetSyntax {
            text: text.to_string(),
        })?;
        let field = field.trim();
        let path = parse_path(field).ok_or_else(|| PlanError::NotAFieldPath {
            text: text.to_string(),
            field: field.to_string(),
        })?;
        if field == "seed" {
            return Err(PlanError::SeedIsSwept {
                text: text.to_string(),
            });
        }
        let parsed: Vec<toml::Value> = values.split(',').map(|v| parse_value(v.trim())).collect();
        let values = parsed
            .iter()
            .zip(values.split(','))
            .map(|(value, written)| {
                value_text(value).ok_or_else(|| PlanError::NotASweptValue {
                    text: text.to_string(),
                    field: field.to_string(),
                    written: written.trim().to_string(),
                })
            })
            .collect::<Result<Vec<String>, PlanError>>()?;
        Ok(Axis {
            field: field.to_string(),
            values,
            path,
            parsed,
        })
    }

    /// Writes value `v` into the scenario's TOML at this axis's path (None: the path names no
    /// element of the scenario).
    fn apply(&self, root: &mut toml::Value, v: usize) -> Option<()> {
        let mut node = root;
        for (depth, segment) in self.path.iter().enumerate() {
            let last = depth + 1 == self.path.len();
            node = match segment {
                Segment::Key(key) => {
                    let table = node.as_table_mut()?;
                    if last {
                        table.insert(key.clone(), self.parsed[v].clone());
                        return Some(());
                    }
                    table
                        .entry(key.clone())
                        .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                }
                Segment::Index(i) => {
                    let element = node.as_array_mut().and_then(|a| a.get_mut(*i))?;
                    if last {
                        *element = self.parsed[v].clone();
                        return Some(());
                    }
                    element
                }
            };
        }
        Some(())
    }
}

/// `--shard I/N`: this machine runs every run `i` of the study with `i % N == I`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: u64,
    pub count: u64,
}

impl Shard {
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    pub fn parse(text: &str) -> Result<Shard, PlanError> {
        let parsed = text
            .split_once('/')
            .and_then(|(i, n)| Some((i.trim().parse().ok()?, n.trim().parse().ok()?)));
        match parsed {
            Some((index, count)) if index < count => Ok(Shard { index, count }),
            _ => Err(PlanError::Shard {
                text: text.to_string(),
            }),
        }
    }

    /// Runs of this shard among `total`.
    pub fn share(&self, total: u64) -> u64 {
        total / self.count + u64::from(self.index < total % self.count)
    }

    /// Study index of this shard's `j`-th run.
    pub fn run_index(&self, j: u64) -> u64 {
        self.index + j * self.count
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// How many run folders a sweep writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Keep {
    /// The first seeds (half, rounded up) and the worst runs by post-change error (the rest).
    Count(u64),
    /// Every run.
    All,
}

impl Keep {
    /// Runs kept because they come first: the first seed of every grid point, then the second...
    pub fn first_count(&self) -> u64 {
        match self {
            Keep::Count(n) => n.div_ceil(2),
            Keep::All => u64::MAX,
        }
    }
}

impl fmt::Display for Keep {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Keep::Count(n) => write!(f, "{n}"),
            Keep::All => write!(f, "all"),
        }
    }
}

/// One grid point: its scenario (validated) and the values of the swept fields.
#[derive(Debug, Clone)]
pub struct GridPoint {
    pub scenario: Scenario,
    pub values: Vec<String>,
}

/// The whole study and this machine's share of it.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The scenario before any `--set`.
    pub base: Scenario,
    pub axes: Vec<Axis>,
    pub points: Vec<GridPoint>,
    pub seeds: (u64, u64),
    pub shard: Shard,
    pub keep: Keep,
}

/// One run of the study.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunId {
    pub index: u64,
    pub point: usize,
    pub seed: u64,
}

/// Most grid points a study may have (each point's scenario is held in memory).
pub const MAX_POINTS: usize = 100_000;

impl Plan {
    /// Builds every grid point by writing its values into the base scenario's TOML and
    /// validating the result exactly as a scenario file is (errors name field and value).
    pub fn new(
        base: Scenario,
        file: &Path,
        axes: Vec<Axis>,
        seeds: (u64, u64),
        shard: Shard,
        keep: Keep,
    ) -> Result<Plan, PlanError> {
        for (i, axis) in axes.iter().enumerate() {
            if let Some(again) = axes[i + 1..].iter().find(|other| other.path == axis.path) {
                return Err(PlanError::FieldTwice {
                    field: axis.field.clone(),
                    first: axis.values.join(","),
                    again: again.values.join(","),
                });
            }
        }
        let count = axes
            .iter()
            .try_fold(1usize, |n, a| n.checked_mul(a.values.len()))
            .filter(|n| *n <= MAX_POINTS)
            .ok_or(PlanError::TooManyPoints)?;
        let root = toml::Value::try_from(&base).map_err(|e| PlanError::Toml(e.to_string()))?;
        let mut points = Vec::with_capacity(count);
        for p in 0..count {
            let choice = Self::choice(&axes, p);
            let mut value = root.clone();
            for (axis, &v) in axes.iter().zip(&choice) {
                axis.apply(&mut value, v)
                    .ok_or_else(|| PlanError::NoSuchElement {
                        field: axis.field.clone(),
                        file: file.to_path_buf(),
                    })?;
            }
            let scenario = Scenario::from_value(value, file).map_err(|error: ConfigError| {
                let culprit = axes
                    .iter()
                    .zip(&choice)
                    .find(|(a, _)| {
                        error.field.starts_with(&a.field) || a.field.starts_with(&error.field)
                    })
                    .map(|(a, &v)| format!("{}={}", a.field, a.values[v]));
                PlanError::Point { culprit, error }
            })?;
            let values = axes.iter().zip(&choice).map(|(a, &v)| a.values[v].clone());
            points.push(GridPoint {
                scenario,
                values: values.collect(),
            });
        }
        Ok(Plan {
            base,
            axes,
            points,
            seeds,
            shard,
            keep,
        })
    }

    /// The value index of each axis at grid point `p` (the first axis varies slowest).
    fn choice(axes: &[Axis], mut p: usize) -> Vec<usize> {
        let mut choice = vec![0; axes.len()];
        for (c, axis) in choice.iter_mut().zip(axes).rev() {
            *c = p % axis.values.len();
            p /= axis.values.len();
        }
        choice
    }

    pub fn seed_count(&self) -> u64 {
        self.seeds.1 - self.seeds.0 + 1
    }

    /// Runs of the whole study (saturating: a range of 2^64 seeds is refused by the disk check).
    pub fn total(&self) -> u64 {
        self.seed_count().saturating_mul(self.points.len() as u64)
    }

    /// Runs of this shard.
    pub fn share(&self) -> u64 {
        self.shard.share(self.total())
    }

    /// The run with study index `index`.
    pub fn run(&self, index: u64) -> RunId {
        let n = self.seed_count();
        RunId {
            index,
            point: (index / n) as usize,
            seed: self.seeds.0 + index % n,
        }
    }

    /// This shard's `j`-th run.
    pub fn shard_run(&self, j: u64) -> RunId {
        self.run(self.shard.run_index(j))
    }

    /// The run is kept because it comes first (see [`Keep::first_count`]).
    pub fn kept_first(&self, run: RunId) -> bool {
        let rank = (run.seed - self.seeds.0).saturating_mul(self.points.len() as u64);
        rank.saturating_add(run.point as u64) < self.keep.first_count()
    }

    /// The name of a run's folder inside the sweep folder.
    pub fn folder_name(&self, run: RunId) -> String {
        if self.axes.is_empty() {
            format!("seed-{}", run.seed)
        } else {
            format!("point-{}-seed-{}", run.point, run.seed)
        }
    }

    /// The swept fields' values of a grid point, e.g. `controller.kind=nominal, ...`.
    pub fn describe_point(&self, point: usize) -> String {
        let pairs = self.axes.iter().zip(&self.points[point].values);
        let pairs: Vec<String> = pairs.map(|(a, v)| format!("{}={v}", a.field)).collect();
        pairs.join(", ")
    }
}

/// `sweep.toml`: the study a sweep folder holds, so that `--resume` can check it is the same
/// and `sim merge` can rebuild the plan.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyFile {
    /// Inclusive range `A-B`.
    pub seeds: String,
    /// The `--set` arguments, in order.
    pub set: Vec<String>,
    /// `--keep N`, or "all".
    pub keep: String,
    /// `I/N` when this folder is one shard of the study.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub shard: Option<String>,
    /// Runs of the whole study.
    pub runs: u64,
    /// The scenario before any `--set` (each run's folder has its own `scenario.toml`).
    pub scenario: Scenario,
}

/// Parses `A-B`, or `N` (the one seed N, as `N-N`).
pub fn parse_seed_range(text: &str) -> Result<(u64, u64), PlanError> {
    let (a, b) = match text.split_once('-') {
        Some(range) => range,
        None if text.trim().parse::<u64>().is_ok() => (text, text),
        None => {
            return Err(PlanError::SeedRange {
                text: text.to_string(),
            });
        }
    };
    let parse = |s: &str| {
        s.trim().parse::<u64>().map_err(|error| PlanError::Seed {
            seed: s.to_string(),
            text: text.to_string(),
            error,
        })
    };
    let (a, b) = (parse(a)?, parse(b)?);
    if a > b {
        return Err(PlanError::SeedOrder {
            text: text.to_string(),
        });
    }
    Ok((a, b))
}

/// Parses `--keep N` or `all`.
pub fn parse_keep(text: &str) -> Result<Keep, PlanError> {
    match text {
        "all" => Ok(Keep::All),
        n => n.parse().map(Keep::Count).map_err(|_| PlanError::Keep {
            text: text.to_string(),
        }),
    }
}

impl Plan {
    /// The study as `sweep.toml` holds it.
    pub fn study_file(&self) -> StudyFile {
        let set = self
            .axes
            .iter()
            .map(|a| format!("{}={}", a.field, a.values.join(",")));
        StudyFile {
            seeds: format!("{}-{}", self.seeds.0, self.seeds.1),
            set: set.collect(),
            keep: self.keep.to_string(),
            shard: (self.shard != Shard::WHOLE).then(|| self.shard.to_string()),
            runs: self.total(),
            scenario: self.base.clone(),
        }
    }

    /// Rebuilds the plan a `sweep.toml` describes (`file` names it in errors).
    pub fn from_study(study: &StudyFile, file: &Path) -> Result<Plan, PlanError> {
        let axes = study
            .set
            .iter()
            .map(|s| Axis::parse(s))
            .collect::<Result<_, _>>()?;
        let shard = study
            .shard
            .as_deref()
            .map_or(Ok(Shard::WHOLE), Shard::parse)?;
        let seeds = parse_seed_range(&study.seeds)?;
        let keep = parse_keep(&study.keep)?;
        Plan::new(study.scenario.clone(), file, axes, seeds, shard, keep)
    }
}

/// Reads a folder's `sweep.toml`.
pub fn read_study(path: &PathBuf) -> Result<StudyFile, PlanError> {
    let text = std::fs::read_to_string(path).map_err(|error| PlanError::ReadStudy {
        path: path.clone(),
        error,
    })?;
    toml::from_str(&text).map_err(|e| PlanError::StudyFile {
        path: path.clone(),
        message: e.message().to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> Scenario {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/paper.toml");
        Scenario::load(&path).expect("paper.toml loads")
    }

    /// The plan of a grid on paper.toml, or its error's message.
    fn plan(set: &[&str]) -> Result<Plan, String> {
        let axes = set
            .iter()
            .map(|s| Axis::parse(s))
            .collect::<Result<_, _>>()
            .map_err(|e| e.to_string())?;
        let file = Path::new("paper.toml");
        Plan::new(paper(), file, axes, (0, 9), Shard::WHOLE, Keep::Count(4))
            .map_err(|e| e.to_string())
    }

    #[test]
    fn a_grid_writes_each_value_at_its_path() {
        let p = plan(&[
            "controller.kind=adaptive,nominal",
            "plant.model_changes[0].period_scale=1.25,2",
        ])
        .expect("a valid grid");
        assert_eq!(p.points.len(), 4);
        assert_eq!(p.total(), 40);
        let scales: Vec<f64> = p
            .points
            .iter()
            .map(|g| g.scenario.plant.model_changes[0].period_scale)
            .collect();
        assert_eq!(scales, [1.25, 2.0, 1.25, 2.0]);
        assert_eq!(p.points[2].scenario.controller.kind.as_str(), "nominal");
        assert_eq!(p.points[3].values, ["nominal", "2"]);
        assert_eq!(
            p.run(25),
            RunId {
                index: 25,
                point: 2,
                seed: 5
            }
        );
    }

    #[test]
    fn an_invalid_value_is_named_with_its_field() {
        let e = plan(&["controller.poles[0]=-0.4,1.5"]).unwrap_err();
        assert!(
            e.contains("controller.poles[0]") && e.contains("1.5"),
            "{e}"
        );
        let e = plan(&["controller.polez=1"]).unwrap_err();
        assert!(e.contains("polez"), "{e}");
        let e = plan(&["plant.model_changes[3].period_scale=2"]).unwrap_err();
        assert!(e.contains("model_changes[3]"), "{e}");
        let e = plan(&["controller.ekf.p0=five"]).unwrap_err();
        assert!(e.contains("controller.ekf.p0") && e.contains("five"), "{e}");
        assert!(plan(&["controller.poles=[1,2]"]).is_err());
    }

    #[test]
    fn bad_flags_are_typed_and_named_in_their_message() {
        let error = Axis::parse("seed=1,2").unwrap_err();
        assert!(matches!(error, PlanError::SeedIsSwept { .. }), "{error:?}");
        assert_eq!(
            error.to_string(),
            "--set seed=1,2: the seed is swept by --seeds"
        );
        let error = parse_seed_range("5-3").unwrap_err();
        assert!(matches!(error, PlanError::SeedOrder { .. }), "{error:?}");
        assert_eq!(
            error.to_string(),
            "`5-3`: the first seed is larger than the last"
        );
        let error = parse_seed_range("0-x").unwrap_err();
        assert!(error.to_string().starts_with("`x` in `0-x`: "), "{error}");
        assert_eq!(parse_seed_range("3").unwrap(), (3, 3), "one seed");
        assert_eq!(
            parse_seed_range("x").unwrap_err().to_string(),
            "`x` is not a range A-B nor one seed N"
        );
        let error = plan(&["plant.model_changes[3].period_scale=2"]).unwrap_err();
        assert_eq!(
            error,
            "--set plant.model_changes[3].period_scale: paper.toml: field \
             `plant.model_changes[3].period_scale`: no such element in the scenario"
        );
    }

    #[test]
    fn shards_partition_the_study() {
        let shards: Vec<Shard> = (0..3).map(|i| Shard { index: i, count: 3 }).collect();
        let mut seen: Vec<u64> = shards
            .iter()
            .flat_map(|s| (0..s.share(10)).map(|j| s.run_index(j)))
            .collect();
        seen.sort_unstable();
        assert_eq!(seen, (0..10).collect::<Vec<_>>());
        assert!(Shard::parse("3/3").is_err() && Shard::parse("1/3").is_ok());
    }

    #[test]
    fn the_first_seeds_of_every_point_are_kept_first() {
        let p = plan(&["plant.model_changes[0].period_scale=1.25,2,3"]).unwrap();
        let kept: Vec<(usize, u64)> = (0..p.total())
            .map(|i| p.run(i))
            .filter(|r| p.kept_first(*r))
            .map(|r| (r.point, r.seed))
            .collect();
        assert_eq!(kept, [(0, 0), (1, 0)]);
    }
}
