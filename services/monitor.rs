//! `monitor`: a live view of a running set, attached at any moment and left at any moment, on
//! the run's machine or, with `--remote`, from another one through the run's bridge over Zenoh.
//!
//! It is read-only: locally it opens only subscribers (pose, reference, status, run state) and
//! never a publisher, so it can never command the plant or take a publisher slot of the run. It
//! does not slow the loop either: with safe overflow a publisher never waits for a subscriber,
//! and the pose, reference and status are polled, so their publishers notify nobody here; only
//! the run state (once a second and at the end) wakes the monitor, so it leaves before the
//! supervisor clears the run. Remotely it only subscribes to the run's keys.
//!
//! It ends with the run: exit 0 on the plant's final state, 1 when there is no such run or when
//! the run's processes vanish without one. A remote monitor waits for a lost link to come back.
//! The sources are [`neuroadaptive::process::monitor_source`], the view
//! [`neuroadaptive::process::monitor_view`].

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use clap::Parser;
use neuroadaptive::process::bus::{self, RunName};
use neuroadaptive::process::cli::{Failure, exit_with, stop_flag};
use neuroadaptive::process::clock::monotonic_ns;
use neuroadaptive::process::monitor_source::{Delivery, LocalSource, SampleSource, run_is_present};
use neuroadaptive::process::monitor_view::{
    Health, PoseAges, RunView, SILENCE_LIMIT, ViewOptions, ending_message, no_run_message, render,
    vanished_message,
};
use neuroadaptive::say;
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
    /// How long to wait for a run that is not there yet (locally: its processes; remotely: its
    /// bridge), in seconds; 0 gives up at once [default: as long as it takes].
    #[arg(long, value_name = "SECONDS")]
    wait: Option<f64>,
    /// Tick period of the run's scenario (timing.period_s), for the simulated time shown
    /// [default: the run's own, which a local run's services carry; else 0.01].
    #[arg(long)]
    period: Option<f64>,
    /// Watch from another machine: the Zenoh endpoint of the run's bridge
    /// (`supervisor --remote`), e.g. tcp/robot.local:7447. Needs no iceoryx2 here.
    #[arg(long, value_name = "ENDPOINT")]
    remote: Option<String>,
    /// Zenoh's own configuration file (JSON5) for --remote, passed through unchanged: TLS,
    /// access control, ... (docs/remote.md). The endpoint of --remote is set over it.
    #[arg(long, value_name = "FILE", requires = "remote")]
    zenoh_config: Option<PathBuf>,
}

/// How often the view is refreshed.
const REFRESH: Duration = Duration::from_millis(250);
/// The period shown when neither `--period` nor the run gives one (the paper's T).
const DEFAULT_PERIOD_S: f64 = 0.01;
/// How often `--plain` prints a line.
const PLAIN_EVERY: Duration = Duration::from_secs(1);
/// Longest single wait, so that a stop request or a key is seen promptly.
const SLICE: Duration = Duration::from_millis(100);

