//! `latency --tune`: the real-time profiles worth trying on this machine, and the choice among
//! them once measured. A profile's worth depends on the machine (a knob that helps on one guest
//! harms on another), so nothing here ranks them in advance: every candidate is measured in the
//! same session and the one with the lowest round trip at p99 (then p50) that missed no deadline
//! wins.

use serde::Serialize;

use crate::config::{ProcessProfile, RealtimeConfig, Scenario, SchedulingClass, WaitStrategy};
use crate::run::stats::Percentiles;

/// One profile to measure: the scenario's `[realtime]` with its knobs replaced.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// What it is, in a few words (a row of the table).
    pub name: String,
    pub realtime: RealtimeConfig,
}

/// The spin windows tried, in µs; those a period cannot hold or the CPU budget cannot pay for
/// are left out.
pub const SPIN_WINDOWS_US: [u32; 5] = [50, 100, 200, 400, 800];

/// The scenario's profile without its knobs: what the loop's processes do as they were started.
/// What is not a knob of the loop's timing stays (misses before braking, lockstep's timeout, the
/// reference's, logger's and bridge's profiles, which the latency harness does not run).
pub fn without_knobs(base: &RealtimeConfig) -> RealtimeConfig {
    RealtimeConfig {
        cpu_dma_latency_us: None,
        lock_memory: false,
        deadline_spin_us: 0,
        plant: ProcessProfile::default(),
        controller: ProcessProfile::default(),
        ..base.clone()
    }
}

/// The plant on the first CPU, the controller on the second: neither spinner ever waits for the
/// other's CPU.
fn pinned_apart(mut realtime: RealtimeConfig) -> RealtimeConfig {
    realtime.plant.cpus = Some(vec![0]);
    realtime.controller.cpus = Some(vec![1]);
    realtime
}

/// Both loop processes waiting by spinning for `window_us`, timers as exact as they go.
fn spinning(mut realtime: RealtimeConfig, window_us: u32) -> RealtimeConfig {
    for profile in [&mut realtime.plant, &mut realtime.controller] {
        profile.wait = Some(WaitStrategy::Spin);
        profile.spin_window_us = Some(window_us);
        profile.timer_slack_ns = Some(1);
    }
    realtime
}

/// The plant SCHED_FIFO and the controller at nice −20: a spinner that other work on its CPU
/// cannot preempt for a time slice (without a class, a busy CPU's other task takes it away for
/// milliseconds).
fn favoured(mut realtime: RealtimeConfig) -> RealtimeConfig {
    realtime.plant.scheduler = Some(SchedulingClass::Fifo);
    realtime.plant.priority = Some(50);
    realtime.controller.nice = Some(-20);
    realtime
}

/// The candidates for a loop of `period_s` on a machine of `cpus` CPUs: no knob at all, the
/// scenario's own profile, each system knob alone, and the spin windows whose polling costs each
/// process at most `cpu_budget_percent` of a CPU (a window of W per period P costs about W/P
/// while the input comes in time), pinned apart where there are two CPUs, each also with the
/// plant FIFO and the controller at nice −20 (what holds when other work keeps the CPUs busy),
/// plus one window unpinned to show what the pinning buys.
pub fn candidates(
    base: &RealtimeConfig,
    period_s: f64,
    cpus: usize,
    cpu_budget_percent: f64,
) -> Vec<Candidate> {
    let off = without_knobs(base);
    let with = |name: &str, edit: &dyn Fn(&mut RealtimeConfig)| {
        let mut realtime = off.clone();
        edit(&mut realtime);
        Candidate {
            name: name.to_string(),
            realtime,
        }
    };
    let mut list = vec![Candidate {
        name: "off (no knob)".into(),
        realtime: off.clone(),
    }];
    if *base != off {
        list.push(Candidate {
            name: "the scenario's profile".into(),
            realtime: base.clone(),
        });
    }
    list.push(with("cpu_dma_latency_us = 0", &|r| {
        r.cpu_dma_latency_us = Some(0)
    }));
    list.push(with("plant fifo:50", &|r| {
        r.plant.scheduler = Some(SchedulingClass::Fifo);
        r.plant.priority = Some(50);
    }));
    list.push(with("controller nice -20", &|r| {
        r.controller.nice = Some(-20)
    }));
    list.push(with("timer_slack_ns = 1", &|r| {
        r.plant.timer_slack_ns = Some(1);
        r.controller.timer_slack_ns = Some(1);
    }));
    let apart = cpus >= 2;
    if apart {
        list.push(with("pinned apart (plant 0, controller 1)", &|r| {
            *r = pinned_apart(r.clone())
        }));
    }
    let affordable: Vec<u32> = SPIN_WINDOWS_US
        .into_iter()
        .filter(|&us| {
            let share = f64::from(us) * 1e-6 / period_s;
            2.0 * f64::from(us) * 1e-6 < period_s && 100.0 * share <= cpu_budget_percent
        })
        .collect();
    let placed = |realtime: RealtimeConfig| match apart {
        true => pinned_apart(realtime),
        false => realtime,
    };
    let placement = if apart { ", pinned apart" } else { "" };
    for &us in &affordable {
        list.push(Candidate {
            name: format!("spin {us} µs{placement}"),
            realtime: placed(spinning(off.clone(), us)),
        });
    }
    for &us in &affordable {
        list.push(Candidate {
            name: format!("spin {us} µs{placement}, fifo/nice"),
            realtime: placed(favoured(spinning(off.clone(), us))),
        });
    }
    if apart && let Some(&us) = affordable.get(affordable.len() / 2) {
        list.push(Candidate {
            name: format!("spin {us} µs, unpinned"),
            realtime: spinning(off, us),
        });
    }
    list
}

