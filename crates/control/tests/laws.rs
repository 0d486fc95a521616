//! The controllers' building blocks: closed-form trajectory derivatives, the robust terms, and
//! the sliding-variable identities the laws are written in.

use nalgebra::DVector;
use nerve_control::{Controller, Reference, Robust, Trajectory};

/// The cell's trajectory at `t`, as the reference a controller tracks.
fn at(cell: &nerve_config::CellConfig, t: f64) -> Reference {
    let mut r = Reference::new(cell.space_dim());
    r.sample(&Trajectory::from_config(cell).unwrap(), t);
    r
}

fn check_derivatives(traj: &Trajectory, times: &[f64]) {
    let n = traj.dim();
    let (mut p, mut v, mut a) = (DVector::zeros(n), DVector::zeros(n), DVector::zeros(n));
    let (mut pp, mut vp, mut ap) = (DVector::zeros(n), DVector::zeros(n), DVector::zeros(n));
    let (mut pm, mut vm, mut am) = (DVector::zeros(n), DVector::zeros(n), DVector::zeros(n));
    let h = 1e-6;
    for &t in times {
        traj.sample(t, &mut p, &mut v, &mut a);
        traj.sample(t + h, &mut pp, &mut vp, &mut ap);
        traj.sample(t - h, &mut pm, &mut vm, &mut am);
        let dv = (&pp - &pm) / (2.0 * h);
        let da = (&vp - &vm) / (2.0 * h);
        assert!((dv - &v).amax() < 1e-6, "{traj:?}: velocity at t = {t}");
        assert!((da - &a).amax() < 1e-5, "{traj:?}: acceleration at t = {t}");
    }
}

#[test]
fn trajectory_derivatives_match_finite_differences() {
    let times = [0.1, 0.37, 1.0, 2.5];
    check_derivatives(
        &Trajectory::Circle {
            centre: [1.0, 1.0],
            radius: 0.1,
            omega: std::f64::consts::TAU,
        },
        &times,
    );
    check_derivatives(
        &Trajectory::JointSine {
            offset: vec![0.1, -0.2, 0.3],
            amplitude: vec![0.5, 0.2, 0.1],
            omega: vec![1.0, 2.0, 3.0],
            phase: vec![0.0, 0.5, 1.0],
        },
        &times,
    );
    check_derivatives(
        &Trajectory::MinJerk {
            start: vec![0.0, 1.0],
            goal: vec![1.0, -1.0],
            start_s: 0.5,
            duration_s: 2.0,
        },
        &[0.2, 0.7, 1.5, 2.3, 3.0],
    );
}

#[test]
fn the_paper_circle_starts_a_tenth_off_the_initial_pose() {
    let circle = Trajectory::Circle {
        centre: [1.0, 1.0],
        radius: 0.1,
        omega: std::f64::consts::TAU,
    };
    let (mut p, mut v, mut a) = (DVector::zeros(2), DVector::zeros(2), DVector::zeros(2));
    circle.sample(0.0, &mut p, &mut v, &mut a);
    assert_eq!((p[0], p[1]), (1.1, 1.0));
    assert!((v[1] - 0.1 * std::f64::consts::TAU).abs() < 1e-15);
}

#[test]
fn min_jerk_rests_at_both_ends() {
    let mj = Trajectory::MinJerk {
        start: vec![0.2],
        goal: vec![1.2],
        start_s: 1.0,
        duration_s: 2.0,
    };
    let (mut p, mut v, mut a) = (DVector::zeros(1), DVector::zeros(1), DVector::zeros(1));
    for (t, expected) in [(0.0, 0.2), (1.0, 0.2), (2.0, 0.7), (3.0, 1.2), (9.0, 1.2)] {
        mj.sample(t, &mut p, &mut v, &mut a);
        assert!((p[0] - expected).abs() < 1e-12, "t = {t}: {}", p[0]);
        if t != 2.0 {
            assert_eq!((v[0], a[0]), (0.0, 0.0), "t = {t}");
        }
    }
}

#[test]
fn robust_terms() {
    let sign = Robust::Sign { ks: 0.5 };
    assert_eq!(
        [sign.apply(-3.0), sign.apply(0.0), sign.apply(1e-9)],
        [-0.5, 0.0, 0.5]
    );
    let layer = Robust::BoundaryLayer { ks: 0.5, phi: 0.1 };
    assert_eq!(
        [layer.apply(-3.0), layer.apply(0.05), layer.apply(0.2)],
        [-0.5, 0.25, 0.5]
    );
    assert_eq!(Robust::None.apply(7.0), 0.0);
}

fn paper_cell(edit: impl Fn(String) -> String) -> nerve_config::CellConfig {
    let text = edit(include_str!("../../../configs/paper-two-link.toml").to_owned());
    nerve_config::CellConfig::parse(&text, "test").unwrap_or_else(|p| panic!("{p:#?}"))
}

