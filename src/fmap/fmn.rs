//! FMN for two shapes (paper eq. 11, docs/MATH.md §6): nuclear-norm coupling by ADMM with
//! singular value thresholding.
//!
//! ```text
//! Z(C1, C2) = [[ I_{k_X}, C2 ],
//!              [ C1,      I_{k_Y} ]]          ((k_X+k_Y)², block rows: X then Y)
//! min  λ‖Z‖_*  +  ‖C1 A − B‖_F²  +  ‖A − C2 B‖_F²
//! ```
//! `A` k_X×q, `B` k_Y×q, `C1` k_Y×k_X (`C1 A ≈ B`), `C2` k_X×k_Y (`C2 B ≈ A`). Split `Y = Z(C)`,
//! unscaled multiplier Λ, penalty ρ with residual balancing. Data norm: squared Frobenius
//! (closed-form updates); the IRLS/L2,1 option of §6 is not implemented.

use super::fm::fm_least_squares;
use super::{FmapError, check_descriptors, check_nonneg, fro};
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par, Side};

/// Parameters of [`fmn`] (defaults of §6, marked there as choices).
#[derive(Debug, Clone, PartialEq)]
pub struct FmnOptions {
    /// Nuclear-norm weight λ (default 1). Large λ pulls Z towards the PSD set (C2 = C1ᵀ,
    /// ‖C1‖₂ ≤ 1), which contains C = 0; balance it against the data term.
    pub lambda: f64,
    /// Initial ADMM penalty ρ0 (default 1).
    pub rho0: f64,
    /// Absolute tolerance ε_abs (default 1e−6), scaled by the size `k_X + k_Y`.
    pub eps_abs: f64,
    /// Relative tolerance ε_rel (default 1e−4).
    pub eps_rel: f64,
    /// Maximum ADMM iterations (default 500).
    pub max_iter: usize,
    /// Residual balancing (ρ doubled if r > 10 s, halved if s > 10 r; default true).
    pub residual_balancing: bool,
}

impl Default for FmnOptions {
    fn default() -> Self {
        Self {
            lambda: 1.0,
            rho0: 1.0,
            eps_abs: 1e-6,
            eps_rel: 1e-4,
            max_iter: 500,
            residual_balancing: true,
        }
    }
}

/// Result of [`fmn`].
#[derive(Debug, Clone)]
pub struct FmnResult {
    /// C1, k_Y×k_X (X → Y).
    pub c1: Mat<f64>,
    /// C2, k_X×k_Y (Y → X).
    pub c2: Mat<f64>,
    /// ADMM iterations performed.
    pub iterations: usize,
    /// Whether the primal/dual stopping test was met.
    pub converged: bool,
    /// Final primal residual `‖Z − Y‖_F`.
    pub primal_residual: f64,
    /// Final dual residual `ρ‖Y − Y_old‖_F`.
    pub dual_residual: f64,
    /// Final penalty ρ.
    pub rho: f64,
    /// Objective `λ‖Z(C)‖_* + ‖C1A − B‖² + ‖A − C2B‖²` at the returned maps.
    pub objective: f64,
    /// `‖C2 C1 − I‖_F` at the returned maps.
    pub coupling_residual: f64,
}

fn sym_eig(m: &Mat<f64>) -> Result<(Mat<f64>, Vec<f64>), FmapError> {
    let e = m.self_adjoint_eigen(Side::Lower).map_err(|e| {
        FmapError::Decomposition(format!("eigendecomposition: {}", crate::util::solver_failure(&e)))
    })?;
    let s = e.S().column_vector();
    Ok((e.U().to_owned(), (0..s.nrows()).map(|i| s[i].max(0.0)).collect()))
}

/// Nuclear norm via singular values.
fn nuclear(z: &Mat<f64>) -> Result<f64, FmapError> {
    let s = z.singular_values().map_err(|e| {
        FmapError::Decomposition(format!("SVD: {}", crate::util::solver_failure(&e)))
    })?;
    Ok(s.iter().sum())
}

