//! The run's children: the start plan ([bridge →] logger → controller → reference → plant, each
//! ready before the next starts), the running instances, their memory, and stopping them.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::config::{ControllerKind, Role, Scenario};
use crate::process::bus::RunName;
use crate::process::cli::{Failure, ProcessArgs};
use crate::process::launch::{ChildProcess, Program};
use crate::process::role_args::{
    BridgeArgs, ChildArgs, ControllerArgs, LoggerArgs, MonitorArgs, PlantArgs, ReferenceArgs,
};
use crate::run::run_folder;

/// How long a child gets between SIGTERM and SIGKILL.
pub const STOP_GRACE: Duration = Duration::from_secs(3);

/// The run folder's resolved copy of the scenario (`scenario.toml`, with the seed actually used):
/// the only scenario a child is given. Made only by writing that copy, so a plan cannot point a
/// child at the file the supervisor was started with.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ResolvedScenario {
    path: PathBuf,
    seed: u64,
}

impl ResolvedScenario {
    /// Writes `scenario` with `seed` as `scenario.toml` of the run folder `out`.
    pub fn write(out: &Path, scenario: &Scenario, seed: u64) -> std::io::Result<Self> {
        run_folder::write_scenario(out, scenario, seed)?;
        Ok(ResolvedScenario {
            path: out.join(run_folder::SCENARIO_FILE),
            seed,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The seed written in the copy (every child draws from it).
    pub fn seed(&self) -> u64 {
        self.seed
    }
}

/// What the supervisor starts: the resolved scenario, the run name, the run folder, the mode.
#[derive(Debug, Clone)]
pub struct LaunchPlan {
    pub scenario: ResolvedScenario,
    pub run: RunName,
    pub out: PathBuf,
    pub lockstep: bool,
    /// The scenario's program for the controller slot (`supervision.controller.command`).
    pub controller_command: Option<Vec<String>>,
    /// `supervisor --remote`: the bridge of remote monitors, and where it listens.
    pub remote: Option<RemoteLink>,
    /// `[supervision.standby]`: the standby controller.
    pub standby: Option<StandbyPlan>,
    /// `supervisor --ros2`: the mirror into ROS 2, and where it puts the run.
    pub mirror: Option<MirrorPlan>,
    /// `[ros2]`: the slots filled through ROS 2 (they wait for their counterparts).
    pub ros2: crate::config::ros2::Ros2Config,
}

/// The run's mirror into ROS 2: `monitor --ros2` in a namespace (on the domain `ROS_DOMAIN_ID`
/// names, which it inherits).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MirrorPlan {
    /// Absolute, checked.
    pub namespace: String,
}

/// How long the mirror waits for the run it mirrors (it starts once the loop's first
/// processes are up, so the run is there at once unless the machine is very busy).
const MIRROR_WAIT_S: f64 = 30.0;

/// The standby controller of a run: the project's controller with a law, or a program.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StandbyPlan {
    /// `--law` for the project's controller (None: the scenario's `controller.kind`).
    pub law: Option<ControllerKind>,
    /// `supervision.standby.command`: a program of its own instead.
    pub command: Option<Vec<String>>,
}

/// Where a run's bridge listens for remote monitors, and Zenoh's configuration file if any.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RemoteLink {
    pub endpoint: String,
    pub zenoh_config: Option<PathBuf>,
}

/// The flags of one role, each a typed field (the role follows from them).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RoleFlags {
    /// `--listen ENDPOINT [--zenoh-config FILE]`.
    Bridge(RemoteLink),
    /// `monitor --run NAME --wait S --ros2 --namespace NS --supervised`.
    Mirror(MirrorPlan),
    /// `--out DIR [--lockstep]`.
    Logger {
        out: PathBuf,
        lockstep: bool,
    },
    Controller,
    /// `--standby [--law LAW]`.
    Standby {
        law: Option<ControllerKind>,
    },
    /// `[--lockstep]`.
    Reference {
        lockstep: bool,
    },
    /// `[--lockstep --paced-by-logger]`: a lockstep plant follows the commands and the logger.
    Plant {
        lockstep: bool,
    },
}

