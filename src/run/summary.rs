//! `summary.json`: how a run went, computed from its rows as they come (the same code judges a
//! run in `sim` and in the logger process).

use serde::Serialize;

use crate::config::{ControllerKind, EvaluationConfig, Scenario, seconds_to_tick};
use crate::node::controller::diverged;
use crate::run::switches::{StandbySummary, SwitchTracker};
use crate::run::trace::TraceRow;

/// The fields every run folder's `summary.json` has. Later programs add fields, never remove.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    pub controller: &'static str,
    pub seed: u64,
    /// Ticks recorded.
    pub ticks: u64,
    /// Ticks the scenario asks for.
    pub ticks_planned: u64,
    pub period_s: f64,
    /// The run reached its last planned tick (no divergence, no interruption); rows may be
    /// missing in between when a process was restarted (see `missing_ticks` of the process set).
    pub completed: bool,
    /// Completed, and |e1|, |e2| < bounded_limit_m from bounded_after_s on.
    pub bounded: bool,
    /// The run has a tick from `evaluation.bounded_after_s` on (or diverged), so `bounded` is a
    /// verdict; false: too short to judge, and `bounded` is false without saying "not bounded".
    pub judged: bool,
    /// The verdict in words: "bounded", "not bounded", "DIVERGED at 13.20 s", "not bounded
    /// (stopped early)" or "not judged: ..." with the reason (what every program prints).
    pub verdict: String,
    /// First time |e1| or |e2| exceeded divergence_limit_m, or null.
    pub diverged_at_s: Option<f64>,
    /// Time of the first model change (the split of the two RMS figures), or null.
    pub change_at_s: Option<f64>,
    /// RMS of [e1, e2, e3] over t < change_at_s (all ticks when there is no change).
    pub rms_e_before_change: Option<[f64; 3]>,
    /// RMS of [e1, e2, e3] over t >= change_at_s.
    pub rms_e_after_change: Option<[f64; 3]>,
    /// Largest |e1|, |e2|, |e3| from bounded_after_s on (the name keeps the paper's 2 s).
    pub max_abs_e_after_2s: Option<[f64; 3]>,
    /// Extremes of any weight over the run (adaptive only).
    pub weights_min: Option<f64>,
    pub weights_max: Option<f64>,
    /// Mean of diag(P) at the first and the last tick (adaptive only).
    pub p_mean_diag_first: Option<f64>,
    pub p_mean_diag_last: Option<f64>,
    /// Ticks on which each flag of `trace.csv` was set, by name.
    pub flag_counts: std::collections::BTreeMap<&'static str, u64>,
    /// The weight estimator, "ekf" or "ukf" (adaptive only).
    pub estimator: Option<&'static str>,
    /// Its tuning: p0, measurement_noise_variance, process_noise, and for the UKF alpha, beta,
    /// kappa, innovation_about_sigma_mean (1 or 0) (adaptive only).
    pub estimator_parameters: Option<std::collections::BTreeMap<&'static str, f64>>,
    /// T̂_v/T = −ĝ11/T and T̂_w/T = −ĝ32/T at the last tick, before the guard's clamp (the truth
    /// is the model change's period_scale; adaptive only).
    pub t_hat_v_over_t_final: Option<f64>,
    pub t_hat_w_over_t_final: Option<f64>,
    /// The standby's ticks and switches (only when the scenario has `[supervision.standby]`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub standby: Option<StandbySummary>,
}

#[derive(Debug, Clone, Default)]
struct RmsAccumulator {
    sum_squares: [f64; 3],
    count: u64,
}

impl RmsAccumulator {
    fn add(&mut self, e: &[f64; 3]) {
        for (sum, e) in self.sum_squares.iter_mut().zip(e) {
            *sum += e * e;
        }
        self.count += 1;
    }

    fn rms(&self) -> Option<[f64; 3]> {
        (self.count > 0).then(|| self.sum_squares.map(|s| (s / self.count as f64).sqrt()))
    }
}

