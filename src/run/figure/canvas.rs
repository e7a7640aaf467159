//! What every figure shares: the embedded font, the palette, PNG output and the two kinds of
//! panel (curves on axes, or a note where a panel has nothing to show).

use std::error::Error;
use std::io::{self, BufWriter};
use std::ops::Range;
use std::path::Path;
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::coord::combinators::{BindKeyPoints, LogCoord, WithKeyPoints};
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::element::IntoDynElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{FontStyle, register_font};

use super::band::Band;
use crate::run::run_folder::{self, Open};

/// Rows drawn at a time (the figure is drawn once per band: a small buffer, not the whole picture).
const BAND_ROWS: u32 = 320;

pub type Area<'a> = DrawingArea<Band<'a>, Shift>;
pub type DrawResult = Result<(), Box<dyn Error>>;
/// A point of the bitmap, x right and y down.
type Pixel = (i32, i32);

const FONT_REGULAR: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");
const FONT_BOLD: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans-Bold.ttf");
/// The family every text style below names; registered with the embedded font.
const FAMILY: &str = "sans-serif";

pub const BLUE: RGBColor = RGBColor(31, 119, 180);
pub const ORANGE: RGBColor = RGBColor(255, 127, 14);
pub const GREEN: RGBColor = RGBColor(44, 160, 44);
pub const RED: RGBColor = RGBColor(214, 39, 40);
pub const PURPLE: RGBColor = RGBColor(148, 103, 189);
pub const GREY: RGBColor = RGBColor(110, 110, 110);
pub const INK: RGBColor = RGBColor(20, 20, 20);
/// e1, e2, e3 keep these colours in every panel.
pub const ERROR_COLORS: [RGBColor; 3] = [BLUE, ORANGE, GREEN];

// Pixels around and beside each panel's plotting area.
const MARGIN: u32 = 14;
const X_LABEL_AREA: u32 = 52;
const Y_LABEL_AREA: u32 = 84;
const CAPTION: u32 = 34;

fn register_fonts() -> io::Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        register_font(FAMILY, FontStyle::Normal, FONT_REGULAR).is_ok()
            && register_font(FAMILY, FontStyle::Bold, FONT_BOLD).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(io::Error::other("the embedded font does not parse"))
    }
}

pub fn text(size: f64) -> TextStyle<'static> {
    TextStyle::from((FAMILY, size).into_font()).color(&INK)
}

pub fn bold(size: f64) -> TextStyle<'static> {
    TextStyle::from((FAMILY, size, FontStyle::Bold).into_font()).color(&INK)
}

/// Draws a `width` × `height` picture with `draw` on white and writes it to `path` as an RGB PNG,
/// band by band ([`BAND_ROWS`] rows each, `draw` is called once per band).
pub fn write_png(
    path: &Path,
    (width, height): (u32, u32),
    draw: impl Fn(&Area) -> DrawResult,
) -> io::Result<()> {
    register_fonts()?;
    let drawing_failed = |e: Box<dyn Error>| io::Error::other(format!("drawing failed: {e}"));
    let in_path = |e: png::EncodingError| io::Error::other(format!("{}: {e}", path.display()));
    let file = run_folder::open_file(path, Open::Replace)?;
    let mut encoder = png::Encoder::new(BufWriter::new(file), width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    // zlib level 3 with per-row filters: a third of the size of the fastest setting, at a
    // tenth of the time of the default level (~30 ms for Figure 1).
    encoder.set_deflate_compression(png::DeflateCompression::Level(3));
    encoder.set_filter(png::Filter::Adaptive);
    let mut writer = encoder.write_header().map_err(in_path)?;
    let mut stream = writer.stream_writer().map_err(in_path)?;
    let mut pixels = Vec::new();
    for top in (0..height).step_by(BAND_ROWS as usize) {
        let rows = BAND_ROWS.min(height - top);
        pixels.clear();
        pixels.resize(width as usize * rows as usize * 3, 0u8);
        {
            let band = Band {
                inner: BitMapBackend::with_buffer(&mut pixels, (width, rows)),
                top: top as i32,
                size: (width, height),
            };
            let root = band.into_drawing_area();
            root.fill(&WHITE).map_err(|e| drawing_failed(e.into()))?;
            draw(&root).map_err(drawing_failed)?;
            root.present().map_err(|e| drawing_failed(e.into()))?;
        }
        io::Write::write_all(&mut stream, &pixels)?;
    }
    stream.finish().map_err(in_path)
}

/// How a curve is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stroke {
    Solid,
    Dashed,
    Dots,
}

