//! The tracking error as the supervisor and the offline recorder measure it: from the true
//! robot's kinematics and an independent copy of the reference, never the controller's own
//! numbers. One implementation, so offline and lockstep runs agree bit for bit.

use nalgebra::{DMatrix, DVector};
use nerve_config::{CellConfig, Space};
use nerve_model::Manipulator;

use crate::Reference;

#[derive(Debug, Clone)]
pub struct ErrorEvaluator {
    space: Space,
    /// Reference position and velocity at the last evaluated tick.
    pub ref_p: DVector<f64>,
    pub ref_v: DVector<f64>,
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
            space: cell.controller.space,
            ref_p: v(),
            ref_v: v(),
            pos: v(),
            vel: v(),
            e: v(),
            j: DMatrix::zeros(2, n),
        }
    }

    /// Evaluates the measured (q, dq) against `reference` (the evaluator's own copy of this
    /// tick's reference, never the controller's); returns |e|. Allocation-free.
    pub fn evaluate(
        &mut self,
        reference: &Reference,
        robot: &impl Manipulator,
        q: &DVector<f64>,
        dq: &DVector<f64>,
    ) -> f64 {
        self.ref_p.copy_from(&reference.p);
        self.ref_v.copy_from(&reference.v);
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
