//! What this machine is, as far as the loop's timing goes: a timing figure holds for the machine
//! it was measured on, so every report names it (`summary.json`'s and the latency harness's
//! `machine`). Read from /proc and /sys; what cannot be read is left out, never guessed.

use serde::Serialize;

/// The facts a latency figure depends on.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MachineFacts {
    /// `model name` of the first CPU in /proc/cpuinfo.
    pub cpu_model: Option<String>,
    pub cpus_online: usize,
    /// The CPU says it runs under a hypervisor (the `hypervisor` flag).
    pub virtualised: bool,
    /// `/sys/hypervisor/type` or the DMI product name, where the machine tells.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hypervisor: Option<String>,
    /// The cpuidle driver (`none`: the CPUs have no idle states to keep them out of, and
    /// `cpu_dma_latency_us` changes nothing).
    pub cpuidle_driver: Option<String>,
    /// The idle states of CPU 0, by name.
    pub cpuidle_states: Vec<String>,
    /// `uname -r`.
    pub kernel: Option<String>,
    /// The kernel is PREEMPT_RT.
    pub preempt_rt: bool,
    /// RLIMIT_RTPRIO and RLIMIT_MEMLOCK (soft), None when unlimited.
    pub rtprio_limit: Option<u64>,
    pub memlock_limit_kib: Option<u64>,
}

fn read(path: &str) -> Option<String> {
    std::fs::read_to_string(path)
        .ok()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
}

fn soft_limit(resource: libc::__rlimit_resource_t) -> Option<u64> {
    let mut limit = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes the rlimit we own.
    let ok = unsafe { libc::getrlimit(resource, &mut limit) } == 0;
    (ok && limit.rlim_cur != libc::RLIM_INFINITY).then_some(limit.rlim_cur)
}

impl MachineFacts {
    pub fn read() -> Self {
        let cpuinfo = read("/proc/cpuinfo").unwrap_or_default();
        let field = |name: &str| {
            cpuinfo.lines().find_map(|line| {
                let (key, value) = line.split_once(':')?;
                (key.trim() == name).then(|| value.trim().to_string())
            })
        };
        let virtualised = field("flags").is_some_and(|f| f.split(' ').any(|x| x == "hypervisor"));
        let mut cpuidle_states: Vec<String> = (0..16)
            .map_while(|i| {
                read(&format!(
                    "/sys/devices/system/cpu/cpu0/cpuidle/state{i}/name"
                ))
            })
            .collect();
        cpuidle_states.dedup();
        let version = read("/proc/sys/kernel/version").unwrap_or_default();
        MachineFacts {
            cpu_model: field("model name"),
            // Online on the machine, not in this process's affinity mask (a pinned process sees one).
            // SAFETY: sysconf has no preconditions.
            cpus_online: usize::try_from(unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) })
                .unwrap_or(0),
            virtualised,
            hypervisor: read("/sys/hypervisor/type")
                .or_else(|| read("/sys/class/dmi/id/product_name")),
            cpuidle_driver: read("/sys/devices/system/cpu/cpuidle/current_driver"),
            cpuidle_states,
            kernel: read("/proc/sys/kernel/osrelease"),
            preempt_rt: read("/sys/kernel/realtime").as_deref() == Some("1")
                || version.contains("PREEMPT_RT"),
            rtprio_limit: soft_limit(libc::RLIMIT_RTPRIO),
            memlock_limit_kib: soft_limit(libc::RLIMIT_MEMLOCK).map(|b| b / 1024),
        }
    }

    /// One line: "AMD EPYC, 2 CPUs, virtualised, cpuidle none, kernel 6.18.44, not PREEMPT_RT".
    pub fn line(&self) -> String {
        let unknown = || "?".to_string();
        format!(
            "{}, {} CPUs, {}{}, cpuidle {}{}, kernel {}, {}PREEMPT_RT, rtprio limit {}, memlock limit {}",
            self.cpu_model.clone().unwrap_or_else(unknown),
            self.cpus_online,
            if self.virtualised {
                "virtualised"
            } else {
                "bare metal"
            },
            self.hypervisor
                .as_ref()
                .map_or(String::new(), |h| format!(" ({h})")),
            self.cpuidle_driver.clone().unwrap_or_else(unknown),
            if self.cpuidle_states.is_empty() {
                String::new()
            } else {
                format!(" [{}]", self.cpuidle_states.join(", "))
            },
            self.kernel.clone().unwrap_or_else(unknown),
            if self.preempt_rt { "" } else { "not " },
            self.rtprio_limit
                .map_or("unlimited".to_string(), |l| l.to_string()),
            self.memlock_limit_kib
                .map_or("unlimited".to_string(), |l| format!("{l} KiB")),
        )
    }
}

/// The machine's CPU time so far, all CPUs together, from the first line of /proc/stat (clock
/// ticks): how much of it the hypervisor gave to someone else (steal) while a figure was taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CpuTimes {
    total: u64,
    steal: u64,
}

impl CpuTimes {
    pub fn read() -> Option<Self> {
        Self::parse(&std::fs::read_to_string("/proc/stat").ok()?)
    }

    /// `cpu  user nice system idle iowait irq softirq steal guest guest_nice` (proc(5)); guest
    /// time is counted in user already.
    fn parse(stat: &str) -> Option<Self> {
        let line = stat.lines().next()?.strip_prefix("cpu ")?;
        let fields: Vec<u64> = line
            .split_whitespace()
            .map(|f| f.parse().ok())
            .collect::<Option<_>>()?;
        let steal = *fields.get(7)?;
        Some(CpuTimes {
            total: fields.iter().take(8).sum(),
            steal,
        })
    }

    /// Steal since `earlier`, in % of all CPUs' time (None when no time passed).
    pub fn steal_percent_since(&self, earlier: &CpuTimes) -> Option<f64> {
        let total = self.total.checked_sub(earlier.total).filter(|&t| t > 0)?;
        let steal = self.steal.checked_sub(earlier.steal)?;
        Some(100.0 * steal as f64 / total as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steal_is_the_eighth_column_over_the_first_eight() {
        let before = CpuTimes::parse("cpu  100 0 50 800 10 0 5 35 7 0\ncpu0 1 2 3\n").unwrap();
        let after = CpuTimes::parse("cpu  150 0 70 900 10 0 5 45 9 0\n").unwrap();
        assert_eq!(
            before,
            CpuTimes {
                total: 1000,
                steal: 35
            }
        );
        // 180 ticks passed, 10 of them stolen.
        let percent = after.steal_percent_since(&before).unwrap();
        assert!((percent - 100.0 * 10.0 / 180.0).abs() < 1e-12);
        assert_eq!(before.steal_percent_since(&before), None);
        assert_eq!(CpuTimes::parse("intr 1 2 3"), None);
        assert!(CpuTimes::read().is_some());
    }

    #[test]
    fn the_facts_of_this_machine_are_read_and_named() {
        let facts = MachineFacts::read();
        assert!(facts.cpus_online >= 1);
        assert!(facts.kernel.is_some(), "{facts:?}");
        let line = facts.line();
        assert!(line.contains(facts.kernel.as_deref().unwrap()), "{line}");
        assert!(line.contains("PREEMPT_RT"), "{line}");
    }
}
