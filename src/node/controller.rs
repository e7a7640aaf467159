//! The controller's node: pose k and reference sample k paired by tick ([`TickPairer`]), the
//! command decided (the critical step, [`ControllerNode::process`]), then what can wait until
//! the command is out ([`ControllerNode::postprocess`]): the estimator's figures, its deferred
//! work (the pass over P), the status and, every `checkpoint_every_ticks`, a checkpoint.

use nalgebra::Vector3;

use crate::config::{EvaluationConfig, Scenario};
use crate::node::Clock;
use crate::node::catch_up::{Backlog, CatchUp};
use crate::node::pairing::TickPairer;
use crate::paper::control::{ControlOutput, Controller, Decision, TickInput};
use crate::paper::flags;
use crate::paper::robot::Command;
use crate::wire::samples;

/// A run has diverged (and stops) when |e1| or |e2| exceeds the scenario's limit.
pub fn diverged(e: &[f64; 3], evaluation: &EvaluationConfig) -> bool {
    e[0].abs() > evaluation.divergence_limit_m || e[1].abs() > evaluation.divergence_limit_m
}

/// What the node computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The scenario's controller (adaptive or nominal).
    Control,
    /// Every pose answered at once with the reference's own velocities, no estimator: what the
    /// transport and the wake-up path alone cost (the latency harness's `--echo`).
    Echo,
}

/// The tick decided by [`ControllerNode::process`], waiting for its deferred work.
#[derive(Debug, Clone, Copy)]
struct Decided {
    pose: samples::Pose,
    /// Missed ticks learnt from before this one ([`Backlog::catch_up`]).
    caught_up: usize,
    decision: Decision,
    flags: u32,
    started_ns: u64,
    sent_ns: u64,
}

/// What a tick leaves after its command: the status, and a checkpoint when one is due.
#[derive(Debug, Clone, Copy)]
pub struct Finished<'a> {
    pub status: samples::Status,
    pub checkpoint: Option<(samples::CheckpointHeader, &'a [f64])>,
}

/// Why a checkpoint could not be restored.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("checkpoint of tick {tick}: {reason}")]
pub struct RestoreError {
    pub tick: u64,
    pub reason: String,
}

/// The controller of a run, one tick at a time.
#[derive(Debug, Clone)]
pub struct ControllerNode {
    controller: Controller,
    mode: Mode,
    evaluation: EvaluationConfig,
    pairer: TickPairer,
    /// Inputs rejected so far (bad stamps, stale or repeated ticks, non-finite values).
    rejected: u64,
    /// The newest `Applied` the plant sent (tick k−1's comes before pose k).
    latest_applied: Option<samples::Applied>,
    checkpoint_every: u64,
    checkpoint: Vec<f64>,
    decided: Option<Decided>,
    /// The recent poses and applied commands, for a catch-up after a gap.
    backlog: Backlog,
    /// This node has answered a tick (a restored one had not yet).
    answered_here: bool,
}

impl ControllerNode {
    pub fn new(scenario: &Scenario, seed: u64, mode: Mode) -> Self {
        let controller = Controller::new(scenario, seed);
        let checkpoint_len = match mode {
            Mode::Control => controller.checkpoint_len(),
            Mode::Echo => 0,
        };
        ControllerNode {
            controller,
            mode,
            evaluation: scenario.evaluation.clone(),
            pairer: TickPairer::default(),
            rejected: 0,
            latest_applied: None,
            checkpoint_every: scenario.supervision.checkpoint_every_ticks,
            checkpoint: vec![0.0; checkpoint_len],
            decided: None,
            backlog: Backlog::new(
                scenario.controller.catch_up,
                (scenario.timing.period_s * 1e9) as u64,
            ),
            answered_here: false,
        }
    }

    /// The node of a process whose poses come every `period_ns` of wall-clock time rather
    /// than every T (the latency harness's `--period-ms`): a catch-up's budget is a share of it.
    pub fn at_wall_period(mut self, period_ns: u64) -> Self {
        self.backlog = self.backlog.at_period(period_ns);
        self
    }