/// One labelled curve of a panel; non-finite points are left out.
#[derive(Debug, Clone)]
pub struct Curve {
    pub label: String,
    pub color: RGBColor,
    pub stroke: Stroke,
    pub points: Vec<(f64, f64)>,
}

impl Curve {
    pub fn new(
        label: impl Into<String>,
        color: RGBColor,
        stroke: Stroke,
        points: impl IntoIterator<Item = (f64, f64)>,
    ) -> Self {
        Curve {
            label: label.into(),
            color,
            stroke,
            points: points
                .into_iter()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect(),
        }
    }
}

/// A labelled vertical line across a panel (the model change, a divergence).
#[derive(Debug, Clone)]
pub struct Mark {
    pub at: f64,
    pub label: String,
    pub color: RGBColor,
}

/// Title and axis descriptions of a panel.
pub struct Axes<'t> {
    pub title: &'t str,
    pub x_desc: &'t str,
    pub y_desc: &'t str,
}

/// Smallest and largest finite value, if any.
pub fn span(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// `lo..hi` widened by 6 % on each side (and opened up when it is a single value). A span too
/// wide for an f64 (ends near ±1.8e308) is narrowed to ±f64::MAX/4, so an axis's width and ticks
/// stay finite numbers.
pub fn padded((lo, hi): (f64, f64)) -> Range<f64> {
    const WIDEST: f64 = f64::MAX / 4.0;
    let width = hi - lo;
    let pad = if width > 1e-12 * hi.abs().max(lo.abs()).max(1e-300) {
        0.06 * width
    } else {
        0.1 * lo.abs().max(1e-3)
    };
    let (start, end) = (lo - pad, hi + pad);
    if (end - start).is_finite() {
        start..end
    } else {
        lo.max(-WIDEST)..hi.min(WIDEST)
    }
}

/// A tick label on a linear axis spanning `span`: as many decimals as the ticks need, no `-0`.
fn tick_label(value: f64, span: f64) -> String {
    let decimals = (-(span / 60.0).log10()).ceil().clamp(0.0, 12.0) as i32;
    let scale = 10f64.powi(decimals);
    format!("{}", (value * scale).round() / scale + 0.0)
}

/// A positive axis `lo..hi` on a log scale, widened to whole decades, with ticks at 1, 2, 5 ×
/// 10^k when it spans at most three decades (else at the decades) and grid lines at 1..9 × 10^k.
pub fn log_axis(lo: f64, hi: f64) -> WithKeyPoints<LogCoord<f64>> {
    let (first, last) = (
        lo.log10().floor() as i32,
        hi.log10().ceil().max(lo.log10().floor() + 1.0) as i32,
    );
    let multiples: &[f64] = if last - first <= 3 {
        &[1.0, 2.0, 5.0]
    } else {
        &[1.0]
    };
    let at = |steps: &[f64]| -> Vec<f64> {
        (first..=last)
            .flat_map(|k| steps.iter().map(move |m| m * 10f64.powi(k)))
            .filter(|v| *v <= 10f64.powi(last) * 1.000001)
            .collect()
    };
    let light: Vec<f64> = at(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]);
    let range: LogCoord<f64> = (10f64.powi(first)..10f64.powi(last)).log_scale().into();
    range
        .with_key_points(at(multiples))
        .with_light_points(light)
}

/// A tick label on a log axis: `0.02`, `5`, `1e-5`.
pub fn log_label(value: &f64) -> String {
    let v = *value;
    if (1e-3..1e4).contains(&v.abs()) {
        format!("{}", (v * 1e6).round() / 1e6)
    } else {
        format!("{v:.0e}")
    }
}

/// `lo..hi` raised at the top so that the legend of `curves` fits above the data (nothing to
/// raise when no curve has a label). For a linear axis; apply before [`padded`].
pub fn headroom((lo, hi): (f64, f64), area: &Area, curves: &[Curve]) -> (f64, f64) {
    let labels: Vec<&str> = curves.iter().map(|c| c.label.as_str()).collect();
    if labels.iter().all(|l| l.is_empty()) {
        return (lo, hi);
    }
    let share = (f64::from(legend_size(&labels).1) + 12.0) / plot_size(area).1.max(1.0);
    let share = share.min(0.5);
    (lo, hi + (hi - lo) * share / (1.0 - share))
}

/// Width and height in pixels of the plotting area [`panel`] leaves inside `area`.
pub fn plot_size(area: &Area) -> (f64, f64) {
    let (w, h) = area.dim_in_pixel();
    (
        w.saturating_sub(2 * MARGIN + Y_LABEL_AREA) as f64,
        h.saturating_sub(2 * MARGIN + X_LABEL_AREA + CAPTION) as f64,
    )
}

