//! The supervisor's watch loop: drains status and run-state, keeps checkpoints, prints progress,
//! reaps children and applies [`super::decision`] until the run ends.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::prelude::{Node, ipc};

use super::checkpoints::CheckpointKeeper;
use super::decision::{self, Ending, LOGGER_GRACE, OnExit, RunProgress};
use super::process_set::{ProcessSet, STOP_GRACE, start_child};
use super::report::{Restart, progress_line};
use super::space;
use super::watcher::SetWatcher;
use crate::config::{Role, SupervisionConfig};
use crate::process::bus::{self, RunName, Subscriber};
use crate::process::cli::Failure;
use crate::say;
use crate::wire::samples;

/// What the watch loop needs besides the processes.
pub struct Watch<'a> {
    pub run: &'a RunName,
    pub node: &'a Node<ipc::Service>,
    pub stop: &'a AtomicBool,
    pub statuses: &'a Subscriber<samples::Status>,
    /// What the plant applied, tick by tick: the progress line says what it does in a stall.
    pub applied: Subscriber<samples::Applied>,
    pub run_states: Subscriber<samples::RunState>,
    /// The plant has announced the end of the run (the others may exit before it is reaped).
    pub final_seen: bool,
    pub checkpoints: CheckpointKeeper,
    pub supervision: &'a SupervisionConfig,
    pub ticks: u64,
    pub period: f64,
    pub restarts: Vec<Restart>,
    /// What runs beside the watch (`--chaos`: the soak's faults), stepped while the run goes.
    pub watchers: &'a mut [Box<dyn SetWatcher>],
}

