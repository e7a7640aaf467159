//! The trajectory-tracking law (eqs 33-36), the paper's adaptive controller built on it by
//! certainty equivalence (MLPs + EKF, or the UKF of [`crate::paper::ukf`]), and the non-adaptive
//! baseline (Corradini et al. 2003).

use nalgebra::Vector3;
use rand_distr::{Distribution, Normal};

use crate::config::{CommandLimits, ControllerKind, Scenario};
use crate::paper::ekf::EkfFault;
use crate::paper::estimator::{ModelInputs, WeightEstimator};
use crate::paper::flags;
use crate::paper::networks::{Activations, ErrorModelNetworks, ModelEstimate};
use crate::paper::re_entry::ReEntry;
use crate::paper::reference::ReferenceSample;
use crate::paper::robot::{Command, Pose, error_model, tracking_error};
use crate::paper::streams;

mod catch_up;
pub use catch_up::MissedTick;

/// Smallest |v_r| the e2 gain divides by (the figure of eight never comes near it).
const MIN_REFERENCE_SPEED: f64 = 1e-6;

/// Gains of eq (36) from the closed-loop poles. The printed (36) swaps the labels of k2 and
/// k3; here (docs/paper.md) k1 acts on e1, k2 on e2 and k3 on e3, so that k2·e2 is an angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoleGains {
    /// k1 = 1 − λ1.
    pub k1: f64,
    /// k3 = 2 − λ2 − λ3.
    pub k3: f64,
    /// (1 − λ2)(1 − λ3); k2 = this / (T v_r).
    k2_times_t_vr: f64,
}

impl PoleGains {
    pub fn from_poles(poles: [f64; 3]) -> Self {
        let [l1, l2, l3] = poles;
        PoleGains {
            k1: 1.0 - l1,
            k3: 2.0 - l2 - l3,
            k2_times_t_vr: (1.0 - l2) * (1.0 - l3),
        }
    }

    /// k2 = (1 − λ2)(1 − λ3) / (T v_r).
    pub fn k2(&self, period: f64, v_r: f64) -> f64 {
        let speed = if v_r.abs() < MIN_REFERENCE_SPEED {
            MIN_REFERENCE_SPEED.copysign(v_r)
        } else {
            v_r
        };
        self.k2_times_t_vr / (period * speed)
    }
}

/// The model terms the law of eq (35) needs (eq 33-34): h1 = g12, h3 = f3 − e3, h4 = f1 − e1,
/// and the gains of u in the e1 and e3 rows, t_v = −g11 and t_w = −g32 (both T when exact).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawTerms {
    pub h1: f64,
    pub h3: f64,
    pub h4: f64,
    pub t_v: f64,
    pub t_w: f64,
}

impl LawTerms {
    /// Terms of a model e' = e + f_increment + G u.
    fn from_model(f_increment: &Vector3<f64>, g: &nalgebra::Matrix3x2<f64>) -> Self {
        LawTerms {
            h1: g[(0, 1)],
            h3: f_increment.z,
            h4: f_increment.x,
            t_v: -g[(0, 0)],
            t_w: -g[(2, 1)],
        }
    }
}

/// `controller.limits` as the law applies them: |v| ≤ v, |w| ≤ w (unbounded without limits).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Saturation {
    v: f64,
    w: f64,
}

impl Saturation {
    pub fn new(limits: Option<CommandLimits>) -> Self {
        limits.map_or(
            Saturation {
                v: f64::INFINITY,
                w: f64::INFINITY,
            },
            |l| Saturation { v: l.v, w: l.w },
        )
    }

    /// `value` clamped to ±`limit`, and whether the clamp changed it (an unbounded clamp
    /// returns every finite value unchanged, bit for bit).
    fn clamp(value: f64, limit: f64) -> (f64, u32) {
        let clamped = value.clamp(-limit, limit);
        let hit = if clamped != value {
            flags::COMMAND_LIMITED
        } else {
            0
        };
        (clamped, hit)
    }
}

/// Eq (35), solved for the model of (33) so that the linearised loop has the poles of `gains`:
/// w = (h3 + k2 e2 + k3 e3) / t_w, then v = (k1 e1 + h1 w + h4) / t_v. With limits, w is
/// saturated first and v is computed for the w that will be applied (its h1·w term), then
/// saturated itself; the flags say whether either was.
pub fn control_law(
    e: &Vector3<f64>,
    v_r: f64,
    period: f64,
    gains: &PoleGains,
    terms: &LawTerms,
    saturation: &Saturation,
) -> (Command, u32) {
    let w = (terms.h3 + gains.k2(period, v_r) * e.y + gains.k3 * e.z) / terms.t_w;
    let (w, w_hit) = Saturation::clamp(w, saturation.w);
    let v = (gains.k1 * e.x + terms.h1 * w + terms.h4) / terms.t_v;
    let (v, v_hit) = Saturation::clamp(v, saturation.v);
    (Command { v, w }, w_hit | v_hit)
}

/// What the controller reports about one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// Tracking error e_k, eq (2).
    pub e: Vector3<f64>,
    pub command: Command,
    /// Mean of diag(P) after this tick's update (NaN for the nominal controller).
    pub p_mean_diag: f64,
    /// Extremes of the weight vector after this tick's update (NaN for the nominal controller).
    pub weight_min: f64,
    pub weight_max: f64,
    /// Three weights followed over time (the paper's Figure 1 (d)); NaN for the nominal controller.
    pub tracked_weights: [f64; 3],
    /// The estimated input gains over T, [T̂_v/T, T̂_w/T] = [−ĝ11/T, −ĝ32/T] at x_k after this
    /// tick's update, before the guard's clamp (1 for the exact nominal model; NaN for the
    /// nominal controller).
    pub t_hat_over_t: [f64; 2],
    /// Bits of [`crate::paper::flags`].
    pub flags: u32,
}

