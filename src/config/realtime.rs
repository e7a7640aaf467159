//! The real-time profile of a scenario (`[realtime]`): what the process set asks of the operating
//! system in a real-time run. Every key is optional; lockstep runs and `sim` never apply any.

use serde::{Deserialize, Serialize};

use super::Role;
use super::value::{Invalid, check};

/// Longest spin before a deadline accepted, in µs.
pub const MAX_DEADLINE_SPIN_US: u32 = 1000;

/// Scheduling class of a process's threads (sched(7)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SchedulingClass {
    /// SCHED_OTHER, the default time-sharing class (with `nice`).
    Other,
    /// SCHED_BATCH: time-sharing, never preempts on wake-up.
    Batch,
    /// SCHED_IDLE: runs only when nothing else wants the CPU.
    Idle,
    /// SCHED_FIFO: real-time, runs until it blocks (with `priority`).
    Fifo,
    /// SCHED_RR: real-time, round-robin among equal priorities (with `priority`).
    Rr,
}

impl SchedulingClass {
    pub fn as_str(self) -> &'static str {
        match self {
            SchedulingClass::Other => "other",
            SchedulingClass::Batch => "batch",
            SchedulingClass::Idle => "idle",
            SchedulingClass::Fifo => "fifo",
            SchedulingClass::Rr => "rr",
        }
    }

    /// The real-time classes take a priority, the others a nice value.
    pub fn is_realtime(self) -> bool {
        matches!(self, SchedulingClass::Fifo | SchedulingClass::Rr)
    }
}

/// Longest spin window accepted, in µs.
pub const MAX_SPIN_WINDOW_US: u32 = 5000;

/// How a process of the control loop waits for its input: the controller for pose k, the plant
/// (and the latency harness playing it) for command k.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WaitStrategy {
    /// Sleep until the input's event wakes the process (a scheduler wake-up per input).
    #[default]
    Event,
    /// Poll the input for `spin_window_us` where it is due (the controller: from the window
    /// before the next pose is due, on a timer, until it arrives or as long again after; the
    /// plant: right after sending the pose), then sleep on the event as with `event`.
    Spin,
}

impl WaitStrategy {
    pub fn as_str(self) -> &'static str {
        match self {
            WaitStrategy::Event => "event",
            WaitStrategy::Spin => "spin",
        }
    }
}

/// The processes that wait on the control loop's critical path (the only ones `wait` applies to).
pub const LOOP_PROCESSES: [Role; 2] = [Role::Controller, Role::Plant];

/// What one process of the set asks for (`[realtime.controller]`, `[realtime.plant]`, ...).
/// Each knob left out is left as the process was started.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProcessProfile {
    /// Scheduling class of every thread of the process.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scheduler: Option<SchedulingClass>,
    /// Real-time priority 1-99, with `scheduler = "fifo"` or `"rr"`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub priority: Option<u8>,
    /// Nice value -20 (most favoured) to 19, with `scheduler = "other"` or `"batch"` (or alone).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub nice: Option<i8>,
    /// The CPUs every thread of the process may run on.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cpus: Option<Vec<usize>>,
    /// Timer slack of every thread in ns (prctl PR_SET_TIMERSLACK; the kernel's default is
    /// 50 000): how late the kernel may fire a sleeping thread's timer to batch wake-ups.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub timer_slack_ns: Option<u64>,
    /// How the controller or the plant waits for its input (default `event`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wait: Option<WaitStrategy>,
    /// With `wait = "spin"`: the polling window in µs (see [`WaitStrategy::Spin`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spin_window_us: Option<u32>,
}

impl ProcessProfile {
    /// The spin window when the process waits by spinning (None: it waits on events).
    pub fn spin_window(&self) -> Option<std::time::Duration> {
        match self.wait {
            Some(WaitStrategy::Spin) => Some(std::time::Duration::from_micros(u64::from(
                self.spin_window_us.unwrap_or(0),
            ))),
            _ => None,
        }
    }

    /// Checks `wait` and `spin_window_us` of `[realtime.<process>]` for a loop of `period_s`.
    fn check_wait(&self, process: &str, period_s: f64) -> Result<(), Invalid> {
        let field = |name: &str| format!("realtime.{process}.{name}");
        let spin = self.wait == Some(WaitStrategy::Spin);
        if let Some(wait) = self.wait
            && !LOOP_PROCESSES.iter().any(|role| role.as_str() == process)
        {
            return Err(Invalid {
                field: field("wait"),
                value: format!("\"{}\"", wait.as_str()),
                reason: "only the controller and the plant wait on the loop's critical path".into(),
            });
        }
        match self.spin_window_us {
            None if spin => Err(Invalid {
                field: field("wait"),
                value: "\"spin\"".into(),
                reason: "give the window too: spin_window_us (µs)".into(),
            }),
            Some(us) if !spin => Err(Invalid {
                field: field("spin_window_us"),
                value: us.to_string(),
                reason: "goes with wait = \"spin\"".into(),
            }),
            Some(us)
                if us == 0 || us > MAX_SPIN_WINDOW_US || 2.0 * f64::from(us) * 1e-6 >= period_s =>
            {
                Err(Invalid {
                    field: field("spin_window_us"),
                    value: us.to_string(),
                    reason: format!(
                        "must be from 1 to {MAX_SPIN_WINDOW_US} µs and less than half of timing.period_s"
                    ),
                })
            }
            _ => Ok(()),
        }
    }

    /// Checks the profile of `[realtime.<process>]`.
    pub(super) fn check(&self, process: &str, period_s: f64) -> Result<(), Invalid> {
        self.check_wait(process, period_s)?;
        let field = |name: &str| format!("realtime.{process}.{name}");
        let class = self.scheduler.unwrap_or(SchedulingClass::Other);
        if let Some(priority) = self.priority {
            check(
                &field("priority"),
                priority,
                class.is_realtime(),
                "a priority goes with scheduler = \"fifo\" or \"rr\" (use nice for the others)",
            )?;
            check(
                &field("priority"),
                priority,
                (1..=99).contains(&priority),
                "must be from 1 to 99",
            )?;
        } else {
            check(
                &field("scheduler"),
                format!("\"{}\"", class.as_str()),
                !class.is_realtime(),
                "a real-time class needs a priority (1-99)",
            )?;
        }
        if let Some(nice) = self.nice {
            check(
                &field("nice"),
                nice,
                !class.is_realtime() && class != SchedulingClass::Idle,
                "nice goes with scheduler = \"other\" or \"batch\"",
            )?;
            check(
                &field("nice"),
                nice,
                (-20..=19).contains(&nice),
                "must be from -20 to 19",
            )?;
        }
        if let Some(cpus) = &self.cpus {
            check(
                &field("cpus"),
                "[]",
                !cpus.is_empty(),
                "name at least one CPU (leave the key out for all)",
            )?;
            let beyond = cpus.iter().find(|&&c| c >= libc::CPU_SETSIZE as usize);
            check(
                &field("cpus"),
                beyond.map_or(String::new(), usize::to_string),
                beyond.is_none(),
                &format!("CPU numbers go from 0 to {}", libc::CPU_SETSIZE - 1),
            )?;
        }
        if let Some(slack) = self.timer_slack_ns {
            check(
                &field("timer_slack_ns"),
                slack,
                (1..=1_000_000_000).contains(&slack),
                "must be from 1 ns to 1 s",
            )?;
        }
        Ok(())
    }
}
