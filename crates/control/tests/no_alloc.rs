//! `Controller::step` makes no heap allocation on the paths this crate added beyond the paper:
//! auto-placed bases, symmetric adaptation and the projection of M_hat (its Cholesky checks
//! and, when M_hat leaves the bounds, the Jacobi decomposition), in task and joint space.
//! (crates/sim/tests/no_alloc.rs covers the shipped cells.)

mod common;

use common::{Arm, Refs, cell};
use nalgebra::DVector;
use nerve_alloc_count::{CountingAllocator, allocations};
use nerve_config::{CellConfig, Placement};
use nerve_control::Controller;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// Allocations inside `step` over `ticks` closed-loop ticks, and the projections made.
fn step_allocations(cell: &CellConfig, ticks: u64) -> (u64, u64) {
    let mut arm = Arm::new(cell);
    let mut controller = Controller::from_config(cell);
    let mut refs = Refs::new(cell);
    let mut tau = DVector::zeros(cell.joints());
    let mut counted = 0;
    for k in 0..ticks {
        let reference = refs.at(k as f64 * cell.timing.period_s());
        let before = allocations();
        controller.step(reference, &arm.q, &arm.dq, &mut tau);
        counted += allocations() - before;
        arm.step(&tau);
    }
    let projections = controller.networks().unwrap().inertia_projections();
    (counted, projections)
}

#[test]
fn the_counter_sees_allocations() {
    let before = allocations();
    let v = std::hint::black_box(vec![1u8; 64]);
    assert_eq!(allocations() - before, 1);
    drop(v);
}

#[test]
fn steps_beyond_the_paper_are_allocation_free() {
    let paper = cell("paper-two-link.toml", |c| {
        let rbf = c.controller.rbf.as_mut().unwrap();
        rbf.placement = Placement::Auto;
        // Tight bounds, so that the projection runs from the first ticks on.
        rbf.inertia_bounds = Some([0.9, 1.1]);
    });
    let six = cell("planar-six-link.toml", |c| {
        let rbf = c.controller.rbf.as_mut().unwrap();
        rbf.placement = Placement::Auto;
        rbf.gain_m = 2.0;
        rbf.inertia_bounds = Some([0.5, 1.5]);
    });
    for (name, cell) in [
        ("paper, auto, bounds", paper),
        ("six-link, auto, bounds", six),
    ] {
        let (allocations, projections) = step_allocations(&cell, 1000);
        assert_eq!(allocations, 0, "{name}");
        assert!(projections > 0, "{name}: the projection path never ran");
    }
}
