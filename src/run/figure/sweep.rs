//! `sweep.png` of a sweep without a grid: how the seeds spread. Per seed, the RMS of e1, e2, e3
//! before and after the model change (log axes: a diverging seed is orders of magnitude off),
//! and when the run diverged (the non-adaptive controller's runs end a little after the change).

use std::io;
use std::path::Path;

use super::canvas::{self, Area, Axes, BLUE, Curve, DrawResult, GREY, ORANGE, RED, Stroke};

/// One seed's dot in the figure.
#[derive(Debug, Clone, PartialEq)]
pub struct SeedPoint {
    pub seed: u64,
    pub rms_before: Option<[f64; 3]>,
    pub rms_after: Option<[f64; 3]>,
    pub diverged_at_s: Option<f64>,
}

/// A sweep over seeds: its counts, and the seeds drawn (every `drawn_every`-th of them).
#[derive(Debug, Clone)]
pub struct SeedSpread<'a> {
    pub controller: &'a str,
    pub runs: u64,
    pub bounded: u64,
    pub diverged: u64,
    pub change_at_s: Option<f64>,
    pub points: &'a [SeedPoint],
    pub drawn_every: u64,
}

/// Width and height of `sweep.png` in pixels.
pub const SIZE: (u32, u32) = (1600, 1160);
const HEADER_HEIGHT: u32 = 64;

/// Writes `sweep.png` for a sweep over seeds.
pub fn write_sweep_figure(path: &Path, spread: &SeedSpread) -> io::Result<()> {
    canvas::write_png(path, SIZE, |root| draw(root, spread))
}

fn draw(root: &Area, spread: &SeedSpread) -> DrawResult {
    let summaries = spread.points;
    let (header, body) = root.split_vertically(HEADER_HEIGHT);
    header.draw_text(&headline(spread), &canvas::bold(24.0), (24, 18))?;
    let panels = body.split_evenly((2, 2));
    for (i, area) in panels.iter().take(3).enumerate() {
        rms_panel(area, summaries, spread.change_at_s, i)?;
    }
    divergence_panel(&panels[3], spread)
}

fn headline(spread: &SeedSpread) -> String {
    let n = spread.runs;
    let controller = super::controller_name(spread.controller);
    let drawn = match spread.drawn_every {
        1 => String::new(),
        k => format!(" (every {k}th seed drawn)"),
    };
    format!(
        "Sweep over {n} seeds, {controller} controller: bounded {}/{n}, diverged {}/{n}{drawn}",
        spread.bounded, spread.diverged
    )
}

/// Seeds on the x axis, with half a seed of room on each side.
fn seed_axis(summaries: &[SeedPoint]) -> std::ops::Range<f64> {
    let (lo, hi) = canvas::span(summaries.iter().map(|s| s.seed as f64)).unwrap_or((0.0, 0.0));
    lo - 0.5..hi + 0.5
}

/// RMS of e_{i+1} per seed, before and after the first model change.
fn rms_panel(area: &Area, summaries: &[SeedPoint], change: Option<f64>, i: usize) -> DrawResult {
    let unit = if i == 2 { "rad" } else { "m" };
    let title = format!("RMS e{} per seed", i + 1);
    let before_label = change.map_or("whole run".to_string(), |t| format!("before {t} s"));
    let after_label = change.map_or(String::new(), |t| format!("after {t} s (model change)"));
    let dots = |label: String, color, pick: fn(&SeedPoint) -> Option<[f64; 3]>| {
        Curve::new(
            label,
            color,
            Stroke::Dots,
            summaries
                .iter()
                .filter_map(|s| pick(s).map(|v| (s.seed as f64, v[i])))
                .filter(|p| p.1 > 0.0),
        )
    };
    let curves: Vec<Curve> = [
        dots(before_label, BLUE, |s| s.rms_before),
        dots(after_label, ORANGE, |s| s.rms_after),
    ]
    .into_iter()
    .filter(|c| !c.points.is_empty())
    .collect();
    let Some((lo, hi)) = canvas::span(curves.iter().flat_map(|c| c.points.iter().map(|p| p.1)))
    else {
        return canvas::note_panel(area, &title, "n/a: no finished seed");
    };
    let axes = Axes {
        title: &title,
        x_desc: "seed",
        y_desc: &format!("RMS e{} [{unit}]  (log scale)", i + 1),
    };
    let y = canvas::log_axis(lo, hi);
    let format = Some(canvas::log_label as fn(&f64) -> String);
    canvas::panel(area, &axes, seed_axis(summaries), y, format, &curves, &[])
}

/// When each seed's run diverged, with the model change as a horizontal line.
fn divergence_panel(area: &Area, spread: &SeedSpread) -> DrawResult {
    let summaries = spread.points;
    let title = "when each seed diverged";
    let diverged = Curve::new(
        "diverged at",
        RED,
        Stroke::Dots,
        summaries
            .iter()
            .filter_map(|s| s.diverged_at_s.map(|t| (s.seed as f64, t))),
    );
    if diverged.points.is_empty() {
        let note = format!(
            "no seed diverged ({} of {} seeds bounded)",
            spread.bounded, spread.runs
        );
        return canvas::note_panel(area, title, &note);
    }
    let x = seed_axis(summaries);
    let change = spread.change_at_s;
    let times = diverged.points.iter().map(|p| p.1).chain(change);
    let y = canvas::padded(canvas::span(times).unwrap_or((0.0, 1.0)));
    let mut curves = vec![diverged];
    if let Some(t) = change {
        let label = format!("model change {t} s");
        curves.push(Curve::new(
            label,
            GREY,
            Stroke::Dashed,
            [(x.start, t), (x.end, t)],
        ));
    }
    let axes = Axes {
        title,
        x_desc: "seed",
        y_desc: "t [s]",
    };
    canvas::panel(area, &axes, x, y, None, &curves, &[])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_an_empty_sweep() {
        let spread = SeedSpread {
            controller: "adaptive",
            runs: 0,
            bounded: 0,
            diverged: 0,
            change_at_s: None,
            points: &[],
            drawn_every: 1,
        };
        canvas::assert_writes_a_png(
            |path| write_sweep_figure(path, &spread),
            "an empty sweep still draws",
        );
    }
}
