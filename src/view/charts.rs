//! The rolling charts over the shown span of simulated time: tracking errors, command, mean
//! diag(P) on a log scale, and the round trip and compute time per tick on a log scale with the
//! deadline as a line and the misses marked. A model change within the span is a vertical line
//! of [`CHANGE_SYMBOL`] drawn under the data.

use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::{Color, Style, Stylize};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span as TextSpan};
use ratatui::widgets::{Axis, Block, Chart, Dataset, GraphType, Widget};

use super::history::{History, Span};
use super::series::{log10, thin};

/// The symbol of a model change's vertical line.
pub const CHANGE_SYMBOL: char = '┆';
/// The symbol of a missed deadline on the timing chart.
pub const MISS_SYMBOL: char = '×';
/// The symbol of the deadline's line on the timing chart.
pub const DEADLINE_SYMBOL: char = '─';

pub const E_COLORS: [Color; 3] = [Color::LightRed, Color::LightGreen, Color::LightCyan];
pub const V_COLOR: Color = Color::LightYellow;
pub const W_COLOR: Color = Color::LightMagenta;
pub const P_COLOR: Color = Color::LightBlue;
pub const ROUND_TRIP_COLOR: Color = Color::LightGreen;
pub const COMPUTE_COLOR: Color = Color::LightCyan;
pub const CHANGE_COLOR: Color = Color::Yellow;
pub const DEADLINE_COLOR: Color = Color::Red;

/// Charts smaller than this (columns, rows, borders included) are left empty.
const MIN_CHART: (u16, u16) = (12, 5);

/// One line of a chart.
struct Trace {
    points: Vec<(f64, f64)>,
    color: Color,
    marker: Marker,
    graph: GraphType,
}

impl Trace {
    fn line(points: Vec<(f64, f64)>, color: Color) -> Self {
        Trace {
            points,
            color,
            marker: Marker::Braille,
            graph: GraphType::Line,
        }
    }
}

/// A y axis: bounds and evenly spaced labels from the bottom up.
struct YAxis {
    bounds: [f64; 2],
    labels: Vec<String>,
}

/// What every chart of one frame shares: the span, the history and the model changes in it.
pub struct ChartFrame<'a> {
    pub history: &'a History,
    pub span: Span,
    /// Deadline of a command (the tick period), in µs.
    pub deadline_us: f64,
}

