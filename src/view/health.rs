//! What the monitor makes of a run from the samples' silence and the run's nodes, and the
//! messages it ends with.

use std::time::Duration;

use crate::wire::samples::{RunPhase, RunState};

/// Name of every monitor's node (monitors do not count as a run being there).
pub const NODE_NAME: &str = "monitor";
/// Name of the node whose presence means the run is going.
const PLANT_NODE: &str = "plant";
/// No sample for this long: time to look whether the run is still there.
pub const SILENCE_LIMIT: Duration = Duration::from_secs(2);
/// How long a run whose processes are still starting may stay silent (the supervisor's own
/// limit for a child to become ready).
pub const STARTUP_LIMIT: Duration = Duration::from_secs(20);
/// Which processes of a run are alive, from their node names (monitors left out).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Presence {
    /// No process of the run (monitors aside).
    Absent,
    /// Some of the run's processes, but no plant (starting up, or ending).
    WithoutPlant,
    PlantAlive,
}

impl Presence {
    pub fn of<'a>(node_names: impl IntoIterator<Item = &'a str>) -> Self {
        let mut presence = Presence::Absent;
        for name in node_names {
            if name == PLANT_NODE {
                return Presence::PlantAlive;
            }
            if name != NODE_NAME {
                presence = Presence::WithoutPlant;
            }
        }
        presence
    }
}

/// What the monitor makes of the run right now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Health {
    /// Samples are arriving.
    Live,
    /// Nothing received yet while the run's processes start.
    Starting,
    /// No sample for this long although the plant is alive.
    Stalled(Duration),
    /// Samples stopped this long ago and the plant is gone without a final state.
    Vanished(Duration),
    /// There is no run of this name.
    NoRun,
    /// Remote: the run's bridge has not been reached yet, for this long.
    Connecting(Duration),
    /// Remote: the link to the run's bridge went this long ago (the monitor waits for it).
    LinkLost(Duration),
}

impl Health {
    /// Whether the monitor has nothing left to watch (and fails).
    pub fn is_fatal(&self) -> bool {
        matches!(self, Health::Vanished(_) | Health::NoRun)
    }

    pub fn describe(&self) -> String {
        match self {
            Health::Live => "live".into(),
            Health::Starting => "starting: waiting for the first samples".into(),
            Health::Stalled(silent) => format!(
                "stalled: no sample for {:.1} s (the plant is alive)",
                silent.as_secs_f64()
            ),
            Health::Vanished(silent) => {
                format!("gone: no sample for {:.1} s", silent.as_secs_f64())
            }
            Health::NoRun => "no such run".into(),
            Health::Connecting(waited) => format!(
                "connecting: the run's bridge not reached yet ({:.1} s)",
                waited.as_secs_f64()
            ),
            Health::LinkLost(since) => format!(
                "link lost {:.1} s ago: waiting for the run's bridge to come back",
                since.as_secs_f64()
            ),
        }
    }
}

/// Judges the run from how long no sample came and whether one ever did. `presence` (a look at
/// the run's nodes) is only taken once the silence reaches [`SILENCE_LIMIT`].
pub fn judge<E>(
    silent: Duration,
    received_any: bool,
    presence: impl FnOnce() -> Result<Presence, E>,
) -> Result<Health, E> {
    if silent < SILENCE_LIMIT {
        return Ok(if received_any {
            Health::Live
        } else {
            Health::Starting
        });
    }
    Ok(match (presence()?, received_any) {
        (Presence::PlantAlive, _) => Health::Stalled(silent),
        (Presence::WithoutPlant, false) if silent < STARTUP_LIMIT => Health::Starting,
        (_, false) => Health::NoRun,
        (_, true) => Health::Vanished(silent),
    })
}

/// Why a monitor finds nothing to attach to.
/// A monitor of `run`, which is not going: `going` names the runs that are.
pub fn no_run_message(run: &str, going: &[String]) -> String {
    let start = format!("start one with: supervisor --run {run}");
    match going {
        [] => format!("no run named `{run}` is running, nor any other ({start})"),
        _ => {
            let names: Vec<String> = going.iter().map(|name| format!("`{name}`")).collect();
            format!(
                "no run named `{run}` is running; running now: {} ({start}, or watch one of those with --run)",
                names.join(", ")
            )
        }
    }
}

/// Why a monitor gives up on a run whose samples stopped without a final state.
pub fn vanished_message(run: &str, silent: Duration, last_tick: Option<u64>) -> String {
    let at = last_tick.map_or(String::new(), |tick| format!(" after tick {tick}"));
    format!(
        "run `{run}` stopped without a final state{at}: no sample for {:.1} s and no plant alive (were its processes killed?)",
        silent.as_secs_f64()
    )
}

