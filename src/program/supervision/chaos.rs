//! `supervisor --chaos SEED`: faults injected into a running set at moments drawn from the seed.
//! Every few seconds (`--chaos-every MIN-MAX`) one of the controller, the standby, the logger or
//! the bridge is SIGKILLed or SIGSTOPped (for up to a second, then SIGCONT), or a monitor
//! attaches or leaves, or the machine is loaded: a burst of CPU load on every CPU or of memory
//! pressure, 50-300 ms ([`super::load_burst`]). The supervisor's own policies answer (restart,
//! resume, let go); what the faults were and when is kept for [`super::chaos_check`], which says
//! at the end whether the run kept its promises.

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use iceoryx2::prelude::{Node, ipc};

use super::load_burst::Burst;
use super::process_set::ProcessSet;
use crate::config::Role;
use crate::process::bus::{self, BusError, RunName, Subscriber};
use crate::process::launch::sibling_binary;
use crate::wire::samples;

/// The processes faults go to (the plant is the robot and the reference is stateless: a fault
/// there ends or restarts the run as a whole, which the single-fault tests cover).
pub const TARGET_ROLES: [Role; 4] = [Role::Controller, Role::Standby, Role::Logger, Role::Bridge];
/// No fault in the run's last seconds: the logger then writes the run folder.
pub const QUIET_END: Duration = Duration::from_secs(3);
/// Longest SIGSTOP.
const LONGEST_STOP: Duration = Duration::from_secs(1);
/// Shortest SIGSTOP.
const SHORTEST_STOP: Duration = Duration::from_millis(50);
/// Monitors attached at most at once.
const MONITORS_AT_MOST: usize = 2;
/// The share of faults that load the machine instead of a process or a monitor.
const MACHINE_SHARE: f64 = 0.2;
/// Shortest and longest burst of load.
const SHORTEST_BURST: Duration = Duration::from_millis(50);
const LONGEST_BURST: Duration = Duration::from_millis(300);
/// The memory a burst of memory pressure writes, MiB (from, to).
const PRESSURE_MIB: (u64, u64) = (256, 1024);

/// `--chaos SEED [--chaos-every MIN-MAX]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChaosOptions {
    pub seed: u64,
    /// Seconds between two faults, drawn uniformly from [min, max].
    pub every_s: (f64, f64),
}

/// `MIN-MAX` seconds, 0 < MIN <= MAX <= 3600.
pub fn parse_every(text: &str) -> Result<(f64, f64), String> {
    let bad = || {
        format!("--chaos-every {text}: must be MIN-MAX seconds, e.g. 2-5 (0 < MIN <= MAX <= 3600)")
    };
    let (min, max) = text.split_once('-').ok_or_else(bad)?;
    let (min, max): (f64, f64) = (
        min.trim().parse().map_err(|_| bad())?,
        max.trim().parse().map_err(|_| bad())?,
    );
    if min > 0.0 && min <= max && max <= 3600.0 {
        Ok((min, max))
    } else {
        Err(bad())
    }
}

/// What one fault does.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    Kill,
    /// SIGSTOP, then SIGCONT this many ms later.
    Stop {
        ms: u64,
    },
    /// A monitor started on the run.
    MonitorAttach,
    /// A monitor ended: SIGKILL (`killed`) or SIGTERM.
    MonitorLeave {
        killed: bool,
    },
    /// The machine: a thread spinning on each of its `threads` CPUs for `ms`.
    CpuLoad {
        ms: u64,
        threads: u64,
    },
    /// The machine: `mib` MiB allocated and written, held for `ms`, then freed.
    MemoryPressure {
        ms: u64,
        mib: u64,
    },
}

/// A fault as injected.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Fault {
    /// Seconds since the set started.
    pub at_s: f64,
    /// The plant's newest tick then.
    pub tick: u64,
    /// "controller", "standby", "logger", "bridge", "monitor" or "machine".
    pub target: &'static str,
    /// The target's process (the machine's load runs in the supervisor's).
    pub pid: u32,
    pub kind: FaultKind,
    /// The tick from which the target was back: SIGCONT, or its restart ready (None: never,
    /// e.g. let go); for the machine's, the tick at which the burst ended. A monitor's fault has
    /// none.
    pub back_at_tick: Option<u64>,
}

/// The draws of a soak: the same seed and the same targets give the same faults.
#[derive(Debug, Clone)]
pub struct ChaosSchedule {
    rng: ChaCha8Rng,
    every_s: (f64, f64),
}

