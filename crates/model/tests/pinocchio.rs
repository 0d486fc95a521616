//! nerve's spatial model against Pinocchio 4.1.0 (PyPI `pin`, installed by tools/setup.sh):
//! for arms of PyPI's example-robot-data 6.0.0 (UR5, Panda with its two prismatic fingers,
//! xArm 7), at 1000 random states each, M, C, G, h = C dq + G, forward dynamics, the tip's
//! pose, its Jacobian and dJ dq, each within 1e-10 of Pinocchio's (norm-wise, relative to
//! the larger of 1 and Pinocchio's norm). tools/peers/pinocchio_dump.py writes Pinocchio's.

use std::path::{Path, PathBuf};
use std::process::Command;

use nalgebra::{DMatrix, DVector, Matrix3};
use nerve_model::urdf::from_urdf_file;
use serde_json::Value;

const SAMPLES: usize = 1000;
const TOLERANCE: f64 = 1e-10;

fn robots_dir() -> PathBuf {
    let out = Command::new("python3")
        .args([
            "-c",
            "from importlib.metadata import distribution as d; \
             print(d('example-robot-data').locate_file('cmeel.prefix/share/example-robot-data/robots'))",
        ])
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "example-robot-data 6.0.0 (tools/setup.sh installs it): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    PathBuf::from(String::from_utf8(out.stdout).unwrap().trim())
}