/// One child as the supervisor starts it. [`ChildPlan::args`] is the one place where it becomes
/// a command line: `SCENARIO --run NAME [--realtime] [role's flags] [--resume]` (docs/protocol.md),
/// written by the type its program parses ([`crate::process::role_args`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChildPlan {
    pub scenario: ResolvedScenario,
    pub run: RunName,
    /// `--realtime`: apply the scenario's real-time profile (real-time runs, never lockstep).
    pub realtime: bool,
    pub flags: RoleFlags,
    /// `--resume`: continue the run (a restarted controller: its checkpoint; logger: its folder).
    pub resume: bool,
}

impl ChildPlan {
    pub fn role(&self) -> Role {
        match self.flags {
            RoleFlags::Bridge(_) => Role::Bridge,
            RoleFlags::Mirror(_) => Role::Mirror,
            RoleFlags::Logger { .. } => Role::Logger,
            RoleFlags::Controller => Role::Controller,
            RoleFlags::Standby { .. } => Role::Standby,
            RoleFlags::Reference { .. } => Role::Reference,
            RoleFlags::Plant { .. } => Role::Plant,
        }
    }

    /// The same child, started again to continue the run.
    pub fn resumed(&self) -> Self {
        ChildPlan {
            resume: true,
            ..self.clone()
        }
    }

    /// The arguments appended to the program's own (a scenario's command keeps its leading ones):
    /// the typed flags of the role's program, written by the type its program parses. Only the
    /// controller, the standby and the logger have `--resume`.
    pub fn args(&self) -> Vec<OsString> {
        let process = ProcessArgs {
            config: self.scenario.path().to_path_buf(),
            run: self.run.as_str().into(),
            seed: None,
            realtime: self.realtime,
        };
        let resume = self.resume;
        match &self.flags {
            RoleFlags::Bridge(link) => BridgeArgs {
                process,
                listen: link.endpoint.clone(),
                zenoh_config: link.zenoh_config.clone(),
            }
            .to_args(),
            RoleFlags::Mirror(mirror) => {
                MonitorArgs::mirror(self.run.as_str(), &mirror.namespace, MIRROR_WAIT_S).to_args()
            }
            RoleFlags::Logger { out, lockstep } => LoggerArgs {
                process,
                out: Some(out.clone()),
                duration: None,
                lockstep: *lockstep,
                resume,
            }
            .to_args(),
            RoleFlags::Controller => ControllerArgs {
                resume,
                ..ControllerArgs::new(process)
            }
            .to_args(),
            RoleFlags::Standby { law } => ControllerArgs {
                resume,
                standby: true,
                law: *law,
                ..ControllerArgs::new(process)
            }
            .to_args(),
            RoleFlags::Reference { lockstep } => ReferenceArgs {
                process,
                lockstep: *lockstep,
            }
            .to_args(),
            RoleFlags::Plant { lockstep } => PlantArgs {
                process,
                lockstep: *lockstep,
                paced_by_logger: *lockstep,
                duration: None,
            }
            .to_args(),
        }
    }
}

impl LaunchPlan {
    /// What runs in the slot of `role`: the project's binary of that name, or for the controller
    /// the scenario's own program (started with exactly the same arguments).
    /// The standby is the project's `controller` (with `--standby`) or its own program.
    pub fn program(&self, role: Role) -> Result<Program, Failure> {
        let mut program = self.program_of_slot(role)?;
        // A slot filled through ROS 2 says ready once its counterpart is there.
        program.ready_timeout += Duration::from_secs_f64(self.ros2.wait_s(role));
        Ok(program)
    }

    fn program_of_slot(&self, role: Role) -> Result<Program, Failure> {
        Ok(match role {
            Role::Controller => {
                Program::for_slot(role.as_str(), self.controller_command.as_deref())?
            }
            Role::Standby => Program::for_slot(
                Role::Controller.as_str(),
                self.standby.as_ref().and_then(|s| s.command.as_deref()),
            )?,
            _ => Program::for_slot(role.program(), None)?,
        })
    }

