//! A cell on a URDF arm: the arm read at load (relative to the config file, through
//! `extends` too), its limits the cell's defaults, a cell that loosens them refused naming
//! the joint, and what a planar cell's keys mean for a URDF one.

use std::path::{Path, PathBuf};

use nerve_config::{CellConfig, PerAxis};
use nerve_model::Manipulator;

fn configs_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs")
}

/// The shipped UR5e cell's text with `from` replaced by `to`, loaded from a file beside it
/// (so its relative URDF path resolves as the shipped one's does).
fn ur5e_edited(name: &str, from: &str, to: &str) -> Result<CellConfig, Vec<String>> {
    let text = std::fs::read_to_string(configs_dir().join("ur5e-joint.toml")).unwrap();
    assert!(text.contains(from), "ur5e-joint.toml has no {from:?}");
    let dir = std::env::temp_dir().join(format!("nerve-urdf-{}-{name}", std::process::id()));
    std::fs::create_dir_all(dir.join("urdf")).unwrap();
    std::fs::copy(
        configs_dir().join("urdf/ur5e.urdf"),
        dir.join("urdf/ur5e.urdf"),
    )
    .unwrap();
    let path = dir.join("cell.toml");
    std::fs::write(&path, text.replacen(from, to, 1)).unwrap();
    let result = CellConfig::load(&path).map_err(|e| {
        e.problems()
            .iter()
            .map(|p| format!("{}: {}", p.key, p.message))
            .collect()
    });
    std::fs::remove_dir_all(&dir).unwrap();
    result
}

fn refused(name: &str, from: &str, to: &str, key: &str, words: &str) {
    let found = ur5e_edited(name, from, to).expect_err("accepted");
    assert!(
        found
            .iter()
            .any(|p| p.starts_with(&format!("{key}: ")) && p.contains(words)),
        "expected a problem at {key} mentioning {words:?}, got {found:#?}"
    );
}

#[test]
fn the_ur5e_cell_reads_its_arm_and_takes_its_limits_from_the_urdf() {
    let cell = CellConfig::load(&configs_dir().join("ur5e-joint.toml")).unwrap();
    assert_eq!(cell.joints(), 6);
    assert_eq!(cell.task_dim(), 3);
    assert_eq!(
        cell.robot.torque_limit,
        Some(PerAxis::Each(vec![150.0, 150.0, 150.0, 28.0, 28.0, 28.0]))
    );
    let pi = std::f64::consts::PI;
    assert_eq!(
        cell.supervisor.max_joint_velocity,
        Some(PerAxis::Each(vec![pi; 6]))
    );
    // Commands stop short of the URDF's position limits, the supervisor's |q| bound.
    let m = nerve_config::URDF_COMMAND_MARGIN;
    let limits = cell.robot.joint_limits.clone().unwrap();
    assert_eq!(limits[2], [-pi + m, pi - m]);
    assert_eq!(limits[0], [-2.0 * pi + m, 2.0 * pi - m]);
    assert_eq!(
        cell.supervisor.max_joint_position,
        Some(PerAxis::Each(vec![
            2.0 * pi,
            2.0 * pi,
            pi,
            2.0 * pi,
            2.0 * pi,
            2.0 * pi
        ]))
    );
    // The plant's robot is the URDF's arm under the cell's gravity (along -z).
    let robot = cell.plant_robot();
    assert_eq!(robot.dof(), 6);
    let q = nalgebra::DVector::from_column_slice(&[
        0.0,
        -std::f64::consts::FRAC_PI_2,
        pi / 2.0,
        0.0,
        0.0,
        0.0,
    ]);
    let mut g = nalgebra::DVector::zeros(6);
    robot.gravity(&q, &mut g);
    // Pinocchio's gravity torque of this URDF at this pose: [0, -18.439, -18.439, 0, 0, 0].
    assert!(
        (g[1] + 18.439152642).abs() < 1e-6 && (g[2] + 18.439152642).abs() < 1e-6,
        "{g}"
    );
    // The nominal model's masses replace the bodies' (the robustness cells' model error).
    let heavy = ur5e_edited(
        "nominal",
        "[controller.rbf]",
        "[controller.nominal]\nmass = [3.761, 8.058, 2.846, 1.37, 1.3, 0.73]\n\n[controller.rbf]",
    )
    .unwrap();
    assert_eq!(heavy.nominal_robot().link_mass(5), 0.73);
    assert_eq!(heavy.plant_robot().link_mass(5), 0.365);
}

