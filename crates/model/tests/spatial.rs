//! The spatial model on its own: the paper's arm from its URDF equals the analytic arm, and
//! on spatial arms the properties every rigid-body model has (dM/dt = C + C^T, C dq + G =
//! h, M symmetric positive definite, J and dJ dq the derivatives of the tip's motion).

use std::path::PathBuf;

use nalgebra::{DMatrix, DVector, Vector3};
use nerve_model::urdf::{UrdfArm, from_urdf_file};
use nerve_model::{Manipulator, TwoLinkArm};

fn config(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(rel)
}

/// A small deterministic generator (no dependency for random states).
struct Lcg(u64);

impl Lcg {
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        lo + (hi - lo) * ((self.0 >> 11) as f64 / (1u64 << 53) as f64)
    }
    fn vector(&mut self, n: usize, lo: f64, hi: f64) -> DVector<f64> {
        DVector::from_iterator(n, (0..n).map(|_| self.uniform(lo, hi)))
    }
}

fn close(a: &DMatrix<f64>, b: &DMatrix<f64>, tol: f64) -> bool {
    (a - b).norm() <= tol * b.norm().max(1.0)
}

#[test]
fn the_paper_arm_from_its_urdf_is_the_analytic_arm() {
    let arm = from_urdf_file(&config("urdf/paper-two-link.urdf"), "tip").unwrap();
    let model = arm.model.with_gravity(Vector3::new(0.0, 0.0, -10.0));
    let paper = TwoLinkArm::paper();
    assert_eq!(
        arm.joints.iter().map(|j| j.effort).collect::<Vec<_>>(),
        [300.0, 200.0]
    );
    let mut rng = Lcg(7);
    let (mut m, mut m_ref) = (DMatrix::zeros(2, 2), DMatrix::zeros(2, 2));
    let (mut c, mut c_ref) = (DMatrix::zeros(2, 2), DMatrix::zeros(2, 2));
    let (mut j, mut j_ref) = (DMatrix::zeros(6, 2), DMatrix::zeros(2, 2));
    let mut dj_ref = DMatrix::zeros(2, 2);
    let (mut g, mut g_ref) = (DVector::zeros(2), DVector::zeros(2));
    for _ in 0..1000 {
        let q = rng.vector(2, -3.0, 3.0);
        let dq = rng.vector(2, -2.0, 2.0);
        model.mass_matrix(&q, &mut m);
        paper.mass_matrix(&q, &mut m_ref);
        assert!(close(&m, &m_ref, 1e-12), "M {m} vs {m_ref}");
        model.coriolis_matrix(&q, &dq, &mut c);
        paper.coriolis_matrix(&q, &dq, &mut c_ref);
        assert!(close(&c, &c_ref, 1e-12), "C {c} vs {c_ref}");
        model.gravity(&q, &mut g);
        paper.gravity(&q, &mut g_ref);
        assert!(
            (&g - &g_ref).norm() <= 1e-12 * g_ref.norm().max(1.0),
            "G {g} vs {g_ref}"
        );
        // The paper's (x, y) is the URDF's (x, z).
        let p = model.tip_pose(&q).translation.vector;
        let x = paper.end_effector(&q);
        assert!((p.x - x.x).abs() < 1e-12 && (p.z - x.y).abs() < 1e-12 && p.y.abs() < 1e-12);
        model.tip_jacobian(&q, &mut j);
        paper.jacobian(&q, &mut j_ref);
        let planar = DMatrix::from_fn(2, 2, |r, k| j[(if r == 0 { 0 } else { 2 }, k)]);
        assert!(close(&planar, &j_ref, 1e-12), "J {j} vs {j_ref}");
        let a = model.tip_jacobian_dot_dq(&q, &dq);
        paper.jacobian_dot(&q, &dq, &mut dj_ref);
        let a_ref = &dj_ref * &dq;
        assert!((a.x - a_ref[0]).abs() < 1e-11 && (a.z - a_ref[1]).abs() < 1e-11);
    }
}

