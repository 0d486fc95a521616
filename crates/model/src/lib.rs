//! Rigid-body models of planar serial manipulators.
//!
//! Two models implement one trait, [`Manipulator`]:
//!
//! - [`TwoLinkArm`]: the paper's two-link arm with point masses at the link tips, written out
//!   analytically exactly as in `shared/MODEL.md` (with the paper's typos corrected);
//! - [`PlanarChain`]: a planar chain of any number of revolute links (up to [`MAX_JOINTS`]), point
//!   masses or uniform rods, with recursive Newton-Euler inverse dynamics and composite-rigid-body
//!   sums for M, C and G. With two point-mass links it equals the analytic arm to rounding.
//!
//! Conventions: q1 is measured from the horizontal x axis, each further joint angle relative to
//! the previous link, gravity acts along -y. The end effector is the tip of the last link and the
//! task space is its planar position (x, y). C is the Christoffel-consistent factorisation, so
//! dM/dt - 2C is skew-symmetric.
//!
//! Spatial arms (any fixed-base tree of revolute and prismatic joints, from a URDF) are in
//! [`spatial`] and [`urdf`]: Featherstone's algorithms in world coordinates, checked against
//! Pinocchio (crates/model/tests/pinocchio.rs). They implement [`Manipulator`] too, with the
//! tip's position as their task space (3-D; the planar arms' is their tip's (x, y)).
//!
//! Everything here is a pure function of the state: no I/O, and no heap allocation once the
//! caller's output buffers exist (the chain keeps its per-link work on the stack), so the same
//! code serves the offline simulator, the real-time plant and the controllers' nominal models.

mod chain;
mod linalg;
pub mod spatial;
mod task_space;
mod two_link;
pub mod urdf;

pub use chain::{LinkShape, PlanarChain, PlanarLink};
pub use linalg::{NotPositiveDefinite, cholesky_solve_in_place};
pub use task_space::{TaskSpaceDynamics, task_space_dynamics};
pub use two_link::TwoLinkArm;

use nalgebra::{DMatrix, DVector, Vector2, Vector3};

pub use spatial::SpatialModel;

/// Largest number of joints any model (and, later, any wire sample) carries.
pub const MAX_JOINTS: usize = 8;

/// The equations of motion M(q) ddq + C(q, dq) dq + G(q) = tau of a serial arm and its
/// end-effector kinematics. Output buffers are sized by the caller (n x n, n, and
/// [`Manipulator::task_dim`] x n).
pub trait Manipulator {
    /// Number of joints n.
    fn dof(&self) -> usize;
    /// Inertia matrix M(q), n x n, symmetric positive definite.
    fn mass_matrix(&self, q: &DVector<f64>, m: &mut DMatrix<f64>);
    /// Coriolis and centripetal matrix C(q, dq), n x n, with dM/dt - 2C skew-symmetric.
    fn coriolis_matrix(&self, q: &DVector<f64>, dq: &DVector<f64>, c: &mut DMatrix<f64>);
    /// Gravity torque G(q), n.
    fn gravity(&self, q: &DVector<f64>, g: &mut DVector<f64>);
    /// Bias torque h = C(q, dq) dq + G(q): the torque that holds the arm at zero acceleration.
    fn bias(&self, q: &DVector<f64>, dq: &DVector<f64>, h: &mut DVector<f64>);
    /// M(q), C(q, dq) and G(q) in one call: the three above here; a spatial arm computes
    /// them from one kinematic pass.
    fn dynamics(
        &self,
        q: &DVector<f64>,
        dq: &DVector<f64>,
        m: &mut DMatrix<f64>,
        c: &mut DMatrix<f64>,
        g: &mut DVector<f64>,
    ) {
        self.mass_matrix(q, m);
        self.coriolis_matrix(q, dq, c);
        self.gravity(q, g);
    }
    /// Potential energy V(q), zero with every mass at the base's height (planar: y = 0).
    fn potential_energy(&self, q: &DVector<f64>) -> f64;
    /// Dimension of the task space: 2 for a planar arm (its tip's x, y), 3 for a spatial one
    /// (its tip's position in the world).
    fn task_dim(&self) -> usize;
    /// End-effector position x = f(q); a planar arm's z is 0.
    fn end_effector(&self, q: &DVector<f64>) -> Vector3<f64>;
    /// End-effector Jacobian J(q) = dx/dq, task_dim x n.
    fn jacobian(&self, q: &DVector<f64>, j: &mut DMatrix<f64>);
    /// Time derivative of the Jacobian along the motion, dJ(q, dq), task_dim x n.
    fn jacobian_dot(&self, q: &DVector<f64>, dq: &DVector<f64>, dj: &mut DMatrix<f64>);
    /// Mass of link `link` (0-based).
    fn link_mass(&self, link: usize) -> f64;
    /// Change the mass of link `link` (0-based), e.g. a payload picked up at the tip.
    fn set_link_mass(&mut self, link: usize, mass: f64);

    /// Kinetic plus potential energy.
    fn total_energy(
        &self,
        q: &DVector<f64>,
        dq: &DVector<f64>,
        m_scratch: &mut DMatrix<f64>,
    ) -> f64 {
        self.mass_matrix(q, m_scratch);
        let n = self.dof();
        let mut kinetic = 0.0;
        for i in 0..n {
            for j in 0..n {
                kinetic += dq[i] * m_scratch[(i, j)] * dq[j];
            }
        }
        0.5 * kinetic + self.potential_energy(q)
    }
}

