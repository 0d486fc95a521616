//! The three RBF networks of the GL-matrix form (paper eqs. 3-4, 13):
//!
//!   Mx_hat[k][j] = theta_kj . xi(s),  Cx_hat[k][j] = alpha_kj . zeta(z),  Gx_hat[k] = beta_k . eta(s)
//!
//! with Gaussian bases ([`crate::placement`]). Every element of a matrix shares one basis vector
//! (same inputs, same centres), so a tick evaluates two bases of `nodes` Gaussians: xi = eta
//! over s, zeta over z. Weights start at zero and adapt by forward Euler:
//!
//!   theta_kj += T Gamma (xi ddxr_j r_k - sigma theta_kj)
//!   alpha_kj += T Q     (zeta dxr_j r_k - sigma alpha_kj)
//!   beta_k   += T N     (eta r_k        - sigma beta_k)
//!
//! (sigma = leakage, 0 by default), optionally followed by a projection of each network's
//! weights onto a ball of radius `max_weight_norm`.
//!
//! # Keeping M_hat a mass matrix (`inertia_bounds = [lo, hi]`)
//!
//! The paper's law feeds M_hat ddxr forward, and ddxr = ddpd + Lambda (dpd - dp) contains
//! -Lambda dp: M_hat acts on the arm as a velocity gain Lambda M_hat, and the closed loop's
//! velocity dynamics are ddq ~ -M^-1 (Lambda M_hat + K) dq. An M_hat with a negative
//! eigenvalue is negative damping along its eigenvector; one far above the true inertia along
//! some direction is a damping the 1 kHz loop cannot realise (the discrete loop needs about
//! T lambda_max(M^-1 (Lambda M_hat + K)) < 2). Either destroys the loop, and the paper's
//! continuous-time Lyapunov argument says nothing about either: it bounds the weight error,
//! not what M_hat looks like meanwhile. On the six-link arm with the three-link cell's
//! Gamma = 2, M_hat turns indefinite within a second and the loop diverges. Because the
//! arm's inertia spans three and a half decades there (eigenvalues 0.004 to 32 kg m^2),
//! bounds on M_hat's eigenvalues alone do not help: an estimate of 1 kg m^2 along the tip's
//! direction is positive and still 250 times the tip's inertia. What keeps the loop is
//! M_hat between two multiples of the inertia, lo M_nom(s) <= M_hat <= hi M_nom(s) in the
//! order of symmetric matrices, with M_nom the nominal model's inertia in the controller's
//! space (`[robot]` with `[controller.nominal]`): a nominal inertia as the yardstick, the
//! networks learning freely inside the band. Two changes keep M_hat there, each a projection
//! in the sense of adaptive control (Ioannou and Sun, Robust Adaptive Control, sec. 4.6):
//!
//! 1. **Symmetric adaptation.** The true M is symmetric, so the weights may be too: theta_kj
//!    and theta_jk adapt with the symmetric part of the drive, (ddxr_j r_k + ddxr_k r_j) / 2,
//!    and stay equal bit for bit, making M_hat(s) symmetric everywhere. In the Lyapunov
//!    function V = r^T M r / 2 + sum tr(W~^T W~) / (2 gain), the weight error of a symmetric
//!    estimate of a symmetric truth is symmetric, and only the symmetric part of the drive
//!    contributes to dV/dt, so V decreases exactly as with the paper's law.
//! 2. **Projection at the point of use.** Every tick, before the law uses it, M_hat(s_k) =
//!    Theta xi is checked against the band (with M_nom = L L^T: the eigenvalues of
//!    L^-1 M_hat L^-T within [lo, hi], two Cholesky tests). Outside it, the law uses the
//!    nearest matrix inside (in the kinetic-energy metric of M_nom: the same generalised
//!    eigenvectors, the eigenvalues outside moved 1 % inside the band, so that the next
//!    ticks' adaptation has room before it needs another projection), and the weights move
//!    by the smallest change that produces it, theta_kj += Delta_kj xi / |xi|^2, so the
//!    adaptation does not wind up against the bound. For a fixed xi the weights with M_hat in the band form a convex set,
//!    which contains the weights of the true M when lo <= 1 <= hi and the nominal model is
//!    right; projecting onto a convex set that contains the true weights does not move the
//!    estimate away from them in the metric of the projection (here M_nom's, which is the
//!    Frobenius metric of V only when M_nom is a multiple of the identity, so V's
//!    non-increase is exact there and approximate otherwise). Where the basis is nearly zero
//!    (|xi|^2 < 1e-6: far from every centre) the weights cannot express a mass matrix at
//!    all; there the weight step is capped, and the law still uses the clamped matrix.
//!
//! Choosing [lo, hi]: lo < 1 < hi by the trust in the nominal model: [0.5, 1.5] for a model
//! good to some tens of percent, wider for a rough one. The band also caps the start-up
//! transient: with zero initial weights M_hat is lifted to lo M_nom at once instead of
//! growing through the paper's 251 N m overshoot. The cost: the controller needs a nominal
//! inertia (it has one anyway in task space for J), and one M_nom evaluation, a Cholesky
//! factorisation and two triangular solves per tick (plus a Jacobi decomposition on ticks
//! where M_hat is outside the band).
//!
//! # Keeping the weights bounded
//!
//! Disturbances the networks cannot represent (a force varying with time, not with s or z)
//! make the weights drift along directions the tracking error does not see. `leakage`
//! (sigma-modification) pulls every weight towards zero at a rate proportional to it: bounded
//! always, at the cost of a bias (the estimate settles short of the truth, more so with a
//! larger sigma); use it small (sigma about 0.01 to 0.1 of the adaptation rate) under
//! persistent disturbances. `max_weight_norm` leaves the weights alone until their norm
//! reaches the bound and then scales them back: no bias inside, but a bound has to be known
//! (a few times the norm a clean run reaches, read from `w_norm` in timeseries.csv). Use the
//! projection when the scale of the weights is known, the leakage when it is not.