/// Where the view goes: a line a second on stdout, or the full screen.
trait Display {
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
struct Plain {
    last_line: Option<Instant>,
    /// Whoever read the lines has gone (`monitor --plain | head -1`): the monitor ends, quietly.
    reader_gone: bool,
}

impl Plain {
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
        if !(due && view.last_tick().is_some()) {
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

/// How following a run ended, when it did not fail.
enum Ending {
    RunEnded(String),
    Stopped,
}

/// Says when the link of a remote monitor is lost, when it is back, and when it has not come up
/// for a while at the start, with `hint` (what the source found out about why) or a general one
/// (nothing for a local monitor).
fn link_change(
    before: &Health,
    now: &Health,
    run: &RunName,
    hint: impl FnOnce() -> Option<String>,
) -> Option<String> {
    let lost = |h: &Health| matches!(h, Health::LinkLost(_));
    let long_unreached =
        |h: &Health| matches!(h, Health::Connecting(waited) if *waited >= SILENCE_LIMIT);
    match (lost(before), lost(now)) {
        (false, true) => Some(format!(
            "link to run `{run}` lost: its bridge is not reachable (waiting for it to come back)"
        )),
        (true, false) => Some(format!("link to run `{run}` back")),
        _ if long_unreached(now) && !long_unreached(before) => Some(format!(
            "run `{run}`'s bridge not reached yet: {}; still trying",
            hint().unwrap_or_else(|| "is the run started with --remote?".into())
        )),
        _ => None,
    }
}

/// Follows the run until it ends, the user quits, or it vanishes (an error); the poses' ages go
/// to `ages`.
fn follow(
    run: &RunName,
    source: &mut dyn SampleSource,
    display: &mut dyn Display,
    stop: &AtomicBool,
    chosen_period: Option<f64>,
    ages: &mut PoseAges,
    wait: Option<Duration>,
) -> Result<Ending, Failure> {
    let first_period = chosen_period
        .or_else(|| source.period_s())
        .unwrap_or(DEFAULT_PERIOD_S);
    let mut view = RunView::new(run.as_str(), first_period);
    let (mut last_sample, mut received_any) = (Instant::now(), false);
    let mut next_refresh = Instant::now();
    let mut health = Health::Starting;
    loop {
        if stop.load(Ordering::SeqCst) || display.quit_requested()? {
            return Ok(Ending::Stopped);
        }
        // Wakes on a run-state sample (locally: so the end is seen at once), else at the next
        // refresh.
        source.wait(
            next_refresh
                .saturating_duration_since(Instant::now())
                .min(SLICE),
        )?;
        let mut delivery = Delivery {
            view: &mut view,
            ages: &mut *ages,
        };
        // The run's own period, unless --period gave one (a remote source learns it with the
        // link).
        if let Some(period) = chosen_period.or_else(|| source.period_s()) {
            delivery.view.set_period(period);
        }
        if source.pump(&mut delivery)? {
            (last_sample, received_any) = (Instant::now(), true);
        }
        if let Some(state) = view.ended() {
            return Ok(Ending::RunEnded(ending_message(run.as_str(), state)));
        }
        if Instant::now() < next_refresh {
            continue;
        }
        next_refresh = Instant::now() + REFRESH;
        let now = source.health(last_sample.elapsed(), received_any)?;
        if let Some(message) = link_change(&health, &now, run, || source.unreached_hint()) {
            display.event(&message)?;
        }
        health = now;
        match health {
            Health::NoRun => return Err(Failure::runtime(no_run_message(run.as_str()))),
            Health::Connecting(waited) if wait.is_some_and(|w| waited >= w) => {
                let hint = source
                    .unreached_hint()
                    .unwrap_or_else(|| "is the run started with --remote?".into());
                return Err(Failure::runtime(format!(
                    "run `{run}`'s bridge not reached within {:.1} s: {hint}",
                    waited.as_secs_f64()
                )));
            }
            Health::Vanished(silent) => {
                return Err(Failure::runtime(vanished_message(
                    run.as_str(),
                    silent,
                    view.last_tick(),
                )));
            }
            _ => {
                if display.show(&view, &health)?
                    && let Some(pose) = view.pose()
                {
                    ages.record_display(pose.stamp_ns, monotonic_ns());
                }
            }
        }
    }
}

/// The source `args` ask for: the run's topics here, or its bridge over Zenoh.
/// Waits for a local run to be there (at most `wait`, forever when None), saying so once.
fn await_local_run(
    run: &RunName,
    wait: Option<Duration>,
    stop: &AtomicBool,
) -> Result<(), Failure> {
    let started = Instant::now();
    let mut said = false;
    while !run_is_present(run)? {
        if wait.is_some_and(|w| started.elapsed() >= w) || stop.load(Ordering::SeqCst) {
            return Err(Failure::runtime(no_run_message(run.as_str())));
        }
        if !said {
            say!("monitor: {}", waiting_line(run, wait));
            said = true;
        }
        std::thread::sleep(SLICE);
    }
    Ok(())
}

/// What a monitor says while it waits for its run.
fn waiting_line(run: &RunName, wait: Option<Duration>) -> String {
    let limit = match wait {
        Some(w) => format!("for up to {} s", w.as_secs_f64()),
        None => "until it starts (--wait S gives up after S s; Ctrl-C stops)".into(),
    };
    format!("no run `{run}` yet: waiting {limit}")
}

fn open_source(
    run: &RunName,
    args: &Args,
    wait: Option<Duration>,
    stop: &AtomicBool,
) -> Result<Box<dyn SampleSource>, Failure> {
    match &args.remote {
        None => {
            await_local_run(run, wait, stop)?;
            Ok(Box::new(LocalSource::open(run)?))
        }
        #[cfg(feature = "remote")]
        Some(endpoint) => Ok(Box::new(
            neuroadaptive::process::remote::source::RemoteSource::open(
                run,
                endpoint,
                args.zenoh_config.as_deref(),
            )?,
        )),
        #[cfg(not(feature = "remote"))]
        Some(_) => Err(Failure::bad_input(
            "--remote: this build has no remote monitors (build with the cargo feature `remote`)",
        )),
    }
}

fn run(args: Args) -> Result<(), Failure> {
    let run = RunName::new(&args.run).map_err(Failure::bad_input)?;
    if let Some(period) = args.period.filter(|p| !(p.is_finite() && *p > 0.0)) {
        return Err(Failure::bad_input(format!(
            "--period {period}: must be a positive number of seconds"
        )));
    }
    let wait = match args.wait {
        Some(s) if s.is_finite() && s >= 0.0 => Some(Duration::from_secs_f64(s)),
        Some(s) => {
            return Err(Failure::bad_input(format!(
                "--wait {s}: must be a number of seconds, 0 or more"
            )));
        }
        None => None,
    };
    let stop = stop_flag()?;
    let mut source = open_source(&run, &args, wait, &stop)?;
    let mut ages = PoseAges::default();
    let ending = if args.plain {
        say!("monitor: {}", source.attached_line());
        let mut plain = Plain::default();
        follow(
            &run,
            source.as_mut(),
            &mut plain,
            &stop,
            args.period,
            &mut ages,
            wait,
        )
    } else {
        // The screen is dropped (the terminal restored) before anything is printed.
        let mut screen = Screen::open()?;
        follow(
            &run,
            source.as_mut(),
            &mut screen,
            &stop,
            args.period,
            &mut ages,
            wait,
        )
    };
    // `say!`: a reader that has gone gets no more lines, and no error.
    if let Some(line) = ages.report() {
        say!("monitor: {line}");
    }
    if let Ending::RunEnded(message) = ending? {
        source.leave();
        say!("monitor: {message}");
    }
    Ok(())
}

fn main() -> ExitCode {
    exit_with("monitor", run(Args::parse()))
}