#[test]
fn first_rbf_tick_is_pure_feedback_and_the_networks_then_learn() {
    // Weights start at zero, so tick 0 is K r + ks sign(r) mapped by J^T; the adaptation then
    // moves every network.
    let cell = paper_cell(|t| t);
    let mut rbf = Controller::from_config(&cell);
    let q = DVector::from_vec(cell.robot.q0.clone());
    let dq = DVector::zeros(2);
    let mut tau = DVector::zeros(2);
    rbf.step(&at(&cell, 0.0), &q, &dq, &mut tau);
    let tm = rbf.telemetry();
    assert_eq!(tm.m_hat.amax(), 0.0);
    // e = (0.1, 0), de = dxd - 0 = (0, 0.2 pi) -> r = de + 15 e; tau_x = 30 r + 0.5 sign(r).
    let r = [15.0 * 0.1, 0.2 * std::f64::consts::PI];
    for (a, &ra) in r.iter().enumerate() {
        assert!((tm.r[a] - ra).abs() < 1e-12, "r[{a}] = {}", tm.r[a]);
        let expected = 30.0 * ra + 0.5 * ra.signum();
        assert!((tm.tau_space[a] - expected).abs() < 1e-12);
    }
    // J^T at q = (0, pi/2) is [[-1, 1], [-1, 0]]: tau = (-f1 + f2, -f1).
    let f = &tm.tau_space;
    assert!((tau[0] - (-f[0] + f[1])).abs() < 1e-12 && (tau[1] + f[0]).abs() < 1e-12);
    assert!(
        tm.weight_norms.iter().all(|w| *w > 0.0),
        "{:?}",
        tm.weight_norms
    );
}

/// ks per axis: each axis's robust term its own (the first tick's torque is K r + ks_a
/// sign(r_a) per axis); a scalar ks is every axis's.
#[test]
fn the_robust_gain_is_per_axis() {
    let cell = paper_cell(|t| t.replacen("ks = 0.5", "ks = [0.5, 2.0]", 1));
    let mut rbf = Controller::from_config(&cell);
    let q = DVector::from_vec(cell.robot.q0.clone());
    let (dq, mut tau) = (DVector::zeros(2), DVector::zeros(2));
    rbf.step(&at(&cell, 0.0), &q, &dq, &mut tau);
    let tm = rbf.telemetry();
    for (a, ks) in [0.5, 2.0].into_iter().enumerate() {
        let expected = 30.0 * tm.r[a] + ks * tm.r[a].signum();
        assert!((tm.tau_space[a] - expected).abs() < 1e-12, "axis {a}");
    }
    let wrong = include_str!("../../../configs/paper-two-link.toml").replacen(
        "ks = 0.5",
        "ks = [0.5, 2.0, 1.0]",
        1,
    );
    let problems = nerve_config::CellConfig::parse(&wrong, "test").unwrap_err();
    assert!(
        problems.iter().any(|p| p.key == "controller.ks"),
        "{problems:#?}"
    );
}

/// The paper cell's G-network basis at s: exp(-|s - c_i|^2 / b^2) with centres c_i spread
/// over [0.25, 1.75] on every coordinate, b = 10 (the config's values, by hand).
fn paper_xi_norm_sq(s: [f64; 2]) -> f64 {
    (0..7)
        .map(|i| {
            let c = 0.25 + 1.5 * i as f64 / 6.0;
            let d2 = (s[0] - c).powi(2) + (s[1] - c).powi(2);
            (-d2 / 100.0).exp().powi(2)
        })
        .sum()
}

