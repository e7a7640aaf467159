//! `reference`: publishes the figure-of-eight reference ahead of its ticks, so the controller
//! always has sample k when pose k arrives.
//!
//! - Real time: [`LEAD`] ticks ahead, at the middle of each tick (half a period after the newest
//!   pose), without waking anyone: it never runs at the loop's critical instant, when the pose has
//!   gone out and the command is on its way back, and the controller reads it with the next pose.
//! - Lockstep (`--lockstep`): sample k+1 as soon as pose k is out, waking the controller, since the
//!   next pose follows at once.

use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::Duration;

use clap::Parser;
use neuroadaptive::paper::reference::ReferenceGenerator;
use neuroadaptive::process::bus::{self, Publisher, Subscriber};
use neuroadaptive::process::cli::{Failure, ProcessArgs, exit_with, stop_flag};
use neuroadaptive::process::clock::{monotonic_ns, next_mid_phase_ns, sleep_until_ns};
use neuroadaptive::wire::samples::{self, RUN_RUNNING};

/// Reference generator of a run (eq 37).
#[derive(Parser, Debug)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
    /// The plant runs in lockstep: follow its poses as they come.
    #[arg(long)]
    lockstep: bool,
}

/// Real time: how many ticks ahead of the newest pose the reference is published (a late wake-up
/// of up to a period and a half costs nothing).
const LEAD: u64 = 2;
/// Longest single sleep, so that a stop request is seen promptly.
const SLICE_NS: u64 = 100_000_000;

/// Publishes the samples up to tick `through` (skipping ahead when it joined a running set).
struct Publishing<'a> {
    shape: &'a neuroadaptive::config::ReferenceConfig,
    period: f64,
    generator: ReferenceGenerator,
    references: Publisher<samples::Reference>,
    wake_subscribers: bool,
}

impl Publishing<'_> {
    fn through(&mut self, through: u64) -> Result<(), Failure> {
        if self.generator.next_tick() + LEAD + 1 < through {
            // Joined a running set: skip ahead instead of replaying every old sample.
            self.generator = ReferenceGenerator::starting_at(
                self.shape,
                self.period,
                through.saturating_sub(LEAD),
            );
        }
        while self.generator.next_tick() <= through {
            let sample =
                samples::Reference::from_sample(&self.generator.next_sample(), monotonic_ns());
            if self.wake_subscribers {
                self.references.send(sample)?;
            } else {
                self.references.send_quietly(sample)?;
            }
        }
        Ok(())
    }
}

/// True once the plant has announced the end of the run.
fn run_over(states: &Subscriber<samples::RunState>) -> Result<bool, Failure> {
    while let Some(state) = states.receive()? {
        if state.state != RUN_RUNNING {
            return Ok(true);
        }
    }
    Ok(false)
}

fn run(args: Args) -> Result<(), Failure> {
    let setup = args.process.setup()?;
    let period = setup.scenario.timing.period_s;
    let period_ns = (period * 1e9).round() as u64;
    let stop = stop_flag()?;
    let node = bus::node(&setup.run, "reference")?;
    let mut publishing = Publishing {
        shape: &setup.scenario.reference,
        period,
        generator: ReferenceGenerator::new(&setup.scenario.reference, period),
        references: Publisher::open(&node, &bus::REFERENCE)?,
        wake_subscribers: args.lockstep,
    };
    let poses = if args.lockstep {
        Subscriber::open(&node, &bus::POSE)?
    } else {
        Subscriber::open_polled(&node, &bus::POSE)?
    };
    let states = Subscriber::open_polled(&node, &bus::RUN_STATE)?;
    publishing.through(if args.lockstep { 0 } else { LEAD - 1 })?;
    setup.announce_ready("reference");
    let mut wake_at = monotonic_ns() + period_ns;
    while !stop.load(Ordering::SeqCst) {
        if args.lockstep {
            poses.wait(Duration::from_millis(100))?;
        } else {
            let now = monotonic_ns();
            sleep_until_ns(wake_at.min(now + SLICE_NS));
            if monotonic_ns() < wake_at {
                continue;
            }
        }
        let mut newest = None;
        while let Some(pose) = poses.receive()? {
            newest = Some(pose);
        }
        if let Some(pose) = newest {
            let lead = if args.lockstep { 1 } else { LEAD };
            publishing.through(pose.tick + lead)?;
            wake_at = next_mid_phase_ns(pose.stamp_ns, period_ns, monotonic_ns() + 1);
        } else {
            wake_at = monotonic_ns() + period_ns / 2;
        }
        if run_over(&states)? {
            return Ok(());
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    exit_with("reference", run(Args::parse()))
}
