//! A stalled controller, in one process (`neuroadaptive::run::stall`: the inputs a real stall
//! gives, the plant holding then braking): silent for 0.3, 1 and 2 s at three moments (before the
//! model change, right after it, late), frozen-and-thawed or killed-and-restarted from its
//! checkpoint, five seeds, the EKF and the UKF. The estimator never learns from the stale pair,
//! and with `[controller.limits]` every run stays bounded with every command inside the limits.
//! With a standby serving over the freeze, a controller that catches up on the ticks it missed
//! switches back within the law's own steps. The real binaries are frozen in `tests/realtime.rs`.

use neuroadaptive::config::{CommandLimits, Scenario};
use neuroadaptive::paper::control::{ControlOutput, Controller, TickInput};
use neuroadaptive::paper::flags;
use neuroadaptive::run::stall::{self, Recovery, Stall, StallTick};

const SEEDS: std::ops::Range<u64> = 0..5;
const LENGTHS_S: [f64; 3] = [0.3, 1.0, 2.0];
const MOMENTS_S: [f64; 3] = [8.0, 12.6, 20.0];
const LIMITS: CommandLimits = CommandLimits { v: 3.0, w: 3.0 };

fn scenario(file: &str, limits: Option<CommandLimits>) -> Scenario {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("configs")
        .join(file);
    let mut scenario = Scenario::load(&path).unwrap();
    scenario.controller.limits = limits;
    scenario
}

fn checked(c: &mut Controller, input: &TickInput) -> ControlOutput {
    c.step_at(input)
}

/// The step as it was before the controller checked its pairs: every tick taken as the one
/// after the last, with the last command applied as sent.
fn trusting(c: &mut Controller, input: &TickInput) -> ControlOutput {
    c.step(&input.pose, &input.reference)
}

fn stalls() -> Vec<Stall> {
    let mut all = Vec::new();
    for recovery in [Recovery::Thawed, Recovery::Restarted] {
        for length in LENGTHS_S {
            for at in MOMENTS_S {
                all.push(Stall {
                    from: (at / 0.01_f64).round() as u64,
                    ticks: (length / 0.01_f64).round() as u64,
                    recovery,
                    standby: false,
                });
            }
        }
    }
    all
}

#[test]
fn with_limits_every_stall_stays_bounded_inside_the_limits_ekf_and_ukf() {
    for file in ["paper.toml", "ukf.toml"] {
        let scenario = scenario(file, Some(LIMITS));
        for seed in SEEDS {
            let undisturbed = stall::run(&scenario, seed, None, &mut checked);
            for stall in stalls() {
                let ticks = stall::run(&scenario, seed, Some(stall), &mut checked);
                let report = stall::report(&scenario, &stall, &ticks, &undisturbed);
                let case = format!("{file} seed {seed} {stall:?}: {report:?}");
                assert!(report.bounded, "{case}");
                assert!(
                    report.after_stall.0 <= LIMITS.v && report.after_stall.1 <= LIMITS.w,
                    "{case}"
                );
                assert!(report.recovery_ticks.is_some(), "{case}: never recovered");
                // The first answered tick after a thaw learns nothing; the ones after it do.
                let end = (stall.from + stall.ticks) as usize;
                if stall.recovery == Recovery::Thawed {
                    assert_ne!(ticks[end].flags & flags::LEARNING_SKIPPED, 0, "{case}");
                }
                assert!(
                    ticks[end + 1..]
                        .iter()
                        .all(|t| t.flags & flags::LEARNING_SKIPPED == 0),
                    "{case}"
                );
            }
        }
    }
}

#[test]
fn a_short_stall_stays_within_the_undisturbed_experiments_envelope() {
    // A 0.3 s freeze. The envelope: the largest |v| and |w| the undisturbed runs of these seeds
    // command after their first second (one seed's own can be a few per cent below what its
    // stall needs; a restart, from a checkpoint up to 100 ms older, needs up to 4 % more |w|:
    // inside the limits, which the test above checks).
    let scenario = scenario("paper.toml", Some(LIMITS));
    let undisturbed: Vec<_> = SEEDS
        .map(|seed| stall::run(&scenario, seed, None, &mut checked))
        .collect();
    let mut reports = Vec::new();
    for (seed, clean) in SEEDS.zip(&undisturbed) {
        let short_freezes = stalls()
            .into_iter()
            .filter(|s| s.ticks == 30 && s.recovery == Recovery::Thawed);
        for stall in short_freezes {
            let ticks = stall::run(&scenario, seed, Some(stall), &mut checked);
            reports.push((seed, stall, stall::report(&scenario, &stall, &ticks, clean)));
        }
    }
    let envelope = reports.iter().fold((0.0f64, 0.0f64), |(v, w), (_, _, r)| {
        (v.max(r.envelope.0), w.max(r.envelope.1))
    });
    for (seed, stall, report) in &reports {
        assert!(
            report.after_stall.0 <= envelope.0 && report.after_stall.1 <= envelope.1,
            "seed {seed} {stall:?}: {report:?}, envelope {envelope:?}"
        );
    }
}