/// What one step decided: all a command needs, before the estimator's figures are read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// Tracking error e_k, eq (2).
    pub e: Vector3<f64>,
    pub command: Command,
    /// Bits of [`crate::paper::flags`].
    pub flags: u32,
}

impl ControlOutput {
    pub fn weight_max_abs(&self) -> f64 {
        self.weight_min.abs().max(self.weight_max.abs())
    }
}

/// The non-adaptive law with the robot's true nominal functions and nominal T.
#[derive(Debug, Clone)]
pub struct NominalController {
    gains: PoleGains,
    period: f64,
    saturation: Saturation,
}

impl NominalController {
    fn step(&self, e: &Vector3<f64>, v_r: f64, w_r: f64) -> (Command, u32) {
        let (f, g) = error_model(e, v_r, w_r, self.period);
        control_law(
            e,
            v_r,
            self.period,
            &self.gains,
            &LawTerms::from_model(&(f - e), &g),
            &self.saturation,
        )
    }
}

/// The model's prediction of e_{k+1}, made on tick k: what the next update learns from, and
/// the one pair it is a measurement of.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Prediction {
    /// Tick k it was made on.
    tick: u64,
    /// u_k it assumes the plant applies over [k, k+1).
    command: Command,
    /// h(x_k, u_k, ẑ_{k+1}).
    e_next: Vector3<f64>,
}

impl Prediction {
    /// Eq (25) is a one-step model, e_k = h(x_{k−1}, u_{k−1}, z) + ε_k: e_k measures h only
    /// on the tick right after the prediction's, and only when the plant applied over
    /// [k−1, k) the command the prediction assumed. Any other pair (a gap, a restart, a
    /// command late, held or replaced by braking) is no measurement of h.
    fn is_measured_by(&self, tick: u64, applied_before: Option<Command>) -> bool {
        self.is_followed_by(tick) && applied_before == Some(self.command)
    }

    /// Tick `tick` is the one right after the prediction's.
    fn is_followed_by(&self, tick: u64) -> bool {
        self.tick.checked_add(1) == Some(tick)
    }
}

/// The paper's controller: NN_f and NN_G estimate the error model on line, their weights tuned by
/// the EKF (or the UKF) every tick, and the law uses the estimates by certainty equivalence.
#[derive(Debug, Clone)]
pub struct AdaptiveController {
    networks: ErrorModelNetworks,
    estimator: WeightEstimator,
    gains: PoleGains,
    period: f64,
    t_hat_range: (f64, f64),
    /// Activations at this tick's inputs x_k, with the weights after this tick's update.
    activations: Activations,
    /// Activations at the UKF's sigma points (the deferred work's own buffer, and the
    /// warm-up's).
    sigma_activations: Activations,
    /// The model's prediction of e_{k+1}, whose error is the next innovation.
    prediction: Option<Prediction>,
    /// The last tick this controller stepped on (or its checkpoint was taken at).
    last_tick: Option<u64>,
    saturation: Saturation,
    /// x_k and u_k, while the next update has not been prepared yet.
    unprepared: Option<ModelInputs>,
    /// x_k and u_k of the last step (what a warm-up rehearses the next step on).
    last_inputs: Option<ModelInputs>,
    /// [T̂_v/T, T̂_w/T] of the last step, before the clamp.
    t_hat_over_t: [f64; 2],
    /// Learn also from a pair whose interval had another command than this controller's (a
    /// standby's, which the plant mostly does not apply): h is predicted again with the
    /// command applied, and the update prepared again for it.
    learns_from_applied: bool,
}

impl AdaptiveController {
    /// Controller with initial weights drawn from the scenario's `controller.initial_weights` stream.
    pub fn new(scenario: &Scenario, seed: u64) -> Self {
        let c = &scenario.controller;
        let networks = ErrorModelNetworks::new(c.network.hidden_f, c.network.hidden_g);
        let mut rng = streams::stream(seed, streams::INITIAL_WEIGHTS);
        let normal = Normal::new(0.0, c.network.initial_weight_sigma)
            .expect("sigma validated finite and >= 0");
        let z0: Vec<f64> = (0..networks.weight_count())
            .map(|_| normal.sample(&mut rng))
            .collect();
        let period = scenario.timing.period_s;
        AdaptiveController {
            networks,
            estimator: WeightEstimator::new(z0, c),
            gains: PoleGains::from_poles(c.poles),
            period,
            t_hat_range: (
                c.t_hat_guard.min_factor * period,
                c.t_hat_guard.max_factor * period,
            ),
            activations: networks.activations_buffer(),
            sigma_activations: networks.activations_buffer(),
            prediction: None,
            last_tick: None,
            saturation: Saturation::new(c.limits),
            unprepared: None,
            last_inputs: None,
            t_hat_over_t: [f64::NAN; 2],
            learns_from_applied: false,
        }
    }

    pub fn estimator(&self) -> &WeightEstimator {
        &self.estimator
    }

    /// Tick k: learn from e_k if it measures the last prediction (see [`Prediction`]), then
    /// command u_k, the law's feedback on `feedback` ([`ReEntry`]: e_k itself but after a gap;
    /// the terms it cancels are estimated at e_k, and the estimator learns from e_k).
    /// `applied_before` is the command the plant applied over [k−1, k), if known.
    fn step(
        &mut self,
        input: &TickInput,
        e: &Vector3<f64>,
        feedback: &Vector3<f64>,
    ) -> (Command, u32) {
        let (v_r, w_r) = (input.reference.v, input.reference.w);
        let tick_flags = self.learn_at(input, e);
        // Estimates at x_k from the updated weights, then the certainty-equivalence law.
        let estimate = self.estimate_at(e, v_r, w_r);
        let (terms, clamp_flags) = self.guarded_terms(&estimate);
        let (command, limit_flags) = control_law(
            feedback,
            v_r,
            self.period,
            &self.gains,
            &terms,
            &self.saturation,
        );
        self.expect(input, e, command, &estimate);
        (command, tick_flags | clamp_flags | limit_flags)
    }