/// Accumulates a [`Summary`] from rows in tick order.
#[derive(Debug, Clone)]
pub struct SummaryBuilder {
    controller: ControllerKind,
    seed: u64,
    ticks_planned: u64,
    period_s: f64,
    evaluation: EvaluationConfig,
    change_tick: Option<u64>,
    judged_from_tick: u64,
    ticks: u64,
    last_tick: Option<u64>,
    before: RmsAccumulator,
    after: RmsAccumulator,
    max_abs_judged: Option<[f64; 3]>,
    weights: Option<(f64, f64)>,
    p_mean_diag: Option<(f64, f64)>,
    diverged_at_s: Option<f64>,
    flag_counts: [u64; crate::paper::flags::ALL.len()],
    estimator: Option<(&'static str, std::collections::BTreeMap<&'static str, f64>)>,
    t_hat_over_t: Option<[f64; 2]>,
    standby: Option<SwitchTracker>,
}

impl SummaryBuilder {
    pub fn new(scenario: &Scenario, seed: u64) -> Self {
        SummaryBuilder {
            controller: scenario.controller.kind,
            seed,
            ticks_planned: scenario.ticks(),
            period_s: scenario.timing.period_s,
            evaluation: scenario.evaluation.clone(),
            change_tick: scenario.first_change_tick(),
            judged_from_tick: seconds_to_tick(
                scenario.evaluation.bounded_after_s,
                scenario.timing.period_s,
            ),
            ticks: 0,
            last_tick: None,
            before: RmsAccumulator::default(),
            after: RmsAccumulator::default(),
            max_abs_judged: None,
            weights: None,
            p_mean_diag: None,
            diverged_at_s: None,
            flag_counts: [0; crate::paper::flags::ALL.len()],
            estimator: (scenario.controller.kind == ControllerKind::Adaptive)
                .then(|| crate::paper::estimator::describe(&scenario.controller)),
            t_hat_over_t: None,
            standby: scenario.supervision.standby.as_ref().map(|_| {
                SwitchTracker::new(seconds_to_tick(
                    scenario.evaluation.bounded_after_s,
                    scenario.timing.period_s,
                ))
            }),
        }
    }

    /// Notes the controller's [T̂_v/T, T̂_w/T] of the latest row (NaN: none, ignored).
    pub fn push_t_hat(&mut self, t_hat_over_t: [f64; 2]) {
        if t_hat_over_t.iter().all(|t| t.is_finite()) {
            self.t_hat_over_t = Some(t_hat_over_t);
        }
    }

    /// Adds one row; `weight_extremes` is (min, max) of the weights after this tick's update.
    pub fn push(&mut self, row: &TraceRow, weight_extremes: Option<(f64, f64)>) {
        self.ticks += 1;
        self.last_tick = Some(row.tick);
        let e = &row.e;
        match self.change_tick {
            Some(change) if row.tick >= change => self.after.add(e),
            _ => self.before.add(e),
        }
        if row.tick >= self.judged_from_tick {
            let current = e.map(f64::abs);
            let max = self.max_abs_judged.get_or_insert([0.0; 3]);
            for (m, c) in max.iter_mut().zip(current) {
                *m = m.max(c);
            }
        }
        if let Some((lo, hi)) = weight_extremes.filter(|(lo, hi)| lo.is_finite() && hi.is_finite())
        {
            let range = self.weights.get_or_insert((lo, hi));
            *range = (range.0.min(lo), range.1.max(hi));
        }
        if row.p_mean_diag.is_finite() {
            let p = self
                .p_mean_diag
                .get_or_insert((row.p_mean_diag, row.p_mean_diag));
            p.1 = row.p_mean_diag;
        }
        if self.diverged_at_s.is_none() && diverged(e, &self.evaluation) {
            self.diverged_at_s = Some(row.t);
        }
        for (count, (bit, _)) in self.flag_counts.iter_mut().zip(crate::paper::flags::ALL) {
            *count += u64::from(row.flags & bit != 0);
        }
        if let Some(standby) = &mut self.standby {
            standby.push(row);
        }
    }

