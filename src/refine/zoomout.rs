//! ZoomOut (Melzi et al. 2019, docs/MATH.md §7.2): at full resolution ([`zoomout`]) and on
//! vertex subsamples ([`zoomout_subsampled`]). Conventions as in
//! the parent module.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

use super::{RefineError, Refined, check_cols, r1};
use crate::pointmap::{fmap_from_pointmap, nearest_rows, nearest_rows_two_threads};

/// Options of [`zoomout`] and [`zoomout_subsampled`].
#[derive(Debug, Clone, PartialEq)]
pub struct ZoomOutOptions {
    /// Final size: the output C1 is k_final×k_final (both bases need ≥ k_final columns).
    pub k_final: usize,
    /// Size increase per iteration (≥ 1).
    pub step: usize,
    /// [`zoomout_subsampled`] only: the iterations use a leading part of the samples that grows
    /// with the size ([`active_samples`]), all of them in the last eighth of the sizes;
    /// `false`: every iteration uses every sample. Ignored by [`zoomout`].
    pub grow: bool,
}

impl Default for ZoomOutOptions {
    fn default() -> Self {
        Self { k_final: 120, step: 1, grow: false }
    }
}

/// Parts of the samples (eighths) between which [`active_samples`] steps.
const GROWTH_PARTS: usize = 8;

/// How many of `total` samples an iteration of [`zoomout_subsampled`] with
/// [`ZoomOutOptions::grow`] uses when it fits a map of size `k_next` out of `k_final`: the
/// samples' share of the final size, `total · k_next / k_final`, rounded up to whole eighths
/// of `total`, so every sample from the last eighth of the sizes on. Farthest-point samples
/// are taken in order, so a leading part is itself an evenly spread sample. At least
/// `k_next` (the fit needs as many rows as columns).
pub fn active_samples(total: usize, k_next: usize, k_final: usize) -> usize {
    let eighths = (GROWTH_PARTS * k_next).div_ceil(k_final.max(1)).clamp(1, GROWTH_PARTS);
    (total * eighths).div_ceil(GROWTH_PARTS).max(k_next).min(total)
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
    let kf = final_size(phi, psi, c1_init, opts)?;
    let mut c1 = c1_init.to_owned();
    let mut iterations = 0;
    while c1.nrows() < kf || c1.ncols() < kf {
        let pi = r1(phi, psi, c1.as_ref(), cancel)?;
        let ky = next_size(c1.nrows(), opts.step, kf);
        let kx = next_size(c1.ncols(), opts.step, kf);
        c1 = fmap_from_pointmap(phi.subcols(0, kx), psi.subcols(0, ky), mass_y, &pi);
        iterations += 1;
    }
    let pi_yx = r1(phi, psi, c1.as_ref(), cancel)?;
    Ok(Refined { c1, pi_yx, iterations })
}

/// The final size, `k_final` or the larger side of `c1_init`; both bases must have that many
/// columns.
fn final_size(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c1_init: MatRef<'_, f64>,
    opts: &ZoomOutOptions,
) -> Result<usize, RefineError> {
    let kf = opts.k_final.max(c1_init.nrows()).max(c1_init.ncols());
    check_cols("phi", phi, kf)?;
    check_cols("psi", psi, kf)?;
    Ok(kf)
}

/// Gathers rows `idx` of the first `k` columns of `m`: |idx|×k.
pub(super) fn gather_rows(m: MatRef<'_, f64>, idx: &[u32], k: usize) -> Mat<f64> {
    Mat::from_fn(idx.len(), k, |i, j| m[(idx[i] as usize, j)])
}

