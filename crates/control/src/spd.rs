//! Holding a symmetric matrix between two multiples of a reference mass matrix, without
//! allocating: lo N <= M <= hi N in the order of symmetric matrices, N symmetric positive
//! definite (the nominal inertia).
//!
//! With N = L L^T (Cholesky), the condition is that A = L^-1 M L^-T has its eigenvalues in
//! [lo, hi]. [`InertiaBounds::correction`] checks that with two Cholesky factorisations
//! (A - lo I and hi I - A must be positive definite: about n^3 / 3 flops each), and only when
//! one fails decomposes A (cyclic Jacobi, warm-started from the last tick's eigenvectors: M_hat
//! moves little from tick to tick, so V_prev^T A V_prev is nearly diagonal already and a few
//! sweeps finish it), moves the eigenvalues outside [lo, hi] just inside it and maps back:
//! M' = L A' L^T is the nearest such matrix in the metric of N (|L^-1 (M' - M) L^-T|_F, the
//! kinetic-energy metric).

use nalgebra::{DMatrix, DVector};
use nerve_model::cholesky_solve_in_place;

/// A projected matrix lands this fraction inside the band rather than on its edge, so that
/// the adaptation, which tends to push it straight back out, has room for some ticks before
/// the next projection (an M_hat pressed against the band would otherwise be decomposed
/// every tick).
const LANDING_MARGIN: f64 = 0.01;

#[derive(Debug, Clone)]
pub struct InertiaBounds {
    lo: f64,
    hi: f64,
    /// Where projected eigenvalues land: [lo, hi] shrunk by LANDING_MARGIN.
    land: [f64; 2],
    /// Lower triangle: the Cholesky factor L of the reference.
    l: DMatrix<f64>,
    /// A = L^-1 M L^-T, then its eigen-decomposition.
    a: DMatrix<f64>,
    /// A's eigenvectors from the last decomposition (the warm start of the next).
    vectors: DMatrix<f64>,
    /// The rotation that diagonalises V_prev^T A V_prev.
    rotation: DMatrix<f64>,
    work: DMatrix<f64>,
    rhs: DVector<f64>,
}

/// Jacobi sweeps before giving up; symmetric 8 x 8 matrices converge in well under ten.
const MAX_SWEEPS: usize = 50;

impl InertiaBounds {
    pub fn new(dim: usize, [lo, hi]: [f64; 2]) -> Self {
        let zeros = || DMatrix::zeros(dim, dim);
        let (land_lo, land_hi) = (lo * (1.0 + LANDING_MARGIN), hi * (1.0 - LANDING_MARGIN));
        let land = if land_lo < land_hi {
            [land_lo, land_hi]
        } else {
            [lo, hi]
        };
        Self {
            lo,
            hi,
            land,
            l: zeros(),
            a: zeros(),
            vectors: DMatrix::identity(dim, dim),
            rotation: zeros(),
            work: zeros(),
            rhs: DVector::zeros(dim),
        }
    }

