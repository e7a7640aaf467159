//! Where a monitor's view goes: one line a second on stdout (`--plain`), or the full screen
//! (ratatui), which also takes the keys.

use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

use ratatui::crossterm::cursor::Show;
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use ratatui::crossterm::execute;

use crate::process::cli::Failure;
use crate::view::{Health, RunView, ViewOptions, render};

/// How often `--plain` prints a line.
const PLAIN_EVERY: Duration = Duration::from_secs(1);

/// Where the view goes: a line a second on stdout, or the full screen.
pub trait Display {
    /// Shows the view if it is time to; true when it was drawn (or printed).
    fn show(&mut self, view: &RunView, health: &Health) -> Result<bool, Failure>;
    /// Something that happened (the link lost or back), said at once.
    fn event(&mut self, _message: &str) -> Result<(), Failure> {
        Ok(())
    }
    /// Whether the user asked to quit (never blocks).
    fn quit_requested(&mut self) -> Result<bool, Failure>;
}

#[derive(Default)]
pub struct Plain {
    last_line: Option<Instant>,
    /// Only what happens, no line a second (a mirror the supervisor started).
    events_only: bool,
    /// Whoever read the lines has gone (`monitor --plain | head -1`): the monitor ends, quietly.
    reader_gone: bool,
}

impl Plain {
    /// Says what happens (the link lost or back), and no line a second.
    pub fn events_only() -> Plain {
        Plain {
            events_only: true,
            ..Plain::default()
        }
    }

    fn print(&mut self, line: &str) -> Result<(), Failure> {
        let mut out = std::io::stdout().lock();
        match writeln!(out, "{line}").and_then(|()| out.flush()) {
            Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {
                self.reader_gone = true;
                Ok(())
            }
            other => Ok(other?),
        }
    }
}

impl Display for Plain {
    fn show(&mut self, view: &RunView, health: &Health) -> Result<bool, Failure> {
        let due = self.last_line.is_none_or(|t| t.elapsed() >= PLAIN_EVERY);
        if self.events_only || !(due && view.last_tick().is_some()) {
            return Ok(false);
        }
        self.last_line = Some(Instant::now());
        self.print(&view.plain_line(health))?;
        Ok(true)
    }

    fn event(&mut self, message: &str) -> Result<(), Failure> {
        self.print(&format!("monitor: {message}"))
    }

    fn quit_requested(&mut self) -> Result<bool, Failure> {
        Ok(self.reader_gone)
    }
}

/// The full-screen view; the terminal is restored when it is dropped and on a panic.
pub struct Screen {
    terminal: ratatui::DefaultTerminal,
    options: ViewOptions,
}

/// Leaves raw mode and the alternate screen and shows the cursor again.
fn restore_terminal() {
    ratatui::restore();
    let _ = execute!(std::io::stdout(), Show);
}

impl Screen {
    pub fn open() -> Result<Self, Failure> {
        if !std::io::stdout().is_terminal() {
            return Err(Failure::bad_input(
                "stdout is not a terminal: use --plain for one line per second",
            ));
        }
        let terminal = ratatui::try_init()?;
        // Runs before ratatui's own hook (which does not show the cursor) and the default one.
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            restore_terminal();
            previous(info);
        }));
        Ok(Screen {
            terminal,
            options: ViewOptions::default(),
        })
    }
}

impl Drop for Screen {
    fn drop(&mut self) {
        restore_terminal();
    }
}

impl Display for Screen {
    fn show(&mut self, view: &RunView, health: &Health) -> Result<bool, Failure> {
        let options = self.options;
        self.terminal.draw(|frame| {
            let area = frame.area();
            render(view, health, &options, area, frame.buffer_mut());
        })?;
        Ok(true)
    }

    fn quit_requested(&mut self) -> Result<bool, Failure> {
        while event::poll(Duration::ZERO)? {
            if let Event::Key(key) = event::read()?
                && key.kind == KeyEventKind::Press
            {
                // Raw mode turns Ctrl-C into a key rather than SIGINT.
                let ctrl_c =
                    key.code == KeyCode::Char('c') && key.modifiers.contains(KeyModifiers::CONTROL);
                match key.code {
                    _ if ctrl_c => return Ok(true),
                    KeyCode::Char('q') | KeyCode::Esc => return Ok(true),
                    KeyCode::Char('+' | '=') | KeyCode::Right => self.options.widen(),
                    KeyCode::Char('-' | '_') | KeyCode::Left => self.options.narrow(),
                    _ => {}
                }
            }
        }
        Ok(false)
    }
}
