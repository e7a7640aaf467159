//! Catching up after a gap: a controller that answers again after ticks it did not answer
//! (frozen, late) first learns from them. Not in the paper, whose loop has no gap: there this
//! never acts.
//!
//! The ticks it missed are still known: their poses and reference samples sat in its buffers,
//! and the plant said what it applied over each. A tick over which a controller's command for
//! that tick was applied (the standby's, `[supervision.standby]`) is one pair of eq (25) in
//! closed loop, as good a measurement of the model as any other: replayed oldest first, each is
//! the step of that tick with the applied command in place of the law's
//! (`AdaptiveController::replay`): the EKF's (or UKF's) update with its error (eqs 29-32), the
//! estimates at its inputs (eq 34), the prediction of the next error for the command applied.
//! Then the tick after the gap is stepped as usual, and learns from the last missed tick too:
//! its command comes from weights as recent as the data allows instead of weights as old as the
//! gap, and the switch back from the standby acts on them.
//!
//! A tick over which the plant held the last command or braked is passed over: the loop was
//! open, the robot slowing or stopped while the reference went on, and the networks' inputs
//! (the error) in a region the closed loop never visits. Learnt from, those ticks made the
//! first commands after a 1-2 s stall larger, not smaller (docs/stalls.md, "A controller that
//! catches up").

use super::{Controller, Law, TickInput};
use crate::paper::flags;
use crate::paper::robot::{Command, tracking_error};

/// A tick the controller missed, as its buffers and the plant's reports have it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissedTick {
    /// Its pose, reference sample and the command applied over [k−1, k).
    pub input: TickInput,
    /// The command the plant applied over [k, k+1).
    pub applied: Command,
    /// The plant's bits for that interval ([`flags::COMMAND_HELD`], [`flags::BRAKING`],
    /// [`flags::STANDBY_COMMAND`], ...).
    pub plant_flags: u32,
}

impl MissedTick {
    /// The tick can be learnt from: over its interval a command decided for it was applied
    /// (not the last one held, not braking: the loop was closed), and its pose, reference and
    /// applied command are finite.
    pub fn learnable(&self) -> bool {
        self.learnable_error().is_some()
    }

    /// Its tracking error e_k (eq 2), when the tick can be learnt from ([`Self::learnable`]).
    fn learnable_error(&self) -> Option<nalgebra::Vector3<f64>> {
        let e = tracking_error(&self.input.pose, &self.input.reference.pose);
        let finite = e.iter().all(|v| v.is_finite())
            && [
                self.input.reference.v,
                self.input.reference.w,
                self.applied.v,
                self.applied.w,
            ]
            .iter()
            .all(|v| v.is_finite());
        let closed_loop = self.plant_flags & (flags::COMMAND_HELD | flags::BRAKING) == 0;
        (finite && closed_loop).then_some(e)
    }
}

