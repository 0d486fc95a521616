//! The tracking error as the supervisor and the offline recorder measure it: from the true
//! robot's kinematics and an independent copy of the reference, never the controller's own
//! numbers. One implementation, so offline and lockstep runs agree bit for bit.

use nalgebra::{DMatrix, DVector};
use nerve_config::{CellConfig, Space};
use nerve_model::Manipulator;

use crate::Trajectory;

#[derive(Debug, Clone)]
pub struct ErrorEvaluator {
    reference: Trajectory,
    space: Space,
    /// Reference position, velocity, acceleration at the last evaluated time.
    pub ref_p: DVector<f64>,
    pub ref_v: DVector<f64>,
    ref_a: DVector<f64>,
    /// Actual position and velocity in the controller's space.
    pub pos: DVector<f64>,
    pub vel: DVector<f64>,
    /// e = ref - pos.
    pub e: DVector<f64>,
    j: DMatrix<f64>,
}

impl ErrorEvaluator {
    pub fn new(cell: &CellConfig) -> Self {
        let (n, m) = (cell.joints(), cell.space_dim());
        let v = || DVector::zeros(m);
        Self {
            reference: Trajectory::from_config(cell),
            space: cell.controller.space,
            ref_p: v(),
            ref_v: v(),
            ref_a: v(),
            pos: v(),
            vel: v(),
            e: v(),
            j: DMatrix::zeros(2, n),
        }
    }

    /// Evaluates tick time `t` at the measured (q, dq); returns |e|. Allocation-free.
    pub fn evaluate(
        &mut self,
        t: f64,
        robot: &impl Manipulator,
        q: &DVector<f64>,
        dq: &DVector<f64>,
    ) -> f64 {
        self.reference
            .sample(t, &mut self.ref_p, &mut self.ref_v, &mut self.ref_a);
        match self.space {
            Space::Task => {
                let x = robot.end_effector(q);
                self.pos[0] = x.x;
                self.pos[1] = x.y;
                robot.jacobian(q, &mut self.j);
                self.j.mul_to(dq, &mut self.vel);
            }
            Space::Joint => {
                self.pos.copy_from(q);
                self.vel.copy_from(dq);
            }
        }
        let mut e2 = 0.0;
        for i in 0..self.e.len() {
            self.e[i] = self.ref_p[i] - self.pos[i];
            e2 += self.e[i] * self.e[i];
        }
        e2.sqrt()
    }
}
