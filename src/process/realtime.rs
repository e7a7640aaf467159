//! Applying a scenario's real-time profile (`[realtime]`) to this machine, and saying what took
//! effect. Each knob reports what was asked, whether it took effect and, when not, why (e.g.
//! `EPERM: Operation not permitted`); a knob that cannot take effect never fails a run.
//!
//! - [`apply_process_profile`]: by each process of the set to itself, for every one of its
//!   threads (threads created later inherit it): memory lock, scheduling class, CPUs, timer slack
//! - [`DmaLatencyHold`]: by the supervisor (and the latency harness), for the whole run

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Write;

use serde::{Deserialize, Serialize};

use crate::config::{ProcessProfile, RealtimeConfig, SchedulingClass};

/// What became of one knob.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KnobReport {
    pub requested: String,
    pub applied: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

impl KnobReport {
    fn from_result(requested: String, result: Result<(), String>) -> Self {
        let reason = result.err();
        KnobReport {
            requested,
            applied: reason.is_none(),
            reason,
        }
    }

    /// `name=value ok` or `name=value NOT APPLIED (reason)`, for the supervisor's start line.
    pub fn describe(&self, name: &str) -> String {
        match &self.reason {
            None => format!("{name}={} ok", self.requested),
            Some(reason) => format!("{name}={} NOT APPLIED ({reason})", self.requested),
        }
    }
}

/// The knobs one process applied, by name.
pub type ProcessReport = BTreeMap<String, KnobReport>;

/// The prefix of the line a process of the set prints on stdout, before `ready`, with its report
/// as JSON (the supervisor collects it for `summary.json`).
pub const REPORT_PREFIX: &str = "realtime: ";

/// The outcome of a syscall on one thread: Ok, or the last OS error as
/// `EPERM: Operation not permitted`. A thread that has ended meanwhile (ESRCH) is no failure.
fn thread_result(done: bool) -> Result<(), String> {
    if done || std::io::Error::last_os_error().raw_os_error() == Some(libc::ESRCH) {
        Ok(())
    } else {
        Err(os_error())
    }
}

/// The last OS error as `EPERM: Operation not permitted`.
fn os_error() -> String {
    let error = std::io::Error::last_os_error();
    let name = match error.raw_os_error() {
        Some(libc::EPERM) => "EPERM",
        Some(libc::EACCES) => "EACCES",
        Some(libc::EINVAL) => "EINVAL",
        Some(libc::ENOENT) => "ENOENT",
        Some(libc::ENOMEM) => "ENOMEM",
        Some(libc::ESRCH) => "ESRCH",
        _ => "error",
    };
    let text = error.to_string();
    let text = text.split(" (os error").next().unwrap_or(&text);
    format!("{name}: {text}")
}

/// The ids of this process's threads.
fn thread_ids() -> Result<Vec<libc::pid_t>, String> {
    let entries =
        std::fs::read_dir("/proc/self/task").map_err(|e| format!("/proc/self/task: {e}"))?;
    Ok(entries
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse().ok())
        .collect())
}

/// Applies `apply` to every thread; the first failure is the reason.
fn for_every_thread(apply: impl Fn(libc::pid_t) -> Result<(), String>) -> Result<(), String> {
    thread_ids()?.into_iter().try_for_each(apply)
}

fn lock_memory() -> Result<(), String> {
    // SAFETY: plain syscall with flag arguments.
    let done = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0;
    if done { Ok(()) } else { Err(os_error()) }
}

fn set_scheduler(class: SchedulingClass, priority: Option<u8>) -> Result<(), String> {
    let policy = match class {
        SchedulingClass::Other => libc::SCHED_OTHER,
        SchedulingClass::Batch => libc::SCHED_BATCH,
        SchedulingClass::Idle => libc::SCHED_IDLE,
        SchedulingClass::Fifo => libc::SCHED_FIFO,
        SchedulingClass::Rr => libc::SCHED_RR,
    };
    let param = libc::sched_param {
        sched_priority: priority.map_or(0, i32::from),
    };
    for_every_thread(|tid| {
        // SAFETY: sched_setscheduler on a thread of our own with a valid param.
        thread_result(unsafe { libc::sched_setscheduler(tid, policy, &param) } == 0)
    })
}