/// The largest |v| over ticks `range` of a run.
fn largest_v(ticks: &[StallTick], range: std::ops::Range<usize>) -> f64 {
    ticks[range.start.min(ticks.len())..range.end.min(ticks.len())]
        .iter()
        .fold(0.0, |m, t| m.max(t.applied.v.abs()))
}

#[test]
fn without_the_checks_and_the_limits_a_stall_kicks_the_robot() {
    // What the issue saw: the paper's scenario, a 0.3 s freeze, and the first commands after it
    // an order of magnitude above anything the run commanded before it.
    let scenario = scenario("paper.toml", None);
    let stall = Stall {
        from: 300,
        ticks: 30,
        recovery: Recovery::Thawed,
        standby: false,
    };
    let mut kicked = 0;
    for seed in SEEDS {
        let ticks = stall::run(&scenario, seed, Some(stall), &mut trusting);
        let before = largest_v(&ticks, 100..300);
        let after = largest_v(&ticks, 330..340);
        kicked += usize::from(after > 3.0 * before);
        // The trusting step learns from the stale pair: its first update after the thaw is
        // not flagged, the checked one is.
        assert_eq!(ticks[330].flags & flags::LEARNING_SKIPPED, 0);
        let checked_ticks = stall::run(&scenario, seed, Some(stall), &mut checked);
        assert_ne!(checked_ticks[330].flags & flags::LEARNING_SKIPPED, 0);
    }
    assert!(kicked >= 3, "{kicked} of 5 seeds kicked");
}

#[test]
fn an_undisturbed_run_is_the_same_with_either_step_and_limits_off() {
    // No gap, nothing late: the checks never fire, and the run is `sim`'s, tick for tick.
    let scenario = scenario("paper.toml", None);
    let a = stall::run(&scenario, 3, None, &mut checked);
    let b = stall::run(&scenario, 3, None, &mut trusting);
    assert_eq!(a, b);
    let sim = neuroadaptive::run::sim::run(&scenario, 3);
    assert_eq!(a.len(), sim.rows.len());
    for (t, row) in a.iter().zip(&sim.rows) {
        assert_eq!((t.applied, t.e), (row.command, row.e), "tick {}", t.tick);
    }
}

/// Every stall of up to 1 s (frozen or killed, three moments, five seeds) of the shipped
/// `paper.toml`, without limits: (bounded, the largest |v| and |w| after it over the run's
/// envelope), with the re-entry ramp of `ramp_s`.
fn without_limits(ramp_s: f64) -> Vec<(bool, f64)> {
    let mut scenario = scenario("paper.toml", None);
    scenario.controller.re_entry.ramp_s = ramp_s;
    let mut outcomes = Vec::new();
    for seed in SEEDS {
        let undisturbed = stall::run(&scenario, seed, None, &mut checked);
        assert!(
            undisturbed
                .iter()
                .all(|t| t.flags & flags::RE_ENTERING == 0),
            "no gap, no re-entry"
        );
        for stall in stalls().into_iter().filter(|s| s.ticks <= 100) {
            let ticks = stall::run(&scenario, seed, Some(stall), &mut checked);
            let report = stall::report(&scenario, &stall, &ticks, &undisturbed);
            let over = (report.after_stall.0 / report.envelope.0)
                .max(report.after_stall.1 / report.envelope.1);
            outcomes.push((report.bounded, over));
            if ramp_s > 0.0 && report.bounded {
                // Flagged from the first answered tick for the length of the ramp, then not.
                let end = (stall.from + stall.ticks) as usize;
                let ramp = (ramp_s / scenario.timing.period_s).round() as usize;
                let flagged = |t: &StallTick| t.flags & flags::RE_ENTERING != 0;
                assert!(ticks[end..end + ramp].iter().all(flagged), "{stall:?}");
                assert!(!ticks[end + ramp..].iter().any(flagged), "{stall:?}");
            }
        }
    }
    outcomes
}

