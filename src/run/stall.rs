//! A controller stall, scripted in one process with the inputs a real one gives: for the ticks of
//! the stall the controller answers nothing, the plant holds the last command and then brakes
//! ([`CommandHold`], as the `plant` process does), the reference goes on. Then the controller
//! wakes to the newest pose, told what the plant applied over the tick before it, or is replaced
//! by a fresh one restored from its latest checkpoint (a kill and restart). A thawed controller
//! first learns from the ticks it missed, as the process does (`controller.catch_up`; here with
//! no time budget, every one of the newest `max_ticks`). Deterministic: what
//! the tests and the stall study measure a fix against, in milliseconds instead of real seconds.

use crate::config::Scenario;
use crate::node::controller::diverged;
use crate::paper::control::{ControlOutput, Controller, MissedTick, TickInput};
use crate::paper::flags;
use crate::paper::plant::{CommandHold, Plant};
use crate::paper::reference::ReferenceGenerator;
use crate::paper::robot::{Command, tracking_error};

/// The controller is silent for ticks `from..from + ticks`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stall {
    pub from: u64,
    pub ticks: u64,
    /// How it comes back.
    pub recovery: Recovery,
    /// A standby runs beside the controller (the adaptive law of the same seed, learning from
    /// every pair the plant applied, as `[supervision.standby]`): the plant applies its command
    /// over the stall (`late_command = "standby"`) instead of holding and braking.
    pub standby: bool,
}

/// How a stalled controller comes back.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Recovery {
    /// Frozen and thawed (SIGSTOP, SIGCONT): its own state, the newest pose next.
    Thawed,
    /// Killed and restarted: a new controller resumed from the latest checkpoint taken before
    /// the stall (`supervision.checkpoint_every_ticks`).
    Restarted,
}

impl Stall {
    fn covers(&self, tick: u64) -> bool {
        (self.from..self.from + self.ticks).contains(&tick)
    }

    /// `tick` is the first after a stall of at least one tick that came back by `recovery`.
    fn ends_at(&self, tick: u64, recovery: Recovery) -> bool {
        self.recovery == recovery && tick == self.from + self.ticks && self.ticks > 0
    }
}

/// One tick as the plant saw it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StallTick {
    pub tick: u64,
    /// e_k from pose and reference (eq 2), also on silent ticks.
    pub e: [f64; 3],
    /// The command the plant applied over [k, k+1).
    pub applied: Command,
    /// The controller's flags (0 on silent ticks) and the plant's held/braking bits.
    pub flags: u32,
}

/// The controller's step, as the caller wants it taken (the project's `step_at`, or another).
pub type StepFn<'a> = &'a mut dyn FnMut(&mut Controller, &TickInput) -> ControlOutput;

/// Runs the scenario with `stall` (none: the undisturbed run), every controller step taken by
/// `step`. Stops after the tick whose error diverged.
pub fn run(scenario: &Scenario, seed: u64, stall: Option<Stall>, step: StepFn) -> Vec<StallTick> {
    let period = scenario.timing.period_s;
    let mut plant = Plant::new(scenario, seed);
    let mut reference = ReferenceGenerator::new(&scenario.reference, period);
    let mut controller = Controller::new(scenario, seed);
    let mut standby = stall
        .filter(|s| s.standby)
        .map(|_| Controller::new(scenario, seed).learning_from_applied());
    let mut hold = CommandHold::new(scenario.realtime.max_consecutive_misses);
    let checkpoint_every = scenario.supervision.checkpoint_every_ticks;
    let mut checkpoint = (vec![0.0; controller.checkpoint_len()], None);
    let mut applied_before = None;
    // The last ticks as a thawed controller's buffers hold them, for its catch-up.
    let kept = scenario.controller.catch_up.max_ticks as usize;
    let mut recent = std::collections::VecDeque::with_capacity(kept + 1);
    let mut ticks = Vec::with_capacity(scenario.ticks() as usize);
    for tick in 0..scenario.ticks() {
        let pose = plant.pose();
        let sample = reference.next_sample();
        let e = tracking_error(&pose, &sample.pose);
        let silent = stall.is_some_and(|s| s.covers(tick));
        let resumes = stall.is_some_and(|s| s.ends_at(tick, Recovery::Restarted));
        if resumes {
            controller = Controller::new(scenario, seed);
            if let (state, Some((at, command))) = &checkpoint {
                controller
                    .restore_checkpoint(state, *at, *command)
                    .expect("a checkpoint of the same controller");
            }
        }
        let input = TickInput {
            tick,
            pose,
            reference: sample,
            applied_before,
        };
        let thawed = stall.is_some_and(|s| s.ends_at(tick, Recovery::Thawed));
        if thawed {
            controller.catch_up(recent.make_contiguous());
        }
        let out = (!silent).then(|| step(&mut controller, &input));
        let standby_out = standby.as_mut().map(|s| {
            let out = s.step_at(&input);
            s.finish_tick();
            out
        });
        let (applied, plant_bits) = match (out, standby_out) {
            (None, Some(substitute)) => (
                hold.substitute(substitute.command),
                flags::COMMAND_LATE | flags::STANDBY_COMMAND,
            ),
            _ => hold.resolve(out.map(|o| o.command)),
        };
        let stop = diverged(&[e.x, e.y, e.z], &scenario.evaluation);
        ticks.push(StallTick {
            tick,
            e: [e.x, e.y, e.z],
            applied,
            flags: out.map_or(0, |o| o.flags) | plant_bits | if stop { flags::DIVERGED } else { 0 },
        });
        if stop {
            break;
        }
        if let Some(out) = out {
            controller.finish_tick();
            if tick % checkpoint_every == 0 {
                controller.write_checkpoint(&mut checkpoint.0);
                checkpoint.1 = Some((tick, out.command));
            }
        }
        plant.step(applied);
        applied_before = Some(applied);
        if kept > 0 {
            if recent.len() == kept {
                recent.pop_front();
            }
            recent.push_back(MissedTick {
                input,
                applied,
                plant_flags: plant_bits,
            });
        }
    }
    ticks
}

