//! The logger's runner: hands every sample of the run to the [`Recorder`].
//!
//! It asks every topic for its publisher's whole history (`bus::HISTORY` samples), so a logger
//! restarted after a kill first receives what was published while it was down, and the run
//! folder stays whole; samples of ticks that already have their row are ignored.
//!
//! In real time it wakes on its own, every [`DRAIN_EVERY_TICKS`] ticks at the middle of a tick,
//! and drains every topic: no sample of the loop wakes it, so it never competes with the loop's
//! critical instant. In lockstep it is woken by each status, and the plant keeps within its
//! progress.

use std::fmt::Debug;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::prelude::{Node, ZeroCopySend, ipc};

use crate::config::Role;
use crate::process::bus::{self, BusError, Publisher, Subscriber};
use crate::process::cli::{Failure, ProcessSetup};
use crate::process::clock::{monotonic_ns, next_mid_phase_ns};
use crate::process::runner::{Cadence, Skeleton};
use crate::process::wait::Events;
use crate::run::recorder::Recorder;
use crate::wire::samples;

/// Real time: the logger drains its topics every this many ticks (100 ms at T = 10 ms; the
/// subscriber buffers hold 10 s).
const DRAIN_EVERY_TICKS: u64 = 10;

/// After the plant's final word, how long to wait for the last samples.
const DRAIN_GRACE: Duration = Duration::from_secs(2);
/// Stopped by a signal, how long to wait for the plant's final word.
const FINAL_WORD_WAIT: Duration = Duration::from_millis(500);
/// Longest single wait, so that a stop request is seen promptly.
const SLICE: Duration = Duration::from_millis(100);

/// What the logger's command line chooses besides the common flags.
#[derive(Debug, Clone, Copy)]
pub struct LoggerOptions {
    pub cadence: Cadence,
    /// Continue the run folder of a logger that died (the supervisor's restart).
    pub resume: bool,
}

/// Records the run into `out` (its `setup.scenario` is the one the plant runs) until the plant's
/// last tick is written or a stop is requested; returns the folder.
pub fn run(
    setup: &ProcessSetup,
    out: &Path,
    options: LoggerOptions,
    stop: &AtomicBool,
) -> Result<PathBuf, Failure> {
    let lockstep = options.cadence == Cadence::Lockstep;
    let skeleton = Skeleton::open(setup, Role::Logger)?;
    let topics = Topics::open(skeleton.node(), lockstep)?;
    let progress = Publisher::open(skeleton.node(), &bus::LOGGER_PROGRESS)?;
    let waitset = bus::waitset()?;
    // Only a lockstep logger is woken, by the status and the run state.
    let events = match lockstep {
        true => Some(Events::attach(
            &waitset,
            &[&topics.statuses, &topics.states],
        )?),
        false => None,
    };
    let mut recorder =
        Recorder::create(out, &setup.scenario, setup.seed, lockstep, options.resume)?;
    if !options.resume {
        bus::write_tool_config(&setup.run, out)?;
    }
    skeleton.announce_ready();
    let mut logging = Logging {
        topics: &topics,
        progress: &progress,
        recorder: &mut recorder,
    };
    let interrupted_by_signal = logging.record(&skeleton, events.as_ref(), stop)?;
    Ok(recorder.finish(interrupted_by_signal)?)
}

/// Real time: when the logger drains its topics next, `now_ns`: at the middle of a tick of the
/// grid through `anchor_ns` (the newest pose's stamp), [`DRAIN_EVERY_TICKS`] from now.
fn next_drain_ns(anchor_ns: Option<u64>, now_ns: u64, period_ns: u64) -> u64 {
    let not_before = now_ns + (DRAIN_EVERY_TICKS * period_ns).saturating_sub(period_ns / 2);
    next_mid_phase_ns(anchor_ns.unwrap_or(now_ns), period_ns, not_before)
}

/// The logger's loop: its topics into its recorder.
struct Logging<'a> {
    topics: &'a Topics,
    progress: &'a Publisher<samples::LoggerProgress>,
    recorder: &'a mut Recorder,
}