    /// Tick k once more, as [`Self::step`] but with the command the plant applied over
    /// [k, k+1) in place of the law's (a tick the controller missed, learnt from afterwards):
    /// the same update, the same estimates at x_k, the prediction of e_{k+1} for `applied`.
    fn replay(&mut self, input: &TickInput, e: &Vector3<f64>, applied: Command) -> u32 {
        let tick_flags = self.learn_at(input, e);
        let estimate = self.estimate_at(e, input.reference.v, input.reference.w);
        self.expect(input, e, applied, &estimate);
        tick_flags
    }

    /// The update of tick k: the previous tick's deferred work if still pending, the time
    /// update of the ticks not stepped on since, then the EKF (or UKF) update with e_k when it
    /// measures the last prediction, eqs (29)-(32); the flags of what it did.
    fn learn_at(&mut self, input: &TickInput, e: &Vector3<f64>) -> u32 {
        let tick = input.tick;
        self.finish_tick();
        // Ticks not stepped on since the last one: the weights' time update ran over them too.
        if let Some(missed) = self
            .last_tick
            .and_then(|last| tick.checked_sub(last + 1))
            .filter(|&missed| missed > 0)
        {
            self.estimator.skip_ticks(missed);
        }
        self.last_tick = Some(tick);
        match self.prediction.take() {
            Some(prediction) if prediction.is_measured_by(tick, input.applied_before) => {
                self.learn(&(e - prediction.e_next))
            }
            Some(prediction) => match input
                .applied_before
                .filter(|_| self.learns_from_applied && prediction.is_followed_by(tick))
            {
                Some(applied) => {
                    let e_next = self.predict_again(applied);
                    self.learn(&(e - e_next))
                }
                None => flags::LEARNING_SKIPPED,
            },
            None => 0,
        }
    }

    /// The networks' estimates at x_k = (e_k, v_r, w_r) from the current weights (eq 34).
    fn estimate_at(&mut self, e: &Vector3<f64>, v_r: f64, w_r: f64) -> ModelEstimate {
        let z = self.estimator.weights();
        self.networks
            .activate(z, e, v_r, w_r, &mut self.activations);
        self.networks.estimate(z, &self.activations)
    }

    /// The model's prediction of e_{k+1} for u_k = `command`, which the next update learns
    /// from, and the inputs of that update (prepared by [`Self::finish_tick`]).
    fn expect(
        &mut self,
        input: &TickInput,
        e: &Vector3<f64>,
        command: Command,
        estimate: &ModelEstimate,
    ) {
        let u = command.as_vector();
        self.prediction = Some(Prediction {
            tick: input.tick,
            command,
            e_next: estimate.predict(e, &u),
        });
        self.unprepared = Some(ModelInputs {
            e: *e,
            v_r: input.reference.v,
            w_r: input.reference.w,
            u,
        });
        self.last_inputs = self.unprepared;
    }

    /// The EKF (or UKF) update with the innovation e_k − ê_k, eqs (29)-(32); the flags of a
    /// fault.
    fn learn(&mut self, innovation: &Vector3<f64>) -> u32 {
        match self.estimator.update(innovation) {
            Ok(()) | Err(EkfFault::NotPrepared) => 0,
            Err(EkfFault::NonFiniteInnovation) => flags::EKF_SKIPPED,
            Err(EkfFault::Reset) => flags::EKF_RESET,
        }
    }

    /// The prediction of e_k made on tick k−1 once more, with the command the plant applied
    /// over [k−1, k) instead of this controller's, and the update prepared again for it. The
    /// activations at x_{k−1} and the weights are still those of the last step.
    fn predict_again(&mut self, applied: Command) -> Vector3<f64> {
        let last = self
            .last_inputs
            .expect("a prediction was made from these inputs");
        let inputs = ModelInputs {
            u: applied.as_vector(),
            ..last
        };
        let z = self.estimator.weights();
        let e_next = self
            .networks
            .estimate(z, &self.activations)
            .predict(&inputs.e, &inputs.u);
        self.estimator.prepare_again(
            &self.networks,
            &self.activations,
            &mut self.sigma_activations,
            &inputs,
        );
        e_next
    }

    /// Rehearses the next step's critical path on the last step's inputs, with the error it
    /// predicted for now: the networks at those inputs (into the deferred work's own buffer), the
    /// law, and a read of what the update reads. Nothing the next step uses changes, so a
    /// process that knows its pose is due soon can run it first and find the step's code and
    /// data in its caches (after 10 ms asleep they are not). Returns a number that depends on
    /// every read (for `black_box`).
    fn warm_up(&mut self) -> f64 {
        let Some(inputs) = self.last_inputs else {
            return 0.0;
        };
        let e = self.prediction.map_or(inputs.e, |p| p.e_next);
        let z = self.estimator.weights();
        self.networks
            .activate(z, &e, inputs.v_r, inputs.w_r, &mut self.sigma_activations);
        let estimate = self.networks.estimate(z, &self.sigma_activations);
        let terms = LawTerms::from_model(&estimate.f_increment, &estimate.g);
        let (command, _) = control_law(
            &e,
            inputs.v_r,
            self.period,
            &self.gains,
            &terms,
            &self.saturation,
        );
        command.v + command.w + self.estimator.touch_update_data()
    }

    /// Law terms from the estimates (34), with T̂_v = −ĝ11 and T̂_w = −ĝ32 clamped to the guard.
    fn guarded_terms(&mut self, estimate: &ModelEstimate) -> (LawTerms, u32) {
        let mut terms = LawTerms::from_model(&estimate.f_increment, &estimate.g);
        self.t_hat_over_t = [terms.t_v / self.period, terms.t_w / self.period];
        let (lo, hi) = self.t_hat_range;
        let mut clamp_flags = 0;
        if !(lo..=hi).contains(&terms.t_v) {
            terms.t_v = terms.t_v.clamp(lo, hi);
            clamp_flags |= flags::T_HAT_V_CLAMPED;
        }
        if !(lo..=hi).contains(&terms.t_w) {
            terms.t_w = terms.t_w.clamp(lo, hi);
            clamp_flags |= flags::T_HAT_W_CLAMPED;
        }
        (terms, clamp_flags)
    }