/// One candidate as measured.
#[derive(Debug, Clone, Serialize)]
pub struct Measured {
    pub name: String,
    pub round_trip_us: Option<Percentiles>,
    pub deadline_misses: u64,
    pub unanswered_ticks: u64,
    /// CPU time of the harness (playing the plant) and of the controller over the candidate's
    /// run, in % of one CPU.
    pub harness_cpu_percent: f64,
    pub controller_cpu_percent: f64,
    /// The knobs that did not take effect (not root, no such CPU, ...).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub not_applied: Vec<String>,
    /// CPU time the hypervisor gave to others meanwhile, in % of all CPUs' time.
    pub steal_percent: Option<f64>,
}

/// The candidate to keep: every tick answered in time, every knob applied, then the lowest round
/// trip at p99, then at p50.
pub fn best(measured: &[Measured]) -> Option<usize> {
    measured
        .iter()
        .enumerate()
        .filter(|(_, m)| m.deadline_misses == 0 && m.unanswered_ticks == 0)
        .filter(|(_, m)| m.not_applied.is_empty())
        .filter_map(|(i, m)| Some((i, m.round_trip_us?)))
        .min_by(|(_, a), (_, b)| a.p99.total_cmp(&b.p99).then(a.p50.total_cmp(&b.p50)))
        .map(|(i, _)| i)
}

/// The `[realtime]` block of `realtime`, as a scenario file takes it (and checked to load as one).
pub fn realtime_block(realtime: &RealtimeConfig) -> Result<String, String> {
    #[derive(Serialize)]
    struct Block<'a> {
        realtime: &'a RealtimeConfig,
    }
    toml::to_string(&Block { realtime }).map_err(|e| format!("the [realtime] block: {e}"))
}

