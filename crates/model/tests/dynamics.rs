//! Properties of the models on random states: the structure the controllers' proofs rely on
//! (M SPD, dM/dt - 2C skew), agreement between the analytic arm and the general chain, and
//! kinematics consistent with finite differences.

use std::f64::consts::FRAC_PI_2;

use nalgebra::{DMatrix, DVector};
use nerve_model::{
    LinkShape, Manipulator, PlanarChain, PlanarLink, TwoLinkArm, cholesky_solve_in_place,
    task_space_dynamics,
};
use proptest::prelude::*;

fn chain(masses: &[f64], lengths: &[f64], shape: LinkShape) -> PlanarChain {
    let links = masses
        .iter()
        .zip(lengths)
        .map(|(&m, &l)| PlanarLink::new(m, l, shape))
        .collect();
    PlanarChain::new(links, 9.81)
}

fn models() -> Vec<Box<dyn Manipulator>> {
    vec![
        Box::new(TwoLinkArm::paper()),
        Box::new(chain(
            &[1.0, 2.0, 0.5],
            &[0.7, 0.4, 0.3],
            LinkShape::UniformRod,
        )),
        Box::new(chain(
            &[3.0, 2.0, 1.0, 0.8, 0.5, 0.2],
            &[0.5; 6],
            LinkShape::UniformRod,
        )),
        Box::new(chain(
            &[1.0, 1.0, 1.0, 1.0],
            &[0.3, 0.6, 0.2, 0.4],
            LinkShape::PointMassAtTip,
        )),
    ]
}

fn state(n: usize, raw: &[f64]) -> (DVector<f64>, DVector<f64>) {
    (
        DVector::from_fn(n, |i, _| raw[i]),
        DVector::from_fn(n, |i, _| raw[n + i]),
    )
}

