//! `figure.png`: the paper's Figure 1 redrawn from one run, panel for panel, plus the commands.
//!
//! (a)-(c) e1, e2, e3 over the run, (d) three weights, (e) the path in the x-y plane on the
//! reference, (f) the learning phase magnified, (g) mean diag(P) on a log axis, (h) the other
//! controller on the same seed (the non-adaptive one of Corradini et al. 2003 when this run is
//! adaptive: its divergence after the model change is the paper's point), and v, ω.

use std::io;
use std::path::Path;

use super::canvas::{
    self, Area, Axes, Curve, DrawResult, ERROR_COLORS, GREY, INK, Mark, PURPLE, RED, Stroke,
};
use crate::config::{ControllerKind, EstimatorKind, Scenario, seconds_to_tick};
use crate::paper::flags;
use crate::run::sim;
use crate::run::summary::{Summary, SummaryBuilder};
use crate::run::trace::TraceRow;

/// Width and height of `figure.png` in pixels.
pub const SIZE: (u32, u32) = (1800, 1560);
const HEADER_HEIGHT: u32 = 96;
/// Length of the magnified learning phase, panel (f).
const LEARNING_WINDOW_S: f64 = 1.0;
const ERROR_NAMES: [&str; 3] = ["e1 [m]", "e2 [m]", "e3 [rad]"];
/// The weights of `AdaptiveController::tracked_weights`, as in `weights.csv`.
const WEIGHT_NAMES: [&str; 3] = [
    "w_f 1,1 (NN_f output weight)",
    "s_f,1 first entry (NN_f hidden)",
    "w_G 11 (NN_G output weight)",
];

/// Everything the panels are drawn from.
struct Run<'a> {
    scenario: &'a Scenario,
    rows: &'a [TraceRow],
    tracked_weights: &'a [[f64; 3]],
    summary: Summary,
    /// Panel (h): the other controller on the same seed.
    other_kind: ControllerKind,
    other_rows: Vec<TraceRow>,
}

/// Writes `figure.png` for a run of `scenario` on `seed`. `rows` and `tracked_weights` may
/// stop early (a diverged or interrupted run). Panel (h) runs the other controller in process.
pub fn write_figure(
    path: &Path,
    scenario: &Scenario,
    seed: u64,
    rows: &[TraceRow],
    tracked_weights: &[[f64; 3]],
) -> io::Result<()> {
    let other_kind = match scenario.controller.kind {
        ControllerKind::Adaptive => ControllerKind::Nominal,
        ControllerKind::Nominal => ControllerKind::Adaptive,
    };
    let mut other = scenario.clone();
    other.controller.kind = other_kind;
    let mut summary = SummaryBuilder::new(scenario, seed);
    for row in rows {
        summary.push(row, None);
    }
    let run = Run {
        scenario,
        rows,
        tracked_weights,
        summary: summary.finish(),
        other_kind,
        other_rows: sim::run(&other, seed).rows,
    };
    canvas::write_png(path, SIZE, |root| draw(root, &run))
}

fn draw(root: &Area, run: &Run) -> DrawResult {
    let (header, body) = root.split_vertically(HEADER_HEIGHT);
    draw_header(&header, run)?;
    let panels = body.split_evenly((3, 3));
    let duration = run.scenario.timing.duration_s;
    let marks = marks(run.scenario, run.rows);
    for (i, letter) in ["(a)", "(b)", "(c)"].into_iter().enumerate() {
        let title = format!(
            "{letter} e{}: {} error",
            i + 1,
            ["longitudinal", "lateral", "heading"][i]
        );
        // One curve: the title and the axis name it, no legend.
        let curve = Curve {
            label: String::new(),
            ..error_curve(run.rows, i, f64::INFINITY)
        };
        time_panel(
            &panels[i],
            &title,
            ERROR_NAMES[i],
            duration,
            &[curve],
            &marks,
        )?;
    }
    weights_panel(&panels[3], run)?;
    path_panel(&panels[4], run)?;
    let learning = (0..3)
        .map(|i| error_curve(run.rows, i, LEARNING_WINDOW_S))
        .collect::<Vec<_>>();
    time_panel(
        &panels[5],
        &format!("(f) learning phase magnified: first {LEARNING_WINDOW_S} s"),
        "e1, e2 [m];  e3 [rad]",
        LEARNING_WINDOW_S.min(duration),
        &learning,
        &[],
    )?;
    covariance_panel(&panels[6], run)?;
    other_controller_panel(&panels[7], run)?;
    commands_panel(&panels[8], run)
}

