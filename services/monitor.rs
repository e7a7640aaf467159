//! `monitor`: a live view of a running set, attached at any moment and left at any moment.
//!
//! It is read-only: it opens only [`Subscriber`]s (pose, reference, status, run state) and never
//! a publisher, so it can never command the plant or take a publisher slot of the run. It does
//! not slow the loop either: with safe overflow a publisher never waits for a subscriber, and
//! the monitor sleeps on the run-state listener alone (woken once a second and at the end, so it
//! leaves before the supervisor clears the run). The other listeners are never drained: after
//! their first wake-up iceoryx2 sees the notification pending and sends no more, so a monitor
//! costs the plant and the controller an atomic check per sample, not a syscall.
//!
//! It ends with the run: exit 0 on the plant's final state, 1 when there is no such run or when
//! the run's processes vanish without one. The view logic is in [`neuroadaptive::process::monitor_view`].

use std::fmt::Debug;
use std::io::{IsTerminal, Write};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use clap::Parser;
use iceoryx2::prelude::{LogLevel, Node, ZeroCopySend, ipc, set_log_level};
use neuroadaptive::process::bus::{self, RunName, Subscriber};
use neuroadaptive::process::cli::{Failure, exit_with, stop_flag};
use neuroadaptive::process::monitor_view::{
    Health, NODE_NAME, Presence, RunView, ViewOptions, ending_message, judge, no_run_message,
    render, vanished_message,
};
use neuroadaptive::wire::samples;
use ratatui::crossterm::cursor::Show;
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use ratatui::crossterm::execute;

/// Live view of a running set: charts of the errors, command, mean diag(P) and timing, the
/// x-y path against the reference, and the latest numbers.
#[derive(Parser, Debug)]
struct Args {
    /// Name of the run to watch.
    #[arg(long, default_value = bus::DEFAULT_RUN)]
    run: String,
    /// One line per second on stdout instead of the full-screen view (for logs and tests).
    #[arg(long)]
    plain: bool,
    /// Tick period of the run's scenario (timing.period_s), for the simulated time shown.
    #[arg(long, default_value_t = 0.01)]
    period: f64,
}

/// How often the view is refreshed.
const REFRESH: Duration = Duration::from_millis(250);
/// How often `--plain` prints a line.
const PLAIN_EVERY: Duration = Duration::from_secs(1);
/// Longest single wait, so that a stop request or a key is seen promptly.
const SLICE: Duration = Duration::from_millis(100);

/// The monitor's subscriptions to one run.
struct Feeds {
    poses: Subscriber<samples::Pose>,
    references: Subscriber<samples::Reference>,
    statuses: Subscriber<samples::Status>,
    states: Subscriber<samples::RunState>,
}

impl Feeds {
    fn open(node: &Node<ipc::Service>) -> Result<Self, Failure> {
        Ok(Feeds {
            // Polled: the loop's publishers spend nothing on a monitor. Only the run state (once
            // a second, and at the end) wakes it.
            poses: Subscriber::open_polled(node, &bus::POSE)?,
            references: Subscriber::open_polled(node, &bus::REFERENCE)?,
            statuses: Subscriber::open_polled(node, &bus::STATUS)?,
            states: Subscriber::open(node, &bus::RUN_STATE)?,
        })
    }

    /// Moves every pending sample into the view; true when any arrived.
    fn pump(&self, view: &mut RunView) -> Result<bool, Failure> {
        let poses = take_all(&self.poses, |s| view.push_pose(s))?;
        let references = take_all(&self.references, |s| view.push_reference(s))?;
        let statuses = take_all(&self.statuses, |s| view.push_status(s))?;
        let states = take_all(&self.states, |s| view.push_run_state(s))?;
        Ok(poses || references || statuses || states)
    }
}

/// Hands every pending sample of one topic to `push`; true when there was any.
fn take_all<T: Debug + Copy + ZeroCopySend + 'static>(
    subscriber: &Subscriber<T>,
    mut push: impl FnMut(T),
) -> Result<bool, Failure> {
    let mut any = false;
    while let Some(sample) = subscriber.receive()? {
        push(sample);
        any = true;
    }
    Ok(any)
}

/// Where the view goes: a line a second on stdout, or the full screen.
trait Display {
    fn show(&mut self, view: &RunView, health: &Health) -> Result<(), Failure>;
    /// Whether the user asked to quit (never blocks).
    fn quit_requested(&mut self) -> Result<bool, Failure>;
}

#[derive(Default)]
struct Plain {
    last_line: Option<Instant>,
}

