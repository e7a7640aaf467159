//! The paper's claim on a few seeds, in process: the adaptive controller survives the 1.5T model
//! change at 12.5 s, the non-adaptive one goes unstable just after it.

use std::path::Path;

use neuroadaptive::config::{ControllerKind, Scenario};
use neuroadaptive::run::sim;

fn paper() -> Scenario {
    Scenario::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/paper.toml")).unwrap()
}

#[test]
fn adaptive_controller_stays_bounded_through_the_model_change() {
    adaptive_survives(&paper());
}

/// The same claim with the estimators beyond the paper: the EKF with process noise and the
/// square-root UKF (`configs/paper-q.toml`, `configs/ukf.toml`). Both also re-learn T̂_v: the
/// paper's filter ends near 1.25 T on average (P has collapsed), these near the truth 1.5 T (one
/// seed's final value scatters by ±0.3, so the mean over five seeds is judged).
#[test]
fn each_estimator_survives_the_model_change_and_relearns_t_hat() {
    let mean_t_hat_v = |scenario: &Scenario| {
        let finals: Vec<f64> = (0..5)
            .map(|seed| {
                let s = sim::run(scenario, seed).summary;
                assert!(s.bounded, "seed {seed}: {s:?}");
                s.t_hat_v_over_t_final.unwrap()
            })
            .collect();
        finals.iter().sum::<f64>() / finals.len() as f64
    };
    let paper_mean = mean_t_hat_v(&paper());
    assert!(
        paper_mean < 1.35,
        "the paper's filter: mean T̂_v/T {paper_mean}"
    );
    for file in ["paper-q.toml", "ukf.toml"] {
        let scenario = Scenario::load(
            &Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("configs")
                .join(file),
        )
        .unwrap();
        adaptive_survives(&scenario);
        let mean = mean_t_hat_v(&scenario);
        assert!((1.4..1.7).contains(&mean), "{file}: mean T̂_v/T {mean}");
        let mut nominal = scenario.clone();
        nominal.controller.kind = ControllerKind::Nominal;
        for seed in [0, 1, 2] {
            assert!(
                sim::run(&nominal, seed).summary.diverged_at_s.is_some(),
                "{file} seed {seed}: the nominal controller should diverge"
            );
        }
    }
}

fn adaptive_survives(scenario: &Scenario) {
    for seed in [0, 1, 2] {
        let s = sim::run(scenario, seed).summary;
        assert!(s.bounded && s.completed, "seed {seed}: {s:?}");
        let after = s.max_abs_e_after_2s.unwrap();
        assert!(
            after[0] < 0.1 && after[1] < 0.1,
            "seed {seed}: max |e| after 2 s {after:?}"
        );
        assert!(
            s.p_mean_diag_last.unwrap() < 0.2 * s.p_mean_diag_first.unwrap(),
            "seed {seed}: P did not shrink"
        );
        assert_eq!(s.flag_counts["ekf_reset"], 0, "seed {seed}");
        assert!(
            s.weights_min.unwrap() > -30.0 && s.weights_max.unwrap() < 30.0,
            "seed {seed}: weights {s:?}"
        );
    }
}

#[test]
fn nominal_controller_diverges_just_after_the_change() {
    let mut scenario = paper();
    scenario.controller.kind = ControllerKind::Nominal;
    for seed in [0, 1, 2] {
        let s = sim::run(&scenario, seed).summary;
        let t = s
            .diverged_at_s
            .unwrap_or_else(|| panic!("seed {seed} did not diverge: {s:?}"));
        assert!((12.5..15.0).contains(&t), "seed {seed} diverged at {t}");
        assert!(!s.bounded);
    }
}

#[test]
fn without_the_change_the_nominal_controller_tracks_too() {
    // The baseline is a good controller for the nominal robot: the change is what breaks it.
    let mut scenario = paper();
    scenario.controller.kind = ControllerKind::Nominal;
    scenario.plant.model_changes.clear();
    let s = sim::run(&scenario, 0).summary;
    assert!(s.bounded && s.diverged_at_s.is_none(), "{s:?}");
    assert!(s.rms_e_after_change.is_none());
}
