//! A [`SpatialModel`] from a URDF (read by the `urdf-rs` crate): its revolute, continuous,
//! prismatic and fixed joints, joint origins (xyz, rpy) and axes, link inertials (mass,
//! centre of mass, inertia tensor with its own origin), a named tip link, and the joints'
//! limits and `<dynamics damping friction>`.
//!
//! As Pinocchio's `buildModelFromUrdf` reads one: the base is fixed (the root link's inertia
//! and everything fixed to it carry nothing); a fixed joint's child is merged into the
//! body it hangs from; the moving joints are numbered depth first from the root, each
//! parent before its children, siblings in file order; `mimic` is ignored (every joint is
//! its own coordinate); meshes and visuals are never opened. rpy is URDF's
//! R = Rz(yaw) Ry(pitch) Rx(roll).

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Translation3, Unit, UnitQuaternion, Vector3};

use crate::spatial::{Body, BodyInertia, JointKind, SpatialModel, SpatialModelError};

/// What the URDF says of one moving joint beyond the model.
#[derive(Debug, Clone, PartialEq)]
pub struct JointInfo {
    pub name: String,
    pub kind: JointKind,
    /// Position limits (rad or m); infinite for a continuous joint.
    pub lower: f64,
    pub upper: f64,
    /// Velocity (rad/s or m/s) and effort (N m or N) limits as the file gives them.
    pub velocity: f64,
    pub effort: f64,
    /// `<dynamics>`: viscous damping (N m s/rad) and Coulomb friction (N m).
    pub damping: f64,
    pub friction: f64,
}

/// An arm read from a URDF.
#[derive(Debug, Clone, PartialEq)]
pub struct UrdfArm {
    pub name: String,
    pub model: SpatialModel,
    /// One per moving joint, in q's order.
    pub joints: Vec<JointInfo>,
}

/// Why a URDF is not an arm nerve can model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum UrdfModelError {
    #[error("cannot read the URDF {path}: {error}")]
    Read { path: String, error: String },
    #[error("the URDF does not parse: {0}")]
    Parse(String),
    #[error("the URDF has no root link (every link is some joint's child)")]
    NoRoot,
    #[error("the URDF has several root links ({}): one fixed base is needed", .0.join(", "))]
    SeveralRoots(Vec<String>),
    #[error("joint {joint}: parent link {link} is not in the URDF")]
    UnknownParent { joint: String, link: String },
    #[error(
        "joint {joint} is {kind}: nerve models revolute, continuous, prismatic and fixed joints"
    )]
    UnsupportedJoint { joint: String, kind: String },
    #[error("joint {0}: its axis is zero")]
    ZeroAxis(String),
    #[error("the tip link {0} is not in the URDF")]
    UnknownTip(String),
    #[error("the tip link {0} is fixed to the base: no joint moves it")]
    TipOnBase(String),
    #[error("link {link}: {what} is not finite")]
    NotFinite { link: String, what: &'static str },
    #[error(transparent)]
    Model(#[from] SpatialModelError),
}

fn pose(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = p.xyz.0;
    let [roll, pitch, yaw] = p.rpy.0;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(roll, pitch, yaw),
    )
}

/// A link's inertial in its own frame.
fn link_inertia(link: &urdf_rs::Link) -> Result<BodyInertia, UrdfModelError> {
    let i = &link.inertial;
    let t = &i.inertia;
    let tensor = Matrix3::new(
        t.ixx, t.ixy, t.ixz, t.ixy, t.iyy, t.iyz, t.ixz, t.iyz, t.izz,
    );
    let finite = i.mass.value.is_finite()
        && tensor.iter().all(|v| v.is_finite())
        && i.origin
            .xyz
            .0
            .iter()
            .chain(&i.origin.rpy.0)
            .all(|v| v.is_finite());
    if !finite {
        return Err(UrdfModelError::NotFinite {
            link: link.name.clone(),
            what: "its inertial",
        });
    }
    // The tensor is given in the inertial frame, at the centre of mass.
    let at_com = BodyInertia {
        mass: i.mass.value,
        com: Vector3::zeros(),
        inertia: tensor,
    };
    Ok(at_com.transformed(&pose(&i.origin)))
}

/// The arm of `text` (a URDF document), its tip the link named `tip`.
pub fn from_urdf_str(text: &str, tip: &str) -> Result<UrdfArm, UrdfModelError> {
    let robot =
        urdf_rs::read_from_string(text).map_err(|e| UrdfModelError::Parse(e.to_string()))?;
    from_robot(&robot, tip)
}