impl Display for Plain {
    fn show(&mut self, view: &RunView, health: &Health) -> Result<(), Failure> {
        let due = self.last_line.is_none_or(|t| t.elapsed() >= PLAIN_EVERY);
        if due && view.last_tick().is_some() {
            self.last_line = Some(Instant::now());
            let mut out = std::io::stdout().lock();
            writeln!(out, "{}", view.plain_line(health))?;
            out.flush()?;
        }
        Ok(())
    }

    fn quit_requested(&mut self) -> Result<bool, Failure> {
        Ok(false)
    }
}

/// The full-screen view; the terminal is restored when it is dropped and on a panic.
struct Screen {
    terminal: ratatui::DefaultTerminal,
    options: ViewOptions,
}

/// Leaves raw mode and the alternate screen and shows the cursor again.
fn restore_terminal() {
    ratatui::restore();
    let _ = execute!(std::io::stdout(), Show);
}

impl Screen {
    fn open() -> Result<Self, Failure> {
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
    fn show(&mut self, view: &RunView, health: &Health) -> Result<(), Failure> {
        let options = self.options;
        self.terminal.draw(|frame| {
            let area = frame.area();
            render(view, health, &options, area, frame.buffer_mut());
        })?;
        Ok(())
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

fn presence(run: &RunName) -> Result<Presence, Failure> {
    let nodes = bus::alive_nodes(run)?;
    Ok(Presence::of(nodes.iter().map(|(name, _)| name.as_str())))
}

/// How following a run ended, when it did not fail.
enum Ending {
    RunEnded(String),
    Stopped,
}

/// Follows the run until it ends, the user quits, or it vanishes (an error).
fn follow(
    run: &RunName,
    feeds: &Feeds,
    display: &mut dyn Display,
    stop: &AtomicBool,
    period_s: f64,
) -> Result<Ending, Failure> {
    let mut view = RunView::new(run.as_str(), period_s);
    let (mut last_sample, mut received_any) = (Instant::now(), false);
    let mut next_refresh = Instant::now();
    loop {
        if stop.load(Ordering::SeqCst) || display.quit_requested()? {
            return Ok(Ending::Stopped);
        }
        // Wakes on a run-state sample (so the end is seen at once), else at the next refresh.
        feeds.states.wait(
            next_refresh
                .saturating_duration_since(Instant::now())
                .min(SLICE),
        )?;
        if feeds.pump(&mut view)? {
            (last_sample, received_any) = (Instant::now(), true);
        }
        if let Some(state) = view.ended() {
            return Ok(Ending::RunEnded(ending_message(run.as_str(), state)));
        }
        if Instant::now() < next_refresh {
            continue;
        }
        next_refresh = Instant::now() + REFRESH;
        let health = judge(last_sample.elapsed(), received_any, || presence(run))?;
        match health {
            Health::NoRun => return Err(Failure::runtime(no_run_message(run.as_str()))),
            Health::Vanished(silent) => {
                return Err(Failure::runtime(vanished_message(
                    run.as_str(),
                    silent,
                    view.last_tick(),
                )));
            }
            _ => display.show(&view, &health)?,
        }
    }
}

fn run(args: Args) -> Result<(), Failure> {
    let run = RunName::new(&args.run).map_err(Failure::bad_input)?;
    if !(args.period.is_finite() && args.period > 0.0) {
        return Err(Failure::bad_input(format!(
            "--period {}: must be a positive number of seconds",
            args.period
        )));
    }
    let stop = stop_flag()?;
    // Look before opening anything: opening a service of a run that is not there would create it.
    if presence(&run)? == Presence::Absent {
        return Err(Failure::runtime(no_run_message(run.as_str())));
    }
    let node = bus::node(&run, NODE_NAME)?;
    let feeds = Feeds::open(&node)?;
    let ending = if args.plain {
        println!("monitor: attached to run `{run}` (read-only)");
        follow(&run, &feeds, &mut Plain::default(), &stop, args.period)
    } else {
        // The screen is dropped (the terminal restored) before anything is printed.
        follow(&run, &feeds, &mut Screen::open()?, &stop, args.period)
    }?;
    if let Ending::RunEnded(message) = ending {
        // The supervisor clears the run's files once its own processes are gone; a monitor
        // leaving at that moment finds some already removed, which is no cause for a warning.
        set_log_level(LogLevel::Error);
        drop((feeds, node));
        println!("monitor: {message}");
    }
    Ok(())
}

fn main() -> ExitCode {
    exit_with("monitor", run(Args::parse()))
}
