//! Spatial rigid-body trees: any fixed-base arm of revolute and prismatic joints (a serial
//! chain, or a tree such as a hand with two fingers), with Featherstone's spatial algebra.
//!
//! Every quantity is expressed in the world frame, at the world origin (Plücker coordinates,
//! motion vectors `[linear; angular]`, force vectors `[force; moment]`), as Pinocchio's
//! `oMi`, `ov`, `oYcrb` are: a joint's motion subspace S_i is then a fixed vector of its
//! body moving with it, S_i' = v_i x S_i, and sums over bodies need no transforms.
//!
//! - forward pass: oM_i = oM_parent X_tree,i J(q_i); S_i = the axis in the world (revolute:
//!   `[p x w; w]` for the unit axis w through the joint origin p; prismatic: `[w; 0]`);
//!   v_i = v_parent + S_i dq_i; the body's spatial inertia I_i moved to the world.
//! - inverse dynamics, recursive Newton-Euler: a_i = a_parent + S_i ddq_i + (v_i x S_i)
//!   dq_i from a_0 = -g (gravity as an upward base acceleration); f_i = I_i a_i + v_i x* I_i
//!   v_i; backward, tau_i = S_i . f_i and f_parent += f_i. G is it at dq = ddq = 0 and the
//!   bias h = C dq + G at ddq = 0.
//! - M by the composite-rigid-body algorithm: Ic_i = I_i + sum of its children's; M_ji =
//!   S_j . Ic_i S_i for j = i and every ancestor j of i.
//! - C = sum_k J_k^T (I_k J_k' + B_k J_k), J_k body k's world Jacobian, with
//!   B = (v x* I - I v x + (I v) xbar*) / 2, where (h xbar*) m = m x* h. Then C dq is the
//!   velocity part of Newton-Euler (B v = v x* I v) and B + B^T = I' (the xbar* term is
//!   skew), so dM/dt = C + C^T: dM/dt - 2C is skew-symmetric. With the composite sums Ic
//!   and Bc, C_ij = S_i . (Ic_k S_j' + Bc_k S_j) where k is the deeper of i and j when one is
//!   the other's ancestor (0 otherwise). This is the factorisation Pinocchio's
//!   computeCoriolisMatrix computes.
//! - the tip: its pose, its geometric Jacobian at the tip point in world axes (Pinocchio's
//!   LOCAL_WORLD_ALIGNED: linear rows dp/dq, angular rows the angular velocity), and
//!   dJ dq, the tip point's classical acceleration at ddq = 0: a_lin + a_ang x p + w x v_p.
//! - forward dynamics by the articulated-body algorithm (world coordinates: the articulated
//!   inertias and bias forces are summed into the parent as they are, O(n), joints may be
//!   locked), and M ddq = tau - h by Cholesky beside it.
//! - [`SpatialModel::terms`]: M, C, G, J and dJ dq from one pass; G_i = S_i . Ic_i a_g from
//!   the composite inertias the mass matrix sums anyway.
//!
//! Per-body work lives in stack arrays of [`MAX_BODIES`]; no call allocates beyond the
//! caller's output buffers.

use nalgebra::{
    DMatrix, DVector, Isometry3, Matrix3, Matrix6, Translation3, Unit, UnitQuaternion, Vector3,
    Vector6,
};

use crate::linalg::{NotPositiveDefinite, cholesky_solve_in_place};

/// Most moving joints a spatial model may have (Panda with its fingers has 9).
pub const MAX_BODIES: usize = 12;

/// How a joint moves its body.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// About the axis, q in rad (URDF revolute and continuous).
    Revolute,
    /// Along the axis, q in m.
    Prismatic,
}

/// A body's mass distribution in its own frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyInertia {
    pub mass: f64,
    /// Centre of mass.
    pub com: Vector3<f64>,
    /// Rotational inertia about the centre of mass, in the body's axes.
    pub inertia: Matrix3<f64>,
}

impl BodyInertia {
    pub fn zero() -> Self {
        Self {
            mass: 0.0,
            com: Vector3::zeros(),
            inertia: Matrix3::zeros(),
        }
    }

