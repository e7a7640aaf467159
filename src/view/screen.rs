//! The whole full-screen view of a [`RunView`], drawn into any buffer: a title line (run, state,
//! simulated time, the window and how much of it is filled, the keys), then the panels of
//! [`layout::plan`].

use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::{Color, Style, Stylize};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Paragraph, Widget};

use super::charts::ChartFrame;
use super::health::Health;
use super::history::{DEFAULT_WINDOW_S, Span as TimeSpan, step_window};
use super::latest::RunView;
use super::layout::{self, MIN_CHARTS_AREA};
use super::{numbers, path};

/// What the viewer chose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewOptions {
    /// Seconds of simulated time the charts show.
    pub window_s: f64,
}

impl Default for ViewOptions {
    fn default() -> Self {
        ViewOptions {
            window_s: DEFAULT_WINDOW_S,
        }
    }
}

impl ViewOptions {
    /// The next longer window (the `+` key).
    pub fn widen(&mut self) {
        self.window_s = step_window(self.window_s, true);
    }

    /// The next shorter window (the `-` key).
    pub fn narrow(&mut self) {
        self.window_s = step_window(self.window_s, false);
    }
}

fn title(view: &RunView, health: &Health, span: &TimeSpan) -> Line<'static> {
    let state = match health {
        Health::Live => Style::new().fg(Color::LightGreen).bold(),
        Health::LinkLost(_) => Style::new().fg(Color::LightRed).bold(),
        _ => Style::new().fg(Color::LightYellow).bold(),
    };
    let separator = || Span::styled(" · ", Style::new().fg(Color::DarkGray));
    Line::from(vec![
        Span::styled(
            " monitor ",
            Style::new().fg(Color::Black).bg(Color::Cyan).bold(),
        ),
        Span::raw(format!(" run {}", view.run())),
        separator(),
        Span::styled(health.describe(), state),
        separator(),
        Span::raw(format!("t {:.2} s", span.newest_s)),
        separator(),
        Span::raw(format!(
            "window {:.0} s, {:.0}% filled",
            span.window_s(),
            100.0 * span.filled
        )),
        separator(),
        Span::styled("+/- window  q quits", Style::new().fg(Color::Gray)),
    ])
}

/// Draws the view of `view` into `area` of `buf`.
pub fn render(
    view: &RunView,
    health: &Health,
    options: &ViewOptions,
    area: Rect,
    buf: &mut Buffer,
) {
    let history = view.history();
    let span = history.span(options.window_s).unwrap_or(TimeSpan {
        start_s: 0.0,
        end_s: options.window_s,
        newest_s: 0.0,
        filled: 0.0,
    });
    let panels = layout::plan(area);
    Paragraph::new(title(view, health, &span)).render(panels.title, buf);
    numbers::render(view, panels.numbers, buf);
    if let Some(path_area) = panels.path {
        path::render(view, path_area, buf);
    }
    let Some(charts) = panels.charts else {
        let (columns, rows) = MIN_CHARTS_AREA;
        let note = format!(" charts from {columns}×{rows} ");
        let note_area = Rect {
            y: area.bottom().saturating_sub(1),
            height: area.height.min(1),
            ..area
        };
        Paragraph::new(note.fg(Color::Gray)).render(note_area, buf);
        return;
    };
    let frame = ChartFrame {
        history,
        span,
        deadline_us: view.period_s() * 1e6,
    };
    frame.render_error(charts.error, buf);
    frame.render_command(charts.command, buf);
    frame.render_covariance(charts.covariance, buf);
    frame.render_timing(charts.timing, buf);
}

#[cfg(test)]
mod tests {
    use ratatui::Terminal;
    use ratatui::backend::TestBackend;
    use ratatui::buffer::Cell;

    use super::*;
    use crate::paper::flags;
    use crate::view::charts::{CHANGE_SYMBOL, DEADLINE_COLOR, DEADLINE_SYMBOL, MISS_SYMBOL};
    use crate::view::path::{REFERENCE_OLD_COLOR, ROBOT_COLOR, ROBOT_OLD_COLOR, ROBOT_SYMBOL};
    use crate::wire::samples::{Pose, Reference, RunPhase, RunState, Status};

    const PERIOD: f64 = 0.01;
    const CHANGE_TICK: u64 = 1250;
    const MISSED: [u64; 2] = [1300, 1301];

