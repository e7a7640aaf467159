//! The `monitor` program: a live view of a running set, attached at any moment and left at any
//! moment, on the run's machine or, with `--remote`, from another one through the run's bridge
//! over Zenoh.
//!
//! It is read-only: locally it opens only subscribers (pose, reference, status, run state) and
//! never a publisher, so it can never command the plant or take a publisher slot of the run. It
//! does not slow the loop either: with safe overflow a publisher never waits for a subscriber,
//! and the pose, reference and status are polled, so their publishers notify nobody here; only
//! the run state (once a second and at the end) wakes the monitor, so it leaves before the
//! supervisor clears the run. Remotely it only subscribes to the run's keys.
//!
//! It ends with the run: [`watch`] returns on the plant's final state, and fails when there is
//! no such run or when the run's processes vanish without one. A remote monitor waits for a lost
//! link to come back. The sources are [`crate::program::monitor::source`], the view
//! [`crate::view`], where it goes [`display`].

pub mod display;
#[cfg(feature = "foxglove")]
pub mod foxglove;
#[cfg(feature = "remote")]
pub mod remote_source;
#[cfg(feature = "ros2")]
pub mod ros2;
pub mod source;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::process::bus::{self, RunName};
use crate::process::cli::{Failure, stop_flag};
use crate::process::clock::monotonic_ns;
use crate::program::monitor::source::{
    Delivery, LocalSource, SampleSource, SampleTap, Topics, run_is_present,
};
use crate::say;
use crate::view::{
    Health, PoseAges, RunView, SILENCE_LIMIT, ending_message, no_run_message, vanished_message,
};
use display::{Display, Plain, Screen};

/// What to watch and how (the `monitor` program's flags, checked).
#[derive(Debug, Clone, PartialEq)]
pub struct MonitorOptions {
    pub run: RunName,
    /// One line per second on stdout instead of the full-screen view.
    pub plain: bool,
    /// How long to wait for a run that is not there yet; None: as long as it takes.
    pub wait: Option<Duration>,
    /// The tick period to show the simulated time in; None: the run's own.
    pub period: Option<f64>,
    /// The Zenoh endpoint of the run's bridge, to watch from another machine.
    pub remote: Option<String>,
    /// Zenoh's own configuration file for `remote`, passed through unchanged.
    pub zenoh_config: Option<PathBuf>,
    /// Serve the run to Foxglove on this address instead of showing it.
    pub foxglove: Option<SocketAddr>,
    /// Mirror the run into ROS 2 instead of showing it, in this namespace (absolute).
    pub ros2: Option<Ros2Options>,
    /// Started by the supervisor (`--supervised`): say `ready` once mirroring, no line a second.
    pub supervised: bool,
}

/// Where a mirror puts the run in the ROS 2 graph.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ros2Options {
    /// The DDS domain (`ROS_DOMAIN_ID`'s).
    pub domain: u16,
    pub namespace: String,
}

/// How often the view is refreshed.
const REFRESH: Duration = Duration::from_millis(250);
/// The period shown when neither `--period` nor the run gives one (the paper's T).
const DEFAULT_PERIOD_S: f64 = 0.01;
/// Longest single wait, so that a stop request or a key is seen promptly.
const SLICE: Duration = Duration::from_millis(100);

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

/// Where a followed run goes: shown on `display`, and every sample to `tap` (a Foxglove server,
/// a ROS 2 mirror).
struct Outputs<'a> {
    display: &'a mut dyn Display,
    tap: Option<&'a mut (dyn SampleTap + 'static)>,
}