    /// This inertia seen from a frame in which the body's frame is at `pose`.
    pub fn transformed(&self, pose: &Isometry3<f64>) -> Self {
        let r = pose.rotation.to_rotation_matrix();
        Self {
            mass: self.mass,
            com: pose
                .transform_point(&nalgebra::Point3::from(self.com))
                .coords,
            inertia: r.matrix() * self.inertia * r.matrix().transpose(),
        }
    }

    /// The two merged (a fixed joint's child added to its parent), both in one frame.
    pub fn plus(&self, other: &Self) -> Self {
        let mass = self.mass + other.mass;
        if mass == 0.0 {
            return Self::zero();
        }
        let com = (self.com * self.mass + other.com * other.mass) / mass;
        // Each about the common centre of mass (parallel axis theorem).
        let shift = |b: &Self| {
            let d = b.com - com;
            b.inertia + b.mass * (Matrix3::identity() * d.dot(&d) - d * d.transpose())
        };
        Self {
            mass,
            com,
            inertia: shift(self) + shift(other),
        }
    }

    /// The 6 x 6 spatial inertia at the frame's origin, `[linear; angular]` ordering:
    /// `[[m 1, -m [c]x], [m [c]x, Ic - m [c]x [c]x]]`.
    pub fn spatial(&self) -> Matrix6<f64> {
        let m = self.mass;
        let c = self.com.cross_matrix();
        let mut s = Matrix6::zeros();
        s.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(Matrix3::identity() * m));
        s.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-m * c));
        s.fixed_view_mut::<3, 3>(3, 0).copy_from(&(m * c));
        s.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&(self.inertia - m * c * c));
        s
    }
}

/// One moving joint and the body it carries (with the fixed-jointed bodies merged in).
#[derive(Debug, Clone, PartialEq)]
pub struct Body {
    pub name: String,
    /// The body carrying this one (`None`: the base).
    pub parent: Option<usize>,
    /// The joint frame in its parent's frame at q = 0.
    pub x_tree: Isometry3<f64>,
    pub kind: JointKind,
    pub axis: Unit<Vector3<f64>>,
    pub inertia: BodyInertia,
}

/// A fixed-base spatial rigid-body tree, bodies in an order where every parent comes before
/// its children (q is in that order).
#[derive(Debug, Clone, PartialEq)]
pub struct SpatialModel {
    bodies: Vec<Body>,
    /// The body the tip frame is fixed to, and the tip in that body's frame.
    tip: (usize, Isometry3<f64>),
    /// Gravitational acceleration in the world, m/s^2 (URDF's convention: (0, 0, -9.81)).
    gravity: Vector3<f64>,
}

/// Why a set of bodies is not a spatial model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpatialModelError {
    #[error("a spatial model needs at least one moving joint")]
    NoJoints,
    #[error("{0} moving joints; nerve's spatial model takes at most {MAX_BODIES}")]
    TooManyJoints(usize),
    #[error("body {body} ({name}) has parent {parent}, which does not come before it")]
    ParentOrder {
        body: usize,
        name: String,
        parent: usize,
    },
    #[error("the tip's body {0} does not exist")]
    TipBody(usize),
    #[error("body {body} ({name}): {what} is not finite")]
    NotFinite {
        body: usize,
        name: String,
        what: &'static str,
    },
}

/// Per-body state of one forward pass, on the stack.
struct Pass {
    pose: [Isometry3<f64>; MAX_BODIES],
    s: [Vector6<f64>; MAX_BODIES],
    v: [Vector6<f64>; MAX_BODIES],
    inertia: [Matrix6<f64>; MAX_BODIES],
}

/// The motion cross product v x m (motion on motion).
fn cross_motion(v: &Vector6<f64>, m: &Vector6<f64>) -> Vector6<f64> {
    let (vl, w) = (v.fixed_rows::<3>(0), v.fixed_rows::<3>(3));
    let (ml, ma) = (m.fixed_rows::<3>(0), m.fixed_rows::<3>(3));
    let lin = w.cross(&ml) + vl.cross(&ma);
    let ang = w.cross(&ma);
    Vector6::new(lin.x, lin.y, lin.z, ang.x, ang.y, ang.z)
}

