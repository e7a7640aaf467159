//! Scenario files (`configs/*.toml`): the serde types and their validation.
//!
//! Every number of the paper's experiment (and of the readings of its OCR-damaged parts, in
//! docs/paper.md) is a field here. Unknown keys and invalid values are rejected with a
//! [`ConfigError`] that names the file, the field and the offending value.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

mod realtime;
mod role;
pub mod ros2;
mod validate;
pub mod value;
pub use realtime::{MAX_DEADLINE_SPIN_US, ProcessProfile, SchedulingClass, WaitStrategy};
pub use role::Role;

/// Most ticks a run may have (about 28 hours at T = 10 ms): the in-process loop keeps every row
/// in memory, and a longer run would overflow it.
pub const MAX_TICKS: u64 = 10_000_000;
/// Longest sampling interval T accepted, in seconds.
pub const MAX_PERIOD_S: f64 = 60.0;
/// Longest lockstep timeout accepted, in seconds.
pub const MAX_LOCKSTEP_TIMEOUT_S: f64 = 3600.0;
/// Largest covariance P the EKF may hold (64 MiB: a ≤ 2896 weights, e.g. hidden_f ≤ 412 with
/// hidden_g = 1). Larger networks are refused by the config instead of exhausting memory.
pub const MAX_COVARIANCE_BYTES: usize = 64 << 20;
/// Largest amplitude of the figure of eight, in metres (1000 km: every position, error and axis
/// of the figure stays a finite number).
pub const MAX_AMPLITUDE_M: f64 = 1e6;
/// Largest σ of the initial weights (the paper's is 0.01; sigmoids saturate long before this).
pub const MAX_INITIAL_WEIGHT_SIGMA: f64 = 1e3;
/// Largest scenario file read, in bytes (the shipped ones are under 4 KiB).
pub const MAX_SCENARIO_BYTES: u64 = 1 << 20;

/// The ticks of a run of `duration_s` at `period_s`, if that is a valid run length: finite, at
/// least one period and at most [`MAX_TICKS`] periods.
pub fn run_ticks(duration_s: f64, period_s: f64) -> Option<u64> {
    let ticks = (duration_s / period_s).round();
    (duration_s.is_finite() && duration_s >= period_s && ticks <= MAX_TICKS as f64)
        .then_some(ticks as u64)
}

/// One experiment: plant, reference, controller and how a run is judged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Seed of every random draw (plant noise, initial weights); `--seed` overrides it.
    pub seed: u64,
    pub timing: Timing,
    pub reference: ReferenceConfig,
    pub plant: PlantConfig,
    pub controller: ControllerConfig,
    pub evaluation: EvaluationConfig,
    /// How the process set keeps time (optional section; defaults below).
    #[serde(default)]
    pub realtime: RealtimeConfig,
    /// What the supervisor does when a process fails (optional section; defaults below).
    #[serde(default)]
    pub supervision: SupervisionConfig,
    /// Slots filled through ROS 2 (optional section; left out: none).
    #[serde(default, skip_serializing_if = "ros2::Ros2Config::is_empty")]
    pub ros2: ros2::Ros2Config,
}

/// What to do when a process of the set dies before the run is over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FailureAction {
    /// Start it again (up to `max_restarts` times), the run goes on.
    Restart,
    /// Stop the whole run.
    Stop,
    /// Bridge only: the run goes on without it.
    #[serde(rename = "let_go")]
    LetGo,
}

