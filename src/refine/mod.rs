//! Refinement of a functional map: ZoomOut (Melzi et al. 2019, ALGORITHMS §7.2) and ICP on
//! functional maps (Ovsjanikov et al. 2012, §7.3).
//!
//! Conventions as in [`crate::pointmap`]: `Φ` n_X×k (source X), `Ψ` n_Y×k (target Y),
//! D-orthonormal; `C1` is k_Y×k_X (X-coefficients → Y-coefficients); the point map that goes
//! with it is `π_YX` (one X vertex per Y vertex), obtained by the standard conversion R1
//! ([`crate::pointmap::pointmap_from_c1`]). Both refinements work on C1; to refine a C2
//! (k_X×k_Y, giving π_XY) pass the bases swapped (`psi`, `phi`) and the mass of X.
//!
//! Every function polls `cancel` at least once per iteration and per nearest-neighbour query
//! block and returns [`RefineError::Cancelled`] when it says so.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

use crate::pointmap::{
    fmap_from_pointmap, nearest_rows_cancellable, nearest_rows_two_threads,
    pointmap_from_c1_cancellable,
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
    /// Two maps that must have transposed shapes do not.
    #[error(
        "C2 is {c2_rows}×{c2_cols}, but C1 is {c1_rows}×{c1_cols} (C2 must be {c1_cols}×{c1_rows})"
    )]
    MapShapes {
        /// Rows of C1.
        c1_rows: usize,
        /// Columns of C1.
        c1_cols: usize,
        /// Rows of C2.
        c2_rows: usize,
        /// Columns of C2.
        c2_cols: usize,
    },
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

/// Options of [`zoomout`] and [`zoomout_subsampled`].
#[derive(Debug, Clone, PartialEq)]
pub struct ZoomOutOptions {
    /// Final size: the output C1 is k_final×k_final (both bases need ≥ k_final columns).
    pub k_final: usize,
    /// Size increase per iteration (≥ 1).
    pub step: usize,
}

impl Default for ZoomOutOptions {
    fn default() -> Self {
        Self { k_final: 120, step: 1 }
    }
}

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

fn check_cols(which: &'static str, m: MatRef<'_, f64>, need: usize) -> Result<(), RefineError> {
    if m.ncols() < need {
        return Err(RefineError::BasisTooSmall { which, have: m.ncols(), need });
    }
    Ok(())
}

/// Sizes visited by ZoomOut after the initial one: (k_Y, k_X) grows by `step` up to k_final.
fn next_size(k: usize, step: usize, k_final: usize) -> usize {
    (k + step.max(1)).min(k_final).max(k)
}