    /// Each child, in start order. In lockstep the plant, the reference and the logger follow
    /// the commands; in real time every process applies the scenario's real-time profile. The
    /// bridge, when there is one, starts first, so that a remote monitor can see the run from its
    /// first tick; the standby, when there is one, right after the controller; the mirror, when
    /// there is one, before the reference and the plant: the run is there for it (the logger
    /// and the controller are), and it mirrors from the first tick.
    pub fn children(&self) -> Vec<ChildPlan> {
        let lockstep = self.lockstep;
        let bridge = self.remote.clone().map(RoleFlags::Bridge);
        let standby = self.standby.as_ref().map(|standby| RoleFlags::Standby {
            law: standby.law.filter(|_| standby.command.is_none()),
        });
        let mirror = self.mirror.clone().map(RoleFlags::Mirror);
        let loop_set = [
            RoleFlags::Reference { lockstep },
            RoleFlags::Plant { lockstep },
        ];
        let logger = RoleFlags::Logger {
            out: self.out.clone(),
            lockstep,
        };
        bridge
            .into_iter()
            .chain([logger, RoleFlags::Controller])
            .chain(standby)
            .chain(mirror)
            .chain(loop_set)
            .map(|flags| ChildPlan {
                scenario: self.scenario.clone(),
                run: self.run.clone(),
                realtime: !lockstep,
                flags,
                resume: false,
            })
            .collect()
    }
}

/// One process of the run: how to start it, the running instance, and its history.
pub struct Slot {
    /// How it was first started (a restart may resume it).
    pub plan: ChildPlan,
    pub program: Program,
    pub child: ChildProcess,
    pub restarts: u32,
    /// Largest peak RSS over every instance so far.
    pub peak_rss_kib: u64,
    /// Resident set size at the first and the latest progress report (memory flat over a run?).
    pub rss_first_kib: Option<u64>,
    pub rss_last_kib: Option<u64>,
    /// The latest instance's pid and its first resident set size (a restarted logger starts
    /// bigger: it reads the run's trace back; its memory is flat if this one's is).
    pub instance_rss_first_kib: Option<(u32, u64)>,
    /// It ended and the run goes on without it (a bridge let go).
    pub let_go: bool,
}

impl Slot {
    pub fn role(&self) -> Role {
        self.plan.role()
    }
}

/// Starts `program` as `child` and waits for its `ready`.
pub fn start_child(program: &Program, child: &ChildPlan) -> Result<ChildProcess, Failure> {
    Ok(program.start(child.role().as_str(), &child.args())?)
}

/// The processes of the run, in start order.
pub struct ProcessSet {
    pub slots: Vec<Slot>,
}