/// A panel's chart: x linear, y of the coordinate `Y` (linear or log).
type Chart<'c, 'a, Y> = ChartContext<'c, Band<'a>, Cartesian2d<RangedCoordf64, Y>>;

/// Curves on x-y axes with vertical marks, and a legend in the emptiest place. `y` is a range,
/// or a [`log_axis`] together with a `y_format` such as [`log_label`].
pub fn panel<Y>(
    area: &Area,
    axes: &Axes,
    x: Range<f64>,
    y: Y,
    y_format: Option<fn(&f64) -> String>,
    curves: &[Curve],
    marks: &[Mark],
) -> DrawResult
where
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let mut chart = ChartBuilder::on(area)
        .margin(MARGIN)
        .caption(axes.title, bold(21.0))
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(x, y)?;
    draw_mesh(&mut chart, axes, y_format)?;
    draw_marks(&mut chart, marks)?;
    draw_curves(&mut chart, curves)?;
    let labels: Vec<&str> = curves.iter().map(|c| c.label.as_str()).collect();
    if labels.iter().any(|l| !l.is_empty()) {
        draw_legend(&mut chart, &labels, curves, marks)?;
    }
    Ok(())
}

/// The grid, the tick labels (`y_format`'s on y, when given) and the axes' descriptions.
fn draw_mesh<Y>(
    chart: &mut Chart<Y>,
    axes: &Axes,
    y_format: Option<fn(&f64) -> String>,
) -> DrawResult
where
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let (x_range, y_range) = (chart.x_range(), chart.y_range());
    let x_span = x_range.end - x_range.start;
    let y_span = y_range.end - y_range.start;
    let x_label = move |v: &f64| tick_label(*v, x_span);
    let y_label = move |v: &f64| tick_label(*v, y_span);
    chart
        .configure_mesh()
        .x_desc(axes.x_desc)
        .y_desc(axes.y_desc)
        .label_style(text(15.0))
        .axis_desc_style(text(17.0))
        .bold_line_style(RGBColor(222, 222, 222))
        .light_line_style(RGBColor(244, 244, 244))
        .x_labels(7)
        .y_labels(6)
        .x_label_formatter(&x_label)
        .y_label_formatter(match &y_format {
            Some(format) => format,
            None => &y_label,
        })
        .draw()?;
    Ok(())
}

/// Each mark: a dashed vertical line across the panel, its label at the top.
fn draw_marks<Y: Ranged<ValueType = f64>>(chart: &mut Chart<Y>, marks: &[Mark]) -> DrawResult {
    let y_range = chart.y_range();
    for (i, mark) in marks.iter().enumerate() {
        let style = mark.color.stroke_width(2);
        chart.draw_series(DashedLineSeries::new(
            [(mark.at, y_range.start), (mark.at, y_range.end)],
            7,
            5,
            style,
        ))?;
        chart.draw_series(std::iter::once(
            EmptyElement::at((mark.at, y_range.end))
                + Text::new(
                    mark.label.clone(),
                    mark_label_offset(i),
                    text(15.0).color(&mark.color),
                ),
        ))?;
    }
    Ok(())
}

/// Each curve in its stroke, with its legend entry.
fn draw_curves<'c, 'a: 'c, Y: Ranged<ValueType = f64>>(
    chart: &mut Chart<'c, 'a, Y>,
    curves: &[Curve],
) -> DrawResult {
    for curve in curves {
        let color = curve.color;
        let points = curve.points.iter().copied();
        let series = match curve.stroke {
            // Segment by segment: plotters joins a thick polyline with unlimited miters, which
            // spike far out of the panel where a noisy curve turns back on itself.
            Stroke::Solid => chart.draw_series(
                curve
                    .points
                    .windows(2)
                    .map(|w| PathElement::new(w.to_vec(), color.stroke_width(2))),
            )?,
            Stroke::Dashed => {
                chart.draw_series(DashedLineSeries::new(points, 8, 5, color.stroke_width(2)))?
            }
            Stroke::Dots => chart.draw_series(points.map(|p| Circle::new(p, 4, color.filled())))?,
        };
        let stroke = curve.stroke;
        series
            .label(curve.label.clone())
            .legend(move |(x, y)| match stroke {
                Stroke::Dots => Circle::new((x + 11, y), 4, color.filled()).into_dyn(),
                Stroke::Solid | Stroke::Dashed => {
                    PathElement::new(vec![(x, y), (x + 22, y)], color.stroke_width(3)).into_dyn()
                }
            });
    }
    Ok(())
}