impl FailureAction {
    /// The name the scenario file uses.
    pub fn as_str(self) -> &'static str {
        match self {
            FailureAction::Restart => "restart",
            FailureAction::Stop => "stop",
            FailureAction::LetGo => "let_go",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FailurePolicy {
    pub action: FailureAction,
    #[serde(default)]
    pub max_restarts: u32,
    /// Controller slot only: the program (and its first arguments) started instead of the
    /// project's `controller`, e.g. `["../examples/python/run-controller.sh"]` (docs/protocol.md).
    /// [`Scenario::load`] resolves relative paths against the scenario file's folder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command: Option<Vec<String>>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisionConfig {
    /// The controller publishes its estimator state (weights, P) every this many ticks.
    pub checkpoint_every_ticks: u64,
    /// The controller resumes from the latest checkpoint when restarted.
    pub controller: FailurePolicy,
    /// The reference is stateless: a restarted one skips ahead to the current tick (default: stop).
    pub reference: FailurePolicy,
    /// The plant is the robot: it cannot be restarted, only `stop` is valid.
    pub plant: FailurePolicy,
    /// A restarted logger continues the run folder and records the ticks it missed.
    pub logger: FailurePolicy,
    /// The bridge of remote monitors (`supervisor --remote`): restarted, or let go; the run
    /// goes on either way unless this says `stop`.
    pub bridge: FailurePolicy,
    /// The mirror into ROS 2 (`supervisor --ros2`): restarted, or let go, as the bridge.
    pub mirror: FailurePolicy,
    /// A second controller on the same inputs, whose command the plant applies on a tick the
    /// controller's is late (`realtime.late_command = "standby"`). Left out: none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub standby: Option<StandbyConfig>,
}

/// `[supervision.standby]`: the standby controller, and what the supervisor does when it dies.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StandbyConfig {
    /// The law of the project's controller run as the standby (default: `controller.kind`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub law: Option<ControllerKind>,
    /// A program of your own as the standby, as in the controller slot (started with
    /// `--standby` added; docs/protocol.md). Relative paths are resolved as the slot's are.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command: Option<Vec<String>>,
    /// `restart` (default: it resumes from the controller's latest checkpoint), `let_go` (the
    /// run goes on without a standby) or `stop`. A restart policy spent lets it go.
    #[serde(default = "StandbyConfig::default_action")]
    pub action: FailureAction,
    #[serde(default = "StandbyConfig::default_max_restarts")]
    pub max_restarts: u32,
}

impl StandbyConfig {
    fn default_action() -> FailureAction {
        FailureAction::Restart
    }

    fn default_max_restarts() -> u32 {
        3
    }

    /// The law the standby runs when it is the project's controller.
    pub fn law_or(&self, controller: ControllerKind) -> ControllerKind {
        self.law.unwrap_or(controller)
    }
}

impl Default for SupervisionConfig {
    fn default() -> Self {
        let stop = FailurePolicy {
            action: FailureAction::Stop,
            max_restarts: 0,
            command: None,
        };
        SupervisionConfig {
            checkpoint_every_ticks: 10,
            controller: FailurePolicy {
                action: FailureAction::Restart,
                max_restarts: 3,
                command: None,
            },
            reference: stop.clone(),
            plant: stop,
            logger: FailurePolicy {
                action: FailureAction::Restart,
                max_restarts: 3,
                command: None,
            },
            bridge: FailurePolicy {
                action: FailureAction::Restart,
                max_restarts: 3,
                command: None,
            },
            mirror: FailurePolicy {
                action: FailureAction::Restart,
                max_restarts: 3,
                command: None,
            },
            standby: None,
        }
    }
}

impl SupervisionConfig {
    /// The policy for the process of `role` (`[supervision.<role>]`).
    pub fn policy(&self, role: Role) -> FailurePolicy {
        match role {
            Role::Controller => self.controller.clone(),
            Role::Reference => self.reference.clone(),
            Role::Plant => self.plant.clone(),
            Role::Bridge => self.bridge.clone(),
            Role::Mirror => self.mirror.clone(),
            Role::Logger => self.logger.clone(),
            Role::Standby => self.standby.as_ref().map_or(
                FailurePolicy {
                    action: FailureAction::LetGo,
                    max_restarts: 0,
                    command: None,
                },
                |standby| FailurePolicy {
                    action: standby.action,
                    max_restarts: standby.max_restarts,
                    command: standby.command.clone(),
                },
            ),
        }
    }
}

/// What the plant applies over a tick whose command missed its deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LateCommand {
    /// Brake to a stop at once.
    Brake,
    /// Hold the last command for `max_consecutive_misses` ticks, then brake.
    HoldThenBrake,
    /// The standby's command for the tick (`[supervision.standby]`); when it is late too, hold
    /// then brake.
    Standby,
}

impl LateCommand {
    /// The name the scenario file uses.
    pub fn as_str(self) -> &'static str {
        match self {
            LateCommand::Brake => "brake",
            LateCommand::HoldThenBrake => "hold-then-brake",
            LateCommand::Standby => "standby",
        }
    }
}