/// The next fault drawn: after `delay`, to the machine (`machine`: CPU load when `cpu`, else
/// memory pressure of `mib`, for `burst`) or to `target` (an index into the targets offered,
/// the last meaning a monitor), killing or stopping it for `stop`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Draw {
    pub delay: Duration,
    pub machine: bool,
    pub target: usize,
    pub kill: bool,
    pub stop: Duration,
    pub cpu: bool,
    pub burst: Duration,
    pub mib: u64,
}

impl ChaosSchedule {
    pub fn new(options: ChaosOptions) -> Self {
        ChaosSchedule {
            rng: crate::paper::streams::stream(options.seed, "supervisor.chaos"),
            every_s: options.every_s,
        }
    }

    /// The next fault among `targets` possible ones.
    pub fn draw(&mut self, targets: usize) -> Draw {
        let (min, max) = self.every_s;
        let delay = Duration::from_secs_f64(if min < max {
            self.rng.random_range(min..=max)
        } else {
            min
        });
        let stop_range = SHORTEST_STOP.as_secs_f64()..=LONGEST_STOP.as_secs_f64();
        let burst_range = SHORTEST_BURST.as_secs_f64()..=LONGEST_BURST.as_secs_f64();
        Draw {
            delay,
            machine: self.rng.random_bool(MACHINE_SHARE),
            target: self.rng.random_range(0..targets.max(1)),
            kill: self.rng.random_bool(0.5),
            stop: Duration::from_secs_f64(self.rng.random_range(stop_range)),
            cpu: self.rng.random_bool(0.5),
            burst: Duration::from_secs_f64(self.rng.random_range(burst_range)),
            mib: self.rng.random_range(PRESSURE_MIB.0..=PRESSURE_MIB.1),
        }
    }
}

/// A SIGSTOPped child waiting for its SIGCONT.
#[derive(Debug, Clone, Copy)]
struct Frozen {
    fault: usize,
    role: Role,
    pid: u32,
    until: Instant,
}

/// A killed child waiting to be restarted.
#[derive(Debug, Clone, Copy)]
struct Killed {
    fault: usize,
    role: Role,
    pid: u32,
}

/// The faults of a soak as it goes.
pub struct Chaos {
    schedule: ChaosSchedule,
    run: RunName,
    started: Instant,
    run_end: Instant,
    next_at: Instant,
    faults: Vec<Fault>,
    frozen: Vec<Frozen>,
    killed: Vec<Killed>,
    /// Monitors attached, and those signalled to leave (reaped once they have ended).
    monitors: Vec<Child>,
    leaving: Vec<Child>,
    monitor: Option<PathBuf>,
    /// The burst of load under way (one at a time), with its fault.
    burst: Option<(usize, Burst)>,
    /// The plant's poses: the tick of each fault.
    poses: Subscriber<samples::Pose>,
    tick: u64,
}

fn signal(pid: u32, signal: libc::c_int) -> bool {
    // SAFETY: kill(2) with a pid of this supervisor's own child and a valid signal number.
    unsafe { libc::kill(pid as libc::pid_t, signal) == 0 }
}

impl Chaos {
    /// Faults for a set started now whose run lasts `run_length`; `node` is the supervisor's.
    pub fn new(
        options: ChaosOptions,
        run: &RunName,
        node: &Node<ipc::Service>,
        run_length: Duration,
    ) -> Result<Self, BusError> {
        let mut schedule = ChaosSchedule::new(options);
        let started = Instant::now();
        let first = schedule.draw(1).delay;
        Ok(Chaos {
            schedule,
            run: run.clone(),
            started,
            run_end: started + run_length,
            next_at: started + first,
            faults: Vec::new(),
            frozen: Vec::new(),
            killed: Vec::new(),
            monitors: Vec::new(),
            leaving: Vec::new(),
            monitor: sibling_binary("monitor").ok(),
            burst: None,
            poses: Subscriber::open_polled(node, &bus::POSE)?,
            tick: 0,
        })
    }

    /// The plant's newest tick.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Whether a fault window of `role` is open (stopped, or killed and not yet back).
    fn is_down(&self, role: Role) -> bool {
        self.frozen.iter().any(|f| f.role == role) || self.killed.iter().any(|k| k.role == role)
    }