/// The weight estimator and its tuning, as the figure's title names it.
fn estimator_title(c: &crate::config::ControllerConfig) -> String {
    let noise = |q: f64| {
        if q > 0.0 {
            format!(", Q = {q:e}·I")
        } else {
            String::new()
        }
    };
    match c.estimator {
        EstimatorKind::Ekf => format!("EKF, P0 = {}·I{}", c.ekf.p0, noise(c.ekf.process_noise)),
        EstimatorKind::Ukf => format!(
            "square-root UKF, α = {}, β = {}, κ = {}, P0 = {}·I{}",
            c.ukf.alpha,
            c.ukf.beta,
            c.ukf.kappa,
            c.ukf.p0,
            noise(c.ukf.process_noise)
        ),
    }
}

fn draw_header(area: &Area, run: &Run) -> DrawResult {
    let s = run.scenario;
    let kind = match s.controller.kind {
        ControllerKind::Adaptive => format!("adaptive ({})", estimator_title(&s.controller)),
        ControllerKind::Nominal => super::controller_name(s.controller.kind.as_str()).to_string(),
    };
    area.draw_text(
        &format!(
            "Bugeja & Fabri (2005), Figure 1, from this run: {kind} controller, seed {}",
            run.summary.seed
        ),
        &canvas::bold(26.0),
        (24, 12),
    )?;
    let change = s.plant.model_changes.first().map_or_else(
        || "no model change".to_string(),
        |c| {
            let outside = if c.at_s >= s.timing.duration_s {
                " (after this run's end)"
            } else {
                ""
            };
            format!(
                "model change T → {} T at {} s{outside}",
                c.period_scale, c.at_s
            )
        },
    );
    let [l1, l2, l3] = s.controller.poles;
    area.draw_text(
        &format!(
            "T = {} ms, {} s, reference eq (37), noise R = {:e}·I, {change}, poles ({l1}, {l2}, {l3})",
            s.timing.period_s * 1e3,
            s.timing.duration_s,
            s.plant.noise_variance
        ),
        &canvas::text(18.0),
        (24, 46),
    )?;
    area.draw_text(&verdict(&run.summary), &canvas::text(18.0), (24, 70))?;
    Ok(())
}

/// One line on how the run went, from its summary.
fn verdict(s: &Summary) -> String {
    let outcome = &s.verdict;
    let rms = |v: Option<[f64; 3]>| {
        v.map_or("-".to_string(), |[a, b, c]| {
            format!("{a:.4} m, {b:.4} m, {c:.4} rad")
        })
    };
    format!(
        "{} of {} ticks: {outcome};  RMS e before the change: {};  after: {}",
        s.ticks,
        s.ticks_planned,
        rms(s.rms_e_before_change),
        rms(s.rms_e_after_change)
    )
}

/// The model change (if the run got to it) and the divergence of `rows` (if any), as vertical
/// marks.
fn marks(scenario: &Scenario, rows: &[TraceRow]) -> Vec<Mark> {
    let change = scenario
        .first_change_tick()
        .filter(|&k| rows.last().is_some_and(|last| last.tick >= k))
        .map(|k| Mark {
            at: k as f64 * scenario.timing.period_s,
            label: format!("T → {} T", scenario.plant.model_changes[0].period_scale),
            color: GREY,
        });
    let divergence = rows
        .iter()
        .find(|r| r.flags & flags::DIVERGED != 0)
        .map(|r| Mark {
            at: r.t,
            label: format!("diverged {:.2} s", r.t),
            color: RED,
        });
    change.into_iter().chain(divergence).collect()
}

fn error_curve(rows: &[TraceRow], i: usize, until_s: f64) -> Curve {
    Curve::new(
        ERROR_NAMES[i].split(' ').next().unwrap_or_default(),
        ERROR_COLORS[i],
        Stroke::Solid,
        rows.iter()
            .take_while(|r| r.t <= until_s)
            .map(|r| (r.t, r.e[i])),
    )
}

/// Curves over t in [0, duration] with a linear y axis fitted to them.
fn time_panel(
    area: &Area,
    title: &str,
    y_desc: &str,
    duration: f64,
    curves: &[Curve],
    marks: &[Mark],
) -> DrawResult {
    let values = curves.iter().flat_map(|c| c.points.iter().map(|p| p.1));
    let Some(span) = canvas::span(values) else {
        return canvas::note_panel(area, title, "n/a: no samples");
    };
    let axes = Axes {
        title,
        x_desc: "t [s]",
        y_desc,
    };
    let y = canvas::padded(canvas::headroom(span, area, curves));
    canvas::panel(area, &axes, 0.0..duration, y, None, curves, marks)
}

