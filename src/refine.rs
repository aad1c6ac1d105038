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
use faer::linalg::solvers::SolveLstsq;
use faer::{Accum, Mat, MatRef, Par};

use crate::pointmap::{fmap_from_pointmap, nearest_rows_cancellable, pointmap_from_c1_cancellable};
use crate::synthetic::SplitMix64;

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
///   [`farthest_point_sample`] with 200–1000 points).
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
    let (c1, iterations) = zoomout_on_samples(phi, psi, c1_init, sample_x, sample_y, opts, cancel)?;
    let pi_yx = pointmap_from_c1_cancellable(phi, psi, c1.as_ref(), cancel)
        .ok_or(RefineError::Cancelled)?;
    Ok(Refined { c1, pi_yx, iterations })
}

/// The loop of [`zoomout_subsampled`] without the final full-resolution conversion: returns
/// the refined C1 (k_final×k_final) only, for callers that convert it themselves.
pub fn zoomout_subsampled_only(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c1_init: MatRef<'_, f64>,
    sample_x: &[u32],
    sample_y: &[u32],
    opts: &ZoomOutOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<Mat<f64>, RefineError> {
    Ok(zoomout_on_samples(phi, psi, c1_init, sample_x, sample_y, opts, cancel)?.0)
}

fn zoomout_on_samples(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c1_init: MatRef<'_, f64>,
    sample_x: &[u32],
    sample_y: &[u32],
    opts: &ZoomOutOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<(Mat<f64>, usize), RefineError> {
    let kf = opts.k_final.max(c1_init.nrows()).max(c1_init.ncols());
    check_cols("phi", phi, kf)?;
    check_cols("psi", psi, kf)?;
    check_sample("x", sample_x, phi.nrows(), kf)?;
    check_sample("y", sample_y, psi.nrows(), kf)?;
    let phi_s = gather_rows(phi, sample_x, kf); // |S_X|×kf
    let psi_s = gather_rows(psi, sample_y, kf); // |S_Y|×kf
    let mut c1 = c1_init.to_owned();
    let mut iterations = 0;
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
        let local = nearest_rows_cancellable(psi_s.as_ref().subcols(0, ky), emb_x.as_ref(), cancel)
            .ok_or(RefineError::Cancelled)?;
        let ky = next_size(ky, opts.step, kf);
        let kx = next_size(kx, opts.step, kf);
        // Φ[π, :kx] on the Y samples, in sample order.
        let rhs = Mat::<f64>::from_fn(sample_y.len(), kx, |i, j| phi_s[(local[i] as usize, j)]);
        let qr = psi_s.as_ref().subcols(0, ky).qr();
        c1 = qr.solve_lstsq(rhs.as_ref());
        iterations += 1;
    }
    Ok((c1, iterations))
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

/// Euclidean farthest-point sampling: starts at vertex `first`, then repeatedly adds the point
/// farthest from those chosen (ties → lowest index). Returns `min(count, points.len())`
/// distinct indices into `points`, in the order chosen. O(count · |points|).
///
/// # Panics
/// If `first` is out of range while `count > 0`.
pub fn farthest_point_sample(points: &[[f64; 3]], count: usize, first: usize) -> Vec<u32> {
    let count = count.min(points.len());
    let mut out = Vec::with_capacity(count);
    if count == 0 {
        return out;
    }
    assert!(first < points.len(), "farthest_point_sample: first = {first} out of range");
    let mut dist = vec![f64::INFINITY; points.len()];
    let mut cur = first;
    for _ in 0..count {
        out.push(cur as u32);
        dist[cur] = -1.0; // chosen: never improved, never farthest while others remain
        let c = points[cur];
        let mut far = (f64::NEG_INFINITY, 0usize);
        for (i, (p, d)) in points.iter().zip(dist.iter_mut()).enumerate() {
            let e = (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2);
            if e < *d {
                *d = e;
            }
            if *d > far.0 {
                far = (*d, i);
            }
        }
        cur = far.1;
    }
    out
}

/// A uniform random subset of `min(count, n)` distinct indices in `[0, n)`, drawn with a
/// seeded SplitMix64 (partial Fisher–Yates), in draw order. Deterministic for a given seed.
pub fn random_sample(n: usize, count: usize, seed: u64) -> Vec<u32> {
    let count = count.min(n);
    let mut idx: Vec<u32> = (0..n as u32).collect();
    let mut rng = SplitMix64::new(seed);
    for i in 0..count {
        let j = i + (rng.next_u64() % (n - i) as u64) as usize;
        idx.swap(i, j);
    }
    idx.truncate(count);
    idx
}
