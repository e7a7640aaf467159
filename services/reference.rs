//! `reference`: publishes the figure-of-eight reference one tick ahead: sample 0 at start, then
//! sample k+1 as soon as pose k is out, so the controller always has it when pose k+1 arrives.

use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::Duration;

use clap::Parser;
use neuroadaptive::paper::reference::ReferenceGenerator;
use neuroadaptive::process::bus::{self, Publisher, Subscriber};
use neuroadaptive::process::cli::{Failure, ProcessArgs, announce_ready, exit_with, stop_flag};
use neuroadaptive::process::clock::monotonic_ns;
use neuroadaptive::wire::samples::{self, RUN_RUNNING};

/// Reference generator of a run (eq 37).
#[derive(Parser, Debug)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
}

fn run(args: Args) -> Result<(), Failure> {
    let setup = args.process.setup()?;
    let (shape, period) = (&setup.scenario.reference, setup.scenario.timing.period_s);
    let stop = stop_flag()?;
    let node = bus::node(&setup.run, "reference")?;
    let references = Publisher::open(&node, &bus::REFERENCE)?;
    let poses = Subscriber::open(&node, &bus::POSE)?;
    let states = Subscriber::open(&node, &bus::RUN_STATE)?;
    let mut generator = ReferenceGenerator::new(shape, period);
    let publish = |generator: &mut ReferenceGenerator| {
        let sample = generator.next_sample();
        references.send(samples::Reference::from_sample(&sample, monotonic_ns()))
    };
    publish(&mut generator)?;
    announce_ready();
    while !stop.load(Ordering::SeqCst) {
        poses.wait(Duration::from_millis(100))?;
        while let Some(pose) = poses.receive()? {
            let wanted = pose.tick + 1;
            if generator.next_tick() + 1 < wanted {
                // Joined a running set: skip ahead instead of replaying every old sample.
                generator = ReferenceGenerator::starting_at(shape, period, wanted);
            }
            while generator.next_tick() <= wanted {
                publish(&mut generator)?;
            }
        }
        while let Some(state) = states.receive()? {
            if state.state != RUN_RUNNING {
                return Ok(());
            }
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    exit_with("reference", run(Args::parse()))
}