impl ChartFrame<'_> {
    /// The history's points of one quantity over the span, thinned to the chart's width.
    fn points<T>(
        &self,
        ring: &super::history::Ring<T>,
        columns: u16,
        value: impl Fn(&T) -> Option<f64>,
    ) -> Vec<(f64, f64)>
    where
        T: super::history::Ticked,
    {
        let first = (self.span.start_s / self.history.period_s()).floor() as u64;
        let points = ring.since(first).filter_map(|p| {
            let y = value(p)?;
            Some((self.history.time_of(p.tick()), y))
        });
        thin(points, &self.span, 2 * usize::from(columns))
    }

    fn change_lines(&self, y: &YAxis) -> Vec<Trace> {
        self.history
            .changes_s()
            .filter(|&t| self.span.contains(t))
            .map(|t| Trace {
                points: vec![(t, y.bounds[0]), (t, y.bounds[1])],
                color: CHANGE_COLOR,
                marker: Marker::Custom(CHANGE_SYMBOL),
                graph: GraphType::Line,
            })
            .collect()
    }

    fn has_change(&self) -> bool {
        self.history.changes_s().any(|t| self.span.contains(t))
    }

    /// Tracking errors e1, e2, e3 (eq. 12), on one symmetric axis.
    pub fn render_error(&self, area: Rect, buf: &mut Buffer) {
        let controller = &self.history.controller;
        let traces: Vec<Trace> = (0..3)
            .map(|i| {
                let points = self.points(controller, area.width, |p| Some(p.e[i]));
                Trace::line(points, E_COLORS[i])
            })
            .collect();
        let names = [
            ("e1 m", E_COLORS[0]),
            ("e2 m", E_COLORS[1]),
            ("e3 rad", E_COLORS[2]),
        ];
        let mut entries = lines(&names);
        if self.has_change() {
            entries.push((format!("{CHANGE_SYMBOL} model change"), CHANGE_COLOR));
        }
        let title = self.title("tracking error", entries);
        let y = symmetric_axis(&traces);
        self.render_chart(title, traces, y, area, buf);
    }

    /// The command u = (v, ω) sent to the plant, on one symmetric axis.
    pub fn render_command(&self, area: Rect, buf: &mut Buffer) {
        let controller = &self.history.controller;
        let traces = vec![
            Trace::line(self.points(controller, area.width, |p| Some(p.v)), V_COLOR),
            Trace::line(self.points(controller, area.width, |p| Some(p.w)), W_COLOR),
        ];
        let title = self.title(
            "command",
            lines(&[("v m/s", V_COLOR), ("ω rad/s", W_COLOR)]),
        );
        let y = symmetric_axis(&traces);
        self.render_chart(title, traces, y, area, buf);
    }

    /// Mean diag(P) of the EKF (eq. 27) on a log scale.
    pub fn render_covariance(&self, area: Rect, buf: &mut Buffer) {
        let points = self.points(&self.history.controller, area.width, |p| {
            log10(p.p_mean_diag)
        });
        let traces = vec![Trace::line(points, P_COLOR)];
        let y = decade_axis(&traces, None, plain_power);
        let title = self.title("mean diag(P), log", Vec::new());
        self.render_chart(title, traces, y, area, buf);
    }

    /// Round trip pose → command and compute time per tick (µs, log scale), the deadline as a
    /// line and the misses on it.
    pub fn render_timing(&self, area: Rect, buf: &mut Buffer) {
        let trips = &self.history.round_trips;
        let round_trip = self.points(trips, area.width, |p| p.us.and_then(log10));
        let compute = self.points(&self.history.controller, area.width, |p| {
            log10(p.compute_us)
        });
        let deadline = self.deadline_us.log10();
        let misses: Vec<(f64, f64)> = trips
            .since((self.span.start_s / self.history.period_s()).floor() as u64)
            .filter(|p| p.us.is_none())
            .map(|p| (self.history.time_of(p.tick), deadline))
            .filter(|&(t, _)| self.span.contains(t))
            .collect();
        let mut traces = vec![
            Trace::line(round_trip, ROUND_TRIP_COLOR),
            Trace::line(compute, COMPUTE_COLOR),
        ];
        let y = decade_axis(&traces, Some(deadline), micros);
        traces.insert(
            0,
            Trace {
                points: vec![(self.span.start_s, deadline), (self.span.end_s, deadline)],
                color: DEADLINE_COLOR,
                marker: Marker::Custom(DEADLINE_SYMBOL),
                graph: GraphType::Line,
            },
        );
        let miss_count = misses.len();
        traces.push(Trace {
            points: misses,
            color: DEADLINE_COLOR,
            marker: Marker::Custom(MISS_SYMBOL),
            graph: GraphType::Scatter,
        });
        let mut entries = lines(&[("round trip", ROUND_TRIP_COLOR), ("compute", COMPUTE_COLOR)]);
        entries.push((
            format!("{DEADLINE_SYMBOL} {}", micros_text(self.deadline_us)),
            DEADLINE_COLOR,
        ));
        if miss_count > 0 {
            entries.push((format!("{MISS_SYMBOL} {miss_count}"), DEADLINE_COLOR));
        }
        let title = self.title("µs", entries);
        self.render_chart(title, traces, y, area, buf);
    }

    /// " name ━ a ━ b " with each entry in its color.
    fn title(&self, name: &str, entries: Vec<(String, Color)>) -> Line<'static> {
        let mut spans = vec![TextSpan::from(format!(" {name} ")).bold()];
        for (label, color) in entries {
            spans.push(TextSpan::styled(
                format!("{label} "),
                Style::new().fg(color),
            ));
        }
        Line::from(spans)
    }

    fn render_chart(
        &self,
        title: Line,
        traces: Vec<Trace>,
        y: YAxis,
        area: Rect,
        buf: &mut Buffer,
    ) {
        let block = Block::bordered().title(title);
        if area.width < MIN_CHART.0 || area.height < MIN_CHART.1 {
            block.render(area, buf);
            return;
        }
        let mut traces = traces;
        // The change lines go under the data.
        let mut under = self.change_lines(&y);
        under.append(&mut traces);
        let datasets: Vec<Dataset> = under
            .iter()
            .map(|t| {
                Dataset::default()
                    .data(&t.points)
                    .marker(t.marker)
                    .graph_type(t.graph)
                    .style(Style::new().fg(t.color))
            })
            .collect();
        let span = &self.span;
        let x_labels = [span.start_s, (span.start_s + span.end_s) / 2.0, span.end_s]
            .map(|t| format!("{t:.1}"));
        // Rows and columns of the plot inside the borders, the axes and their labels.
        let rows = area.height.saturating_sub(4);
        let y_label_width = y.labels.iter().map(String::len).max().unwrap_or(0) as u16;
        let columns = area.width.saturating_sub(3 + y_label_width);
        let x_labels = if columns >= 24 {
            vec![
                x_labels[0].clone(),
                x_labels[1].clone(),
                format!("{} s", x_labels[2]),
            ]
        } else {
            vec![x_labels[0].clone(), x_labels[2].clone()]
        };
        let axis_style = Style::new().fg(Color::Gray);
        Chart::new(datasets)
            .block(block)
            .x_axis(
                Axis::default()
                    .bounds([span.start_s, span.end_s])
                    .labels(x_labels)
                    .style(axis_style),
            )
            .y_axis(
                Axis::default()
                    .bounds(y.bounds)
                    .labels(fit_labels(y.labels, rows))
                    .style(axis_style),
            )
            .legend_position(None)
            .render(area, buf);
    }
}