#[test]
fn a_cell_may_tighten_the_urdfs_limits_never_loosen_them() {
    let tight = ur5e_edited(
        "tight",
        "gravity = 9.81",
        "gravity = 9.81\ntorque_limit = [100.0, 100.0, 100.0, 20.0, 20.0, 20.0]",
    )
    .unwrap();
    assert_eq!(
        tight.robot.torque_limit,
        Some(PerAxis::Each(vec![100.0, 100.0, 100.0, 20.0, 20.0, 20.0]))
    );
    refused(
        "loose-torque",
        "gravity = 9.81",
        "gravity = 9.81\ntorque_limit = [150.0, 150.0, 150.0, 28.0, 30.0, 28.0]",
        "robot.torque_limit[4]",
        "30 N m is above the URDF's effort limit of joint 5 (wrist_2_joint) (28 N m)",
    );
    refused(
        "loose-position",
        "gravity = 9.81",
        "gravity = 9.81\njoint_limits = [[-1, 1], [-2, 0], [-4, 4], [-3, 0], [-3, 0], [-1, 1]]",
        "robot.joint_limits[2]",
        "outside the URDF's position limits of joint 3 (elbow_joint)",
    );
    refused(
        "loose-bound",
        "max_tracking_error = 0.5",
        "max_tracking_error = 0.5\nmax_joint_position = 7.0",
        "supervisor.max_joint_position[2]",
        "7 rad is beyond the URDF's position limits of joint 3 (elbow_joint)",
    );
    // A tighter bound brings the default command limits inside it.
    let bounded = ur5e_edited(
        "bound",
        "max_tracking_error = 0.5",
        "max_tracking_error = 0.5\nmax_joint_position = 3.0",
    )
    .unwrap();
    let m = nerve_config::URDF_COMMAND_MARGIN;
    assert_eq!(bounded.robot.joint_limits.unwrap()[0], [-3.0 + m, 3.0 - m]);
    refused(
        "loose-velocity",
        "max_tracking_error = 0.5",
        "max_tracking_error = 0.5\nmax_joint_velocity = 4.0",
        "supervisor.max_joint_velocity[0]",
        "above the URDF's velocity limit of joint 1 (shoulder_pan_joint)",
    );
}

#[test]
fn a_urdf_cell_names_what_is_wrong_with_its_arm() {
    refused(
        "missing-file",
        "urdf = \"urdf/ur5e.urdf\"",
        "urdf = \"urdf/ur10.urdf\"",
        "robot.urdf",
        "ur10.urdf",
    );
    refused(
        "unknown-tip",
        "tip = \"tool0\"",
        "tip = \"flange_tool\"",
        "robot.urdf",
        "the tip link flange_tool is not in the URDF",
    );
    refused("no-tip", "tip = \"tool0\"\n", "", "robot.tip", "missing");
    refused(
        "nominal-length",
        "[controller.rbf]",
        "[controller.nominal]\nlength = [0.1, 0.4, 0.4, 0.1, 0.1, 0.1]\n\n[controller.rbf]",
        "controller.nominal.length",
        "a URDF arm's geometry is its URDF's",
    );
    refused(
        "planar-keys",
        "gravity = 9.81",
        "gravity = 9.81\nmass = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]",
        "robot.mass",
        "not used with model = \"urdf\"",
    );
    refused(
        "q0",
        "q0 = [0.0, -1.3, 1.6, -1.9, -1.5708, 0.0]",
        "q0 = [0.0, -1.3, 1.6]",
        "robot.q0",
        "one per joint",
    );
    refused(
        "task-space",
        "space = \"joint\"",
        "space = \"task\"",
        "controller.space",
        "spatial arm",
    );
}

/// The Panda's URDF gives its joints friction (<dynamics damping friction>): the simulated
/// arm's, unless the cell states its own.
#[test]
fn the_urdfs_joint_friction_is_the_simulated_arms() {
    let cell = CellConfig::load(&configs_dir().join("panda-joint.toml")).unwrap();
    assert_eq!(cell.joints(), 7);
    let f = cell.sim().friction.clone().unwrap();
    assert_eq!(f.viscous, Some(PerAxis::Each(vec![0.003; 7])));
    assert_eq!(f.coulomb, Some(PerAxis::Each(vec![0.2; 7])));
    // The UR5e's are zero: no friction is made up.
    let ur5e = CellConfig::load(&configs_dir().join("ur5e-joint.toml")).unwrap();
    assert!(ur5e.sim().friction.is_none());
}

/// The default command limits end 0.05 rad inside the URDF's: an arm left standing in that
/// margin still loads (it cannot be commanded there, but it may start there), one beyond the
/// URDF's limits is refused naming them.
#[test]
fn an_arm_may_stand_in_the_urdfs_margin_but_not_beyond_its_limits() {
    let home = "q0 = [0.0, -1.3, 1.6,";
    let cell = ur5e_edited("margin", home, "q0 = [0.0, -1.3, 3.12,").unwrap();
    let limits = cell.robot.joint_limits.as_ref().unwrap();
    assert!((limits[2][1] - (std::f64::consts::PI - 0.05)).abs() < 1e-12);
    refused(
        "beyond",
        home,
        "q0 = [0.0, -1.3, 3.2,",
        "robot.q0",
        "joint 3 starts at 3.2 rad, not strictly inside (-3.141592653589793, 3.141592653589793), \
         the URDF's limits",
    );
    // On the limit itself (the supervisor's |q| bound): stopped at its first sag, so refused.
    refused(
        "on-limit",
        home,
        "q0 = [0.0, -1.3, 3.141592653589793,",
        "robot.q0",
        "not strictly inside",
    );
}