/// Spatial arms nerve ships or tests with, from the URDFs in the repository.
fn spatial_arms() -> Vec<(UrdfArm, &'static str)> {
    // A three-axis arm with offsets and a tilted axis: nothing planar about it.
    let text = r#"<robot name="spatial3">
      <link name="base"/>
      <link name="a"><inertial><origin xyz="0.1 0.02 0.3" rpy="0.1 0.2 0.3"/><mass value="3"/>
        <inertia ixx="0.05" ixy="0.001" ixz="-0.002" iyy="0.04" iyz="0.003" izz="0.02"/></inertial></link>
      <link name="b"><inertial><origin xyz="0.25 0 0.01"/><mass value="2"/>
        <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.03"/></inertial></link>
      <link name="c"><inertial><origin xyz="0 0.1 0"/><mass value="0.7"/>
        <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.002"/></inertial></link>
      <link name="slide"><inertial><origin xyz="0 0 0.05"/><mass value="0.3"/>
        <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial></link>
      <link name="flange"/>
      <joint name="j1" type="revolute"><parent link="base"/><child link="a"/>
        <origin xyz="0 0 0.2"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="100" velocity="3"/></joint>
      <joint name="j2" type="revolute"><parent link="a"/><child link="b"/>
        <origin xyz="0.05 0 0.4" rpy="1.5707963 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="100" velocity="3"/></joint>
      <joint name="j3" type="revolute"><parent link="b"/><child link="c"/>
        <origin xyz="0.5 0 0" rpy="0 0.3 0"/><axis xyz="0.3 0.2 0.9"/><limit lower="-3" upper="3" effort="50" velocity="3"/></joint>
      <joint name="j4" type="prismatic"><parent link="c"/><child link="slide"/>
        <origin xyz="0 0.2 0"/><axis xyz="0 1 0"/><limit lower="0" upper="0.1" effort="20" velocity="1"/></joint>
      <joint name="f" type="fixed"><parent link="slide"/><child link="flange"/>
        <origin xyz="0 0.05 0.02" rpy="0.2 0 0"/></joint>
    </robot>"#;
    vec![
        (
            nerve_model::urdf::from_urdf_str(text, "flange").unwrap(),
            "spatial3",
        ),
        (
            from_urdf_file(&config("urdf/ur5e.urdf"), "tool0").unwrap(),
            "ur5e",
        ),
        (
            from_urdf_file(&config("urdf/panda.urdf"), "panda_hand_tcp").unwrap(),
            "panda",
        ),
    ]
}