    /// Prepares the next update at (x_k, u_k, ẑ_{k+1}): the EKF's ∇_{k+1} and pass over P, or
    /// the UKF's sigma points. Runs at the start of the next step if not called earlier; call it
    /// after the command has been sent.
    fn finish_tick(&mut self) {
        if let Some(inputs) = self.unprepared.take() {
            self.estimator.prepare(
                &self.networks,
                &self.activations,
                &mut self.sigma_activations,
                &inputs,
            );
        }
    }

    /// The weights of Figure 1 (d): w_1,1 of NN_f (first output, first sigmoid), the first entry
    /// of s_f,1 (NN_f's first sigmoid), and w_11 of NN_G.
    pub fn tracked_weights(&self) -> [f64; 3] {
        let z = self.estimator.weights();
        let f = &self.networks.f;
        [z[0], z[f.outputs * f.hidden], z[f.weight_count()]]
    }

    fn weight_extremes(&self) -> (f64, f64) {
        self.estimator
            .weights()
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &w| {
                (lo.min(w), hi.max(w))
            })
    }
}

#[derive(Debug, Clone)]
enum Law {
    Adaptive(Box<AdaptiveController>),
    Nominal(NominalController),
}

/// What a controller is given on tick k.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickInput {
    pub tick: u64,
    pub pose: Pose,
    pub reference: ReferenceSample,
    /// The command the plant applied over [k−1, k), as far as the caller knows (the plant's
    /// `Applied` of tick k−1). None: not known, and then nothing is learnt on this tick.
    pub applied_before: Option<Command>,
}

/// A tracking controller of either kind: pose and reference in, command out, one tick at a time.
#[derive(Debug, Clone)]
pub struct Controller {
    law: Law,
    last_command: Command,
    /// The last tick whose input was accepted (or the restored checkpoint's).
    last_tick: Option<u64>,
    re_entry: ReEntry,
    /// `controller.catch_up.max_ticks > 0`: [`Self::catch_up`] replays missed ticks.
    catches_up: bool,
}

impl Controller {
    pub fn new(scenario: &Scenario, seed: u64) -> Self {
        let law = match scenario.controller.kind {
            ControllerKind::Adaptive => {
                Law::Adaptive(Box::new(AdaptiveController::new(scenario, seed)))
            }
            ControllerKind::Nominal => Law::Nominal(NominalController {
                gains: PoleGains::from_poles(scenario.controller.poles),
                period: scenario.timing.period_s,
                saturation: Saturation::new(scenario.controller.limits),
            }),
        };
        Controller {
            law,
            last_command: Command::default(),
            last_tick: None,
            re_entry: ReEntry::new(
                scenario.controller.re_entry.ramp_s,
                scenario.timing.period_s,
            ),
            catches_up: scenario.controller.catch_up.max_ticks > 0,
        }
    }

    /// The same controller learning also from ticks whose interval had a command other than its
    /// own, predicted again with the command applied (a standby's estimator stays warm while
    /// the controller's commands are the ones applied). Nothing changes for the nominal law.
    pub fn learning_from_applied(mut self) -> Self {
        if let Law::Adaptive(adaptive) = &mut self.law {
            adaptive.learns_from_applied = true;
        }
        self
    }

    pub fn adaptive(&self) -> Option<&AdaptiveController> {
        match &self.law {
            Law::Adaptive(adaptive) => Some(adaptive),
            Law::Nominal(_) => None,
        }
    }

    /// The step of the tick after the last one, the plant having applied the last command as
    /// sent: the loop of one process, where nothing is ever late (`sim`, tests, benchmarks).
    pub fn step(&mut self, pose: &Pose, reference: &ReferenceSample) -> ControlOutput {
        self.step_at(&TickInput {
            tick: self.last_tick.map_or(0, |t| t + 1),
            pose: *pose,
            reference: *reference,
            applied_before: Some(self.last_command),
        })
    }

    /// One control step at tick k, with the estimator's figures of [`ControlOutput`]: what
    /// [`Self::decide`] and [`Self::report`] give together.
    pub fn step_at(&mut self, input: &TickInput) -> ControlOutput {
        let decision = self.decide(input);
        self.report(decision)
    }

    /// The command of tick k, and nothing the command does not need (a process sends it, then
    /// asks for [`Self::report`]). A non-finite pose or reference is rejected: the controller's
    /// state is untouched and the last command is held. The estimator learns only from the
    /// pair (k−1, k) with the command applied over [k−1, k) as it was sent (see [`TickInput`]).
    pub fn decide(&mut self, input: &TickInput) -> Decision {
        let reference = &input.reference;
        let e = tracking_error(&input.pose, &reference.pose);
        let finite =
            e.iter().all(|v| v.is_finite()) && reference.v.is_finite() && reference.w.is_finite();
        let (command, tick_flags) = if !finite {
            (self.last_command, flags::INPUT_REJECTED)
        } else {
            let gap = self.last_tick.is_some_and(|last| input.tick > last + 1);
            self.last_tick = Some(input.tick);
            let (feedback, re_entering) = self.re_entry.feedback_error(input.tick, &e, gap);
            let (command, law_flags) = match &mut self.law {
                Law::Adaptive(adaptive) => adaptive.step(input, &e, &feedback),
                Law::Nominal(nominal) => nominal.step(&feedback, reference.v, reference.w),
            };
            (command, law_flags | re_entering)
        };
        self.last_command = command;
        Decision {
            e,
            command,
            flags: tick_flags,
        }
    }

