//! The checks of a parsed scenario, a section at a time and in the order the sections are
//! checked: timing, reference, plant, controller (its network, EKF, UKF and T̂ guard),
//! evaluation, realtime, supervision, and what one section asks of another. The first value
//! found at fault is the error: its field, its value and why.

use std::ops::Bound::{Excluded, Included, Unbounded};

use super::value::{
    Invalid, Number, at_most, check, count, in_range, non_negative, positive, seconds_at_most,
};
use super::{
    ControllerConfig, EkfConfig, EvaluationConfig, FailureAction, LateCommand,
    MAX_COVARIANCE_BYTES, MAX_INITIAL_WEIGHT_SIGMA, MAX_LOCKSTEP_TIMEOUT_S, MAX_PERIOD_S,
    MAX_TICKS, NetworkConfig, PlantConfig, RealtimeConfig, ReferenceConfig, Scenario,
    SupervisionConfig, THatGuard, Timing, UkfConfig, run_ticks,
};
use super::{
    MAX_AMPLITUDE_M, MAX_CATCH_UP_TICKS, MAX_DEADLINE_SPIN_US, MAX_HORIZON_TICKS,
    MAX_RE_ENTRY_RAMP_S,
};

impl Scenario {
    pub(super) fn validate(&self) -> Result<(), Invalid> {
        self.timing.check()?;
        self.reference.check()?;
        self.plant.check()?;
        self.controller.check()?;
        self.evaluation.check()?;
        self.realtime.check(self.timing.period_s)?;
        self.supervision.check()?;
        self.ros2.check(self.timing.period_s)?;
        if let Some(command) = &self.supervision.controller.command {
            check(
                "supervision.controller.command",
                format!("{command:?}"),
                self.ros2.controller.is_none(),
                "the controller slot is filled by [ros2.controller]: give one or the other",
            )?;
        }
        if let Some(policy) = self.realtime.late_command {
            check(
                "realtime.late_command",
                format!("\"{}\"", policy.as_str()),
                policy != LateCommand::Standby || self.supervision.standby.is_some(),
                "\"standby\" needs a standby controller: add a [supervision.standby] section",
            )?;
        }
        Ok(())
    }
}

impl Timing {
    fn check(&self) -> Result<(), Invalid> {
        seconds_at_most("timing.period_s", self.period_s, MAX_PERIOD_S)?;
        positive("timing.duration_s", self.duration_s)?;
        check(
            "timing.duration_s",
            self.duration_s,
            self.duration_s >= self.period_s,
            "must be at least one period (timing.period_s)",
        )?;
        check(
            "timing.duration_s",
            self.duration_s,
            run_ticks(self.duration_s, self.period_s).is_some(),
            &format!("must be at most {MAX_TICKS} periods (timing.period_s)"),
        )
    }
}

impl ReferenceConfig {
    fn check(&self) -> Result<(), Invalid> {
        at_most(
            "reference.amplitude_x_m",
            self.amplitude_x_m,
            MAX_AMPLITUDE_M,
        )?;
        positive("reference.omega_x_rad_s", self.omega_x_rad_s)?;
        at_most(
            "reference.amplitude_y_m",
            self.amplitude_y_m,
            MAX_AMPLITUDE_M,
        )?;
        positive("reference.omega_y_rad_s", self.omega_y_rad_s)?;
        check(
            "reference.horizon_ticks",
            self.horizon_ticks,
            (1..=MAX_HORIZON_TICKS).contains(&self.horizon_ticks),
            &format!("must be 1 to {MAX_HORIZON_TICKS} ticks"),
        )
    }
}

impl PlantConfig {
    fn check(&self) -> Result<(), Invalid> {
        non_negative("plant.noise_variance", self.noise_variance)?;
        let mut previous_at = f64::NEG_INFINITY;
        for (i, change) in self.model_changes.iter().enumerate() {
            let at = format!("plant.model_changes[{i}].at_s");
            non_negative(&at, change.at_s)?;
            check(
                &at,
                change.at_s,
                change.at_s > previous_at,
                "model changes must be in increasing time order",
            )?;
            previous_at = change.at_s;
            positive(
                &format!("plant.model_changes[{i}].period_scale"),
                change.period_scale,
            )?;
        }
        Ok(())
    }
}