    /// For a symmetric `m` and the reference `nominal`: None when lo N < M < hi N; else writes
    /// into `delta` the symmetric correction that moves the eigenvalues outside the band just
    /// inside it (`m + delta` is the nearest matrix within the band shrunk by 1 %) and returns
    /// Some(()). Non-finite input, or a reference that
    /// is not positive definite, gets None: there is nothing sensible to project onto, and the
    /// caller's non-finite checks catch the former.
    pub fn correction(
        &mut self,
        m: &DMatrix<f64>,
        nominal: &DMatrix<f64>,
        delta: &mut DMatrix<f64>,
    ) -> Option<()> {
        if m.iter().any(|v| !v.is_finite()) {
            return None;
        }
        self.l.copy_from(nominal);
        cholesky_solve_in_place(&mut self.l, &mut self.rhs).ok()?;
        let n = m.nrows();
        // work = L^-1 M, then a = L^-1 work^T = L^-1 M L^-T, symmetrised against round-off.
        solve_lower(&self.l, m, false, &mut self.work);
        solve_lower(&self.l, &self.work, true, &mut self.a);
        symmetrise(&mut self.a);
        let (work, rhs) = (&mut self.work, &mut self.rhs);
        if definite(work, rhs, &self.a, self.lo, 1.0) && definite(work, rhs, &self.a, self.hi, -1.0)
        {
            return None;
        }
        // Warm start: a = V^T A V, diagonalised by the rotation W; then V = V W, kept
        // orthonormal against the round-off of many ticks.
        // (nalgebra's dynamic matrix products allocate packing buffers: plain loops here.)
        product(&self.vectors, true, &self.a, &mut self.work);
        product(&self.work, false, &self.vectors, &mut self.a);
        symmetrise(&mut self.a);
        jacobi_eigen(&mut self.a, &mut self.rotation);
        product(&self.vectors, false, &self.rotation, &mut self.work);
        orthonormalise_columns(&mut self.work);
        self.vectors.copy_from(&self.work);
        // work = V (clamp(lambda) - lambda) V^T, the correction of A.
        for p in 0..n {
            for q in p..n {
                let mut d = 0.0;
                for k in 0..n {
                    let lambda = self.a[(k, k)];
                    let clamped = if lambda < self.lo || lambda > self.hi {
                        lambda.clamp(self.land[0], self.land[1])
                    } else {
                        lambda
                    };
                    d += (clamped - lambda) * self.vectors[(p, k)] * self.vectors[(q, k)];
                }
                self.work[(p, q)] = d;
                self.work[(q, p)] = d;
            }
        }
        // delta = L work L^T: first a = L work, then delta = a L^T, mirrored so that it (and
        // the matrix it corrects) stays exactly symmetric.
        for i in 0..n {
            for j in 0..n {
                self.a[(i, j)] = (0..=i).map(|k| self.l[(i, k)] * self.work[(k, j)]).sum();
            }
        }
        for i in 0..n {
            for j in i..n {
                let d: f64 = (0..=j).map(|k| self.a[(i, k)] * self.l[(j, k)]).sum();
                delta[(i, j)] = d;
                delta[(j, i)] = d;
            }
        }
        Some(())
    }
}

/// out = A B, or A^T B with `transpose_a`, for square matrices of one size.
fn product(a: &DMatrix<f64>, transpose_a: bool, b: &DMatrix<f64>, out: &mut DMatrix<f64>) {
    let n = a.nrows();
    for i in 0..n {
        for j in 0..n {
            out[(i, j)] = (0..n)
                .map(|k| if transpose_a { a[(k, i)] } else { a[(i, k)] } * b[(k, j)])
                .sum();
        }
    }
}

/// Averages a matrix that is symmetric up to round-off with its transpose.
fn symmetrise(a: &mut DMatrix<f64>) {
    let n = a.nrows();
    for i in 0..n {
        for j in (i + 1)..n {
            let mean = 0.5 * (a[(i, j)] + a[(j, i)]);
            a[(i, j)] = mean;
            a[(j, i)] = mean;
        }
    }
}

/// Modified Gram-Schmidt on the columns of a nearly orthonormal matrix.
fn orthonormalise_columns(v: &mut DMatrix<f64>) {
    let n = v.ncols();
    for j in 0..n {
        for k in 0..j {
            let dot: f64 = (0..v.nrows()).map(|i| v[(i, j)] * v[(i, k)]).sum();
            for i in 0..v.nrows() {
                v[(i, j)] -= dot * v[(i, k)];
            }
        }
        let norm = (0..v.nrows())
            .map(|i| v[(i, j)] * v[(i, j)])
            .sum::<f64>()
            .sqrt();
        for i in 0..v.nrows() {
            v[(i, j)] /= norm;
        }
    }
}

/// Whether the symmetric `m - shift I` (sign +1) or `shift I - m` (sign -1) is positive
/// definite (reads the lower triangle; `work` and `rhs` are scratch).
fn definite(
    work: &mut DMatrix<f64>,
    rhs: &mut DVector<f64>,
    m: &DMatrix<f64>,
    shift: f64,
    sign: f64,
) -> bool {
    let n = m.nrows();
    for j in 0..n {
        for i in j..n {
            let identity = if i == j { shift } else { 0.0 };
            work[(i, j)] = sign * (m[(i, j)] - identity);
        }
    }
    cholesky_solve_in_place(work, rhs).is_ok()
}

/// out = L^-1 B (or L^-1 B^T when `transposed`) for the lower-triangular L held in the lower
/// triangle of `l`.
fn solve_lower(l: &DMatrix<f64>, b: &DMatrix<f64>, transposed: bool, out: &mut DMatrix<f64>) {
    let n = l.nrows();
    for col in 0..n {
        for i in 0..n {
            let mut s = if transposed { b[(col, i)] } else { b[(i, col)] };
            for k in 0..i {
                s -= l[(i, k)] * out[(k, col)];
            }
            out[(i, col)] = s / l[(i, i)];
        }
    }
}