    /// A recorded run: the paper's figure-eight reference, a robot converging onto it, the model
    /// change at 12.5 s, two missed deadlines at 13 s; ticks `from..to` reach the monitor.
    fn recorded(from: u64, to: u64) -> RunView {
        let mut view = RunView::new("demo", PERIOD);
        view.push_run_state(RunState {
            ticks_planned: 2500,
            state: RunPhase::Running.code(),
            ..RunState::default()
        });
        for tick in from..to {
            let t = tick as f64 * PERIOD;
            let (xr, yr) = (2.0 * (0.25 * t).cos(), 2.0 * (0.5 * t).sin());
            let offset = 0.3 * (-t / 4.0).exp();
            let kick = if tick >= CHANGE_TICK { 0.05 } else { 0.0 };
            view.push_reference(Reference {
                tick,
                x: xr,
                y: yr,
                ..Reference::default()
            });
            let late = MISSED.contains(&(tick.wrapping_sub(1)));
            view.push_pose(Pose {
                tick,
                stamp_ns: tick * 10_000_000,
                x: xr + offset + kick,
                y: yr - offset,
                theta: 0.5 * t,
                command_latency_ns: if late { 0 } else { 120_000 },
                deadline_misses: if tick > MISSED[1] { 2 } else { 0 },
                flags: if tick >= CHANGE_TICK {
                    flags::MODEL_CHANGED
                } else {
                    0
                },
                ..Pose::default()
            });
            view.push_status(Status {
                tick,
                stamp_ns: tick * 10_000_000 + 50_000,
                e: [offset + kick, -offset, 0.1 * offset],
                v: 0.5 + 0.1 * (0.25 * t).sin(),
                w: 0.3 * (0.5 * t).cos(),
                p_mean_diag: 5.0 * (-t).exp() + 1e-3,
                compute_ns: 40_000 + (tick % 10) * 1000,
                ..Status::default()
            });
        }
        view
    }

    fn draw(view: &RunView, width: u16, height: u16) -> Buffer {
        let mut terminal = Terminal::new(TestBackend::new(width, height)).unwrap();
        terminal
            .draw(|frame| {
                let area = frame.area();
                render(
                    view,
                    &Health::Live,
                    &ViewOptions::default(),
                    area,
                    frame.buffer_mut(),
                );
            })
            .unwrap();
        terminal.backend().buffer().clone()
    }

    fn cells(buf: &Buffer, area: Rect) -> impl Iterator<Item = (u16, u16, &Cell)> {
        area.positions().map(move |p| (p.x, p.y, &buf[(p.x, p.y)]))
    }

    fn text(buf: &Buffer, area: Rect) -> String {
        (area.top()..area.bottom())
            .map(|y| {
                (area.left()..area.right())
                    .map(|x| buf[(x, y)].symbol())
                    .collect::<String>()
            })
            .collect::<Vec<_>>()
            .join("\n")
    }

    fn charts(width: u16, height: u16) -> layout::ChartAreas {
        layout::plan(Rect::new(0, 0, width, height)).charts.unwrap()
    }

    /// Column of time `t` in a chart of `area` drawn over `span`, found from the chart's own
    /// axes: the graph starts right of the axis corner and ends at the right border.
    fn column_of(buf: &Buffer, area: Rect, span: (f64, f64), t: f64) -> u16 {
        let (corner_x, _, _) = cells(buf, area)
            .find(|(_, _, c)| c.symbol() == "└")
            .expect("the chart has axes");
        let left = corner_x + 1;
        let width = area.right() - 1 - left;
        left + ((t - span.0) / (span.1 - span.0) * f64::from(width - 1)).round() as u16
    }

    #[test]
    fn charts_have_axes_and_mark_the_model_change_at_its_time() {
        let buf = draw(&recorded(0, 1500), 120, 36);
        let areas = charts(120, 36);
        for area in [areas.error, areas.command, areas.covariance, areas.timing] {
            let shown = text(&buf, area);
            assert!(shown.contains('└') && shown.contains("15.0 s"), "{shown}");
            assert!(shown.contains("5.0") && shown.contains("10.0"), "{shown}");
        }
        let error = text(&buf, areas.error);
        assert!(
            error.contains("tracking error") && error.contains("model change"),
            "{error}"
        );
        // The newest tick is 1499: the span is 4.99 s .. 14.99 s, the change at 12.5 s.
        let expected = column_of(&buf, areas.error, (4.99, 14.99), 12.5);
        for area in [areas.error, areas.command] {
            let marks: Vec<u16> = cells(&buf, area)
                .filter(|&(_, y, c)| y > area.top() && c.symbol() == CHANGE_SYMBOL.to_string())
                .map(|(x, _, _)| x)
                .collect();
            assert!(marks.len() >= 3, "{}", text(&buf, area));
            assert!(
                marks.iter().all(|&x| x == expected),
                "{marks:?} vs {expected}"
            );
        }
        let timing = text(&buf, areas.timing);
        assert!(
            timing.contains("10ms") && timing.contains("100µs"),
            "{timing}"
        );
        assert!(timing.contains("─ 10 ms × 2"), "{timing}");
        let red = |symbol: char| {
            cells(&buf, areas.timing)
                .filter(|(_, _, c)| c.symbol() == symbol.to_string() && c.fg == DEADLINE_COLOR)
                .count()
        };
        assert!(red(DEADLINE_SYMBOL) > 20, "{timing}");
        assert!(red(MISS_SYMBOL) >= 1, "{timing}");
    }