    /// The step `decision` as reported, with the estimator's figures after its update (mean of
    /// diag(P), whose 135 entries each lie on a cache line of their own, the weights' extremes):
    /// call it after the command is sent and before [`Self::finish_tick`].
    pub fn report(&self, decision: Decision) -> ControlOutput {
        let Decision { e, command, flags } = decision;
        let (p_mean_diag, (weight_min, weight_max), tracked_weights, t_hat_over_t) = match &self.law
        {
            Law::Adaptive(adaptive) => (
                adaptive.estimator.mean_diag(),
                adaptive.weight_extremes(),
                adaptive.tracked_weights(),
                adaptive.t_hat_over_t,
            ),
            Law::Nominal(_) => (f64::NAN, (f64::NAN, f64::NAN), [f64::NAN; 3], [f64::NAN; 2]),
        };
        ControlOutput {
            e,
            command,
            p_mean_diag,
            weight_min,
            weight_max,
            tracked_weights,
            t_hat_over_t,
            flags,
        }
    }

    /// Length of [`Self::write_checkpoint`]'s output (0 for the nominal controller: no state).
    pub fn checkpoint_len(&self) -> usize {
        self.adaptive().map_or(0, |a| a.estimator.checkpoint_len())
    }

    /// Writes the estimator's state (weights and P, or the UKF's S, after the last update) for
    /// a restart.
    pub fn write_checkpoint(&mut self, out: &mut [f64]) {
        if let Law::Adaptive(adaptive) = &mut self.law {
            adaptive.estimator.write_checkpoint(out);
        }
    }

    /// Resumes from a checkpoint taken at tick `tick` and the command sent then: the next step
    /// computes its command from the restored weights and learns nothing (it has no previous
    /// tick to learn from); the ticks since the checkpoint count as a gap.
    pub fn restore_checkpoint(
        &mut self,
        data: &[f64],
        tick: u64,
        last_command: Command,
    ) -> Result<(), String> {
        if let Law::Adaptive(adaptive) = &mut self.law {
            adaptive.estimator.restore_checkpoint(data)?;
            adaptive.prediction = None;
            adaptive.unprepared = None;
            adaptive.last_inputs = None;
            adaptive.last_tick = Some(tick);
        }
        self.last_command = last_command;
        self.last_tick = Some(tick);
        Ok(())
    }

    /// Rehearses the next step without changing what it computes (the adaptive controller's
    /// networks, law and update data brought into the caches; nothing for the nominal one): for
    /// a process that wakes shortly before its pose is due.
    pub fn warm_up(&mut self) {
        if let Law::Adaptive(adaptive) = &mut self.law {
            std::hint::black_box(adaptive.warm_up());
        }
    }