fn max_abs(a: &DMatrix<f64>) -> f64 {
    a.iter().fold(0.0, |m, v| m.max(v.abs()))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn mass_matrix_is_symmetric_positive_definite(raw in prop::collection::vec(-3.0..3.0f64, 16)) {
        for model in models() {
            let n = model.dof();
            let (q, _) = state(n, &raw);
            let mut m = DMatrix::zeros(n, n);
            model.mass_matrix(&q, &mut m);
            prop_assert!(max_abs(&(&m - m.transpose())) < 1e-12);
            let eig = m.clone().symmetric_eigen();
            prop_assert!(eig.eigenvalues.min() > 0.0, "eigenvalues {}", eig.eigenvalues);
        }
    }

    #[test]
    fn mass_matrix_rate_minus_twice_coriolis_is_skew(raw in prop::collection::vec(-3.0..3.0f64, 16)) {
        for model in models() {
            let n = model.dof();
            let (q, dq) = state(n, &raw);
            // dM/dt along the motion by a central difference in time.
            let h = 1e-6;
            let (mut m_plus, mut m_minus) = (DMatrix::zeros(n, n), DMatrix::zeros(n, n));
            model.mass_matrix(&(&q + &dq * h), &mut m_plus);
            model.mass_matrix(&(&q - &dq * h), &mut m_minus);
            let dm = (m_plus - m_minus) / (2.0 * h);
            let mut c = DMatrix::zeros(n, n);
            model.coriolis_matrix(&q, &dq, &mut c);
            let s = &dm - 2.0 * &c;
            let scale = 1.0 + max_abs(&dm);
            prop_assert!(max_abs(&(&s + s.transpose())) < 1e-6 * scale, "S + S^T = {}", &s + s.transpose());
        }
    }

    #[test]
    fn bias_is_coriolis_times_velocity_plus_gravity(raw in prop::collection::vec(-3.0..3.0f64, 16)) {
        for model in models() {
            let n = model.dof();
            let (q, dq) = state(n, &raw);
            let (mut c, mut g, mut h) = (DMatrix::zeros(n, n), DVector::zeros(n), DVector::zeros(n));
            model.coriolis_matrix(&q, &dq, &mut c);
            model.gravity(&q, &mut g);
            model.bias(&q, &dq, &mut h);
            prop_assert!((&h - (&c * &dq + &g)).amax() < 1e-10);
        }
    }

    #[test]
    fn newton_euler_equals_composite_rigid_body_form(raw in prop::collection::vec(-3.0..3.0f64, 18)) {
        for shape in [LinkShape::UniformRod, LinkShape::PointMassAtTip] {
            let arm = chain(&[3.0, 2.0, 1.0, 0.8, 0.5, 0.2], &[0.5, 0.4, 0.6, 0.3, 0.2, 0.1], shape);
            let (q, dq) = state(6, &raw);
            let ddq = DVector::from_fn(6, |i, _| raw[12 + i]);
            let mut tau = DVector::zeros(6);
            arm.inverse_dynamics(&q, &dq, &ddq, &mut tau);
            let (mut m, mut c, mut g) = (DMatrix::zeros(6, 6), DMatrix::zeros(6, 6), DVector::zeros(6));
            arm.mass_matrix(&q, &mut m);
            arm.coriolis_matrix(&q, &dq, &mut c);
            arm.gravity(&q, &mut g);
            prop_assert!((&tau - (&m * &ddq + &c * &dq + &g)).amax() < 1e-10);
        }
    }

    #[test]
    fn two_point_mass_chain_equals_the_analytic_arm(raw in prop::collection::vec(-3.0..3.0f64, 4)) {
        let arm = TwoLinkArm { m1: 2.0, m2: 1.0, l1: 1.0, l2: 1.0, g: 10.0 };
        let mut ch = chain(&[2.0, 1.0], &[1.0, 1.0], LinkShape::PointMassAtTip);
        ch = PlanarChain::new(ch.links().to_vec(), 10.0);
        let (q, dq) = state(2, &raw);
        let pairs: [(&dyn Manipulator, &str); 2] = [(&arm, "analytic"), (&ch, "chain")];
        let mut out = Vec::new();
        for (model, _) in pairs {
            let (mut m, mut c, mut g, mut h) =
                (DMatrix::zeros(2, 2), DMatrix::zeros(2, 2), DVector::zeros(2), DVector::zeros(2));
            let (mut j, mut dj) = (DMatrix::zeros(2, 2), DMatrix::zeros(2, 2));
            model.mass_matrix(&q, &mut m);
            model.coriolis_matrix(&q, &dq, &mut c);
            model.gravity(&q, &mut g);
            model.bias(&q, &dq, &mut h);
            model.jacobian(&q, &mut j);
            model.jacobian_dot(&q, &dq, &mut dj);
            out.push((m, c, g, h, j, dj, model.end_effector(&q), model.potential_energy(&q)));
        }
        let (a, b) = (&out[0], &out[1]);
        prop_assert!(max_abs(&(&a.0 - &b.0)) < 1e-12, "M");
        prop_assert!(max_abs(&(&a.1 - &b.1)) < 1e-12, "C");
        prop_assert!((&a.2 - &b.2).amax() < 1e-12, "G");
        prop_assert!((&a.3 - &b.3).amax() < 1e-12, "bias");
        prop_assert!(max_abs(&(&a.4 - &b.4)) < 1e-12, "J");
        prop_assert!(max_abs(&(&a.5 - &b.5)) < 1e-12, "dJ");
        prop_assert!((a.6 - b.6).amax() < 1e-12, "x");
        prop_assert!((a.7 - b.7).abs() < 1e-12, "V");
    }

    #[test]
    fn jacobians_match_finite_differences(raw in prop::collection::vec(-3.0..3.0f64, 16)) {
        for model in models() {
            let n = model.dof();
            let (q, dq) = state(n, &raw);
            let h = 1e-6;
            let (mut j, mut dj) = (DMatrix::zeros(2, n), DMatrix::zeros(2, n));
            model.jacobian(&q, &mut j);
            model.jacobian_dot(&q, &dq, &mut dj);
            for i in 0..n {
                let mut e = DVector::zeros(n);
                e[i] = h;
                let col = (model.end_effector(&(&q + &e)) - model.end_effector(&(&q - &e))) / (2.0 * h);
                prop_assert!((col.x - j[(0, i)]).abs() < 1e-7 && (col.y - j[(1, i)]).abs() < 1e-7);
            }
            let (mut jp, mut jm) = (DMatrix::zeros(2, n), DMatrix::zeros(2, n));
            model.jacobian(&(&q + &dq * h), &mut jp);
            model.jacobian(&(&q - &dq * h), &mut jm);
            prop_assert!(max_abs(&((jp - jm) / (2.0 * h) - &dj)) < 1e-6);
        }
    }

    #[test]
    fn cholesky_solve_matches_lu(raw in prop::collection::vec(-3.0..3.0f64, 16)) {
        let model = chain(&[3.0, 2.0, 1.0, 0.8, 0.5, 0.2], &[0.5; 6], LinkShape::UniformRod);
        let q = DVector::from_fn(6, |i, _| raw[i]);
        let b = DVector::from_fn(6, |i, _| raw[6 + i % 10]);
        let mut m = DMatrix::zeros(6, 6);
        model.mass_matrix(&q, &mut m);
        let expected = m.clone().lu().solve(&b).unwrap();
        let mut x = b.clone();
        cholesky_solve_in_place(&mut m, &mut x).unwrap();
        prop_assert!((x - expected).amax() < 1e-9);
    }
}