impl ProcessSet {
    /// Starts the plan's processes in order; on a failure stops those already started.
    pub fn start(plan: &LaunchPlan) -> Result<Self, Failure> {
        let mut set = ProcessSet { slots: Vec::new() };
        for child_plan in plan.children() {
            match plan
                .program(child_plan.role())
                .and_then(|program| Ok((start_child(&program, &child_plan)?, program)))
            {
                Ok((child, program)) => set.slots.push(Slot {
                    plan: child_plan,
                    program,
                    child,
                    restarts: 0,
                    peak_rss_kib: 0,
                    rss_first_kib: None,
                    rss_last_kib: None,
                    instance_rss_first_kib: None,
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

    /// The child of `role`; the set always has its logger, controller, reference and plant.
    pub fn get(&mut self, role: Role) -> &mut ChildProcess {
        &mut self
            .slots
            .iter_mut()
            .find(|s| s.role() == role)
            .expect("known child")
            .child
    }

    /// What each child's real-time profile took effect as (its latest instance).
    pub fn realtime_reports(&self) -> Vec<(&'static str, crate::process::realtime::ProcessReport)> {
        self.slots
            .iter()
            .filter_map(|s| Some((s.role().as_str(), s.child.realtime_report()?)))
            .collect()
    }

    /// What each child that spun spent on it (its latest instance; call once the set stopped).
    pub fn spin_reports(&mut self) -> Vec<(&'static str, crate::process::wait::SpinReport)> {
        self.slots
            .iter_mut()
            .filter_map(|s| Some((s.role().as_str(), s.child.spin_report()?)))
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
                let pid = slot.child.pid();
                if slot
                    .instance_rss_first_kib
                    .is_none_or(|(seen, _)| seen != pid)
                {
                    slot.instance_rss_first_kib = Some((pid, rss));
                }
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
            scenario: ResolvedScenario {
                path: "runs/x/scenario.toml".into(),
                seed: 7,
            },
            run: RunName::new("x").unwrap(),
            out: "runs/x".into(),
            lockstep,
            controller_command: None,
            ros2: Default::default(),
            remote: None,
            standby: None,
            mirror: None,
        }
    }

    fn args(child: &ChildPlan) -> Vec<String> {
        child
            .args()
            .iter()
            .map(|a| a.to_str().unwrap().to_string())
            .collect()
    }

    fn roles(plan: &LaunchPlan) -> Vec<Role> {
        plan.children().iter().map(ChildPlan::role).collect()
    }

    /// A plan with every child and every flag the supervisor gives: a bridge with Zenoh's
    /// file, a standby with a law; real time or lockstep.
    fn everything_on(lockstep: bool) -> LaunchPlan {
        LaunchPlan {
            remote: Some(RemoteLink {
                endpoint: "tcp/127.0.0.1:7447".into(),
                zenoh_config: Some("tls.json5".into()),
            }),
            standby: Some(StandbyPlan {
                law: Some(ControllerKind::Adaptive),
                command: None,
            }),
            mirror: Some(MirrorPlan {
                namespace: "/lab/r1".into(),
            }),
            ..plan(lockstep)
        }
    }

    #[test]
    fn every_child_gets_the_command_line_it_always_had() {
        let head = ["runs/x/scenario.toml", "--run", "x"];
        let line = |tail: &[&str]| -> Vec<String> {
            head.iter().chain(tail).map(|a| a.to_string()).collect()
        };
        // The mirror's program is the monitor, which takes no scenario and no real-time profile.
        let mirror_line: Vec<String> = [
            "--run",
            "x",
            "--wait",
            "30",
            "--ros2",
            "--namespace",
            "/lab/r1",
            "--supervised",
        ]
        .map(String::from)
        .to_vec();
        // Restarted with --resume: the controller, the standby and the logger (decision.rs).
        let real_time: Vec<Vec<String>> = everything_on(false)
            .children()
            .iter()
            .flat_map(|child| {
                let resumed = matches!(
                    child.role(),
                    Role::Logger | Role::Controller | Role::Standby
                );
                std::iter::once(args(child)).chain(resumed.then(|| args(&child.resumed())))
            })
            .collect();
        assert_eq!(
            real_time,
            [
                line(&[
                    "--realtime",
                    "--listen",
                    "tcp/127.0.0.1:7447",
                    "--zenoh-config",
                    "tls.json5"
                ]),
                line(&["--realtime", "--out", "runs/x"]),
                line(&["--realtime", "--out", "runs/x", "--resume"]),
                line(&["--realtime"]),
                line(&["--realtime", "--resume"]),
                line(&["--realtime", "--standby", "--law", "adaptive"]),
                line(&["--realtime", "--standby", "--law", "adaptive", "--resume"]),
                mirror_line.clone(),
                line(&["--realtime"]),
                line(&["--realtime"]),
            ]
        );
        let lockstep: Vec<Vec<String>> = everything_on(true).children().iter().map(args).collect();
        assert_eq!(
            lockstep,
            [
                line(&[
                    "--listen",
                    "tcp/127.0.0.1:7447",
                    "--zenoh-config",
                    "tls.json5"
                ]),
                line(&["--out", "runs/x", "--lockstep"]),
                line(&[]),
                line(&["--standby", "--law", "adaptive"]),
                mirror_line,
                line(&["--lockstep"]),
                line(&["--lockstep", "--paced-by-logger"]),
            ]
        );
    }

    #[test]
    fn every_child_reads_back_the_flags_the_plan_means() {
        use crate::process::role_args::parsed;
        for lockstep in [false, true] {
            let process = ProcessArgs {
                config: "runs/x/scenario.toml".into(),
                run: "x".into(),
                seed: None,
                realtime: !lockstep,
            };
            let controller = ControllerArgs::new(process.clone());
            let children = everything_on(lockstep).children();
            let [bridge, logger, control, standby, mirror, reference, plant] = &children[..] else {
                panic!("seven processes")
            };
            assert_eq!(
                parsed::<MonitorArgs>(&mirror.args()),
                MonitorArgs::mirror("x", "/lab/r1", MIRROR_WAIT_S)
            );
            let bridge_args = BridgeArgs {
                process: process.clone(),
                listen: "tcp/127.0.0.1:7447".into(),
                zenoh_config: Some("tls.json5".into()),
            };
            assert_eq!(parsed::<BridgeArgs>(&bridge.args()), bridge_args);
            let logger_args = LoggerArgs {
                process: process.clone(),
                out: Some("runs/x".into()),
                duration: None,
                lockstep,
                resume: false,
            };
            assert_eq!(parsed::<LoggerArgs>(&logger.args()), logger_args);
            let resumed = LoggerArgs {
                resume: true,
                ..logger_args
            };
            assert_eq!(parsed::<LoggerArgs>(&logger.resumed().args()), resumed);
            assert_eq!(parsed::<ControllerArgs>(&control.args()), controller);
            let resumed = ControllerArgs {
                resume: true,
                ..controller.clone()
            };
            assert_eq!(parsed::<ControllerArgs>(&control.resumed().args()), resumed);
            let standby_args = ControllerArgs {
                standby: true,
                law: Some(ControllerKind::Adaptive),
                ..controller.clone()
            };
            assert_eq!(parsed::<ControllerArgs>(&standby.args()), standby_args);
            let reference_args = ReferenceArgs {
                process: process.clone(),
                lockstep,
            };
            assert_eq!(parsed::<ReferenceArgs>(&reference.args()), reference_args);
            let plant_args = PlantArgs {
                process,
                lockstep,
                paced_by_logger: lockstep,
                duration: None,
            };
            assert_eq!(parsed::<PlantArgs>(&plant.args()), plant_args);
        }
    }

    #[test]
    fn the_logger_starts_first_and_the_plant_last() {
        assert_eq!(
            roles(&plan(false)),
            [Role::Logger, Role::Controller, Role::Reference, Role::Plant]
        );
    }

    #[test]
    fn the_scenario_given_is_the_copy_written_in_the_run_folder() {
        let folder = tempfile::tempdir().unwrap();
        let scenario =
            Scenario::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/paper.toml"))
                .unwrap();
        let resolved = ResolvedScenario::write(folder.path(), &scenario, 42).unwrap();
        assert_eq!(resolved.path(), folder.path().join("scenario.toml"));
        assert_eq!(resolved.seed(), 42);
        let copy = Scenario::load(resolved.path()).unwrap();
        assert_eq!(copy.seed, 42);
        let plan = LaunchPlan {
            scenario: resolved.clone(),
            ..plan(false)
        };
        for child in plan.children() {
            assert_eq!(
                child.args()[0],
                resolved.path().as_os_str(),
                "{}",
                child.role()
            );
        }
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
        assert_eq!(
            roles(&plan),
            [
                Role::Bridge,
                Role::Logger,
                Role::Controller,
                Role::Reference,
                Role::Plant
            ]
        );
        assert_eq!(
            args(&plan.children()[0]),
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
        for child in plan(false).children() {
            assert_eq!(args(&child)[..3], ["runs/x/scenario.toml", "--run", "x"]);
        }
    }

    #[test]
    fn real_time_runs_apply_the_profile_and_lockstep_runs_never() {
        for child in plan(false).children() {
            assert!(
                args(&child).contains(&"--realtime".into()),
                "{}",
                child.role()
            );
        }
        for child in plan(true).children() {
            assert!(
                !args(&child).contains(&"--realtime".into()),
                "{}",
                child.role()
            );
        }
    }

    #[test]
    fn lockstep_reaches_the_logger_reference_and_plant() {
        let [logger, controller, reference, plant] = &plan(true).children()[..] else {
            panic!("four processes")
        };
        assert_eq!(args(logger)[3..], ["--out", "runs/x", "--lockstep"]);
        assert_eq!(args(controller).len(), 3);
        assert_eq!(args(reference)[3..], ["--lockstep"]);
        assert_eq!(args(plant)[3..], ["--lockstep", "--paced-by-logger"]);
        let children = plan(false).children();
        let (controller, plant) = (&children[1], &children[3]);
        assert_eq!(args(plant)[3..], ["--realtime"]);
        assert_eq!(args(controller)[3..], ["--realtime"]);
    }

    #[test]
    fn a_resumed_child_gets_resume_last_and_keeps_the_rest() {
        let children = plan(true).children();
        let logger = &children[0];
        let resumed = logger.resumed();
        assert_eq!(resumed.role(), Role::Logger);
        let mut expected = args(logger);
        expected.push("--resume".into());
        assert_eq!(args(&resumed), expected);
    }

    #[test]
    fn a_standby_starts_after_the_controller_as_the_controller_with_standby() {
        let with_standby = LaunchPlan {
            standby: Some(StandbyPlan {
                law: Some(ControllerKind::Nominal),
                command: None,
            }),
            ..plan(false)
        };
        assert_eq!(
            roles(&with_standby),
            [
                Role::Logger,
                Role::Controller,
                Role::Standby,
                Role::Reference,
                Role::Plant
            ]
        );
        assert_eq!(
            args(&with_standby.children()[2])[3..],
            ["--realtime", "--standby", "--law", "nominal"]
        );
        // The project's `controller` (in a unit test's folder it is not there, and that is named).
        match with_standby.program(Role::Standby) {
            Ok(program) => assert!(program.path.ends_with("controller"), "{program:?}"),
            Err(failure) => assert!(
                failure.message.contains("/controller not found"),
                "{failure:?}"
            ),
        }
        // A program of its own is given no law: it is what it is.
        let own = LaunchPlan {
            standby: Some(StandbyPlan {
                law: Some(ControllerKind::Nominal),
                command: Some(vec!["/opt/my/standby".into()]),
            }),
            ..plan(false)
        };
        assert_eq!(args(&own.children()[2])[3..], ["--realtime", "--standby"]);
        assert_eq!(
            own.program(Role::Standby).unwrap().path,
            std::path::Path::new("/opt/my/standby")
        );
        assert_eq!(
            args(&own.children()[2].resumed()).last().unwrap(),
            "--resume"
        );
    }

    #[test]
    fn the_scenario_command_fills_the_controller_slot_only() {
        let plan = LaunchPlan {
            controller_command: Some(vec!["/opt/my/ctl".into(), "--fast".into()]),
            ros2: Default::default(),
            ..plan(false)
        };
        let program = plan.program(Role::Controller).unwrap();
        assert_eq!(program.path, std::path::Path::new("/opt/my/ctl"));
        assert_eq!(program.leading_args, [OsString::from("--fast")]);
        assert_eq!(program.ready_timeout, COMMAND_READY_TIMEOUT);
        // The appended arguments are the ones the project's controller gets.
        assert_eq!(
            args(&plan.children()[1]),
            ["runs/x/scenario.toml", "--run", "x", "--realtime"]
        );
        for role in [Role::Logger, Role::Reference, Role::Plant] {
            if let Ok(other) = plan.program(role) {
                assert_eq!(other.ready_timeout, SIBLING_READY_TIMEOUT, "{role}");
                assert!(other.path.ends_with(role.as_str()));
            }
        }
    }
}