/// `scenario` with `realtime` as its profile, as the text of a scenario file.
pub fn scenario_text(scenario: &Scenario, realtime: &RealtimeConfig) -> Result<String, String> {
    let mut candidate = scenario.clone();
    candidate.realtime = realtime.clone();
    candidate
        .resolved_text(scenario.seed)
        .map_err(|e| format!("a candidate's scenario: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> Scenario {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/paper.toml");
        Scenario::load(std::path::Path::new(path)).unwrap()
    }

    fn measured(name: &str, p50: f64, p99: f64, misses: u64) -> Measured {
        Measured {
            name: name.into(),
            round_trip_us: Some(Percentiles {
                count: 1000,
                p50,
                p90: p99,
                p99,
                p999: p99,
                max: p99,
            }),
            deadline_misses: misses,
            unanswered_ticks: 0,
            harness_cpu_percent: 1.0,
            controller_cpu_percent: 1.0,
            not_applied: vec![],
            steal_percent: None,
        }
    }

    #[test]
    fn the_candidates_span_off_the_scenario_each_knob_and_the_affordable_windows() {
        let scenario = paper();
        let list = candidates(&scenario.realtime, 0.01, 2, 5.0);
        let names: Vec<&str> = list.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "off (no knob)",
                "the scenario's profile",
                "cpu_dma_latency_us = 0",
                "plant fifo:50",
                "controller nice -20",
                "timer_slack_ns = 1",
                "pinned apart (plant 0, controller 1)",
                "spin 50 µs, pinned apart",
                "spin 100 µs, pinned apart",
                "spin 200 µs, pinned apart",
                "spin 400 µs, pinned apart",
                "spin 50 µs, pinned apart, fifo/nice",
                "spin 100 µs, pinned apart, fifo/nice",
                "spin 200 µs, pinned apart, fifo/nice",
                "spin 400 µs, pinned apart, fifo/nice",
                "spin 200 µs, unpinned",
            ]
        );
        // 800 µs a tick of 10 ms is 8 % of a CPU: over the budget.
        assert_eq!(list[0].realtime, without_knobs(&scenario.realtime));
        assert_eq!(list[0].realtime.plant, ProcessProfile::default());
        assert_eq!(list[1].realtime, scenario.realtime);
        let spin = &list[9].realtime;
        assert_eq!(spin.controller.spin_window_us, Some(200));
        assert_eq!(spin.plant.cpus, Some(vec![0]));
        assert_eq!(spin.controller.cpus, Some(vec![1]));
        let favoured = &list[13].realtime;
        assert_eq!(favoured.plant.scheduler, Some(SchedulingClass::Fifo));
        assert_eq!(favoured.controller.nice, Some(-20));
        assert_eq!(favoured.controller.spin_window_us, Some(200));
        assert_eq!(favoured.controller.cpus, Some(vec![1]));
        assert_eq!(list[15].realtime.plant.cpus, None);
        // What is not a knob stays the scenario's.
        assert!(list.iter().all(|c| {
            c.realtime.max_consecutive_misses == scenario.realtime.max_consecutive_misses
                && c.realtime.bridge == scenario.realtime.bridge
        }));
    }

    #[test]
    fn a_fast_loop_on_one_cpu_gets_short_windows_and_no_pinning() {
        let scenario = paper();
        let list = candidates(&scenario.realtime, 0.001, 1, 20.0);
        let names: Vec<&str> = list.iter().map(|c| c.name.as_str()).collect();
        assert!(!names.iter().any(|n| n.contains("pinned")), "{names:?}");
        // 1 ms: a window must be under 500 µs, and 200 µs is the budget's 20 %.
        assert_eq!(
            names[names.len() - 6..],
            [
                "spin 50 µs",
                "spin 100 µs",
                "spin 200 µs",
                "spin 50 µs, fifo/nice",
                "spin 100 µs, fifo/nice",
                "spin 200 µs, fifo/nice"
            ]
        );
    }

    #[test]
    fn every_candidate_is_a_valid_scenario() {
        let scenario = paper();
        let dir = tempfile::tempdir().unwrap();
        for candidate in candidates(&scenario.realtime, scenario.timing.period_s, 2, 10.0) {
            let path = dir.path().join("candidate.toml");
            std::fs::write(
                &path,
                scenario_text(&scenario, &candidate.realtime).unwrap(),
            )
            .unwrap();
            let loaded = Scenario::load(&path).unwrap();
            assert_eq!(loaded.realtime, candidate.realtime, "{}", candidate.name);
        }
    }

    #[test]
    fn the_block_pastes_into_a_scenario() {
        let scenario = paper();
        let list = candidates(&scenario.realtime, 0.01, 2, 5.0);
        let block = realtime_block(&list[9].realtime).unwrap();
        assert!(block.starts_with("[realtime]\n"), "{block}");
        let original =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/paper.toml"))
                .unwrap();
        // The scenario up to its [realtime], the block, then the rest from [supervision].
        let (head, rest) = original.split_once("[realtime]").unwrap();
        let (_, tail) = rest.split_once("[supervision]").unwrap();
        let pasted = format!("{head}{block}\n[supervision]{tail}");
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("pasted.toml");
        std::fs::write(&path, pasted).unwrap();
        assert_eq!(Scenario::load(&path).unwrap().realtime, list[9].realtime);
    }

    #[test]
    fn the_best_answered_every_tick_and_has_the_lowest_p99_then_p50() {
        let mut rows = vec![
            measured("off", 60.0, 150.0, 0),
            measured("missed one", 10.0, 20.0, 1),
            measured("spin", 30.0, 45.0, 0),
            measured("spin, lower p50", 25.0, 45.0, 0),
        ];
        assert_eq!(best(&rows), Some(3));
        rows[3].not_applied = vec!["controller.cpus".into()];
        assert_eq!(best(&rows), Some(2));
        rows[2].unanswered_ticks = 1;
        assert_eq!(best(&rows), Some(0));
        rows[0].round_trip_us = None;
        assert_eq!(best(&rows), None);
    }
}