/// FMN (§6) by ADMM, started from FM-LS (`C1 = BA⁺`, `C2 = AB⁺`). `A` k_X×q, `B` k_Y×q.
///
/// Each iteration: `C1 ← (2BAᵀ + ρ M_YX)(2AAᵀ + ρI)⁻¹`, `C2 ← (2ABᵀ + ρ M_XY)(2BBᵀ + ρI)⁻¹`
/// (via precomputed eigendecompositions) with `M = Y − Λ/ρ`; `Y ← SVT_{λ/ρ}(Z + Λ/ρ)`;
/// `Λ ← Λ + ρ(Z − Y)`. Stops when `r ≤ n·ε_abs + ε_rel·max(‖Z‖,‖Y‖)` and
/// `s ≤ n·ε_abs + ε_rel·‖Λ‖` (n = k_X + k_Y). One dense SVD of size n per iteration.
pub fn fmn(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    opts: &FmnOptions,
) -> Result<FmnResult, FmapError> {
    let (kx, ky, _q) = check_descriptors(a, b)?;
    check_nonneg("lambda", opts.lambda)?;
    check_nonneg("eps_abs", opts.eps_abs)?;
    check_nonneg("eps_rel", opts.eps_rel)?;
    if !(opts.rho0 > 0.0) || !opts.rho0.is_finite() {
        return Err(FmapError::InvalidParameter { what: "rho0", value: opts.rho0 });
    }
    let n = kx + ky;
    let mut c1 = fm_least_squares(a, b)?;
    let mut c2 = fm_least_squares(b, a)?;
    let aat: Mat<f64> = a * a.transpose();
    let bbt: Mat<f64> = b * b.transpose();
    let bat: Mat<f64> = b * a.transpose(); // k_Y×k_X
    let abt: Mat<f64> = a * b.transpose(); // k_X×k_Y
    let (ua, sa) = sym_eig(&aat)?;
    let (ub, sb) = sym_eig(&bbt)?;
    let build_z = |c1: &Mat<f64>, c2: &Mat<f64>| {
        Mat::from_fn(n, n, |i, j| match (i < kx, j < kx) {
            (true, true) => f64::from(i == j),
            (false, false) => f64::from(i == j),
            (true, false) => c2[(i, j - kx)],
            (false, true) => c1[(i - kx, j)],
        })
    };
    let mut z = build_z(&c1, &c2);
    let mut y = z.clone();
    let mut y_old = Mat::<f64>::zeros(n, n);
    let mut lam = Mat::<f64>::zeros(n, n);
    let mut rho = opts.rho0;
    let (mut r, mut s) = (f64::INFINITY, f64::INFINITY);
    let mut converged = false;
    let mut it = 0;
    let mut rhs1 = Mat::<f64>::zeros(ky, kx);
    let mut rhs2 = Mat::<f64>::zeros(kx, ky);
    let mut t1 = Mat::<f64>::zeros(ky, kx);
    let mut t2 = Mat::<f64>::zeros(kx, ky);
    let mut tmp = Mat::<f64>::zeros(n, n);
    while it < opts.max_iter {
        it += 1;
        // C1 update: rhs = 2BAᵀ + ρ(Y − Λ/ρ)[Y, X] = 2BAᵀ + ρY_YX − Λ_YX.
        for j in 0..kx {
            for i in 0..ky {
                rhs1[(i, j)] = 2.0 * bat[(i, j)] + rho * y[(kx + i, j)] - lam[(kx + i, j)];
            }
        }
        matmul(t1.as_mut(), Accum::Replace, rhs1.as_ref(), ua.as_ref(), 1.0, Par::Seq);
        for j in 0..kx {
            let d = 1.0 / (2.0 * sa[j] + rho);
            for i in 0..ky {
                t1[(i, j)] *= d;
            }
        }
        matmul(c1.as_mut(), Accum::Replace, t1.as_ref(), ua.transpose(), 1.0, Par::Seq);
        for j in 0..ky {
            for i in 0..kx {
                rhs2[(i, j)] = 2.0 * abt[(i, j)] + rho * y[(i, kx + j)] - lam[(i, kx + j)];
            }
        }
        matmul(t2.as_mut(), Accum::Replace, rhs2.as_ref(), ub.as_ref(), 1.0, Par::Seq);
        for j in 0..ky {
            let d = 1.0 / (2.0 * sb[j] + rho);
            for i in 0..kx {
                t2[(i, j)] *= d;
            }
        }
        matmul(c2.as_mut(), Accum::Replace, t2.as_ref(), ub.transpose(), 1.0, Par::Seq);
        z = build_z(&c1, &c2);
        // Y ← SVT_{λ/ρ}(Z + Λ/ρ).
        std::mem::swap(&mut y, &mut y_old);
        for j in 0..n {
            for i in 0..n {
                tmp[(i, j)] = z[(i, j)] + lam[(i, j)] / rho;
            }
        }
        let svd = tmp.svd().map_err(|e| {
            FmapError::Decomposition(format!("SVD in SVT: {}", crate::util::solver_failure(&e)))
        })?;
        let (u, sv, v) = (svd.U(), svd.S().column_vector(), svd.V());
        let tau = opts.lambda / rho;
        let mut us = u.to_owned();
        for j in 0..n {
            let sj = (sv[j] - tau).max(0.0);
            for i in 0..n {
                us[(i, j)] *= sj;
            }
        }
        matmul(y.as_mut(), Accum::Replace, us.as_ref(), v.transpose(), 1.0, Par::Seq);
        // Λ update and residuals.
        let (mut rr, mut ss) = (0.0, 0.0);
        for j in 0..n {
            for i in 0..n {
                let d = z[(i, j)] - y[(i, j)];
                lam[(i, j)] += rho * d;
                rr += d * d;
                let e = y[(i, j)] - y_old[(i, j)];
                ss += e * e;
            }
        }
        r = rr.sqrt();
        s = rho * ss.sqrt();
        if !r.is_finite() || !s.is_finite() {
            return Err(FmapError::Decomposition("ADMM diverged (non-finite residuals)".into()));
        }
        let tol_p = n as f64 * opts.eps_abs + opts.eps_rel * fro(z.as_ref()).max(fro(y.as_ref()));
        let tol_d = n as f64 * opts.eps_abs + opts.eps_rel * fro(lam.as_ref());
        if r <= tol_p && s <= tol_d {
            converged = true;
            break;
        }
        if opts.residual_balancing {
            if r > 10.0 * s {
                rho *= 2.0;
            } else if s > 10.0 * r {
                rho /= 2.0;
            }
        }
    }
    let r1: Mat<f64> = &c1 * a - b;
    let r2: Mat<f64> = a - &c2 * b;
    let objective =
        opts.lambda * nuclear(&z)? + fro(r1.as_ref()).powi(2) + fro(r2.as_ref()).powi(2);
    Ok(FmnResult {
        coupling_residual: super::coupling_residual(c1.as_ref(), c2.as_ref()),
        c1,
        c2,
        iterations: it,
        converged,
        primal_residual: r,
        dual_residual: s,
        rho,
        objective,
    })
}
