//! What the supervisor decides, as pure functions of what it has seen: no process, clock or
//! transport here, so every rule is unit-tested.

use std::time::Duration;

use crate::config::{FailureAction, FailurePolicy, Role};

/// After the plant is done, how long the logger may take to write the run folder.
pub const LOGGER_GRACE: Duration = Duration::from_secs(10);

/// How a supervised run ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Ending {
    Completed,
    Interrupted,
    ChildFailed(String),
}

/// What to do about a child that has exited.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum OnExit {
    /// An expected exit: the plant's own success, or anyone's after the announced end of the run.
    Expected,
    /// Start it again; `resume` asks it to continue the run (controller: checkpoint, logger: folder).
    Restart { resume: bool },
    /// The run must stop.
    Stop,
    /// The run goes on without it (the bridge of remote monitors or the standby, by its policy
    /// or once its restarts are spent: neither is worth the run).
    LetGo,
}

/// What the supervisor knows about the run's end when a child has exited.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunProgress {
    /// The plant has exited successfully (it is the one that ends a run).
    pub plant_succeeded: bool,
    /// The plant has announced a final run state (finished, diverged, interrupted, failed).
    pub final_state_seen: bool,
}

/// Decides about the child of `role` that exited (`success`: with status 0), having been restarted
/// `restarts` times already under `policy`.
pub fn on_exit(
    role: Role,
    success: bool,
    progress: RunProgress,
    policy: FailurePolicy,
    restarts: u32,
) -> OnExit {
    // Once the plant has announced the end, the others end by themselves when they see it
    // (possibly before the plant itself has been reaped).
    let run_over = progress.plant_succeeded || progress.final_state_seen;
    if success && (role == Role::Plant || run_over) {
        return OnExit::Expected;
    }
    let spent = restarts >= policy.max_restarts;
    match policy.action {
        FailureAction::Restart if !spent => OnExit::Restart {
            resume: matches!(role, Role::Controller | Role::Standby | Role::Logger),
        },
        FailureAction::Restart | FailureAction::LetGo
            if matches!(role, Role::Bridge | Role::Mirror | Role::Standby) =>
        {
            OnExit::LetGo
        }
        _ => OnExit::Stop,
    }
}

/// Once the plant is done: the run has completed when the logger has exited; the logger failed
/// when it has taken longer than [`LOGGER_GRACE`]; otherwise keep waiting (`None`).
pub fn after_plant_done(logger_exited: bool, since_plant_done: Duration) -> Option<Ending> {
    if logger_exited {
        Some(Ending::Completed)
    } else if since_plant_done > LOGGER_GRACE {
        Some(Ending::ChildFailed(
            "logger did not finish the run folder in time".into(),
        ))
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const RUNNING: RunProgress = RunProgress {
        plant_succeeded: false,
        final_state_seen: false,
    };
    const RESTART_3: FailurePolicy = FailurePolicy {
        action: FailureAction::Restart,
        max_restarts: 3,
        command: None,
    };
    const STOP: FailurePolicy = FailurePolicy {
        action: FailureAction::Stop,
        max_restarts: 0,
        command: None,
    };

    /// Each case: (role, exited successfully, progress, policy, restarts so far) and the answer.
    type Case = (Role, bool, RunProgress, FailurePolicy, u32, OnExit);

    fn assert_answers(cases: &[Case]) {
        for (role, success, progress, policy, restarts, answer) in cases {
            assert_eq!(
                on_exit(*role, *success, *progress, policy.clone(), *restarts),
                *answer,
                "{role} exited (success: {success}) at {progress:?} after {restarts} restarts"
            );
        }
    }

    const RESUME: OnExit = OnExit::Restart { resume: true };
    const FRESH: OnExit = OnExit::Restart { resume: false };
    const OVER: RunProgress = RunProgress {
        plant_succeeded: false,
        final_state_seen: true,
    };

    #[test]
    fn a_failed_controller_or_logger_is_restarted_with_resume() {
        assert_answers(&[
            (Role::Controller, false, RUNNING, RESTART_3, 0, RESUME),
            (Role::Logger, false, RUNNING, RESTART_3, 0, RESUME),
        ]);
    }

    #[test]
    fn a_failed_standby_resumes_then_is_let_go() {
        assert_answers(&[
            (Role::Standby, false, RUNNING, RESTART_3, 0, RESUME),
            (Role::Standby, false, RUNNING, RESTART_3, 3, OnExit::LetGo),
            (Role::Standby, false, RUNNING, STOP, 0, OnExit::Stop),
        ]);
    }

    #[test]
    fn a_restarted_reference_starts_fresh() {
        assert_answers(&[(Role::Reference, false, RUNNING, RESTART_3, 2, FRESH)]);
    }

    #[test]
    fn restarts_stop_at_the_policy_limit() {
        assert_answers(&[(Role::Controller, false, RUNNING, RESTART_3, 3, OnExit::Stop)]);
    }

    #[test]
    fn a_stop_policy_stops_the_run() {
        assert_answers(&[
            (Role::Plant, false, RUNNING, STOP, 0, OnExit::Stop),
            (Role::Reference, false, RUNNING, STOP, 0, OnExit::Stop),
        ]);
    }

    #[test]
    fn a_failed_bridge_or_mirror_is_restarted_then_let_go() {
        let let_go = FailurePolicy {
            action: FailureAction::LetGo,
            ..STOP
        };
        for role in [Role::Bridge, Role::Mirror] {
            assert_answers(&[
                (role, false, RUNNING, RESTART_3, 0, FRESH),
                (role, false, RUNNING, RESTART_3, 3, OnExit::LetGo),
                (role, false, RUNNING, let_go.clone(), 0, OnExit::LetGo),
                // Asked for: a run that must be watched stops with its bridge (or mirror).
                (role, false, RUNNING, STOP, 0, OnExit::Stop),
                // Its own exit after the run's end is the normal one.
                (role, true, OVER, RESTART_3, 0, OnExit::Expected),
            ]);
        }
    }

    #[test]
    fn a_clean_exit_before_the_end_is_a_failure() {
        // A controller that exits 0 while the run goes on has still left the loop without a command.
        assert_answers(&[
            (Role::Controller, true, RUNNING, RESTART_3, 0, RESUME),
            (Role::Reference, true, RUNNING, STOP, 0, OnExit::Stop),
        ]);
    }

    #[test]
    fn clean_exits_after_the_announced_end_are_expected() {
        let announced = OVER;
        let plant_done = RunProgress {
            plant_succeeded: true,
            final_state_seen: false,
        };
        for progress in [announced, plant_done] {
            for role in [Role::Controller, Role::Reference, Role::Logger] {
                assert_eq!(on_exit(role, true, progress, STOP, 0), OnExit::Expected);
            }
        }
        assert_eq!(
            on_exit(Role::Plant, true, RUNNING, STOP, 0),
            OnExit::Expected
        );
    }

    #[test]
    fn a_crash_after_the_end_is_still_a_failure() {
        let over = RunProgress {
            plant_succeeded: true,
            final_state_seen: true,
        };
        assert_eq!(on_exit(Role::Reference, false, over, STOP, 0), OnExit::Stop);
    }

    #[test]
    fn the_run_completes_when_the_logger_has_written_the_folder() {
        assert_eq!(
            after_plant_done(true, Duration::from_secs(30)),
            Some(Ending::Completed)
        );
        assert_eq!(after_plant_done(false, Duration::from_secs(1)), None);
        assert!(matches!(
            after_plant_done(false, LOGGER_GRACE + Duration::from_millis(1)),
            Some(Ending::ChildFailed(m)) if m.contains("logger")
        ));
    }
}
