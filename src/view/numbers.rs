//! The numbers panel: the same numbers as `--plain` ([`RunView::rows`]), laid out for a narrow
//! column: pose, reference and error as a table, the timing percentiles over the last second, and
//! whether the model change is in force.

use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::{Color, Style, Stylize};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Paragraph, Widget};

use super::charts::{CHANGE_COLOR, CHANGE_SYMBOL, E_COLORS, V_COLOR, W_COLOR};
use super::latest::RunView;
use crate::run::stats::Percentiles;

const LABEL: Style = Style::new().fg(Color::Gray);

fn label(text: &str) -> Span<'static> {
    Span::styled(format!("{text:<7}"), LABEL)
}

/// A row of three signed values under a header of three names.
fn triple(name: &str, values: Option<[f64; 3]>, colors: [Color; 3]) -> Line<'static> {
    let mut spans = vec![label(name)];
    match values {
        Some(values) => {
            for (value, color) in values.into_iter().zip(colors) {
                spans.push(Span::styled(
                    format!("{value:+9.4}"),
                    Style::new().fg(color),
                ));
            }
        }
        None => spans.push(Span::raw("        -")),
    }
    Line::from(spans)
}

fn header(names: [&str; 3]) -> Line<'static> {
    Line::styled(
        format!("       {:>9}{:>9}{:>9}", names[0], names[1], names[2]),
        LABEL,
    )
}

fn percentiles(name: &str, p: Option<Percentiles>) -> [Line<'static>; 2] {
    let count = p.map_or(String::new(), |p| format!(" (n {})", p.count));
    let values = p.map_or("  -".to_string(), |p| {
        format!("  p50 {:.0}  p99 {:.0}  max {:.0} µs", p.p50, p.p99, p.max)
    });
    [
        Line::styled(format!("{name}, last 1 s{count}"), LABEL),
        Line::from(values),
    ]
}

/// The panel's lines.
pub fn lines(view: &RunView) -> Vec<Line<'static>> {
    let history = view.history();
    let planned = view
        .ticks_planned()
        .map_or(String::new(), |n| format!("/{n}"));
    let tick = view.pose().map_or("-".to_string(), |p| {
        format!("{}{planned}   t {:.2} s", p.tick, history.time_of(p.tick))
    });
    let pose = view.pose().map(|p| [p.x, p.y, p.theta]);
    let reference = view.reference().map(|r| [r.x, r.y, r.theta]);
    let plain = [Color::Reset; 3];
    let command = view.status().map_or(vec![Span::raw("-")], |s| {
        vec![
            Span::styled(format!("v {:+.3} m/s", s.v), Style::new().fg(V_COLOR)),
            Span::raw("  "),
            Span::styled(format!("ω {:+.3} rad/s", s.w), Style::new().fg(W_COLOR)),
        ]
    });
    let misses = view.deadline_misses();
    let misses_style = if misses > 0 {
        Style::new().fg(Color::LightRed).bold()
    } else {
        Style::new()
    };
    let first_change = history.changes_s().next();
    let model = match (history.model_changed(), first_change) {
        (None, _) => Span::raw("-"),
        (Some(false), None) => Span::raw("nominal"),
        (Some(false), Some(t)) => Span::raw(format!("back to nominal after {t:.2} s")),
        (Some(true), Some(t)) => Span::styled(
            format!("{CHANGE_SYMBOL} changed at {t:.2} s"),
            Style::new().fg(CHANGE_COLOR),
        ),
        (Some(true), None) => Span::styled(
            format!("{CHANGE_SYMBOL} changed (before attaching)"),
            Style::new().fg(CHANGE_COLOR),
        ),
    };
    let [trip_head, trip] = percentiles("round trip", view.round_trip_us());
    let [compute_head, compute] = percentiles("compute", view.compute_us());
    vec![
        Line::from(vec![label("tick"), Span::raw(tick)]),
        header(["x", "y", "θ"]),
        triple("pose", pose, plain),
        triple("ref", reference, plain),
        header(["e1", "e2", "e3"]),
        triple("error", view.status().map(|s| s.e), E_COLORS),
        Line::from([vec![label("cmd")], command].concat()),
        Line::from(vec![
            label("diag P"),
            Span::raw(
                view.status()
                    .map_or("-".into(), |s| format!("{:.4} (mean)", s.p_mean_diag)),
            ),
        ]),
        Line::from(vec![
            label("misses"),
            Span::styled(
                format!("{} deadline miss(es)", view.misses_text()),
                misses_style,
            ),
        ]),
        trip_head,
        trip,
        compute_head,
        compute,
        Line::from(vec![label("model"), model]),
    ]
}

pub fn render(view: &RunView, area: Rect, buf: &mut Buffer) {
    Paragraph::new(lines(view))
        .block(Block::bordered().title(" numbers ".bold()))
        .render(area, buf);
}
