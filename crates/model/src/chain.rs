//! A planar serial chain of revolute links, any length up to `MAX_JOINTS`.
//!
//! Per-link geometry (joint positions p_i, centres of mass c_i and their velocities) is computed
//! in one forward pass into stack arrays. From it:
//!
//! - inverse dynamics by recursive Newton-Euler (forward pass for accelerations, backward pass
//!   for link forces and joint moments), gravity entering as an upward base acceleration;
//! - M by composite-rigid-body sums: with Jc_k[:, i] = perp(c_k - p_i) for i <= k,
//!   M_ij = sum_{k >= max(i,j)} I_k + m_k (c_k - p_i).(c_k - p_j), accumulated from the tip as
//!   composite mass, first and second moments, O(n^2);
//! - C = sum_k m_k Jc_k^T dJc_k (planar rotation adds no Coriolis term), whose entries reduce the
//!   same way; this factorisation makes dM/dt - 2C skew-symmetric;
//! - G_i = g sum_{k >= i} m_k (c_k - p_i).x.

use nalgebra::{DMatrix, DVector, Vector2, Vector3};

use crate::{MAX_JOINTS, Manipulator, cross, perp};

/// How a link's mass is distributed along it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkShape {
    /// All mass at the distal joint (the paper's model).
    PointMassAtTip,
    /// A thin uniform rod: centre of mass at mid-length, inertia m l^2 / 12 about it.
    UniformRod,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarLink {
    pub mass: f64,
    pub length: f64,
    /// Distance from the link's joint to its centre of mass.
    pub com: f64,
    /// Rotational inertia about the centre of mass (planar, about z).
    pub inertia: f64,
}