/// The force cross product v x* f (motion on force).
fn cross_force(v: &Vector6<f64>, f: &Vector6<f64>) -> Vector6<f64> {
    let (vl, w) = (v.fixed_rows::<3>(0), v.fixed_rows::<3>(3));
    let (fl, fa) = (f.fixed_rows::<3>(0), f.fixed_rows::<3>(3));
    let lin = w.cross(&fl);
    let ang = w.cross(&fa) + vl.cross(&fl);
    Vector6::new(lin.x, lin.y, lin.z, ang.x, ang.y, ang.z)
}

/// The matrix of v x (.) on motion vectors.
fn cross_motion_matrix(v: &Vector6<f64>) -> Matrix6<f64> {
    let vl = v.fixed_rows::<3>(0).cross_matrix();
    let w = v.fixed_rows::<3>(3).cross_matrix();
    let mut m = Matrix6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&w);
    m.fixed_view_mut::<3, 3>(0, 3).copy_from(&vl);
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(&w);
    m
}

/// The matrix of m -> m x* h (a force h fixed, the motion m varying): Pinocchio's
/// "xbar*" operator.
fn cross_force_bar_matrix(h: &Vector6<f64>) -> Matrix6<f64> {
    let hf = h.fixed_rows::<3>(0).cross_matrix();
    let hn = h.fixed_rows::<3>(3).cross_matrix();
    let mut m = Matrix6::zeros();
    m.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-hf));
    m.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-hf));
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(&(-hn));
    m
}

impl SpatialModel {
    /// A model of `bodies` (parents first) with its tip fixed to body `tip.0` at `tip.1`.
    pub fn new(
        bodies: Vec<Body>,
        tip: (usize, Isometry3<f64>),
        gravity: Vector3<f64>,
    ) -> Result<Self, SpatialModelError> {
        if bodies.is_empty() {
            return Err(SpatialModelError::NoJoints);
        }
        if bodies.len() > MAX_BODIES {
            return Err(SpatialModelError::TooManyJoints(bodies.len()));
        }
        for (i, b) in bodies.iter().enumerate() {
            if let Some(p) = b.parent
                && p >= i
            {
                return Err(SpatialModelError::ParentOrder {
                    body: i,
                    name: b.name.clone(),
                    parent: p,
                });
            }
            let finite = |what, ok: bool| {
                if ok {
                    Ok(())
                } else {
                    Err(SpatialModelError::NotFinite {
                        body: i,
                        name: b.name.clone(),
                        what,
                    })
                }
            };
            let x = &b.x_tree;
            finite(
                "the joint origin",
                x.translation.vector.iter().all(|v| v.is_finite())
                    && x.rotation.coords.iter().all(|v| v.is_finite()),
            )?;
            finite("the axis", b.axis.iter().all(|v| v.is_finite()))?;
            finite(
                "the inertia",
                b.inertia.mass.is_finite()
                    && b.inertia.com.iter().all(|v| v.is_finite())
                    && b.inertia.inertia.iter().all(|v| v.is_finite()),
            )?;
        }
        if tip.0 >= bodies.len() {
            return Err(SpatialModelError::TipBody(tip.0));
        }
        Ok(Self {
            bodies,
            tip,
            gravity,
        })
    }

    pub fn dof(&self) -> usize {
        self.bodies.len()
    }

    /// The same model under another gravity (world frame, m/s^2).
    pub fn with_gravity(mut self, gravity: Vector3<f64>) -> Self {
        self.gravity = gravity;
        self
    }

    pub fn bodies(&self) -> &[Body] {
        &self.bodies
    }

    pub fn gravity_vector(&self) -> Vector3<f64> {
        self.gravity
    }

    /// Whether body `a` is body `b` or one of its ancestors.
    fn supports(&self, a: usize, b: usize) -> bool {
        let mut k = Some(b);
        while let Some(i) = k {
            if i == a {
                return true;
            }
            k = self.bodies[i].parent;
        }
        false
    }

