//! The generalised eigenproblem `S φ = λ D φ`: the k smallest eigenpairs of a mesh.
//!
//! # Output conventions
//! * Eigenvalues ascending, `λ_0 = 0`; in the units of the mesh as given (they scale as
//!   `1/s²` when the mesh is scaled by `s`).
//! * Eigenvectors `Φ` (|V|×k, column j is φ_j) are D-orthonormal: `ΦᵀDΦ = I_k`.
//! * The null space (λ = 0) has one vector per connected component: the indicator of the
//!   component divided by `sqrt(area_c)`, positive, ordered by the component's lowest vertex.
//!   These vectors are exact, not computed.
//! * Signs: every other φ_j is flipped so that its entry of largest magnitude is positive
//!   (lowest vertex index on ties). Deterministic for a given mesh, not consistent across
//!   shapes. Within a repeated eigenvalue the basis of the eigenspace is arbitrary.
//!
//! # Algorithm (and why)
//! One sparse Cholesky factorisation `K = S − σD = LLᵀ` (faer, AMD ordering) with
//! `σ = −sigma_rel · tr(S)/tr(D)` (scale free; tiny against λ_1 yet keeps `K` well enough
//! conditioned), then block thick-restart Lanczos (private module `lanczos`) on the symmetric operator
//! `D^{1/2} K⁻¹ D^{1/2}` with the null space deflated. Blocks make the triangular solves
//! multi-right-hand-side and the re-orthogonalisation matrix products, which is where the
//! speed comes from; a block of `b` also resolves eigenvalue multiplicities up to `b` at once.
//! Small problems (|V| at most `dense_below`, or a basis that would not fit) go to a dense
//! symmetric eigensolver on `D^{-1/2} S D^{-1/2}`.
//!
//! Lanczos returns the images `Â x` of its Ritz vectors, obtained from the Krylov relation
//! without a solve (one inverse-iteration step); normalised they are orthonormal to
//! rounding, their eigenvalues are the Rayleigh quotients with `S`, and only the pairs whose
//! residual is still above 3e-11 (the lowest ones, where the basis's rounding noise is
//! amplified most) get one real inverse-iteration step; see `lanczos_finish`. Operator
//! applications per run, before → after this scheme: FAUST k = 100 419 → ~325, k = 200
//! 839 → ~650, TOSCA horse k = 100 419 → ~340. Dense results (and Lanczos results that
//! miss the residual target by 10×, a safety net) are polished by a Rayleigh–Ritz step with
//! `S` (after a Cholesky-QR D-orthonormalisation). Every result is then checked: the
//! relative residual of every pair
//! `‖Sφ − λDφ‖_{D⁻¹} / max(λ, λ_ref)` must not exceed `max_residual`, where `λ_ref` is the
//! first non-null eigenvalue (so that the exact null vectors, whose residual is rounding, are
//! measured against the scale of the spectrum), or `tr(S)/tr(D)` for a basis of null vectors
//! only. A run that does not meet it is an error.

#![allow(non_snake_case)]

pub(crate) mod cholesky;
mod lanczos;
pub mod laplacian;
mod simd;
pub mod store;
pub mod unit_area;

pub use unit_area::UnitAreaBasis;

use std::time::Instant;

use faer::linalg::matmul::matmul;
use faer::reborrow::ReborrowMut;
use faer::sparse::linalg::matmul::sparse_dense_matmul;
use faer::sparse::{SparseColMat, Triplet};
use faer::{Accum, Mat, MatMut, Par, Side};
use serde::Serialize;
use thiserror::Error;

use crate::spectral::laplacian::{BasisKey, Laplacian};