    pub fn finish(&self) -> Summary {
        let reached_end = self
            .last_tick
            .is_some_and(|last| last + 1 == self.ticks_planned);
        let completed = reached_end && self.diverged_at_s.is_none();
        let limit = self.evaluation.bounded_limit_m;
        let bounded = completed
            && self
                .max_abs_judged
                .is_some_and(|m| m[0] < limit && m[1] < limit);
        let judged = self.max_abs_judged.is_some() || self.diverged_at_s.is_some();
        let verdict = match self.diverged_at_s {
            Some(t) => format!("DIVERGED at {t:.2} s"),
            None if bounded => "bounded".to_string(),
            None if !judged => format!(
                "not judged: the run has no tick from evaluation.bounded_after_s = {} s on, \
                 where boundedness is judged",
                self.evaluation.bounded_after_s
            ),
            None if completed => "not bounded".to_string(),
            None => "not bounded (stopped early)".to_string(),
        };
        Summary {
            controller: self.controller.as_str(),
            seed: self.seed,
            ticks: self.ticks,
            ticks_planned: self.ticks_planned,
            period_s: self.period_s,
            completed,
            bounded,
            judged,
            verdict,
            diverged_at_s: self.diverged_at_s,
            change_at_s: self.change_tick.map(|k| k as f64 * self.period_s),
            rms_e_before_change: self.before.rms(),
            rms_e_after_change: self.after.rms(),
            max_abs_e_after_2s: self.max_abs_judged,
            weights_min: self.weights.map(|w| w.0),
            weights_max: self.weights.map(|w| w.1),
            p_mean_diag_first: self.p_mean_diag.map(|p| p.0),
            p_mean_diag_last: self.p_mean_diag.map(|p| p.1),
            flag_counts: crate::paper::flags::ALL
                .iter()
                .zip(self.flag_counts)
                .map(|((_, name), count)| (*name, count))
                .collect(),
            estimator: self.estimator.as_ref().map(|e| e.0),
            estimator_parameters: self.estimator.as_ref().map(|e| e.1.clone()),
            t_hat_v_over_t_final: self.t_hat_over_t.map(|t| t[0]),
            t_hat_w_over_t_final: self.t_hat_over_t.map(|t| t[1]),
            standby: self.standby.as_ref().map(SwitchTracker::finish),
        }
    }
}

/// `summary.json` of a run of the process set: the common fields plus what only a real-time,
/// multi-process run has. Written by the logger; the supervisor adds `peak_rss_kib`.
#[derive(Debug, Clone, Serialize)]
pub struct ProcessSetSummary {
    #[serde(flatten)]
    pub run: Summary,
    /// "realtime" (the plant paces ticks on the clock) or "lockstep" (on the commands).
    pub mode: &'static str,
    /// How the run ended: finished, diverged, interrupted, failed (or unknown: no word from the plant).
    pub run_state: &'static str,
    /// The run was stopped before its end (signal, or the logger stopped early).
    pub interrupted: bool,
    /// Ticks whose command had not reached the plant by the next tick.
    pub deadline_misses: u64,
    /// Pose publish (plant) to command receive (plant), per tick.
    pub latency_us: Option<crate::run::stats::Percentiles>,
    /// |actual tick period − T| from the pose stamps (real time only).
    pub tick_period_deviation_us: Option<crate::run::stats::Percentiles>,
    /// The controller's compute time per tick (EKF update, networks, law), as it reported.
    pub controller_compute_us: Option<crate::run::stats::Percentiles>,
    /// Ticks with no row, and which they are (inclusive ranges): the logger never received their
    /// plant samples (pose, applied command), having been down longer than the services keep
    /// history for, or a whole subscriber buffer behind.
    pub missing_ticks: u64,
    pub missing_tick_ranges: Vec<[u64; 2]>,
    /// Ticks whose reference sample the reference process never delivered (it was late and
    /// skipped them): their rows have the trajectory's own sample, flagged
    /// `reference_not_received`.
    pub reference_not_received_ticks: u64,
    pub reference_not_received_ranges: Vec<[u64; 2]>,
    /// Ticks the controller never answered (no status): their rows are flagged
    /// `controller_silent` (the count is `flag_counts.controller_silent`).
    pub controller_silent_ranges: Vec<[u64; 2]>,
    /// Rows by whose command the plant applied (`trace.csv`'s `command_source`): `controller`,
    /// `standby`, `held`, `braked`.
    pub command_sources: std::collections::BTreeMap<&'static str, u64>,
    /// Times a restarted logger resumed the run folder (the last `run.N.mcap`'s N).
    pub logger_resumes: u64,
    /// Samples received per topic.
    pub samples_received: std::collections::BTreeMap<&'static str, u64>,
}
