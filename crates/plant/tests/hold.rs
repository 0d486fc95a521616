//! The hold law a run of missing torques fades to: gravity at the measured pose, less the
//! mass matrix times the velocity over the braking time, computed without allocating.

use std::path::PathBuf;

use nalgebra::{DMatrix, DVector};
use nerve_alloc_count::allocations_in;
use nerve_config::CellConfig;
use nerve_model::Manipulator;
use nerve_plant::MissHold;

#[global_allocator]
static ALLOCATOR: nerve_alloc_count::CountingAllocator = nerve_alloc_count::CountingAllocator;

fn config(name: &str) -> CellConfig {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(name);
    CellConfig::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// A deterministic spread of states (no rand dependency for a handful of numbers).
fn state(n: usize, seed: usize) -> (Vec<f64>, Vec<f64>) {
    let x = |i: usize, s: f64| ((i * 7 + seed * 13) as f64 * s).sin();
    (
        (0..n).map(|i| 2.0 * x(i, 0.37)).collect(),
        (0..n).map(|i| 1.5 * x(i, 0.91)).collect(),
    )
}

#[test]
fn the_hold_law_is_gravity_less_m_dq_over_the_braking_time_and_passive() {
    for name in [
        "paper-two-link.toml",
        "planar-six-link.toml",
        "ur5e-joint.toml",
        "panda-joint.toml",
    ] {
        let cell = config(name);
        let n = cell.joints();
        let robot = cell.plant_robot();
        let rate = 1.0 / cell.miss_damping_s();
        let mut hold = MissHold::from_cell(&cell);
        let (mut g, mut m) = (DVector::zeros(n), DMatrix::zeros(n, n));
        for seed in 0..50 {
            let (q, dq) = state(n, seed);
            let qv = DVector::from_column_slice(&q);
            robot.gravity(&qv, &mut g);
            robot.mass_matrix(&qv, &mut m);
            let braking = &m * DVector::from_column_slice(&dq) * rate;
            let tau = hold.target(&q, &dq).to_vec();
            let mut power = 0.0;
            for j in 0..n {
                let expected = g[j] - braking[j];
                assert!(
                    (tau[j] - expected).abs() <= 1e-12 * (1.0 + expected.abs()),
                    "{name} joint {}: {} against {expected}",
                    j + 1,
                    tau[j]
                );
                power += dq[j] * (tau[j] - g[j]);
            }
            // The work the law does beyond holding gravity only ever takes energy out.
            assert!(power < 0.0, "{name}: {power}");
            // At rest it holds gravity and nothing else.
            let rest = hold.target(&q, &vec![0.0; n]).to_vec();
            for j in 0..n {
                assert!(
                    (rest[j] - g[j]).abs() <= 1e-12 * (1.0 + g[j].abs()),
                    "{name}"
                );
            }
        }
    }
}

#[test]
fn a_measurement_that_is_not_finite_gives_no_target_and_nothing_allocates() {
    let cell = config("ur5e-joint.toml");
    let mut hold = MissHold::from_cell(&cell);
    let (q, mut dq) = state(6, 3);
    let (_, allocations) = allocations_in(|| {
        for _ in 0..1000 {
            std::hint::black_box(hold.target(&q, &dq));
        }
    });
    assert_eq!(allocations, 0);
    dq[2] = f64::NAN;
    assert!(hold.target(&q, &dq).iter().all(|v| v.is_nan()));
}