/// How the process set keeps time, and what a real-time run asks of the operating system (the
/// real-time profile: applied only in real-time runs, by the processes of the set).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeConfig {
    /// What the plant applies when a command is late (default: `standby` with a
    /// `[supervision.standby]`, else `hold-then-brake`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub late_command: Option<LateCommand>,
    /// Consecutive deadline misses the plant holds the last command for before braking (default 5).
    pub max_consecutive_misses: u32,
    /// Lockstep: how long the plant waits for a command before it gives the run up (default 5 s).
    pub lockstep_timeout_s: f64,
    /// Hold `/dev/cpu_dma_latency` at this many µs while the run goes (0: CPUs never enter a deep
    /// idle state). Left out: not touched.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cpu_dma_latency_us: Option<u32>,
    /// Lock every process's memory (mlockall), so no page fault ever stalls a tick.
    pub lock_memory: bool,
    /// The plant sleeps until this many µs before a deadline and spins the rest (0: sleeps to it).
    pub deadline_spin_us: u32,
    pub plant: ProcessProfile,
    pub controller: ProcessProfile,
    pub reference: ProcessProfile,
    pub logger: ProcessProfile,
    /// The bridge of remote monitors (only with `supervisor --remote`).
    pub bridge: ProcessProfile,
    /// The standby controller (only with `[supervision.standby]`).
    pub standby: ProcessProfile,
}

impl Default for RealtimeConfig {
    fn default() -> Self {
        RealtimeConfig {
            late_command: None,
            max_consecutive_misses: 5,
            lockstep_timeout_s: 5.0,
            cpu_dma_latency_us: None,
            lock_memory: false,
            deadline_spin_us: 0,
            plant: ProcessProfile::default(),
            controller: ProcessProfile::default(),
            reference: ProcessProfile::default(),
            logger: ProcessProfile::default(),
            bridge: ProcessProfile::default(),
            standby: ProcessProfile::default(),
        }
    }
}