use nalgebra::{DMatrix, DVector};
use nerve_config::RbfConfig;

use crate::placement::Layout;
use crate::spd::InertiaBounds;

/// Below this |xi|^2 the weight step of the M projection is capped (see the module docs).
const MIN_BASIS_NORM_SQ: f64 = 1e-6;

#[derive(Debug, Clone)]
pub struct RbfNetworks {
    /// Output dimension m (matrices are m x m).
    dim: usize,
    nodes: usize,
    layout: Layout,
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
    /// Symmetric adaptation and the eigenvalue projection of M_hat, when configured.
    inertia: Option<InertiaProjection>,
}

#[derive(Debug, Clone)]
struct InertiaProjection {
    bounds: InertiaBounds,
    delta: DMatrix<f64>,
    /// Ticks at which M_hat had to be projected.
    projections: u64,
}

impl RbfNetworks {
    /// Networks with `dim` outputs over the bases of `layout`.
    pub fn new(cfg: &RbfConfig, dim: usize, layout: Layout) -> Self {
        let nodes = cfg.nodes;
        Self {
            dim,
            nodes,
            layout,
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
            inertia: cfg.inertia_bounds.map(|b| InertiaProjection {
                bounds: InertiaBounds::new(dim, b),
                delta: DMatrix::zeros(dim, dim),
                projections: 0,
            }),
        }
    }

    /// The bases: where the centres are and how wide.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// How many ticks M_hat left `inertia_bounds` and was projected back (0 without bounds).
    pub fn inertia_projections(&self) -> u64 {
        self.inertia.as_ref().map_or(0, |p| p.projections)
    }

    /// Whether M_hat is held between `inertia_bounds` times a nominal inertia, which
    /// [`RbfNetworks::evaluate`] then needs.
    pub fn needs_nominal_inertia(&self) -> bool {
        self.inertia.is_some()
    }

    /// Evaluates the bases at s and z = [s; ds] and writes the estimates M_hat, C_hat, G_hat.
    /// With `inertia_bounds`, M_hat is projected between lo and hi times `nominal_inertia`
    /// (the nominal model's M in the same space at this state; required then).
    pub fn evaluate(
        &mut self,
        s: &[f64],
        z: &[f64],
        nominal_inertia: Option<&DMatrix<f64>>,
        m_hat: &mut DMatrix<f64>,
        c_hat: &mut DMatrix<f64>,
        g_hat: &mut DVector<f64>,
    ) {
        self.layout.s.evaluate(s, &mut self.xi);
        self.layout.z.evaluate(z, &mut self.zeta);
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
        if let Some(p) = self.inertia.as_mut()
            && let Some(nominal) = nominal_inertia
            && p.bounds.correction(m_hat, nominal, &mut p.delta).is_some()
        {
            p.projections += 1;
            let xi_sq = self.xi.norm_squared().max(MIN_BASIS_NORM_SQ);
            for k in 0..m {
                for j in 0..m {
                    let at = (k * m + j) * nodes;
                    let step = p.delta[(k, j)] / xi_sq;
                    for i in 0..nodes {
                        self.theta[at + i] += step * self.xi[i];
                    }
                    m_hat[(k, j)] += p.delta[(k, j)];
                }
            }
        }
    }

    /// Sets the G network's weights so that G_hat(s) = `gravity`: for each output the
    /// least-norm weights, beta_k = g_k eta(s) / |eta(s)|^2 (`initial_gravity = "nominal"`).
    /// Far from every centre (a basis of almost nothing) the weights stay at zero.
    pub fn fit_gravity(&mut self, s: &[f64], gravity: &[f64]) {
        self.layout.s.evaluate(s, &mut self.xi);
        let norm_sq = self.xi.norm_squared();
        if norm_sq < MIN_BASIS_NORM_SQ {
            return;
        }
        let nodes = self.nodes;
        for (k, g) in gravity.iter().enumerate().take(self.dim) {
            for i in 0..nodes {
                self.beta[k * nodes + i] = g * self.xi[i] / norm_sq;
            }
        }
    }

    /// One forward-Euler step of the adaptation laws over `dt`, with the bases of the last
    /// `evaluate`.
    pub fn adapt(&mut self, dt: f64, r: &DVector<f64>, dxr: &DVector<f64>, ddxr: &DVector<f64>) {
        let (m, nodes, sigma) = (self.dim, self.nodes, self.leakage);
        let symmetric = self.inertia.is_some();
        for k in 0..m {
            for j in 0..m {
                let at = (k * m + j) * nodes;
                let drive_m = if symmetric {
                    // The same for (k, j) and (j, k), bit for bit: the weights stay symmetric.
                    0.5 * (ddxr[j] * r[k] + ddxr[k] * r[j])
                } else {
                    ddxr[j] * r[k]
                };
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