impl Logging<'_> {
    /// Takes in the run until its end is written (false) or a stop is requested (true): woken
    /// by `events` in lockstep, on its own in real time.
    fn record(
        &mut self,
        skeleton: &Skeleton<'_>,
        events: Option<&Events<'_, '_>>,
        stop: &AtomicBool,
    ) -> Result<bool, Failure> {
        let (waiter, period_ns) = (skeleton.waiter(), skeleton.period_ns());
        let mut drain_at = monotonic_ns();
        let mut end_seen_at: Option<Instant> = None;
        loop {
            if stop.load(Ordering::SeqCst) {
                self.topics.await_final_word(self.recorder)?;
                return Ok(true);
            }
            match events {
                Some(events) => waiter.sleep_on(events, SLICE)?,
                None if !waiter.sleep_to(drain_at, SLICE) => continue,
                None => {}
            }
            let newest_pose = self.take_in()?;
            if self.recorder.run_ended() {
                end_seen_at.get_or_insert_with(Instant::now);
            }
            drain_at = next_drain_ns(newest_pose.map(|p| p.stamp_ns), monotonic_ns(), period_ns);
            if end_seen_at.is_some_and(|seen| {
                self.recorder.all_rows_written() || seen.elapsed() > DRAIN_GRACE
            }) {
                return Ok(false);
            }
        }
    }

    /// Takes in what came, writes what is ready and says how far it got; returns the newest pose.
    fn take_in(&mut self) -> Result<Option<samples::Pose>, Failure> {
        let last_pose = self.recorder.newest_pose();
        self.topics.take_in(self.recorder)?;
        // What is written is safe from a kill, and a lockstep plant may go on.
        self.recorder.write_ready()?;
        let newest_pose = self.recorder.newest_pose();
        if let Some(pose) = newest_pose.filter(|_| newest_pose != last_pose) {
            self.progress.send(samples::LoggerProgress {
                tick: pose.tick,
                stamp_ns: monotonic_ns(),
            })?;
        }
        Ok(newest_pose)
    }
}

/// The topics the logger takes in.
struct Topics {
    poses: Subscriber<samples::Pose>,
    references: Subscriber<samples::Reference>,
    /// The loop's references, for the rows (`references` is what run.mcap logs).
    references_ahead: Subscriber<samples::Reference>,
    statuses: Subscriber<samples::Status>,
    commands: Subscriber<samples::Command>,
    standby_commands: Subscriber<samples::Command>,
    applied: Subscriber<samples::Applied>,
    states: Subscriber<samples::RunState>,
}

/// Hands `into` every sample `from` has received.
fn take_all<T: Debug + Copy + ZeroCopySend>(
    from: &Subscriber<T>,
    mut into: impl FnMut(T) -> std::io::Result<()>,
) -> Result<(), Failure> {
    while let Some(sample) = from.receive()? {
        into(sample)?;
    }
    Ok(())
}

impl Topics {
    /// Every topic with its whole history: a restarted logger gets what was sent while it was
    /// down. `woken`: the status and the run state wake the logger.
    fn open(node: &Node<ipc::Service>, woken: bool) -> Result<Self, BusError> {
        Ok(Topics {
            poses: Subscriber::open_with_backlog(node, &bus::POSE, false)?,
            references: Subscriber::open_with_backlog(node, &bus::REFERENCE, false)?,
            references_ahead: Subscriber::open_with_backlog(node, &bus::REFERENCE_AHEAD, false)?,
            statuses: Subscriber::open_with_backlog(node, &bus::STATUS, woken)?,
            commands: Subscriber::open_with_backlog(node, &bus::COMMAND, false)?,
            standby_commands: Subscriber::open_with_backlog(node, &bus::STANDBY_COMMAND, false)?,
            applied: Subscriber::open_with_backlog(node, &bus::APPLIED, false)?,
            states: Subscriber::open_with_backlog(node, &bus::RUN_STATE, woken)?,
        })
    }

    /// Hands the recorder every sample received since the last call.
    fn take_in(&self, recorder: &mut Recorder) -> Result<(), Failure> {
        take_all(&self.poses, |s| recorder.pose(s))?;
        take_all(&self.references_ahead, |s| {
            recorder.reference_ahead(s);
            Ok(())
        })?;
        take_all(&self.references, |s| recorder.reference(s))?;
        take_all(&self.statuses, |s| recorder.status(s))?;
        take_all(&self.commands, |s| recorder.command(s))?;
        take_all(&self.standby_commands, |s| recorder.standby_command(s))?;
        take_all(&self.applied, |s| recorder.applied(s))?;
        take_all(&self.states, |s| recorder.run_state(s))
    }

    /// Stopped by a signal: the plant, stopped with it (a supervisor that died takes every
    /// child with it), announces how the run ended; its word and the samples before it are
    /// taken in for at most [`FINAL_WORD_WAIT`], so the folder says so instead of "unknown".
    fn await_final_word(&self, recorder: &mut Recorder) -> Result<(), Failure> {
        let started = Instant::now();
        loop {
            self.take_in(recorder)?;
            if recorder.run_ended() || started.elapsed() > FINAL_WORD_WAIT {
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_realtime_logger_drains_at_the_middle_of_a_tick_some_ten_ticks_on() {
        // T = 10 ms, the newest pose stamped at 1 s: mid-phases at 1.005 s + k·10 ms.
        let period = 10_000_000;
        assert_eq!(
            next_drain_ns(Some(1_000_000_000), 1_000_200_000, period),
            1_105_000_000
        );
        assert_eq!(
            next_drain_ns(Some(1_000_000_000), 1_006_000_000, period),
            1_105_000_000
        );
        assert_eq!(
            next_drain_ns(Some(1_000_000_000), 1_010_500_000, period),
            1_115_000_000
        );
        // No pose yet: the grid runs through now.
        assert_eq!(next_drain_ns(None, 2_000_000_000, period), 2_095_000_000);
    }
}