/// (d): three weights over time.
fn weights_panel(area: &Area, run: &Run) -> DrawResult {
    let title = "(d) three weights of the networks";
    if run.scenario.controller.kind == ControllerKind::Nominal {
        return canvas::note_panel(
            area,
            title,
            "n/a: the non-adaptive controller has no weights",
        );
    }
    let curves: Vec<Curve> = (0..3)
        .map(|i| {
            Curve::new(
                WEIGHT_NAMES[i],
                [ERROR_COLORS[0], RED, PURPLE][i],
                Stroke::Solid,
                run.rows
                    .iter()
                    .zip(run.tracked_weights)
                    .map(|(r, w)| (r.t, w[i])),
            )
        })
        .collect();
    time_panel(
        area,
        title,
        "weight",
        run.scenario.timing.duration_s,
        &curves,
        &marks(run.scenario, run.rows),
    )
}

/// (e): the robot's path on the reference, equal scales on x and y.
fn path_panel(area: &Area, run: &Run) -> DrawResult {
    let title = "(e) path in the x-y plane";
    let reference = Curve::new(
        "reference, eq (37)",
        INK,
        Stroke::Dashed,
        run.rows
            .iter()
            .map(|r| (r.reference.pose.x, r.reference.pose.y)),
    );
    let robot = Curve::new(
        "robot",
        ERROR_COLORS[0],
        Stroke::Solid,
        run.rows.iter().map(|r| (r.pose.x, r.pose.y)),
    );
    let curves = [reference, robot];
    let points = || curves.iter().flat_map(|c| c.points.iter());
    let (Some(xs), Some(ys)) = (
        canvas::span(points().map(|p| p.0)),
        canvas::span(points().map(|p| p.1)),
    ) else {
        return canvas::note_panel(area, title, "n/a: no samples");
    };
    let (x, y) = equal_scales(
        canvas::padded(xs),
        canvas::padded(canvas::headroom(ys, area, &curves)),
        canvas::plot_size(area),
    );
    let axes = Axes {
        title,
        x_desc: "x [m]",
        y_desc: "y [m]",
    };
    canvas::panel(area, &axes, x, y, None, &curves, &[])
}

/// Widens the narrower of two ranges so one metre is as long on x as on y.
fn equal_scales(
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
    (width_px, height_px): (f64, f64),
) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    let per_px = ((x.end - x.start) / width_px).max((y.end - y.start) / height_px);
    let widen = |r: std::ops::Range<f64>, px: f64| {
        let (mid, half) = (0.5 * (r.start + r.end), 0.5 * per_px * px);
        mid - half..mid + half
    };
    (widen(x, width_px), widen(y, height_px))
}

/// (g): mean of diag(P) on a log axis: the EKF's uncertainty about the weights.
fn covariance_panel(area: &Area, run: &Run) -> DrawResult {
    let title = "(g) mean of diag(P): weight uncertainty";
    let curve = Curve::new(
        "",
        PURPLE,
        Stroke::Solid,
        run.rows
            .iter()
            .filter(|r| r.p_mean_diag > 0.0)
            .map(|r| (r.t, r.p_mean_diag)),
    );
    let Some((lo, hi)) = canvas::span(curve.points.iter().map(|p| p.1)) else {
        let note = match run.scenario.controller.kind {
            ControllerKind::Nominal => "n/a: the non-adaptive controller has no EKF",
            ControllerKind::Adaptive => "n/a: no samples",
        };
        return canvas::note_panel(area, title, note);
    };
    let axes = Axes {
        title,
        x_desc: "t [s]",
        y_desc: "mean diag(P)  (log scale)",
    };
    let y = canvas::log_axis(lo, hi);
    let duration = run.scenario.timing.duration_s;
    let marks = marks(run.scenario, run.rows);
    let format = Some(canvas::log_label as fn(&f64) -> String);
    canvas::panel(area, &axes, 0.0..duration, y, format, &[curve], &marks)
}

/// (h): e1, e2, e3 of the other controller on the same seed, with its divergence marked.
fn other_controller_panel(area: &Area, run: &Run) -> DrawResult {
    let title = match run.other_kind {
        ControllerKind::Nominal => "(h) non-adaptive controller, same seed",
        ControllerKind::Adaptive => "(h) adaptive controller, same seed (comparison)",
    };
    let curves: Vec<Curve> = (0..3)
        .map(|i| error_curve(&run.other_rows, i, f64::INFINITY))
        .collect();
    time_panel(
        area,
        title,
        "e1, e2 [m];  e3 [rad]",
        run.scenario.timing.duration_s,
        &curves,
        &marks(run.scenario, &run.other_rows),
    )
}