    /// Poses, motion subspaces, velocities and (`with_inertia`) world inertias of every body.
    fn pass(&self, q: &DVector<f64>, dq: Option<&DVector<f64>>, with_inertia: bool) -> Pass {
        let mut p = Pass {
            pose: [Isometry3::identity(); MAX_BODIES],
            s: [Vector6::zeros(); MAX_BODIES],
            v: [Vector6::zeros(); MAX_BODIES],
            inertia: [Matrix6::zeros(); MAX_BODIES],
        };
        for (i, b) in self.bodies.iter().enumerate() {
            let joint = match b.kind {
                JointKind::Revolute => Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&b.axis, q[i]),
                ),
                JointKind::Prismatic => Isometry3::from_parts(
                    Translation3::from(b.axis.into_inner() * q[i]),
                    UnitQuaternion::identity(),
                ),
            };
            let parent = b.parent.map_or(Isometry3::identity(), |j| p.pose[j]);
            let pose = parent * b.x_tree * joint;
            let w = pose.rotation * b.axis.into_inner();
            let s = match b.kind {
                JointKind::Revolute => {
                    let lin = pose.translation.vector.cross(&w);
                    Vector6::new(lin.x, lin.y, lin.z, w.x, w.y, w.z)
                }
                JointKind::Prismatic => Vector6::new(w.x, w.y, w.z, 0.0, 0.0, 0.0),
            };
            let v_parent = b.parent.map_or(Vector6::zeros(), |j| p.v[j]);
            p.v[i] = v_parent + s * dq.map_or(0.0, |dq| dq[i]);
            p.s[i] = s;
            p.pose[i] = pose;
            if with_inertia {
                p.inertia[i] = world_inertia(&b.inertia, &pose);
            }
        }
        p
    }

    /// Inverse dynamics tau = M ddq + C dq + G by recursive Newton-Euler; `dq` or `ddq`
    /// `None` is zero, `with_gravity` false leaves G out.
    fn newton_euler(
        &self,
        q: &DVector<f64>,
        dq: Option<&DVector<f64>>,
        ddq: Option<&DVector<f64>>,
        with_gravity: bool,
        tau: &mut DVector<f64>,
    ) {
        let p = self.pass(q, dq, true);
        let n = self.dof();
        let mut a = [Vector6::zeros(); MAX_BODIES];
        let mut f = [Vector6::zeros(); MAX_BODIES];
        let base = if with_gravity {
            let g = -self.gravity;
            Vector6::new(g.x, g.y, g.z, 0.0, 0.0, 0.0)
        } else {
            Vector6::zeros()
        };
        for (i, b) in self.bodies.iter().enumerate() {
            let a_parent = b.parent.map_or(base, |j| a[j]);
            let dqi = dq.map_or(0.0, |dq| dq[i]);
            let ddqi = ddq.map_or(0.0, |ddq| ddq[i]);
            a[i] = a_parent + p.s[i] * ddqi + cross_motion(&p.v[i], &p.s[i]) * dqi;
            f[i] = p.inertia[i] * a[i] + cross_force(&p.v[i], &(p.inertia[i] * p.v[i]));
        }
        for i in (0..n).rev() {
            tau[i] = p.s[i].dot(&f[i]);
            if let Some(j) = self.bodies[i].parent {
                let fi = f[i];
                f[j] += fi;
            }
        }
    }

    /// tau = M(q) ddq + C(q, dq) dq + G(q).
    pub fn inverse_dynamics(
        &self,
        q: &DVector<f64>,
        dq: &DVector<f64>,
        ddq: &DVector<f64>,
        tau: &mut DVector<f64>,
    ) {
        self.newton_euler(q, Some(dq), Some(ddq), true, tau);
    }

    /// G(q).
    pub fn gravity(&self, q: &DVector<f64>, g: &mut DVector<f64>) {
        self.newton_euler(q, None, None, true, g);
    }

    /// h = C(q, dq) dq + G(q).
    pub fn bias(&self, q: &DVector<f64>, dq: &DVector<f64>, h: &mut DVector<f64>) {
        self.newton_euler(q, Some(dq), None, true, h);
    }

    /// M(q), n x n, by the composite-rigid-body algorithm.
    pub fn mass_matrix(&self, q: &DVector<f64>, m: &mut DMatrix<f64>) {
        let p = self.pass(q, None, true);
        let composite = self.composite(&p.inertia);
        self.crba(&p, &composite, m);
    }

    /// C(q, dq), n x n, with dM/dt - 2C skew-symmetric (see the module documentation).
    pub fn coriolis_matrix(&self, q: &DVector<f64>, dq: &DVector<f64>, c: &mut DMatrix<f64>) {
        let p = self.pass(q, Some(dq), true);
        let composite = self.composite(&p.inertia);
        self.coriolis(&p, &composite, c);
    }

    /// M, C and G at (q, dq), the tip's Jacobian (6 x n, as [`tip_jacobian`](
    /// Self::tip_jacobian)) and dJ dq (as [`tip_jacobian_dot_dq`](Self::tip_jacobian_dot_dq))
    /// from one kinematic pass and one set of composite inertias: G_i = S_i . Ic_i a_g (the
    /// gravity wrench of the subtree beyond joint i), which the composite-rigid-body sums
    /// already hold. What a controller with a model and the recorder need every tick, in
    /// one call.
    pub fn terms(
        &self,
        q: &DVector<f64>,
        dq: &DVector<f64>,
        m: &mut DMatrix<f64>,
        c: &mut DMatrix<f64>,
        g: &mut DVector<f64>,
        j: &mut DMatrix<f64>,
    ) -> Vector6<f64> {
        let p = self.joint_terms(q, dq, m, c, g);
        j.fill(0.0);
        self.columns(&p, false, |i, lin, ang| {
            for r in 0..3 {
                j[(r, i)] = lin[r];
                j[(r + 3, i)] = ang[r];
            }
        });
        self.jacobian_dot_dq(&p, dq)
    }

    /// M, C and G at (q, dq) from one pass (see [`terms`](Self::terms)), and the pass.
    fn joint_terms(
        &self,
        q: &DVector<f64>,
        dq: &DVector<f64>,
        m: &mut DMatrix<f64>,
        c: &mut DMatrix<f64>,
        g: &mut DVector<f64>,
    ) -> Pass {
        let p = self.pass(q, Some(dq), true);
        let composite = self.composite(&p.inertia);
        self.crba(&p, &composite, m);
        self.coriolis(&p, &composite, c);
        let a_g = -self.gravity;
        let base = Vector6::new(a_g.x, a_g.y, a_g.z, 0.0, 0.0, 0.0);
        for i in 0..self.dof() {
            g[i] = p.s[i].dot(&(composite[i] * base));
        }
        p
    }

    /// M, C and G at (q, dq) from one kinematic pass (see [`terms`](Self::terms)).
    pub fn dynamics(
        &self,
        q: &DVector<f64>,
        dq: &DVector<f64>,
        m: &mut DMatrix<f64>,
        c: &mut DMatrix<f64>,
        g: &mut DVector<f64>,
    ) {
        self.joint_terms(q, dq, m, c, g);
    }

    /// Each body's inertia plus those of every body it carries (summed from the tips).
    fn composite(&self, inertia: &[Matrix6<f64>; MAX_BODIES]) -> [Matrix6<f64>; MAX_BODIES] {
        let mut composite = *inertia;
        for i in (0..self.dof()).rev() {
            if let Some(j) = self.bodies[i].parent {
                let ci = composite[i];
                composite[j] += ci;
            }
        }
        composite
    }

    /// Bit j of entry i: body j is body i or one of its ancestors.
    fn ancestry(&self) -> [u64; MAX_BODIES] {
        let mut a = [0u64; MAX_BODIES];
        for (i, b) in self.bodies.iter().enumerate() {
            a[i] = b.parent.map_or(0, |j| a[j]) | 1 << i;
        }
        a
    }

    fn crba(&self, p: &Pass, composite: &[Matrix6<f64>; MAX_BODIES], m: &mut DMatrix<f64>) {
        m.fill(0.0);
        for i in 0..self.dof() {
            let force = composite[i] * p.s[i];
            let mut k = Some(i);
            while let Some(j) = k {
                let mji = p.s[j].dot(&force);
                m[(j, i)] = mji;
                m[(i, j)] = mji;
                k = self.bodies[j].parent;
            }
        }
    }

    /// C_ij = S_i . (Ic_k S_j' + Bc_k S_j), k the deeper of i and j. With k = i (j supports
    /// i) that is (Ic_i S_i) . S_j' + (Bc_i^T S_i) . S_j, with k = j it is S_i . w_j: two
    /// vectors per body and one per column, then a dot product per entry.
    fn coriolis(&self, p: &Pass, composite: &[Matrix6<f64>; MAX_BODIES], c: &mut DMatrix<f64>) {
        let n = self.dof();
        let mut b = [Matrix6::zeros(); MAX_BODIES];
        let mut s_dot = [Vector6::zeros(); MAX_BODIES];
        for i in 0..n {
            let (v, inertia) = (&p.v[i], &p.inertia[i]);
            let vx = cross_motion_matrix(v);
            let vx_star = -vx.transpose();
            b[i] =
                0.5 * (vx_star * inertia - inertia * vx + cross_force_bar_matrix(&(inertia * v)));
            s_dot[i] = cross_motion(v, &p.s[i]);
        }
        for i in (0..n).rev() {
            if let Some(j) = self.bodies[i].parent {
                let bi = b[i];
                b[j] += bi;
            }
        }
        let (mut alpha, mut beta, mut w) = (
            [Vector6::zeros(); MAX_BODIES],
            [Vector6::zeros(); MAX_BODIES],
            [Vector6::zeros(); MAX_BODIES],
        );
        for i in 0..n {
            alpha[i] = composite[i] * p.s[i];
            beta[i] = b[i].tr_mul(&p.s[i]);
            w[i] = composite[i] * s_dot[i] + b[i] * p.s[i];
        }
        let ancestry = self.ancestry();
        c.fill(0.0);
        for i in 0..n {
            for j in 0..n {
                c[(i, j)] = if ancestry[i] >> j & 1 == 1 {
                    alpha[i].dot(&s_dot[j]) + beta[i].dot(&p.s[j])
                } else if ancestry[j] >> i & 1 == 1 {
                    p.s[i].dot(&w[j])
                } else {
                    0.0
                };
            }
        }
    }

    /// The tip's pose in the world.
    pub fn tip_pose(&self, q: &DVector<f64>) -> Isometry3<f64> {
        let p = self.pass(q, None, false);
        p.pose[self.tip.0] * self.tip.1
    }

    /// The tip's geometric Jacobian, 6 x n, at the tip point in world axes: rows 0-2 the
    /// tip point's velocity (dp/dq), rows 3-5 the angular velocity. Joints that do not move
    /// the tip (another finger) have zero columns.
    pub fn tip_jacobian(&self, q: &DVector<f64>, j: &mut DMatrix<f64>) {
        j.fill(0.0);
        self.tip_columns(q, None, |i, lin, ang| {
            for r in 0..3 {
                j[(r, i)] = lin[r];
                j[(r + 3, i)] = ang[r];
            }
        });
    }

    /// The time derivative of [`tip_jacobian`](Self::tip_jacobian) along the motion,
    /// 6 x n.
    pub fn tip_jacobian_dot(&self, q: &DVector<f64>, dq: &DVector<f64>, dj: &mut DMatrix<f64>) {
        dj.fill(0.0);
        self.tip_columns(q, Some(dq), |i, lin, ang| {
            for r in 0..3 {
                dj[(r, i)] = lin[r];
                dj[(r + 3, i)] = ang[r];
            }
        });
    }

    /// The position rows (3 x n) of the tip's Jacobian (`dq` None) or of its rate.
    pub(crate) fn tip_position_rows(
        &self,
        q: &DVector<f64>,
        dq: Option<&DVector<f64>>,
        out: &mut DMatrix<f64>,
    ) {
        out.fill(0.0);
        self.tip_columns(q, dq, |i, lin, _| {
            for r in 0..3 {
                out[(r, i)] = lin[r];
            }
        });
    }

    /// Every column of the tip's Jacobian (`dq` None) or of its rate along dq that moves
    /// the tip: (joint, linear part, angular part). A column is S_i moved to the tip point
    /// p: linear s_i + w_i x p, angular w_i. Its rate: S_i' = v_i x S_i (the subspace moves
    /// with its body) moved to p, plus w_i x dp/dt, the tip point's velocity.
    fn tip_columns(
        &self,
        q: &DVector<f64>,
        dq: Option<&DVector<f64>>,
        column: impl FnMut(usize, Vector3<f64>, Vector3<f64>),
    ) {
        let p = self.pass(q, dq, false);
        self.columns(&p, dq.is_some(), column);
    }

    /// [`tip_columns`](Self::tip_columns) of a pass made (with `rate`) with the velocities.
    fn columns(
        &self,
        p: &Pass,
        rate: bool,
        mut column: impl FnMut(usize, Vector3<f64>, Vector3<f64>),
    ) {
        let body = self.tip.0;
        let tip = (p.pose[body] * self.tip.1).translation.vector;
        let v = &p.v[body];
        let v_tip = v.fixed_rows::<3>(0) + v.fixed_rows::<3>(3).cross(&tip);
        for i in 0..self.dof() {
            if !self.supports(i, body) {
                continue;
            }
            let w = p.s[i].fixed_rows::<3>(3).into_owned();
            if !rate {
                column(i, p.s[i].fixed_rows::<3>(0) + w.cross(&tip), w);
            } else {
                let s_dot = cross_motion(&p.v[i], &p.s[i]);
                let w_dot = s_dot.fixed_rows::<3>(3).into_owned();
                let lin = s_dot.fixed_rows::<3>(0) + w_dot.cross(&tip) + w.cross(&v_tip);
                column(i, lin, w_dot);
            }
        }
    }

    /// V(q) = -sum m_i g . c_i over the bodies' centres of mass c_i in the world: zero
    /// with every centre of mass at the world origin's height.
    pub fn potential_energy(&self, q: &DVector<f64>) -> f64 {
        let p = self.pass(q, None, false);
        self.bodies
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let com = p.pose[i] * nalgebra::Point3::from(b.inertia.com);
                -b.inertia.mass * self.gravity.dot(&com.coords)
            })
            .sum()
    }

    /// Body `i`'s mass.
    pub fn body_mass(&self, i: usize) -> f64 {
        self.bodies[i].inertia.mass
    }

    /// Sets body `i`'s mass, its centre of mass kept and its rotational inertia scaled with
    /// it (the same shape, denser or lighter; a massless body takes the mass as a point at
    /// its centre of mass).
    pub fn set_body_mass(&mut self, i: usize, mass: f64) {
        let b = &mut self.bodies[i].inertia;
        if b.mass > 0.0 {
            b.inertia *= mass / b.mass;
        }
        b.mass = mass;
    }

    /// dJ(q, dq) dq of [`tip_jacobian`](Self::tip_jacobian): the tip point's classical
    /// acceleration and the angular acceleration at ddq = 0.
    pub fn tip_jacobian_dot_dq(&self, q: &DVector<f64>, dq: &DVector<f64>) -> Vector6<f64> {
        let p = self.pass(q, Some(dq), false);
        self.jacobian_dot_dq(&p, dq)
    }

    fn jacobian_dot_dq(&self, p: &Pass, dq: &DVector<f64>) -> Vector6<f64> {
        let body = self.tip.0;
        let tip = (p.pose[body] * self.tip.1).translation.vector;
        let mut a = Vector6::zeros();
        for i in 0..self.dof() {
            if self.supports(i, body) {
                a += cross_motion(&p.v[i], &p.s[i]) * dq[i];
            }
        }
        let v = &p.v[body];
        let w = v.fixed_rows::<3>(3).into_owned();
        let v_tip = v.fixed_rows::<3>(0) + w.cross(&tip);
        let a_ang = a.fixed_rows::<3>(3).into_owned();
        let lin = a.fixed_rows::<3>(0) + a_ang.cross(&tip) + w.cross(&v_tip);
        Vector6::new(lin.x, lin.y, lin.z, a_ang.x, a_ang.y, a_ang.z)
    }

    /// ddq = M^-1 (tau - h) by the articulated-body algorithm (Featherstone, in world
    /// coordinates, so no body-to-body transforms are needed: every quantity of
    /// [`pass`](Self::pass) is already in the world frame). The joints of `locked` (bit i for
    /// joint i) are held: their ddq is 0 and their bodies move with their parents as one
    /// rigid body (a locked joint passes its articulated inertia on whole). O(n), and one
    /// kinematic pass where the Cholesky path needs two passes and an n^3 factorisation.
    /// False where a joint's articulated inertia about its axis is not positive (a model
    /// without mass beyond an unlocked joint).
    pub fn articulated_body(
        &self,
        q: &DVector<f64>,
        dq: &DVector<f64>,
        tau: &DVector<f64>,
        locked: u64,
        ddq: &mut DVector<f64>,
    ) -> bool {
        let p = self.pass(q, Some(dq), true);
        let n = self.dof();
        // Articulated inertias and bias forces, started as each body's own.
        let mut ia = p.inertia;
        let mut pa = [Vector6::zeros(); MAX_BODIES];
        let mut c = [Vector6::zeros(); MAX_BODIES];
        let mut u = [Vector6::zeros(); MAX_BODIES];
        let mut d = [0.0; MAX_BODIES];
        let mut ui = [0.0; MAX_BODIES];
        for i in 0..n {
            pa[i] = cross_force(&p.v[i], &(p.inertia[i] * p.v[i]));
            c[i] = cross_motion(&p.v[i], &p.s[i]) * dq[i];
        }
        for i in (0..n).rev() {
            let held = locked >> i & 1 == 1;
            let (mut ia_parent, mut pa_parent) = (ia[i], pa[i] + ia[i] * c[i]);
            if !held {
                u[i] = ia[i] * p.s[i];
                d[i] = p.s[i].dot(&u[i]);
                if d[i] <= 0.0 || !d[i].is_finite() {
                    return false;
                }
                ui[i] = tau[i] - p.s[i].dot(&pa[i]);
                ia_parent -= u[i] * u[i].transpose() / d[i];
                pa_parent = pa[i] + ia_parent * c[i] + u[i] * (ui[i] / d[i]);
            }
            if let Some(j) = self.bodies[i].parent {
                ia[j] += ia_parent;
                pa[j] += pa_parent;
            }
        }
        let g = -self.gravity;
        let base = Vector6::new(g.x, g.y, g.z, 0.0, 0.0, 0.0);
        let mut a = [Vector6::zeros(); MAX_BODIES];
        for i in 0..n {
            let a_in = self.bodies[i].parent.map_or(base, |j| a[j]) + c[i];
            ddq[i] = if locked >> i & 1 == 1 {
                0.0
            } else {
                (ui[i] - u[i].dot(&a_in)) / d[i]
            };
            a[i] = a_in + p.s[i] * ddq[i];
        }
        true
    }

    /// ddq = M^-1 (tau - h), into `ddq`; `m` is scratch (n x n).
    pub fn forward_dynamics(
        &self,
        q: &DVector<f64>,
        dq: &DVector<f64>,
        tau: &DVector<f64>,
        m: &mut DMatrix<f64>,
        ddq: &mut DVector<f64>,
    ) -> Result<(), NotPositiveDefinite> {
        self.bias(q, dq, ddq);
        for i in 0..ddq.len() {
            ddq[i] = tau[i] - ddq[i];
        }
        self.mass_matrix(q, m);
        cholesky_solve_in_place(m, ddq)
    }
}

/// A body's spatial inertia in the world, its frame at `pose`.
fn world_inertia(b: &BodyInertia, pose: &Isometry3<f64>) -> Matrix6<f64> {
    b.transformed(pose).spatial()
}