impl Watch<'_> {
    /// Restarts the failed child `index`; Err(message) when the run must stop.
    fn restart(
        &mut self,
        set: &mut ProcessSet,
        index: usize,
        resume: bool,
        after_tick: Option<u64>,
    ) -> Result<(), String> {
        let failed = Self::failure_message(set, index);
        let slot = &mut set.slots[index];
        let exit = slot
            .child
            .exit()
            .map_or_else(|| "unknown".into(), |e| e.describe());
        let role = slot.role();
        let policy = self.supervision.policy(role);
        let noticed = Instant::now();
        eprintln!(
            "supervisor: {failed}; restarting it ({} of {})",
            slot.restarts + 1,
            policy.max_restarts
        );
        // Free what the dead process held (its publisher slot above all) before the new one opens.
        bus::cleanup_dead_nodes(self.run).map_err(|e| e.to_string())?;
        space::check_restart(role.as_str()).map_err(|e| format!("{failed}; not restarted: {e}"))?;
        let plan = match resume {
            true => slot.plan.resumed(),
            false => slot.plan.clone(),
        };
        slot.child = start_child(&slot.program, &plan)
            .map_err(|f| format!("{failed}; the restart failed: {}", f.message))?;
        // The new controller (or standby) is subscribed now: hand it the latest checkpoint.
        let checkpoint_tick = if matches!(role, Role::Controller | Role::Standby) {
            self.checkpoints
                .hand_over(self.node)
                .map_err(|e| format!("{failed}; {e}"))?
        } else {
            None
        };
        slot.restarts += 1;
        self.restarts.push(Restart {
            process: role.as_str(),
            exit,
            after_tick,
            checkpoint_tick,
            restart_ms: noticed.elapsed().as_secs_f64() * 1e3,
        });
        Ok(())
    }

    /// The message for a child that ended and may not be restarted.
    fn failure_message(set: &ProcessSet, index: usize) -> String {
        let slot = &set.slots[index];
        let exit = slot
            .child
            .exit()
            .map_or_else(|| "unknown".into(), |e| e.describe());
        format!(
            "{} (pid {}) ended unexpectedly: {exit}",
            slot.role(),
            slot.child.pid()
        )
    }

    /// Watches the running set until it ends one way or another.
    pub fn watch(&mut self, set: &mut ProcessSet) -> Result<Ending, Failure> {
        let mut seen = Seen::default();
        let mut last_report = Instant::now();
        let mut plant_done_at: Option<Instant> = None;
        loop {
            std::thread::sleep(Duration::from_millis(20));
            let report_due = last_report.elapsed() >= Duration::from_secs(1);
            // Memory is sampled while the run goes on, never once it has ended (the logger then
            // draws the figure): taken before the run state is read, a sample is kept only if
            // the end was not announced by then.
            let rss = (report_due && !self.final_seen).then(|| set.rss_now());
            self.take_in(set, &mut seen)?;
            if report_due {
                last_report = Instant::now();
                self.say_progress(&seen);
            }
            if self.stop.load(Ordering::SeqCst) {
                return Ok(Self::interrupt(set));
            }
            set.reap_all();
            // The run state after reaping: a child that exited on the plant's final state was
            // reaped after that state was published, so it is read here, and the child's exit
            // is never taken for a failure of a run still going on.
            while let Some(state) = self.run_states.receive()? {
                self.final_seen |= !state.is_running();
            }
            if let Some(rss) = rss.filter(|_| !self.final_seen) {
                set.record_rss(&rss);
            }
            let plant_succeeded = set
                .get(Role::Plant)
                .exit()
                .is_some_and(|exit| exit.status.success());
            if plant_succeeded {
                plant_done_at.get_or_insert_with(Instant::now);
            }
            let progress = RunProgress {
                plant_succeeded,
                final_state_seen: self.final_seen,
            };
            if let Some(ending) = self.answer_exits(set, progress, &seen) {
                return Ok(ending);
            }
            if let Some(ending) = plant_done_at.and_then(|done| Self::after_plant_done(set, done)) {
                return Ok(ending);
            }
        }
    }

    /// The newest status and applied command, the checkpoints, and a step of each watcher
    /// while the run goes.
    fn take_in(&mut self, set: &ProcessSet, seen: &mut Seen) -> Result<(), Failure> {
        while let Some(status) = self.statuses.receive()? {
            seen.status = Some(status);
        }
        while let Some(applied) = self.applied.receive()? {
            seen.applied = Some(applied);
        }
        self.checkpoints.poll()?;
        if !self.final_seen {
            for watcher in self.watchers.iter_mut() {
                watcher.step(set)?;
            }
        }
        Ok(())
    }

    fn say_progress(&self, seen: &Seen) {
        if let Some(status) = &seen.status {
            say!(
                "{}",
                progress_line(
                    status,
                    seen.applied.as_ref(),
                    self.ticks,
                    self.period,
                    &self.restarts
                )
            );
        }
    }

    /// A stop was asked for: the plant first, which announces the interruption, so that the
    /// logger writes a partial folder.
    fn interrupt(set: &mut ProcessSet) -> Ending {
        set.get(Role::Plant).stop(STOP_GRACE);
        if set.get(Role::Logger).wait_exit(LOGGER_GRACE).is_none() {
            set.get(Role::Logger).stop(STOP_GRACE);
        }
        Ending::Interrupted
    }

    /// Each child that has exited, answered per its policy ([`decision::on_exit`]); the ending
    /// when one of them ends the run.
    fn answer_exits(
        &mut self,
        set: &mut ProcessSet,
        progress: RunProgress,
        seen: &Seen,
    ) -> Option<Ending> {
        for index in 0..set.slots.len() {
            let slot = &set.slots[index];
            let Some(exit) = slot.child.exit().filter(|_| !slot.let_go) else {
                continue;
            };
            let policy = self.supervision.policy(slot.role());
            match decision::on_exit(
                slot.role(),
                exit.status.success(),
                progress,
                policy,
                slot.restarts,
            ) {
                OnExit::Expected => {}
                OnExit::Stop => {
                    return Some(Ending::ChildFailed(Self::failure_message(set, index)));
                }
                OnExit::LetGo => {
                    eprintln!(
                        "supervisor: {}; the run goes on without it",
                        Self::failure_message(set, index)
                    );
                    set.slots[index].let_go = true;
                }
                OnExit::Restart { resume } => {
                    let after_tick = seen.status.map(|s| s.tick);
                    if let Err(message) = self.restart(set, index, resume, after_tick) {
                        return Some(Ending::ChildFailed(message));
                    }
                }
            }
        }
        None
    }

    /// The plant has ended the run `done` ago: the ending once the logger has written the
    /// folder or its grace is over ([`decision::after_plant_done`]).
    fn after_plant_done(set: &mut ProcessSet, done: Instant) -> Option<Ending> {
        let logger_exited = set.get(Role::Logger).exit().is_some();
        let ending = decision::after_plant_done(logger_exited, done.elapsed())?;
        if matches!(ending, Ending::ChildFailed(_)) {
            set.get(Role::Logger).stop(STOP_GRACE);
        }
        Some(ending)
    }
}

/// The newest of what the watch takes in.
#[derive(Default)]
struct Seen {
    status: Option<samples::Status>,
    /// What the plant applied, tick by tick: the progress line says what it does in a stall.
    applied: Option<samples::Applied>,
}