/// The commands u = (v, ω). The y axis fits the values after the learning phase; the first
/// untrained ticks' peaks run off the scale (the title says so).
fn commands_panel(area: &Area, run: &Run) -> DrawResult {
    let curves = [
        Curve::new(
            "v [m/s]",
            ERROR_COLORS[0],
            Stroke::Solid,
            run.rows.iter().map(|r| (r.t, r.command.v)),
        ),
        Curve::new(
            "ω [rad/s]",
            RED,
            Stroke::Solid,
            run.rows.iter().map(|r| (r.t, r.command.w)),
        ),
    ];
    let scenario = run.scenario;
    let settled_tick = seconds_to_tick(
        scenario.evaluation.bounded_after_s,
        scenario.timing.period_s,
    );
    let all = || curves.iter().flat_map(|c| c.points.iter());
    let settled = canvas::span(
        run.rows
            .iter()
            .filter(|r| r.tick >= settled_tick)
            .flat_map(|r| [r.command.v, r.command.w]),
    );
    let Some(full) = canvas::span(all().map(|p| p.1)) else {
        return canvas::note_panel(area, "commands v, ω", "n/a: no samples");
    };
    let span = settled.unwrap_or(full);
    let title = if span == full {
        "commands v, ω".to_string()
    } else {
        format!(
            "commands v, ω (peaks before {} s off scale)",
            scenario.evaluation.bounded_after_s
        )
    };
    let axes = Axes {
        title: &title,
        x_desc: "t [s]",
        y_desc: "v [m/s],  ω [rad/s]",
    };
    let marks = marks(scenario, run.rows);
    let y = canvas::padded(canvas::headroom(span, area, &curves));
    let x = 0.0..scenario.timing.duration_s;
    canvas::panel(area, &axes, x, y, None, &curves, &marks)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn short_paper_scenario() -> Scenario {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/paper.toml");
        let mut scenario = Scenario::load(&path).expect("paper.toml loads");
        scenario.timing.duration_s = 3.0;
        scenario.plant.model_changes[0].at_s = 1.5;
        scenario
    }

    #[test]
    fn draws_full_partial_empty_and_nominal_runs() {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let adaptive = short_paper_scenario();
        let mut nominal = adaptive.clone();
        nominal.controller.kind = ControllerKind::Nominal;
        for (name, scenario, keep) in [
            ("full", &adaptive, usize::MAX),
            ("partial", &adaptive, 40),
            ("empty", &adaptive, 0),
            ("nominal", &nominal, usize::MAX),
        ] {
            let out = sim::run(scenario, 3);
            let n = keep.min(out.rows.len());
            let path = dir.path().join(format!("{name}.png"));
            write_figure(
                &path,
                scenario,
                3,
                &out.rows[..n],
                &out.tracked_weights[..n],
            )
            .unwrap_or_else(|e| panic!("{name}: {e}"));
            let bytes = std::fs::read(&path).expect("the figure exists");
            assert!(bytes.starts_with(b"\x89PNG"), "{name} is a PNG");
        }
    }

    #[test]
    fn the_model_change_is_marked_only_when_the_run_got_to_it() {
        let scenario = short_paper_scenario();
        let out = sim::run(&scenario, 3);
        let change_tick = scenario.first_change_tick().unwrap();
        let labels = |rows: &[TraceRow]| -> Vec<String> {
            marks(&scenario, rows)
                .into_iter()
                .map(|m| m.label)
                .collect()
        };
        assert_eq!(labels(&out.rows), ["T → 1.5 T"]);
        // A run that ended (or was cut, --duration) before the change: no line at its end.
        assert!(labels(&out.rows[..change_tick as usize]).is_empty());
        assert_eq!(labels(&out.rows[..=change_tick as usize]), ["T → 1.5 T"]);
        assert!(labels(&[]).is_empty());
    }

    #[test]
    fn equal_scales_give_one_metre_the_same_pixels() {
        let (x, y) = equal_scales(-2.0..2.0, -1.0..1.0, (800.0, 200.0));
        assert!(((x.end - x.start) / 800.0 - (y.end - y.start) / 200.0).abs() < 1e-12);
        assert_eq!((x, y), (-4.0..4.0, -1.0..1.0));
    }
}
