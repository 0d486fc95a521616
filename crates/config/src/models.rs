//! The model objects a validated config describes.

use nerve_model::{LinkShape, PlanarChain, PlanarLink, Robot, TwoLinkArm};

use crate::schema::{CellConfig, LinkShapeConfig, RobotModel};

impl CellConfig {
    /// The real robot: what the simulator integrates.
    pub fn plant_robot(&self) -> Robot {
        let r = &self.robot;
        build(r.model, r.links, &r.mass, &r.length, r.gravity)
    }

    /// The controller's model of the robot: `[robot]` with `[controller.nominal]` applied.
    pub fn nominal_robot(&self) -> Robot {
        let r = &self.robot;
        let nominal = self.controller.nominal.as_ref();
        let mass = nominal.and_then(|n| n.mass.as_ref()).unwrap_or(&r.mass);
        let length = nominal.and_then(|n| n.length.as_ref()).unwrap_or(&r.length);
        let gravity = nominal.and_then(|n| n.gravity).unwrap_or(r.gravity);
        build(r.model, r.links, mass, length, gravity)
    }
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
    }
}
