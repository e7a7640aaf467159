//! Where each panel goes for the terminal's size: a title line; a side column with the numbers
//! and, below them, the x-y path (as wide as a square path wants, up to 2/5 of the width); the
//! charts on the right, errors on top, then the command, then mean diag(P) beside the timing.
//! Below [`MIN_CHARTS_AREA`] only the title and the numbers are shown.

use ratatui::layout::{Constraint, Layout, Rect};

/// Width of the numbers panel, borders included.
pub const NUMBERS_WIDTH: u16 = 38;
/// Height of the numbers panel, borders included.
pub const NUMBERS_HEIGHT: u16 = 16;
/// The smallest terminal (columns, rows) that gets charts.
pub const MIN_CHARTS_AREA: (u16, u16) = (64, 18);
/// The path is not drawn in fewer rows than this (borders included).
const MIN_PATH_HEIGHT: u16 = 5;

/// The areas of the four charts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChartAreas {
    pub error: Rect,
    pub command: Rect,
    pub covariance: Rect,
    pub timing: Rect,
}

/// The areas of every panel; the path and the charts only when there is room.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Panels {
    pub title: Rect,
    pub numbers: Rect,
    pub path: Option<Rect>,
    pub charts: Option<ChartAreas>,
}

/// The panels for a frame of `area`.
pub fn plan(area: Rect) -> Panels {
    let [title, body] = Layout::vertical([Constraint::Length(1), Constraint::Fill(1)]).areas(area);
    if area.width < MIN_CHARTS_AREA.0 || area.height < MIN_CHARTS_AREA.1 {
        return Panels {
            title,
            numbers: body,
            path: None,
            charts: None,
        };
    }
    // A braille dot is about as wide as it is high, so a square path wants twice as many
    // columns as rows.
    let path_rows = body.height.saturating_sub(NUMBERS_HEIGHT);
    let side_width = (2 * path_rows + 2)
        .min(area.width * 2 / 5)
        .max(NUMBERS_WIDTH);
    let [side, charts] =
        Layout::horizontal([Constraint::Length(side_width), Constraint::Fill(1)]).areas(body);
    let [numbers, path] =
        Layout::vertical([Constraint::Length(NUMBERS_HEIGHT), Constraint::Fill(1)]).areas(side);
    let [error, command, bottom] = Layout::vertical([
        Constraint::Percentage(40),
        Constraint::Percentage(25),
        Constraint::Fill(1),
    ])
    .areas(charts);
    let [covariance, timing] =
        Layout::horizontal([Constraint::Percentage(40), Constraint::Fill(1)]).areas(bottom);
    Panels {
        title,
        numbers,
        path: (path.height >= MIN_PATH_HEIGHT).then_some(path),
        charts: Some(ChartAreas {
            error,
            command,
            covariance,
            timing,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn panels(width: u16, height: u16) -> Panels {
        plan(Rect::new(0, 0, width, height))
    }

    #[test]
    fn a_120_by_36_terminal_gets_every_panel_without_overlap() {
        let p = panels(120, 36);
        let charts = p.charts.expect("charts at 120x36");
        let path = p.path.expect("path at 120x36");
        assert_eq!(p.numbers, Rect::new(0, 1, 40, NUMBERS_HEIGHT));
        assert_eq!(path, Rect::new(0, 17, 40, 19));
        assert_eq!(charts.error.x, 40);
        assert_eq!(charts.error.width, 80);
        assert_eq!(charts.timing.right(), 120);
        assert_eq!(charts.timing.bottom(), 36);
        let all = [
            p.title,
            p.numbers,
            path,
            charts.error,
            charts.command,
            charts.covariance,
            charts.timing,
        ];
        for (i, a) in all.iter().enumerate() {
            for b in &all[i + 1..] {
                assert!(!a.intersects(*b), "{a:?} overlaps {b:?}");
            }
        }
    }

    #[test]
    fn the_side_column_grows_on_wide_screens_and_keeps_the_numbers_width_on_small_ones() {
        assert_eq!(panels(250, 70).numbers.width, 100);
        assert_eq!(panels(80, 24).numbers.width, NUMBERS_WIDTH);
        assert!(panels(80, 24).charts.is_some());
        let tiny = panels(40, 12);
        assert!(tiny.charts.is_none() && tiny.path.is_none());
        assert_eq!(tiny.numbers, Rect::new(0, 1, 40, 11));
    }
}