/// ZoomOut: alternately converts C1 to π_YX (R1, with the current k-column embeddings) and
/// projects π_YX back with one more basis function, `C1 ← Ψ[:, :k]ᵀ D_Y Φ[π_YX, :k]`
/// (pyFM's mass-weighted projection), until C1 is k_final×k_final.
///
/// * `phi`: n_X×(≥k_final), `psi`: n_Y×(≥k_final), `mass_y`: n_Y lumped masses of Y,
///   `c1_init`: k_Y0×k_X0 with both ≤ k_final (rectangular allowed; each side grows by `step`).
/// * Returns C1 (k_final×k_final) and its π_YX (n_Y indices into X).
///
/// Cost per iteration: one n_Y×n_X×k nearest-neighbour search plus an n_Y×k×k product.
pub fn zoomout(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    mass_y: &[f64],
    c1_init: MatRef<'_, f64>,
    opts: &ZoomOutOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<Refined, RefineError> {
    let kf = opts.k_final.max(c1_init.nrows()).max(c1_init.ncols());
    check_cols("phi", phi, kf)?;
    check_cols("psi", psi, kf)?;
    let mut c1 = c1_init.to_owned();
    let mut iterations = 0;
    while c1.nrows() < kf || c1.ncols() < kf {
        let pi = pointmap_from_c1_cancellable(phi, psi, c1.as_ref(), cancel)
            .ok_or(RefineError::Cancelled)?;
        let ky = next_size(c1.nrows(), opts.step, kf);
        let kx = next_size(c1.ncols(), opts.step, kf);
        c1 = fmap_from_pointmap(phi.subcols(0, kx), psi.subcols(0, ky), mass_y, &pi);
        iterations += 1;
    }
    let pi_yx = pointmap_from_c1_cancellable(phi, psi, c1.as_ref(), cancel)
        .ok_or(RefineError::Cancelled)?;
    Ok(Refined { c1, pi_yx, iterations })
}

/// Gathers rows `idx` of the first `k` columns of `m`: |idx|×k.
fn gather_rows(m: MatRef<'_, f64>, idx: &[u32], k: usize) -> Mat<f64> {
    Mat::from_fn(idx.len(), k, |i, j| m[(idx[i] as usize, j)])
}

fn check_sample(which: &'static str, s: &[u32], n: usize, k: usize) -> Result<(), RefineError> {
    if s.len() < k {
        return Err(RefineError::BadSubsample {
            which,
            reason: format!("{} points, fewer than k_final = {k}", s.len()),
        });
    }
    if let Some(&v) = s.iter().find(|&&v| v as usize >= n) {
        return Err(RefineError::BadSubsample {
            which,
            reason: format!("vertex {v} out of range (mesh has {n})"),
        });
    }
    Ok(())
}

/// The checks of the subsampled ZoomOuts: both bases have the final size's columns and both
/// subsamples hold at least that many in-range vertices. Returns the final size.
fn check_sampled(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c1_init: MatRef<'_, f64>,
    sample_x: &[u32],
    sample_y: &[u32],
    opts: &ZoomOutOptions,
) -> Result<usize, RefineError> {
    let kf = opts.k_final.max(c1_init.nrows()).max(c1_init.ncols());
    check_cols("phi", phi, kf)?;
    check_cols("psi", psi, kf)?;
    check_sample("x", sample_x, phi.nrows(), kf)?;
    check_sample("y", sample_y, psi.nrows(), kf)?;
    Ok(kf)
}

/// ZoomOut on vertex subsamples (the authors' "fast" variant), with a final full-resolution
/// conversion.
///
/// Each iteration matches the sampled Y vertices `sample_y` to the sampled X vertices
/// `sample_x` (R1 restricted to the samples) and refits C1 by unweighted least squares,
/// `C1 = Ψ[S_Y, :k]⁺ Φ[π, :k]` (the rows of Ψ restricted to a sample are not D-orthonormal).
/// The returned π_YX is R1 from the final C1 over all vertices.
///
/// * `phi`: n_X×(≥k_final), `psi`: n_Y×(≥k_final), `c1_init`: k_Y0×k_X0.
/// * `sample_x` / `sample_y`: vertex indices of X / Y, each at least k_final of them (e.g.
///   [`farthest_point_sample`] with 200–2000 points; the pipeline uses 2000).
/// * Returns C1 (k_final×k_final) and π_YX (n_Y indices into X).
pub fn zoomout_subsampled(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c1_init: MatRef<'_, f64>,
    sample_x: &[u32],
    sample_y: &[u32],
    opts: &ZoomOutOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<Refined, RefineError> {
    let (c1, iterations, _) =
        zoomout_on_samples(phi, psi, c1_init, sample_x, sample_y, None, opts, cancel)?;
    let pi_yx = pointmap_from_c1_cancellable(phi, psi, c1.as_ref(), cancel)
        .ok_or(RefineError::Cancelled)?;
    Ok(Refined { c1, pi_yx, iterations })
}

/// What [`zoomout_subsampled_only`] returns: the refined map and the last map of the samples.
#[derive(Debug, Clone)]
pub struct SampleZoomOut {
    /// Refined C1, k_final×k_final (X-coefficients → Y-coefficients).
    pub c1: Mat<f64>,
    /// The sample point map of the last iteration: for each entry of `sample_y`, an index into
    /// `sample_x` (a cheap seed for full-resolution searches, e.g. by
    /// [`crate::pointmap::nearest_rows_hinted`]).
    pub sample_map: Vec<u32>,
}

/// The loop of [`zoomout_subsampled`] without the final full-resolution conversion: returns
/// the refined C1 (k_final×k_final) and the last sample map, for callers that convert C1
/// themselves.
pub fn zoomout_subsampled_only(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c1_init: MatRef<'_, f64>,
    sample_x: &[u32],
    sample_y: &[u32],
    opts: &ZoomOutOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<SampleZoomOut, RefineError> {
    let (c1, _, sample_map) =
        zoomout_on_samples(phi, psi, c1_init, sample_x, sample_y, None, opts, cancel)?;
    Ok(SampleZoomOut { c1, sample_map })
}

/// As [`zoomout_subsampled_only`], but the least-squares fit weights the Y samples by
/// `weights_y` (one non-negative weight per entry of `sample_y`, e.g. the mass of each sample's
/// Voronoi cell from [`sample_cell_masses`]): `C1 = argmin Σ_s w_s ‖C1 Φ[π(s), :k]ᵀ −
/// Ψ[s, :k]ᵀ‖²`, a quadrature of the D_Y-weighted projection that full-resolution ZoomOut
/// makes (ALGORITHMS §7.3), where the unweighted fit counts densely and sparsely sampled
/// regions alike.
///
/// # Errors
/// As [`zoomout_subsampled_only`], and [`RefineError::BadSubsample`] when `weights_y` does not
/// have one finite, non-negative entry per Y sample.
#[allow(clippy::too_many_arguments)]
pub fn zoomout_subsampled_weighted_only(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c1_init: MatRef<'_, f64>,
    sample_x: &[u32],
    sample_y: &[u32],
    weights_y: &[f64],
    opts: &ZoomOutOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<SampleZoomOut, RefineError> {
    let (c1, _, sample_map) =
        zoomout_on_samples(phi, psi, c1_init, sample_x, sample_y, Some(weights_y), opts, cancel)?;
    Ok(SampleZoomOut { c1, sample_map })
}

/// For each sample of `sample` (vertex indices into `points`), the total `mass` of the
/// vertices whose nearest sample (Euclidean, in 3D) it is: the masses of the samples'
/// Voronoi cells, summing to Σ mass. Ties go to the first sample.
pub fn sample_cell_masses(points: &[[f64; 3]], mass: &[f64], sample: &[u32]) -> Vec<f64> {
    let centres: Vec<[f64; 3]> = sample.iter().map(|&v| points[v as usize]).collect();
    let owner = crate::pointmap::nearest_3d(&centres, points);
    let mut w = vec![0.0; sample.len()];
    for (v, &o) in owner.iter().enumerate() {
        w[o as usize] += mass[v];
    }
    w
}

#[allow(clippy::too_many_arguments)]
fn zoomout_on_samples(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c1_init: MatRef<'_, f64>,
    sample_x: &[u32],
    sample_y: &[u32],
    weights_y: Option<&[f64]>,
    opts: &ZoomOutOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<(Mat<f64>, usize, Vec<u32>), RefineError> {
    let kf = check_sampled(phi, psi, c1_init, sample_x, sample_y, opts)?;
    if let Some(w) = weights_y {
        if w.len() != sample_y.len() || w.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(RefineError::BadSubsample {
                which: "y",
                reason: format!(
                    "{} weights for {} samples (each must be finite and ≥ 0)",
                    w.len(),
                    sample_y.len()
                ),
            });
        }
    }
    let phi_s = gather_rows(phi, sample_x, kf); // |S_X|×kf
    let psi_s = gather_rows(psi, sample_y, kf); // |S_Y|×kf
    // One thin QR of all kf columns serves every iteration: Householder QR works column by
    // column, so Ψ_S[:, :ky] = Q[:, :ky] R[:ky, :ky] for every ky, and the least-squares fit is
    // R[:ky, :ky]⁻¹ Q[:, :ky]ᵀ rhs.
    let sqrt_w: Option<Vec<f64>> = weights_y.map(|w| w.iter().map(|v| v.sqrt()).collect());
    let psi_fit = match &sqrt_w {
        Some(sw) => Mat::from_fn(psi_s.nrows(), kf, |i, j| sw[i] * psi_s[(i, j)]),
        None => psi_s.clone(),
    };
    let qr = psi_fit.as_ref().qr();
    let q_thin = qr.compute_thin_Q(); // |S_Y|×kf
    let r_thin = qr.thin_R(); // kf×kf, upper triangular
    let mut c1 = c1_init.to_owned();
    let mut iterations = 0;
    let mut prev: Option<Vec<u32>> = None;
    while c1.nrows() < kf || c1.ncols() < kf {
        if cancel() {
            return Err(RefineError::Cancelled);
        }
        let (ky, kx) = (c1.nrows(), c1.ncols());
        let mut emb_x = Mat::<f64>::zeros(sample_x.len(), ky);
        matmul(
            emb_x.as_mut(),
            Accum::Replace,
            phi_s.as_ref().subcols(0, kx),
            c1.transpose(),
            1.0,
            Par::Seq,
        );
        // The previous iteration's sample map is the hint of this one's exact search, which
        // runs on two threads (two halves of the queries).
        let queries = psi_s.as_ref().subcols(0, ky);
        let found = nearest_rows_two_threads(queries, emb_x.as_ref(), prev.as_deref(), cancel);
        let local = found.ok_or(RefineError::Cancelled)?;
        let ky = next_size(ky, opts.step, kf);
        let kx = next_size(kx, opts.step, kf);
        // Φ[π, :kx] on the Y samples, in sample order.
        let rhs = Mat::<f64>::from_fn(sample_y.len(), kx, |i, j| {
            let v = phi_s[(local[i] as usize, j)];
            sqrt_w.as_ref().map_or(v, |sw| sw[i] * v)
        });
        c1 = qr_solve(q_thin.as_ref(), r_thin.as_ref(), rhs.as_ref(), ky);
        prev = Some(local);
        iterations += 1;
    }
    let sample_map = match prev {
        Some(map) => map,
        None => {
            let emb_x = gather_rows(phi, sample_x, c1.ncols()) * c1.transpose();
            let queries = psi_s.as_ref().subcols(0, c1.nrows());
            nearest_rows_cancellable(queries, emb_x.as_ref(), cancel)
                .ok_or(RefineError::Cancelled)?
        }
    };
    Ok((c1, iterations, sample_map))
}

/// `R[:rows, :rows]⁻¹ Q[:, :rows]ᵀ rhs`: the least-squares solution X (rows×c) of
/// `B[:, :rows] X ≈ rhs` (rhs m×c) from the thin QR `B = Q R` (Q m×k, R k×k, rows ≤ k). Valid for
/// every column prefix, since Householder QR of a prefix of B is the prefix of its QR.
fn qr_solve(
    q_thin: MatRef<'_, f64>,
    r_thin: MatRef<'_, f64>,
    rhs: MatRef<'_, f64>,
    rows: usize,
) -> Mat<f64> {
    let mut x = Mat::<f64>::zeros(rows, rhs.ncols());
    matmul(x.as_mut(), Accum::Replace, q_thin.subcols(0, rows).transpose(), rhs, 1.0, Par::Seq);
    faer::linalg::triangular_solve::solve_upper_triangular_in_place(
        r_thin.submatrix(0, 0, rows, rows),
        x.as_mut(),
        Par::Seq,
    );
    x
}

/// Which pair of terms the point-map updates of [`zoomout_subsampled_coupled`] minimise.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CoupledForm {
    /// `π(y) = argmin_x ‖Φ_x C1ᵀ − Ψ_y‖² + ‖Φ_x C2 − Ψ_y‖²` (and the mirror for σ): both maps
    /// pull the candidate's embedding to the query's.
    Pullback,
    /// `π(y) = argmin_x ‖Φ_x C1ᵀ − Ψ_y‖² + ‖Φ_x − Ψ_y C2ᵀ‖²` (and the mirror for σ): the
    /// second term is the R1 conversion of C2 seen from the other side.
    Adjoint,
}

/// Coupled (bijective) ZoomOut on vertex subsamples: refines C1 (k_Y×k_X, X→Y) and C2
/// (k_X×k_Y, Y→X) together. Each iteration computes both sample point maps, π (S_Y → S_X) and
/// σ (S_X → S_Y), each by nearest neighbours in embeddings that stack the terms of both maps
/// (see [`CoupledForm`]), so that a point map is only cheap when it agrees with both functional
/// maps; then both maps grow by `step` and are refitted by least squares, `C1 = Ψ_S⁺ Φ_S[π]`
/// and `C2 = Φ_S⁺ Ψ_S[σ]`.
///
/// * `phi`: n_X×(≥k_final), `psi`: n_Y×(≥k_final), `c1_init`: k_Y0×k_X0, `c2_init`: k_X0×k_Y0.
/// * Returns `(C1, C2)`, both k_final×k_final, and the iteration count.
///
/// # Errors
/// As [`zoomout_subsampled_only`], and [`RefineError::MapShapes`] when C2 is not k_X0×k_Y0.
///
/// Each iteration makes two searches of doubled width: four times the work of
/// [`zoomout_subsampled_only`].
#[allow(clippy::too_many_arguments)]
pub fn zoomout_subsampled_coupled(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c1_init: MatRef<'_, f64>,
    c2_init: MatRef<'_, f64>,
    sample_x: &[u32],
    sample_y: &[u32],
    opts: &ZoomOutOptions,
    form: CoupledForm,
    cancel: &dyn Fn() -> bool,
) -> Result<(Mat<f64>, Mat<f64>, usize), RefineError> {
    let kf = check_sampled(phi, psi, c1_init, sample_x, sample_y, opts)?;
    if (c2_init.nrows(), c2_init.ncols()) != (c1_init.ncols(), c1_init.nrows()) {
        return Err(RefineError::MapShapes {
            c1_rows: c1_init.nrows(),
            c1_cols: c1_init.ncols(),
            c2_rows: c2_init.nrows(),
            c2_cols: c2_init.ncols(),
        });
    }
    let phi_s = gather_rows(phi, sample_x, kf); // |S_X|×kf
    let psi_s = gather_rows(psi, sample_y, kf); // |S_Y|×kf
    let qr_y = psi_s.as_ref().qr();
    let (q_y, r_y) = (qr_y.compute_thin_Q(), qr_y.thin_R());
    let qr_x = phi_s.as_ref().qr();
    let (q_x, r_x) = (qr_x.compute_thin_Q(), qr_x.thin_R());
    // Least-squares fit `basis[:, :rows]⁺ · target[map, :cols]` through the thin QR of `basis`.
    let fit = |q: &Mat<f64>, r: MatRef<'_, f64>, target: &Mat<f64>, map: &[u32], rows, cols| {
        let rhs = Mat::<f64>::from_fn(map.len(), cols, |i, j| target[(map[i] as usize, j)]);
        qr_solve(q.as_ref(), r, rhs.as_ref(), rows)
    };
    let mut c1 = c1_init.to_owned();
    let mut c2 = c2_init.to_owned();
    let mut iterations = 0;
    while c1.nrows() < kf || c1.ncols() < kf {
        if cancel() {
            return Err(RefineError::Cancelled);
        }
        let (ky, kx) = (c1.nrows(), c1.ncols());
        let px = phi_s.as_ref().subcols(0, kx);
        let py = psi_s.as_ref().subcols(0, ky);
        let x_c1t: Mat<f64> = px * c1.transpose(); // |S_X|×ky
        let y_c2t: Mat<f64> = py * c2.transpose(); // |S_Y|×kx
        let (pi, sigma) = match form {
            CoupledForm::Pullback => {
                let x_c2: Mat<f64> = px * c2.as_ref(); // |S_X|×ky
                let y_c1: Mat<f64> = py * c1.as_ref(); // |S_Y|×kx
                let refs_x = Mat::from_fn(px.nrows(), 2 * ky, |i, j| {
                    if j < ky { x_c1t[(i, j)] } else { x_c2[(i, j - ky)] }
                });
                let q_yy = Mat::from_fn(py.nrows(), 2 * ky, |i, j| py[(i, j % ky)]);
                let refs_y = Mat::from_fn(py.nrows(), 2 * kx, |i, j| {
                    if j < kx { y_c2t[(i, j)] } else { y_c1[(i, j - kx)] }
                });
                let q_xx = Mat::from_fn(px.nrows(), 2 * kx, |i, j| px[(i, j % kx)]);
                let pi = nearest_rows_cancellable(q_yy.as_ref(), refs_x.as_ref(), cancel);
                let sigma = nearest_rows_cancellable(q_xx.as_ref(), refs_y.as_ref(), cancel);
                (pi, sigma)
            }
            CoupledForm::Adjoint => {
                let sx = Mat::from_fn(px.nrows(), ky + kx, |i, j| {
                    if j < ky { x_c1t[(i, j)] } else { px[(i, j - ky)] }
                });
                let sy = Mat::from_fn(py.nrows(), ky + kx, |i, j| {
                    if j < ky { py[(i, j)] } else { y_c2t[(i, j - ky)] }
                });
                let pi = nearest_rows_cancellable(sy.as_ref(), sx.as_ref(), cancel);
                let sigma = nearest_rows_cancellable(sx.as_ref(), sy.as_ref(), cancel);
                (pi, sigma)
            }
        };
        let (pi, sigma) = (pi.ok_or(RefineError::Cancelled)?, sigma.ok_or(RefineError::Cancelled)?);
        let ky = next_size(ky, opts.step, kf);
        let kx = next_size(kx, opts.step, kf);
        c1 = fit(&q_y, r_y.as_ref(), &phi_s, &pi, ky, kx);
        c2 = fit(&q_x, r_x.as_ref(), &psi_s, &sigma, kx, ky);
        iterations += 1;
    }
    Ok((c1, c2, iterations))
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
    let mut pi = pointmap_from_c1_cancellable(phi, psi, c1.as_ref(), cancel)
        .ok_or(RefineError::Cancelled)?;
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
        pi = pointmap_from_c1_cancellable(phi, psi, c1.as_ref(), cancel)
            .ok_or(RefineError::Cancelled)?;
        if change < opts.tol {
            break;
        }
    }
    Ok(Refined { c1, pi_yx: pi, iterations })
}

/// Vertex adjacency of a mesh in compressed form: the neighbours of vertex `v` are
/// `nbrs[offsets[v]..offsets[v + 1]]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Adjacency {
    offsets: Vec<usize>,
    nbrs: Vec<u32>,
}