/// The legend of `labels`, in the place the curves and marks leave emptiest.
fn draw_legend<'c, 'a: 'c, Y: Ranged<ValueType = f64>>(
    chart: &mut Chart<'c, 'a, Y>,
    labels: &[&str],
    curves: &[Curve],
    marks: &[Mark],
) -> DrawResult {
    let y_range = chart.y_range();
    let mut ink: Vec<Pixel> = Vec::new();
    for curve in curves {
        let pixels = curve.points.iter().map(|p| chart.backend_coord(p));
        match curve.stroke {
            Stroke::Dots => ink.extend(pixels),
            Stroke::Solid | Stroke::Dashed => ink.extend(densified(pixels)),
        }
    }
    for (i, mark) in marks.iter().enumerate() {
        let ends = [(mark.at, y_range.start), (mark.at, y_range.end)];
        ink.extend(densified(ends.iter().map(|p| chart.backend_coord(p))));
        let (x, top) = chart.backend_coord(&(mark.at, y_range.end));
        let (w, h) = text(15.0).font.box_size(&mark.label).unwrap_or((0, 0));
        let (x0, y0) = (x + mark_label_offset(i).0, top + mark_label_offset(i).1);
        ink.extend(
            (0..=w as i32)
                .step_by(4)
                .flat_map(|dx| (0..=h as i32).step_by(4).map(move |dy| (x0 + dx, y0 + dy))),
        );
    }
    let (xs, ys) = chart.plotting_area().get_pixel_range();
    let position = emptiest_corner(&ink, (xs, ys), legend_size(labels));
    chart
        .configure_series_labels()
        .position(position)
        .label_font(text(15.0))
        .legend_area_size(LEGEND_KEY)
        .background_style(WHITE.mix(0.88))
        .border_style(RGBColor(190, 190, 190))
        .margin(LEGEND_MARGIN)
        .draw()?;
    Ok(())
}

/// Where the label of the `i`th mark starts, from the top of its line: stacked downwards.
fn mark_label_offset(i: usize) -> Pixel {
    (5, 4 + 20 * i as i32)
}

const LEGEND_KEY: u32 = 30;
const LEGEND_MARGIN: u32 = 8;

/// Pixel size of the legend box plotters draws for `labels` (see `SeriesLabelStyle::draw`).
fn legend_size(labels: &[&str]) -> (i32, i32) {
    let font = text(15.0).font;
    let (mut w, mut h) = (0, 0);
    for label in labels {
        let (lw, lh) = font.box_size(label).unwrap_or((8 * label.len() as u32, 15));
        w = w.max(lw as i32);
        h += (lh as i32).max(15) + 4;
    }
    (
        w + (LEGEND_KEY + 2 * LEGEND_MARGIN) as i32,
        h + 2 * LEGEND_MARGIN as i32,
    )
}

/// The pixels of a polyline, at most 6 px apart.
fn densified(points: impl Iterator<Item = Pixel>) -> Vec<Pixel> {
    let mut out: Vec<Pixel> = Vec::new();
    for p in points {
        if let Some(&q) = out.last() {
            let steps = ((p.0 - q.0).abs().max((p.1 - q.1).abs()) / 6).min(400);
            for s in 1..steps {
                out.push((q.0 + (p.0 - q.0) * s / steps, q.1 + (p.1 - q.1) * s / steps));
            }
        }
        out.push(p);
    }
    out
}

/// The legend place (of eight around the edges of the plotting area) that covers the fewest
/// of `ink`'s pixels; ties go to the first in reading preference (upper right first).
fn emptiest_corner(
    ink: &[Pixel],
    (xs, ys): (Range<i32>, Range<i32>),
    (w, h): (i32, i32),
) -> SeriesLabelPosition {
    use SeriesLabelPosition::*;
    let (left, right) = (xs.start + 5, xs.end - w - 5);
    let (top, bottom) = (ys.start + 5, ys.end - h - 5);
    let (centre_x, centre_y) = ((xs.start + xs.end - w) / 2, (ys.start + ys.end - h) / 2);
    let candidates = [
        (UpperRight, right, top),
        (UpperLeft, left, top),
        (LowerRight, right, bottom),
        (LowerLeft, left, bottom),
        (UpperMiddle, centre_x, top),
        (LowerMiddle, centre_x, bottom),
        (MiddleRight, right, centre_y),
        (MiddleLeft, left, centre_y),
    ];
    let covered = |x0: i32, y0: i32| {
        ink.iter()
            .filter(|(x, y)| (x0..x0 + w).contains(x) && (y0..y0 + h).contains(y))
            .count()
    };
    candidates
        .into_iter()
        .map(|(position, x0, y0)| (covered(x0, y0), position))
        .min_by_key(|(count, _)| *count)
        .map_or(UpperRight, |(_, position)| position)
}