    /// The next tick, if it follows a gap, learns from exactly `ticks` of the newest missed
    /// ticks, whatever the time ([`Backlog::replay_exactly`]; `sim replay`).
    pub fn catch_up_exactly(&mut self, ticks: u32) {
        self.backlog.replay_exactly(u64::from(ticks));
    }

    /// What the node's catch-ups did over the run (None: it made none).
    pub fn catch_up_report(&self) -> Option<String> {
        self.backlog.report()
    }

    /// The node of a standby: it takes no checkpoints (the controller's are the run's) and its
    /// estimator learns from every pair the plant measured, whoever's command was applied.
    pub fn as_standby(mut self) -> Self {
        self.controller = self.controller.learning_from_applied();
        self.without_checkpoints()
    }

    /// A node that takes no checkpoints (a loop in one process, which nothing restarts: the
    /// copy of P every `checkpoint_every_ticks` would be work for nothing).
    pub fn without_checkpoints(mut self) -> Self {
        self.checkpoint = Vec::new();
        self
    }

    /// Length of the checkpoints this node takes (0: it takes none).
    pub fn checkpoint_len(&self) -> usize {
        self.checkpoint.len()
    }

    /// Resumes from the checkpoint of `header.tick` (a restart mid-run): the next tick answered
    /// is a later one, computed from the restored weights.
    pub fn restore(
        &mut self,
        header: &samples::CheckpointHeader,
        state: &[f64],
    ) -> Result<(), RestoreError> {
        let last = Command {
            v: header.v,
            w: header.w,
        };
        self.controller
            .restore_checkpoint(state, header.tick, last)
            .map_err(|reason| RestoreError {
                tick: header.tick,
                reason,
            })?;
        self.pairer = TickPairer::after(Some(header.tick));
        Ok(())
    }

    /// Offers a pose received at `now_ns`; a rejected one is counted.
    pub fn offer_pose(&mut self, pose: samples::Pose, now_ns: u64) {
        match self.pairer.offer_pose(pose, now_ns) {
            Ok(()) => self.backlog.record_pose(pose),
            Err(_) => self.rejected += 1,
        }
    }

    /// Offers a reference sample received at `now_ns`; a rejected one is counted.
    pub fn offer_reference(&mut self, reference: samples::Reference, now_ns: u64) {
        self.rejected += u64::from(self.pairer.offer_reference(reference, now_ns).is_err());
    }

    /// Offers what the plant applied over an interval (the newest is kept).
    pub fn offer_applied(&mut self, applied: samples::Applied) {
        self.backlog.record_applied(applied);
        if self
            .latest_applied
            .is_none_or(|latest| applied.tick > latest.tick)
        {
            self.latest_applied = Some(applied);
        }
    }

    /// Rehearses the next step (its code and data back in the caches), for a process that wakes
    /// shortly before its pose is due.
    pub fn warm_up(&mut self) {
        if self.mode == Mode::Control {
            self.controller.warm_up();
        }
    }