impl Adjacency {
    /// The one-ring adjacency of `n` vertices from triangle faces (indices ≥ n are ignored).
    pub fn from_faces(n: usize, faces: &[[u32; 3]]) -> Self {
        let mut e: Vec<(u32, u32)> = Vec::with_capacity(6 * faces.len());
        for f in faces {
            for (a, b) in [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])] {
                if a != b && (a as usize) < n && (b as usize) < n {
                    e.push((a, b));
                    e.push((b, a));
                }
            }
        }
        e.sort_unstable();
        e.dedup();
        let mut offsets = vec![0usize; n + 1];
        for &(a, _) in &e {
            offsets[a as usize + 1] += 1;
        }
        for v in 0..n {
            offsets[v + 1] += offsets[v];
        }
        Self { offsets, nbrs: e.into_iter().map(|(_, b)| b).collect() }
    }

    /// Number of vertices.
    pub fn n_vertices(&self) -> usize {
        self.offsets.len() - 1
    }

    /// Neighbours of `v`.
    pub fn neighbours(&self, v: usize) -> &[u32] {
        &self.nbrs[self.offsets[v]..self.offsets[v + 1]]
    }
}

/// Squared distance between `q` and column `j` of a column-major `d`×n block with column
/// stride `stride` (only the first `d` entries of each column are used).
#[inline]
fn dist2_strided(q: &[f64], refs: &[f64], stride: usize, j: usize) -> f64 {
    let r = &refs[j * stride..j * stride + q.len()];
    q.iter().zip(r).map(|(a, b)| (a - b) * (a - b)).sum()
}