#[test]
fn cholesky_rejects_an_indefinite_matrix() {
    let mut a = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
    let mut b = DVector::from_element(2, 1.0);
    assert_eq!(
        cholesky_solve_in_place(&mut a, &mut b).unwrap_err().pivot,
        1
    );
}

#[test]
fn task_space_model_at_the_paper_pose() {
    // MODEL.md's check: at q = (0, pi/2) with the paper's masses, Mx = diag(1, 3), Gx = (0, 30).
    let arm = TwoLinkArm::paper();
    let q = DVector::from_vec(vec![0.0, FRAC_PI_2]);
    let dq = DVector::zeros(2);
    let (mut m, mut c, mut g) = (
        DMatrix::zeros(2, 2),
        DMatrix::zeros(2, 2),
        DVector::zeros(2),
    );
    let (mut j, mut dj) = (DMatrix::zeros(2, 2), DMatrix::zeros(2, 2));
    arm.mass_matrix(&q, &mut m);
    arm.coriolis_matrix(&q, &dq, &mut c);
    arm.gravity(&q, &mut g);
    arm.jacobian(&q, &mut j);
    arm.jacobian_dot(&q, &dq, &mut dj);
    let task = task_space_dynamics(&m, &c, &g, &j, &dj).expect("regular pose");
    let expected_mx = nalgebra::Matrix2::new(1.0, 0.0, 0.0, 3.0);
    assert!((task.mx - expected_mx).amax() < 1e-12, "Mx = {}", task.mx);
    assert!(
        (task.gx - nalgebra::Vector2::new(0.0, 30.0)).amax() < 1e-12,
        "Gx = {}",
        task.gx
    );
    let x = arm.end_effector(&q);
    assert!((x - nalgebra::Vector3::new(1.0, 1.0, 0.0)).amax() < 1e-12);
}

#[test]
fn task_space_transform_is_refused_at_a_singular_pose() {
    let arm = TwoLinkArm::paper();
    let q = DVector::from_vec(vec![0.3, 0.0]);
    let (mut m, mut c, mut g) = (
        DMatrix::zeros(2, 2),
        DMatrix::zeros(2, 2),
        DVector::zeros(2),
    );
    let (mut j, dj) = (DMatrix::zeros(2, 2), DMatrix::zeros(2, 2));
    arm.mass_matrix(&q, &mut m);
    arm.coriolis_matrix(&q, &q, &mut c);
    arm.gravity(&q, &mut g);
    arm.jacobian(&q, &mut j);
    assert!(task_space_dynamics(&m, &c, &g, &j, &dj).is_none());
}

#[test]
fn payload_change_moves_the_inertia() {
    let mut arm = TwoLinkArm::paper();
    arm.set_link_mass(1, 1.5);
    assert_eq!(arm.link_mass(1), 1.5);
    let mut rod = chain(&[1.0, 2.0], &[1.0, 1.0], LinkShape::UniformRod);
    rod.set_link_mass(1, 4.0);
    assert_eq!(rod.links()[1].inertia, 4.0 / 12.0);
}
