//! Task-space dynamics of a two-joint arm (paper eq. 2):
//! Mx = J^-T M J^-1, Cx = J^-T (C - M J^-1 dJ) J^-1, Gx = J^-T G, and tau = J^T tau_x.

use nalgebra::{DMatrix, DVector, Matrix2, Vector2};

/// Mx, Cx and Gx at one state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TaskSpaceDynamics {
    pub mx: Matrix2<f64>,
    pub cx: Matrix2<f64>,
    pub gx: Vector2<f64>,
}

/// Transforms joint-space M, C, G (2 x 2, 2) to task space with the Jacobian J and its rate dJ.
/// Returns `None` where J is singular (the arm stretched out or folded back).
pub fn task_space_dynamics(
    m: &DMatrix<f64>,
    c: &DMatrix<f64>,
    g: &DVector<f64>,
    j: &DMatrix<f64>,
    dj: &DMatrix<f64>,
) -> Option<TaskSpaceDynamics> {
    let fixed = |a: &DMatrix<f64>| Matrix2::new(a[(0, 0)], a[(0, 1)], a[(1, 0)], a[(1, 1)]);
    let (m, c, j, dj) = (fixed(m), fixed(c), fixed(j), fixed(dj));
    let j_inv = j.try_inverse()?;
    let j_inv_t = j_inv.transpose();
    Some(TaskSpaceDynamics {
        mx: j_inv_t * m * j_inv,
        cx: j_inv_t * (c - m * j_inv * dj) * j_inv,
        gx: j_inv_t * Vector2::new(g[0], g[1]),
    })
}