/// Steepest descent of `‖q − r_v‖²` over the vertices `v` of a mesh, from `start`: moves to
/// the best one-ring neighbour while it is strictly closer (ties to the lowest index); stops at
/// a local minimum. Returns the vertex and its squared distance.
fn descend_strided(
    q: &[f64],
    refs: &[f64],
    stride: usize,
    adj: &Adjacency,
    start: u32,
) -> (u32, f64) {
    let mut cur = start as usize;
    let mut best = dist2_strided(q, refs, stride, cur);
    loop {
        let mut next = cur;
        for &v in adj.neighbours(cur) {
            let d = dist2_strided(q, refs, stride, v as usize);
            if d < best || (d == best && next != cur && (v as usize) < next) {
                best = d;
                next = v as usize;
            }
        }
        if next == cur {
            return (cur as u32, best);
        }
        cur = next;
    }
}

/// Nearest neighbours by propagation and descent (in the spirit of PatchMatch): for each
/// query vertex `i` (rows of `queries`, stride `q_stride`, on the mesh `adj_q`), the start
/// candidates are its previous match `warm[i]` and the current matches of its mesh
/// neighbours; the best one is refined by [`descend_strided`] on the reference mesh `adj_r` (rows of
/// `refs`, stride `r_stride`). One forward and one backward sweep over the queries. `d` is the
/// number of leading columns compared.
#[allow(clippy::too_many_arguments)]
fn propagate(
    queries: &[f64],
    q_stride: usize,
    adj_q: &Adjacency,
    refs: &[f64],
    r_stride: usize,
    adj_r: &Adjacency,
    d: usize,
    warm: &[u32],
) -> Vec<u32> {
    let n = warm.len();
    let mut cur: Vec<(u32, f64)> = (0..n)
        .map(|i| {
            let q = &queries[i * q_stride..i * q_stride + d];
            (warm[i], dist2_strided(q, refs, r_stride, warm[i] as usize))
        })
        .collect();
    for pass in 0..2 {
        for t in 0..n {
            let i = if pass == 0 { t } else { n - 1 - t };
            let q = &queries[i * q_stride..i * q_stride + d];
            let (mut bv, mut bd) = cur[i];
            for &nb in adj_q.neighbours(i) {
                let c = cur[nb as usize].0;
                if c != bv {
                    let dc = dist2_strided(q, refs, r_stride, c as usize);
                    if dc < bd {
                        (bv, bd) = (c, dc);
                    }
                }
            }
            cur[i] = descend_strided(q, refs, r_stride, adj_r, bv);
        }
    }
    cur.into_iter().map(|(v, _)| v).collect()
}

