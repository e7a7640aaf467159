//! The third driver of the controller's node: a real-time run replayed from its run folder. The
//! node gets exactly the inputs the run's controller answered (from `run.mcap`, in tick order,
//! skipping the ticks it never answered), and every command and status it computes must equal
//! the one the run logged, bit for bit. A restart of the controller (summary.json's `restarts`)
//! starts a fresh node from the checkpoint the supervisor handed over, which the run folder
//! keeps (`checkpoint-<tick>.json`). What tells a user that a real-time run computed what it
//! should, late ticks and restarts included.
//!
//! A tick the controller answered whose inputs the log lacks (its pose or reference, or the
//! command applied before it when the controller learned from that) cannot be computed, and
//! the controller's state after it is unknown: that instance's ticks from there on are named as
//! not checked, and the replay goes on from the next restart's checkpoint, if there is one.
//! A tick the controller answered after catching up (its status's `caught_up_ticks`) is given
//! the log's inputs of the ticks it missed first, and learns from as many as the run's did.
//!
//! Compared: the command's v, w and flags; the status's e, v, w, mean diag(P), weight extremes,
//! tracked weights, T̂/T, flags and `caught_up_ticks`. Not compared: stamps and durations (the run's clock), and
//! `rejected_inputs` (inputs the run's controller refused never reach the replay).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::config::{Role, Scenario};
use crate::node::controller::{ControllerNode, Mode, RestoreError};
use crate::paper::flags;
use crate::run::mcap_read::{LogReadError, read_run_logs};
use crate::run::run_folder::{self, CheckpointFileError, SCENARIO_FILE, SUMMARY_FILE};
use crate::wire::samples::{Applied, Command, Pose, Reference, Status};

/// The first place where the replay computed something else than the run.
#[derive(Debug, Clone, PartialEq)]
pub struct Difference {
    pub tick: u64,
    /// `command` or `status`.
    pub sample: &'static str,
    pub field: &'static str,
    pub logged: f64,
    pub replayed: f64,
}

impl std::fmt::Display for Difference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "tick {}: {}.{} was {:?} in the run, {:?} replayed",
            self.tick, self.sample, self.field, self.logged, self.replayed
        )
    }
}

/// What a replay found.
#[derive(Debug, Clone, PartialEq)]
pub struct Replayed {
    /// Ticks the run's controller answered, all replayed up to the first difference.
    pub answered: u64,
    pub replayed: u64,
    /// Controller instances: 1 + its restarts.
    pub instances: usize,
    /// Commands the log did not have (sent, but lost with a killed logger): their statuses
    /// were still compared.
    pub commands_not_logged: u64,
    pub first_difference: Option<Difference>,
    /// Logs that end early (a logger killed while writing).
    pub cut_short: Vec<PathBuf>,
    /// Answered ticks that could not be checked, for want of an input.
    pub unchecked: Vec<Unchecked>,
}

/// Answered ticks the replay could not check: from `first` (whose input `missing` the log lacks)
/// to `last`, the end of that controller instance.
#[derive(Debug, Clone, PartialEq)]
pub struct Unchecked {
    pub first: u64,
    pub last: u64,
    /// How many answered ticks that is.
    pub ticks: u64,
    /// The input of `first` that the log lacks.
    pub missing: &'static str,
}

impl std::fmt::Display for Unchecked {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} answered ticks {}-{} not checked: the log has no {} of tick {}",
            self.ticks, self.first, self.last, self.missing, self.first
        )
    }
}