    /// The critical step: when a pose and its reference are paired, decides the tick's command
    /// and returns it, stamped when it was ready. Call [`Self::postprocess`] after sending it.
    pub fn process(&mut self, clock: &impl Clock) -> Option<samples::Command> {
        let after = self.pairer.answered();
        let (pose, reference) = self.pairer.take_pair()?;
        let started_ns = clock.now_ns();
        // After a gap, the ticks missed are learnt from first (within the budget); not by a
        // node restored from a checkpoint before it answered a tick of its own (it has no
        // buffers of what it missed).
        let gap = self.answered_here && after.is_some_and(|a| pose.tick > a + 1);
        let caught_up = match gap && self.mode == Mode::Control {
            true => self.backlog.catch_up(
                &mut self.controller,
                &self.pairer,
                (after, pose.tick, pose.stamp_ns),
                clock,
            ),
            false => CatchUp::Replayed(0),
        };
        let caught_up = match caught_up {
            CatchUp::Replayed(ticks) => ticks,
            CatchUp::NoTime => {
                // Left to the standby; the next tick catches up on this one too.
                self.pairer.pass_over(reference, after);
                return None;
            }
        };
        let decision = match self.mode {
            Mode::Echo => Decision {
                e: Vector3::zeros(),
                command: Command {
                    v: reference.v,
                    w: reference.w,
                },
                flags: 0,
            },
            Mode::Control => self.controller.decide(&TickInput {
                tick: pose.tick,
                pose: pose.pose(),
                reference: reference.sample(),
                applied_before: self
                    .latest_applied
                    .filter(|a| a.tick.checked_add(1) == Some(pose.tick))
                    .map(|a| a.command()),
            }),
        };
        // A non-finite pose or reference: the step held the last command.
        self.rejected += u64::from(decision.flags & flags::INPUT_REJECTED != 0);
        let e = [decision.e.x, decision.e.y, decision.e.z];
        let tick_flags = decision.flags
            | if diverged(&e, &self.evaluation) {
                flags::DIVERGED
            } else {
                0
            }
            | if caught_up > 0 { flags::CAUGHT_UP } else { 0 };
        let sent_ns = clock.now_ns();
        self.answered_here = true;
        self.decided = Some(Decided {
            pose,
            caught_up,
            decision,
            flags: tick_flags,
            started_ns,
            sent_ns,
        });
        Some(samples::Command {
            tick: pose.tick,
            stamp_ns: sent_ns,
            v: decision.command.v,
            w: decision.command.w,
            flags: tick_flags,
            _pad: 0,
        })
    }

    /// The work of the decided tick that waits until its command is out: the estimator's
    /// figures, its deferred work (timed), the status and a checkpoint when one is due.
    pub fn postprocess(&mut self, clock: &impl Clock) -> Option<Finished<'_>> {
        let decided = self.decided.take()?;
        let out = match self.mode {
            Mode::Echo => echo_output(decided.decision),
            Mode::Control => self.controller.report(decided.decision),
        };
        let deferred_ns = match self.mode {
            Mode::Echo => 0,
            Mode::Control => {
                let started = clock.now_ns();
                self.controller.finish_tick();
                let deferred_ns = clock.now_ns().saturating_sub(started);
                self.backlog.note_step_cost(
                    decided.sent_ns.saturating_sub(decided.started_ns) + deferred_ns,
                );
                deferred_ns
            }
        };
        let tick = decided.pose.tick;
        let status = samples::Status {
            tick,
            stamp_ns: clock.now_ns(),
            pose_stamp_ns: decided.pose.stamp_ns,
            e: [out.e.x, out.e.y, out.e.z],
            v: out.command.v,
            w: out.command.w,
            p_mean_diag: out.p_mean_diag,
            weight_min: out.weight_min,
            weight_max: out.weight_max,
            tracked_weights: out.tracked_weights,
            t_hat_over_t: out.t_hat_over_t,
            compute_ns: decided.sent_ns.saturating_sub(decided.started_ns),
            deferred_ns,
            rejected_inputs: self.rejected,
            flags: decided.flags,
            caught_up_ticks: decided.caught_up as u32,
        };
        let checkpoint =
            if !self.checkpoint.is_empty() && tick.is_multiple_of(self.checkpoint_every) {
                self.controller.write_checkpoint(&mut self.checkpoint);
                let header = samples::CheckpointHeader {
                    tick,
                    stamp_ns: clock.now_ns(),
                    v: out.command.v,
                    w: out.command.w,
                };
                Some((header, self.checkpoint.as_slice()))
            } else {
                None
            };
        Some(Finished { status, checkpoint })
    }
}