/// Errors of the eigensolver.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum SpectralError {
    /// `k` is outside `1..=max`.
    #[error("k = {k} is out of range: it must be between 1 and {max} for this mesh")]
    InvalidK {
        /// Requested number of eigenpairs.
        k: usize,
        /// Largest allowed value (min(|V| − 1, 1000)).
        max: usize,
    },
    /// The iteration did not converge.
    #[error(
        "eigensolver did not converge: {got} of {wanted} pairs after {restarts} restarts (worst relative residual {worst:e})"
    )]
    NotConverged {
        /// Pairs wanted.
        wanted: usize,
        /// Pairs that met the tolerance.
        got: usize,
        /// Restart cycles run.
        restarts: usize,
        /// Worst relative residual.
        worst: f64,
    },
    /// The result failed the final residual check.
    #[error("eigenpair {index} has relative residual {residual:e} above the limit {limit:e}")]
    ResidualTooLarge {
        /// Index of the worst pair.
        index: usize,
        /// Its relative residual.
        residual: f64,
        /// The limit.
        limit: f64,
    },
    /// The sparse Cholesky factorisation failed.
    #[error("sparse Cholesky factorisation of S − σD failed: {0}")]
    Factorization(String),
    /// A dense decomposition failed.
    #[error("dense decomposition failed: {0}")]
    Dense(String),
    /// The computation was cancelled by the caller.
    #[error("cancelled")]
    Cancelled,
}

/// Which algorithm to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SolverKind {
    /// Dense for small meshes, Lanczos otherwise.
    #[default]
    Auto,
    /// Block thick-restart Lanczos on the shift-inverted operator (dense when the Krylov
    /// basis would not fit in the mesh, i.e. for tiny meshes).
    Lanczos,
    /// Dense symmetric eigensolver (O(|V|³)).
    Dense,
}

/// Options of [`eigenbasis`].
#[derive(Debug, Clone, PartialEq)]
pub struct EigenOptions {
    /// Number of eigenpairs (including the null space).
    pub k: usize,
    /// Algorithm.
    pub solver: SolverKind,
    /// Shift `σ = −sigma_rel · tr(S)/tr(D)`.
    pub sigma_rel: f64,
    /// Convergence tolerance of the Lanczos iteration on `‖Âx − θx‖/θ`.
    pub tol: f64,
    /// Largest accepted final relative residual (see the module docs).
    pub max_residual: f64,
    /// Lanczos block size; 0 chooses by measurement: 4 below 150 wanted pairs, 8 above
    /// (on FAUST/TOSCA meshes 4 needs fewer operator applications, while 8 streams the
    /// basis fewer times per vector, which wins once the basis is large).
    pub block: usize,
    /// Largest number of restart cycles.
    pub max_restarts: usize,
    /// Meshes with at most this many vertices use the dense solver under `Auto`.
    pub dense_below: usize,
    /// Seed of the random start block.
    pub seed: u64,
    /// Parallelism of the dense kernels.
    pub par: Par,
}

impl Default for EigenOptions {
    fn default() -> Self {
        Self {
            k: 100,
            solver: SolverKind::Auto,
            sigma_rel: 1e-8,
            tol: 1e-10,
            max_residual: 1e-8,
            block: 0,
            max_restarts: 300,
            dense_below: 1200,
            seed: 0x05ee_dcf3,
            par: Par::Seq,
        }
    }
}

/// Wall-clock seconds of each stage.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct StageSeconds {
    /// Symbolic + numeric Cholesky.
    pub factorization: f64,
    /// Lanczos iteration or dense eigensolver.
    pub iteration: f64,
    /// Orthonormalisation, Rayleigh–Ritz polish, signs, residual check.
    pub postprocess: f64,
}

/// What the solver did, for reports.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct SolverReport {
    /// Algorithm used ("lanczos" or "dense").
    pub solver: String,
    /// Shift σ.
    pub sigma: f64,
    /// Restart cycles (Lanczos).
    pub restarts: usize,
    /// Operator applications (Lanczos).
    pub operator_applications: usize,
    /// Nonzeros of the Cholesky factor.
    pub factor_nnz: usize,
    /// Largest relative residual over the returned pairs (module docs).
    pub max_relative_residual: f64,
    /// `‖ΦᵀDΦ − I‖_max`.
    pub orthonormality_error: f64,
    /// Stage timings.
    pub seconds: StageSeconds,
}

/// A computed eigenbasis: the reusable value the service caches under [`SpectralBasis::key`].
#[derive(Debug, Clone)]
pub struct SpectralBasis {
    /// Mesh content hash and discretisation options this basis belongs to.
    pub key: BasisKey,
    /// k eigenvalues, ascending, mesh units.
    pub eigenvalues: Vec<f64>,
    /// |V|×k, D-orthonormal columns.
    pub eigenvectors: Mat<f64>,
    /// Diagonal of the mass matrix used, |V|.
    pub mass: Vec<f64>,
    /// Number of connected components (= number of zero eigenvalues when k allows).
    pub n_components: usize,
    /// Solver diagnostics.
    pub report: SolverReport,
}