/// Diagonalises the symmetric matrix `a` in place by cyclic Jacobi rotations: on return its
/// diagonal holds the eigenvalues and the columns of `v` the eigenvectors (a = V diag V^T).
pub fn jacobi_eigen(a: &mut DMatrix<f64>, v: &mut DMatrix<f64>) {
    let n = a.nrows();
    v.fill_with_identity();
    for _ in 0..MAX_SWEEPS {
        let mut off = 0.0;
        let mut diag = 0.0;
        for p in 0..n {
            diag += a[(p, p)] * a[(p, p)];
            for q in (p + 1)..n {
                off += a[(p, q)] * a[(p, q)];
            }
        }
        // Off-diagonal entries below 1e-12 of the diagonal's: far below what clamping needs.
        if off <= 1e-24 * diag || off == 0.0 {
            return;
        }
        for p in 0..n {
            for q in (p + 1)..n {
                let apq = a[(p, q)];
                if apq == 0.0 {
                    continue;
                }
                // The rotation angle that zeroes a_pq: t = tan(theta) is the smaller root of
                // t^2 + 2 tau t - 1 = 0.
                let tau = (a[(q, q)] - a[(p, p)]) / (2.0 * apq);
                let t = tau.signum() / (tau.abs() + (tau * tau + 1.0).sqrt());
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let (akp, akq) = (a[(k, p)], a[(k, q)]);
                    a[(k, p)] = c * akp - s * akq;
                    a[(k, q)] = s * akp + c * akq;
                }
                for k in 0..n {
                    let (apk, aqk) = (a[(p, k)], a[(q, k)]);
                    a[(p, k)] = c * apk - s * aqk;
                    a[(q, k)] = s * apk + c * aqk;
                }
                for k in 0..n {
                    let (vkp, vkq) = (v[(k, p)], v[(k, q)]);
                    v[(k, p)] = c * vkp - s * vkq;
                    v[(k, q)] = s * vkp + c * vkq;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn symmetric(n: usize, seed: u64) -> DMatrix<f64> {
        // A small deterministic generator: the test needs variety, not statistics.
        let mut state = seed;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let r = DMatrix::from_fn(n, n, |_, _| next());
        &r + r.transpose()
    }

    #[test]
    fn jacobi_reconstructs_the_matrix() {
        for (n, seed) in [(1, 1), (2, 2), (3, 3), (6, 4), (8, 5)] {
            let m = symmetric(n, seed);
            let (mut a, mut v) = (m.clone(), DMatrix::zeros(n, n));
            jacobi_eigen(&mut a, &mut v);
            let lambda = DMatrix::from_diagonal(&a.diagonal());
            let back = &v * lambda * v.transpose();
            assert!((back - &m).amax() < 1e-12, "n = {n}");
            assert!((v.transpose() * &v - DMatrix::identity(n, n)).amax() < 1e-12);
        }
    }

    #[test]
    fn correction_brings_the_matrix_between_multiples_of_the_reference() {
        let n = 6;
        let r = symmetric(n, 9);
        // A reference that is far from the identity: N = R R^T + 0.1 I.
        let nominal = &r * r.transpose() + DMatrix::identity(n, n).scale(0.1);
        let m = symmetric(n, 7);
        let mut bounds = InertiaBounds::new(n, [0.5, 1.5]);
        let mut delta = DMatrix::zeros(n, n);
        assert!(bounds.correction(&m, &nominal, &mut delta).is_some());
        let fixed = &m + &delta;
        assert_eq!(fixed, fixed.transpose());
        // Generalised eigenvalues of (fixed, nominal) = eigenvalues of L^-1 fixed L^-T.
        let l = nominal.clone().cholesky().unwrap().l();
        let l_inv = l.try_inverse().unwrap();
        let a = &l_inv * &fixed * l_inv.transpose();
        let eig = (&a + a.transpose()).scale(0.5).symmetric_eigenvalues();
        assert!(
            eig.iter().all(|&e| (0.5 - 1e-9..=1.5 + 1e-9).contains(&e)),
            "{eig}"
        );
        // Inside the bounds: nothing to do.
        assert!(bounds.correction(&nominal, &nominal, &mut delta).is_none());
        // Just outside, on either side: projected.
        for factor in [0.49, 1.51] {
            assert!(
                bounds
                    .correction(&nominal.scale(factor), &nominal, &mut delta)
                    .is_some()
            );
        }
    }
}