impl PlanarLink {
    pub fn new(mass: f64, length: f64, shape: LinkShape) -> Self {
        match shape {
            LinkShape::PointMassAtTip => Self {
                mass,
                length,
                com: length,
                inertia: 0.0,
            },
            LinkShape::UniformRod => Self {
                mass,
                length,
                com: 0.5 * length,
                inertia: mass * length * length / 12.0,
            },
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct PlanarChain {
    links: Vec<PlanarLink>,
    /// Gravitational acceleration along -y, m/s^2.
    gravity: f64,
}

/// Positions and velocities along the chain for one state, all in the base frame.
struct Geometry {
    /// Joint positions; p[n] is the end effector.
    p: [Vector2<f64>; MAX_JOINTS + 1],
    vp: [Vector2<f64>; MAX_JOINTS + 1],
    /// Centres of mass and their velocities.
    c: [Vector2<f64>; MAX_JOINTS],
    vc: [Vector2<f64>; MAX_JOINTS],
    /// Unit vector along each link and the absolute link angular rate.
    u: [Vector2<f64>; MAX_JOINTS],
    omega: [f64; MAX_JOINTS],
}

impl PlanarChain {
    /// A chain with the given links (base to tip). Panics on an empty chain or more than
    /// `MAX_JOINTS` links: the config layer rejects those with a proper message first.
    pub fn new(links: Vec<PlanarLink>, gravity: f64) -> Self {
        assert!(
            !links.is_empty() && links.len() <= MAX_JOINTS,
            "a planar chain has 1 to {MAX_JOINTS} links, got {}",
            links.len()
        );
        Self { links, gravity }
    }

    pub fn links(&self) -> &[PlanarLink] {
        &self.links
    }

    fn geometry(&self, q: &DVector<f64>, dq: Option<&DVector<f64>>) -> Geometry {
        let zero = Vector2::zeros();
        let mut g = Geometry {
            p: [zero; MAX_JOINTS + 1],
            vp: [zero; MAX_JOINTS + 1],
            c: [zero; MAX_JOINTS],
            vc: [zero; MAX_JOINTS],
            u: [zero; MAX_JOINTS],
            omega: [0.0; MAX_JOINTS],
        };
        let (mut theta, mut omega) = (0.0, 0.0);
        for (i, link) in self.links.iter().enumerate() {
            theta += q[i];
            if let Some(dq) = dq {
                omega += dq[i];
            }
            let (s, c) = theta.sin_cos();
            let u = Vector2::new(c, s);
            g.u[i] = u;
            g.omega[i] = omega;
            g.c[i] = g.p[i] + link.com * u;
            g.p[i + 1] = g.p[i] + link.length * u;
            g.vc[i] = g.vp[i] + omega * link.com * perp(u);
            g.vp[i + 1] = g.vp[i] + omega * link.length * perp(u);
        }
        g
    }

    /// Recursive Newton-Euler: tau = M(q) ddq + C(q, dq) dq + G(q).
    pub fn inverse_dynamics(
        &self,
        q: &DVector<f64>,
        dq: &DVector<f64>,
        ddq: &DVector<f64>,
        tau: &mut DVector<f64>,
    ) {
        let n = self.links.len();
        let geo = self.geometry(q, Some(dq));
        // Forward pass: link angular acceleration and centre-of-mass acceleration. Gravity is
        // folded in as an upward acceleration of the base.
        let mut alpha = [0.0; MAX_JOINTS];
        let mut a_com = [Vector2::zeros(); MAX_JOINTS];
        let mut a_joint = Vector2::new(0.0, self.gravity);
        let mut acc = 0.0;
        for (i, link) in self.links.iter().enumerate() {
            acc += ddq[i];
            alpha[i] = acc;
            let (u, w) = (geo.u[i], geo.omega[i]);
            let tangential = perp(u) * acc;
            let centripetal = -u * (w * w);
            a_com[i] = a_joint + (tangential + centripetal) * link.com;
            a_joint += (tangential + centripetal) * link.length;
        }
        // Backward pass: force f_i the parent exerts on link i and the moment n_i about joint i.
        let mut f_child = Vector2::zeros();
        let mut n_child = 0.0;
        for i in (0..n).rev() {
            let link = &self.links[i];
            let u = geo.u[i];
            let inertial = link.mass * a_com[i];
            let f = f_child + inertial;
            let moment = n_child
                + link.inertia * alpha[i]
                + cross(link.length * u, f_child)
                + cross(link.com * u, inertial);
            tau[i] = moment;
            f_child = f;
            n_child = moment;
        }
    }
}

impl Manipulator for PlanarChain {
    fn dof(&self) -> usize {
        self.links.len()
    }

    fn mass_matrix(&self, q: &DVector<f64>, m: &mut DMatrix<f64>) {
        let n = self.links.len();
        let geo = self.geometry(q, None);
        // Composite sums over links j..n: mass, first moment, second moment (+ inertia).
        let (mut mass, mut first, mut second) = (0.0, Vector2::zeros(), 0.0);
        for j in (0..n).rev() {
            let link = &self.links[j];
            let c = geo.c[j];
            mass += link.mass;
            first += link.mass * c;
            second += link.inertia + link.mass * c.dot(&c);
            let pj = geo.p[j];
            for i in 0..=j {
                let pi = geo.p[i];
                let mij = second - (pi + pj).dot(&first) + pi.dot(&pj) * mass;
                m[(i, j)] = mij;
                m[(j, i)] = mij;
            }
        }
    }

    fn coriolis_matrix(&self, q: &DVector<f64>, dq: &DVector<f64>, c: &mut DMatrix<f64>) {
        let n = self.links.len();
        let geo = self.geometry(q, Some(dq));
        // Composite sums over links K..n, K = max(i, j):
        // C_ij = sum m (c - p_i).(v_c - v_pj) = A - B.v_pj - p_i.D + (p_i.v_pj) mass.
        let (mut mass, mut a, mut b, mut d) = (0.0, 0.0, Vector2::zeros(), Vector2::zeros());
        for k in (0..n).rev() {
            let link = &self.links[k];
            mass += link.mass;
            a += link.mass * geo.c[k].dot(&geo.vc[k]);
            b += link.mass * geo.c[k];
            d += link.mass * geo.vc[k];
            let entry = |i: usize, j: usize| {
                let (pi, vpj) = (geo.p[i], geo.vp[j]);
                a - b.dot(&vpj) - pi.dot(&d) + pi.dot(&vpj) * mass
            };
            // Fill row k and column k for indices up to k: those are the entries with max = k.
            for other in 0..=k {
                c[(k, other)] = entry(k, other);
                c[(other, k)] = entry(other, k);
            }
        }
    }

    fn gravity(&self, q: &DVector<f64>, g: &mut DVector<f64>) {
        let n = self.links.len();
        let geo = self.geometry(q, None);
        let (mut mass, mut first_x) = (0.0, 0.0);
        for i in (0..n).rev() {
            let link = &self.links[i];
            mass += link.mass;
            first_x += link.mass * geo.c[i].x;
            g[i] = self.gravity * (first_x - geo.p[i].x * mass);
        }
    }

    fn bias(&self, q: &DVector<f64>, dq: &DVector<f64>, h: &mut DVector<f64>) {
        let n = self.links.len();
        let geo = self.geometry(q, Some(dq));
        // RNEA with ddq = 0, inlined so no zero vector has to exist.
        let mut a_com = [Vector2::zeros(); MAX_JOINTS];
        let mut a_joint = Vector2::new(0.0, self.gravity);
        for (i, link) in self.links.iter().enumerate() {
            let (u, w) = (geo.u[i], geo.omega[i]);
            let centripetal = -u * (w * w);
            a_com[i] = a_joint + centripetal * link.com;
            a_joint += centripetal * link.length;
        }
        let (mut f_child, mut n_child) = (Vector2::zeros(), 0.0);
        for i in (0..n).rev() {
            let link = &self.links[i];
            let u = geo.u[i];
            let inertial = link.mass * a_com[i];
            let moment = n_child + cross(link.length * u, f_child) + cross(link.com * u, inertial);
            h[i] = moment;
            f_child += inertial;
            n_child = moment;
        }
    }

    fn potential_energy(&self, q: &DVector<f64>) -> f64 {
        let geo = self.geometry(q, None);
        self.links
            .iter()
            .enumerate()
            .map(|(i, l)| l.mass * self.gravity * geo.c[i].y)
            .sum()
    }

    fn task_dim(&self) -> usize {
        2
    }

    fn end_effector(&self, q: &DVector<f64>) -> Vector3<f64> {
        let p = self.geometry(q, None).p[self.links.len()];
        Vector3::new(p.x, p.y, 0.0)
    }

    fn jacobian(&self, q: &DVector<f64>, j: &mut DMatrix<f64>) {
        let n = self.links.len();
        let geo = self.geometry(q, None);
        for i in 0..n {
            let col = perp(geo.p[n] - geo.p[i]);
            j[(0, i)] = col.x;
            j[(1, i)] = col.y;
        }
    }

    fn jacobian_dot(&self, q: &DVector<f64>, dq: &DVector<f64>, dj: &mut DMatrix<f64>) {
        let n = self.links.len();
        let geo = self.geometry(q, Some(dq));
        for i in 0..n {
            let col = perp(geo.vp[n] - geo.vp[i]);
            dj[(0, i)] = col.x;
            dj[(1, i)] = col.y;
        }
    }

    fn link_mass(&self, link: usize) -> f64 {
        self.links[link].mass
    }

    fn set_link_mass(&mut self, link: usize, mass: f64) {
        let l = &mut self.links[link];
        // Keep the shape: a uniform rod's inertia scales with its mass.
        if l.mass > 0.0 {
            l.inertia *= mass / l.mass;
        }
        l.mass = mass;
    }
}