impl SpectralBasis {
    /// Number of eigenpairs.
    pub fn k(&self) -> usize {
        self.eigenvalues.len()
    }
    /// The first `k` pairs as a new basis (eigenpairs of a larger basis are a valid prefix).
    pub fn truncated(&self, k: usize) -> SpectralBasis {
        let k = k.min(self.k());
        SpectralBasis {
            key: self.key,
            eigenvalues: self.eigenvalues[..k].to_vec(),
            eigenvectors: self.eigenvectors.as_ref().subcols(0, k).to_owned(),
            mass: self.mass.clone(),
            n_components: self.n_components,
            report: self.report.clone(),
        }
    }
    /// Approximate heap size in bytes (for cache weighting).
    pub fn heap_bytes(&self) -> usize {
        8 * (self.eigenvalues.len()
            + self.eigenvectors.nrows() * self.eigenvectors.ncols()
            + self.mass.len())
    }
}

/// Largest `k` allowed for a mesh with `n` vertices.
pub fn max_k(n: usize) -> usize {
    n.saturating_sub(1).min(1000)
}

/// Computes the `opts.k` smallest eigenpairs of `S φ = λ D φ` (see the module docs for the
/// conventions), polling `cancel`, when given, between operator applications. Errors:
/// [`SpectralError::InvalidK`] unless `1 ≤ k ≤ min(|V| − 1, 1000)`,
/// [`SpectralError::Cancelled`] when `cancel` said so, and any failure to converge or to pass
/// the residual check.
pub fn eigenbasis(
    lap: &Laplacian,
    opts: &EigenOptions,
    cancel: Option<&dyn Fn() -> bool>,
) -> Result<SpectralBasis, SpectralError> {
    let cancel = crate::util::cancel_or_never(cancel);
    let n = lap.n();
    let k = opts.k;
    if k == 0 || k > max_k(n) {
        return Err(SpectralError::InvalidK { k, max: max_k(n) });
    }
    let n_comp = lap.n_components;
    let labels = &lap.components;
    let mass = &lap.mass;
    let sqrt_m: Vec<f64> = mass.iter().map(|m| m.sqrt()).collect();

    // Null space in y-space: z_c = D^{1/2} 1_c / sqrt(area_c).
    let mut comp_area = vec![0.0; n_comp];
    for v in 0..n {
        comp_area[labels[v] as usize] += mass[v];
    }
    let n_null = n_comp.min(k);
    let Zy = Mat::<f64>::from_fn(n, n_comp, |v, c| {
        if labels[v] as usize == c { sqrt_m[v] / comp_area[c].sqrt() } else { 0.0 }
    });
    let nev = k - n_null;
    let block = match opts.block {
        0 if nev < 150 => 4,
        0 => 8,
        b => b,
    };
    let tr_s: f64 = (0..n).map(|i| diag_entry(&lap.stiffness, i)).sum();
    let tr_d: f64 = mass.iter().sum();
    // The operator's scale (its mean diagonal D⁻¹S), for the shift and for the residuals of a
    // basis of null vectors only.
    let op_scale = tr_s / tr_d;
    let sigma = -opts.sigma_rel * op_scale;

    let mut report = SolverReport { sigma, ..Default::default() };
    let mut seconds = StageSeconds::default();

    // The Krylov basis lives in the (n − components)-dimensional complement of the null
    // space; when it would not fit (tiny meshes), even a forced Lanczos run goes dense.
    let fits = lanczos_size(nev, block) + n_comp + block <= n;
    let dense = match opts.solver {
        SolverKind::Dense => true,
        SolverKind::Lanczos => !fits,
        SolverKind::Auto => {
            !fits || n <= opts.dense_below || lanczos_size(nev, block) + n_comp > n / 2
        }
    };

    // Non-null eigenvectors in y-space (n×nev), not yet polished: from the dense solver in
    // `Xy`, from Lanczos in `lanczos_out` (with the factorisation, for the finish).
    let mut lanczos_out = None;
    let Xy: Mat<f64> = if nev == 0 {
        Mat::zeros(n, 0)
    } else if dense {
        report.solver = "dense".into();
        let t = Instant::now();
        let Sd = dense_scaled_stiffness(&lap.stiffness, &sqrt_m);
        let evd = Sd
            .self_adjoint_eigen(Side::Lower)
            .map_err(|e| SpectralError::Dense(crate::util::solver_failure(&e).to_owned()))?;
        // Skip the n_comp smallest (the null space), keep the next nev.
        let U = evd.U();
        let avail = n - n_comp;
        let take = nev.min(avail);
        let X = U.subcols(n_comp, take).to_owned();
        seconds.iteration = t.elapsed().as_secs_f64();
        X
    } else {
        report.solver = "lanczos".into();
        let t = Instant::now();
        let K = shifted(&lap.stiffness, mass, sigma).map_err(SpectralError::Factorization)?;
        let llt = cholesky::Cholesky::new(&K, faer::get_global_parallelism())?;
        drop(K);
        report.factor_nnz = llt.factor_nnz();
        seconds.factorization = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let m = lanczos_size(nev, block);
        let prm = lanczos::LanczosParams {
            nev,
            block,
            m,
            tol: opts.tol,
            max_restarts: opts.max_restarts,
            seed: opts.seed,
            par: opts.par,
        };
        let mut ws = cholesky::Workspace::default();
        let apply = |mut w: MatMut<'_, f64>| {
            scale_rows(w.rb_mut(), &sqrt_m);
            llt.solve_in_place(w.rb_mut(), &mut ws);
            scale_rows(w.rb_mut(), &sqrt_m);
        };
        let out = lanczos::block_lanczos(n, Zy.as_ref(), apply, &prm, cancel)?;
        report.restarts = out.restarts;
        report.operator_applications = out.n_apply;
        seconds.iteration = t.elapsed().as_secs_f64();
        lanczos_out = Some((out.vectors, llt));
        Mat::zeros(n, 0)
    };

    let t = Instant::now();
    let (values, Phi, (worst_i, worst)) = match lanczos_out {
        None => {
            let mut X = Xy;
            unscale_rows(X.as_mut(), &sqrt_m);
            rayleigh_ritz_finish(lap, mass, labels, &comp_area, X, n_null, op_scale, opts.par)?
        }
        Some((Xy, llt)) => {
            let solve_phi = |mut X: MatMut<'_, f64>| {
                // φ ← K⁻¹ D φ: the shift-inverted operator in φ-space.
                scale_rows(X.rb_mut(), mass);
                llt.solve_in_place(X.rb_mut(), &mut cholesky::Workspace::default());
            };
            let (values, Phi, res, resolved) = lanczos_finish(
                lap, mass, labels, &comp_area, &Xy, &sqrt_m, n_null, op_scale, solve_phi,
            );
            report.operator_applications += resolved;
            if res.1 <= FAST_FINISH_LIMIT * opts.max_residual {
                (values, Phi, res)
            } else {
                // Safety net (not reached on FAUST, TOSCA or the synthetic test meshes): one
                // inverse-iteration step on every vector, then Rayleigh–Ritz with S.
                let mut X = Phi.subcols(n_null, nev).to_owned();
                drop(Phi);
                solve_phi(X.as_mut());
                report.operator_applications += nev;
                rayleigh_ritz_finish(lap, mass, labels, &comp_area, X, n_null, op_scale, opts.par)?
            }
        }
    };
    report.max_relative_residual = worst;
    report.orthonormality_error = orthonormality_error(&Phi, mass, opts.par);
    seconds.postprocess = t.elapsed().as_secs_f64();
    report.seconds = seconds;
    if !(worst <= opts.max_residual) {
        return Err(SpectralError::ResidualTooLarge {
            index: worst_i,
            residual: worst,
            limit: opts.max_residual,
        });
    }
    Ok(SpectralBasis {
        key: lap.key,
        eigenvalues: values,
        eigenvectors: Phi,
        mass: mass.clone(),
        n_components: n_comp,
        report,
    })
}