/// Why a folder could not be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Log(#[from] LogReadError),
    /// summary.json missing or unreadable.
    #[error("{path}: {reason}", path = .0.display(), reason = .1)]
    Folder(PathBuf, String),
    /// scenario.toml unreadable or invalid (the error names the file).
    #[error(transparent)]
    Scenario(#[from] crate::config::ConfigError),
    /// Neither scenario.toml nor summary.json: no run wrote this folder.
    #[error(
        "{}: not a run folder (it has no {SCENARIO_FILE} and no {SUMMARY_FILE}); replay takes the folder a supervisor's run wrote",
        .0.display()
    )]
    NotARunFolder(PathBuf),
    /// The run's controller was another program (`supervision.controller.command`).
    #[error(
        "the run's controller was `{0}` (supervision.controller.command), not the project's: nothing to replay it with"
    )]
    NotTheProjectsController(String),
    /// A sim folder: its loop is sim's own, there is no process to check.
    #[error(
        "{}: a folder of `sim`, whose loop is sim's own; replay checks a process-set run's controller",
        .0.display()
    )]
    NotAProcessSetRun(PathBuf),
    /// The log's pose and reference of an answered tick do not make a pair the controller takes.
    #[error(
        "the controller answered tick {tick}, but its logged pose and reference are no pair it takes"
    )]
    Unpaired { tick: u64 },
    #[error(transparent)]
    Checkpoint(#[from] CheckpointFileError),
    #[error(transparent)]
    Restore(#[from] RestoreError),
}

/// A restart of the run (summary.json's `restarts`); for the controller: the instance that
/// starts after `after_tick`, from the checkpoint of `checkpoint_tick` (none: the initial weights).
#[derive(Debug, Clone, serde::Deserialize)]
struct Restart {
    process: String,
    after_tick: Option<u64>,
    checkpoint_tick: Option<u64>,
}

/// What summary.json says of the run's processes.
#[derive(Debug, serde::Deserialize)]
struct RunFacts {
    mode: Option<String>,
    #[serde(default)]
    restarts: Vec<Restart>,
}

fn controller_restarts(dir: &Path) -> Result<Vec<Restart>, ReplayError> {
    let path = dir.join(SUMMARY_FILE);
    let unreadable = |e: &dyn std::fmt::Display| ReplayError::Folder(path.clone(), e.to_string());
    let text = std::fs::read_to_string(&path).map_err(|e| unreadable(&e))?;
    let facts: RunFacts = serde_json::from_str(&text).map_err(|e| unreadable(&e))?;
    if facts.mode.is_none() {
        return Err(ReplayError::NotAProcessSetRun(dir.to_path_buf()));
    }
    Ok(facts
        .restarts
        .into_iter()
        .filter(|restart| restart.process == Role::Controller.as_str())
        .collect())
}

/// The first sample of each tick (a sample logged twice, by two logger instances, is the same).
fn by_tick<S: Copy>(samples: &[S], tick: impl Fn(&S) -> u64) -> BTreeMap<u64, S> {
    let mut map = BTreeMap::new();
    for sample in samples {
        map.entry(tick(sample)).or_insert(*sample);
    }
    map
}

/// Replays the controller of the run folder `dir`.
pub fn replay(dir: &Path) -> Result<Replayed, ReplayError> {
    let scenario_path = dir.join(SCENARIO_FILE);
    if !scenario_path.exists() && !dir.join(SUMMARY_FILE).exists() {
        return Err(ReplayError::NotARunFolder(dir.to_path_buf()));
    }
    let scenario = Scenario::load(&scenario_path)?;
    if let Some(command) = &scenario.supervision.controller.command {
        return Err(ReplayError::NotTheProjectsController(command.join(" ")));
    }
    let mut restarts = controller_restarts(dir)?.into_iter().peekable();
    let log = read_run_logs(dir)?;
    let poses: BTreeMap<u64, Pose> = by_tick(&log.poses, |p| p.tick);
    let references: BTreeMap<u64, Reference> = by_tick(&log.references, |r| r.tick);
    let applied: BTreeMap<u64, Applied> = by_tick(&log.applied, |a| a.tick);
    let commands: BTreeMap<u64, Command> = by_tick(&log.commands, |c| c.tick);
    let statuses: BTreeMap<u64, Status> = by_tick(&log.statuses, |s| s.tick);

    let mut node = ControllerNode::new(&scenario, scenario.seed, Mode::Control);
    let mut result = Replayed {
        answered: statuses.len() as u64,
        replayed: 0,
        instances: 1,
        commands_not_logged: 0,
        first_difference: None,
        cut_short: log.cut_short.iter().map(|(file, _)| file.clone()).collect(),
        unchecked: Vec::new(),
    };
    // The instance (1, 2, ...) that met a tick it could not compute.
    let mut broken_instance = None;
    let mut last_answered: Option<u64> = None;
    for (&tick, logged) in &statuses {
        let after = last_answered.replace(tick);
        // The first tick of a restarted controller: a fresh node, from its checkpoint.
        if restarts
            .peek()
            .is_some_and(|r| r.after_tick.is_none_or(|after| tick > after))
        {
            let restart = restarts.next().expect("peeked");
            node = ControllerNode::new(&scenario, scenario.seed, Mode::Control);
            if let Some(checkpoint_tick) = restart.checkpoint_tick {
                let (header, state) = run_folder::read_checkpoint(dir, checkpoint_tick)
                    .map_err(ReplayError::Checkpoint)?;
                node.restore(&header, &state)
                    .map_err(ReplayError::Restore)?;
            }
            result.instances += 1;
        }
        // This instance met a tick it could not compute: the rest of it is not checked.
        if broken_instance == Some(result.instances)
            && let Some(unchecked) = result.unchecked.last_mut()
        {
            unchecked.last = tick;
            unchecked.ticks += 1;
            continue;
        }
        let before = tick.checked_sub(1).and_then(|k| applied.get(&k));
        let learned = tick > 0 && logged.flags & flags::LEARNING_SKIPPED == 0;
        let missing = match (poses.get(&tick), references.get(&tick)) {
            (None, _) => Some("pose"),
            (_, None) => Some("reference"),
            _ if learned && before.is_none() => Some("applied command before it"),
            _ => None,
        };
        if let Some(missing) = missing {
            result.unchecked.push(Unchecked {
                first: tick,
                last: tick,
                ticks: 1,
                missing,
            });
            broken_instance = Some(result.instances);
            continue;
        }
        let (pose, reference) = (poses[&tick], references[&tick]);
        // The run's own stamps as the time of receipt: every input is as fresh as it was.
        let now = pose.stamp_ns.max(reference.stamp_ns);
        // A tick that caught up: what the controller held of the ticks it missed, and as many
        // learnt from as it did (none, whatever the clock, on every other tick).
        if logged.caught_up_ticks > 0 {
            // What the plant applied over the last tick answered: the first missed tick's
            // command before it.
            if let Some(sample) = after.and_then(|a| applied.get(&a)) {
                node.offer_applied(*sample);
            }
            for missed in after.map_or(0, |a| a + 1)..tick {
                if let Some(reference) = references.get(&missed) {
                    node.offer_reference(*reference, now);
                }
                if let Some(pose) = poses.get(&missed) {
                    node.offer_pose(*pose, now);
                }
                if let Some(sample) = applied.get(&missed) {
                    node.offer_applied(*sample);
                }
            }
        }
        node.catch_up_exactly(logged.caught_up_ticks);
        if let Some(before) = before {
            node.offer_applied(*before);
        }
        node.offer_reference(reference, now);
        node.offer_pose(pose, now);
        let clock = || now;
        let command = node.process(&clock).ok_or(ReplayError::Unpaired { tick })?;
        let status = node.postprocess(&clock).expect("a decided tick").status;
        result.replayed += 1;
        let difference = match commands.get(&tick) {
            Some(sent) => command_difference(sent, &command),
            None => {
                result.commands_not_logged += 1;
                None
            }
        }
        .or_else(|| status_difference(logged, &status));
        if let Some(difference) = difference {
            result.first_difference = Some(Difference { tick, ..difference });
            break;
        }
    }
    Ok(result)
}

/// Two numbers are the same when their bits are, or both are NaN (the log writes NaN as null).
fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

fn first_of(sample: &'static str, fields: &[(&'static str, f64, f64)]) -> Option<Difference> {
    fields
        .iter()
        .find(|(_, logged, replayed)| !same(*logged, *replayed))
        .map(|&(field, logged, replayed)| Difference {
            tick: 0,
            sample,
            field,
            logged,
            replayed,
        })
}