/// The arm in the URDF file at `path`.
pub fn from_urdf_file(path: &Path, tip: &str) -> Result<UrdfArm, UrdfModelError> {
    let text = std::fs::read_to_string(path).map_err(|e| UrdfModelError::Read {
        path: path.display().to_string(),
        error: e.to_string(),
    })?;
    from_urdf_str(&text, tip)
}

fn from_robot(robot: &urdf_rs::Robot, tip: &str) -> Result<UrdfArm, UrdfModelError> {
    let links: HashMap<&str, &urdf_rs::Link> =
        robot.links.iter().map(|l| (l.name.as_str(), l)).collect();
    let children: std::collections::HashSet<&str> =
        robot.joints.iter().map(|j| j.child.link.as_str()).collect();
    let roots: Vec<&str> = robot
        .links
        .iter()
        .map(|l| l.name.as_str())
        .filter(|n| !children.contains(n))
        .collect();
    let root = match roots.as_slice() {
        [] => return Err(UrdfModelError::NoRoot),
        [one] => *one,
        many => {
            return Err(UrdfModelError::SeveralRoots(
                many.iter().map(|s| s.to_string()).collect(),
            ));
        }
    };
    for j in &robot.joints {
        if !links.contains_key(j.parent.link.as_str()) {
            return Err(UrdfModelError::UnknownParent {
                joint: j.name.clone(),
                link: j.parent.link.clone(),
            });
        }
    }

    let mut bodies: Vec<Body> = Vec::new();
    let mut joints: Vec<JointInfo> = Vec::new();
    // Where each link sits: the moving body it belongs to (None: the base) and its frame
    // in that body's frame.
    let mut placed: HashMap<&str, (Option<usize>, Isometry3<f64>)> = HashMap::new();
    placed.insert(root, (None, Isometry3::identity()));
    // Depth first (each joint's whole subtree before its next sibling), siblings in file
    // order: a stack of joints, each link's pushed in reverse.
    let below = |link: &str| -> Vec<&urdf_rs::Joint> {
        robot
            .joints
            .iter()
            .filter(|j| j.parent.link == link)
            .collect()
    };
    let mut stack: Vec<&urdf_rs::Joint> = below(root).into_iter().rev().collect();
    while let Some(j) = stack.pop() {
        let (body, frame) = placed[j.parent.link.as_str()];
        let child = j.child.link.as_str();
        stack.extend(below(child).into_iter().rev());
        let origin = frame * pose(&j.origin);
        let inertia = match links.get(child) {
            Some(l) => link_inertia(l)?,
            None => BodyInertia::zero(),
        };
        let kind = match j.joint_type {
            urdf_rs::JointType::Fixed => None,
            urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                Some(JointKind::Revolute)
            }
            urdf_rs::JointType::Prismatic => Some(JointKind::Prismatic),
            ref other => {
                return Err(UrdfModelError::UnsupportedJoint {
                    joint: j.name.clone(),
                    kind: format!("{other:?}").to_lowercase(),
                });
            }
        };
        let Some(kind) = kind else {
            // Fixed: the child is part of the body it hangs from.
            if let Some(b) = body {
                bodies[b].inertia = bodies[b].inertia.plus(&inertia.transformed(&origin));
            }
            placed.insert(child, (body, origin));
            continue;
        };
        let axis = Vector3::from(j.axis.xyz.0);
        let Some(axis) = Unit::try_new(axis, 1e-12) else {
            return Err(UrdfModelError::ZeroAxis(j.name.clone()));
        };
        let continuous = j.joint_type == urdf_rs::JointType::Continuous;
        let l = &j.limit;
        joints.push(JointInfo {
            name: j.name.clone(),
            kind,
            lower: if continuous {
                f64::NEG_INFINITY
            } else {
                l.lower
            },
            upper: if continuous { f64::INFINITY } else { l.upper },
            velocity: l.velocity,
            effort: l.effort,
            damping: j.dynamics.as_ref().map_or(0.0, |d| d.damping),
            friction: j.dynamics.as_ref().map_or(0.0, |d| d.friction),
        });
        bodies.push(Body {
            name: j.name.clone(),
            parent: body,
            x_tree: origin,
            kind,
            axis,
            inertia,
        });
        placed.insert(child, (Some(bodies.len() - 1), Isometry3::identity()));
    }
    let (tip_body, tip_frame) = match placed.get(tip) {
        None => return Err(UrdfModelError::UnknownTip(tip.to_owned())),
        Some((None, _)) => return Err(UrdfModelError::TipOnBase(tip.to_owned())),
        Some((Some(b), f)) => (*b, *f),
    };
    let model = SpatialModel::new(bodies, (tip_body, tip_frame), Vector3::new(0.0, 0.0, -9.81))?;
    Ok(UrdfArm {
        name: robot.name.clone(),
        model,
        joints,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO_LINK: &str = r#"<robot name="two">
      <link name="base"/>
      <link name="l1"><inertial><origin xyz="1 0 0"/><mass value="2"/>
        <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
      <link name="l2"><inertial><origin xyz="1 0 0"/><mass value="1"/>
        <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
      <link name="tip"/>
      <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
        <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="300" velocity="5"/></joint>
      <joint name="j2" type="continuous"><parent link="l1"/><child link="l2"/>
        <origin xyz="1 0 0"/><axis xyz="0 0 1"/><dynamics damping="0.5" friction="0.1"/></joint>
      <joint name="t" type="fixed"><parent link="l2"/><child link="tip"/>
        <origin xyz="1 0 0"/></joint>
    </robot>"#;

    #[test]
    fn joints_limits_and_the_tip_are_read() {
        let arm = from_urdf_str(TWO_LINK, "tip").unwrap();
        assert_eq!(arm.model.dof(), 2);
        let j = &arm.joints;
        assert_eq!((j[0].name.as_str(), j[1].name.as_str()), ("j1", "j2"));
        assert_eq!(
            (j[0].lower, j[0].upper, j[0].effort, j[0].velocity),
            (-3.0, 3.0, 300.0, 5.0)
        );
        assert!(j[1].lower == f64::NEG_INFINITY && j[1].upper == f64::INFINITY);
        assert_eq!((j[1].damping, j[1].friction), (0.5, 0.1));
        let q = nalgebra::DVector::from_vec(vec![0.0, std::f64::consts::FRAC_PI_2]);
        let p = arm.model.tip_pose(&q).translation.vector;
        assert!((p - Vector3::new(1.0, 1.0, 0.0)).norm() < 1e-12, "{p}");
    }

    #[test]
    fn a_tree_is_numbered_depth_first_as_pinocchio_numbers_it() {
        // base -> a -> a2, base -> (fixed) f -> b -> b2: a's subtree first, then b's.
        let text = r#"<robot name="tree">
          <link name="base"/><link name="a"/><link name="a2"/><link name="f"/>
          <link name="b"/><link name="b2"/>
          <joint name="ja" type="revolute"><parent link="base"/><child link="a"/>
            <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
          <joint name="jf" type="fixed"><parent link="base"/><child link="f"/></joint>
          <joint name="ja2" type="revolute"><parent link="a"/><child link="a2"/>
            <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
          <joint name="jb" type="revolute"><parent link="f"/><child link="b"/>
            <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
          <joint name="jb2" type="revolute"><parent link="b"/><child link="b2"/>
            <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
        </robot>"#;
        let arm = from_urdf_str(text, "b2").unwrap();
        let names: Vec<&str> = arm.joints.iter().map(|j| j.name.as_str()).collect();
        assert_eq!(names, ["ja", "ja2", "jb", "jb2"]);
        let parents: Vec<Option<usize>> = arm.model.bodies().iter().map(|b| b.parent).collect();
        assert_eq!(parents, [None, Some(0), None, Some(2)]);
    }

    #[test]
    fn what_nerve_cannot_model_is_named() {
        let e = |text: &str, tip: &str| from_urdf_str(text, tip).unwrap_err().to_string();
        assert_eq!(
            e(TWO_LINK, "nowhere"),
            "the tip link nowhere is not in the URDF"
        );
        assert_eq!(
            e(TWO_LINK, "base"),
            "the tip link base is fixed to the base: no joint moves it"
        );
        let floating = TWO_LINK.replace(
            r#"name="j1" type="revolute""#,
            r#"name="j1" type="floating""#,
        );
        assert_eq!(
            e(&floating, "tip"),
            "joint j1 is floating: nerve models revolute, continuous, prismatic and fixed joints"
        );
        let zero = TWO_LINK.replacen(r#"<axis xyz="0 0 1"/>"#, r#"<axis xyz="0 0 0"/>"#, 1);
        assert_eq!(e(&zero, "tip"), "joint j1: its axis is zero");
        assert!(e("<robot", "tip").starts_with("the URDF does not parse"));
    }
}
