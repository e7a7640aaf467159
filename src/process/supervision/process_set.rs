//! The run's children: the start plan ([bridge →] logger → controller → reference → plant, each
//! ready before the next starts), the running instances, their memory, and stopping them.

use std::ffi::OsString;
use std::path::PathBuf;
use std::time::Duration;

use crate::process::cli::Failure;
use crate::process::launch::{ChildProcess, Program};

/// How long a child gets between SIGTERM and SIGKILL.
pub const STOP_GRACE: Duration = Duration::from_secs(3);

/// What the supervisor starts: the resolved scenario file, the run name, the run folder, the mode.
#[derive(Debug, Clone)]
pub struct LaunchPlan {
    pub scenario: PathBuf,
    pub run: String,
    pub out: PathBuf,
    pub lockstep: bool,
    /// The scenario's program for the controller slot (`supervision.controller.command`).
    pub controller_command: Option<Vec<String>>,
    /// `supervisor --remote`: the bridge of remote monitors, and where it listens.
    pub remote: Option<RemoteLink>,
}

/// Where a run's bridge listens for remote monitors, and Zenoh's configuration file if any.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RemoteLink {
    pub endpoint: String,
    pub zenoh_config: Option<PathBuf>,
}

impl LaunchPlan {
    /// What runs in slot `name`: the project's binary of that name, or for the controller the
    /// scenario's own program (started with exactly the same arguments).
    pub fn program(&self, name: &str) -> Result<Program, Failure> {
        let command = self
            .controller_command
            .as_deref()
            .filter(|_| name == "controller");
        Program::for_slot(name, command).map_err(|e| Failure::runtime(e.to_string()))
    }

    /// Each process with its arguments, in start order. In lockstep the plant, the reference and
    /// the logger follow the commands; in real time every process applies the scenario's
    /// real-time profile (`--realtime`). The bridge, when there is one, starts first, so that a
    /// remote monitor can see the run from its first tick.
    pub fn processes(&self) -> Vec<(&'static str, Vec<OsString>)> {
        let mut common: Vec<OsString> = vec![
            self.scenario.clone().into(),
            "--run".into(),
            self.run.clone().into(),
        ];
        if !self.lockstep {
            common.push("--realtime".into());
        }
        let with = |extra: &[&str]| -> Vec<OsString> {
            common
                .iter()
                .cloned()
                .chain(extra.iter().map(OsString::from))
                .collect()
        };
        let out_text = self.out.to_string_lossy().into_owned();
        let lockstep: &[&str] = if self.lockstep { &["--lockstep"] } else { &[] };
        let bridge = self.remote.as_ref().map(|link| {
            let mut args = with(&["--listen", link.endpoint.as_str()]);
            if let Some(file) = &link.zenoh_config {
                args.extend(["--zenoh-config".into(), file.clone().into()]);
            }
            ("bridge", args)
        });
        let set = [
            (
                "logger",
                with(&[&["--out", out_text.as_str()], lockstep].concat()),
            ),
            ("controller", with(&[])),
            ("reference", with(lockstep)),
            (
                "plant",
                with(if self.lockstep {
                    &["--lockstep", "--paced-by-logger"]
                } else {
                    &[]
                }),
            ),
        ];
        bridge.into_iter().chain(set).collect()
    }
}

/// One process of the run: how to start it, the running instance, and its history.
pub struct Slot {
    pub name: &'static str,
    pub program: Program,
    pub args: Vec<OsString>,
    pub child: ChildProcess,
    pub restarts: u32,
    /// Largest peak RSS over every instance so far.
    pub peak_rss_kib: u64,
    /// Resident set size at the first and the latest progress report (memory flat over a run?).
    pub rss_first_kib: Option<u64>,
    pub rss_last_kib: Option<u64>,
    /// It ended and the run goes on without it (a bridge let go).
    pub let_go: bool,
}

/// Starts `program` in slot `name` and waits for its `ready`.
pub fn start_child(
    name: &'static str,
    program: &Program,
    args: &[OsString],
) -> Result<ChildProcess, Failure> {
    program.start(name, args).map_err(Failure::runtime)
}

/// The processes of the run, in start order.
pub struct ProcessSet {
    pub slots: Vec<Slot>,
}

impl ProcessSet {
    /// Starts the plan's processes in order; on a failure stops those already started.
    pub fn start(plan: &LaunchPlan) -> Result<Self, Failure> {
        let mut set = ProcessSet { slots: Vec::new() };
        for (name, args) in plan.processes() {
            match plan
                .program(name)
                .and_then(|program| Ok((start_child(name, &program, &args)?, program)))
            {
                Ok((child, program)) => set.slots.push(Slot {
                    name,
                    program,
                    args,
                    child,
                    restarts: 0,
                    peak_rss_kib: 0,
                    rss_first_kib: None,
                    rss_last_kib: None,
                    let_go: false,
                }),
                Err(failure) => {
                    set.stop_all();
                    return Err(failure);
                }
            }
        }
        Ok(set)
    }

    pub fn get(&mut self, name: &str) -> &mut ChildProcess {
        &mut self
            .slots
            .iter_mut()
            .find(|s| s.name == name)
            .expect("known child")
            .child
    }

    /// What each child's real-time profile took effect as (its latest instance).
    pub fn realtime_reports(&self) -> Vec<(&'static str, crate::process::realtime::ProcessReport)> {
        self.slots
            .iter()
            .filter_map(|s| Some((s.name, s.child.realtime_report()?)))
            .collect()
    }