/// As a [`Manipulator`] a spatial arm's task space is its tip's position: J and dJ the
/// position rows of the tip's Jacobian and of its rate, dJ the derivative of J along the
/// motion, G the gradient of V, and scaling every mass scales M, C and G.
#[test]
fn spatial_arms_as_manipulators_are_consistent() {
    let mut rng = Lcg(5);
    for (arm, name) in spatial_arms() {
        let model = &arm.model;
        let n = model.dof();
        assert_eq!(Manipulator::task_dim(model), 3);
        let (mut j6, mut dj6) = (DMatrix::zeros(6, n), DMatrix::zeros(6, n));
        let (mut jp, mut jm) = (DMatrix::zeros(6, n), DMatrix::zeros(6, n));
        let (mut j3, mut dj3) = (DMatrix::zeros(3, n), DMatrix::zeros(3, n));
        let mut g = DVector::zeros(n);
        let mut heavy = model.clone();
        for k in 0..n {
            heavy.set_link_mass(k, 2.0 * model.link_mass(k));
            assert_eq!(heavy.link_mass(k), 2.0 * model.link_mass(k));
        }
        for _ in 0..200 {
            let q = rng.vector(n, -1.0, 1.0);
            let dq = rng.vector(n, -2.0, 2.0);
            let eps = 1e-6;
            model.tip_jacobian(&q, &mut j6);
            model.tip_jacobian_dot(&q, &dq, &mut dj6);
            model.tip_jacobian(&(&q + &dq * eps), &mut jp);
            model.tip_jacobian(&(&q - &dq * eps), &mut jm);
            let dj_fd = (&jp - &jm) / (2.0 * eps);
            assert!(close(&dj6, &dj_fd, 1e-7), "{name}: dJ {dj6} vs {dj_fd}");
            let a = model.tip_jacobian_dot_dq(&q, &dq);
            assert!(
                (&dj6 * &dq - a).norm() < 1e-10 * a.norm().max(1.0),
                "{name}"
            );
            Manipulator::jacobian(model, &q, &mut j3);
            Manipulator::jacobian_dot(model, &q, &dq, &mut dj3);
            assert_eq!(j3, j6.rows(0, 3), "{name}");
            assert_eq!(dj3, dj6.rows(0, 3), "{name}");
            assert_eq!(
                Manipulator::end_effector(model, &q),
                model.tip_pose(&q).translation.vector
            );
            // G = dV/dq.
            model.gravity(&q, &mut g);
            for i in 0..n {
                let mut e = DVector::zeros(n);
                e[i] = eps;
                let dv = (model.potential_energy(&(&q + &e)) - model.potential_energy(&(&q - &e)))
                    / (2.0 * eps);
                assert!((dv - g[i]).abs() < 1e-6 * g.norm().max(1.0), "{name}: G{i}");
            }
            let (mut a, mut b) = (DMatrix::zeros(n, n), DMatrix::zeros(n, n));
            model.coriolis_matrix(&q, &dq, &mut a);
            heavy.coriolis_matrix(&q, &dq, &mut b);
            assert!(close(&b, &(2.0 * &a), 1e-13), "{name}: C scales");
            model.mass_matrix(&q, &mut a);
            heavy.mass_matrix(&q, &mut b);
            assert!(close(&b, &(2.0 * &a), 1e-13), "{name}: M scales");
            let mut gh = DVector::zeros(n);
            heavy.gravity(&q, &mut gh);
            assert!(
                (&gh - 2.0 * &g).norm() < 1e-12 * g.norm().max(1.0),
                "{name}: G scales"
            );
        }
    }
}