    /// Called every turn of the watch loop: thaws what is due, notes restarts, and injects the
    /// next fault when it is time.
    pub fn step(&mut self, set: &ProcessSet) -> Result<(), BusError> {
        while let Some(pose) = self.poses.receive()? {
            self.tick = self.tick.max(pose.tick);
        }
        let tick = self.tick;
        let now = Instant::now();
        self.thaw_due(now, tick);
        self.note_restarts(set, tick);
        self.reap_monitors();
        self.end_burst(false, tick);
        if now < self.next_at || now + QUIET_END > self.run_end {
            return Ok(());
        }
        let targets: Vec<(Role, u32)> = set
            .slots
            .iter()
            .filter(|s| TARGET_ROLES.contains(&s.role()) && !s.let_go && s.child.exit().is_none())
            .filter(|s| !self.is_down(s.role()))
            .map(|s| (s.role(), s.child.pid()))
            .collect();
        let draw = self.schedule.draw(targets.len() + 1);
        self.next_at = now + draw.delay;
        let at_s = now.duration_since(self.started).as_secs_f64();
        match targets.get(draw.target) {
            _ if draw.machine && self.burst.is_none() => self.fault_machine(draw, at_s, tick),
            Some(&(role, pid)) => self.fault_process(role, pid, draw, at_s, tick),
            None => self.fault_monitor(draw, at_s, tick),
        }
        Ok(())
    }

    fn fault_machine(&mut self, draw: Draw, at_s: f64, tick: u64) {
        let ms = draw.burst.as_millis() as u64;
        let (burst, kind, what) = if draw.cpu {
            let burst = Burst::cpu_load(draw.burst);
            let threads = burst.threads() as u64;
            let what = format!("CPU load on {threads} CPUs for {ms} ms");
            (burst, FaultKind::CpuLoad { ms, threads }, what)
        } else {
            let mib = draw.mib;
            let burst = Burst::memory_pressure(mib, draw.burst);
            let what = format!("memory pressure, {mib} MiB for {ms} ms");
            (burst, FaultKind::MemoryPressure { ms, mib }, what)
        };
        eprintln!("chaos: machine at tick {tick}: {what}");
        self.burst = Some((self.faults.len(), burst));
        self.faults.push(Fault {
            at_s,
            tick,
            target: "machine",
            pid: std::process::id(),
            kind,
            back_at_tick: None,
        });
    }

    /// The burst under way, once over (or, `wait`, at once): joined, its end noted at `tick`.
    fn end_burst(&mut self, wait: bool, tick: u64) {
        if !self
            .burst
            .as_ref()
            .is_some_and(|(_, b)| wait || b.is_over())
        {
            return;
        }
        if let Some((fault, burst)) = self.burst.take() {
            burst.join();
            self.faults[fault].back_at_tick = Some(tick);
        }
    }

    fn fault_process(&mut self, role: Role, pid: u32, draw: Draw, at_s: f64, tick: u64) {
        let fault = self.faults.len();
        let (kind, what) = if draw.kill {
            signal(pid, libc::SIGKILL);
            self.killed.push(Killed { fault, role, pid });
            (FaultKind::Kill, "SIGKILL".to_string())
        } else {
            signal(pid, libc::SIGSTOP);
            self.frozen.push(Frozen {
                fault,
                role,
                pid,
                until: Instant::now() + draw.stop,
            });
            let ms = draw.stop.as_millis() as u64;
            (FaultKind::Stop { ms }, format!("SIGSTOP for {ms} ms"))
        };
        eprintln!("chaos: {role} (pid {pid}) at tick {tick}: {what}");
        self.faults.push(Fault {
            at_s,
            tick,
            target: role.as_str(),
            pid,
            kind,
            back_at_tick: None,
        });
    }

    fn fault_monitor(&mut self, draw: Draw, at_s: f64, tick: u64) {
        let (kind, pid) = if self.monitors.len() < MONITORS_AT_MOST {
            let Some(program) = &self.monitor else {
                return;
            };
            let started = Command::new(program)
                .args(["--plain", "--run", self.run.as_str(), "--wait", "5"])
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn();
            match started {
                Ok(child) => {
                    let pid = child.id();
                    self.monitors.push(child);
                    (FaultKind::MonitorAttach, pid)
                }
                Err(e) => {
                    eprintln!("chaos: a monitor could not start: {e}");
                    return;
                }
            }
        } else {
            let child = self.monitors.remove(draw.target % self.monitors.len());
            let pid = child.id();
            signal(
                pid,
                if draw.kill {
                    libc::SIGKILL
                } else {
                    libc::SIGTERM
                },
            );
            self.leaving.push(child);
            (FaultKind::MonitorLeave { killed: draw.kill }, pid)
        };
        let what = match kind {
            FaultKind::MonitorLeave { killed: true } => "ended by SIGKILL",
            FaultKind::MonitorLeave { killed: false } => "ended by SIGTERM",
            _ => "attached",
        };
        eprintln!("chaos: monitor (pid {pid}) at tick {tick}: {what}");
        self.faults.push(Fault {
            at_s,
            tick,
            target: "monitor",
            pid,
            kind,
            back_at_tick: None,
        });
    }

