//! The model objects a validated config describes.

use nalgebra::Vector3;
use nerve_model::{LinkShape, Manipulator, PlanarChain, PlanarLink, Robot, TwoLinkArm};

use crate::Problem;
use crate::schema::{CellConfig, FrictionConfig, LinkShapeConfig, PerAxis, RobotModel};

impl CellConfig {
    /// The real robot: what the simulator integrates.
    pub fn plant_robot(&self) -> Robot {
        let r = &self.robot;
        self.build(&r.mass, &r.length, r.gravity, None)
    }

    /// The controller's model of the robot: `[robot]` with `[controller.nominal]` applied
    /// (a URDF arm's nominal masses replace its bodies' masses, each body's inertia scaled
    /// with its mass).
    pub fn nominal_robot(&self) -> Robot {
        let r = &self.robot;
        let nominal = self.controller.nominal.as_ref();
        let mass = nominal.and_then(|n| n.mass.as_ref());
        let length = nominal.and_then(|n| n.length.as_ref()).unwrap_or(&r.length);
        let gravity = nominal.and_then(|n| n.gravity).unwrap_or(r.gravity);
        self.build(mass.unwrap_or(&r.mass), length, gravity, mass)
    }

    fn build(&self, mass: &[f64], length: &[f64], g: f64, urdf_mass: Option<&Vec<f64>>) -> Robot {
        let r = &self.robot;
        match &r.arm {
            Some(arm) => {
                let mut model = arm.model.clone().with_gravity(Vector3::new(0.0, 0.0, -g));
                for (k, &m) in urdf_mass.into_iter().flatten().enumerate() {
                    model.set_link_mass(k, m);
                }
                Robot::Spatial(model)
            }
            None => build(r.model, r.links, mass, length, g),
        }
    }
}

/// How far inside a URDF's position limits the commands' default `joint_limits` end (rad,
/// or m for a prismatic joint): a target at the command limit must stay inside the
/// supervisor's |q| bound, whose default is the URDF's limit itself.
pub const URDF_COMMAND_MARGIN: f64 = 0.05;

/// The arm's joints: a planar model's links, or model = "urdf"'s arm, read here with
/// what the cell leaves out filled from the URDF's limits: `torque_limit` from the efforts,
/// `supervisor.max_joint_velocity` from the velocity limits, `supervisor.max_joint_position`
/// from the larger magnitude of each joint's position limits, and `joint_limits` from the
/// position limits less [`URDF_COMMAND_MARGIN`] at each end (each where the URDF gives
/// every joint one), and `[plant.sim.friction]` from the joints' `<dynamics damping
/// friction>` where any is not zero. What the cell states is checked against them in
/// validation.
pub(crate) fn read_arm(cell: &mut CellConfig) -> Result<(), Problem> {
    let r = &mut cell.robot;
    if r.model != RobotModel::Urdf {
        return if r.mass.is_empty() {
            Err(Problem::new(
                "robot.mass",
                format!(
                    "missing: model = \"{}\" needs one mass per link",
                    r.model.name()
                ),
            ))
        } else {
            Ok(())
        };
    }
    let Some(path) = &r.urdf else {
        return Err(Problem::new(
            "robot.urdf",
            "missing: model = \"urdf\" reads the arm from a URDF file",
        ));
    };
    let Some(tip) = &r.tip else {
        return Err(Problem::new(
            "robot.tip",
            "missing: model = \"urdf\" needs the tip link (the task space's point)",
        ));
    };
    let arm = nerve_model::urdf::from_urdf_file(path, tip)
        .map_err(|e| Problem::new("robot.urdf", e.to_string()))?;
    let each = |f: fn(&nerve_model::urdf::JointInfo) -> f64| -> Option<Vec<f64>> {
        let v: Vec<f64> = arm.joints.iter().map(f).collect();
        v.iter().all(|x| x.is_finite() && *x > 0.0).then_some(v)
    };
    if r.torque_limit.is_none() {
        r.torque_limit = each(|j| j.effort).map(PerAxis::Each);
    }
    if cell.supervisor.max_joint_velocity.is_none() {
        cell.supervisor.max_joint_velocity = each(|j| j.velocity).map(PerAxis::Each);
    }
    if cell.supervisor.max_joint_position.is_none() {
        cell.supervisor.max_joint_position =
            each(|j| j.lower.abs().max(j.upper.abs())).map(PerAxis::Each);
    }
    if r.joint_limits.is_none() {
        // Inside the URDF's limits and the supervisor's |q| bound (the cell's, or the one
        // just filled), by the margin.
        let n = arm.joints.len();
        let bound = cell
            .supervisor
            .max_joint_position
            .as_ref()
            .filter(|b| b.values().len() == 1 || b.values().len() == n)
            .map_or(vec![f64::INFINITY; n], |b| b.resolve(n));
        let m = URDF_COMMAND_MARGIN;
        let limits: Vec<[f64; 2]> = arm
            .joints
            .iter()
            .zip(bound)
            .map(|(j, b)| [j.lower.max(-b) + m, j.upper.min(b) - m])
            .collect();
        if limits
            .iter()
            .all(|[lo, hi]| lo.is_finite() && hi.is_finite() && lo < hi)
        {
            r.joint_limits = Some(limits);
            r.joint_limits_from_urdf = true;
        }
    }
    // The URDF's <dynamics damping friction> are the simulated arm's joint friction unless
    // the cell states its own.
    let (damping, friction): (Vec<f64>, Vec<f64>) =
        arm.joints.iter().map(|j| (j.damping, j.friction)).unzip();
    if damping.iter().chain(&friction).any(|v| *v != 0.0) {
        let sim = cell.plant.sim.get_or_insert_with(Default::default);
        if sim.friction.is_none() {
            sim.friction = Some(FrictionConfig {
                viscous: Some(PerAxis::Each(damping)),
                coulomb: Some(PerAxis::Each(friction)),
            });
        }
    }
    cell.robot.arm = Some(arm);
    Ok(())
}

fn build(model: RobotModel, links: LinkShapeConfig, mass: &[f64], length: &[f64], g: f64) -> Robot {
    match model {
        RobotModel::TwoLink => Robot::TwoLink(TwoLinkArm {
            m1: mass[0],
            m2: mass[1],
            l1: length[0],
            l2: length[1],
            g,
        }),
        RobotModel::PlanarChain => {
            let shape = match links {
                LinkShapeConfig::PointMass => LinkShape::PointMassAtTip,
                LinkShapeConfig::Uniform => LinkShape::UniformRod,
            };
            let links = mass
                .iter()
                .zip(length)
                .map(|(&m, &l)| PlanarLink::new(m, l, shape))
                .collect();
            Robot::Chain(PlanarChain::new(links, g))
        }
        RobotModel::Urdf => unreachable!("a URDF cell's arm is read at load"),
    }
}
