//! The stall study in one process: the controller silent for 0.3, 1 and 2 s at three moments
//! (before the model change, right after it, late), frozen-and-thawed or killed-and-restarted,
//! over seeds 0-4, for a scenario. Prints, per case: how many runs stayed bounded, the largest
//! |v| and |w| applied after the stall (worst seed) against the undisturbed run's envelope
//! (largest after the first second, worst seed), and the median ticks until |(e1, e2)| is back
//! within its pre-stall RMS.
//!
//! With `--standby`, a standby runs beside the controller and its commands are applied over the
//! stall; each row also gives the worst jump at the switch back against the law's largest step
//! from tick to tick before the stall (and before the model change).
//!
//! `cargo run --release --example stall_study -- configs/paper.toml [--trusting] [--limits V,W]
//! [--standby] [--no-catch-up]`
//! `--trusting` steps the controller as if every tick followed the last one with its command
//! applied as sent (what the controller did before it checked: the comparison's "before").
//! `--no-catch-up` sets `controller.catch_up.max_ticks = 0` (a thawed controller does not
//! learn from the ticks it missed: the catch-up's "before").

use std::path::PathBuf;

use neuroadaptive::config::Scenario;
use neuroadaptive::paper::control::{ControlOutput, Controller, TickInput};
use neuroadaptive::run::stall::{self, Recovery, Stall};

const SEEDS: std::ops::Range<u64> = 0..5;
const LENGTHS_S: [f64; 3] = [0.3, 1.0, 2.0];
const MOMENTS: [(&str, f64); 3] = [("before", 8.0), ("after", 12.6), ("late", 20.0)];

fn main() -> Result<(), String> {
    let mut args = std::env::args().skip(1);
    let path = PathBuf::from(args.next().unwrap_or_else(|| "configs/paper.toml".into()));
    let rest: Vec<String> = args.collect();
    let trusting = rest.iter().any(|a| a == "--trusting");
    let standby = rest.iter().any(|a| a == "--standby");
    let mut scenario = Scenario::load(&path).map_err(|e| e.to_string())?;
    if rest.iter().any(|a| a == "--no-catch-up") {
        scenario.controller.catch_up.max_ticks = 0;
    }
    if let Some(limits) = rest
        .iter()
        .position(|a| a == "--limits")
        .map(|i| &rest[i + 1])
    {
        let (v, w) = limits
            .split_once(',')
            .and_then(|(v, w)| Some((v.parse().ok()?, w.parse().ok()?)))
            .ok_or_else(|| format!("--limits {limits}: expected V,W (m/s, rad/s)"))?;
        scenario.controller.limits = Some(neuroadaptive::config::CommandLimits { v, w });
    }
    let period = scenario.timing.period_s;
    let mut step = |c: &mut Controller, input: &TickInput| -> ControlOutput {
        if trusting {
            c.step(&input.pose, &input.reference)
        } else {
            c.step_at(input)
        }
    };
    let undisturbed: Vec<_> = SEEDS
        .map(|seed| stall::run(&scenario, seed, None, &mut step))
        .collect();
    println!(
        "{} ({}, limits {:?}, catch-up {} ticks, {}), seeds {}-{}",
        path.display(),
        if trusting { "trusting" } else { "checked" },
        scenario.controller.limits,
        scenario.controller.catch_up.max_ticks,
        if standby { "standby" } else { "no standby" },
        SEEDS.start,
        SEEDS.end - 1
    );
    println!(
        "| recovery | stall | at | bounded | max abs v after (envelope) | max abs w after (envelope) | ticks back within pre-stall RMS (median) | switch-back jump abs dv / dw (law's largest step) |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for recovery in [Recovery::Thawed, Recovery::Restarted] {
        for length in LENGTHS_S {
            for (moment, at) in MOMENTS {
                let stall = Stall {
                    from: (at / period).round() as u64,
                    ticks: (length / period).round() as u64,
                    recovery,
                    standby,
                };
                let reports: Vec<_> = SEEDS
                    .zip(&undisturbed)
                    .map(|(seed, clean)| {
                        let stalled = stall::run(&scenario, seed, Some(stall), &mut step);
                        stall::report(&scenario, &stall, &stalled, clean)
                    })
                    .collect();
                let worst = |pick: fn(&stall::StallReport) -> f64| {
                    reports.iter().map(pick).fold(0.0f64, f64::max)
                };
                let mut recoveries: Vec<u64> =
                    reports.iter().filter_map(|r| r.recovery_ticks).collect();
                recoveries.sort_unstable();
                let median = recoveries
                    .get(recoveries.len() / 2)
                    .map_or("never".to_string(), |t| t.to_string());
                println!(
                    "| {recovery:?} | {length} s | {moment} ({at} s) | {}/{} | {:.2} ({:.2}) | {:.2} ({:.2}) | {median} | {:.2} / {:.2} ({:.2} / {:.2}) |",
                    reports.iter().filter(|r| r.bounded).count(),
                    reports.len(),
                    worst(|r| r.after_stall.0),
                    worst(|r| r.envelope.0),
                    worst(|r| r.after_stall.1),
                    worst(|r| r.envelope.1),
                    worst(|r| r.switch_jump.0),
                    worst(|r| r.switch_jump.1),
                    worst(|r| r.law_step.0),
                    worst(|r| r.law_step.1),
                );
            }
        }
    }
    Ok(())
}
