//! ICP on functional maps (Ovsjanikov et al. 2012, docs/MATH.md §7.3). Conventions as in the
//! parent module.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

use super::{RefineError, Refined, check_cols, r1};
use crate::pointmap::fmap_from_pointmap;

/// Options of [`icp`].
#[derive(Debug, Clone, PartialEq)]
pub struct IcpOptions {
    /// Largest number of Procrustes steps.
    pub max_iter: usize,
    /// Stop when `max |C1_new − C1| < tol`.
    pub tol: f64,
}

impl Default for IcpOptions {
    fn default() -> Self {
        Self { max_iter: 10, tol: 1e-4 }
    }
}

/// ICP on functional maps: alternately `π_YX ← R1(C1)` and the orthogonal Procrustes step
/// `M = Ψᵀ D_Y Φ[π_YX, :] = U Σ Vᵀ`, `C1 ← U Vᵀ` (thin SVD), which minimises
/// `‖Φ[π] C1ᵀ − Ψ‖²_{D_Y}` over orthogonal C1. Stops after `max_iter` steps or when
/// `max |C1_new − C1| < tol`.
///
/// * `phi`: n_X×(≥k_X), `psi`: n_Y×(≥k_Y), `mass_y`: n_Y lumped masses, `c1_init`: k_Y×k_X.
/// * Returns the last C1 (k_Y×k_X, orthonormal columns or rows) and π_YX = R1(C1).
pub fn icp(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    mass_y: &[f64],
    c1_init: MatRef<'_, f64>,
    opts: &IcpOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<Refined, RefineError> {
    let (ky, kx) = (c1_init.nrows(), c1_init.ncols());
    check_cols("phi", phi, kx)?;
    check_cols("psi", psi, ky)?;
    let (phi, psi) = (phi.subcols(0, kx), psi.subcols(0, ky));
    let mut c1 = c1_init.to_owned();
    let mut pi = r1(phi, psi, c1.as_ref(), cancel)?;
    let mut iterations = 0;
    for _ in 0..opts.max_iter {
        let m = fmap_from_pointmap(phi, psi, mass_y, &pi);
        let svd = m.thin_svd().map_err(|_| RefineError::Svd)?;
        let mut c_new = Mat::<f64>::zeros(ky, kx);
        matmul(c_new.as_mut(), Accum::Replace, svd.U(), svd.V().transpose(), 1.0, Par::Seq);
        let mut change = 0.0f64;
        for j in 0..kx {
            for i in 0..ky {
                change = change.max((c_new[(i, j)] - c1[(i, j)]).abs());
            }
        }
        c1 = c_new;
        iterations += 1;
        pi = r1(phi, psi, c1.as_ref(), cancel)?;
        if change < opts.tol {
            break;
        }
    }
    Ok(Refined { c1, pi_yx: pi, iterations })
}