/// Residual target of the Lanczos finish: pairs above it get one inverse-iteration step with a
/// real solve. The images `Â x` that Lanczos returns carry the basis's rounding noise, about
/// `1e-16` in every frequency; `S` amplifies its high-frequency part by up to `λ_max/λ`, so
/// the lowest pairs end near 1e-10 (FAUST k = 100: 19 of 99 pairs above 1e-11, 5 above
/// 3e-11, worst 5.7e-11; TOSCA horse k = 100: 61 above 1e-11, 18 above 3e-11, worst 5.0e-10).
/// A solve damps that noise by `λ_1/λ_e` (after it the same pairs end at 5e-12–2e-11, as
/// with a step on every vector), so only the pairs above this target are solved again.
const POLISH_TARGET: f64 = 3e-11;

/// The Lanczos finish is accepted when its worst residual is at most this fraction of
/// `max_residual`; otherwise the Rayleigh–Ritz safety net runs.
const FAST_FINISH_LIMIT: f64 = 0.1;

/// Finishes a Lanczos run without a Rayleigh–Ritz step. The columns of `Xy` (y-space images
/// `Â x_i` of the Ritz vectors) are normalised, mapped to φ-space and D-orthogonalised
/// against the null vectors; they are orthonormal to rounding already (the Ritz vectors are,
/// and each image adds only its residual, which is orthogonal to the Krylov basis and tiny).
/// Eigenvalues are the Rayleigh quotients `φᵀSφ`. Pairs whose residual exceeds
/// [`POLISH_TARGET`] get one inverse-iteration step through `solve_phi` (`φ ← K⁻¹Dφ`) and
/// are re-evaluated. Columns are sorted by eigenvalue (rounding may swap two of a cluster).
/// Returns the values, `Φ`, the worst residual and the number of columns solved.
#[allow(clippy::too_many_arguments)]
fn lanczos_finish(
    lap: &Laplacian,
    mass: &[f64],
    labels: &[u32],
    comp_area: &[f64],
    Xy: &Mat<f64>,
    sqrt_m: &[f64],
    n_null: usize,
    op_scale: f64,
    mut solve_phi: impl FnMut(MatMut<'_, f64>),
) -> (Vec<f64>, Mat<f64>, (usize, f64), usize) {
    let n = Xy.nrows();
    let nev = Xy.ncols();
    let k = n_null + nev;
    let mut Phi = null_block(labels, comp_area, n, k, n_null);
    for j in 0..nev {
        let dst = Phi.col_as_slice_mut(n_null + j);
        for ((d, &x), &s) in dst.iter_mut().zip(Xy.col_as_slice(j)).zip(sqrt_m) {
            *d = x / s;
        }
        remove_null(dst, mass, labels, comp_area);
    }
    fix_signs(&mut Phi, n_null);
    let mut SX = Mat::<f64>::zeros(n, k);
    sparse_dense_matmul(
        SX.as_mut(),
        Accum::Replace,
        lap.stiffness.as_ref(),
        Phi.as_ref(),
        1.0,
        Par::Seq,
    );
    let mut values = vec![0.0; k];
    for j in n_null..k {
        values[j] = lanczos::dot(Phi.col_as_slice(j), SX.col_as_slice(j));
    }
    let lam_ref = lam_ref_of(&values, n_null, op_scale);
    let mut res: Vec<f64> =
        (0..k).map(|j| column_residual(&SX, mass, &Phi, &values, lam_ref, j)).collect();
    let redo: Vec<usize> = (n_null..k).filter(|&j| !(res[j] <= POLISH_TARGET)).collect();
    if !redo.is_empty() {
        let q = redo.len();
        let mut B = Mat::<f64>::from_fn(n, q, |r, c| Phi[(r, redo[c])]);
        solve_phi(B.as_mut());
        for c in 0..q {
            remove_null(B.col_as_slice_mut(c), mass, labels, comp_area);
        }
        fix_signs(&mut B, 0);
        let mut SB = Mat::<f64>::zeros(n, q);
        sparse_dense_matmul(
            SB.as_mut(),
            Accum::Replace,
            lap.stiffness.as_ref(),
            B.as_ref(),
            1.0,
            Par::Seq,
        );
        for (c, &j) in redo.iter().enumerate() {
            Phi.col_as_slice_mut(j).copy_from_slice(B.col_as_slice(c));
            SX.col_as_slice_mut(j).copy_from_slice(SB.col_as_slice(c));
            values[j] = lanczos::dot(B.col_as_slice(c), SB.col_as_slice(c));
        }
        let lam_ref = lam_ref_of(&values, n_null, op_scale);
        for j in 0..k {
            res[j] = column_residual(&SX, mass, &Phi, &values, lam_ref, j);
        }
    }
    drop(SX);
    if values[n_null..].windows(2).any(|w| w[0] > w[1]) {
        let mut order: Vec<usize> = (n_null..k).collect();
        order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
        let P = Phi.clone();
        let (vals, rs) = (values.clone(), res.clone());
        for (dst, &src) in (n_null..k).zip(&order) {
            Phi.col_as_slice_mut(dst).copy_from_slice(P.col_as_slice(src));
            values[dst] = vals[src];
            res[dst] = rs[src];
        }
    }
    let worst = worst_of(&res);
    (values, Phi, worst, redo.len())
}

/// The first `n_null` columns hold the exact null vectors; the rest are zero.
fn null_block(labels: &[u32], comp_area: &[f64], n: usize, k: usize, n_null: usize) -> Mat<f64> {
    let mut Phi = Mat::<f64>::zeros(n, k);
    for c in 0..n_null {
        let s = 1.0 / comp_area[c].sqrt();
        for v in 0..n {
            if labels[v] as usize == c {
                Phi[(v, c)] = s;
            }
        }
    }
    Phi
}

/// Removes the null-space components of `col` (φ-space),
/// `x ← x − Σ_c (1_cᵀ D x / area_c) 1_c`, and scales it to unit D-norm.
fn remove_null(col: &mut [f64], mass: &[f64], labels: &[u32], comp_area: &[f64]) {
    let mut proj = vec![0.0; comp_area.len()];
    for v in 0..col.len() {
        proj[labels[v] as usize] += mass[v] * col[v];
    }
    for v in 0..col.len() {
        let c = labels[v] as usize;
        col[v] -= proj[c] / comp_area[c];
    }
    let norm = col.iter().zip(mass).map(|(x, m)| x * x * m).sum::<f64>().sqrt();
    if norm > 0.0 {
        col.iter_mut().for_each(|x| *x /= norm);
    }
}

/// The residual scale `λ_ref` (module docs): the first non-null eigenvalue, or the operator's
/// scale `tr(S)/tr(D)` when the basis has null vectors only (their residual is the rounding of
/// `S`'s row sums, measured as a backward error).
fn lam_ref_of(values: &[f64], n_null: usize, op_scale: f64) -> f64 {
    if values.len() > n_null { values[n_null].abs() } else { op_scale.abs() }
}

/// A finished basis: eigenvalues, `Φ`, and the index and value of the worst residual.
type Finished = (Vec<f64>, Mat<f64>, (usize, f64));

/// Polishes the φ-space vectors `X` by Rayleigh–Ritz with `S`, builds the full basis (null
/// vectors first, signs fixed) and checks its residuals.
#[allow(clippy::too_many_arguments)]
fn rayleigh_ritz_finish(
    lap: &Laplacian,
    mass: &[f64],
    labels: &[u32],
    comp_area: &[f64],
    X: Mat<f64>,
    n_null: usize,
    op_scale: f64,
    par: Par,
) -> Result<Finished, SpectralError> {
    let n = X.nrows();
    let nev = X.ncols();
    let k = n_null + nev;
    let (lam, X) = polish(lap, mass, labels, comp_area, X, par)?;
    let mut values = vec![0.0; k];
    values[n_null..].copy_from_slice(&lam);
    let mut Phi = null_block(labels, comp_area, n, k, n_null);
    Phi.as_mut().subcols_mut(n_null, nev).copy_from(&X);
    fix_signs(&mut Phi, n_null);
    let res = residuals(lap, mass, &Phi, &values, lam_ref_of(&values, n_null, op_scale), par);
    Ok((values, Phi, res))
}

fn lanczos_size(nev: usize, b: usize) -> usize {
    let m = (2 * nev).max(nev + 4 * b).max(4 * b);
    m.div_ceil(b) * b
}

fn diag_entry(s: &SparseColMat<usize, f64>, i: usize) -> f64 {
    let s = s.as_ref();
    let rows = s.row_idx_of_col_raw(i);
    let vals = s.val_of_col(i);
    rows.iter().zip(vals).filter(|(r, _)| **r == i).map(|(_, v)| *v).sum()
}

/// `K = S − σD` as a new sparse matrix (same pattern, diagonal shifted).
fn shifted(
    s: &SparseColMat<usize, f64>,
    mass: &[f64],
    sigma: f64,
) -> Result<SparseColMat<usize, f64>, String> {
    let n = mass.len();
    // Same pattern as S when every diagonal entry is stored (always, for a mesh Laplacian):
    // copy S and shift its diagonal instead of rebuilding (and sorting) a triplet list.
    let mut k = s.clone();
    let mut all = true;
    for j in 0..n {
        let pos = k.as_ref().row_idx_of_col_raw(j).iter().position(|&i| i == j);
        match pos {
            Some(p) => k.val_of_col_mut(j)[p] -= sigma * mass[j],
            None => {
                all = false;
                break;
            }
        }
    }
    if all {
        return Ok(k);
    }
    let sr = s.as_ref();
    let mut trip = Vec::with_capacity(sr.compute_nnz() + n);
    for j in 0..n {
        for (&i, &v) in sr.row_idx_of_col_raw(j).iter().zip(sr.val_of_col(j)) {
            trip.push(Triplet::new(i, j, v));
        }
        trip.push(Triplet::new(j, j, -sigma * mass[j]));
    }
    SparseColMat::try_new_from_triplets(n, n, &trip)
        .map_err(|e| crate::util::solver_failure(&e).to_owned())
}

fn scale_rows(mut w: MatMut<'_, f64>, s: &[f64]) {
    for c in 0..w.ncols() {
        for (r, &sv) in s.iter().enumerate() {
            w[(r, c)] *= sv;
        }
    }
}

fn unscale_rows(mut w: MatMut<'_, f64>, s: &[f64]) {
    for c in 0..w.ncols() {
        for (r, &sv) in s.iter().enumerate() {
            w[(r, c)] /= sv;
        }
    }
}

/// Dense `D^{-1/2} S D^{-1/2}`.
fn dense_scaled_stiffness(s: &SparseColMat<usize, f64>, sqrt_m: &[f64]) -> Mat<f64> {
    let n = sqrt_m.len();
    let mut d = Mat::<f64>::zeros(n, n);
    let sr = s.as_ref();
    for j in 0..n {
        for (&i, &v) in sr.row_idx_of_col_raw(j).iter().zip(sr.val_of_col(j)) {
            d[(i, j)] += v / (sqrt_m[i] * sqrt_m[j]);
        }
    }
    d
}

/// D-orthogonalises `X` (n×r, φ-space) against the exact null vectors, then solves the
/// projected generalised problem `(XᵀSX) z = λ (XᵀDX) z` (Rayleigh–Ritz in the D inner
/// product) through a Cholesky factor of the Gram matrix, and returns the ascending Ritz
/// values and `X Z`, which is D-orthonormal. Columns are first scaled to unit D-norm so that
/// the Gram matrix is close to the identity (its condition number stays near 1 because the
/// input columns are nearly orthogonal eigenvector approximations).
fn polish(
    lap: &Laplacian,
    mass: &[f64],
    labels: &[u32],
    comp_area: &[f64],
    mut X: Mat<f64>,
    par: Par,
) -> Result<(Vec<f64>, Mat<f64>), SpectralError> {
    let n = X.nrows();
    let r = X.ncols();
    if r == 0 {
        return Ok((vec![], X));
    }
    for j in 0..r {
        remove_null(X.col_as_slice_mut(j), mass, labels, comp_area);
    }
    let mut DX = X.clone();
    scale_rows(DX.as_mut(), mass);
    let mut G = Mat::<f64>::zeros(r, r);
    matmul(G.as_mut(), Accum::Replace, X.transpose(), DX.as_ref(), 1.0, par);
    drop(DX);
    let mut SX = Mat::<f64>::zeros(n, r);
    sparse_dense_matmul(SX.as_mut(), Accum::Replace, lap.stiffness.as_ref(), X.as_ref(), 1.0, par);
    let mut Hs = Mat::<f64>::zeros(r, r);
    matmul(Hs.as_mut(), Accum::Replace, X.transpose(), SX.as_ref(), 1.0, par);
    drop(SX);
    let G = Mat::<f64>::from_fn(r, r, |i, j| 0.5 * (G[(i, j)] + G[(j, i)]));
    let llt = G.llt(Side::Lower).map_err(|e| {
        SpectralError::Dense(format!(
            "Gram matrix of the Ritz block: {}",
            crate::util::solver_failure(&e)
        ))
    })?;
    let L = llt.L();
    // C = L⁻¹ Hs L⁻ᵀ, symmetrised.
    let mut C = Hs;
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(L, C.as_mut(), par);
    let mut Ct = C.transpose().to_owned();
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(L, Ct.as_mut(), par);
    let C = Mat::<f64>::from_fn(r, r, |i, j| 0.5 * (Ct[(i, j)] + Ct[(j, i)]));
    let evd = C
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| SpectralError::Dense(crate::util::solver_failure(&e).to_owned()))?;
    let lam: Vec<f64> = (0..r).map(|i| evd.S().column_vector()[i]).collect();
    // Z = L⁻ᵀ U
    let mut Z = evd.U().to_owned();
    faer::linalg::triangular_solve::solve_upper_triangular_in_place(L.transpose(), Z.as_mut(), par);
    let mut Y = Mat::<f64>::zeros(n, r);
    matmul(Y.as_mut(), Accum::Replace, X.as_ref(), Z.as_ref(), 1.0, par);
    Ok((lam, Y))
}