/// Evenly spaced labels, as many as fit in `room` slots: all of them, every other one, or the
/// two ends.
fn fit_labels(labels: Vec<String>, room: u16) -> Vec<String> {
    let room = usize::from(room);
    let n = labels.len();
    if n <= room.max(2) {
        labels
    } else if n % 2 == 1 && n.div_ceil(2) <= room {
        labels.into_iter().step_by(2).collect()
    } else {
        vec![labels[0].clone(), labels[n - 1].clone()]
    }
}

/// Title entries for lines: "━ name" in the line's color.
fn lines(names: &[(&str, Color)]) -> Vec<(String, Color)> {
    names
        .iter()
        .map(|&(name, color)| (format!("━ {name}"), color))
        .collect()
}

/// A round step (1, 1.5, 2, 3, 4, 5, 6 or 8 times a power of ten) at or above `value` (at least
/// 1e-3).
fn nice_ceiling(value: f64) -> f64 {
    let value = value.max(1e-3);
    let decade = 10f64.powf(value.log10().floor());
    [1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0]
        .into_iter()
        .map(|step| step * decade)
        .find(|&limit| limit >= value * (1.0 - 1e-12))
        .unwrap_or(10.0 * decade)
}

/// An axis −m..+m around 0 holding every point (m on a 1-2-5 step), labelled −m, 0, +m.
fn symmetric_axis(traces: &[Trace]) -> YAxis {
    let largest = traces
        .iter()
        .flat_map(|t| t.points.iter().map(|p| p.1.abs()))
        .fold(0.0, f64::max);
    let limit = nice_ceiling(largest);
    let decade = limit.log10().floor();
    let step = limit / 10f64.powf(decade);
    let decimals = (-decade).max(0.0) as usize + usize::from((step - step.round()).abs() > 1e-9);
    YAxis {
        bounds: [-limit, limit],
        labels: vec![
            format!("{:+.decimals$}", -limit),
            "0".into(),
            format!("{:+.decimals$}", limit),
        ],
    }
}