/// Options of [`zoomout_descent`].
#[derive(Debug, Clone, PartialEq)]
pub struct DescentZoomOutOptions {
    /// Final size and size increase per iteration.
    pub zoomout: ZoomOutOptions,
    /// Bijective update: each iteration also maps X to Y (π_XY, nearest Y vertex of every
    /// row of `Φ C1ᵀ`) and averages the two induced maps,
    /// `C1 ← ½ (Ψᵀ D_Y Φ[π_YX] + (Φᵀ D_X Ψ[π_XY])ᵀ)`.
    pub bijective: bool,
    /// Recompute the point maps by an exact search (instead of descending from the previous
    /// ones) every this many iterations; 0 = only at the start.
    pub exact_every: usize,
}

impl Default for DescentZoomOutOptions {
    fn default() -> Self {
        Self { zoomout: ZoomOutOptions { k_final: 100, step: 1 }, bijective: false, exact_every: 0 }
    }
}

/// What [`zoomout_descent`] returns.
#[derive(Debug, Clone)]
pub struct DescentRefined {
    /// Refined C1, k_final×k_final.
    pub c1: Mat<f64>,
    /// π_YX (n_Y indices into X) from the final C1, by descent from the last iteration's map.
    pub pi_yx: Vec<u32>,
    /// π_XY (n_X indices into Y) from the final C1 (`argmin_y ‖(ΦC1ᵀ)[x] − Ψ[y]‖`), by descent.
    pub pi_xy: Vec<u32>,
    /// Iterations run.
    pub iterations: usize,
}