impl ControllerConfig {
    fn check(&self) -> Result<(), Invalid> {
        for (i, &pole) in self.poles.iter().enumerate() {
            in_range(
                &format!("controller.poles[{i}]"),
                pole,
                (Excluded(-1.0), Excluded(1.0)),
                "a closed-loop pole must lie strictly inside the unit circle (|λ| < 1)",
            )?;
        }
        self.network.check()?;
        self.ekf.check()?;
        self.ukf.check(&self.network)?;
        self.t_hat_guard.check()?;
        if let Some(limits) = &self.limits {
            positive("controller.limits.v", limits.v)?;
            positive("controller.limits.w", limits.w)?;
        }
        in_range(
            "controller.re_entry.ramp_s",
            self.re_entry.ramp_s,
            (Included(0.0), Included(MAX_RE_ENTRY_RAMP_S)),
            &format!("must be 0 (off) to {MAX_RE_ENTRY_RAMP_S} s"),
        )?;
        check(
            "controller.catch_up.max_ticks",
            self.catch_up.max_ticks,
            self.catch_up.max_ticks <= MAX_CATCH_UP_TICKS,
            &format!("must be 0 (off) to {MAX_CATCH_UP_TICKS}"),
        )?;
        in_range(
            "controller.catch_up.budget",
            self.catch_up.budget,
            (Excluded(0.0), Excluded(1.0)),
            "must be a share of a period, above 0 and below 1",
        )
    }
}

impl NetworkConfig {
    fn check(&self) -> Result<(), Invalid> {
        count("controller.network.hidden_f", self.hidden_f)?;
        count("controller.network.hidden_g", self.hidden_g)?;
        let p_bytes = self.covariance_bytes();
        check(
            "controller.network.hidden_f",
            self.hidden_f,
            p_bytes <= MAX_COVARIANCE_BYTES,
            &format!(
                "with hidden_g = {} the EKF's P would take {} MiB (a = 7 hidden_f + 9 hidden_g = {} weights, P is a × a f64); at most {} MiB",
                self.hidden_g,
                p_bytes >> 20,
                self.weight_count(),
                MAX_COVARIANCE_BYTES >> 20
            ),
        )?;
        non_negative(
            "controller.network.initial_weight_sigma",
            self.initial_weight_sigma,
        )?;
        check(
            "controller.network.initial_weight_sigma",
            Number(self.initial_weight_sigma),
            self.initial_weight_sigma <= MAX_INITIAL_WEIGHT_SIGMA,
            &format!("must be at most {MAX_INITIAL_WEIGHT_SIGMA}"),
        )
    }
}

/// An estimator's noise (`[controller.<estimator>]`): its initial covariance `p0` and its
/// measurement noise variance are finite numbers > 0, its process noise a finite number >= 0.
fn noise(estimator: &str, p0: f64, measurement: f64, process: f64) -> Result<(), Invalid> {
    let field = |name: &str| format!("controller.{estimator}.{name}");
    positive(&field("p0"), p0)?;
    positive(&field("measurement_noise_variance"), measurement)?;
    non_negative(&field("process_noise"), process)
}

impl EkfConfig {
    fn check(&self) -> Result<(), Invalid> {
        noise(
            "ekf",
            self.p0,
            self.measurement_noise_variance,
            self.process_noise,
        )
    }
}

impl UkfConfig {
    /// The UKF's parameters, for the weights of `network` (κ's bound depends on their number).
    fn check(&self, network: &NetworkConfig) -> Result<(), Invalid> {
        in_range(
            "controller.ukf.alpha",
            self.alpha,
            (Excluded(0.0), Included(1.0)),
            "must be in (0, 1]",
        )?;
        non_negative("controller.ukf.beta", self.beta)?;
        let a = network.weight_count() as f64;
        check(
            "controller.ukf.kappa",
            self.kappa,
            self.kappa.is_finite() && self.alpha * self.alpha * (a + self.kappa) > 0.0,
            "must be finite with α²(a + κ) > 0 (a = the number of weights)",
        )?;
        noise(
            "ukf",
            self.p0,
            self.measurement_noise_variance,
            self.process_noise,
        )
    }
}