/// The `Echo` report: no estimator, so no figures of one.
fn echo_output(Decision { e, command, flags }: Decision) -> ControlOutput {
    ControlOutput {
        e,
        command,
        p_mean_diag: f64::NAN,
        weight_min: f64::NAN,
        weight_max: f64::NAN,
        tracked_weights: [f64::NAN; 3],
        t_hat_over_t: [f64::NAN; 2],
        flags,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::node::plant::{Arrival, PlantNode};
    use crate::node::reference::ReferenceNode;

    const NOW: u64 = 1_000_000;

    /// A plant and a reference that feed a controller node the samples a run gives it.
    struct Loop {
        plant: PlantNode,
        reference: ReferenceNode,
    }

    impl Loop {
        fn new(scenario: &Scenario) -> Self {
            Loop {
                plant: PlantNode::new(scenario, 1, 1000),
                reference: ReferenceNode::new(scenario),
            }
        }

        /// Offers tick k's inputs, takes the command and its status; the plant applies it
        /// (`applied` says what the plant reports it applied).
        fn tick(
            &mut self,
            node: &mut ControllerNode,
            applied_override: Option<Command>,
        ) -> (samples::Command, samples::Status) {
            node.offer_reference(self.reference.next(NOW), NOW);
            node.offer_pose(self.plant.pose(NOW), NOW);
            let clock = || NOW;
            let command = node.process(&clock).expect("paired");
            let status = node.postprocess(&clock).expect("decided").status;
            let mut sent = command;
            if let Some(other) = applied_override {
                (sent.v, sent.w) = (other.v, other.w);
            }
            let arrival = Arrival {
                command: sent,
                round_trip_ns: 1,
            };
            node.offer_applied(self.plant.apply(Some(&arrival), None, NOW).sample);
            (command, status)
        }
    }

    #[test]
    fn a_tick_is_answered_once_both_its_pose_and_reference_are_in() {
        let scenario = crate::node::paper_scenario();
        let (plant, mut reference) = (
            PlantNode::new(&scenario, 1, 10),
            ReferenceNode::new(&scenario),
        );
        let mut node = ControllerNode::new(&scenario, 1, Mode::Control);
        let clock = || NOW;
        node.offer_pose(plant.pose(NOW), NOW);
        assert!(node.process(&clock).is_none(), "no reference yet");
        assert!(node.postprocess(&clock).is_none(), "nothing decided");
        node.offer_reference(reference.next(NOW), NOW);
        let command = node.process(&clock).expect("paired");
        assert_eq!((command.tick, command.stamp_ns), (0, NOW));
        assert!(node.process(&clock).is_none(), "answered once");
        let status = node.postprocess(&clock).unwrap().status;
        assert_eq!(
            (status.tick, status.pose_stamp_ns, status.v),
            (0, NOW, command.v)
        );
        assert_eq!(status.rejected_inputs, 0);
    }

    #[test]
    fn stale_unstamped_and_non_finite_inputs_are_counted_and_the_last_command_held() {
        let scenario = crate::node::paper_scenario();
        let mut run = Loop::new(&scenario);
        let mut node = ControllerNode::new(&scenario, 1, Mode::Control);
        let (first, _) = run.tick(&mut node, None);
        // Pose 0 again (stale), and a pose never stamped: both rejected, nothing answered.
        node.offer_pose(
            samples::Pose {
                tick: 0,
                stamp_ns: NOW,
                ..Default::default()
            },
            NOW,
        );
        node.offer_pose(
            samples::Pose {
                tick: 1,
                stamp_ns: 0,
                ..Default::default()
            },
            NOW,
        );
        assert!(node.process(&|| NOW).is_none());
        // A non-finite pose of tick 1: answered, flagged, the last command held.
        node.offer_reference(run.reference.next(NOW), NOW);
        let mut pose = run.plant.pose(NOW);
        pose.x = f64::NAN;
        node.offer_pose(pose, NOW);
        let held = node.process(&|| NOW).unwrap();
        assert_eq!((held.v, held.w), (first.v, first.w));
        assert_ne!(held.flags & flags::INPUT_REJECTED, 0);
        assert_eq!(node.postprocess(&|| NOW).unwrap().status.rejected_inputs, 3);
    }

    #[test]
    fn the_estimator_learns_only_from_ticks_whose_command_the_plant_applied() {
        let scenario = crate::node::paper_scenario();
        let (mut applied_run, mut held_run) = (Loop::new(&scenario), Loop::new(&scenario));
        let mut learning = ControllerNode::new(&scenario, 1, Mode::Control);
        let mut refused = ControllerNode::new(&scenario, 1, Mode::Control);
        let (_, initial) = held_run.tick(&mut refused, Some(Command { v: 0.0, w: 0.0 }));
        applied_run.tick(&mut learning, None);
        let (_, learnt) = applied_run.tick(&mut learning, None);
        let (_, not_learnt) = held_run.tick(&mut refused, Some(Command { v: 0.0, w: 0.0 }));
        assert_eq!(not_learnt.tracked_weights, initial.tracked_weights);
        assert_ne!(learnt.tracked_weights, initial.tracked_weights);
    }

    #[test]
    fn a_restored_node_continues_from_the_checkpoints_weights_after_its_tick() {
        let scenario = crate::node::paper_scenario();
        let every = scenario.supervision.checkpoint_every_ticks;
        let mut run = Loop::new(&scenario);
        let mut original = ControllerNode::new(&scenario, 1, Mode::Control);
        for _ in 0..every {
            run.tick(&mut original, None);
        }
        // Tick `every`: its status and the checkpoint it is due to take.
        original.offer_reference(run.reference.next(NOW), NOW);
        original.offer_pose(run.plant.pose(NOW), NOW);
        let command = original.process(&|| NOW).unwrap();
        let finished = original.postprocess(&|| NOW).unwrap();
        let at_checkpoint = finished.status;
        let (header, state) = finished.checkpoint.expect("due at checkpoint_every_ticks");
        let state = state.to_vec();
        assert_eq!(header.tick, every);
        assert_eq!((header.v, header.w), (at_checkpoint.v, at_checkpoint.w));

        let mut restarted = ControllerNode::new(&scenario, 1, Mode::Control);
        restarted.restore(&header, &state).unwrap();
        // The checkpoint's own tick is answered already.
        restarted.offer_pose(run.plant.pose(NOW), NOW);
        assert!(restarted.process(&|| NOW).is_none());
        // The next tick is computed from the restored weights and learns nothing.
        let arrival = Arrival {
            command,
            round_trip_ns: 1,
        };
        restarted.offer_applied(run.plant.apply(Some(&arrival), None, NOW).sample);
        restarted.offer_reference(run.reference.next(NOW), NOW);
        restarted.offer_pose(run.plant.pose(NOW), NOW);
        restarted
            .process(&|| NOW)
            .expect("the tick after the checkpoint");
        let status = restarted.postprocess(&|| NOW).unwrap().status;
        assert_eq!(status.tick, every + 1);
        assert_eq!(status.tracked_weights, at_checkpoint.tracked_weights);

        let fresh = ControllerNode::new(&scenario, 1, Mode::Control)
            .restore(&header, &state[1..])
            .unwrap_err();
        assert_eq!(
            fresh.tick, every,
            "a checkpoint of the wrong length is refused"
        );
    }

    /// `configs/paper-standby.toml`: the plant applies the standby's command when one is late.
    fn standby_scenario() -> Scenario {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/paper-standby.toml");
        Scenario::load(&path).unwrap()
    }

    /// Offers tick k's inputs to a node that does not answer it; the plant applies a standby's
    /// command (the reference's own velocities), or without one holds then brakes.
    fn missed_tick(run: &mut Loop, node: &mut ControllerNode) {
        let reference = run.reference.next(NOW);
        node.offer_reference(reference, NOW);
        let pose = run.plant.pose(NOW);
        node.offer_pose(pose, NOW);
        let standby = Arrival {
            command: samples::Command {
                tick: pose.tick,
                stamp_ns: NOW,
                v: reference.v,
                w: reference.w,
                ..Default::default()
            },
            round_trip_ns: 1,
        };
        node.offer_applied(run.plant.apply(None, Some(&standby), NOW).sample);
    }

    /// A node of `scenario` that answered 150 ticks and then was frozen for 20 (its inputs pile
    /// up), with the inputs of tick 170 offered; its step's cost as a process measures it.
    fn frozen(scenario: &Scenario) -> (Loop, ControllerNode) {
        let mut run = Loop::new(scenario);
        let mut node = ControllerNode::new(scenario, 1, Mode::Control);
        for _ in 0..150 {
            run.tick(&mut node, None);
        }
        node.backlog.note_step_cost(50_000);
        for _ in 0..20 {
            missed_tick(&mut run, &mut node);
        }
        node.offer_reference(run.reference.next(NOW), NOW);
        node.offer_pose(run.plant.pose(NOW), NOW);
        (run, node)
    }

    /// [`frozen`], thawed `late_ns` after tick 170's pose: its command and status, and the
    /// next tick's status.
    fn thawed(
        scenario: &Scenario,
        late_ns: u64,
        exactly: Option<u32>,
    ) -> (
        samples::Command,
        samples::Status,
        samples::Status,
        ControllerNode,
    ) {
        let (mut run, mut node) = frozen(scenario);
        if let Some(ticks) = exactly {
            node.catch_up_exactly(ticks);
        }
        let first = node.process(&|| NOW + late_ns).expect("answered");
        let status = node.postprocess(&|| NOW + late_ns).unwrap().status;
        let arrival = Arrival {
            command: first,
            round_trip_ns: 1,
        };
        node.offer_applied(run.plant.apply(Some(&arrival), None, NOW).sample);
        let (_, next) = run.tick(&mut node, None);
        (first, status, next, node)
    }

    #[test]
    fn a_thawed_node_learns_from_the_ticks_the_standby_served_before_it_answers() {
        let mut scenario = standby_scenario();
        let (first, status, next, node) = thawed(&scenario, 0, None);
        assert_eq!(status.tick, 170);
        assert_ne!(first.flags & status.flags & flags::CAUGHT_UP, 0);
        assert_eq!(status.caught_up_ticks, 20);
        assert_eq!(status.flags & flags::LEARNING_SKIPPED, 0);
        assert!(node.catch_up_report().unwrap().contains("20 missed ticks"));
        scenario.controller.catch_up.max_ticks = 0;
        let (first_off, status_off, next_off, node_off) = thawed(&scenario, 0, None);
        assert_eq!(status_off.flags & flags::CAUGHT_UP, 0);
        assert_ne!(status_off.flags & flags::LEARNING_SKIPPED, 0);
        assert!(node_off.catch_up_report().is_none());
        // The command after the gap comes from the weights learnt from the missed ticks.
        assert_ne!((first.v, first.w), (first_off.v, first_off.w));
        assert_ne!(status.tracked_weights, status_off.tracked_weights);
        assert_ne!(next.tracked_weights, next_off.tracked_weights);
        // Without a standby the plant held, then braked: nothing to learn from.
        let (_, held, _, node_held) = thawed(&crate::node::paper_scenario(), 0, None);
        assert_eq!(held.flags & flags::CAUGHT_UP, 0);
        assert!(node_held.catch_up_report().is_none());
    }

    #[test]
    fn a_catch_up_replays_what_fits_in_its_budget_or_exactly_what_it_is_told() {
        let scenario = standby_scenario();
        let budget_ns = (scenario.controller.catch_up.budget * 1e7) as u64;
        // 50 µs a tick: 100 fit in 5 ms, all 20; 1.1 ms left, 22 fit; 0.5 ms left, 10.
        for (late_ns, replayed) in [
            (0, 20),
            (budget_ns - 1_100_000, 20),
            (budget_ns - 500_000, 10),
        ] {
            let (_, status, _, _) = thawed(&scenario, late_ns, None);
            assert_eq!(status.caught_up_ticks, replayed, "{late_ns}");
        }
        // Told how many (as `sim replay` is), whatever the time.
        let (_, status, _, _) = thawed(&scenario, budget_ns + 1, Some(7));
        assert_eq!(status.caught_up_ticks, 7);
    }

    #[test]
    fn a_node_woken_past_its_budget_leaves_the_tick_to_the_standby_and_catches_up_on_the_next() {
        let scenario = standby_scenario();
        let budget_ns = (scenario.controller.catch_up.budget * 1e7) as u64;
        let (mut run, mut node) = frozen(&scenario);
        let late = || NOW + budget_ns + 1;
        assert!(
            node.process(&late).is_none(),
            "tick 170 is left to the standby"
        );
        assert!(node.postprocess(&late).is_none());
        missed_tick(&mut run, &mut node);
        let (command, status) = run.tick(&mut node, None);
        assert_eq!((command.tick, status.tick), (171, 171));
        assert_eq!(status.caught_up_ticks, 21, "tick 170 learnt from too");
        assert_ne!(status.flags & flags::CAUGHT_UP, 0);
        // Only once in a gap: late again, the next tick is answered without catching up.
        let (mut run, mut node) = frozen(&scenario);
        assert!(node.process(&late).is_none());
        missed_tick(&mut run, &mut node);
        node.offer_reference(run.reference.next(NOW), NOW);
        node.offer_pose(run.plant.pose(NOW), NOW);
        let answered = node.process(&late).expect("answered the second time");
        assert_eq!(answered.tick, 171);
        assert_eq!(answered.flags & flags::CAUGHT_UP, 0);
        // Without a standby there is nothing to learn from: answered at once, however late.
        let (_, mut held) = frozen(&crate::node::paper_scenario());
        assert_eq!(held.process(&late).expect("answered").tick, 170);
    }

    #[test]
    fn a_node_restored_from_a_checkpoint_does_not_catch_up_before_its_first_answer() {
        let scenario = standby_scenario();
        let every = scenario.supervision.checkpoint_every_ticks;
        let (mut run, mut original) = (
            Loop::new(&scenario),
            ControllerNode::new(&scenario, 1, Mode::Control),
        );
        for _ in 0..every {
            run.tick(&mut original, None);
        }
        original.offer_reference(run.reference.next(NOW), NOW);
        original.offer_pose(run.plant.pose(NOW), NOW);
        let command = original.process(&|| NOW).unwrap();
        let (header, state) = original.postprocess(&|| NOW).unwrap().checkpoint.unwrap();
        let state = state.to_vec();
        let arrival = Arrival {
            command,
            round_trip_ns: 1,
        };
        // The restarted node gets the standby's ticks after the checkpoint, then a pose.
        let mut restored = ControllerNode::new(&scenario, 1, Mode::Control);
        restored.restore(&header, &state).unwrap();
        restored.offer_applied(run.plant.apply(Some(&arrival), None, NOW).sample);
        for _ in 0..5 {
            missed_tick(&mut run, &mut restored);
        }
        let (_, status) = run.tick(&mut restored, None);
        assert_eq!(status.tick, every + 6);
        assert_eq!(status.caught_up_ticks, 0);
        assert_eq!(status.flags & flags::CAUGHT_UP, 0);
    }

    #[test]
    fn echo_answers_with_the_reference_velocities_and_takes_no_checkpoints() {
        let scenario = crate::node::paper_scenario();
        let mut node = ControllerNode::new(&scenario, 1, Mode::Echo);
        assert_eq!(node.checkpoint_len(), 0);
        let mut reference = ReferenceNode::new(&scenario);
        let sample = reference.next(NOW);
        node.offer_reference(sample, NOW);
        node.offer_pose(PlantNode::new(&scenario, 1, 10).pose(NOW), NOW);
        let command = node.process(&|| NOW).unwrap();
        assert_eq!((command.v, command.w), (sample.v, sample.w));
        let finished = node.postprocess(&|| NOW).unwrap();
        assert!(finished.checkpoint.is_none());
        assert!(finished.status.p_mean_diag.is_nan());
        assert_eq!(finished.status.deferred_ns, 0);
    }
}