#[test]
fn spatial_arms_have_the_properties_of_rigid_bodies() {
    let mut rng = Lcg(11);
    for (arm, name) in spatial_arms() {
        let model = &arm.model;
        let n = model.dof();
        let (mut m, mut c) = (DMatrix::zeros(n, n), DMatrix::zeros(n, n));
        let (mut m_plus, mut m_minus) = (DMatrix::zeros(n, n), DMatrix::zeros(n, n));
        let (mut g, mut h) = (DVector::zeros(n), DVector::zeros(n));
        let mut j = DMatrix::zeros(6, n);
        for _ in 0..200 {
            let q = rng.vector(n, -1.0, 1.0);
            let dq = rng.vector(n, -2.0, 2.0);
            model.mass_matrix(&q, &mut m);
            assert!((&m - m.transpose()).norm() < 1e-14, "{name}: M symmetric");
            assert!(
                m.clone().cholesky().is_some(),
                "{name}: M positive definite"
            );
            // dM/dt = C + C^T, by central differences along dq.
            let eps = 1e-6;
            model.mass_matrix(&(&q + &dq * eps), &mut m_plus);
            model.mass_matrix(&(&q - &dq * eps), &mut m_minus);
            let m_dot = (&m_plus - &m_minus) / (2.0 * eps);
            model.coriolis_matrix(&q, &dq, &mut c);
            assert!(
                close(&(&c + c.transpose()), &m_dot, 1e-7),
                "{name}: dM/dt = C + C^T"
            );
            // C dq + G = h, and inverse dynamics at ddq is M ddq + h.
            model.gravity(&q, &mut g);
            model.bias(&q, &dq, &mut h);
            assert!(
                (&c * &dq + &g - &h).norm() < 1e-10 * h.norm().max(1.0),
                "{name}: h"
            );
            let ddq = rng.vector(n, -1.0, 1.0);
            let mut tau = DVector::zeros(n);
            model.inverse_dynamics(&q, &dq, &ddq, &mut tau);
            assert!(
                (&m * &ddq + &h - &tau).norm() < 1e-10 * tau.norm().max(1.0),
                "{name}"
            );
            // Forward dynamics inverts it.
            let (mut scratch, mut back) = (DMatrix::zeros(n, n), DVector::zeros(n));
            model
                .forward_dynamics(&q, &dq, &tau, &mut scratch, &mut back)
                .unwrap();
            assert!((&back - &ddq).norm() < 1e-9, "{name}: forward dynamics");
            // One call gives what the separate ones do.
            let (mut m1, mut c1, mut g1, mut j1) = (
                DMatrix::zeros(n, n),
                DMatrix::zeros(n, n),
                DVector::zeros(n),
                DMatrix::zeros(6, n),
            );
            let a1 = model.terms(&q, &dq, &mut m1, &mut c1, &mut g1, &mut j1);
            model.tip_jacobian(&q, &mut j);
            assert_eq!(m1, m, "{name}: terms M");
            assert!(close(&c1, &c, 1e-13), "{name}: terms C");
            assert!(
                (&g1 - &g).norm() <= 1e-13 * g.norm().max(1.0),
                "{name}: terms G"
            );
            assert_eq!(j1, j, "{name}: terms J");
            assert_eq!(
                a1,
                model.tip_jacobian_dot_dq(&q, &dq),
                "{name}: terms dJ dq"
            );
            // So does the articulated-body algorithm, and with joints locked it solves the
            // reduced system M_ff ddq_f = (tau - h)_f at ddq_locked = 0.
            let mut aba = DVector::zeros(n);
            assert!(model.articulated_body(&q, &dq, &tau, 0, &mut aba));
            assert!(
                (&aba - &ddq).norm() < 1e-9,
                "{name}: ABA {aba} against {ddq}"
            );
            let locked: u64 = (1 << (n / 2)) | 1;
            assert!(model.articulated_body(&q, &dq, &tau, locked, &mut aba));
            let free: Vec<usize> = (0..n).filter(|i| locked >> i & 1 == 0).collect();
            let m_ff = DMatrix::from_fn(free.len(), free.len(), |a, b| m[(free[a], free[b])]);
            let rhs = DVector::from_fn(free.len(), |a, _| tau[free[a]] - h[free[a]]);
            let reduced = m_ff.cholesky().unwrap().solve(&rhs);
            for (a, &i) in free.iter().enumerate() {
                assert!(
                    (aba[i] - reduced[a]).abs() < 1e-9 * reduced.norm().max(1.0),
                    "{name}: locked ABA joint {i}"
                );
            }
            assert!(
                (0..n)
                    .filter(|i| locked >> i & 1 == 1)
                    .all(|i| aba[i] == 0.0)
            );
            // J dq is the tip's velocity, dJ dq its acceleration at ddq = 0 (differences
            // of the pose along the motion q(t) = q + dq t).
            model.tip_jacobian(&q, &mut j);
            let pose = |t: f64| model.tip_pose(&(&q + &dq * t));
            let (p0, pp, pm) = (pose(0.0), pose(eps), pose(-eps));
            let v = (pp.translation.vector - pm.translation.vector) / (2.0 * eps);
            let jv = &j * &dq;
            assert!(
                (jv.fixed_rows::<3>(0) - v).norm() < 1e-7,
                "{name}: J linear"
            );
            let rot = (pp.rotation * pm.rotation.inverse()).scaled_axis() / (2.0 * eps);
            assert!(
                (jv.fixed_rows::<3>(3) - rot).norm() < 1e-7,
                "{name}: J angular"
            );
            let step = 1e-4;
            let (ap, am) = (pose(step), pose(-step));
            let acc = (ap.translation.vector - 2.0 * p0.translation.vector + am.translation.vector)
                / (step * step);
            let a = model.tip_jacobian_dot_dq(&q, &dq);
            assert!(
                (a.fixed_rows::<3>(0) - acc).norm() < 1e-5 * acc.norm().max(1.0),
                "{name}: dJ dq {} vs {acc}",
                a.fixed_rows::<3>(0)
            );
        }
    }
}
