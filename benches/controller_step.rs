//! One adaptive controller step (estimator update + networks + law, a = 135) on realistic,
//! changing inputs, split into its critical path (`Controller::step`: pose in, command out) and
//! its deferred work (`Controller::finish_tick`: the EKF's pass over P, or the UKF's sigma points),
//! for the paper's EKF, the EKF with process noise and the square-root UKF; and a whole 25 s
//! in-process run of the paper's scenario.

use std::path::Path;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use neuroadaptive::config::Scenario;
use neuroadaptive::paper::control::Controller;
use neuroadaptive::paper::plant::Plant;
use neuroadaptive::paper::reference::ReferenceGenerator;
use neuroadaptive::run::sim;

fn scenario(file: &str) -> Scenario {
    Scenario::load(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("configs")
            .join(file),
    )
    .unwrap_or_else(|e| panic!("{e}"))
}

/// A closed loop whose state the benchmark advances tick by tick, so each measured step sees new
/// Jacobians (a repeated one would let P decay toward denormals along it).
struct Loop {
    plant: Plant,
    reference: ReferenceGenerator,
    controller: Controller,
}

impl Loop {
    fn warmed_up(scenario: &Scenario, ticks: u64) -> Self {
        let mut l = Loop {
            plant: Plant::new(scenario, 0),
            reference: ReferenceGenerator::new(&scenario.reference, scenario.timing.period_s),
            controller: Controller::new(scenario, 0),
        };
        for _ in 0..ticks {
            l.tick();
        }
        l
    }

    /// One tick; returns the time of the critical path and of the deferred work.
    fn tick(&mut self) -> (Duration, Duration) {
        let (pose, sample) = (self.plant.pose(), self.reference.next_sample());
        let start = Instant::now();
        let out = std::hint::black_box(self.controller.step(&pose, &sample));
        let critical = start.elapsed();
        self.plant.step(out.command);
        let start = Instant::now();
        self.controller.finish_tick();
        (critical, start.elapsed())
    }
}

/// Times one part of the step (0: critical path, 1: deferred work, 2: both).
fn bench_part(c: &mut Criterion, name: &str, file: &str, part: usize) {
    let scenario = scenario(file);
    let mut looped = Loop::warmed_up(&scenario, 300);
    let mut ticks_on_trajectory = 0;
    c.bench_function(name, |b| {
        b.iter_custom(|iters| {
            let mut elapsed = Duration::ZERO;
            for _ in 0..iters {
                // Restart (untimed) well before the trajectory ends, to stay in the normal regime.
                if ticks_on_trajectory == 2000 {
                    looped = Loop::warmed_up(&scenario, 300);
                    ticks_on_trajectory = 0;
                }
                ticks_on_trajectory += 1;
                let (critical, deferred) = looped.tick();
                elapsed += [critical, deferred, critical + deferred][part];
            }
            elapsed
        })
    });
}

fn controller_step(c: &mut Criterion) {
    bench_part(c, "adaptive_step_a135", "paper.toml", 2);
    for (label, file) in [
        ("ekf", "paper.toml"),
        ("ekf_q", "paper-q.toml"),
        ("ukf", "ukf.toml"),
    ] {
        bench_part(c, &format!("{label}_critical_path"), file, 0);
        bench_part(c, &format!("{label}_deferred_work"), file, 1);
    }
}

fn whole_run(c: &mut Criterion) {
    let scenario = scenario("paper.toml");
    c.bench_function("paper_run_2500_ticks", |b| {
        b.iter(|| sim::run(&scenario, 0).summary.bounded)
    });
}

criterion_group!(benches, controller_step, whole_run);
criterion_main!(benches);