    /// What each child that spun spent on it (its latest instance; call once the set stopped).
    pub fn spin_reports(&mut self) -> Vec<(&'static str, crate::process::spin::SpinReport)> {
        self.slots
            .iter_mut()
            .filter_map(|s| Some((s.name, s.child.spin_report()?)))
            .collect()
    }

    /// Each child's resident set size now, in slot order.
    pub fn rss_now(&self) -> Vec<Option<u64>> {
        self.slots.iter().map(|s| s.child.rss_kib()).collect()
    }

    /// Keeps a snapshot of [`ProcessSet::rss_now`] as the first (if none yet) and latest sample.
    pub fn record_rss(&mut self, snapshot: &[Option<u64>]) {
        for (slot, rss) in self.slots.iter_mut().zip(snapshot) {
            if let Some(rss) = *rss {
                slot.rss_first_kib.get_or_insert(rss);
                slot.rss_last_kib = Some(rss);
            }
        }
    }

    pub fn reap_all(&mut self) {
        for slot in self.slots.iter_mut() {
            if let Some(exit) = slot.child.try_reap() {
                slot.peak_rss_kib = slot.peak_rss_kib.max(exit.peak_rss_kib);
            }
        }
    }

    /// Ends every child still running (SIGTERM, then SIGKILL), the last started first.
    pub fn stop_all(&mut self) {
        for slot in self.slots.iter_mut().rev() {
            let exit = slot.child.stop(STOP_GRACE);
            slot.peak_rss_kib = slot.peak_rss_kib.max(exit.peak_rss_kib);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::process::launch::{COMMAND_READY_TIMEOUT, SIBLING_READY_TIMEOUT};

    fn plan(lockstep: bool) -> LaunchPlan {
        LaunchPlan {
            scenario: "runs/x/scenario.toml".into(),
            run: "x".into(),
            out: "runs/x".into(),
            lockstep,
            controller_command: None,
            remote: None,
        }
    }

    fn args(list: &[OsString]) -> Vec<&str> {
        list.iter().map(|a| a.to_str().unwrap()).collect()
    }

    #[test]
    fn the_logger_starts_first_and_the_plant_last() {
        let names: Vec<_> = plan(false)
            .processes()
            .into_iter()
            .map(|(n, _)| n)
            .collect();
        assert_eq!(names, ["logger", "controller", "reference", "plant"]);
    }

    #[test]
    fn a_remote_run_starts_its_bridge_first() {
        let plan = LaunchPlan {
            remote: Some(RemoteLink {
                endpoint: "tcp/127.0.0.1:7447".into(),
                zenoh_config: Some("tls.json5".into()),
            }),
            ..plan(false)
        };
        let processes = plan.processes();
        let names: Vec<_> = processes.iter().map(|(n, _)| *n).collect();
        assert_eq!(
            names,
            ["bridge", "logger", "controller", "reference", "plant"]
        );
        assert_eq!(
            args(&processes[0].1),
            [
                "runs/x/scenario.toml",
                "--run",
                "x",
                "--realtime",
                "--listen",
                "tcp/127.0.0.1:7447",
                "--zenoh-config",
                "tls.json5"
            ]
        );
    }

    #[test]
    fn every_process_gets_the_scenario_and_the_run() {
        for (_, list) in plan(false).processes() {
            assert_eq!(args(&list)[..3], ["runs/x/scenario.toml", "--run", "x"]);
        }
    }

    #[test]
    fn real_time_runs_apply_the_profile_and_lockstep_runs_never() {
        for (name, list) in plan(false).processes() {
            assert!(args(&list).contains(&"--realtime"), "{name}");
        }
        for (name, list) in plan(true).processes() {
            assert!(!args(&list).contains(&"--realtime"), "{name}");
        }
    }

    #[test]
    fn lockstep_reaches_the_logger_reference_and_plant() {
        let [logger, controller, reference, plant] = &plan(true).processes()[..] else {
            panic!("four processes")
        };
        assert_eq!(args(&logger.1)[3..], ["--out", "runs/x", "--lockstep"]);
        assert_eq!(args(&controller.1).len(), 3);
        assert_eq!(args(&reference.1)[3..], ["--lockstep"]);
        assert_eq!(args(&plant.1)[3..], ["--lockstep", "--paced-by-logger"]);
        let processes = plan(false).processes();
        let (controller, plant) = (&processes[1], &processes[3]);
        assert_eq!(args(&plant.1)[3..], ["--realtime"]);
        assert_eq!(args(&controller.1)[3..], ["--realtime"]);
    }

    #[test]
    fn the_scenario_command_fills_the_controller_slot_only() {
        let plan = LaunchPlan {
            controller_command: Some(vec!["/opt/my/ctl".into(), "--fast".into()]),
            ..plan(false)
        };
        let program = plan.program("controller").unwrap();
        assert_eq!(program.path, std::path::Path::new("/opt/my/ctl"));
        assert_eq!(program.leading_args, [OsString::from("--fast")]);
        assert_eq!(program.ready_timeout, COMMAND_READY_TIMEOUT);
        // The appended arguments are the ones the project's controller gets.
        let processes = plan.processes();
        assert_eq!(
            args(&processes[1].1),
            ["runs/x/scenario.toml", "--run", "x", "--realtime"]
        );
        for name in ["logger", "reference", "plant"] {
            if let Ok(other) = plan.program(name) {
                assert_eq!(other.ready_timeout, SIBLING_READY_TIMEOUT, "{name}");
                assert!(other.path.ends_with(name));
            }
        }
    }
}
