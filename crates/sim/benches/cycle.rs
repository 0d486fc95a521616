//! The cost of one control cycle and of a whole offline run, in release.
//!
//!     cargo bench -p nerve-sim --bench cycle
//!
//! Baselines measured in the same run: the PD and computed-torque steps on the paper cell
//! (what the RBF networks cost on top of plain feedback and of an exact model).

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::DVector;
use nerve_config::CellConfig;
use nerve_control::Controller;
use nerve_motion::{Motion, SpaceMap};
use nerve_sim::{SimPlant, run_offline};

fn config(name: &str) -> CellConfig {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(name);
    CellConfig::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// A controller mid-run (weights adapted, state on the trajectory), its generator, and the
/// state it sees.
fn warmed_controller(cell: &CellConfig) -> (Controller, Motion, DVector<f64>, DVector<f64>) {
    let mut plant = SimPlant::from_config(cell);
    let mut controller = Controller::from_config(cell);
    let mut motion = Motion::new(cell);
    let mut space = SpaceMap::new(cell);
    let mut tau = DVector::zeros(cell.joints());
    for k in 0..1000 {
        let (q, dq) = plant.state();
        if k == 0 {
            let (p, v) = space.map(q.as_slice(), dq.as_slice());
            motion.start(0, &p, &v);
        }
        controller.step(motion.reference(k), q, dq, &mut tau);
        plant.step(&tau).unwrap();
    }
    let (q, dq) = plant.state();
    (controller, motion, q.clone(), dq.clone())
}

fn controller_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("controller_step");
    for (label, file) in [
        ("paper_rbf_task", "paper-two-link.toml"),
        ("paper_pd_task", "paper-two-link-pd.toml"),
        (
            "paper_computed_torque_task",
            "paper-two-link-computed-torque.toml",
        ),
        ("six_link_rbf_joint", "planar-six-link.toml"),
    ] {
        let cell = config(file);
        let (mut controller, mut motion, q, dq) = warmed_controller(&cell);
        let mut tau = DVector::zeros(cell.joints());
        let mut k = 1000;
        // The reference from the generator (the trajectory playing), then the law.
        group.bench_function(label, |b| {
            b.iter(|| {
                k += 1;
                let reference = motion.reference(black_box(k));
                controller.step(reference, black_box(&q), black_box(&dq), &mut tau);
                black_box(&tau);
            })
        });
    }
    group.finish();
}

fn plant_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("plant_step");
    for (label, file) in [
        ("paper_two_link", "paper-two-link.toml"),
        ("six_link", "planar-six-link.toml"),
    ] {
        let cell = config(file);
        let mut plant = SimPlant::from_config(&cell);
        let tau = DVector::from_element(cell.joints(), 0.1);
        // Reset now and then so the free-swinging arm stays in a physical range.
        let mut steps = 0u32;
        group.bench_function(label, |b| {
            b.iter(|| {
                steps += 1;
                if steps.is_multiple_of(5000) {
                    plant = SimPlant::from_config(&cell);
                }
                plant.step(black_box(&tau)).unwrap();
            })
        });
    }
    group.finish();
}

fn whole_run(c: &mut Criterion) {
    let mut group = c.benchmark_group("offline_run");
    group.sample_size(20);
    let cell = config("paper-two-link.toml");
    group.bench_function("paper_10s_recorded", |b| {
        b.iter(|| {
            let run = run_offline(black_box(&cell), 0, |_, _| {});
            assert!(run.error.is_none());
            black_box(run.trace.rows())
        })
    });
    group.finish();
}

criterion_group!(benches, controller_step, plant_step, whole_run);
criterion_main!(benches);