    /// The work of the step that can wait until its command is out (the pass over P, or the
    /// UKF's sigma points).
    pub fn finish_tick(&mut self) {
        if let Law::Adaptive(adaptive) = &mut self.law {
            adaptive.finish_tick();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Complex, Matrix3};

    /// Jacobian of the closed loop e ↦ f(e) + G(e) u(e) at e = 0, by central differences.
    fn closed_loop_jacobian(poles: [f64; 3], v_r: f64, w_r: f64, period: f64) -> Matrix3<f64> {
        let nominal = NominalController {
            gains: PoleGains::from_poles(poles),
            period,
            saturation: Saturation::new(None),
        };
        let next = |e: Vector3<f64>| {
            let (u, _) = nominal.step(&e, v_r, w_r);
            let (f, g) = error_model(&e, v_r, w_r, period);
            f + g * u.as_vector()
        };
        let h = 1e-6;
        Matrix3::from_fn(|i, j| {
            let mut d = Vector3::zeros();
            d[j] = h;
            (next(d)[i] - next(-d)[i]) / (2.0 * h)
        })
    }

    fn sorted_eigenvalues(m: Matrix3<f64>) -> Vec<Complex<f64>> {
        let mut eigen: Vec<_> = m.complex_eigenvalues().iter().copied().collect();
        eigen.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
        eigen
    }

    #[test]
    fn exact_model_places_the_closed_loop_poles_at_the_lambdas() {
        for (poles, v_r, w_r) in [
            ([-0.4, 0.95, 0.95], 0.8, 0.3),
            ([0.5, 0.7, 0.9], 0.4, -0.6),
            ([0.1, -0.2, 0.6], 1.1, 0.0),
        ] {
            let eigen = sorted_eigenvalues(closed_loop_jacobian(poles, v_r, w_r, 0.01));
            let mut expected = poles.to_vec();
            expected.sort_by(f64::total_cmp);
            for (got, want) in eigen.iter().zip(&expected) {
                // A double pole splits by O(sqrt(finite-difference error)).
                assert!(
                    (got.re - want).abs() < 1e-3 && got.im.abs() < 1e-3,
                    "poles {poles:?}: got {eigen:?}"
                );
            }
        }
    }

    #[test]
    fn nominal_law_with_scaled_period_moves_the_pole_as_notes_say() {
        // Plant moving 1.5x as far per tick: λ -> 1 − 1.5 (1 − λ); λ1 = −0.4 goes to −1.1.
        let (poles, period) = ([-0.4, 0.95, 0.95], 0.01);
        let nominal = NominalController {
            gains: PoleGains::from_poles(poles),
            period,
            saturation: Saturation::new(None),
        };
        let e = Vector3::new(1e-4, 0.0, 0.0);
        let (u, _) = nominal.step(&e, 0.8, 0.0);
        let (f, g) = error_model(&e, 0.8, 0.0, period);
        let (f0, g0) = error_model(&Vector3::zeros(), 0.8, 0.0, period);
        let (u0, _) = nominal.step(&Vector3::zeros(), 0.8, 0.0);
        let e1_next = f.x + 1.5 * (g * u.as_vector()).x;
        let e1_next0 = f0.x + 1.5 * (g0 * u0.as_vector()).x;
        assert!(((e1_next - e1_next0) / 1e-4 + 1.1).abs() < 1e-6);
    }

    #[test]
    fn a_restored_controller_continues_with_the_checkpointed_estimates() {
        for file in ["paper.toml", "ukf.toml"] {
            restored_controller_continues(file);
        }
    }

    fn restored_controller_continues(file: &str) {
        let scenario = crate::config::Scenario::load(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("configs")
                .join(file),
        )
        .unwrap();
        let mut plant = crate::paper::plant::Plant::new(&scenario, 1);
        let mut reference = crate::paper::reference::ReferenceGenerator::new(
            &scenario.reference,
            scenario.timing.period_s,
        );
        let mut original = Controller::new(&scenario, 1);
        for _ in 0..200 {
            let out = original.step(&plant.pose(), &reference.next_sample());
            plant.step(out.command);
            original.finish_tick();
        }
        let mut data = vec![0.0; original.checkpoint_len()];
        original.write_checkpoint(&mut data);
        // A fresh controller (other initial weights) resumed from the checkpoint.
        let mut resumed = Controller::new(&scenario, 99);
        resumed
            .restore_checkpoint(&data, 199, Command::default())
            .unwrap();
        let mut round_trip = vec![0.0; data.len()];
        resumed.write_checkpoint(&mut round_trip);
        assert_eq!(round_trip, data);
        let (pose, sample) = (plant.pose(), reference.next_sample());
        let fresh = Controller::new(&scenario, 99).step(&pose, &sample);
        let first = resumed.step(&pose, &sample);
        // No update on the first tick after a restore: P and the weights are the checkpoint's.
        let a = resumed.adaptive().unwrap().estimator().weight_count();
        let (weights, _) = data.split_at(a);
        let max_abs = weights.iter().fold(0.0f64, |m, w| m.max(w.abs()));
        assert_eq!(first.weight_max_abs(), max_abs);
        assert!(
            (first.command.v - fresh.command.v).abs() > 1e-3,
            "the checkpoint made no difference"
        );
        // And it keeps tracking without relearning.
        plant.step(first.command);
        resumed.finish_tick();
        for _ in 0..300 {
            let out = resumed.step(&plant.pose(), &reference.next_sample());
            assert!(
                out.e.x.abs() < 0.1 && out.e.y.abs() < 0.1,
                "{file}: {:?}",
                out.e
            );
            plant.step(out.command);
            resumed.finish_tick();
        }
    }

    #[test]
    fn law_recovers_the_nominal_commands_on_the_reference() {
        // On the reference (e = 0) the nominal law commands the reference velocities.
        let nominal = NominalController {
            gains: PoleGains::from_poles([-0.4, 0.95, 0.95]),
            period: 0.01,
            saturation: Saturation::new(None),
        };
        let (u, _) = nominal.step(&Vector3::zeros(), 0.8, 0.3);
        assert!((u.v - 0.8).abs() < 1e-12 && (u.w - 0.3).abs() < 1e-12);
    }

    fn paper_scenario() -> Scenario {
        Scenario::from_toml(
            include_str!("../../configs/paper.toml"),
            std::path::Path::new("configs/paper.toml"),
        )
        .unwrap()
    }

    /// The paper's closed loop for `ticks` ticks; returns the controller, plant and reference
    /// ready for the next tick.
    fn closed_loop(
        scenario: &Scenario,
        ticks: u64,
    ) -> (
        Controller,
        crate::paper::plant::Plant,
        crate::paper::reference::ReferenceGenerator,
    ) {
        let mut controller = Controller::new(scenario, 1);
        let mut plant = crate::paper::plant::Plant::new(scenario, 1);
        let mut reference = crate::paper::reference::ReferenceGenerator::new(
            &scenario.reference,
            scenario.timing.period_s,
        );
        for _ in 0..ticks {
            let out = controller.step(&plant.pose(), &reference.next_sample());
            controller.finish_tick();
            plant.step(out.command);
        }
        (controller, plant, reference)
    }

    fn bad_inputs(pose: Pose, reference: ReferenceSample) -> Vec<(Pose, ReferenceSample)> {
        let mut cases = Vec::new();
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            cases.push((Pose { x: bad, ..pose }, reference));
            cases.push((Pose { y: bad, ..pose }, reference));
            cases.push((Pose { theta: bad, ..pose }, reference));
            let mut r = reference;
            r.pose.x = bad;
            cases.push((pose, r));
            let mut r = reference;
            r.pose.theta = bad;
            cases.push((pose, r));
            cases.push((
                pose,
                ReferenceSample {
                    v: bad,
                    ..reference
                },
            ));
            cases.push((
                pose,
                ReferenceSample {
                    w: bad,
                    ..reference
                },
            ));
        }
        cases
    }

    #[test]
    fn a_non_finite_input_leaves_the_estimator_as_if_it_had_never_come() {
        let scenario = paper_scenario();
        // Well into learning: the weights and P move every tick.
        let (warm, plant, reference) = closed_loop(&scenario, 150);
        let mut probe = reference.clone();
        let next = probe.next_sample();
        for (bad_pose, bad_reference) in bad_inputs(plant.pose(), next) {
            let mut untouched = warm.clone();
            let mut hit = warm.clone();
            let before = hit.step(&plant.pose(), &next);
            hit.finish_tick();
            let held = untouched.step(&plant.pose(), &next);
            untouched.finish_tick();
            assert_eq!(before, held);
            // The bad sample arrives for the following tick: rejected, command held, state kept.
            let rejected = hit.step(&bad_pose, &bad_reference);
            hit.finish_tick();
            assert_eq!(
                rejected.flags,
                flags::INPUT_REJECTED,
                "{bad_pose:?} {bad_reference:?}"
            );
            assert_eq!(rejected.command, before.command, "the last command is held");
            assert_eq!(
                (rejected.weight_min, rejected.weight_max),
                (before.weight_min, before.weight_max),
                "no EKF update on a rejected input"
            );
            // P is the twin's: both did the previous tick's deferred pass over P, which rounds
            // differently from the pending form `before` was reported in.
            let twin_p = untouched.adaptive().unwrap().estimator().mean_diag();
            assert_eq!(rejected.p_mean_diag, twin_p);
            assert_eq!(rejected.tracked_weights, before.tracked_weights);
            // Then the loop goes on: every later output equals the run that never saw it.
            let mut plant = plant.clone();
            plant.step(before.command);
            let mut later = probe.clone();
            for _ in 0..20 {
                let r = later.next_sample();
                let a = hit.step(&plant.pose(), &r);
                hit.finish_tick();
                let b = untouched.step(&plant.pose(), &r);
                untouched.finish_tick();
                assert_eq!(a, b, "after {bad_pose:?} {bad_reference:?}");
                assert_eq!(a.flags & flags::INPUT_REJECTED, 0);
                plant.step(a.command);
            }
        }
    }

