//! The funnel weight `W` (paper eq. 14, docs/MATH.md §5.3) and the masks of §4.2.

use super::{FmapError, check_finite_slice, check_nonneg};
use faer::Mat;

/// Default funnel decay σ of paper eq. (14).
pub const FUNNEL_SIGMA: f64 = 0.03;

/// Funnel weight `W` of shape `rows×cols` (0-based indices):
/// `W[i,j] = exp(−σ·sqrt((i+1)² + (j+1)²)) · |i − j| / √2`.
///
/// Zero on the diagonal, symmetric (`funnel_weight(r, c, σ)ᵀ = funnel_weight(c, r, σ)`), growing
/// off the diagonal and damped at high frequencies. For C1 (k_Y×k_X) use `rows = k_Y,
/// cols = k_X`; for C2 the transpose shape. Errors if σ is negative or non-finite.
pub fn funnel_weight(rows: usize, cols: usize, sigma: f64) -> Result<Mat<f64>, FmapError> {
    check_nonneg("funnel sigma", sigma)?;
    Ok(Mat::from_fn(rows, cols, |i, j| {
        let (a, b) = ((i + 1) as f64, (j + 1) as f64);
        (-sigma * (a * a + b * b).sqrt()).exp() * (a - b).abs() / std::f64::consts::SQRT_2
    }))
}

/// Funnel mask `W∘W` (entrywise square of [`funnel_weight`]), shape `rows×cols`, for
/// [`crate::fmap::fm_regularized`].
pub fn funnel_mask(rows: usize, cols: usize, sigma: f64) -> Result<Mat<f64>, FmapError> {
    let mut w = funnel_weight(rows, cols, sigma)?;
    for j in 0..cols {
        for i in 0..rows {
            w[(i, j)] *= w[(i, j)];
        }
    }
    Ok(w)
}

/// Laplacian-commutativity mask (pyFM), shape k_Y×k_X:
/// `M[i,j] = (λY_i − λX_j)² / Σ_ij (λY_i − λX_j)²` (all zeros if the sum vanishes).
///
/// `evals_x` has length k_X, `evals_y` length k_Y. Errors on non-finite eigenvalues.
pub fn laplacian_mask(evals_x: &[f64], evals_y: &[f64]) -> Result<Mat<f64>, FmapError> {
    check_finite_slice("eigenvalues of X", evals_x)?;
    check_finite_slice("eigenvalues of Y", evals_y)?;
    let mut m = Mat::from_fn(evals_y.len(), evals_x.len(), |i, j| {
        let d = evals_y[i] - evals_x[j];
        d * d
    });
    let mut z = 0.0;
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            z += m[(i, j)];
        }
    }
    if z > 0.0 && z.is_finite() {
        for j in 0..m.ncols() {
            for i in 0..m.nrows() {
                m[(i, j)] /= z;
            }
        }
    }
    Ok(m)
}