/// How the monitor announces the end of a run (any state but running).
pub fn ending_message(run: &str, state: &RunState) -> String {
    let how = match state.phase() {
        Some(RunPhase::Finished) => "finished",
        Some(RunPhase::Diverged) => "diverged",
        Some(RunPhase::Interrupted) => "was interrupted",
        Some(RunPhase::Failed) => "failed (the plant got no command in time)",
        Some(RunPhase::Running) | None => "ended",
    };
    // Ticks counted as the supervisor's end line counts them: the last tick is k = n - 1.
    format!(
        "run `{run}` {how} after {} of {} ticks; {} deadline miss(es)",
        state.last_tick + 1,
        state.ticks_planned,
        state.deadline_misses
    )
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    /// A run state of a 400-tick run (shared with the state's tests).
    pub(in crate::view) fn state(state: u32, last_tick: u64, misses: u64) -> RunState {
        RunState {
            last_tick,
            ticks_planned: 400,
            deadline_misses: misses,
            state,
            ..RunState::default()
        }
    }

    #[test]
    fn monitors_alone_are_no_run() {
        assert_eq!(Presence::of([]), Presence::Absent);
        assert_eq!(Presence::of(["monitor", "monitor"]), Presence::Absent);
        assert_eq!(
            Presence::of(["monitor", "supervisor", "logger"]),
            Presence::WithoutPlant
        );
        assert_eq!(
            Presence::of(["supervisor", "plant", "monitor"]),
            Presence::PlantAlive
        );
    }

    #[test]
    fn silence_is_judged_by_who_is_alive() {
        let short = Duration::from_millis(500);
        let long = Duration::from_secs(3);
        let never =
            || -> Result<Presence, ()> { panic!("no look at the nodes while samples come") };
        assert_eq!(judge(short, true, never), Ok(Health::Live));
        assert_eq!(judge(short, false, never), Ok(Health::Starting));
        let with = |p: Presence| move || Ok::<_, ()>(p);
        assert_eq!(
            judge(long, true, with(Presence::PlantAlive)),
            Ok(Health::Stalled(long))
        );
        assert_eq!(
            judge(long, true, with(Presence::WithoutPlant)),
            Ok(Health::Vanished(long))
        );
        assert_eq!(
            judge(long, true, with(Presence::Absent)),
            Ok(Health::Vanished(long))
        );
        assert_eq!(
            judge(long, false, with(Presence::WithoutPlant)),
            Ok(Health::Starting)
        );
        assert_eq!(
            judge(STARTUP_LIMIT, false, with(Presence::WithoutPlant)),
            Ok(Health::NoRun)
        );
        assert_eq!(
            judge(long, false, with(Presence::Absent)),
            Ok(Health::NoRun)
        );
        assert!(Health::NoRun.is_fatal() && Health::Vanished(long).is_fatal());
        assert!(!Health::Stalled(long).is_fatal() && !Health::Starting.is_fatal());
        assert!(!Health::LinkLost(long).is_fatal() && !Health::Connecting(long).is_fatal());
        assert!(
            Health::LinkLost(long)
                .describe()
                .starts_with("link lost 3.0 s ago")
        );
        assert_eq!(judge(long, true, || Err("io")), Err("io"));
    }

    #[test]
    fn ending_messages_name_the_state_and_tick() {
        let cases = [
            (
                RunPhase::Finished.code(),
                "run `r` finished after 400 of 400 ticks; 3 deadline miss(es)",
            ),
            (
                RunPhase::Diverged.code(),
                "run `r` diverged after 400 of 400 ticks; 3 deadline miss(es)",
            ),
            (
                RunPhase::Interrupted.code(),
                "run `r` was interrupted after 400 of 400 ticks",
            ),
            (
                RunPhase::Failed.code(),
                "run `r` failed (the plant got no command in time) after 400 of 400 ticks",
            ),
            (99, "run `r` ended after 400 of 400 ticks"),
        ];
        for (code, expected) in cases {
            let message = ending_message("r", &state(code, 399, 3));
            assert!(message.starts_with(expected), "{message}");
        }
        assert_eq!(
            no_run_message("x1", &[]),
            "no run named `x1` is running, nor any other (start one with: supervisor --run x1)"
        );
        assert_eq!(
            no_run_message("x1", &["lab".into(), "main".into()]),
            "no run named `x1` is running; running now: `lab`, `main` (start one with: \
             supervisor --run x1, or watch one of those with --run)"
        );
        let gone = vanished_message("x1", Duration::from_millis(2500), Some(42));
        assert!(
            gone.contains("after tick 42") && gone.contains("2.5 s"),
            "{gone}"
        );
    }
}
