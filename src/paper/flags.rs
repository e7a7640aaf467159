//! The `flags` column of `trace.csv`: a bit set, one bit per condition of the tick.
//! Bits are only ever added, never renumbered (scripts rely on them).

/// A model change is in force for this tick's interval [k, k+1) (plant).
pub const MODEL_CHANGED: u32 = 1 << 0;
/// T̂_v = −ĝ11 was outside the guard and clamped (adaptive controller).
pub const T_HAT_V_CLAMPED: u32 = 1 << 1;
/// T̂_w = −ĝ32 was outside the guard and clamped (adaptive controller).
pub const T_HAT_W_CLAMPED: u32 = 1 << 2;
/// The EKF skipped this tick's update: the innovation was not finite.
pub const EKF_SKIPPED: u32 = 1 << 3;
/// The EKF's covariance was reset to P0 (S not positive definite or a non-finite step).
pub const EKF_RESET: u32 = 1 << 4;
/// |e1| or |e2| exceeded the divergence limit on this tick; the run stops here.
pub const DIVERGED: u32 = 1 << 5;
/// The controller rejected this tick's input (non-finite pose or reference) and held its command.
pub const INPUT_REJECTED: u32 = 1 << 6;

/// The command for the previous interval missed its deadline: the plant held an older one (plant).
pub const COMMAND_HELD: u32 = 1 << 7;
/// The plant braked to a stop over the previous interval after too many consecutive misses (plant).
pub const BRAKING: u32 = 1 << 8;
/// This tick's command missed its deadline: `v`, `w` of this row are what the plant applied over
/// [k, k+1) instead (the held command, or the braking step) (plant).
pub const COMMAND_LATE: u32 = 1 << 9;
/// The controller did not answer this tick (no status): `e` is computed from the row's pose and
/// reference (eq 2), the estimator's columns are NaN (logger).
pub const CONTROLLER_SILENT: u32 = 1 << 10;
/// The estimator did not learn on this tick: the pair it would learn from was not the previous
/// tick k−1 with the command the plant applied over [k−1, k) (a gap: ticks not answered, a
/// restart, a rejected input, a command late, held or replaced by braking) (controller).
pub const LEARNING_SKIPPED: u32 = 1 << 11;
/// The command was saturated to `controller.limits` (controller).
pub const COMMAND_LIMITED: u32 = 1 << 12;
/// This tick's command missed its deadline and the standby controller's command for the tick
/// was applied instead: `v`, `w` of this row are the standby's (plant, with `COMMAND_LATE`). On
/// the wire the next pose carries it too, for the interval before it (as `COMMAND_HELD`).
pub const STANDBY_COMMAND: u32 = 1 << 13;
/// The reference sample of this tick never reached the logger (the reference process was late
/// and skipped it, or it was sent while the logger could not receive it): the row's reference
/// columns are the trajectory's own sample for the tick, computed by the logger from the
/// scenario (eq 37, the same numbers the reference process computes), and `e` follows from it
/// when the controller did not answer (logger).
pub const REFERENCE_NOT_RECEIVED: u32 = 1 << 14;
/// The robot's newest odometry was older than `ros2.robot.odometry_timeout_s` at this tick (a
/// ROS 2 robot as the plant): the pose is the last one it had and is not trusted. The
/// controller does not answer it; the plant applies its rule for a missing command over
/// [k, k+1) (hold, then brake), without counting a deadline miss (plant).
pub const ODOMETRY_STALE: u32 = 1 << 15;
/// The controller answered after a gap (ticks it did not answer) and its law's feedback acts
/// on the error beyond what is left of the lag the gap left, which it takes back over
/// `controller.re_entry.ramp_s` (controller; [`crate::paper::re_entry`]).
pub const RE_ENTERING: u32 = 1 << 16;
/// The controller answered after a gap and then, its command sent, learnt from the ticks it
/// had missed (their poses with the commands the plant applied), so that the next tick's
/// weights are not as old as the gap (controller status; `controller.catch_up`).
pub const CAUGHT_UP: u32 = 1 << 17;

/// Every flag with its name, in bit order (for documentation and decoding).
pub const ALL: [(u32, &str); 18] = [
    (MODEL_CHANGED, "model_changed"),
    (T_HAT_V_CLAMPED, "t_hat_v_clamped"),
    (T_HAT_W_CLAMPED, "t_hat_w_clamped"),
    (EKF_SKIPPED, "ekf_skipped"),
    (EKF_RESET, "ekf_reset"),
    (DIVERGED, "diverged"),
    (INPUT_REJECTED, "input_rejected"),
    (COMMAND_HELD, "command_held"),
    (BRAKING, "braking"),
    (COMMAND_LATE, "command_late"),
    (CONTROLLER_SILENT, "controller_silent"),
    (LEARNING_SKIPPED, "learning_skipped"),
    (COMMAND_LIMITED, "command_limited"),
    (STANDBY_COMMAND, "standby_command"),
    (REFERENCE_NOT_RECEIVED, "reference_not_received"),
    (ODOMETRY_STALE, "odometry_stale"),
    (RE_ENTERING, "re_entering"),
    (CAUGHT_UP, "caught_up"),
];
