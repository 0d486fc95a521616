//! The paper's two-link arm, analytically (shared/MODEL.md, typos corrected).

use nalgebra::{DMatrix, DVector, Vector3};

use crate::Manipulator;

/// Two links with point masses m1 at the elbow and m2 at the end effector.
#[derive(Debug, Clone, PartialEq)]
pub struct TwoLinkArm {
    pub m1: f64,
    pub m2: f64,
    pub l1: f64,
    pub l2: f64,
    /// Gravitational acceleration along -y, m/s^2.
    pub g: f64,
}

impl TwoLinkArm {
    /// The paper's arm: m1 = 2 kg, m2 = 1 kg, l1 = l2 = 1 m, g = 10 m/s^2.
    pub fn paper() -> Self {
        Self {
            m1: 2.0,
            m2: 1.0,
            l1: 1.0,
            l2: 1.0,
            g: 10.0,
        }
    }
}

impl Manipulator for TwoLinkArm {
    fn dof(&self) -> usize {
        2
    }

    fn mass_matrix(&self, q: &DVector<f64>, m: &mut DMatrix<f64>) {
        let Self { m1, m2, l1, l2, .. } = *self;
        let c2 = q[1].cos();
        m[(0, 0)] = (m1 + m2) * l1 * l1 + m2 * l2 * l2 + 2.0 * m2 * l1 * l2 * c2;
        m[(0, 1)] = m2 * l2 * l2 + m2 * l1 * l2 * c2;
        m[(1, 0)] = m[(0, 1)];
        m[(1, 1)] = m2 * l2 * l2;
    }

    fn coriolis_matrix(&self, q: &DVector<f64>, dq: &DVector<f64>, c: &mut DMatrix<f64>) {
        let h = self.m2 * self.l1 * self.l2 * q[1].sin();
        c[(0, 0)] = -h * dq[1];
        c[(0, 1)] = -h * (dq[0] + dq[1]);
        c[(1, 0)] = h * dq[0];
        c[(1, 1)] = 0.0;
    }

    fn gravity(&self, q: &DVector<f64>, g: &mut DVector<f64>) {
        let Self {
            m1,
            m2,
            l1,
            l2,
            g: grav,
        } = *self;
        let c1 = q[0].cos();
        let c12 = (q[0] + q[1]).cos();
        g[0] = (m1 + m2) * grav * l1 * c1 + m2 * grav * l2 * c12;
        g[1] = m2 * grav * l2 * c12;
    }

    fn bias(&self, q: &DVector<f64>, dq: &DVector<f64>, h: &mut DVector<f64>) {
        let hh = self.m2 * self.l1 * self.l2 * q[1].sin();
        // C dq written out: row 1 = -h dq2 dq1 - h (dq1 + dq2) dq2, row 2 = h dq1^2.
        let cdq0 = -hh * dq[1] * dq[0] - hh * (dq[0] + dq[1]) * dq[1];
        let cdq1 = hh * dq[0] * dq[0];
        self.gravity(q, h);
        h[0] += cdq0;
        h[1] += cdq1;
    }

    fn potential_energy(&self, q: &DVector<f64>) -> f64 {
        let y1 = self.l1 * q[0].sin();
        let y2 = y1 + self.l2 * (q[0] + q[1]).sin();
        self.g * (self.m1 * y1 + self.m2 * y2)
    }

    fn task_dim(&self) -> usize {
        2
    }

    fn end_effector(&self, q: &DVector<f64>) -> Vector3<f64> {
        let (s1, c1) = q[0].sin_cos();
        let (s12, c12) = (q[0] + q[1]).sin_cos();
        Vector3::new(
            self.l1 * c1 + self.l2 * c12,
            self.l1 * s1 + self.l2 * s12,
            0.0,
        )
    }

    fn jacobian(&self, q: &DVector<f64>, j: &mut DMatrix<f64>) {
        let (s1, c1) = q[0].sin_cos();
        let (s12, c12) = (q[0] + q[1]).sin_cos();
        let (l1, l2) = (self.l1, self.l2);
        j[(0, 0)] = -l1 * s1 - l2 * s12;
        j[(0, 1)] = -l2 * s12;
        j[(1, 0)] = l1 * c1 + l2 * c12;
        j[(1, 1)] = l2 * c12;
    }

    fn jacobian_dot(&self, q: &DVector<f64>, dq: &DVector<f64>, dj: &mut DMatrix<f64>) {
        let (s1, c1) = q[0].sin_cos();
        let (s12, c12) = (q[0] + q[1]).sin_cos();
        let (l1, l2) = (self.l1, self.l2);
        let w12 = dq[0] + dq[1];
        dj[(0, 0)] = -l1 * c1 * dq[0] - l2 * c12 * w12;
        dj[(0, 1)] = -l2 * c12 * w12;
        dj[(1, 0)] = -l1 * s1 * dq[0] - l2 * s12 * w12;
        dj[(1, 1)] = -l2 * s12 * w12;
    }

    fn link_mass(&self, link: usize) -> f64 {
        match link {
            0 => self.m1,
            1 => self.m2,
            _ => panic!("two-link arm has no link {link}"),
        }
    }

    fn set_link_mass(&mut self, link: usize, mass: f64) {
        match link {
            0 => self.m1 = mass,
            1 => self.m2 = mass,
            _ => panic!("two-link arm has no link {link}"),
        }
    }
}