impl RealtimeConfig {
    /// The profile of the process named `name` (none for a process without one).
    pub fn profile(&self, name: &str) -> Option<&ProcessProfile> {
        match name {
            "plant" => Some(&self.plant),
            "controller" => Some(&self.controller),
            "reference" => Some(&self.reference),
            "logger" => Some(&self.logger),
            "bridge" => Some(&self.bridge),
            "standby" => Some(&self.standby),
            _ => None,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Timing {
    /// Sampling interval T in seconds (the paper: 10 ms).
    pub period_s: f64,
    /// Length of the experiment in seconds (the paper: 25 s).
    pub duration_s: f64,
}

/// The figure-of-eight of eq (37): `x_r = ax cos(wx t)`, `y_r = ay sin(wy t)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceConfig {
    pub amplitude_x_m: f64,
    pub omega_x_rad_s: f64,
    pub amplitude_y_m: f64,
    pub omega_y_rad_s: f64,
    /// How many ticks ahead of the newest pose the reference process publishes the samples the
    /// loop will need (`neuroadaptive/reference_ahead`): a reference process stalled for fewer
    /// ticks than this costs the loop nothing. Not part of eq (37): `sim` has no processes.
    #[serde(default = "default_horizon_ticks")]
    pub horizon_ticks: u64,
}

/// `reference.horizon_ticks` by default: 2 s at the paper's T = 10 ms.
pub const DEFAULT_HORIZON_TICKS: u64 = 200;
/// The longest horizon: the subscribers' buffers hold it beside a lockstep logger's window.
pub const MAX_HORIZON_TICKS: u64 = 500;

fn default_horizon_ticks() -> u64 {
    DEFAULT_HORIZON_TICKS
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    /// Process noise ε ~ N(0, R) with `R = noise_variance · I3` (the paper: 1e-5), eq (7).
    pub noise_variance: f64,
    /// Abrupt model changes, in time order (the paper: T -> 1.5 T at 12.5 s).
    #[serde(default)]
    pub model_changes: Vec<ModelChange>,
}

/// From `at_s` on, the robot moves `period_scale` times as far per tick as commanded
/// ("replacing T by 1.5T in (7)"). Takes effect at the tick nearest to `at_s`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelChange {
    pub at_s: f64,
    pub period_scale: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ControllerKind {
    /// MLPs + EKF + certainty-equivalence law (the paper's controller).
    Adaptive,
    /// The same law with the true nominal functions (Corradini et al. 2003).
    Nominal,
}

impl ControllerKind {
    pub fn as_str(self) -> &'static str {
        match self {
            ControllerKind::Adaptive => "adaptive",
            ControllerKind::Nominal => "nominal",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    pub kind: ControllerKind,
    /// Closed-loop eigenvalues λ1, λ2, λ3 of eq (36), each strictly inside the unit circle.
    pub poles: [f64; 3],
    pub network: NetworkConfig,
    /// Which filter tunes the weights (default: the paper's EKF).
    #[serde(default)]
    pub estimator: EstimatorKind,
    pub ekf: EkfConfig,
    /// The unscented filter's tuning (used when `estimator = "ukf"`; optional, defaults below).
    #[serde(default)]
    pub ukf: UkfConfig,
    pub t_hat_guard: THatGuard,
    /// What the robot can do: each command component is saturated to ±its limit before it is
    /// sent, and the estimator learns from the saturated command (the one applied). Off by
    /// default (the paper has none); a real robot has them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limits: Option<CommandLimits>,
    /// After a gap (ticks the controller did not answer), how the law comes back onto the
    /// trajectory (not in the paper, whose loop has no gap; `crate::paper::re_entry`).
    #[serde(default)]
    pub re_entry: ReEntryConfig,
    /// After a gap, how the estimator learns from the ticks it missed before the next one
    /// (not in the paper either; `crate::paper::control::Controller::catch_up`).
    #[serde(default)]
    pub catch_up: CatchUpConfig,
}

/// `[controller.catch_up]`: a controller that answers again after a gap replays, once its
/// command is out, the newest `max_ticks` ticks it missed (pose, reference and the command the
/// plant applied), for as long as `budget` of a period after the pose allows (0 ticks: off).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CatchUpConfig {
    pub max_ticks: u32,
    /// The share of a period after the answered pose's stamp the replay may run until.
    pub budget: f64,
}

impl Default for CatchUpConfig {
    fn default() -> Self {
        CatchUpConfig {
            max_ticks: DEFAULT_CATCH_UP_TICKS,
            budget: DEFAULT_CATCH_UP_BUDGET,
        }
    }
}

/// `controller.catch_up.max_ticks` by default: a 2 s stall at T = 10 ms.
pub const DEFAULT_CATCH_UP_TICKS: u32 = 200;
/// The most ticks a catch-up replays (what a controller's buffers hold of its missed ticks).
pub const MAX_CATCH_UP_TICKS: u32 = 500;
/// `controller.catch_up.budget` by default: half a period, the other half left to the next pose.
pub const DEFAULT_CATCH_UP_BUDGET: f64 = 0.5;

/// `[controller.re_entry]`: after a gap the law's feedback acts on the error beyond what is
/// left of the lag the gap left, which falls linearly to 0 over `ramp_s` (0: off, the law
/// takes the whole lag back at the rate of its poles, as before).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReEntryConfig {
    pub ramp_s: f64,
}

impl Default for ReEntryConfig {
    fn default() -> Self {
        ReEntryConfig {
            ramp_s: DEFAULT_RE_ENTRY_RAMP_S,
        }
    }
}

/// `controller.re_entry.ramp_s` by default.
pub const DEFAULT_RE_ENTRY_RAMP_S: f64 = 2.0;
/// The longest re-entry ramp.
pub const MAX_RE_ENTRY_RAMP_S: f64 = 60.0;

/// `[controller.limits]`: |v| ≤ `v` [m/s] and |w| ≤ `w` [rad/s] for every command sent.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandLimits {
    pub v: f64,
    pub w: f64,
}

/// The weight estimator of the adaptive controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EstimatorKind {
    /// The paper's extended Kalman filter, eqs (28)-(32).
    #[default]
    Ekf,
    /// A square-root unscented Kalman filter (van der Merwe & Wan 2001), the paper's future work.
    Ukf,
}

impl EstimatorKind {
    pub fn as_str(self) -> &'static str {
        match self {
            EstimatorKind::Ekf => "ekf",
            EstimatorKind::Ukf => "ukf",
        }
    }
}

/// Square-root UKF for the weights: sigma-point spread and weights, P0, R and Q.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UkfConfig {
    /// α, spread of the 2a+1 sigma points (default 1e-3).
    pub alpha: f64,
    /// β, weight of the mean's second-order term in P_yy (default 2, optimal for a Gaussian).
    pub beta: f64,
    /// κ, secondary scaling (default 0).
    pub kappa: f64,
    /// `P0 = p0 · I_a` (default 5, the paper's EKF value).
    pub p0: f64,
    /// The filter's R (default 1e-5).
    pub measurement_noise_variance: f64,
    /// Q = process_noise · I on the weights between updates (default 0).
    pub process_noise: f64,
    /// The innovation is taken about the sigma-point mean (true, the textbook) or about the
    /// network's plain prediction that the control law acts on (false). Default true.
    pub innovation_about_sigma_mean: bool,
}