/// Flips columns `from..` so that the entry of largest magnitude is positive.
fn fix_signs(phi: &mut Mat<f64>, from: usize) {
    for j in from..phi.ncols() {
        let col = phi.col_as_slice(j);
        let mut best = 0usize;
        for (i, v) in col.iter().enumerate() {
            if v.abs() > col[best].abs() {
                best = i;
            }
        }
        if col[best] < 0.0 {
            phi.col_as_slice_mut(j).iter_mut().for_each(|x| *x = -*x);
        }
    }
}

/// Largest relative residual `‖Sφ − λDφ‖_{D⁻¹} / max(|λ|, λ_ref)` and its index.
fn residuals(
    lap: &Laplacian,
    mass: &[f64],
    phi: &Mat<f64>,
    lam: &[f64],
    lam_ref: f64,
    par: Par,
) -> (usize, f64) {
    let mut SX = Mat::<f64>::zeros(phi.nrows(), phi.ncols());
    sparse_dense_matmul(
        SX.as_mut(),
        Accum::Replace,
        lap.stiffness.as_ref(),
        phi.as_ref(),
        1.0,
        par,
    );
    let res: Vec<f64> =
        (0..phi.ncols()).map(|j| column_residual(&SX, mass, phi, lam, lam_ref, j)).collect();
    worst_of(&res)
}

