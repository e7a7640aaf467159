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

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::config::Role;
use crate::process::bus::{self, Publisher, Subscriber};
use crate::process::cli::{Failure, ProcessSetup};
use crate::process::clock::{monotonic_ns, next_mid_phase_ns, sleep_until_ns};
use crate::process::runner::Timing;
use crate::run::recorder::Recorder;
use crate::wire::samples;

/// Real time: the logger drains its topics every this many ticks (100 ms at T = 10 ms; the
/// subscriber buffers hold 10 s).
const DRAIN_EVERY_TICKS: u64 = 10;

/// After the plant's final word, how long to wait for the last samples.
const DRAIN_GRACE: Duration = Duration::from_secs(2);
/// Stopped by a signal, how long to wait for the plant's final word.
const FINAL_WORD_WAIT: Duration = Duration::from_millis(500);

/// What the logger's command line chooses besides the common flags.
#[derive(Debug, Clone, Copy)]
pub struct LoggerOptions {
    pub timing: Timing,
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
    let lockstep = options.timing == Timing::Lockstep;
    let node = bus::node(&setup.run, Role::Logger.as_str())?;
    // Every topic's whole history: a restarted logger gets what was sent while it was down.
    // Only a lockstep logger is woken, by the status and the run state.
    let topics = Topics {
        poses: Subscriber::open_with_backlog(&node, &bus::POSE, false)?,
        references: Subscriber::open_with_backlog(&node, &bus::REFERENCE, false)?,
        statuses: Subscriber::open_with_backlog(&node, &bus::STATUS, lockstep)?,
        commands: Subscriber::open_with_backlog(&node, &bus::COMMAND, false)?,
        applied: Subscriber::open_with_backlog(&node, &bus::APPLIED, false)?,
        states: Subscriber::open_with_backlog(&node, &bus::RUN_STATE, lockstep)?,
    };
    let progress = Publisher::open(&node, &bus::LOGGER_PROGRESS)?;
    let waitset = bus::waitset()?;
    let _guards = if lockstep {
        Some((
            topics.statuses.attach_to(&waitset)?,
            topics.states.attach_to(&waitset)?,
        ))
    } else {
        None
    };
    let mut recorder =
        Recorder::create(out, &setup.scenario, setup.seed, lockstep, options.resume)?;
    if !options.resume {
        bus::write_tool_config(&setup.run, out)?;
    }
    setup.announce_ready(Role::Logger.as_str());

    let period_ns = (setup.scenario.timing.period_s * 1e9).round() as u64;
    let mut drain_at = monotonic_ns();
    let mut end_seen_at: Option<Instant> = None;
    let interrupted_by_signal = loop {
        if stop.load(Ordering::SeqCst) {
            topics.await_final_word(&mut recorder)?;
            break true;
        }
        if lockstep {
            bus::wait_for_wakeup(&waitset, Duration::from_millis(100))?;
            topics.statuses.drain_events()?;
            topics.states.drain_events()?;
        } else {
            sleep_until_ns(drain_at.min(monotonic_ns() + 100_000_000));
            if monotonic_ns() < drain_at {
                continue;
            }
        }
        let last_pose = recorder.newest_pose();
        topics.take_in(&mut recorder)?;
        if recorder.run_ended() {
            end_seen_at.get_or_insert_with(Instant::now);
        }
        // What is written is safe from a kill, and a lockstep plant may go on.
        recorder.write_ready()?;
        let newest_pose = recorder.newest_pose();
        if let Some(pose) = newest_pose.filter(|_| newest_pose != last_pose) {
            progress.send(samples::LoggerProgress {
                tick: pose.tick,
                stamp_ns: monotonic_ns(),
            })?;
        }
        // Real time: next at the middle of a tick, DRAIN_EVERY_TICKS from now.
        let anchor = newest_pose.map_or(monotonic_ns(), |p| p.stamp_ns);
        let not_before =
            monotonic_ns() + (DRAIN_EVERY_TICKS * period_ns).saturating_sub(period_ns / 2);
        drain_at = next_mid_phase_ns(anchor, period_ns, not_before);
        if end_seen_at
            .is_some_and(|seen| recorder.all_rows_written() || seen.elapsed() > DRAIN_GRACE)
        {
            break false;
        }
    };
    Ok(recorder.finish(interrupted_by_signal)?)
}

/// The topics the logger takes in.
struct Topics {
    poses: Subscriber<samples::Pose>,
    references: Subscriber<samples::Reference>,
    statuses: Subscriber<samples::Status>,
    commands: Subscriber<samples::Command>,
    applied: Subscriber<samples::Applied>,
    states: Subscriber<samples::RunState>,
}

impl Topics {
    /// Hands the recorder every sample received since the last call.
    fn take_in(&self, recorder: &mut Recorder) -> Result<(), Failure> {
        while let Some(pose) = self.poses.receive()? {
            recorder.pose(pose)?;
        }
        while let Some(reference) = self.references.receive()? {
            recorder.reference(reference)?;
        }
        while let Some(status) = self.statuses.receive()? {
            recorder.status(status)?;
        }
        while let Some(command) = self.commands.receive()? {
            recorder.command(command)?;
        }
        while let Some(sample) = self.applied.receive()? {
            recorder.applied(sample)?;
        }
        while let Some(state) = self.states.receive()? {
            recorder.run_state(state)?;
        }
        Ok(())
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
