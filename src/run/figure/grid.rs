//! `sweep.png` of a parameter grid: the sweep's figures against a swept field, one curve per
//! combination of the other swept fields (e.g. per controller kind): the share of bounded and
//! of diverged runs, the median divergence time, and the median RMS e1 and e2 after the change.

use std::io;
use std::path::Path;

use plotters::style::RGBColor;

use super::canvas::Stroke;
use super::canvas::{self, Area, Axes, BLUE, Curve, DrawResult, GREEN, GREY, ORANGE, PURPLE, RED};

/// The figures of one grid point.
#[derive(Debug, Clone, PartialEq)]
pub struct GridStat {
    /// The swept field's value (or the grid point's number when no field is numeric).
    pub x: f64,
    pub runs: u64,
    pub bounded: u64,
    pub diverged: u64,
    pub median_diverged_at_s: Option<f64>,
    pub median_rms_after: [Option<f64>; 3],
}

/// The grid points that share the values of the other swept fields.
#[derive(Debug, Clone)]
pub struct GridSeries {
    /// Those values, e.g. `controller.kind=nominal` (empty when one field is swept).
    pub label: String,
    pub points: Vec<GridStat>,
}

/// A grid sweep: the field on the x axis and the series.
#[derive(Debug, Clone)]
pub struct GridSpread<'a> {
    pub x_field: &'a str,
    pub points: usize,
    pub seeds: u64,
    pub series: &'a [GridSeries],
}

const COLORS: [RGBColor; 6] = [BLUE, ORANGE, GREEN, RED, PURPLE, GREY];

/// Writes `sweep.png` for a grid sweep.
pub fn write_grid_figure(path: &Path, spread: &GridSpread) -> io::Result<()> {
    canvas::write_png(path, super::sweep::SIZE, |root| draw(root, spread))
}

fn draw(root: &Area, spread: &GridSpread) -> DrawResult {
    let (header, body) = root.split_vertically(64);
    let headline = format!(
        "Sweep over {} grid points x {} seeds, against {}",
        spread.points, spread.seeds, spread.x_field
    );
    header.draw_text(&headline, &canvas::bold(24.0), (24, 18))?;
    let panels = body.split_evenly((2, 2));
    let share = |n: fn(&GridStat) -> u64| {
        move |s: &GridStat| (s.runs > 0).then(|| n(s) as f64 / s.runs as f64)
    };
    let bounded = share(|s| s.bounded);
    let diverged = share(|s| s.diverged);
    let titles = [
        ("share of runs bounded", "bounded / runs"),
        ("share of runs diverged", "diverged / runs"),
        ("median time of divergence (diverged runs)", "t [s]"),
        ("median RMS e1 after the model change", "RMS e1 [m]"),
    ];
    figure_panel(&panels[0], spread, titles[0], &bounded, false)?;
    figure_panel(&panels[1], spread, titles[1], &diverged, false)?;
    let diverged_at = |s: &GridStat| s.median_diverged_at_s;
    figure_panel(&panels[2], spread, titles[2], &diverged_at, false)?;
    let rms_e1 = |s: &GridStat| s.median_rms_after[0];
    figure_panel(&panels[3], spread, titles[3], &rms_e1, true)
}

type Pick<'p> = &'p dyn Fn(&GridStat) -> Option<f64>;

fn curves(spread: &GridSpread, pick: Pick) -> Vec<Curve> {
    let mut curves = Vec::new();
    for (series, color) in spread.series.iter().zip(COLORS.iter().cycle()) {
        let points: Vec<(f64, f64)> = series
            .points
            .iter()
            .filter_map(|s| pick(s).map(|y| (s.x, y)))
            .collect();
        let stroke = if points.len() > 1 {
            Stroke::Solid
        } else {
            Stroke::Dots
        };
        curves.push(Curve::new(series.label.clone(), *color, stroke, points));
    }
    curves
}

fn x_span(spread: &GridSpread) -> Option<(f64, f64)> {
    canvas::span(
        spread
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.x)),
    )
}

/// The figure `pick` against the swept field, one curve per series; on a log y axis when
/// `log` (errors that span decades between bounded and diverged runs).
fn figure_panel(
    area: &Area,
    spread: &GridSpread,
    (title, y_desc): (&str, &str),
    pick: Pick,
    log: bool,
) -> DrawResult {
    let shown = |s: &GridStat| pick(s).filter(|v| !log || *v > 0.0);
    let curves = curves(spread, &shown);
    let ys = curves.iter().flat_map(|c| c.points.iter().map(|p| p.1));
    let (Some(x), Some(y)) = (x_span(spread), canvas::span(ys)) else {
        return canvas::note_panel(area, title, "n/a: no run has this figure");
    };
    let y_desc = if log {
        format!("{y_desc}  (log scale)")
    } else {
        y_desc.to_string()
    };
    let axes = Axes {
        title,
        x_desc: spread.x_field,
        y_desc: &y_desc,
    };
    let x = canvas::padded(x);
    if log {
        let format = Some(canvas::log_label as fn(&f64) -> String);
        let y = canvas::log_axis(y.0, y.1);
        canvas::panel(area, &axes, x, y, format, &curves, &[])
    } else {
        let y = canvas::padded(canvas::headroom(y, area, &curves));
        canvas::panel(area, &axes, x, y, None, &curves, &[])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_a_grid_with_two_series() {
        let stat = |x: f64, bounded| GridStat {
            x,
            runs: 4,
            bounded,
            diverged: 4 - bounded,
            median_diverged_at_s: (bounded < 4).then_some(13.0),
            median_rms_after: [Some(0.01 * x), None, None],
        };
        let series = [
            GridSeries {
                label: "controller.kind=adaptive".into(),
                points: vec![stat(1.5, 4), stat(2.0, 3)],
            },
            GridSeries {
                label: "controller.kind=nominal".into(),
                points: vec![stat(1.5, 0), stat(2.0, 0)],
            },
        ];
        let spread = GridSpread {
            x_field: "plant.model_changes[0].period_scale",
            points: 4,
            seeds: 4,
            series: &series,
        };
        canvas::assert_writes_a_png(|path| write_grid_figure(path, &spread), "draws");
    }
}
