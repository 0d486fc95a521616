//! What the controller tests share: the repository's cells and a small closed loop around the
//! controller (nerve-sim's plant would be a dependency cycle).

#![allow(dead_code)]

use std::path::PathBuf;

use nalgebra::{DMatrix, DVector};
use nerve_config::CellConfig;
use nerve_control::{Reference, Trajectory};
use nerve_model::{Manipulator, Robot, cholesky_solve_in_place};

/// A cell's trajectory as the references a controller tracks, sampled into one buffer (no
/// allocation per tick).
pub struct Refs {
    trajectory: Trajectory,
    reference: Reference,
}

impl Refs {
    pub fn new(cell: &CellConfig) -> Self {
        Self {
            trajectory: Trajectory::from_config(cell).expect("a cell with a trajectory"),
            reference: Reference::new(cell.space_dim()),
        }
    }

    /// The reference at `t`.
    pub fn at(&mut self, t: f64) -> &Reference {
        self.reference.sample(&self.trajectory, t);
        &self.reference
    }
}

/// A cell from configs/, with `edit` applied to the parsed config.
pub fn cell(name: &str, edit: impl FnOnce(&mut CellConfig)) -> CellConfig {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(name);
    let mut cell = CellConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
    edit(&mut cell);
    cell
}

/// The true arm integrated with RK4 over one control period per `step`, torque held (the
/// scheme of nerve-sim's plant, without its scenario events). Buffers are allocated once.
pub struct Arm {
    pub robot: Robot,
    pub q: DVector<f64>,
    pub dq: DVector<f64>,
    substeps: usize,
    period: f64,
    m: DMatrix<f64>,
    c: DMatrix<f64>,
    g: DVector<f64>,
    k: [(DVector<f64>, DVector<f64>); 4],
    q_mid: DVector<f64>,
    dq_mid: DVector<f64>,
}

impl Arm {
    pub fn new(cell: &CellConfig) -> Self {
        let robot = cell.plant_robot();
        let n = robot.dof();
        let zeros = || DVector::zeros(n);
        Self {
            q: DVector::from_vec(cell.robot.q0.clone()),
            dq: cell
                .robot
                .dq0
                .clone()
                .map(DVector::from_vec)
                .unwrap_or_else(zeros),
            substeps: 4,
            period: cell.timing.period_s(),
            m: DMatrix::zeros(n, n),
            c: DMatrix::zeros(n, n),
            g: zeros(),
            k: std::array::from_fn(|_| (zeros(), zeros())),
            q_mid: zeros(),
            dq_mid: zeros(),
            robot,
        }
    }

    /// ddq = M^-1 (tau - C dq - G) at (q, dq), written to `out`.
    fn acceleration(
        robot: &Robot,
        (m, c, g): (&mut DMatrix<f64>, &mut DMatrix<f64>, &mut DVector<f64>),
        q: &DVector<f64>,
        dq: &DVector<f64>,
        tau: &DVector<f64>,
        out: &mut DVector<f64>,
    ) {
        robot.mass_matrix(q, m);
        robot.coriolis_matrix(q, dq, c);
        robot.gravity(q, g);
        c.mul_to(dq, out);
        for i in 0..out.len() {
            out[i] = tau[i] - out[i] - g[i];
        }
        cholesky_solve_in_place(m, out).expect("the true inertia is positive definite");
    }

    pub fn step(&mut self, tau: &DVector<f64>) {
        let h = self.period / self.substeps as f64;
        for _ in 0..self.substeps {
            for stage in 0..4 {
                let scale = [0.0, 0.5, 0.5, 1.0][stage] * h;
                self.q_mid.copy_from(&self.q);
                self.dq_mid.copy_from(&self.dq);
                if stage > 0 {
                    let (dq_prev, ddq_prev) = &self.k[stage - 1];
                    self.q_mid.axpy(scale, dq_prev, 1.0);
                    self.dq_mid.axpy(scale, ddq_prev, 1.0);
                }
                let (dq_k, ddq_k) = &mut self.k[stage];
                dq_k.copy_from(&self.dq_mid);
                Self::acceleration(
                    &self.robot,
                    (&mut self.m, &mut self.c, &mut self.g),
                    &self.q_mid,
                    &self.dq_mid,
                    tau,
                    ddq_k,
                );
            }
            for (weight, (dq_k, ddq_k)) in [1.0, 2.0, 2.0, 1.0].iter().zip(&self.k) {
                self.q.axpy(h * weight / 6.0, dq_k, 1.0);
                self.dq.axpy(h * weight / 6.0, ddq_k, 1.0);
            }
        }
    }

    /// The true inertia at the current pose, in joint space.
    pub fn inertia(&self) -> DMatrix<f64> {
        let n = self.robot.dof();
        let mut m = DMatrix::zeros(n, n);
        self.robot.mass_matrix(&self.q, &mut m);
        m
    }
}

/// Whether the symmetric `a` is positive definite (Cholesky succeeds).
pub fn positive_definite(a: &DMatrix<f64>) -> bool {
    let mut work = a.clone();
    let mut rhs = DVector::zeros(a.nrows());
    cholesky_solve_in_place(&mut work, &mut rhs).is_ok()
}