/// [`RefineError::BadSubsample`] unless the subsample `s` of a mesh of `n` vertices holds at
/// least `k` vertices, all in range.
pub(super) fn check_sample(
    which: &'static str,
    s: &[u32],
    n: usize,
    k: usize,
) -> Result<(), RefineError> {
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

/// What [`zoomout_subsampled`] returns: the refined map and the last map of the samples.
#[derive(Debug, Clone)]
pub struct SampleZoomOut {
    /// Refined C1, k_final×k_final (X-coefficients → Y-coefficients).
    pub c1: Mat<f64>,
    /// The sample point map of the last iteration: for each entry of `sample_y`, an index into
    /// `sample_x` (a cheap seed for full-resolution searches, e.g. by
    /// [`crate::pointmap::nearest_rows_hinted`]).
    pub sample_map: Vec<u32>,
    /// Iterations run (size increases).
    pub iterations: usize,
}

/// ZoomOut on vertex subsamples (the authors' "fast" variant).
///
/// Each iteration matches the sampled Y vertices `sample_y` to the sampled X vertices
/// `sample_x` (R1 restricted to the samples) and refits C1 by unweighted least squares,
/// `C1 = Ψ[S_Y, :k]⁺ Φ[π, :k]` (the rows of Ψ restricted to a sample are not D-orthonormal).
/// The caller converts the final C1 at full resolution, e.g. by
/// [`crate::pointmap::pointmap_from_c1`], or seeds a hinted search with the last sample map.
///
/// * `phi`: n_X×(≥k_final), `psi`: n_Y×(≥k_final), `c1_init`: k_Y0×k_X0.
/// * `sample_x` / `sample_y`: vertex indices of X / Y, each at least k_final of them (e.g.
///   [`crate::geometry::sampling::euclidean_farthest_points`] with 200–2000 points; the
///   pipeline uses 2000).
/// * Returns C1 (k_final×k_final), the last sample map and the iteration count.
///
/// The same as [`SampledZoomOut::new`] then [`SampledZoomOut::finish`]; [`SampledZoomOut`]
/// can also stop at an intermediate size and go on later.
pub fn zoomout_subsampled(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c1_init: MatRef<'_, f64>,
    sample_x: &[u32],
    sample_y: &[u32],
    opts: &ZoomOutOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<SampleZoomOut, RefineError> {
    SampledZoomOut::new(phi, psi, c1_init, sample_x, sample_y, opts)?.finish(cancel)
}

/// A [`zoomout_subsampled`] run that can pause: [`SampledZoomOut::run_to`] an intermediate
/// size, look at the map there ([`SampledZoomOut::c1`], [`SampledZoomOut::sample_map`]), then
/// go on to the final size ([`SampledZoomOut::finish`]). Pausing changes nothing: the
/// iterations, and so the result, are those of one uninterrupted run bit for bit. Owns copies
/// of the sampled rows of both bases (|S_X|×k_final and |S_Y|×k_final).
#[derive(Debug, Clone)]
pub struct SampledZoomOut {
    opts: ZoomOutOptions,
    kf: usize,
    phi_s: Mat<f64>,
    psi_s: Mat<f64>,
    /// Rows of the thin QR below (0: none yet).
    qr_rows: usize,
    q_thin: Mat<f64>,
    r_thin: Mat<f64>,
    c1: Mat<f64>,
    iterations: usize,
    prev: Option<Vec<u32>>,
}

impl SampledZoomOut {
    /// A run from `c1_init` (k_Y0×k_X0) to `opts.k_final` on the samples, not started; the
    /// arguments and their errors as in [`zoomout_subsampled`].
    pub fn new(
        phi: MatRef<'_, f64>,
        psi: MatRef<'_, f64>,
        c1_init: MatRef<'_, f64>,
        sample_x: &[u32],
        sample_y: &[u32],
        opts: &ZoomOutOptions,
    ) -> Result<Self, RefineError> {
        let kf = final_size(phi, psi, c1_init, opts)?;
        check_sample("x", sample_x, phi.nrows(), kf)?;
        check_sample("y", sample_y, psi.nrows(), kf)?;
        Ok(Self {
            opts: opts.clone(),
            kf,
            phi_s: gather_rows(phi, sample_x, kf), // |S_X|×kf
            psi_s: gather_rows(psi, sample_y, kf), // |S_Y|×kf
            qr_rows: 0,
            q_thin: Mat::zeros(0, 0),
            r_thin: Mat::zeros(0, 0),
            c1: c1_init.to_owned(),
            iterations: 0,
            prev: None,
        })
    }

    /// The current C1 (k_Y×k_X: `c1_init`'s shape before the first iteration, k_final×k_final
    /// at the end).
    pub fn c1(&self) -> MatRef<'_, f64> {
        self.c1.as_ref()
    }

    /// The sample point map of the last iteration run (for each entry of `sample_y`, an index
    /// into `sample_x`), `None` before the first.
    pub fn sample_map(&self) -> Option<&[u32]> {
        self.prev.as_deref()
    }

    /// Iterations run so far.
    pub fn iterations(&self) -> usize {
        self.iterations
    }

    /// Runs iterations until both sides of C1 are at least `min(k, k_final)` (none if they
    /// already are).
    pub fn run_to(&mut self, k: usize, cancel: &dyn Fn() -> bool) -> Result<(), RefineError> {
        let k = k.min(self.kf);
        while self.c1.nrows() < k || self.c1.ncols() < k {
            self.step(cancel)?;
        }
        Ok(())
    }

    /// The sample map of the current C1's size: that of the last iteration, or before the
    /// first one the map R1 of the initial C1 on the samples (one search).
    pub fn current_sample_map(&self, cancel: &dyn Fn() -> bool) -> Result<Vec<u32>, RefineError> {
        if let Some(map) = &self.prev {
            return Ok(map.clone());
        }
        let emb_x = self.phi_s.as_ref().subcols(0, self.c1.ncols()) * self.c1.transpose();
        let queries = self.psi_s.as_ref().subcols(0, self.c1.nrows());
        nearest_rows(queries, emb_x.as_ref(), Some(cancel)).ok_or(RefineError::Cancelled)
    }

    /// Runs to k_final and returns the result of [`zoomout_subsampled`].
    pub fn finish(mut self, cancel: &dyn Fn() -> bool) -> Result<SampleZoomOut, RefineError> {
        self.run_to(self.kf, cancel)?;
        let sample_map = match self.prev.take() {
            Some(map) => map,
            None => self.current_sample_map(cancel)?,
        };
        Ok(SampleZoomOut { c1: self.c1, sample_map, iterations: self.iterations })
    }

    /// One iteration: the sample map of the current C1, then C1 one size larger.
    fn step(&mut self, cancel: &dyn Fn() -> bool) -> Result<(), RefineError> {
        if cancel() {
            return Err(RefineError::Cancelled);
        }
        let (opts, kf) = (&self.opts, self.kf);
        let (ky, kx) = (self.c1.nrows(), self.c1.ncols());
        let (ky_next, kx_next) = (next_size(ky, opts.step, kf), next_size(kx, opts.step, kf));
        let (ax, ay) = if opts.grow {
            let k_next = ky_next.max(kx_next);
            (
                active_samples(self.phi_s.nrows(), k_next, kf),
                active_samples(self.psi_s.nrows(), k_next, kf),
            )
        } else {
            (self.phi_s.nrows(), self.psi_s.nrows())
        };
        let mut emb_x = Mat::<f64>::zeros(ax, ky);
        matmul(
            emb_x.as_mut(),
            Accum::Replace,
            self.phi_s.as_ref().subrows(0, ax).subcols(0, kx),
            self.c1.transpose(),
            1.0,
            Par::Seq,
        );
        // The previous iteration's sample map is the hint of this one's exact search, which
        // runs on two threads (two halves of the queries); an iteration with more samples than
        // the previous one searches without hints.
        let hint = self.prev.take().filter(|h| h.len() == ay);
        let queries = self.psi_s.as_ref().subrows(0, ay).subcols(0, ky);
        let found = nearest_rows_two_threads(queries, emb_x.as_ref(), hint.as_deref(), cancel);
        let local = found.ok_or(RefineError::Cancelled)?;
        // One thin QR of all kf columns of the active Y samples serves every iteration with
        // those samples: Householder QR works column by column, so Ψ_S[:, :ky] = Q[:, :ky]
        // R[:ky, :ky] for every ky, and the least-squares fit is R[:ky, :ky]⁻¹ Q[:, :ky]ᵀ rhs.
        // With growing samples it is recomputed when their number changes (at most eight
        // times).
        if self.qr_rows != ay {
            let qr = self.psi_s.as_ref().subrows(0, ay).qr();
            (self.q_thin, self.r_thin) = (qr.compute_thin_Q(), qr.thin_R().to_owned());
            self.qr_rows = ay;
        }
        // Φ[π, :kx] on the Y samples, in sample order.
        let phi_s = &self.phi_s;
        let rhs = Mat::<f64>::from_fn(ay, kx_next, |i, j| phi_s[(local[i] as usize, j)]);
        self.c1 = qr_solve(self.q_thin.as_ref(), self.r_thin.as_ref(), rhs.as_ref(), ky_next);
        self.prev = Some(local);
        self.iterations += 1;
        Ok(())
    }
}

/// `R[:rows, :rows]⁻¹ Q[:, :rows]ᵀ rhs`: the least-squares solution X (rows×c) of
/// `B[:, :rows] X ≈ rhs` (rhs m×c) from the thin QR `B = Q R` (Q m×k, R k×k, rows ≤ k). Valid for
/// every column prefix, since Householder QR of a prefix of B is the prefix of its QR.
pub(crate) fn qr_solve(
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