/// Relative residual of pair `j` given `SX = S·Φ`.
fn column_residual(
    SX: &Mat<f64>,
    mass: &[f64],
    phi: &Mat<f64>,
    lam: &[f64],
    lam_ref: f64,
    j: usize,
) -> f64 {
    let sx = SX.col_as_slice(j);
    let x = phi.col_as_slice(j);
    let mut acc = 0.0;
    for v in 0..x.len() {
        let r = sx[v] - lam[j] * mass[v] * x[v];
        acc += r * r / mass[v];
    }
    acc.sqrt() / lam[j].abs().max(lam_ref)
}

/// Index and value of the largest entry (NaN counts as the largest).
fn worst_of(res: &[f64]) -> (usize, f64) {
    let mut worst = (0, 0.0f64);
    for (j, &r) in res.iter().enumerate() {
        if !(r <= worst.1) {
            worst = (j, r);
        }
    }
    worst
}

/// `‖ΦᵀDΦ − I‖_max`.
pub fn orthonormality_error(phi: &Mat<f64>, mass: &[f64], par: Par) -> f64 {
    let k = phi.ncols();
    let mut DX = phi.clone();
    scale_rows(DX.as_mut(), mass);
    let mut G = Mat::<f64>::zeros(k, k);
    matmul(G.as_mut(), Accum::Replace, phi.transpose(), DX.as_ref(), 1.0, par);
    let mut e = 0.0f64;
    for i in 0..k {
        for j in 0..k {
            let d = G[(i, j)] - if i == j { 1.0 } else { 0.0 };
            e = e.max(d.abs());
        }
    }
    e
}
