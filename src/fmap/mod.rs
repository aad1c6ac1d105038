//! Spectral functional maps: baselines (FM), Coupled Functional Maps (CFM) and FMN.
//!
//! Conventions (docs/MATH.md §0): coefficient vectors are **columns**. Descriptor
//! coefficients are `A` (k_X×q, on the source X) and `B` (k_Y×q, on the target Y), one column per
//! descriptor. `C1` is k_Y×k_X and maps X-coefficients to Y (`C1 A ≈ B`); `C2` is k_X×k_Y and maps
//! Y-coefficients to X (`C2 B ≈ A`). Coupling means `C2 C1 = I_{k_X}`.
//!
//! * [`fm`]: least squares, row-decoupled regularised closed form, pyFM-style energy (L-BFGS).
//! * [`funnel`]: the funnel weight `W` of paper eq. (14) and the standard masks.
//! * [`coupled`]: Coupled Functional Maps (paper eq. 10), nonlinear CG with strong-Wolfe search.
//! * [`fmn`](mod@fmn): FMN for two shapes (paper eq. 11), ADMM with singular value thresholding.
//! * [`optim`]: the shared smooth optimisers (NCG, L-BFGS) and strong-Wolfe line search.
//!
//! No function here panics on bad input shapes or non-finite values: they return
//! [`FmapError`].

pub mod coupled;
pub mod fm;
pub mod fmn;
pub mod funnel;
pub mod optim;

pub use coupled::{
    CfmInit, CfmOptimizer, CfmOptions, CfmResult, DataNorm, L21Groups, cfm, cfm_energy, cfm_exact,
    cfm_exact_energy, cfm_initial_maps,
};
pub use fm::{
    PyFmOptions, PyFmProblem, PyFmResult, fm_least_squares, fm_pyfm, fm_regularized, pyfm_energy,
};
pub use fmn::{FmnOptions, FmnResult, fmn};
pub use funnel::{funnel_mask, funnel_weight, laplacian_mask};
pub use optim::{OptimOptions, OptimReport, StopReason};

use faer::{Mat, MatRef};

/// Errors of the functional-map solvers.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FmapError {
    /// An input has the wrong shape. Shapes are `(rows, cols)`; vectors are `(len, 1)`.
    #[error("shape mismatch for {what}: expected {}×{}, got {}×{}", expected.0, expected.1, got.0, got.1)]
    ShapeMismatch {
        /// Which input.
        what: &'static str,
        /// Expected `(rows, cols)`.
        expected: (usize, usize),
        /// Actual `(rows, cols)`.
        got: (usize, usize),
    },
    /// An input contains NaN or ±∞ at `(row, col)`.
    #[error("non-finite value in {what} at ({row}, {col})")]
    NonFinite {
        /// Which input.
        what: &'static str,
        /// Row index (0-based).
        row: usize,
        /// Column index (0-based; 0 for vectors).
        col: usize,
    },
    /// There are no descriptors (q = 0).
    #[error("no descriptors (q = 0)")]
    EmptyDescriptors,
    /// A basis is empty (k = 0).
    #[error("empty basis ({what} has k = 0)")]
    EmptyBasis {
        /// Which basis ("X" or "Y").
        what: &'static str,
    },
    /// A parameter is out of its admissible range.
    #[error("invalid parameter {what} = {value}")]
    InvalidParameter {
        /// Parameter name.
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// A dense factorisation (SVD, eigen, Cholesky) failed.
    #[error("dense decomposition failed: {0}")]
    Decomposition(String),
}

/// Returns an error for the first non-finite entry of `m`.
pub(crate) fn check_finite(what: &'static str, m: MatRef<'_, f64>) -> Result<(), FmapError> {
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            if !m[(i, j)].is_finite() {
                return Err(FmapError::NonFinite { what, row: i, col: j });
            }
        }
    }
    Ok(())
}

/// Returns an error for the first non-finite entry of `v`.
pub(crate) fn check_finite_slice(what: &'static str, v: &[f64]) -> Result<(), FmapError> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(FmapError::NonFinite { what, row: i, col: 0 }),
        None => Ok(()),
    }
}

/// Checks a vector length (reported as shape `(len, 1)`).
pub(crate) fn check_len(what: &'static str, len: usize, expected: usize) -> Result<(), FmapError> {
    if len != expected {
        return Err(FmapError::ShapeMismatch { what, expected: (expected, 1), got: (len, 1) });
    }
    Ok(())
}

/// Checks that `m` has shape `expected`.
pub(crate) fn check_shape(
    what: &'static str,
    m: MatRef<'_, f64>,
    expected: (usize, usize),
) -> Result<(), FmapError> {
    let got = (m.nrows(), m.ncols());
    if got != expected {
        return Err(FmapError::ShapeMismatch { what, expected, got });
    }
    Ok(())
}

/// Validates a descriptor pair `A` (k_X×q), `B` (k_Y×q): equal column counts, q > 0, k > 0,
/// finite. Returns `(k_X, k_Y, q)`.
pub(crate) fn check_descriptors(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
) -> Result<(usize, usize, usize), FmapError> {
    let (kx, q) = (a.nrows(), a.ncols());
    let ky = b.nrows();
    if kx == 0 {
        return Err(FmapError::EmptyBasis { what: "X" });
    }
    if ky == 0 {
        return Err(FmapError::EmptyBasis { what: "Y" });
    }
    if q == 0 {
        return Err(FmapError::EmptyDescriptors);
    }
    check_shape("B (k_Y×q)", b, (ky, q))?;
    check_finite("A", a)?;
    check_finite("B", b)?;
    Ok((kx, ky, q))
}

/// Checks that a scalar parameter is finite and `>= 0`.
pub(crate) fn check_nonneg(what: &'static str, value: f64) -> Result<(), FmapError> {
    if !(value >= 0.0) || !value.is_finite() {
        return Err(FmapError::InvalidParameter { what, value });
    }
    Ok(())
}

/// Frobenius norm of a dense matrix.
pub(crate) fn fro(m: MatRef<'_, f64>) -> f64 {
    let mut s = 0.0;
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            s += m[(i, j)] * m[(i, j)];
        }
    }
    s.sqrt()
}

/// `‖C2 C1 − I_{k_X}‖_F` for C1 (k_Y×k_X), C2 (k_X×k_Y); NaN if the shapes are not transposes.
pub fn coupling_residual(c1: MatRef<'_, f64>, c2: MatRef<'_, f64>) -> f64 {
    if c2.ncols() != c1.nrows() || c2.nrows() != c1.ncols() {
        return f64::NAN;
    }
    let mut d: Mat<f64> = c2 * c1;
    for i in 0..d.nrows() {
        d[(i, i)] -= 1.0;
    }
    fro(d.as_ref())
}
