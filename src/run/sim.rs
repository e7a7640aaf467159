//! The whole closed loop in one process, deterministic: scenario + seed -> trace and summary.
//! The process set reproduces exactly this loop across processes (lockstep mode).

use crate::config::Scenario;
use crate::paper::control::{Controller, TickInput};
use crate::paper::flags;
use crate::paper::plant::Plant;
use crate::paper::reference::ReferenceGenerator;
use crate::run::summary::{Summary, SummaryBuilder, diverged};
use crate::run::trace::TraceRow;

/// A finished in-process run.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    pub rows: Vec<TraceRow>,
    /// The three tracked weights after each tick's update (Figure 1 (d)), one entry per row.
    pub tracked_weights: Vec<[f64; 3]>,
    pub summary: Summary,
}

/// The plant's own flags for its current tick.
pub fn plant_flags(plant: &Plant) -> u32 {
    if plant.period_scale() != 1.0 {
        flags::MODEL_CHANGED
    } else {
        0
    }
}

/// Runs the scenario's loop and keeps every row (for a run folder).
pub fn run(scenario: &Scenario, seed: u64) -> RunOutcome {
    let ticks = scenario.ticks() as usize;
    let mut rows = Vec::with_capacity(ticks);
    let mut tracked_weights = Vec::with_capacity(ticks);
    let summary = run_with(scenario, seed, |row, weights| {
        rows.push(*row);
        tracked_weights.push(*weights);
    });
    RunOutcome {
        rows,
        tracked_weights,
        summary,
    }
}

/// Runs the scenario's loop and keeps only its summary (a compact sweep's row).
pub fn summarize(scenario: &Scenario, seed: u64) -> Summary {
    run_with(scenario, seed, |_, _| {})
}

/// The loop: at each tick k the controller sees pose q_k and reference sample k, commands u_k,
/// and the plant applies u_k over [k, k+1). Stops early on divergence. Each row goes to
/// `record` with the three tracked weights after its update.
fn run_with(
    scenario: &Scenario,
    seed: u64,
    mut record: impl FnMut(&TraceRow, &[f64; 3]),
) -> Summary {
    let period = scenario.timing.period_s;
    let mut plant = Plant::new(scenario, seed);
    let mut reference = ReferenceGenerator::new(&scenario.reference, period);
    let mut controller = Controller::new(scenario, seed);
    let mut summary = SummaryBuilder::new(scenario, seed);
    // What the plant applied over [k−1, k): in one process, always the command sent.
    let mut applied_before = None;
    for tick in 0..scenario.ticks() {
        let pose = plant.pose();
        let sample = reference.next_sample();
        let out = controller.step_at(&TickInput {
            tick,
            pose,
            reference: sample,
            applied_before,
        });
        let e = [out.e.x, out.e.y, out.e.z];
        let stop = diverged(&e, &scenario.evaluation);
        let row = TraceRow {
            tick,
            t: tick as f64 * period,
            pose,
            reference: sample,
            e,
            command: out.command,
            p_mean_diag: out.p_mean_diag,
            weight_max_abs: out.weight_max_abs(),
            flags: out.flags | plant_flags(&plant) | if stop { flags::DIVERGED } else { 0 },
        };
        summary.push(&row, Some((out.weight_min, out.weight_max)));
        summary.push_t_hat(out.t_hat_over_t);
        record(&row, &out.tracked_weights);
        if stop {
            break;
        }
        plant.step(out.command);
        applied_before = Some(out.command);
        controller.finish_tick();
    }
    summary.finish()
}