/// Follows the run until it ends, the user quits, or it vanishes (an error); the poses' ages go
/// to `ages`.
fn follow(
    run: &RunName,
    source: &mut dyn SampleSource,
    outputs: Outputs,
    stop: &AtomicBool,
    chosen_period: Option<f64>,
    ages: &mut PoseAges,
    wait: Option<Duration>,
) -> Result<Ending, Failure> {
    let Outputs { display, mut tap } = outputs;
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
        // refresh, or sooner when the tap asks.
        let slice = tap
            .as_deref()
            .and_then(|tap| tap.poll_every())
            .map_or(SLICE, |every| every.min(SLICE));
        source.wait(
            next_refresh
                .saturating_duration_since(Instant::now())
                .min(slice),
        )?;
        let mut delivery = Delivery {
            view: &mut view,
            ages: &mut *ages,
            tap: tap.as_deref_mut(),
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
            // The tap sees the final state too (a mirror reports it at once).
            if let Some(tap) = tap.as_deref_mut() {
                tap.refresh(&view, &health);
            }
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
        if let Some(tap) = tap.as_deref_mut() {
            // The run's processes, for the restarts a tap reports (a mirror's /diagnostics).
            if let Some(alive) = source.processes()? {
                view.see_processes(alive);
            }
            tap.refresh(&view, &health);
        }
        match health {
            Health::NoRun => {
                return Err(Failure::runtime(no_run_message(
                    run.as_str(),
                    &bus::runs_going(),
                )));
            }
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
            return Err(Failure::runtime(no_run_message(
                run.as_str(),
                &bus::runs_going(),
            )));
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

/// The source the options ask for: the run's topics here, or its bridge over Zenoh.
fn open_source(
    options: &MonitorOptions,
    stop: &AtomicBool,
) -> Result<Box<dyn SampleSource>, Failure> {
    let run = &options.run;
    match &options.remote {
        None => {
            await_local_run(run, options.wait, stop)?;
            let topics = match options.foxglove.is_some() || options.ros2.is_some() {
                true => Topics::Logged,
                false => Topics::Viewed,
            };
            Ok(Box::new(LocalSource::open(run, topics)?))
        }
        #[cfg(feature = "remote")]
        Some(endpoint) => Ok(Box::new(
            crate::program::monitor::remote_source::RemoteSource::open(
                run,
                endpoint,
                options.zenoh_config.as_deref(),
            )?,
        )),
        #[cfg(not(feature = "remote"))]
        Some(_) => Err(Failure::bad_input(
            "--remote: this build has no remote monitors (build with the cargo feature `remote`)",
        )),
    }
}

/// Watches the run until it ends (Ok, its ending said on stdout), the user quits (Ok) or it is
/// not there or vanishes (an error that says so).
pub fn watch(options: &MonitorOptions) -> Result<(), Failure> {
    let (run, wait, period) = (&options.run, options.wait, options.period);
    let stop = stop_flag()?;
    if let Some(address) = options.foxglove {
        check_can_serve(address)?;
    }
    let mut source = open_source(options, &stop)?;
    let mut ages = PoseAges::default();
    let ending = if let Some(address) = options.foxglove {
        serve_foxglove(options, source.as_mut(), address, &stop, &mut ages)
    } else if let Some(ros2) = &options.ros2 {
        serve_ros2(options, ros2, source.as_mut(), &stop, &mut ages)
    } else {
        if options.plain {
            say!("monitor: {}", source.attached_line());
        }
        let mut show = |display: &mut dyn Display| {
            let outputs = Outputs { display, tap: None };
            follow(
                run,
                source.as_mut(),
                outputs,
                &stop,
                period,
                &mut ages,
                wait,
            )
        };
        match options.plain {
            true => show(&mut Plain::default()),
            // The screen is dropped (the terminal restored) before anything is printed.
            false => show(&mut Screen::open()?),
        }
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

/// Follows the run as the options say, every sample to `tap` (the Foxglove server, the ROS 2
/// mirror), the view to `display`.
#[cfg(any(feature = "foxglove", feature = "ros2"))]
fn serve(
    options: &MonitorOptions,
    source: &mut dyn SampleSource,
    display: &mut dyn Display,
    tap: &mut (dyn SampleTap + 'static),
    stop: &AtomicBool,
    ages: &mut PoseAges,
) -> Result<Ending, Failure> {
    let outputs = Outputs {
        display,
        tap: Some(tap),
    };
    follow(
        &options.run,
        source,
        outputs,
        stop,
        options.period,
        ages,
        options.wait,
    )
}

/// Fails at once, before waiting for the run, when `address` cannot be served (a port in use,
/// an address not of this machine): the server itself binds it once the run is there.
fn check_can_serve(address: SocketAddr) -> Result<(), Failure> {
    std::net::TcpListener::bind(address)
        .map(drop)
        .map_err(|e| Failure::runtime(format!("--foxglove {address}: cannot serve there: {e}")))
}

/// Follows the run as `--plain` does, every sample served to Foxglove on `address`; says where
/// it serves, and at the end how many clients it had and what it refused.
/// `--foxglove ADDR:PORT`: an address and port (`127.0.0.1:8765`, `[::1]:8765`) or a host name
/// and port (`localhost:8765`, resolved here; of its addresses the first IPv4 one).
pub fn listen_address(text: &str) -> Result<SocketAddr, String> {
    use std::net::ToSocketAddrs;
    if let Ok(address) = text.parse() {
        return Ok(address);
    }
    let not_one = |why: String| {
        format!(
            "--foxglove {text}: not an ADDR:PORT ({why}), e.g. 127.0.0.1:8765 or localhost:8765"
        )
    };
    let resolved: Vec<SocketAddr> = text
        .to_socket_addrs()
        .map_err(|e| not_one(e.to_string()))?
        .collect();
    resolved
        .iter()
        .find(|a| a.is_ipv4())
        .or(resolved.first())
        .copied()
        .ok_or_else(|| not_one("the name has no address".into()))
}

#[cfg(feature = "foxglove")]
fn serve_foxglove(
    options: &MonitorOptions,
    source: &mut dyn SampleSource,
    address: SocketAddr,
    stop: &AtomicBool,
    ages: &mut PoseAges,
) -> Result<Ending, Failure> {
    use crate::program::monitor::foxglove::server::FoxgloveServer;
    let mut server = FoxgloveServer::start(address, &source.description())?;
    say!("monitor: {}", source.attached_line());
    say!(
        "monitor: serving Foxglove on ws://{} (Foxglove: Open connection, Foxglove WebSocket)",
        server.address()
    );
    let ending = serve(
        options,
        source,
        &mut Plain::default(),
        &mut server,
        stop,
        ages,
    );
    let address = server.address();
    let (clients, cut_off) = server.finish();
    say!(
        "monitor: served ws://{address} to {} client(s), at most {} at once; {} client input(s) refused{}",
        clients.ever,
        clients.peak,
        clients.refused,
        if cut_off {
            "; clients that had stopped reading were cut off"
        } else {
            ""
        }
    );
    ending
}

/// Follows the run as `--plain` does, every sample mirrored into ROS 2; says the node and
/// domain, and at the end what it published.
#[cfg(feature = "ros2")]
fn serve_ros2(
    options: &MonitorOptions,
    ros2: &Ros2Options,
    source: &mut dyn SampleSource,
    stop: &AtomicBool,
    ages: &mut PoseAges,
) -> Result<Ending, Failure> {
    use ros2::{Ros2Mirror, StampSource};
    let stamps = match options.remote {
        Some(_) => StampSource::Remote,
        None => StampSource::ThisMachine,
    };
    let mut mirror = Ros2Mirror::start(&options.run, ros2.domain, &ros2.namespace, stamps)?;
    say!("monitor: {}", source.attached_line());
    say!("monitor: {}", mirror.serving_line());
    let mut display = match options.supervised {
        true => {
            crate::process::cli::announce_ready();
            Plain::events_only()
        }
        false => Plain::default(),
    };
    let ending = serve(options, source, &mut display, &mut mirror, stop, ages);
    // DDS sends from its own threads: a moment for the last messages (the final report) to
    // reach the readers before the participant goes.
    std::thread::sleep(ros2::FINAL_GRACE);
    say!("monitor: {}", mirror.finish_line());
    ending
}

#[cfg(not(feature = "ros2"))]
fn serve_ros2(
    _options: &MonitorOptions,
    _ros2: &Ros2Options,
    _source: &mut dyn SampleSource,
    _stop: &AtomicBool,
    _ages: &mut PoseAges,
) -> Result<Ending, Failure> {
    Err(Failure::bad_input(
        "--ros2: this build has no ROS 2 mirror (build with the cargo feature `ros2`)",
    ))
}

#[cfg(not(feature = "foxglove"))]
fn serve_foxglove(
    _options: &MonitorOptions,
    _source: &mut dyn SampleSource,
    _address: SocketAddr,
    _stop: &AtomicBool,
    _ages: &mut PoseAges,
) -> Result<Ending, Failure> {
    Err(Failure::bad_input(
        "--foxglove: this build has no Foxglove server (build with the cargo feature `foxglove`)",
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_listen_address_may_name_its_host() {
        let local: SocketAddr = "127.0.0.1:8765".parse().unwrap();
        assert_eq!(listen_address("127.0.0.1:8765"), Ok(local));
        assert_eq!(listen_address("localhost:8765"), Ok(local));
        assert_eq!(
            listen_address("[::1]:8765"),
            Ok("[::1]:8765".parse().unwrap())
        );
        let refused = listen_address("localhost").unwrap_err();
        assert!(
            refused.starts_with("--foxglove localhost: not an ADDR:PORT ("),
            "{refused}"
        );
    }
}