    #[test]
    fn a_warm_up_before_each_step_changes_no_bit_of_any_step() {
        for file in ["paper.toml", "ukf.toml", "nominal.toml"] {
            let scenario = crate::config::Scenario::load(
                &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                    .join("configs")
                    .join(file),
            )
            .unwrap();
            let (mut plant, mut reference) = (
                crate::paper::plant::Plant::new(&scenario, 3),
                crate::paper::reference::ReferenceGenerator::new(
                    &scenario.reference,
                    scenario.timing.period_s,
                ),
            );
            let (mut warmed, mut cold) =
                (Controller::new(&scenario, 3), Controller::new(&scenario, 3));
            // Across the model change at 12.5 s: the weights and P move every tick.
            for tick in 0..1400 {
                let sample = reference.next_sample();
                warmed.warm_up();
                let a = warmed.step(&plant.pose(), &sample);
                warmed.finish_tick();
                let b = cold.step(&plant.pose(), &sample);
                cold.finish_tick();
                // Bit for bit (NaN figures of the nominal controller compared as bits).
                assert_eq!(format!("{a:?}"), format!("{b:?}"), "{file}, tick {tick}");
                plant.step(a.command);
            }
        }
    }

    #[test]
    fn the_nominal_controller_holds_its_last_command_on_a_non_finite_input() {
        let mut scenario = paper_scenario();
        scenario.controller.kind = ControllerKind::Nominal;
        let (mut controller, plant, mut reference) = closed_loop(&scenario, 10);
        let next = reference.next_sample();
        let good = controller.step(&plant.pose(), &next);
        for (pose, r) in bad_inputs(plant.pose(), next) {
            let out = controller.step(&pose, &r);
            assert_eq!(out.flags, flags::INPUT_REJECTED);
            assert_eq!(out.command, good.command);
        }
        let again = controller.step(&plant.pose(), &next);
        assert_eq!(
            again.command, good.command,
            "a nominal step has no state to disturb"
        );
    }

    /// The loop of [`closed_loop`] for `ticks` more ticks from where it is.
    fn continue_loop(
        controller: &mut Controller,
        plant: &mut crate::paper::plant::Plant,
        reference: &mut crate::paper::reference::ReferenceGenerator,
        ticks: u64,
    ) {
        for _ in 0..ticks {
            let out = controller.step(&plant.pose(), &reference.next_sample());
            controller.finish_tick();
            plant.step(out.command);
        }
    }

    #[test]
    fn after_a_gap_or_a_command_not_applied_the_estimator_learns_nothing_from_that_tick() {
        let scenario = paper_scenario();
        let (warm, plant, reference) = closed_loop(&scenario, 150);
        let weights = |c: &Controller| c.adaptive().unwrap().estimator().weights().to_vec();
        let mut probe = reference.clone();
        let (pose, next) = (plant.pose(), probe.next_sample());
        let sent = warm.last_command;
        let input = |tick, applied_before| TickInput {
            tick,
            pose,
            reference: next,
            applied_before,
        };
        // The pair (149, 150) with command 149 applied as sent: the EKF updates.
        let mut learns = warm.clone();
        let out = learns.step_at(&input(150, Some(sent)));
        assert_eq!(out.flags & flags::LEARNING_SKIPPED, 0);
        assert_ne!(weights(&learns), weights(&warm));
        // The same tick as the plain next step: `step` is that case.
        assert_eq!(warm.clone().step(&pose, &next), out);
        let braked = Command::default();
        let held = Command {
            v: sent.v * 0.5,
            ..sent
        };
        for (why, tick, applied) in [
            ("a gap of 30 ticks", 180, Some(sent)),
            ("the plant braked", 150, Some(braked)),
            ("an older command held", 150, Some(held)),
            ("nothing known of [k-1, k)", 150, None),
        ] {
            let mut skips = warm.clone();
            let out = skips.step_at(&input(tick, applied));
            assert_eq!(
                out.flags & flags::LEARNING_SKIPPED,
                flags::LEARNING_SKIPPED,
                "{why}"
            );
            assert_eq!(weights(&skips), weights(&warm), "{why}: no update");
            // The command comes from the unchanged weights at this tick's error.
            let mut fresh = warm.clone();
            if let Law::Adaptive(a) = &mut fresh.law {
                a.prediction = None;
            }
            assert_eq!(
                fresh.step_at(&input(tick, applied)).command,
                out.command,
                "{why}"
            );
        }
    }