impl Default for UkfConfig {
    fn default() -> Self {
        UkfConfig {
            alpha: 1e-3,
            beta: 2.0,
            kappa: 0.0,
            p0: 5.0,
            measurement_noise_variance: 1e-5,
            process_noise: 0.0,
            innovation_about_sigma_mean: true,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkConfig {
    /// L_f, sigmoids of NN_f (the paper: 18).
    pub hidden_f: usize,
    /// L_G, sigmoids of NN_G (the paper: 1).
    pub hidden_g: usize,
    /// Initial weights ~ N(0, sigma²) (not given in the paper; docs/paper.md: 0.01).
    pub initial_weight_sigma: f64,
}

impl NetworkConfig {
    /// a, the number of estimated weights: 7 per sigmoid of NN_f, 9 per sigmoid of NN_G
    /// (eq 18; `paper::networks::ErrorModelNetworks::weight_count` computes the same, tested).
    pub fn weight_count(&self) -> usize {
        7 * self.hidden_f + 9 * self.hidden_g
    }

    /// Bytes of the EKF's covariance P (a × a f64).
    pub fn covariance_bytes(&self) -> usize {
        self.weight_count().pow(2) * std::mem::size_of::<f64>()
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EkfConfig {
    /// `P0 = p0 · I_a` (the paper: 5).
    pub p0: f64,
    /// The filter's measurement noise `R = measurement_noise_variance · I3` in eq (31).
    pub measurement_noise_variance: f64,
    /// Q = process_noise · I added to P between updates (default 0: the paper's z_{k+1} = z_k).
    #[serde(default)]
    pub process_noise: f64,
}

/// Clamp of the estimated input gains `T̂_v = −ĝ11`, `T̂_w = −ĝ32` to `[min_factor·T, max_factor·T]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct THatGuard {
    pub min_factor: f64,
    pub max_factor: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluationConfig {
    /// Errors are judged from this time on (the learning transient is excluded).
    pub bounded_after_s: f64,
    /// A run is bounded when |e1|, |e2| stay below this after `bounded_after_s`.
    pub bounded_limit_m: f64,
    /// A run has diverged (and stops) when |e1| or |e2| exceeds this.
    pub divergence_limit_m: f64,
}

/// A scenario file could not be used. Names the file, the field and the value.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigError {
    pub file: PathBuf,
    /// Dotted path of the field, e.g. `controller.poles[0]`; empty when the file itself is at fault.
    pub field: String,
    /// The offending value as written, when there is one.
    pub value: Option<String>,
    pub reason: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if !self.field.is_empty() {
            write!(f, ": field `{}`", self.field)?;
        }
        if let Some(value) = &self.value {
            write!(f, " = {value}")?;
        }
        write!(f, ": {}", self.reason)
    }
}

impl std::error::Error for ConfigError {}

impl Scenario {
    /// Reads and validates a scenario file. Relative paths in `supervision.controller.command`
    /// are made absolute against the file's folder, so a copy of the scenario elsewhere (the run
    /// folder's `scenario.toml`) still names the same program.
    pub fn load(path: &Path) -> Result<Scenario, ConfigError> {
        let text = read_bounded(path).map_err(|reason| ConfigError {
            file: path.to_path_buf(),
            field: String::new(),
            value: None,
            reason,
        })?;
        let mut scenario = Scenario::from_toml(&text, path)?;
        let folder = std::path::absolute(path)
            .ok()
            .and_then(|p| p.parent().map(Path::to_path_buf))
            .unwrap_or_default();
        let supervision = &mut scenario.supervision;
        let standby_command = supervision
            .standby
            .as_mut()
            .and_then(|s| s.command.as_mut());
        for command in [supervision.controller.command.as_mut(), standby_command]
            .into_iter()
            .flatten()
        {
            resolve_command(command, &folder);
        }
        Ok(scenario)
    }

    /// Parses and validates scenario text; `file` only names the source in errors.
    pub fn from_toml(text: &str, file: &Path) -> Result<Scenario, ConfigError> {
        let deserializer = toml::Deserializer::parse(text).map_err(|e| ConfigError {
            file: file.to_path_buf(),
            field: String::new(),
            value: None,
            reason: toml_reason(text, &e),
        })?;
        let scenario: Scenario = serde_path_to_error::deserialize(deserializer).map_err(|e| {
            field_error(file, e, |error| {
                (written_value(text, error), toml_reason(text, error))
            })
        })?;
        scenario.validated(file)
    }

    /// A scenario from a TOML value built in memory (a study's grid point: the file with its
    /// `--set`s applied), validated; errors name `file` and the field, but no line: the value
    /// was never text in that file.
    pub fn from_value(value: toml::Value, file: &Path) -> Result<Scenario, ConfigError> {
        let scenario: Scenario = serde_path_to_error::deserialize(value).map_err(|e| {
            field_error(file, e, |error| {
                let words = error.message().split_whitespace();
                (None, words.collect::<Vec<_>>().join(" "))
            })
        })?;
        scenario.validated(file)
    }

    fn validated(self, file: &Path) -> Result<Scenario, ConfigError> {
        self.validate().map_err(|v| ConfigError {
            file: file.to_path_buf(),
            field: v.field,
            value: Some(v.value),
            reason: v.reason,
        })?;
        Ok(self)
    }

    /// The text of `scenario.toml`: this scenario as run, with the seed actually used.
    pub fn resolved_text(&self, seed: u64) -> Result<String, toml::ser::Error> {
        let mut resolved = self.clone();
        resolved.seed = seed;
        toml::to_string(&resolved)
    }

    /// Number of ticks of the experiment: `round(duration / T)`.
    pub fn ticks(&self) -> u64 {
        (self.timing.duration_s / self.timing.period_s).round() as u64
    }

    /// What the plant applies over a tick whose command is late (`realtime.late_command`, or
    /// its default: the standby when there is one, else hold then brake).
    pub fn late_command(&self) -> LateCommand {
        self.realtime
            .late_command
            .unwrap_or(match self.supervision.standby {
                Some(_) => LateCommand::Standby,
                None => LateCommand::HoldThenBrake,
            })
    }

    /// Tick of the first model change, if any (the split of the before/after statistics).
    pub fn first_change_tick(&self) -> Option<u64> {
        self.plant
            .model_changes
            .first()
            .map(|c| seconds_to_tick(c.at_s, self.timing.period_s))
    }
}

/// Resolves a slot command against `folder`: the program when it is a path (contains a '/'; a
/// bare name is looked up on PATH), and the arguments that start with `./` or `../`.
pub fn resolve_command(command: &mut [String], folder: &Path) {
    for (index, word) in command.iter_mut().enumerate() {
        let relative_path = !word.starts_with('/')
            && if index == 0 {
                word.contains('/')
            } else {
                word.starts_with("./") || word.starts_with("../")
            };
        if relative_path {
            let joined = folder.join(&*word);
            *word = normalize(&joined).to_string_lossy().into_owned();
        }
    }
}

/// `a/b/../c` -> `a/c`, `a/./b` -> `a/b`, without touching the file system.
fn normalize(path: &Path) -> PathBuf {
    use std::path::Component;
    let mut out = PathBuf::new();
    for component in path.components() {
        match component {
            Component::CurDir => {}
            Component::ParentDir => {
                if !out.pop() {
                    out.push("..");
                }
            }
            other => out.push(other),
        }
    }
    out
}

/// The tick nearest to a time in seconds.
pub fn seconds_to_tick(seconds: f64, period_s: f64) -> u64 {
    (seconds / period_s).round() as u64
}

/// The file's text, if it is at most [`MAX_SCENARIO_BYTES`] long (read through a bound, so a
/// file that grows while it is read is caught too).
fn read_bounded(path: &Path) -> Result<String, String> {
    use std::io::Read;
    let file = std::fs::File::open(path).map_err(|e| format!("cannot read the file: {e}"))?;
    let mut text = String::new();
    file.take(MAX_SCENARIO_BYTES + 1)
        .read_to_string(&mut text)
        .map_err(|e| format!("cannot read the file: {e}"))?;
    if text.len() as u64 > MAX_SCENARIO_BYTES {
        return Err(format!(
            "the file is longer than the {} KiB a scenario may be",
            MAX_SCENARIO_BYTES >> 10
        ));
    }
    Ok(text)
}

/// The error of the field at `e`'s path (none: the file as a whole), with the value and the
/// reason `describe` gives for the parser's error.
fn field_error(
    file: &Path,
    e: serde_path_to_error::Error<toml::de::Error>,
    describe: impl FnOnce(&toml::de::Error) -> (Option<String>, String),
) -> ConfigError {
    let field = e.path().to_string();
    let (value, reason) = describe(&e.into_inner());
    ConfigError {
        file: file.to_path_buf(),
        field: if field == "." { String::new() } else { field },
        value,
        reason,
    }
}

/// The value a type error points at, as written, when the message does not show it already
/// (e.g. `kind = 7`: "wanted string or table"). None for errors about keys, and for long or
/// multi-line values.
fn written_value(text: &str, error: &toml::de::Error) -> Option<String> {
    let written = text.get(error.span()?)?.trim();
    let message = error.message();
    let about_a_key = ["unknown field", "missing field", "duplicate"]
        .iter()
        .any(|p| message.starts_with(p));
    let short = !written.is_empty() && written.len() <= 60 && !written.contains(['\n', '\r']);
    (!about_a_key && short && !message.contains(written)).then(|| written.to_string())
}

/// The parser's message on one line, with the line and column it points at.
fn toml_reason(text: &str, error: &toml::de::Error) -> String {
    let message = error
        .message()
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ");
    match error.span() {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
            // toml names no key in this one; the span is the key as written.
            let key = text
                .get(span.clone())
                .map(|k| k.trim().trim_matches(['[', ']', '"']).trim())
                .filter(|k| message == "duplicate key" && !k.is_empty() && !k.contains('\n'));
            match key {
                Some(key) => format!("duplicate key `{key}` (line {line}, column {column})"),
                None => format!("{message} (line {line}, column {column})"),
            }
        }
        None => message,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The text of `configs/<name>.toml`.
    fn shipped(name: &str) -> String {
        std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("configs/{name}.toml")),
        )
        .unwrap()
    }

    fn resolved(command: &[&str], folder: &str) -> Vec<String> {
        let mut command: Vec<String> = command.iter().map(|s| s.to_string()).collect();
        resolve_command(&mut command, Path::new(folder));
        command
    }

    #[test]
    fn a_duplicate_table_or_key_is_named() {
        let paper = include_str!("../configs/paper.toml");
        let file = Path::new("dup.toml");
        let table = Scenario::from_toml(&format!("{paper}\n[supervision]\n"), file).unwrap_err();
        let line = paper.lines().count() + 2;
        assert!(
            table.to_string().contains(&format!(
                "duplicate key `supervision` (line {line}, column 2)"
            )),
            "{table}"
        );
        let key = Scenario::from_toml(&paper.replace("seed = 0", "seed = 0\nseed = 1"), file)
            .unwrap_err();
        assert!(key.to_string().contains("duplicate key `seed`"), "{key}");
    }

    #[test]
    fn slot_commands_resolve_against_the_scenario_folder() {
        assert_eq!(
            resolved(&["../examples/run.sh", "--fast"], "/repo/configs"),
            ["/repo/examples/run.sh", "--fast"]
        );
        assert_eq!(
            resolved(
                &["python3", "./ctl.py", "../x/y.toml", "plain", "/abs"],
                "/c"
            ),
            ["python3", "/c/ctl.py", "/x/y.toml", "plain", "/abs"],
            "a bare program is looked up on PATH; only ./ and ../ arguments are paths"
        );
        assert_eq!(resolved(&["bin/ctl"], "/c"), ["/c/bin/ctl"]);
        assert_eq!(resolved(&["/opt/ctl"], "/c"), ["/opt/ctl"]);
    }

    #[test]
    fn loading_makes_the_command_absolute_and_the_copy_keeps_it() {
        let dir = tempfile::tempdir().unwrap();
        let nominal = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/nominal-python.toml"),
        )
        .unwrap();
        let file = dir.path().join("mine.toml");
        std::fs::write(&file, &nominal).unwrap();
        let scenario = Scenario::load(&file).unwrap();
        let command = scenario.supervision.controller.command.clone().unwrap();
        let expected = dir
            .path()
            .parent()
            .unwrap()
            .join("examples/python/run-controller.sh");
        assert_eq!(
            Path::new(&command[0]),
            expected,
            "against the file's folder, normalised"
        );
        // The resolved copy (the run folder's scenario.toml) loads to the same command.
        let copy = dir.path().join("sub/scenario.toml");
        std::fs::create_dir_all(copy.parent().unwrap()).unwrap();
        std::fs::write(&copy, scenario.resolved_text(0).unwrap()).unwrap();
        let again = Scenario::load(&copy).unwrap();
        assert_eq!(again.supervision.controller.command, Some(command));
    }