impl THatGuard {
    fn check(&self) -> Result<(), Invalid> {
        in_range(
            "controller.t_hat_guard.min_factor",
            self.min_factor,
            (Excluded(0.0), Included(1.0)),
            "must be in (0, 1]",
        )?;
        in_range(
            "controller.t_hat_guard.max_factor",
            self.max_factor,
            1.0..,
            "must be finite and at least 1",
        )
    }
}

impl EvaluationConfig {
    fn check(&self) -> Result<(), Invalid> {
        non_negative("evaluation.bounded_after_s", self.bounded_after_s)?;
        positive("evaluation.bounded_limit_m", self.bounded_limit_m)?;
        in_range(
            "evaluation.divergence_limit_m",
            self.divergence_limit_m,
            (Excluded(self.bounded_limit_m), Unbounded),
            "must be finite and larger than evaluation.bounded_limit_m",
        )
    }
}

impl RealtimeConfig {
    fn check(&self, period_s: f64) -> Result<(), Invalid> {
        seconds_at_most(
            "realtime.lockstep_timeout_s",
            self.lockstep_timeout_s,
            MAX_LOCKSTEP_TIMEOUT_S,
        )?;
        if let Some(us) = self.cpu_dma_latency_us {
            check(
                "realtime.cpu_dma_latency_us",
                us,
                us <= i32::MAX as u32,
                &format!("must be at most {} µs", i32::MAX),
            )?;
        }
        check(
            "realtime.deadline_spin_us",
            self.deadline_spin_us,
            self.deadline_spin_us <= MAX_DEADLINE_SPIN_US
                && f64::from(self.deadline_spin_us) * 1e-6 < period_s,
            &format!("must be at most {MAX_DEADLINE_SPIN_US} µs and shorter than timing.period_s"),
        )?;
        for name in [
            "plant",
            "controller",
            "reference",
            "logger",
            "bridge",
            "standby",
        ] {
            if let Some(profile) = self.profile(name) {
                profile.check(name, period_s)?;
            }
        }
        Ok(())
    }
}

impl SupervisionConfig {
    fn check(&self) -> Result<(), Invalid> {
        check(
            "supervision.checkpoint_every_ticks",
            self.checkpoint_every_ticks,
            self.checkpoint_every_ticks >= 1,
            "must be at least 1",
        )?;
        self.check_policies()?;
        self.check_commands()
    }

    /// What each slot may do on failure, and which slots take a command.
    fn check_policies(&self) -> Result<(), Invalid> {
        for (name, policy) in [
            ("controller", &self.controller),
            ("reference", &self.reference),
            ("plant", &self.plant),
            ("logger", &self.logger),
            ("bridge", &self.bridge),
            ("mirror", &self.mirror),
        ] {
            let action = format!("\"{}\"", policy.action.as_str());
            let field = format!("supervision.{name}.action");
            if name == "plant" {
                check(
                    &field,
                    &action,
                    policy.action == FailureAction::Stop,
                    "only \"stop\" is supported: the plant is the robot, a new one would start over",
                )?;
            }
            if !matches!(name, "bridge" | "mirror") {
                check(
                    &field,
                    &action,
                    policy.action != FailureAction::LetGo,
                    "only the bridge and the mirror may be let go: the loop cannot go on without this process",
                )?;
            }
            if name != "controller" {
                check(
                    &format!("supervision.{name}.command"),
                    format!("{:?}", policy.command.as_deref().unwrap_or_default()),
                    policy.command.is_none(),
                    "only the controller slot takes a program of your own",
                )?;
            }
        }
        Ok(())
    }

    /// The controller's and the standby's own programs, when given.
    fn check_commands(&self) -> Result<(), Invalid> {
        let standby_command = self.standby.as_ref().and_then(|s| s.command.as_ref());
        for (field, command) in [
            (
                "supervision.controller.command",
                self.controller.command.as_ref(),
            ),
            ("supervision.standby.command", standby_command),
        ] {
            if let Some(command) = command {
                check(
                    field,
                    format!("{command:?}"),
                    command.first().is_some_and(|program| !program.is_empty())
                        && command.iter().all(|arg| !arg.contains('\0')),
                    "must start with a program: [\"program\", \"arg\", ...]",
                )?;
            }
        }
        Ok(())
    }
}