fn set_nice(nice: i8) -> Result<(), String> {
    for_every_thread(|tid| {
        // SAFETY: setpriority on a thread of our own.
        let done =
            unsafe { libc::setpriority(libc::PRIO_PROCESS, tid as libc::id_t, i32::from(nice)) }
                == 0;
        if done { Ok(()) } else { Err(os_error()) }
    })
}

fn set_cpus(cpus: &[usize]) -> Result<(), String> {
    let online = std::thread::available_parallelism().map_or(1, |n| n.get());
    // SAFETY: an all-zero cpu_set_t is the empty set; CPU_SET stays within CPU_SETSIZE (checked
    // by the config).
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    for &cpu in cpus {
        unsafe { libc::CPU_SET(cpu, &mut set) };
    }
    for_every_thread(|tid| {
        // SAFETY: sched_setaffinity on a thread of our own with a set of the right size.
        let size = std::mem::size_of::<libc::cpu_set_t>();
        thread_result(unsafe { libc::sched_setaffinity(tid, size, &set) } == 0)
            .map_err(|e| format!("{e} (this machine has {online} CPUs)"))
    })
}

fn set_timer_slack(slack_ns: u64) -> Result<(), String> {
    for_every_thread(|tid| {
        // /proc/<tid> reaches any thread of ours (the task/ folders have no timerslack_ns).
        let path = format!("/proc/{tid}/timerslack_ns");
        match std::fs::write(&path, slack_ns.to_string()) {
            // The thread has ended meanwhile.
            Err(e)
                if e.kind() == std::io::ErrorKind::NotFound
                    && !std::path::Path::new(&format!("/proc/{tid}")).exists() =>
            {
                Ok(())
            }
            result => result.map_err(|e| format!("{path}: {e}")),
        }
    })
}

/// Applies the profile of process `name` to this process (all its threads) and reports each
/// knob it asks for; warns once on stderr for each one that did not take effect.
pub fn apply_process_profile(realtime: &RealtimeConfig, name: &str) -> ProcessReport {
    let mut report = ProcessReport::new();
    if realtime.lock_memory {
        report.insert(
            "lock_memory".into(),
            KnobReport::from_result("true".into(), lock_memory()),
        );
    }
    let default = ProcessProfile::default();
    let profile = realtime.profile(name).unwrap_or(&default);
    if let Some(class) = profile.scheduler {
        let requested = match profile.priority {
            Some(priority) => format!("{}:{priority}", class.as_str()),
            None => class.as_str().to_string(),
        };
        report.insert(
            "scheduler".into(),
            KnobReport::from_result(requested, set_scheduler(class, profile.priority)),
        );
    }
    if let Some(nice) = profile.nice {
        report.insert(
            "nice".into(),
            KnobReport::from_result(nice.to_string(), set_nice(nice)),
        );
    }
    if let Some(cpus) = &profile.cpus {
        let requested = format!("{cpus:?}");
        report.insert(
            "cpus".into(),
            KnobReport::from_result(requested, set_cpus(cpus)),
        );
    }
    if let Some(slack) = profile.timer_slack_ns {
        report.insert(
            "timer_slack_ns".into(),
            KnobReport::from_result(slack.to_string(), set_timer_slack(slack)),
        );
    }
    // Not a system knob: the process's own way of waiting, which always takes effect.
    if let Some(window) = profile.spin_window() {
        report.insert(
            "wait".into(),
            KnobReport::from_result(format!("spin:{}us", window.as_micros()), Ok(())),
        );
    }
    for (knob, outcome) in &report {
        if let Some(reason) = &outcome.reason {
            eprintln!(
                "{name}: real-time knob {knob} = {} did not take effect ({reason}); going on without it",
                outcome.requested
            );
        }
    }
    report
}

