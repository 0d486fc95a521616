//! The measured joint state in the controller's space, as the generator starts from it.

use nalgebra::{DMatrix, DVector};
use nerve_config::{CellConfig, Space};
use nerve_model::{MAX_JOINTS, Manipulator, Robot};

use crate::command::Point;

/// Joint state to the controller's space with the controller's own (nominal) kinematics:
/// the controller, the supervisor and the offline runner start the generator from the same
/// numbers. Allocation-free after construction.
#[derive(Debug, Clone)]
pub struct SpaceMap {
    space: Space,
    robot: Robot,
    q: DVector<f64>,
    dq: DVector<f64>,
    j: DMatrix<f64>,
}

impl SpaceMap {
    pub fn new(cell: &CellConfig) -> Self {
        let n = cell.joints();
        Self {
            space: cell.controller.space,
            robot: cell.nominal_robot(),
            q: DVector::zeros(n),
            dq: DVector::zeros(n),
            j: DMatrix::zeros(2, n),
        }
    }

    /// Position and velocity in the controller's space of the joint state (q, dq).
    pub fn map(&mut self, q: &[f64], dq: &[f64]) -> (Point, Point) {
        let n = self.q.len();
        let (mut p, mut v) = ([0.0; MAX_JOINTS], [0.0; MAX_JOINTS]);
        match self.space {
            Space::Joint => {
                p[..n].copy_from_slice(&q[..n]);
                v[..n].copy_from_slice(&dq[..n]);
            }
            Space::Task => {
                self.q.as_mut_slice().copy_from_slice(&q[..n]);
                self.dq.as_mut_slice().copy_from_slice(&dq[..n]);
                let x = self.robot.end_effector(&self.q);
                self.robot.jacobian(&self.q, &mut self.j);
                p[0] = x.x;
                p[1] = x.y;
                for (a, v) in v.iter_mut().enumerate().take(2) {
                    *v = (0..n).map(|b| self.j[(a, b)] * self.dq[b]).sum();
                }
            }
        }
        (p, v)
    }
}