fn command_difference(logged: &Command, replayed: &Command) -> Option<Difference> {
    first_of(
        "command",
        &[
            ("v", logged.v, replayed.v),
            ("w", logged.w, replayed.w),
            ("flags", logged.flags.into(), replayed.flags.into()),
        ],
    )
}

fn status_difference(logged: &Status, replayed: &Status) -> Option<Difference> {
    let (l, r) = (logged, replayed);
    first_of(
        "status",
        &[
            ("e1", l.e[0], r.e[0]),
            ("e2", l.e[1], r.e[1]),
            ("e3", l.e[2], r.e[2]),
            ("v", l.v, r.v),
            ("w", l.w, r.w),
            ("p_mean_diag", l.p_mean_diag, r.p_mean_diag),
            ("weight_min", l.weight_min, r.weight_min),
            ("weight_max", l.weight_max, r.weight_max),
            (
                "tracked_weights[0]",
                l.tracked_weights[0],
                r.tracked_weights[0],
            ),
            (
                "tracked_weights[1]",
                l.tracked_weights[1],
                r.tracked_weights[1],
            ),
            (
                "tracked_weights[2]",
                l.tracked_weights[2],
                r.tracked_weights[2],
            ),
            ("t_hat_over_t[0]", l.t_hat_over_t[0], r.t_hat_over_t[0]),
            ("t_hat_over_t[1]", l.t_hat_over_t[1], r.t_hat_over_t[1]),
            ("flags", l.flags.into(), r.flags.into()),
            (
                "caught_up_ticks",
                l.caught_up_ticks.into(),
                r.caught_up_ticks.into(),
            ),
        ],
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::node::plant::{Arrival, PlantNode};
    use crate::node::reference::ReferenceNode;
    use crate::run::recorder::{Recorder, finished_at};
    use crate::run::sim;

    #[test]
    fn a_tick_that_caught_up_on_every_missed_tick_is_replayed_bit_for_bit() {
        // A controller silent for ticks 100-129 while a standby's commands were applied, then
        // caught up on all 30 (the clock stands still: no budget runs out) before tick 130.
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/paper-standby.toml");
        let mut scenario = Scenario::load(&path).unwrap();
        scenario.timing.duration_s = 2.0;
        let seed = scenario.seed;
        let folder = tempfile::tempdir().unwrap();
        let dir = folder.path();
        let mut recorder = Recorder::create(dir, &scenario, seed, true, false).unwrap();
        let mut plant = PlantNode::new(&scenario, seed, scenario.ticks());
        let mut references = ReferenceNode::new(&scenario);
        let mut node = ControllerNode::new(&scenario, seed, Mode::Control);
        let now = 1_000_000;
        let mut caught_up = 0;
        for tick in 0..scenario.ticks() {
            let reference = references.next(now);
            let pose = plant.pose(now);
            recorder.pose(pose).unwrap();
            recorder.reference(reference).unwrap();
            node.offer_reference(reference, now);
            node.offer_pose(pose, now);
            let answered = !(100..130).contains(&tick);
            let command = answered.then(|| node.process(&|| now).expect("paired"));
            let standby = Arrival {
                command: Command {
                    tick,
                    stamp_ns: now,
                    v: reference.v,
                    w: reference.w,
                    ..Default::default()
                },
                round_trip_ns: 1,
            };
            let arrival = command.map(|command| Arrival {
                command,
                round_trip_ns: 1,
            });
            if let Some(command) = command {
                let status = node.postprocess(&|| now).unwrap().status;
                caught_up += status.caught_up_ticks;
                recorder.command(command).unwrap();
                recorder.status(status).unwrap();
            }
            let applied = plant.apply(arrival.as_ref(), Some(&standby), now).sample;
            recorder.applied(applied).unwrap();
            node.offer_applied(applied);
        }
        assert_eq!(
            caught_up, 30,
            "every missed tick, the first of the gap included"
        );
        recorder
            .run_state(finished_at(scenario.ticks() - 1))
            .unwrap();
        recorder.finish(false).unwrap();

        let found = replay(dir).unwrap();
        assert_eq!(found.first_difference, None, "{found:?}");
        assert_eq!((found.answered, found.replayed), (170, 170));
    }

    #[test]
    fn an_answered_tick_whose_input_the_log_lacks_is_named_and_the_rest_still_checked() {
        let mut scenario = crate::node::paper_scenario();
        scenario.timing.duration_s = 2.0;
        let seed = 3;
        let folder = tempfile::tempdir().unwrap();
        let dir = folder.path();
        let mut ticks = Vec::new();
        sim::drive(&scenario, seed, |tick| ticks.push(*tick));
        // A log with everything but the reference of tick 40, which the controller answered.
        let mut recorder = Recorder::create(dir, &scenario, seed, true, false).unwrap();
        for t in &ticks {
            recorder.pose(t.pose).unwrap();
            if t.pose.tick != 40 {
                recorder.reference(t.reference).unwrap();
            }
            recorder.applied(t.applied).unwrap();
            recorder.command(t.command).unwrap();
            recorder.status(t.status).unwrap();
        }
        recorder
            .run_state(finished_at(ticks.last().unwrap().pose.tick))
            .unwrap();
        recorder.finish(false).unwrap();

        let found = replay(dir).unwrap();
        assert_eq!(found.first_difference, None);
        assert_eq!((found.answered, found.replayed), (200, 40));
        assert_eq!(
            found.unchecked,
            [Unchecked {
                first: 40,
                last: 199,
                ticks: 160,
                missing: "reference",
            }]
        );
        assert_eq!(
            found.unchecked[0].to_string(),
            "160 answered ticks 40-199 not checked: the log has no reference of tick 40"
        );
    }
}