/// The path of the PM QoS interface that keeps CPUs out of deep idle states while held open.
pub const CPU_DMA_LATENCY: &str = "/dev/cpu_dma_latency";

/// Holds `/dev/cpu_dma_latency` at a value for as long as it lives (closing the file releases
/// the request): CPUs then never enter an idle state slower to leave than that.
pub struct DmaLatencyHold {
    _file: Option<File>,
    pub report: KnobReport,
}

impl DmaLatencyHold {
    /// Requests `us` µs; a request that cannot be made is reported (and warned about), not fatal.
    pub fn hold(us: u32, who: &str) -> Self {
        let result = File::options()
            .write(true)
            .open(CPU_DMA_LATENCY)
            .and_then(|mut file| {
                // The interface takes a binary i32 (or hex text); binary is the documented form.
                file.write_all(&(us as i32).to_ne_bytes())?;
                Ok(file)
            })
            .map_err(|e| {
                let text = e.to_string();
                let text = text.split(" (os error").next().unwrap_or(&text).to_string();
                let name = match e.raw_os_error() {
                    Some(libc::EACCES) => "EACCES: ",
                    Some(libc::EPERM) => "EPERM: ",
                    Some(libc::ENOENT) => "ENOENT: ",
                    _ => "",
                };
                format!("{name}{text} ({CPU_DMA_LATENCY})")
            });
        let (file, reason) = match result {
            Ok(file) => (Some(file), None),
            Err(reason) => {
                eprintln!(
                    "{who}: real-time knob cpu_dma_latency_us = {us} did not take effect ({reason}); going on without it"
                );
                (None, Some(reason))
            }
        };
        DmaLatencyHold {
            _file: file,
            report: KnobReport {
                requested: us.to_string(),
                applied: reason.is_none(),
                reason,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn profile(toml_text: &str) -> RealtimeConfig {
        toml::from_str(toml_text).unwrap()
    }

    #[test]
    fn an_empty_profile_asks_for_nothing() {
        assert!(apply_process_profile(&RealtimeConfig::default(), "controller").is_empty());
    }

    #[test]
    fn a_cpu_that_does_not_exist_is_reported_not_fatal() {
        let realtime = profile("[controller]\ncpus = [1000]\n");
        // Run in a thread of its own so that the test process's affinity is left alone.
        let report = std::thread::spawn(move || apply_process_profile(&realtime, "controller"))
            .join()
            .unwrap();
        let cpus = &report["cpus"];
        assert_eq!(cpus.requested, "[1000]");
        assert!(!cpus.applied);
        assert!(
            cpus.reason.as_deref().unwrap().starts_with("EINVAL"),
            "{cpus:?}"
        );
    }

    #[test]
    fn knobs_report_what_was_asked() {
        // Setting the class our threads already have, and a timer slack, works without privileges.
        let realtime = profile("[plant]\nscheduler = \"other\"\ntimer_slack_ns = 54321\n");
        let report = apply_process_profile(&realtime, "plant");
        // SAFETY: gettid has no arguments and cannot fail.
        let tid = unsafe { libc::gettid() };
        let slack = std::fs::read_to_string(format!("/proc/{tid}/timerslack_ns")).unwrap();
        assert_eq!(slack.trim(), "54321", "this thread's timer slack");
        assert_eq!(
            report["scheduler"],
            KnobReport {
                requested: "other".into(),
                applied: true,
                reason: None
            }
        );
        assert!(report["timer_slack_ns"].applied, "{report:?}");
    }

    #[test]
    fn a_report_describes_itself_in_one_phrase() {
        let failed = KnobReport {
            requested: "fifo:50".into(),
            applied: false,
            reason: Some("EPERM: Operation not permitted".into()),
        };
        assert_eq!(
            failed.describe("scheduler"),
            "scheduler=fifo:50 NOT APPLIED (EPERM: Operation not permitted)"
        );
    }
}