/// Any model the config can name; a closed set, so dispatch is a match, not a vtable.
#[derive(Debug, Clone, PartialEq)]
pub enum Robot {
    TwoLink(TwoLinkArm),
    Chain(PlanarChain),
    /// A spatial arm (from a URDF).
    Spatial(SpatialModel),
}

macro_rules! delegate {
    ($self:ident, $model:ident => $body:expr) => {
        match $self {
            Robot::TwoLink($model) => $body,
            Robot::Chain($model) => $body,
            Robot::Spatial($model) => $body,
        }
    };
}

impl Manipulator for Robot {
    fn dof(&self) -> usize {
        delegate!(self, r => r.dof())
    }
    fn mass_matrix(&self, q: &DVector<f64>, m: &mut DMatrix<f64>) {
        delegate!(self, r => r.mass_matrix(q, m))
    }
    fn coriolis_matrix(&self, q: &DVector<f64>, dq: &DVector<f64>, c: &mut DMatrix<f64>) {
        delegate!(self, r => r.coriolis_matrix(q, dq, c))
    }
    fn gravity(&self, q: &DVector<f64>, g: &mut DVector<f64>) {
        delegate!(self, r => r.gravity(q, g))
    }
    fn bias(&self, q: &DVector<f64>, dq: &DVector<f64>, h: &mut DVector<f64>) {
        delegate!(self, r => r.bias(q, dq, h))
    }
    fn dynamics(
        &self,
        q: &DVector<f64>,
        dq: &DVector<f64>,
        m: &mut DMatrix<f64>,
        c: &mut DMatrix<f64>,
        g: &mut DVector<f64>,
    ) {
        delegate!(self, r => Manipulator::dynamics(r, q, dq, m, c, g))
    }
    fn potential_energy(&self, q: &DVector<f64>) -> f64 {
        delegate!(self, r => r.potential_energy(q))
    }
    fn task_dim(&self) -> usize {
        delegate!(self, r => r.task_dim())
    }
    fn end_effector(&self, q: &DVector<f64>) -> Vector3<f64> {
        delegate!(self, r => Manipulator::end_effector(r, q))
    }
    fn jacobian(&self, q: &DVector<f64>, j: &mut DMatrix<f64>) {
        delegate!(self, r => r.jacobian(q, j))
    }
    fn jacobian_dot(&self, q: &DVector<f64>, dq: &DVector<f64>, dj: &mut DMatrix<f64>) {
        delegate!(self, r => r.jacobian_dot(q, dq, dj))
    }
    fn link_mass(&self, link: usize) -> f64 {
        delegate!(self, r => r.link_mass(link))
    }
    fn set_link_mass(&mut self, link: usize, mass: f64) {
        delegate!(self, r => r.set_link_mass(link, mass))
    }
}

/// The spatial arm with its tip's position as the task space: the position rows of its
/// tip's geometric Jacobian (world axes) and of their rate.
impl Manipulator for SpatialModel {
    fn dof(&self) -> usize {
        SpatialModel::dof(self)
    }
    fn mass_matrix(&self, q: &DVector<f64>, m: &mut DMatrix<f64>) {
        SpatialModel::mass_matrix(self, q, m)
    }
    fn coriolis_matrix(&self, q: &DVector<f64>, dq: &DVector<f64>, c: &mut DMatrix<f64>) {
        SpatialModel::coriolis_matrix(self, q, dq, c)
    }
    fn gravity(&self, q: &DVector<f64>, g: &mut DVector<f64>) {
        SpatialModel::gravity(self, q, g)
    }
    fn bias(&self, q: &DVector<f64>, dq: &DVector<f64>, h: &mut DVector<f64>) {
        SpatialModel::bias(self, q, dq, h)
    }
    fn dynamics(
        &self,
        q: &DVector<f64>,
        dq: &DVector<f64>,
        m: &mut DMatrix<f64>,
        c: &mut DMatrix<f64>,
        g: &mut DVector<f64>,
    ) {
        SpatialModel::dynamics(self, q, dq, m, c, g)
    }
    fn potential_energy(&self, q: &DVector<f64>) -> f64 {
        SpatialModel::potential_energy(self, q)
    }
    fn task_dim(&self) -> usize {
        3
    }
    fn end_effector(&self, q: &DVector<f64>) -> Vector3<f64> {
        self.tip_pose(q).translation.vector
    }
    fn jacobian(&self, q: &DVector<f64>, j: &mut DMatrix<f64>) {
        self.tip_position_rows(q, None, j);
    }
    fn jacobian_dot(&self, q: &DVector<f64>, dq: &DVector<f64>, dj: &mut DMatrix<f64>) {
        self.tip_position_rows(q, Some(dq), dj);
    }
    fn link_mass(&self, link: usize) -> f64 {
        self.body_mass(link)
    }
    fn set_link_mass(&mut self, link: usize, mass: f64) {
        self.set_body_mass(link, mass)
    }
}

/// Perpendicular of a planar vector (rotation by +90 degrees): the velocity direction of a
/// point at `a` rotating about the origin with unit angular rate.
#[inline]
pub(crate) fn perp(a: Vector2<f64>) -> Vector2<f64> {
    Vector2::new(-a.y, a.x)
}

/// z component of the planar cross product a x b.
#[inline]
pub(crate) fn cross(a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}
