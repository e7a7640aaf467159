//! The x-y path: the robot against the reference over the history (up to the longest window),
//! the last [`RECENT_S`] seconds bright, the robot's pose as a dot with a heading stroke. Metres
//! are square on screen (a braille dot is about as wide as it is high).

use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::{Color, Style, Stylize};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::canvas::{Canvas, Line as Stroke, Points};
use ratatui::widgets::{Block, Widget};

use super::history::{PathPoint, Ring};
use super::latest::RunView;

/// The bright tail of both paths, in seconds.
pub const RECENT_S: f64 = 3.0;
pub const ROBOT_COLOR: Color = Color::LightGreen;
pub const ROBOT_OLD_COLOR: Color = Color::Green;
pub const REFERENCE_COLOR: Color = Color::White;
pub const REFERENCE_OLD_COLOR: Color = Color::DarkGray;
/// The robot's current position.
pub const ROBOT_SYMBOL: &str = "●";

/// Bounds [x0, x1], [y0, y1] holding every point with a margin, stretched so that a metre is as
/// long across as up in a canvas of `columns` × `rows` braille cells (2 × 4 dots each).
pub fn square_bounds(
    points: impl IntoIterator<Item = (f64, f64)>,
    columns: u16,
    rows: u16,
) -> Option<([f64; 2], [f64; 2])> {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (x, y) in points {
        if x.is_finite() && y.is_finite() {
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
        }
    }
    if !x0.is_finite() || columns == 0 || rows == 0 {
        return None;
    }
    let margin = 0.08 * (x1 - x0).max(y1 - y0).max(0.5);
    let (dots_x, dots_y) = (2.0 * f64::from(columns), 4.0 * f64::from(rows));
    let metres_per_dot = ((x1 - x0 + 2.0 * margin) / dots_x).max((y1 - y0 + 2.0 * margin) / dots_y);
    let (half_x, half_y) = (metres_per_dot * dots_x / 2.0, metres_per_dot * dots_y / 2.0);
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    Some(([cx - half_x, cx + half_x], [cy - half_y, cy + half_y]))
}

/// Canvas coordinates (x, y) in metres.
type Coords = Vec<(f64, f64)>;

/// The points of `ring` before tick `recent_from` and from it on.
fn split(ring: &Ring<PathPoint>, recent_from: u64) -> (Coords, Coords) {
    let (mut old, mut recent) = (Vec::new(), Vec::new());
    for p in ring.since(0) {
        if p.tick < recent_from {
            old.push((p.x, p.y));
        } else {
            recent.push((p.x, p.y));
        }
    }
    (old, recent)
}

pub fn render(view: &RunView, area: Rect, buf: &mut Buffer) {
    let history = view.history();
    let title = Line::from(vec![
        " path ".bold(),
        Span::styled("━ robot ", Style::new().fg(ROBOT_COLOR)),
        Span::styled("━ ref ", Style::new().fg(REFERENCE_COLOR)),
        Span::styled(
            format!("({RECENT_S:.0} s bright) "),
            Style::new().fg(Color::Gray),
        ),
    ]);
    let block = Block::bordered().title(title);
    let inner = block.inner(area);
    let all = history.robot.since(0).chain(history.reference.since(0));
    let Some((x_bounds, y_bounds)) =
        square_bounds(all.map(|p| (p.x, p.y)), inner.width, inner.height)
    else {
        block.render(area, buf);
        return;
    };
    let newest = history.robot.last().map_or(0, |p| p.tick);
    let recent_from = newest.saturating_sub((RECENT_S / history.period_s()) as u64);
    let (reference_old, reference_recent) = split(&history.reference, recent_from);
    let (robot_old, robot_recent) = split(&history.robot, recent_from);
    let scale = format!(
        " x {:+.1}…{:+.1} m · y {:+.1}…{:+.1} m ",
        x_bounds[0], x_bounds[1], y_bounds[0], y_bounds[1]
    );
    let heading_len = (x_bounds[1] - x_bounds[0]) / 12.0;
    let pose = view.pose().copied();
    Canvas::default()
        .block(block.title_bottom(Line::styled(scale, Style::new().fg(Color::Gray))))
        .marker(Marker::Braille)
        .x_bounds(x_bounds)
        .y_bounds(y_bounds)
        .paint(|ctx| {
            for (coords, color) in [
                (&reference_old, REFERENCE_OLD_COLOR),
                (&robot_old, ROBOT_OLD_COLOR),
                (&reference_recent, REFERENCE_COLOR),
                (&robot_recent, ROBOT_COLOR),
            ] {
                ctx.draw(&Points { coords, color });
                ctx.layer();
            }
            if let Some(p) = pose {
                ctx.draw(&Stroke::new(
                    p.x,
                    p.y,
                    p.x + heading_len * p.theta.cos(),
                    p.y + heading_len * p.theta.sin(),
                    ROBOT_COLOR,
                ));
                ctx.print(
                    p.x,
                    p.y,
                    Span::styled(ROBOT_SYMBOL, Style::new().fg(ROBOT_COLOR)),
                );
            }
        })
        .render(area, buf);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_keep_metres_square_and_hold_every_point() {
        // A 4 m × 4 m figure in 40 × 10 cells (80 × 40 dots): y limits the scale.
        let points = [(-2.0, -2.0), (2.0, 2.0), (f64::NAN, 9.0)];
        let (x, y) = square_bounds(points, 40, 10).unwrap();
        let per_dot_x = (x[1] - x[0]) / 80.0;
        let per_dot_y = (y[1] - y[0]) / 40.0;
        assert!((per_dot_x - per_dot_y).abs() < 1e-12, "{x:?} {y:?}");
        assert!(
            y[0] < -2.0 && y[1] > 2.0 && x[0] < -4.0 && x[1] > 4.0,
            "{x:?} {y:?}"
        );
        assert!(square_bounds([], 40, 10).is_none());
    }
}