#[test]
fn re_entry_on_the_trajectory_keeps_every_stall_bounded_without_limits() {
    // The shipped scenario has no limits. Without the re-entry ramp the law takes the whole lag
    // back at the rate of its poles: kicks of hundreds to tens of thousands of m/s, and runs
    // that diverge. With the default ramp (2 s) every run stays bounded, and nearly all stay
    // within 1.5 times the run's own envelope (what is left are kicks of the first ticks after
    // the gap, the estimator's, not the lag's).
    let off = without_limits(0.0);
    let on = without_limits(neuroadaptive::config::DEFAULT_RE_ENTRY_RAMP_S);
    assert_eq!(on.len(), 60);
    assert!(
        off.iter().filter(|(bounded, _)| !bounded).count() >= 5,
        "{off:?}"
    );
    assert!(on.iter().all(|(bounded, _)| *bounded), "{on:?}");
    let near = on.iter().filter(|(_, over)| *over <= 1.5).count();
    assert!(near >= 50, "{near} of 60 within 1.5x the envelope: {on:?}");
    assert!(on.iter().all(|(_, over)| *over < 5.0), "{on:?}");
}

/// Every freeze (0.3, 1 and 2 s, three moments, five seeds) of the shipped `paper.toml` with a
/// standby serving over it, with the catch-up of `max_ticks`: per stall, whether the switch
/// back stayed within the law's own largest step before it, and the jump.
/// A switch back: within the law's steps, the stall, the jump, the law's largest step, the seed.
type Case = (bool, Stall, (f64, f64), (f64, f64), u64);

fn switch_backs(max_ticks: u32) -> Vec<Case> {
    let mut scenario = scenario("paper.toml", None);
    scenario.controller.catch_up.max_ticks = max_ticks;
    let mut out = Vec::new();
    for seed in SEEDS {
        let undisturbed = stall::run(&scenario, seed, None, &mut checked);
        for stall in stalls()
            .into_iter()
            .filter(|s| s.recovery == Recovery::Thawed)
        {
            let stall = Stall {
                standby: true,
                ..stall
            };
            let ticks = stall::run(&scenario, seed, Some(stall), &mut checked);
            let report = stall::report(&scenario, &stall, &ticks, &undisturbed);
            assert!(report.bounded, "{stall:?} seed {seed}");
            let end = (stall.from + stall.ticks) as usize;
            assert_ne!(ticks[end - 1].flags & flags::STANDBY_COMMAND, 0);
            let within = report.switch_jump.0 <= report.law_step.0
                && report.switch_jump.1 <= report.law_step.1;
            out.push((within, stall, report.switch_jump, report.law_step, seed));
        }
    }
    out
}

/// How far outside the law's own steps a switch back went (1 or less: within).
fn over_law_step(jump: (f64, f64), law: (f64, f64)) -> f64 {
    (jump.0 / law.0).max(jump.1 / law.1)
}

#[test]
fn a_controller_that_catches_up_on_the_standbys_ticks_switches_back_within_the_laws_own_steps() {
    // Without the catch-up the controller answers after the freeze from weights as old as it:
    // after 1 and 2 s the switch from the standby's command to its own jumps by several times
    // what the law ever steps from tick to tick (up to 7 m/s). Having learnt from the ticks the
    // standby served, nearly every switch back stays within the law's steps, and none goes
    // more than 10 % beyond them.
    let before = switch_backs(0);
    let after = switch_backs(neuroadaptive::config::DEFAULT_CATCH_UP_TICKS);
    assert_eq!(after.len(), 45);
    let far = |cases: &[Case]| {
        cases
            .iter()
            .filter(|(_, _, jump, law, _)| over_law_step(*jump, *law) > 1.1)
            .count()
    };
    eprintln!(
        "switch backs within the law's steps: before {}, after {} of 45; beyond 1.1x: before {}, after {}",
        before.iter().filter(|c| c.0).count(),
        after.iter().filter(|c| c.0).count(),
        far(&before),
        far(&after)
    );
    assert!(far(&before) >= 5, "{before:?}");
    assert_eq!(far(&after), 0, "{after:?}");
    assert!(after.iter().filter(|c| c.0).count() >= 40, "{after:?}");
}
