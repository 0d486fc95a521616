//! The three RBF networks of the GL-matrix form (paper eqs. 3-4, 13):
//!
//!   Mx_hat[k][j] = theta_kj . xi(s),  Cx_hat[k][j] = alpha_kj . zeta(z),  Gx_hat[k] = beta_k . eta(s)
//!
//! with Gaussian bases h_i(v) = exp(-|v - c_i|^2 / b^2). Every element of a matrix shares one
//! basis vector (same inputs, same centres), so a tick evaluates two bases of `nodes` Gaussians:
//! xi = eta over s, zeta over z. Weights start at zero and adapt by forward Euler:
//!
//!   theta_kj += T Gamma (xi ddxr_j r_k - sigma theta_kj)
//!   alpha_kj += T Q     (zeta dxr_j r_k - sigma alpha_kj)
//!   beta_k   += T N     (eta r_k        - sigma beta_k)
//!
//! (sigma = leakage, 0 by default), optionally followed by a projection of each network's
//! weights onto a ball of radius `max_weight_norm`.

use nalgebra::{DMatrix, DVector};
use nerve_config::RbfConfig;

#[derive(Debug, Clone)]
pub struct RbfNetworks {
    /// Output dimension m (matrices are m x m).
    dim: usize,
    nodes: usize,
    inv_width_sq: f64,
    /// Node centres, one row per node: s has `s_dim` coordinates, z has 2 `s_dim`.
    centres_s: DMatrix<f64>,
    centres_z: DMatrix<f64>,
    /// Weights, node index fastest: theta[(k * m + j) * nodes + i].
    theta: Vec<f64>,
    alpha: Vec<f64>,
    beta: Vec<f64>,
    /// Basis values of this tick.
    xi: DVector<f64>,
    zeta: DVector<f64>,
    gain_m: f64,
    gain_c: f64,
    gain_g: f64,
    leakage: f64,
    max_weight_norm: Option<f64>,
}

/// Node i's centre value on an evenly spread [from, to].
fn spread(range: [f64; 2], i: usize, nodes: usize) -> f64 {
    if nodes == 1 {
        0.5 * (range[0] + range[1])
    } else {
        range[0] + (range[1] - range[0]) * i as f64 / (nodes - 1) as f64
    }
}

impl RbfNetworks {
    /// Networks with `dim` outputs over inputs s of `s_dim` coordinates (z = [s; ds]).
    pub fn new(cfg: &RbfConfig, dim: usize, s_dim: usize) -> Self {
        let nodes = cfg.nodes;
        let centres_s =
            DMatrix::from_fn(nodes, s_dim, |i, _| spread(cfg.position_centres, i, nodes));
        let centres_z = DMatrix::from_fn(nodes, 2 * s_dim, |i, c| {
            let range = if c < s_dim {
                cfg.position_centres
            } else {
                cfg.velocity_centres
            };
            spread(range, i, nodes)
        });
        Self {
            dim,
            nodes,
            inv_width_sq: 1.0 / (cfg.width * cfg.width),
            centres_s,
            centres_z,
            theta: vec![0.0; dim * dim * nodes],
            alpha: vec![0.0; dim * dim * nodes],
            beta: vec![0.0; dim * nodes],
            xi: DVector::zeros(nodes),
            zeta: DVector::zeros(nodes),
            gain_m: cfg.gain_m,
            gain_c: cfg.gain_c,
            gain_g: cfg.gain_g,
            leakage: cfg.leakage,
            max_weight_norm: cfg.max_weight_norm,
        }
    }

    fn basis(centres: &DMatrix<f64>, v: &[f64], inv_width_sq: f64, out: &mut DVector<f64>) {
        for i in 0..centres.nrows() {
            let mut d2 = 0.0;
            for (c, &vc) in v.iter().enumerate() {
                let d = vc - centres[(i, c)];
                d2 += d * d;
            }
            out[i] = (-d2 * inv_width_sq).exp();
        }
    }

    /// Evaluates the bases at s and z = [s; ds] and writes the estimates M_hat, C_hat, G_hat.
    pub fn evaluate(
        &mut self,
        s: &[f64],
        z: &[f64],
        m_hat: &mut DMatrix<f64>,
        c_hat: &mut DMatrix<f64>,
        g_hat: &mut DVector<f64>,
    ) {
        Self::basis(&self.centres_s, s, self.inv_width_sq, &mut self.xi);
        Self::basis(&self.centres_z, z, self.inv_width_sq, &mut self.zeta);
        let (m, nodes) = (self.dim, self.nodes);
        let dot =
            |w: &[f64], h: &DVector<f64>| w.iter().zip(h.iter()).map(|(a, b)| a * b).sum::<f64>();
        for k in 0..m {
            for j in 0..m {
                let at = (k * m + j) * nodes;
                m_hat[(k, j)] = dot(&self.theta[at..at + nodes], &self.xi);
                c_hat[(k, j)] = dot(&self.alpha[at..at + nodes], &self.zeta);
            }
            g_hat[k] = dot(&self.beta[k * nodes..(k + 1) * nodes], &self.xi);
        }
    }

    /// One forward-Euler step of the adaptation laws over `dt`, with the bases of the last
    /// `evaluate`.
    pub fn adapt(&mut self, dt: f64, r: &DVector<f64>, dxr: &DVector<f64>, ddxr: &DVector<f64>) {
        let (m, nodes, sigma) = (self.dim, self.nodes, self.leakage);
        for k in 0..m {
            for j in 0..m {
                let at = (k * m + j) * nodes;
                let drive_m = ddxr[j] * r[k];
                let drive_c = dxr[j] * r[k];
                for i in 0..nodes {
                    let th = &mut self.theta[at + i];
                    *th += dt * self.gain_m * (self.xi[i] * drive_m - sigma * *th);
                    let al = &mut self.alpha[at + i];
                    *al += dt * self.gain_c * (self.zeta[i] * drive_c - sigma * *al);
                }
            }
            for i in 0..nodes {
                let be = &mut self.beta[k * nodes + i];
                *be += dt * self.gain_g * (self.xi[i] * r[k] - sigma * *be);
            }
        }
        if let Some(limit) = self.max_weight_norm {
            for w in [&mut self.theta, &mut self.alpha, &mut self.beta] {
                let norm = frobenius(w);
                if norm > limit {
                    let scale = limit / norm;
                    w.iter_mut().for_each(|v| *v *= scale);
                }
            }
        }
    }

    /// Frobenius norms of the theta (M), alpha (C) and beta (G) weights.
    pub fn weight_norms(&self) -> [f64; 3] {
        [
            frobenius(&self.theta),
            frobenius(&self.alpha),
            frobenius(&self.beta),
        ]
    }
}

fn frobenius(w: &[f64]) -> f64 {
    w.iter().map(|v| v * v).sum::<f64>().sqrt()
}