/// A log10 axis over whole decades holding every point (and `also`, when given), labelled at
/// each decade by `label` (at its ends only beyond five decades).
fn decade_axis(traces: &[Trace], also: Option<f64>, label: fn(i32) -> String) -> YAxis {
    let values = traces
        .iter()
        .flat_map(|t| t.points.iter().map(|p| p.1))
        .chain(also);
    let (low, high) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    let (low, high) = if low.is_finite() {
        (low.floor() as i32, high.floor() as i32 + 1)
    } else {
        (0, 1)
    };
    let decades: Vec<i32> = if high - low <= 5 {
        (low..=high).collect()
    } else {
        vec![low, high]
    };
    YAxis {
        bounds: [f64::from(low), f64::from(high)],
        labels: decades.into_iter().map(label).collect(),
    }
}

/// 10^k as a plain number near 1, else as 1e<k>.
fn plain_power(k: i32) -> String {
    match k {
        -3..=-1 => format!("{:.*}", k.unsigned_abs() as usize, 10f64.powi(k)),
        0 => "1".into(),
        1..=3 => format!("{}", 10i64.pow(k as u32)),
        _ => format!("1e{k}"),
    }
}

/// A duration in µs as µs or ms ("10 ms").
fn micros_text(us: f64) -> String {
    if us >= 1000.0 {
        format!("{} ms", us / 1000.0)
    } else {
        format!("{us} µs")
    }
}

/// 10^k µs as µs, ms or s.
fn micros(k: i32) -> String {
    match k {
        -3..=-1 => format!("{:.*}µs", k.unsigned_abs() as usize, 10f64.powi(k)),
        ..-3 => format!("1e{k}µs"),
        0..=2 => format!("{}µs", 10i64.pow(k as u32)),
        3..=5 => format!("{}ms", 10i64.pow(k as u32 - 3)),
        _ => format!("{}s", 10i64.pow(k as u32 - 6)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trace(values: &[f64]) -> Trace {
        Trace::line(values.iter().map(|&v| (0.0, v)).collect(), Color::Red)
    }

    #[test]
    fn labels_are_thinned_to_the_room_there_is() {
        let labels = |n: usize| (0..n).map(|i| i.to_string()).collect::<Vec<_>>();
        assert_eq!(fit_labels(labels(5), 5), labels(5));
        assert_eq!(fit_labels(labels(5), 3), ["0", "2", "4"]);
        assert_eq!(fit_labels(labels(4), 3), ["0", "3"]);
        assert_eq!(fit_labels(labels(3), 1), ["0", "2"]);
    }

    #[test]
    fn axes_hold_the_data_on_round_values() {
        assert_eq!(nice_ceiling(0.37), 0.4);
        assert_eq!(nice_ceiling(2.7), 3.0);
        assert_eq!(nice_ceiling(0.5), 0.5);
        assert_eq!(nice_ceiling(1.2), 1.5);
        assert_eq!(
            symmetric_axis(&[trace(&[1.2])]).labels,
            ["-1.5", "0", "+1.5"]
        );
        assert_eq!(
            symmetric_axis(&[trace(&[0.12])]).labels,
            ["-0.15", "0", "+0.15"]
        );
        assert_eq!(nice_ceiling(0.0), 0.001);
        let e = symmetric_axis(&[trace(&[0.01, -0.03]), trace(&[0.004])]);
        assert_eq!(e.bounds, [-0.03, 0.03]);
        assert_eq!(e.labels, ["-0.03", "0", "+0.03"]);
        // 30 µs .. 250 µs with a 10 ms deadline: 10 µs to 100 ms.
        let timing = decade_axis(
            &[trace(&[30f64.log10(), 250f64.log10()])],
            Some(4.0),
            micros,
        );
        assert_eq!(timing.bounds, [1.0, 5.0]);
        assert_eq!(timing.labels, ["10µs", "100µs", "1ms", "10ms", "100ms"]);
        let p = decade_axis(&[trace(&[-2.5, 0.7])], None, plain_power);
        assert_eq!(p.labels, ["0.001", "0.01", "0.1", "1", "10"]);
        assert_eq!(decade_axis(&[], None, plain_power).bounds, [0.0, 1.0]);
    }
}
