//! One adaptive controller step (EKF update + networks + law, a = 135) on realistic, changing
//! inputs, and a whole 25 s in-process run of the paper's scenario.

use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use neuroadaptive::config::Scenario;
use neuroadaptive::paper::control::Controller;
use neuroadaptive::paper::plant::Plant;
use neuroadaptive::paper::reference::ReferenceGenerator;
use neuroadaptive::run::sim;

fn paper() -> Scenario {
    Scenario::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/paper.toml"
    )))
    .expect("configs/paper.toml")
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

    fn tick(&mut self) -> f64 {
        let out = self
            .controller
            .step(&self.plant.pose(), &self.reference.next_sample());
        self.plant.step(out.command);
        self.controller.finish_tick();
        out.command.v
    }
}

fn controller_step(c: &mut Criterion) {
    let scenario = paper();
    let mut looped = Loop::warmed_up(&scenario, 300);
    let mut ticks_on_trajectory = 0;
    c.bench_function("adaptive_step_a135", |b| {
        b.iter_custom(|iters| {
            let mut elapsed = std::time::Duration::ZERO;
            for _ in 0..iters {
                // Restart (untimed) well before the trajectory ends, to stay in the normal regime.
                if ticks_on_trajectory == 2000 {
                    looped = Loop::warmed_up(&scenario, 300);
                    ticks_on_trajectory = 0;
                }
                ticks_on_trajectory += 1;
                let start = std::time::Instant::now();
                std::hint::black_box(looped.tick());
                elapsed += start.elapsed();
            }
            elapsed
        })
    });
}

fn whole_run(c: &mut Criterion) {
    let scenario = paper();
    c.bench_function("paper_run_2500_ticks", |b| {
        b.iter(|| sim::run(&scenario, 0).summary.bounded)
    });
}

criterion_group!(benches, controller_step, whole_run);
criterion_main!(benches);
