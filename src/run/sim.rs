//! The whole closed loop in one process, deterministic: scenario + seed -> trace and summary.
//! It drives the same nodes as the process set (plant, reference, controller), with the same
//! samples between them and the logger's own row assembly ([`row_of`]), on the simulated time
//! of the ticks: lockstep across processes equals this loop by construction.

use crate::config::Scenario;
use crate::node::controller::{ControllerNode, Mode};
use crate::node::plant::{Arrival, PlantNode};
use crate::node::reference::ReferenceNode;
use crate::run::summary::{Summary, SummaryBuilder};
use crate::run::tick_rows::{RowReference, row_of};
use crate::run::trace::TraceRow;
use crate::wire::samples;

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

/// The samples of one tick in one process, as the process set sends them.
#[derive(Debug, Clone, Copy)]
pub struct TickSamples {
    pub pose: samples::Pose,
    pub reference: samples::Reference,
    pub command: samples::Command,
    pub status: samples::Status,
    pub applied: samples::Applied,
}

/// The loop: at each tick k the controller sees pose q_k and reference sample k, commands u_k,
/// and the plant applies u_k over [k, k+1). Stops early on divergence. Each tick's samples go
/// to `each`, stamped with the simulated time: tick k at (k + 1) T (a stamp is never 0).
pub fn drive(scenario: &Scenario, seed: u64, mut each: impl FnMut(&TickSamples)) {
    let period_ns = (scenario.timing.period_s * 1e9).round() as u64;
    let mut plant = PlantNode::new(scenario, seed, scenario.ticks());
    let mut reference = ReferenceNode::new(scenario);
    let mut controller = ControllerNode::new(scenario, seed, Mode::Control).without_checkpoints();
    while plant.tick() < plant.ticks_planned() {
        let now_ns = (plant.tick() + 1) * period_ns;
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
            None,
            now_ns,
        );
        // What the plant applied over [k, k+1): the controller learns from it at k+1.
        controller.offer_applied(applied.sample);
        each(&TickSamples {
            pose,
            reference: sample,
            command,
            status,
            applied: applied.sample,
        });
        if applied.diverged {
            break;
        }
    }
}

/// [`drive`], each tick's row (the logger's [`row_of`]) to `record` with the three tracked
/// weights after its update.
fn run_with(
    scenario: &Scenario,
    seed: u64,
    mut record: impl FnMut(&TraceRow, &[f64; 3]),
) -> Summary {
    let period = scenario.timing.period_s;
    let mut summary = SummaryBuilder::new(scenario, seed);
    drive(scenario, seed, |tick| {
        let row = row_of(
            tick.pose.tick,
            tick.pose.tick as f64 * period,
            &tick.pose,
            RowReference::Received(tick.reference.sample()),
            &tick.applied,
            Some(&tick.status),
        );
        summary.push(&row, Some((tick.status.weight_min, tick.status.weight_max)));
        summary.push_t_hat(tick.status.t_hat_over_t);
        record(&row, &tick.status.tracked_weights);
    });
    summary.finish()
}