/// Point maps of one C1 (k_Y×k_X): returns (π_YX, π_XY) (π_XY empty unless `want_xy`).
/// `psi_rows` holds the rows of Ψ (n_Y rows of `stride` ≥ k_Y values, row-major). A direction
/// with a warm start (a previous map of the right length) is found by [`descend_strided`] from it,
/// otherwise by an exact search.
#[allow(clippy::too_many_arguments)]
fn descent_maps(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    psi_rows: &[f64],
    stride: usize,
    c1: MatRef<'_, f64>,
    adj_x: &Adjacency,
    adj_y: &Adjacency,
    warm_yx: &[u32],
    warm_xy: &[u32],
    seeds: Option<(&[u32], &[u32])>,
    want_xy: bool,
    cancel: &dyn Fn() -> bool,
) -> Result<(Vec<u32>, Vec<u32>), RefineError> {
    let (ky, kx) = (c1.nrows(), c1.ncols());
    let (nx, ny) = (phi.nrows(), psi.nrows());
    if cancel() {
        return Err(RefineError::Cancelled);
    }
    // emb_t = C1 Φ[:, :kx]ᵀ: ky×n_X, column x = row x of the embedding Φ C1ᵀ.
    let mut emb_t = Mat::<f64>::zeros(ky, nx);
    matmul(emb_t.as_mut(), Accum::Replace, c1, phi.subcols(0, kx).transpose(), 1.0, Par::Seq);
    let psi_k = psi.subcols(0, ky);
    let mut emb_rows: Vec<f64> = Vec::with_capacity(ky * nx);
    for x in 0..nx {
        emb_rows.extend_from_slice(emb_t.col_as_slice(x));
    }
    let seeded;
    let (warm_yx, warm_xy) = match seeds {
        Some((sx, sy)) if warm_yx.len() != ny => {
            // Start from the exact nearest sampled vertex (cheaper than a full search by
            // n / |samples|), refined by propagation below.
            let ex = Mat::<f64>::from_fn(sx.len(), ky, |i, j| emb_t[(j, sx[i] as usize)]);
            let sy_rows = Mat::<f64>::from_fn(sy.len(), ky, |i, j| psi_k[(sy[i] as usize, j)]);
            let a = nearest_rows_cancellable(psi_k, ex.as_ref(), cancel)
                .ok_or(RefineError::Cancelled)?;
            let b = if want_xy {
                nearest_rows_cancellable(emb_t.transpose(), sy_rows.as_ref(), cancel)
                    .ok_or(RefineError::Cancelled)?
            } else {
                Vec::new()
            };
            seeded = (
                a.into_iter().map(|i| sx[i as usize]).collect::<Vec<u32>>(),
                b.into_iter().map(|i| sy[i as usize]).collect::<Vec<u32>>(),
            );
            (&seeded.0[..], &seeded.1[..])
        }
        _ => (warm_yx, warm_xy),
    };
    let pi_yx = if warm_yx.len() == ny {
        propagate(psi_rows, stride, adj_y, &emb_rows, ky, adj_x, ky, warm_yx)
    } else {
        nearest_rows_cancellable(psi_k, emb_t.transpose(), cancel).ok_or(RefineError::Cancelled)?
    };
    if cancel() {
        return Err(RefineError::Cancelled);
    }
    let pi_xy = if !want_xy {
        Vec::new()
    } else if warm_xy.len() == nx {
        propagate(&emb_rows, ky, adj_x, psi_rows, stride, adj_y, ky, warm_xy)
    } else {
        nearest_rows_cancellable(emb_t.transpose(), psi_k, cancel).ok_or(RefineError::Cancelled)?
    };
    Ok((pi_yx, pi_xy))
}