    #[test]
    fn only_the_bridge_may_be_let_go() {
        let paper = shipped("paper");
        let default = "bridge = { action = \"restart\", max_restarts = 3 }";
        assert!(paper.contains(default));
        let let_go = paper.replace(default, "bridge = { action = \"let_go\" }");
        let scenario = Scenario::from_toml(&let_go, Path::new("x.toml")).unwrap();
        assert_eq!(scenario.supervision.bridge.action, FailureAction::LetGo);
        assert_eq!(
            scenario.supervision.policy(Role::Bridge).action,
            FailureAction::LetGo
        );
        let bad = paper.replace(
            "logger = { action = \"restart\", max_restarts = 3 }",
            "logger = { action = \"let_go\" }",
        );
        let error = Scenario::from_toml(&bad, Path::new("x.toml")).unwrap_err();
        assert_eq!(error.field, "supervision.logger.action", "{error}");
        assert!(error.to_string().contains("only the bridge"), "{error}");
        // The bridge's profile is checked like the others'.
        let profile = paper.replace("nice = 10 }", "nice = 40 }");
        let error = Scenario::from_toml(&profile, Path::new("x.toml")).unwrap_err();
        assert_eq!(error.field, "realtime.bridge.nice", "{error}");
    }

    #[test]
    fn only_the_controller_slot_takes_a_command() {
        let nominal = shipped("nominal");
        let bad = nominal.replace(
            "logger = { action = \"restart\", max_restarts = 3 }",
            "logger = { action = \"restart\", max_restarts = 3, command = [\"mine\"] }",
        );
        let error = Scenario::from_toml(&bad, Path::new("x.toml")).unwrap_err();
        assert_eq!(error.field, "supervision.logger.command", "{error}");
        let empty = nominal.replace(
            "controller = { action = \"restart\", max_restarts = 3 }",
            "controller = { action = \"restart\", max_restarts = 3, command = [] }",
        );
        let error = Scenario::from_toml(&empty, Path::new("x.toml")).unwrap_err();
        assert_eq!(error.field, "supervision.controller.command", "{error}");
        assert!(
            error.to_string().contains("must start with a program"),
            "{error}"
        );
    }