#[test]
fn one_adaptation_step_by_hand_fixes_every_index_of_every_law() {
    // From zero weights, one Euler step gives theta_kj = dt Gamma xi ddxr_j r_k,
    // alpha_kj = dt Q zeta dxr_j r_k and beta_k = dt N xi r_k. Evaluated again at the same
    // state: M_hat_kj = dt Gamma |xi|^2 ddxr_j r_k, not symmetric, so a swapped j and k (or a
    // law driven by another signal) gives another matrix.
    let cell = paper_cell(|t| t);
    let mut rbf = Controller::from_config(&cell);
    let q = DVector::from_vec(cell.robot.q0.clone());
    let (dq, mut tau) = (DVector::zeros(2), DVector::zeros(2));
    rbf.step(&at(&cell, 0.0), &q, &dq, &mut tau);
    rbf.step(&at(&cell, 0.0), &q, &dq, &mut tau);
    let tm = rbf.telemetry();
    let pi = std::f64::consts::PI;
    // At t = 0: e = (0.1, 0), de = (0, 0.2 pi), ddpd = (-0.1 (2 pi)^2, 0).
    let r = [1.5, 0.2 * pi];
    let ddxr = [-0.1 * 4.0 * pi * pi, 15.0 * 0.2 * pi];
    let dxr = [1.5, 0.2 * pi];
    let xi2 = paper_xi_norm_sq([1.0, 1.0]); // s = x = (1, 1) at q0
    let dt = 1e-3;
    for (k, &rk) in r.iter().enumerate() {
        for (j, &ddxr_j) in ddxr.iter().enumerate() {
            let m = dt * 2.0 * xi2 * ddxr_j * rk;
            assert!(
                (tm.m_hat[(k, j)] - m).abs() < 1e-12 * m.abs().max(1.0),
                "M_hat[{k},{j}] = {} by hand {m}",
                tm.m_hat[(k, j)]
            );
        }
        let g = dt * 5.0 * xi2 * rk;
        assert!(
            (tm.g_hat[k] - g).abs() < 1e-12,
            "G_hat[{k}] = {} by hand {g}",
            tm.g_hat[k]
        );
    }
    // C_hat_kj is proportional to dxr_j r_k (its basis zeta over z = [x; dx] is shared).
    let ratio = |a: f64, b: f64| a / b;
    assert!(
        (ratio(tm.c_hat[(0, 1)], tm.c_hat[(0, 0)]) - dxr[1] / dxr[0]).abs() < 1e-9
            && (ratio(tm.c_hat[(1, 0)], tm.c_hat[(0, 0)]) - r[1] / r[0]).abs() < 1e-9,
        "{}",
        tm.c_hat
    );
    assert!(
        (tm.m_hat[(0, 1)] - tm.m_hat[(1, 0)]).abs() > 1e-6,
        "not symmetric"
    );
}

#[test]
fn leakage_and_projection_bound_the_weights() {
    let run = |edit: &dyn Fn(String) -> String| {
        let cell = paper_cell(edit);
        let mut c = Controller::from_config(&cell);
        let q = DVector::from_vec(cell.robot.q0.clone());
        let (dq, mut tau) = (DVector::zeros(2), DVector::zeros(2));
        // The arm held still: the error never goes away and, without leakage, the M weights grow.
        for k in 0..3000 {
            c.step(&at(&cell, k as f64 * 1e-3), &q, &dq, &mut tau);
        }
        c.telemetry().weight_norms
    };
    let free = run(&|t| t);
    let leaky = run(&|t| t.replace("gain_g = 5.0", "gain_g = 5.0\nleakage = 5.0"));
    let projected = run(&|t| t.replace("gain_g = 5.0", "gain_g = 5.0\nmax_weight_norm = 0.5"));
    assert!(
        leaky[0] < 0.1 * free[0],
        "leakage, M network: {leaky:?} vs {free:?}"
    );
    assert!(projected.iter().all(|w| *w <= 0.5 + 1e-12), "{projected:?}");
    assert!(free.iter().any(|w| *w > 0.5));
}

#[test]
fn joint_network_inputs_as_the_paper_writes_them() {
    // With inputs = "joint" the bases are over s = q = (0, pi/2), not x = (1, 1): one
    // adaptation step then gives G_hat_k = dt N |xi(q)|^2 r_k, which the task inputs do not.
    let g_hat_after_one_step = |inputs: &str| {
        let cell =
            paper_cell(|t| t.replace("inputs = \"task\"", &format!("inputs = \"{inputs}\"")));
        let mut c = Controller::from_config(&cell);
        let q = DVector::from_vec(cell.robot.q0.clone());
        let (dq, mut tau) = (DVector::zeros(2), DVector::zeros(2));
        c.step(&at(&cell, 0.0), &q, &dq, &mut tau);
        c.step(&at(&cell, 0.0), &q, &dq, &mut tau);
        c.telemetry().g_hat.clone()
    };
    let r = [1.5, 0.2 * std::f64::consts::PI];
    let by_hand = |s: [f64; 2]| [0, 1].map(|k| 1e-3 * 5.0 * paper_xi_norm_sq(s) * r[k]);
    let (joint, task) = (g_hat_after_one_step("joint"), g_hat_after_one_step("task"));
    let (q_basis, x_basis) = (
        by_hand([0.0, std::f64::consts::FRAC_PI_2]),
        by_hand([1.0, 1.0]),
    );
    for k in 0..2 {
        assert!(
            (joint[k] - q_basis[k]).abs() < 1e-12,
            "joint inputs: {joint} vs {q_basis:?}"
        );
        assert!(
            (task[k] - x_basis[k]).abs() < 1e-12,
            "task inputs: {task} vs {x_basis:?}"
        );
    }
    assert!(
        (joint[0] - task[0]).abs() > 1e-9,
        "the inputs make no difference"
    );
}
