//! The whole closed loop in one process, deterministic: scenario + seed -> trace and summary.
//! It drives the same nodes as the process set (plant, reference, controller), with the same
//! samples between them and the logger's own row assembly ([`row_of`]), on the simulated time
//! of the ticks: lockstep across processes equals this loop by construction.

use crate::config::Scenario;
use crate::node::controller::{ControllerNode, Mode};
use crate::node::plant::{Arrival, PlantNode};
use crate::node::reference::ReferenceNode;
use crate::run::record::row_of;
use crate::run::summary::{Summary, SummaryBuilder};
use crate::run::trace::TraceRow;

/// A finished in-process run.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    pub rows: Vec<TraceRow>,
    /// The three tracked weights after each tick's update (Figure 1 (d)), one entry per row.
    pub tracked_weights: Vec<[f64; 3]>,
    pub summary: Summary,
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
    let period_ns = (period * 1e9).round() as u64;
    let mut plant = PlantNode::new(scenario, seed, scenario.ticks());
    let mut reference = ReferenceNode::new(scenario);
    let mut controller = ControllerNode::new(scenario, seed, Mode::Control);
    let mut summary = SummaryBuilder::new(scenario, seed);
    while plant.tick() < plant.ticks_planned() {
        let tick = plant.tick();
        // The simulated time: tick k starts at (k + 1) T (a stamp is never 0).
        let now_ns = (tick + 1) * period_ns;
        let clock = || now_ns;
        let pose = plant.pose(now_ns);
        let sample = reference.next(now_ns);
        controller.offer_reference(sample, now_ns);
        controller.offer_pose(pose, now_ns);
        let command = controller
            .process(&clock)
            .expect("in one process, pose k and reference k are always paired");
        let status = controller
            .postprocess(&clock)
            .expect("a decided tick has its status")
            .status;
        let applied = plant.apply(
            Some(&Arrival {
                command,
                round_trip_ns: 0,
            }),
            now_ns,
        );
        // What the plant applied over [k, k+1): the controller learns from it at k+1.
        controller.offer_applied(applied.sample);
        let row = row_of(
            tick,
            tick as f64 * period,
            &pose,
            &sample,
            &applied.sample,
            Some(&status),
        );
        summary.push(&row, Some((status.weight_min, status.weight_max)));
        summary.push_t_hat(status.t_hat_over_t);
        record(&row, &status.tracked_weights);
        if applied.diverged {
            break;
        }
    }
    summary.finish()
}
