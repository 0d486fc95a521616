//! What the bounded M_hat costs per controller step, in release:
//!
//!     cargo bench -p nerve-control --bench step
//!
//! Each benchmark replays the states of one whole closed-loop run (recorded once, on the test
//! arm of tests/common) through a fresh controller, so the projection runs as often as it
//! does in that run; the time per iteration is the whole run's, divide by its ticks (10 000
//! for the two-link cells, 20 000 for the six-link ones). The reference cells, without bounds,
//! are the baselines in the same run.

#[path = "../tests/common/mod.rs"]
mod common;

use std::hint::black_box;

use common::{Arm, Refs, cell};
use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use nalgebra::DVector;
use nerve_control::Controller;

fn replayed_runs(c: &mut Criterion) {
    let mut group = c.benchmark_group("whole_run_of_steps");
    group.sample_size(10);
    for file in [
        "paper-two-link.toml",
        "paper-two-link-tuned.toml",
        "planar-six-link.toml",
        "planar-six-link-bounded.toml",
        "planar-six-link-tuned.toml",
    ] {
        let cell = cell(file, |_| {});
        let mut arm = Arm::new(&cell);
        let mut controller = Controller::from_config(&cell);
        let mut refs = Refs::new(&cell);
        let mut tau = DVector::zeros(cell.joints());
        let period = cell.timing.period_s();
        let states: Vec<_> = (0..cell.timing.cycles().expect("a shipped cell has a length"))
            .map(|k| {
                let state = (arm.q.clone(), arm.dq.clone());
                controller.step(refs.at(k as f64 * period), &arm.q, &arm.dq, &mut tau);
                arm.step(&tau);
                state
            })
            .collect();
        group.bench_function(file.trim_end_matches(".toml"), |b| {
            b.iter_batched(
                || Controller::from_config(&cell),
                |mut controller| {
                    // Each tick samples the reference, as the loop's generator does while
                    // the trajectory plays.
                    for (k, (q, dq)) in states.iter().enumerate() {
                        let reference = refs.at(black_box(k as f64 * period));
                        controller.step(reference, q, dq, &mut tau);
                    }
                    black_box(&tau);
                },
                BatchSize::PerIteration,
            )
        });
    }
    group.finish();
}

criterion_group!(benches, replayed_runs);
criterion_main!(benches);