    #[test]
    fn the_path_is_drawn_with_the_robot_against_the_reference() {
        let buf = draw(&recorded(0, 1500), 120, 36);
        let path = layout::plan(Rect::new(0, 0, 120, 36)).path.unwrap();
        let braille = |color| {
            cells(&buf, path)
                .filter(|(_, _, c)| {
                    c.fg == color
                        && c.symbol()
                            .chars()
                            .all(|ch| ('\u{2801}'..='\u{28ff}').contains(&ch))
                })
                .count()
        };
        // The last 3 s of the robot lie on the reference (it tracks it), so the reference
        // shows in its older stretches.
        assert!(braille(ROBOT_COLOR) >= 5, "{}", text(&buf, path));
        assert!(braille(ROBOT_OLD_COLOR) >= 5, "{}", text(&buf, path));
        assert!(braille(REFERENCE_OLD_COLOR) >= 5, "{}", text(&buf, path));
        assert!(
            text(&buf, path).contains(ROBOT_SYMBOL),
            "{}",
            text(&buf, path)
        );
    }

    #[test]
    fn the_numbers_of_today_stay_beside_the_charts() {
        let buf = draw(&recorded(0, 1500), 120, 36);
        let shown = text(&buf, Rect::new(0, 0, 120, 36));
        for wanted in [
            "run demo",
            "live",
            "1499/2500   t 14.99 s",
            "window 10 s, 100% filled",
            "2 deadline miss(es)",
            "round trip, last 1 s (n 100)",
            "p50 120  p99 120  max 120 µs",
            "changed at 12.50 s",
        ] {
            assert!(shown.contains(wanted), "no {wanted:?} in\n{shown}");
        }
    }

    #[test]
    fn a_monitor_attached_mid_run_says_how_much_of_the_window_it_has() {
        let buf = draw(&recorded(1300, 1500), 120, 36);
        let shown = text(&buf, Rect::new(0, 0, 120, 36));
        assert!(shown.contains("window 10 s, 20% filled"), "{shown}");
        // It came after the change: the change is known to be in force, not when it was.
        assert!(shown.contains("changed (before attaching)"), "{shown}");
        let error = charts(120, 36).error;
        assert_eq!(
            cells(&buf, error)
                .filter(|(_, _, c)| c.symbol() == CHANGE_SYMBOL.to_string())
                .count(),
            0
        );
    }

    #[test]
    fn any_size_renders_and_resizing_works() {
        let view = recorded(0, 1500);
        let empty = RunView::new("demo", PERIOD);
        let mut terminal = Terminal::new(TestBackend::new(80, 24)).unwrap();
        for (width, height) in [(80, 24), (40, 12), (250, 70), (64, 18), (1, 1), (120, 36)] {
            terminal.backend_mut().resize(width, height);
            for v in [&view, &empty] {
                terminal
                    .draw(|frame| {
                        let area = frame.area();
                        render(
                            v,
                            &Health::Starting,
                            &ViewOptions::default(),
                            area,
                            frame.buffer_mut(),
                        );
                    })
                    .unwrap();
            }
            assert_eq!(
                terminal.backend().buffer().area,
                Rect::new(0, 0, width, height)
            );
        }
        let small = draw(&view, 40, 12);
        let shown = text(&small, Rect::new(0, 0, 40, 12));
        assert!(
            shown.contains("1499/2500") && shown.contains("charts from 64×18"),
            "{shown}"
        );
        let wide = draw(&view, 250, 70);
        assert!(text(&wide, Rect::new(0, 0, 250, 70)).contains("15.0 s"));
    }

    #[test]
    fn the_window_keys_change_the_span_of_the_charts() {
        let view = recorded(0, 1500);
        let mut options = ViewOptions::default();
        options.narrow();
        assert_eq!(options.window_s, 5.0);
        let mut terminal = Terminal::new(TestBackend::new(120, 36)).unwrap();
        terminal
            .draw(|frame| {
                let area = frame.area();
                render(&view, &Health::Live, &options, area, frame.buffer_mut());
            })
            .unwrap();
        let error = text(terminal.backend().buffer(), charts(120, 36).error);
        // 9.99 s .. 14.99 s
        assert!(
            error.contains("10.0") && error.contains("12.5") && error.contains("15.0 s"),
            "{error}"
        );
    }
}