    fn thaw_due(&mut self, now: Instant, tick: u64) {
        let (due, waiting): (Vec<Frozen>, Vec<Frozen>) =
            self.frozen.iter().partition(|f| f.until <= now);
        self.frozen = waiting;
        for frozen in due {
            signal(frozen.pid, libc::SIGCONT);
            self.faults[frozen.fault].back_at_tick = Some(tick);
        }
    }

    /// A killed child is back once its slot holds another, running process.
    fn note_restarts(&mut self, set: &ProcessSet, tick: u64) {
        let faults = &mut self.faults;
        self.killed.retain(|killed| {
            let back = set.slots.iter().any(|s| {
                s.role() == killed.role && s.child.pid() != killed.pid && s.child.exit().is_none()
            });
            let let_go = set
                .slots
                .iter()
                .any(|s| s.role() == killed.role && s.let_go);
            if back {
                faults[killed.fault].back_at_tick = Some(tick);
            }
            !back && !let_go
        });
    }

    /// Monitors that have ended are reaped (one that ended by itself attaches no more).
    fn reap_monitors(&mut self) {
        for monitors in [&mut self.monitors, &mut self.leaving] {
            monitors.retain_mut(|child| !matches!(child.try_wait(), Ok(Some(_))));
        }
    }

    /// The soak's end: every stopped child continued, the burst of load ended, every monitor
    /// ended and reaped, the
    /// subscription to the run closed (before the run's files are released); the faults.
    pub fn finish(mut self) -> Vec<Fault> {
        self.thaw_due(Instant::now() + LONGEST_STOP * 2, self.tick);
        self.end_burst(true, self.tick);
        let mut ending: Vec<Child> = self
            .monitors
            .drain(..)
            .chain(self.leaving.drain(..))
            .collect();
        for child in &ending {
            signal(child.id(), libc::SIGTERM);
        }
        let deadline = Instant::now() + Duration::from_secs(3);
        for child in &mut ending {
            while !matches!(child.try_wait(), Ok(Some(_))) && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = child.kill();
            let _ = child.wait();
        }
        self.faults
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_seed_draws_the_same_faults() {
        let options = ChaosOptions {
            seed: 7,
            every_s: (2.0, 5.0),
        };
        let draws = |options| {
            let mut schedule = ChaosSchedule::new(options);
            (0..50).map(|_| schedule.draw(5)).collect::<Vec<_>>()
        };
        let first = draws(options);
        assert_eq!(first, draws(options));
        assert_ne!(first, draws(ChaosOptions { seed: 8, ..options }));
        for draw in &first {
            assert!((2.0..=5.0).contains(&draw.delay.as_secs_f64()), "{draw:?}");
            assert!(draw.target < 5);
            assert!(
                (SHORTEST_STOP..=LONGEST_STOP).contains(&draw.stop),
                "{draw:?}"
            );
        }
        assert!(first.iter().any(|d| d.kill) && first.iter().any(|d| !d.kill));
        for draw in &first {
            assert!(
                (SHORTEST_BURST..=LONGEST_BURST).contains(&draw.burst),
                "{draw:?}"
            );
            assert!((PRESSURE_MIB.0..=PRESSURE_MIB.1).contains(&draw.mib));
        }
        // About one fault in five loads the machine, with CPU load or memory pressure.
        let machine: Vec<&Draw> = first.iter().filter(|d| d.machine).collect();
        assert!((4..=20).contains(&machine.len()), "{} of 50", machine.len());
        assert!(machine.iter().any(|d| d.cpu) && machine.iter().any(|d| !d.cpu));
        assert!(
            (0..5).all(|t| first.iter().any(|d| d.target == t)),
            "every target drawn"
        );
    }

    #[test]
    fn the_interval_is_min_dash_max_seconds() {
        assert_eq!(parse_every("2-5"), Ok((2.0, 5.0)));
        assert_eq!(parse_every("0.5-0.5"), Ok((0.5, 0.5)));
        for bad in ["5-2", "0-1", "2", "a-b", "1-4000", "-1-2"] {
            let error = parse_every(bad).unwrap_err();
            assert!(error.contains(bad) && error.contains("MIN-MAX"), "{error}");
        }
    }
}
