//! The networks beyond the paper: centres placed from the task, and an M_hat that stays a mass
//! matrix on the six-link arm with the adaptation gains of the three-link cell.

mod common;

use common::{Arm, Refs, cell, positive_definite};
use nalgebra::DVector;
use nerve_config::{CellConfig, Placement};
use nerve_control::Controller;

#[test]
fn auto_placement_spreads_the_centres_over_the_reference_box() {
    let cell = cell("paper-two-link.toml", |c| {
        let rbf = c.controller.rbf.as_mut().unwrap();
        rbf.placement = Placement::Auto;
        rbf.margin = Some(0.25);
    });
    let controller = Controller::from_config(&cell);
    let layout = controller.networks().unwrap().layout();
    // The circle covers 0.9..1.1 m in x and y, velocities -0.2 pi..0.2 pi m/s; plus a
    // quarter of each span on either side.
    let v = 0.2 * std::f64::consts::PI;
    let boxes = [
        [0.85, 1.15],
        [0.85, 1.15],
        [-1.5 * v, 1.5 * v],
        [-1.5 * v, 1.5 * v],
    ];
    for (basis, dims) in [(&layout.s, 2), (&layout.z, 4)] {
        assert_eq!(basis.nodes(), 7);
        let centres: Vec<Vec<f64>> = (0..7).map(|i| basis.centre(i)).collect();
        for (c, [lo, hi]) in boxes.iter().take(dims).enumerate() {
            // Each coordinate takes 7 evenly spaced values from one end of its box to the other.
            let mut values: Vec<f64> = centres.iter().map(|p| p[c]).collect();
            values.sort_by(f64::total_cmp);
            for (i, value) in values.iter().enumerate() {
                let expected = lo + (hi - lo) * i as f64 / 6.0;
                assert!(
                    (value - expected).abs() < 1e-3,
                    "{dims}-D coordinate {c}: {values:?}"
                );
            }
        }
        // ...but not all in the same order: the centres are off the diagonal.
        let order = |c: usize| {
            let mut idx: Vec<usize> = (0..7).collect();
            idx.sort_by(|&a, &b| centres[a][c].total_cmp(&centres[b][c]));
            idx
        };
        assert_ne!(order(0), order(1), "{dims}-D centres lie on the diagonal");
    }
}

#[test]
fn auto_placement_leaves_out_what_the_reference_never_moves() {
    // A min-jerk move of joint 1 only: joints 2 and 3 stand still on the reference.
    let cell = cell("planar-three-link.toml", |c| {
        c.trajectory = nerve_config::TrajectoryConfig {
            kind: nerve_config::TrajectoryKind::MinJerk,
            centre: None,
            radius: None,
            frequency_hz: None,
            offset: None,
            amplitude: None,
            phase_rad: None,
            start: Some(vec![0.3, 0.5, -0.3]),
            goal: Some(vec![1.0, 0.5, -0.3]),
            start_s: Some(0.5),
            duration_s: Some(2.0),
        };
        c.controller.rbf.as_mut().unwrap().placement = Placement::Auto;
    });
    let controller = Controller::from_config(&cell);
    let s = &controller.networks().unwrap().layout().s;
    let centres: Vec<Vec<f64>> = (0..s.nodes()).map(|i| s.centre(i)).collect();
    assert!(
        centres.iter().all(|p| p[1] == 0.0 && p[2] == 0.0),
        "{centres:?}"
    );
    let spread = centres
        .iter()
        .map(|p| p[0])
        .fold(f64::NEG_INFINITY, f64::max)
        - centres.iter().map(|p| p[0]).fold(f64::INFINITY, f64::min);
    assert!((spread - 0.7 * 1.5).abs() < 1e-9, "{spread}");
}

/// The six-link cell with the three-link cell's adaptation gains and `bounds`.
fn six_link(bounds: Option<[f64; 2]>) -> CellConfig {
    cell("planar-six-link.toml", |c| {
        let rbf = c.controller.rbf.as_mut().unwrap();
        rbf.gain_m = 2.0;
        rbf.gain_c = 0.5;
        rbf.inertia_bounds = bounds;
    })
}

/// Runs `ticks` closed-loop ticks; returns the first time at which M_hat was not a symmetric
/// matrix between lo and hi times the true inertia (lo, hi = 0, inf: positive definite), and
/// the controller as it ended.
fn first_bad_inertia(
    cell: &CellConfig,
    ticks: u64,
    [lo, hi]: [f64; 2],
) -> (Option<f64>, Controller) {
    let mut arm = Arm::new(cell);
    let mut controller = Controller::from_config(cell);
    let mut refs = Refs::new(cell);
    let mut tau = DVector::zeros(cell.joints());
    for k in 0..ticks {
        let t = k as f64 * cell.timing.period_s();
        controller.step(refs.at(t), &arm.q, &arm.dq, &mut tau);
        let m_hat = &controller.telemetry().m_hat;
        let m = arm.inertia();
        let symmetric = *m_hat == m_hat.transpose();
        let above = positive_definite(&(m_hat - m.scale(lo)));
        let below = !hi.is_finite() || positive_definite(&(m.scale(hi) - m_hat));
        let finite = tau.iter().all(|v| v.is_finite());
        if k > 0 && !(symmetric && above && below && finite) {
            return (Some(t), controller);
        }
        arm.step(&tau);
    }
    (None, controller)
}

#[test]
fn inertia_bounds_keep_m_hat_a_mass_matrix_on_the_six_link_arm() {
    // 3 s: the unbounded networks lose definiteness within the first second.
    let ticks = 3000;
    let bounded = six_link(Some([0.5, 1.5]));
    // The nominal model is the true one here, so the bounds are relative to the truth; a hair
    // of slack for the round-off of the projection.
    let (bad, controller) = first_bad_inertia(&bounded, ticks, [0.5 - 1e-9, 1.5 + 1e-9]);
    assert_eq!(bad, None, "M_hat left the bounds");
    assert!(
        controller.networks().unwrap().inertia_projections() > 0,
        "the bounds were never needed: the test would prove nothing"
    );

    // The same gains without the mechanism: the check above catches the loss of definiteness.
    let (lost, _) = first_bad_inertia(&six_link(None), ticks, [0.0, f64::INFINITY]);
    assert!(lost.is_some_and(|t| t < 1.5), "{lost:?}");
}