/// What a stalled run shows against its undisturbed twin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StallReport {
    /// Every planned tick ran and no error diverged.
    pub bounded: bool,
    /// Largest |v| and |w| applied after the stall (to the end of the run).
    pub after_stall: (f64, f64),
    /// Largest |v| and |w| of the undisturbed run after the first second (its envelope).
    pub envelope: (f64, f64),
    /// Ticks from the end of the stall until |(e1, e2)| is back within its RMS over the second
    /// before the stall (None: never).
    pub recovery_ticks: Option<u64>,
    /// |Δv| and |Δw| between the command applied over the stall's last tick and the first the
    /// controller answered after it (the switch back from the standby, or from braking).
    pub switch_jump: (f64, f64),
    /// The law's largest |Δv| and |Δw| from tick to tick in the undisturbed run, after its first
    /// second and outside the [`MODEL_CHANGE_TRANSIENT_S`] after each model change.
    pub law_step: (f64, f64),
}

/// How long after a model change the law's steps are the change's, not its own.
pub const MODEL_CHANGE_TRANSIENT_S: f64 = 2.0;

fn largest_step<'a>(pairs: impl Iterator<Item = &'a [StallTick]>) -> (f64, f64) {
    pairs.fold((0.0f64, 0.0f64), |(v, w), pair| {
        let (a, b) = (pair[0].applied, pair[1].applied);
        (v.max((b.v - a.v).abs()), w.max((b.w - a.w).abs()))
    })
}

fn largest_command(ticks: &[StallTick]) -> (f64, f64) {
    ticks.iter().fold((0.0f64, 0.0f64), |(v, w), t| {
        (v.max(t.applied.v.abs()), w.max(t.applied.w.abs()))
    })
}

fn position_error(t: &StallTick) -> f64 {
    t.e[0].hypot(t.e[1])
}

/// Compares `stalled` with `undisturbed` (the same scenario and seed without the stall).
pub fn report(
    scenario: &Scenario,
    stall: &Stall,
    stalled: &[StallTick],
    undisturbed: &[StallTick],
) -> StallReport {
    let period = scenario.timing.period_s;
    let second = (1.0 / period).round() as usize;
    let end = (stall.from + stall.ticks) as usize;
    let planned = scenario.ticks() as usize;
    let before = &stalled[(stall.from as usize).saturating_sub(second)..stall.from as usize];
    let rms = (before
        .iter()
        .map(|t| position_error(t).powi(2))
        .sum::<f64>()
        / before.len().max(1) as f64)
        .sqrt();
    let after = stalled.get(end..).unwrap_or(&[]);
    let in_transient = |tick: u64| {
        let t = tick as f64 * period;
        scenario
            .plant
            .model_changes
            .iter()
            .any(|c| (c.at_s..c.at_s + MODEL_CHANGE_TRANSIENT_S).contains(&t))
    };
    let law_pairs = undisturbed
        .get(second..)
        .unwrap_or(&[])
        .windows(2)
        .filter(|pair| !in_transient(pair[1].tick));
    StallReport {
        bounded: stalled.len() == planned && stalled.iter().all(|t| t.flags & flags::DIVERGED == 0),
        after_stall: largest_command(after),
        envelope: largest_command(undisturbed.get(second..).unwrap_or(&[])),
        recovery_ticks: after
            .iter()
            .position(|t| position_error(t) <= rms)
            .map(|i| i as u64),
        switch_jump: largest_step(
            stalled
                .get(end.saturating_sub(1)..end + 1)
                .unwrap_or(&[])
                .windows(2),
        ),
        law_step: largest_step(law_pairs),
    }
}
