//! Refinement of a functional map: ZoomOut (Melzi et al. 2019, docs/MATH.md §7.2; in `zoomout.rs`,
//! at full resolution and on vertex subsamples) and ICP on functional maps (Ovsjanikov et al.
//! 2012, §7.3; in `icp.rs`).
//!
//! Conventions as in [`crate::pointmap`]: `Φ` n_X×k (source X), `Ψ` n_Y×k (target Y),
//! D-orthonormal; `C1` is k_Y×k_X (X-coefficients → Y-coefficients); the point map that goes
//! with it is `π_YX` (one X vertex per Y vertex), obtained by the standard conversion R1
//! ([`crate::pointmap::pointmap_from_c1`]). Both refinements work on C1; to refine a C2
//! (k_X×k_Y, giving π_XY) pass the bases swapped (`psi`, `phi`) and the mass of X.
//!
//! Every function polls `cancel` at least once per iteration and per nearest-neighbour query
//! block and returns [`RefineError::Cancelled`] when it says so.

mod bijective;
mod icp;
mod zoomout;

use faer::{Mat, MatRef};

use crate::pointmap::pointmap_from_c1;

pub use bijective::{BijectiveOptions, SampleBijective, bijective_zoomout_subsampled};
pub(crate) use bijective::{bijective_fit, stacked};
pub use icp::{IcpOptions, icp};
pub(crate) use zoomout::qr_solve;
pub use zoomout::{
    SampleZoomOut, SampledZoomOut, ZoomOutOptions, active_samples, zoomout, zoomout_subsampled,
};

/// Errors of the refinements.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RefineError {
    /// The caller's cancel flag was raised.
    #[error("cancelled")]
    Cancelled,
    /// A basis has fewer columns than the requested map size.
    #[error("{which} has {have} columns, {need} are needed")]
    BasisTooSmall {
        /// "phi" or "psi".
        which: &'static str,
        /// Columns available.
        have: usize,
        /// Columns needed.
        need: usize,
    },
    /// A subsample has fewer points than the map size (the least-squares fit is underdetermined),
    /// or holds an out-of-range vertex.
    #[error("invalid subsample of {which}: {reason}")]
    BadSubsample {
        /// "x" or "y".
        which: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A least-squares system of the bijective refinement is singular (a point map that hits
    /// too few distinct rows).
    #[error("a bijective least-squares system is singular")]
    Singular,
    /// The SVD of the Procrustes step did not converge.
    #[error("svd failed in the Procrustes step")]
    Svd,
}

/// A refined map and its point map.
#[derive(Debug, Clone)]
pub struct Refined {
    /// Refined C1, k_Y×k_X (X-coefficients → Y-coefficients).
    pub c1: Mat<f64>,
    /// π_YX by R1 from `c1` at full resolution: n_Y indices into X.
    pub pi_yx: Vec<u32>,
    /// Iterations run (ZoomOut: size increases; ICP: Procrustes steps).
    pub iterations: usize,
}

/// [`RefineError::BasisTooSmall`] unless `m` has at least `need` columns.
fn check_cols(which: &'static str, m: MatRef<'_, f64>, need: usize) -> Result<(), RefineError> {
    if m.ncols() < need {
        return Err(RefineError::BasisTooSmall { which, have: m.ncols(), need });
    }
    Ok(())
}

/// π_YX = R1(C1) (n_Y indices into X) from `phi` (n_X×k_X), `psi` (n_Y×k_Y) and `c1`
/// (k_Y×k_X), polling `cancel`; [`RefineError::Cancelled`] when it says so.
fn r1(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c1: MatRef<'_, f64>,
    cancel: &dyn Fn() -> bool,
) -> Result<Vec<u32>, RefineError> {
    pointmap_from_c1(phi, psi, c1, Some(cancel)).ok_or(RefineError::Cancelled)
}