/// A titled, framed panel that says why it shows no curves.
pub fn note_panel(area: &Area, title: &str, note: &str) -> DrawResult {
    let inner = area.margin(MARGIN, MARGIN, MARGIN, MARGIN);
    let (w, h) = inner.dim_in_pixel();
    inner.draw_text(
        title,
        &bold(21.0).pos(Pos::new(HPos::Center, VPos::Top)),
        (w as i32 / 2, 4),
    )?;
    inner.draw(&Rectangle::new(
        [
            (Y_LABEL_AREA as i32, CAPTION as i32),
            (w as i32 - 1, (h - X_LABEL_AREA) as i32),
        ],
        RGBColor(200, 200, 200).stroke_width(1),
    ))?;
    inner.draw_text(
        note,
        &text(18.0)
            .color(&GREY)
            .pos(Pos::new(HPos::Center, VPos::Center)),
        (
            ((Y_LABEL_AREA + w) / 2) as i32,
            ((CAPTION + h - X_LABEL_AREA) / 2) as i32,
        ),
    )?;
    Ok(())
}

/// A test's check of a figure writer: `write` draws into a file of a new folder (or panics
/// with `what`), and the file is a PNG.
#[cfg(test)]
pub(super) fn assert_writes_a_png(write: impl FnOnce(&Path) -> io::Result<()>, what: &str) {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let path = dir.path().join("sweep.png");
    write(&path).expect(what);
    assert!(
        std::fs::read(&path)
            .expect("written")
            .starts_with(b"\x89PNG")
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn span_skips_non_finite_values() {
        assert_eq!(
            span([f64::NAN, 2.0, -1.0, f64::INFINITY]),
            Some((-1.0, 2.0))
        );
        assert_eq!(span([f64::NAN]), None);
    }

    #[test]
    fn padded_keeps_the_widest_spans_finite() {
        for span in [(-1e308, 1e308), (-f64::MAX, f64::MAX), (1e308, 1e308)] {
            let r = padded(span);
            assert!(
                (r.end - r.start).is_finite() && r.end > r.start,
                "{span:?}: {r:?}"
            );
        }
    }

    #[test]
    fn padded_opens_up_a_single_value() {
        let r = padded((0.0, 0.0));
        assert!(r.start < 0.0 && r.end > 0.0);
        let r = padded((0.0, 10.0));
        assert!((r.start + 0.6).abs() < 1e-12 && (r.end - 10.6).abs() < 1e-12);
    }

    #[test]
    fn tick_labels_have_the_decimals_the_ticks_need() {
        assert_eq!(tick_label(-0.0000001, 0.2), "0");
        assert_eq!(tick_label(0.025, 0.2), "0.025");
        assert_eq!(tick_label(10.0, 25.0), "10");
        assert_eq!(log_label(&0.02), "0.02");
        assert_eq!(log_label(&5.0), "5");
        assert_eq!(log_label(&1e-5), "1e-5");
    }

    #[test]
    fn the_legend_goes_where_there_is_no_ink() {
        let area = (0..100, 0..100);
        let upper_half: Vec<Pixel> = (0..50)
            .flat_map(|x| (0..25).map(move |y| (2 * x, 2 * y)))
            .collect();
        assert_eq!(
            emptiest_corner(&upper_half, area.clone(), (30, 20)),
            SeriesLabelPosition::LowerRight
        );
        let none = emptiest_corner(&[], (0..100, 0..100), (30, 20));
        assert_eq!(none, SeriesLabelPosition::UpperRight);
    }

    #[test]
    fn densified_polylines_have_no_gaps() {
        let d = densified([(0, 0), (60, 0)].into_iter());
        assert!(d.windows(2).all(|w| (w[1].0 - w[0].0) <= 6));
        assert_eq!((d[0], d[d.len() - 1]), ((0, 0), (60, 0)));
    }

    #[test]
    fn curves_drop_non_finite_points() {
        let c = Curve::new("", BLUE, Stroke::Solid, [(0.0, 1.0), (1.0, f64::NAN)]);
        assert_eq!(c.points, vec![(0.0, 1.0)]);
    }
}