/// ZoomOut at full resolution with cheap point-map updates ("descent ZoomOut"): the first
/// point map(s) are exact nearest neighbours (R1 from `c1_init`); every later one starts from
/// the previous iteration's map and is updated by propagation (candidates from the
/// vertex's own previous match and its mesh neighbours' matches, then steepest descent on the
/// searched mesh: the spectral embedding varies slowly along the surface, and one size step
/// moves a match by a few edges). Each iteration then projects with the mass as in
/// [`zoomout`] (`C1 ← Ψᵀ D_Y Φ[π_YX]` with one more basis function), or with
/// [`DescentZoomOutOptions::bijective`] the average of that and the transpose of the map
/// induced by π_XY. The returned maps are those of the final C1, again by propagation (π_XY by
/// an exact search when it was not tracked).
///
/// Propagation finds a local minimum of the embedding distance over the mesh, not always the
/// global one; `exact_every` bounds how long an error can persist. Cost per iteration: two
/// n×k×k products (embedding, projection) per direction plus O(n · degree · steps · k) for
/// the updates, against O(n_X n_Y k) for an exact search.
///
/// * `phi`: n_X×(≥k_final), `psi`: n_Y×(≥k_final), `mass_x` / `mass_y`: lumped masses,
///   `adj_x` / `adj_y`: vertex adjacencies of X / Y, `c1_init`: k_Y0×k_X0.
#[allow(clippy::too_many_arguments)]
pub fn zoomout_descent(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    mass_x: &[f64],
    mass_y: &[f64],
    adj_x: &Adjacency,
    adj_y: &Adjacency,
    c1_init: MatRef<'_, f64>,
    opts: &DescentZoomOutOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<DescentRefined, RefineError> {
    let kf = opts.zoomout.k_final.max(c1_init.nrows()).max(c1_init.ncols());
    check_cols("phi", phi, kf)?;
    check_cols("psi", psi, kf)?;
    let (nx, ny) = (phi.nrows(), psi.nrows());
    check_adjacency(adj_x, adj_y, nx, ny)?;
    let mut psi_rows = vec![0.0f64; ny * kf];
    for c in 0..kf {
        for (y, &v) in psi.col(c).iter().enumerate() {
            psi_rows[y * kf + c] = v;
        }
    }
    let mut c1 = c1_init.to_owned();
    let (mut pi_yx, mut pi_xy) = (Vec::new(), Vec::new());
    let mut iterations = 0;
    while c1.nrows() < kf || c1.ncols() < kf {
        if opts.exact_every > 0 && iterations % opts.exact_every == 0 {
            pi_yx.clear();
            pi_xy.clear();
        }
        let (a, b) = descent_maps(
            phi,
            psi,
            &psi_rows,
            kf,
            c1.as_ref(),
            adj_x,
            adj_y,
            &pi_yx,
            &pi_xy,
            None,
            opts.bijective,
            cancel,
        )?;
        pi_yx = a;
        pi_xy = b;
        let ky = next_size(c1.nrows(), opts.zoomout.step, kf);
        let kx = next_size(c1.ncols(), opts.zoomout.step, kf);
        let (phi_k, psi_k) = (phi.subcols(0, kx), psi.subcols(0, ky));
        c1 = fmap_from_pointmap(phi_k, psi_k, mass_y, &pi_yx);
        if opts.bijective {
            let c2 = fmap_from_pointmap(psi_k, phi_k, mass_x, &pi_xy); // kx×ky
            for j in 0..kx {
                for i in 0..ky {
                    c1[(i, j)] = 0.5 * (c1[(i, j)] + c2[(j, i)]);
                }
            }
        }
        iterations += 1;
    }
    let (pi_yx, pi_xy) = descent_maps(
        phi,
        psi,
        &psi_rows,
        kf,
        c1.as_ref(),
        adj_x,
        adj_y,
        &pi_yx,
        &pi_xy,
        None,
        true,
        cancel,
    )?;
    Ok(DescentRefined { c1, pi_yx, pi_xy, iterations })
}

/// Full-resolution ZoomOut iterations at a fixed size with cheap point-map updates: exact
/// R1 point maps of `c1` in both directions (π_YX, and π_XY = nearest Y vertex of every row of
/// `Φ C1ᵀ`), then `iters` times `C1 ← Ψᵀ D_Y Φ[π_YX]` followed by the propagation update of
/// both maps (see [`zoomout_descent`]). The fixed point of these iterations is that of
/// full-resolution ZoomOut at this size, reached here for two exact searches in all.
///
/// * `phi`: n_X×(≥k_X), `psi`: n_Y×(≥k_Y), `mass_y`: lumped masses of Y, `adj_x` / `adj_y`:
///   vertex adjacencies, `c1`: k_Y×k_X.
/// * `seeds`: vertex samples `(S_X, S_Y)`; when given, the first maps are not exact searches
///   but start from the nearest sampled vertex (searches of n_Y×|S_X| and n_X×|S_Y|) and
///   are refined by propagation.
/// * Returns the last C1 and both point maps of it (`iterations = iters`).
#[allow(clippy::too_many_arguments)]
pub fn fixed_size_iterations(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    mass_y: &[f64],
    adj_x: &Adjacency,
    adj_y: &Adjacency,
    c1: MatRef<'_, f64>,
    iters: usize,
    seeds: Option<(&[u32], &[u32])>,
    cancel: &dyn Fn() -> bool,
) -> Result<DescentRefined, RefineError> {
    let (ky, kx) = (c1.nrows(), c1.ncols());
    check_cols("phi", phi, kx)?;
    check_cols("psi", psi, ky)?;
    check_adjacency(adj_x, adj_y, phi.nrows(), psi.nrows())?;
    let ny = psi.nrows();
    let mut psi_rows = vec![0.0f64; ny * ky];
    for c in 0..ky {
        for (y, &v) in psi.col(c).iter().enumerate() {
            psi_rows[y * ky + c] = v;
        }
    }
    let mut c1 = c1.to_owned();
    let (mut pi_yx, mut pi_xy) = descent_maps(
        phi,
        psi,
        &psi_rows,
        ky,
        c1.as_ref(),
        adj_x,
        adj_y,
        &[],
        &[],
        seeds,
        true,
        cancel,
    )?;
    for _ in 0..iters {
        c1 = fmap_from_pointmap(phi.subcols(0, kx), psi.subcols(0, ky), mass_y, &pi_yx);
        (pi_yx, pi_xy) = descent_maps(
            phi,
            psi,
            &psi_rows,
            ky,
            c1.as_ref(),
            adj_x,
            adj_y,
            &pi_yx,
            &pi_xy,
            None,
            true,
            cancel,
        )?;
    }
    Ok(DescentRefined { c1, pi_yx, pi_xy, iterations: iters })
}

fn check_adjacency(
    adj_x: &Adjacency,
    adj_y: &Adjacency,
    nx: usize,
    ny: usize,
) -> Result<(), RefineError> {
    for (which, adj, n) in [("x", adj_x, nx), ("y", adj_y, ny)] {
        if adj.n_vertices() != n || adj.nbrs.iter().any(|&v| v as usize >= n) {
            return Err(RefineError::BadSubsample {
                which,
                reason: format!(
                    "adjacency of {} vertices for a basis of {n} rows",
                    adj.n_vertices()
                ),
            });
        }
    }
    Ok(())
}