    #[test]
    fn wait_strategies_are_checked_field_by_field() {
        let paper = shipped("paper");
        let controller = "controller = { nice = -20, timer_slack_ns = 1 }";
        assert!(paper.contains(controller));
        let with =
            |profile: &str| paper.replace(controller, &format!("controller = {{ {profile} }}"));
        let spin = Scenario::from_toml(
            &with("wait = \"spin\", spin_window_us = 200"),
            Path::new("x.toml"),
        )
        .unwrap();
        assert_eq!(
            spin.realtime.controller.spin_window(),
            Some(std::time::Duration::from_micros(200))
        );
        assert_eq!(spin.realtime.plant.spin_window(), None);
        for (profile, field, reason) in [
            (
                "wait = \"spin\"",
                "realtime.controller.wait",
                "spin_window_us",
            ),
            (
                "spin_window_us = 200",
                "realtime.controller.spin_window_us",
                "goes with",
            ),
            (
                "wait = \"spin\", spin_window_us = 0",
                "realtime.controller.spin_window_us",
                "from 1",
            ),
            (
                "wait = \"spin\", spin_window_us = 5000",
                "realtime.controller.spin_window_us",
                "half",
            ),
            ("wait = \"poll\"", "realtime.controller.wait", ""),
        ] {
            let error = Scenario::from_toml(&with(profile), Path::new("x.toml")).unwrap_err();
            assert_eq!(error.field, field, "{profile}: {error}");
            assert!(error.to_string().contains(reason), "{profile}: {error}");
        }
        // Only the two processes on the loop's critical path wait on it.
        let logger = paper.replace(
            "bridge = { scheduler = \"batch\", nice = 10 }",
            "bridge = { wait = \"spin\", spin_window_us = 100 }",
        );
        let error = Scenario::from_toml(&logger, Path::new("x.toml")).unwrap_err();
        assert_eq!(error.field, "realtime.bridge.wait", "{error}");
    }
}