fn pinocchio(urdf: &Path, tip: &str, seed: u64) -> Value {
    let script =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tools/peers/pinocchio_dump.py");
    let out = Command::new("python3")
        .arg(script)
        .arg(urdf)
        .args([tip, &SAMPLES.to_string(), &seed.to_string()])
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "pinocchio_dump.py {}: {}",
        urdf.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn vector(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn matrix(v: &Value) -> Vec<Vec<f64>> {
    v.as_array().unwrap().iter().map(vector).collect()
}

/// ||ours - theirs|| within the tolerance of max(||theirs||, 1).
fn check(what: &str, robot: &str, k: usize, ours: &[f64], theirs: &[f64], worst: &mut f64) {
    let diff: f64 = ours
        .iter()
        .zip(theirs)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    let scale = theirs.iter().map(|b| b * b).sum::<f64>().sqrt().max(1.0);
    *worst = worst.max(diff / scale);
    assert!(
        diff <= TOLERANCE * scale,
        "{robot}, sample {k}: {what} differs by {diff:e} (scale {scale:e})\n ours   {ours:?}\n theirs {theirs:?}"
    );
}

fn compare(robot: &str, rel: &str, tip: &str, seed: u64) {
    compare_file(robot, &robots_dir().join(rel), tip, seed);
}

fn compare_file(robot: &str, urdf: &Path, tip: &str, seed: u64) {
    let arm = from_urdf_file(urdf, tip).unwrap();
    let model = &arm.model;
    let reference = pinocchio(urdf, tip, seed);
    let n = model.dof();
    // Pinocchio's q order to ours, by joint name.
    let names: Vec<String> = reference["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_owned())
        .collect();
    assert_eq!(names.len(), n, "{robot}: joints {names:?}");
    let ours_of: Vec<usize> = names
        .iter()
        .map(|name| {
            arm.joints
                .iter()
                .position(|j| &j.name == name)
                .unwrap_or_else(|| panic!("{robot}: no joint {name}"))
        })
        .collect();
    assert_eq!(
        vector(&reference["gravity"]),
        model.gravity_vector().as_slice()
    );
    let reorder = |v: &[f64]| {
        let mut out = DVector::zeros(n);
        for (a, &i) in ours_of.iter().enumerate() {
            out[i] = v[a];
        }
        out
    };
    // Ours, in Pinocchio's order, row-major.
    let square = |m: &DMatrix<f64>| -> Vec<f64> {
        (0..n)
            .flat_map(|a| (0..n).map(move |b| (a, b)))
            .map(|(a, b)| m[(ours_of[a], ours_of[b])])
            .collect()
    };
    let (mut m, mut c) = (DMatrix::zeros(n, n), DMatrix::zeros(n, n));
    let (mut g, mut h, mut ddq) = (DVector::zeros(n), DVector::zeros(n), DVector::zeros(n));
    let mut j = DMatrix::zeros(6, n);
    let mut scratch = DMatrix::zeros(n, n);
    let mut worst = 0.0f64;
    let samples = reference["samples"].as_array().unwrap();
    assert_eq!(samples.len(), SAMPLES);
    for (k, s) in samples.iter().enumerate() {
        let q = reorder(&vector(&s["q"]));
        let dq = reorder(&vector(&s["dq"]));
        let tau = reorder(&vector(&s["tau"]));
        let flat = |v: &Value| matrix(v).concat();
        model.mass_matrix(&q, &mut m);
        check("M", robot, k, &square(&m), &flat(&s["M"]), &mut worst);
        model.coriolis_matrix(&q, &dq, &mut c);
        check("C", robot, k, &square(&c), &flat(&s["C"]), &mut worst);
        let in_order = |v: &DVector<f64>| -> Vec<f64> { ours_of.iter().map(|&i| v[i]).collect() };
        model.gravity(&q, &mut g);
        check("G", robot, k, &in_order(&g), &vector(&s["G"]), &mut worst);
        model.bias(&q, &dq, &mut h);
        check(
            "C dq + G",
            robot,
            k,
            &in_order(&h),
            &vector(&s["h"]),
            &mut worst,
        );
        model
            .forward_dynamics(&q, &dq, &tau, &mut scratch, &mut ddq)
            .unwrap();
        check(
            "ddq",
            robot,
            k,
            &in_order(&ddq),
            &vector(&s["ddq"]),
            &mut worst,
        );
        // The articulated-body algorithm the simulator integrates, against Pinocchio's aba.
        assert!(model.articulated_body(&q, &dq, &tau, 0, &mut ddq));
        check(
            "ddq (articulated body)",
            robot,
            k,
            &in_order(&ddq),
            &vector(&s["ddq"]),
            &mut worst,
        );
        let pose = model.tip_pose(&q);
        check(
            "tip position",
            robot,
            k,
            pose.translation.vector.as_slice(),
            &vector(&s["p"]),
            &mut worst,
        );
        let r = matrix(&s["R"]);
        let theirs = Matrix3::from_fn(|a, b| r[a][b]);
        let ours = pose.rotation.to_rotation_matrix().into_inner();
        check(
            "tip rotation",
            robot,
            k,
            ours.as_slice(),
            theirs.as_slice(),
            &mut worst,
        );
        model.tip_jacobian(&q, &mut j);
        let jr = matrix(&s["J"]);
        let ours_j: Vec<f64> = (0..6)
            .flat_map(|row| (0..n).map(move |a| (row, a)))
            .map(|(row, a)| j[(row, ours_of[a])])
            .collect();
        check("J", robot, k, &ours_j, &jr.concat(), &mut worst);
        let a = model.tip_jacobian_dot_dq(&q, &dq);
        check(
            "dJ dq",
            robot,
            k,
            a.as_slice(),
            &vector(&s["dJdq"]),
            &mut worst,
        );
    }
    eprintln!("{robot}: {n} joints, {SAMPLES} states, worst relative difference {worst:.1e}");
}

fn require_pinocchio() -> bool {
    nerve_can::testing::require_python_modules(&[("pinocchio", "4.1.0")])
}

#[test]
fn ur5_equals_pinocchio() {
    if require_pinocchio() {
        compare("ur5", "ur_description/urdf/ur5_robot.urdf", "tool0", 1);
    }
}

#[test]
fn panda_with_its_fingers_equals_pinocchio() {
    if require_pinocchio() {
        compare(
            "panda",
            "panda_description/urdf/panda.urdf",
            "panda_hand_tcp",
            2,
        );
    }
}

/// The UR5e nerve ships (configs/urdf/ur5e.urdf, from Universal Robots' description).
#[test]
fn the_shipped_ur5e_equals_pinocchio() {
    if require_pinocchio() {
        let urdf = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs/urdf/ur5e.urdf");
        compare_file("ur5e", &urdf, "tool0", 4);
    }
}

/// The Panda nerve ships (configs/urdf/panda.urdf, from Franka's description: seven
/// joints, the hand fixed).
#[test]
fn the_shipped_panda_equals_pinocchio() {
    if require_pinocchio() {
        let urdf = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs/urdf/panda.urdf");
        compare_file("panda-7", &urdf, "panda_hand_tcp", 5);
    }
}

#[test]
fn xarm7_equals_pinocchio() {
    if require_pinocchio() {
        compare("xarm7", "xarm_description/urdf/xarm7.urdf", "link_eef", 3);
    }
}