    #[test]
    fn a_standby_learns_from_a_command_it_did_not_send_and_as_before_from_its_own() {
        let scenario = paper_scenario();
        let (warm, plant, reference) = closed_loop(&scenario, 150);
        let weights = |c: &Controller| c.adaptive().unwrap().estimator().weights().to_vec();
        let next = reference.clone().next_sample();
        let input = |applied_before| TickInput {
            tick: 150,
            pose: plant.pose(),
            reference: next,
            applied_before,
        };
        let sent = warm.last_command;
        // Its own command applied: the paper's step, bit for bit.
        let standby = warm.clone().learning_from_applied();
        assert_eq!(
            standby.clone().step_at(&input(Some(sent))),
            warm.clone().step_at(&input(Some(sent)))
        );
        // Another command applied (the controller's): a standby learns from it, the
        // controller itself skips it.
        let other = Command {
            v: sent.v * 0.8,
            w: sent.w + 0.05,
        };
        let mut learns = standby.clone();
        let out = learns.step_at(&input(Some(other)));
        assert_eq!(out.flags & flags::LEARNING_SKIPPED, 0);
        assert_ne!(weights(&learns), weights(&warm));
        let mut skips = warm.clone();
        let skipped = skips.step_at(&input(Some(other)));
        assert_eq!(
            skipped.flags & flags::LEARNING_SKIPPED,
            flags::LEARNING_SKIPPED
        );
        // Its innovation is e_k against the prediction with the command applied: the same as
        // a step whose own prediction had assumed that command.
        let Law::Adaptive(adaptive) = &standby.law else {
            panic!("adaptive")
        };
        let mut assumed = warm.clone();
        let Law::Adaptive(assumed_law) = &mut assumed.law else {
            panic!("adaptive")
        };
        let last = adaptive.last_inputs.unwrap();
        let estimate = adaptive
            .networks
            .estimate(adaptive.estimator.weights(), &adaptive.activations);
        let u = other.as_vector();
        assumed_law.prediction = Some(Prediction {
            tick: 149,
            command: other,
            e_next: estimate.predict(&last.e, &u),
        });
        assumed_law.unprepared = Some(ModelInputs { u, ..last });
        assumed_law.estimator = adaptive.estimator.clone();
        // (The controller's deferred work had already prepared for its own command: undone by
        // taking the estimator from before it.)
        assert_eq!(assumed.step_at(&input(Some(other))), out);
    }

    #[test]
    fn the_ticks_of_a_gap_add_their_process_noise() {
        let mut scenario = paper_scenario();
        scenario.controller.ekf.process_noise = 1e-4;
        let (warm, plant, mut reference) = closed_loop(&scenario, 50);
        let next = reference.next_sample();
        let diag = |c: &mut Controller| {
            c.finish_tick();
            c.adaptive().unwrap().estimator().mean_diag()
        };
        let step = |tick| {
            let mut c = warm.clone();
            c.step_at(&TickInput {
                tick,
                pose: plant.pose(),
                reference: next,
                applied_before: None,
            });
            diag(&mut c)
        };
        // Tick 50 follows 49 (one time update); tick 60 after a gap of 10 ticks (ten more).
        let (next_tick, after_gap) = (step(50), step(60));
        assert!(
            ((after_gap - next_tick) - 10.0 * 1e-4).abs() < 1e-12,
            "{next_tick} {after_gap}"
        );
    }

    #[test]
    fn limits_saturate_the_command_and_the_estimator_predicts_with_the_saturated_one() {
        let mut scenario = paper_scenario();
        let (free, plant, mut reference) = closed_loop(&scenario, 150);
        scenario.controller.limits = Some(CommandLimits { v: 0.5, w: 0.1 });
        let mut limited = Controller::new(&scenario, 1);
        let mut limited_plant = crate::paper::plant::Plant::new(&scenario, 1);
        let mut limited_reference = crate::paper::reference::ReferenceGenerator::new(
            &scenario.reference,
            scenario.timing.period_s,
        );
        let mut saw_limit = false;
        for _ in 0..150 {
            let out = limited.step(&limited_plant.pose(), &limited_reference.next_sample());
            limited.finish_tick();
            assert!(
                out.command.v.abs() <= 0.5 && out.command.w.abs() <= 0.1,
                "{out:?}"
            );
            let at_limit = out.command.v.abs() == 0.5 || out.command.w.abs() == 0.1;
            assert_eq!(out.flags & flags::COMMAND_LIMITED != 0, at_limit, "{out:?}");
            saw_limit |= at_limit;
            // What the next update learns from is the command sent, saturated.
            let Law::Adaptive(a) = &limited.law else {
                unreachable!()
            };
            assert_eq!(a.prediction.unwrap().command, out.command);
            limited_plant.step(out.command);
        }
        assert!(saw_limit, "the limits were never reached");
        // Without limits nothing is clamped and nothing flagged.
        let mut free = free;
        let out = free.step(&plant.pose(), &reference.next_sample());
        assert_eq!(out.flags & flags::COMMAND_LIMITED, 0);
        // The nominal controller saturates the same way.
        scenario.controller.kind = ControllerKind::Nominal;
        let mut nominal = Controller::new(&scenario, 1);
        let mut far = plant.pose();
        far.x += 1.0;
        let out = nominal.step(&far, &reference.next_sample());
        assert_eq!(out.command.v.abs(), 0.5, "{out:?}");
        assert_ne!(out.flags & flags::COMMAND_LIMITED, 0);
    }

    #[test]
    fn a_restored_controller_counts_the_ticks_since_its_checkpoint_as_a_gap() {
        let mut scenario = paper_scenario();
        scenario.controller.ekf.process_noise = 1e-4;
        let (mut original, mut plant, mut reference) = closed_loop(&scenario, 100);
        let mut data = vec![0.0; original.checkpoint_len()];
        original.write_checkpoint(&mut data);
        let sent = original.last_command;
        continue_loop(&mut original, &mut plant, &mut reference, 20);
        let mut resumed = Controller::new(&scenario, 7);
        resumed.restore_checkpoint(&data, 99, sent).unwrap();
        let before = resumed.adaptive().unwrap().estimator().mean_diag();
        let out = resumed.step_at(&TickInput {
            tick: 120,
            pose: plant.pose(),
            reference: reference.next_sample(),
            applied_before: Some(sent),
        });
        // No prediction survives a restore: nothing to learn and nothing flagged.
        assert_eq!(out.flags & flags::LEARNING_SKIPPED, 0);
        resumed.finish_tick();
        let after = resumed.adaptive().unwrap().estimator().mean_diag();
        // Ticks 100..=120 passed since the state of tick 99: 21 time updates.
        assert!(
            ((after - before) - 21.0 * 1e-4).abs() < 1e-9,
            "{before} {after}"
        );
    }
}