impl Controller {
    /// Before the first tick after a gap: replays `missed` (ticks of the gap, oldest first;
    /// any not after the last tick stepped on are passed over). Returns how many were replayed
    /// (0: the law has no estimator, or `controller.catch_up.max_ticks` is 0). A missed tick
    /// that cannot be learnt from ([`MissedTick::learnable`]) is passed over: the next one
    /// follows a gap, as in a step. The next [`Self::decide`] still sees the gap (the re-entry
    /// ramp starts there) and learns from the last tick replayed.
    pub fn catch_up(&mut self, missed: &[MissedTick]) -> usize {
        let Law::Adaptive(adaptive) = &mut self.law else {
            return 0;
        };
        if !self.catches_up {
            return 0;
        }
        let mut replayed = 0;
        for tick in missed {
            if adaptive
                .last_tick
                .is_some_and(|last| tick.input.tick <= last)
            {
                continue;
            }
            let Some(e) = tick.learnable_error() else {
                continue;
            };
            adaptive.replay(&tick.input, &e, tick.applied);
            replayed += 1;
        }
        replayed
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Scenario;
    use crate::paper::plant::Plant;
    use crate::paper::reference::ReferenceGenerator;

    fn scenario(file: &str) -> Scenario {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("configs")
            .join(file);
        Scenario::load(&path).unwrap()
    }

    /// The undisturbed loop of `scenario` up to `ticks`, with its controller.
    fn closed_loop(scenario: &Scenario, ticks: u64) -> (Controller, Plant, ReferenceGenerator) {
        let mut controller = Controller::new(scenario, 1);
        let mut plant = Plant::new(scenario, 1);
        let mut reference = ReferenceGenerator::new(&scenario.reference, scenario.timing.period_s);
        for _ in 0..ticks {
            let out = controller.step(&plant.pose(), &reference.next_sample());
            controller.finish_tick();
            plant.step(out.command);
        }
        (controller, plant, reference)
    }

    /// The estimator's weights and mean of diag(P).
    fn state(c: &Controller) -> (Vec<f64>, f64) {
        let estimator = c.adaptive().unwrap().estimator();
        (estimator.weights().to_vec(), estimator.mean_diag())
    }

    /// From the warm loop, `gap` ticks the twin steps on (recorded as missed ticks with the
    /// twin's commands applied) and then tick `150 + gap`, its input.
    fn twin_run(
        twin: &mut Controller,
        plant: &mut Plant,
        reference: &mut ReferenceGenerator,
        gap: u64,
    ) -> (Vec<MissedTick>, TickInput) {
        let mut missed = Vec::new();
        let mut applied_before = Some(twin.last_command);
        for tick in 150..150 + gap {
            let input = TickInput {
                tick,
                pose: plant.pose(),
                reference: reference.next_sample(),
                applied_before,
            };
            let out = twin.step_at(&input);
            twin.finish_tick();
            missed.push(MissedTick {
                input,
                applied: out.command,
                plant_flags: flags::COMMAND_LATE | flags::STANDBY_COMMAND,
            });
            plant.step(out.command);
            applied_before = Some(out.command);
        }
        let next = TickInput {
            tick: 150 + gap,
            pose: plant.pose(),
            reference: reference.next_sample(),
            applied_before,
        };
        (missed, next)
    }

    #[test]
    fn replaying_the_missed_ticks_learns_what_a_controller_that_never_stalled_learnt() {
        for file in ["paper.toml", "ukf.toml"] {
            let scenario = scenario(file);
            let (warm, mut plant, mut reference) = closed_loop(&scenario, 150);
            let (mut twin, mut stalled) = (warm.clone(), warm.clone());
            let (missed, next) = twin_run(&mut twin, &mut plant, &mut reference, 30);
            // The stalled controller learns from the 30 ticks it missed: the weights and P (or
            // S) of the controller that stepped on every one, bit for bit.
            assert_eq!(stalled.catch_up(&missed), 30, "{file}");
            stalled.finish_tick();
            assert_eq!(state(&stalled), state(&twin), "{file}");
            // Tick 180 follows a gap for the law (its re-entry starts), not for the estimator:
            // it learns from tick 179, as the twin does.
            let (caught_up, stepped) = (stalled.step_at(&next), twin.step_at(&next));
            assert_ne!(caught_up.flags & flags::RE_ENTERING, 0, "{file}");
            assert_eq!(caught_up.flags & flags::LEARNING_SKIPPED, 0, "{file}");
            assert_eq!(state(&stalled), state(&twin), "{file}");
            assert_eq!(stepped.flags & flags::RE_ENTERING, 0, "{file}");
            // Without the catch-up, tick 180 learns nothing and acts on the weights of 149.
            let mut stale = warm.clone();
            let out = stale.step_at(&next);
            assert_ne!(out.flags & flags::LEARNING_SKIPPED, 0, "{file}");
            assert_eq!(state(&stale).0, state(&warm).0, "{file}");
        }
    }

    #[test]
    fn ticks_already_stepped_on_non_finite_ones_the_nominal_law_or_switched_off_replay_nothing() {
        let mut scenario = scenario("paper.toml");
        let (warm, mut plant, mut reference) = closed_loop(&scenario, 150);
        let mut twin = warm.clone();
        let (missed, _) = twin_run(&mut twin, &mut plant, &mut reference, 5);
        // Ticks up to the last one stepped on are passed over.
        let mut stepped = warm.clone();
        stepped.step_at(&missed[0].input);
        stepped.finish_tick();
        assert_eq!(stepped.catch_up(&missed), 4);
        // A non-finite pose among them is passed over, and so are ticks held or braked over.
        let mut bad = missed.clone();
        bad[2].input.pose.x = f64::NAN;
        assert_eq!(warm.clone().catch_up(&bad), 4);
        let mut open = missed.clone();
        open[0].plant_flags = flags::COMMAND_LATE | flags::COMMAND_HELD;
        open[1].plant_flags = flags::COMMAND_LATE | flags::COMMAND_HELD | flags::BRAKING;
        assert_eq!(warm.clone().catch_up(&open), 3);
        // `max_ticks = 0`, and the nominal law.
        scenario.controller.catch_up.max_ticks = 0;
        assert_eq!(Controller::new(&scenario, 1).catch_up(&missed), 0);
        scenario.controller.catch_up.max_ticks = 200;
        scenario.controller.kind = crate::config::ControllerKind::Nominal;
        assert_eq!(Controller::new(&scenario, 1).catch_up(&missed), 0);
    }
}
