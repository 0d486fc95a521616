//! The one factorisation the real-time path needs, done in place.
//!
//! nalgebra's `Cholesky` consumes its matrix, which would force a copy (an allocation for
//! dynamic sizes) every solve. The arm's inertia matrix is small and symmetric positive
//! definite, so a textbook in-place Cholesky is both the simplest and the allocation-free way.

use nalgebra::{DMatrix, DVector};

/// The matrix handed to [`cholesky_solve_in_place`] was not positive definite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NotPositiveDefinite {
    /// The pivot (0-based) at which the factorisation failed.
    pub pivot: usize,
}

impl std::fmt::Display for NotPositiveDefinite {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "matrix is not positive definite (pivot {})", self.pivot)
    }
}

impl std::error::Error for NotPositiveDefinite {}

/// Solves A x = b for symmetric positive definite A. On return `a`'s lower triangle holds the
/// Cholesky factor L (A = L L^T) and `b` holds x. Only the lower triangle of `a` is read.
pub fn cholesky_solve_in_place(
    a: &mut DMatrix<f64>,
    b: &mut DVector<f64>,
) -> Result<(), NotPositiveDefinite> {
    let n = a.nrows();
    for j in 0..n {
        let mut diag = a[(j, j)];
        for k in 0..j {
            diag -= a[(j, k)] * a[(j, k)];
        }
        // Rejects NaN too.
        if diag.is_nan() || diag <= 0.0 {
            return Err(NotPositiveDefinite { pivot: j });
        }
        let ljj = diag.sqrt();
        a[(j, j)] = ljj;
        for i in (j + 1)..n {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= a[(i, k)] * a[(j, k)];
            }
            a[(i, j)] = s / ljj;
        }
    }
    // Forward substitution L y = b, then back substitution L^T x = y.
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[(i, k)] * b[k];
        }
        b[i] = s / a[(i, i)];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in (i + 1)..n {
            s -= a[(k, i)] * b[k];
        }
        b[i] = s / a[(i, i)];
    }
    Ok(())
}
