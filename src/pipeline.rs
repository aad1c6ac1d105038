//! The end-to-end matching pipeline behind `cfm match` (and, later, the service's `/match`):
//! two meshes in, two point maps and the functional maps out.
//!
//! Stages: Laplacian and eigenbasis of each shape ([`crate::spectral`]); WKS descriptors, plus
//! landmark wave kernels when landmarks are given ([`crate::descriptors`]), each column
//! D-normalised per shape and projected on the first `k_init` eigenvectors; the initial maps
//! by the chosen method (FM with the Laplacian-commutativity mask, CFM eq. 10, or FMN); then
//! optional refinement (ZoomOut from `k_init` to `k`, or ICP at `k_init`) of each direction;
//! finally the point maps: `target_to_source` from `C1`, `source_to_target` from `C2`.
//!
//! Conventions: the source is X (basis Φ, n_X×k), the target is Y (Ψ, n_Y×k); `C1` is
//! k_Y×k_X and maps X-coefficients to Y-coefficients, `C2` is k_X×k_Y. `target_to_source[y]`
//! is the source vertex matched to target vertex `y`.
//!
//! This first version is a baseline: its defaults have not yet been tuned against the
//! accuracy targets of the correspondence issue.

use std::time::Instant;

use faer::Mat;
use serde::Serialize;
use thiserror::Error;

use crate::descriptors::{self, DescriptorError, WksOptions};
use crate::fmap::{self, FmapError};
use crate::mesh::TriMesh;
use crate::operators::{Laplacian, LaplacianOptions, OperatorError};
use crate::pointmap;
use crate::refine::{self, IcpOptions, RefineError, ZoomOutOptions};
use crate::spectral::{self, EigenOptions, SpectralBasis, SpectralError};

/// How the initial functional maps are computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Functional maps with the Laplacian-commutativity mask (closed form), each direction
    /// solved on its own.
    Fm,
    /// Coupled functional maps (paper eq. 10).
    Cfm,
    /// Functional map network of the two shapes (paper eq. 11).
    Fmn,
}

/// Refinement of the initial maps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Refinement {
    /// None: point maps straight from the initial maps at `k_init`.
    None,
    /// ZoomOut from `k_init` to `k`, in both directions.
    Zoomout,
    /// ICP at `k_init`, in both directions.
    Icp,
}

/// Options of [`match_shapes`].
#[derive(Debug, Clone)]
pub struct MatchOptions {
    /// Final basis size (ZoomOut target); the eigenbases are computed with this many pairs.
    pub k: usize,
    /// Basis size of the initial maps.
    pub k_init: usize,
    /// Initial-map method.
    pub method: Method,
    /// Refinement.
    pub refine: Refinement,
    /// Optional landmark pairs `(source_vertex, target_vertex)`.
    pub landmarks: Vec<(usize, usize)>,
    /// Weight μ of the Laplacian-commutativity mask for [`Method::Fm`].
    pub fm_mu: f64,
    /// CFM options (its iteration budget bounds the solve time).
    pub cfm: fmap::coupled::CfmOptions,
}

impl Default for MatchOptions {
    fn default() -> Self {
        let mut cfm = fmap::coupled::CfmOptions::default();
        // 80 NCG iterations: measured to reach most of the attainable accuracy at k = q = 100
        // in under 0.3 s (see fmap::coupled).
        cfm.optim.max_iter = 80;
        Self {
            k: 100,
            k_init: 30,
            method: Method::Cfm,
            refine: Refinement::Zoomout,
            landmarks: Vec::new(),
            fm_mu: 1e-1,
            cfm,
        }
    }
}

/// Errors of the pipeline, naming the stage and the offending value.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum MatchError {
    /// `k_init` or `k` is out of range.
    #[error("invalid basis sizes: k_init = {k_init}, k = {k} (need 2 ≤ k_init ≤ k ≤ {max})")]
    InvalidK {
        /// Requested initial size.
        k_init: usize,
        /// Requested final size.
        k: usize,
        /// Largest k the smaller mesh allows.
        max: usize,
    },
    /// A landmark index is out of range.
    #[error(
        "landmark {row}: {which} vertex {vertex} is out of range (the {which} has {n_vertices} vertices)"
    )]
    LandmarkOutOfRange {
        /// Row of the landmark list (0-based).
        row: usize,
        /// "source" or "target".
        which: &'static str,
        /// The index.
        vertex: usize,
        /// Vertex count of that mesh.
        n_vertices: usize,
    },
    /// Operator construction failed.
    #[error("{which}: {source}")]
    Operator {
        /// "source" or "target".
        which: &'static str,
        /// Cause.
        source: OperatorError,
    },
    /// The eigensolver failed.
    #[error("{which}: {source}")]
    Spectral {
        /// "source" or "target".
        which: &'static str,
        /// Cause.
        source: SpectralError,
    },
    /// Descriptor computation failed.
    #[error("descriptors: {0}")]
    Descriptor(#[from] DescriptorError),
    /// A functional-map solver failed.
    #[error("functional map: {0}")]
    Fmap(#[from] FmapError),
    /// Refinement failed.
    #[error("refinement: {0}")]
    Refine(RefineError),
    /// A basis handed to [`match_bases`] does not fit its mesh or has too few pairs.
    #[error(
        "{which} basis has {k} pairs on {rows} vertices; need at least {need_k} pairs on {n_vertices} vertices"
    )]
    BasisMismatch {
        /// "source" or "target".
        which: &'static str,
        /// Pairs in the basis.
        k: usize,
        /// Rows of its eigenvectors.
        rows: usize,
        /// Pairs needed (`opts.k`).
        need_k: usize,
        /// Vertices of the mesh.
        n_vertices: usize,
    },
    /// The caller's cancel flag was raised.
    #[error("cancelled")]
    Cancelled,
}

impl From<RefineError> for MatchError {
    fn from(e: RefineError) -> Self {
        match e {
            RefineError::Cancelled => MatchError::Cancelled,
            e => MatchError::Refine(e),
        }
    }
}

/// Solver diagnostics of the initial maps.
#[derive(Debug, Clone, Serialize)]
pub struct Diagnostics {
    /// Iterations of the method's solver (0 for the closed-form FM).
    pub iterations: usize,
    /// Final objective (CFM) or NaN.
    pub objective: f64,
    /// `‖C2·C1 − I‖_F` of the initial maps.
    pub coupling_residual_initial: f64,
    /// `‖C2·C1 − I‖_F` of the final maps.
    pub coupling_residual: f64,
    /// Number of descriptor columns used.
    pub descriptors: usize,
}

/// What [`match_shapes`] returns.
#[derive(Debug, Clone)]
pub struct MatchResult {
    /// For each target vertex, a source vertex (length n_target).
    pub target_to_source: Vec<u32>,
    /// For each source vertex, a target vertex (length n_source).
    pub source_to_target: Vec<u32>,
    /// Final `C1` (k_Y×k_X, source → target coefficients).
    pub c1: Mat<f64>,
    /// Final `C2` (k_X×k_Y, target → source coefficients).
    pub c2: Mat<f64>,
    /// Diagnostics.
    pub diagnostics: Diagnostics,
    /// Seconds per stage: (name, seconds).
    pub seconds: Vec<(&'static str, f64)>,
}

/// The eigenbasis the pipeline uses for `mesh`: default Laplacian options (cotangent S, lumped
/// mass), `k` pairs. `which` ("source" or "target") names the shape in errors. This is the
/// value a cache may keep and hand to [`match_bases`].
pub fn basis(
    mesh: &TriMesh,
    k: usize,
    which: &'static str,
    cancel: &dyn Fn() -> bool,
) -> Result<SpectralBasis, MatchError> {
    let lap = Laplacian::new(mesh, &LaplacianOptions::default())
        .map_err(|source| MatchError::Operator { which, source })?;
    spectral::eigenbasis_cancellable(&lap, &EigenOptions { k, ..Default::default() }, cancel)
        .map_err(|source| match source {
            SpectralError::Cancelled => MatchError::Cancelled,
            source => MatchError::Spectral { which, source },
        })
}

/// Matches `source` (X) to `target` (Y); see the module docs.
pub fn match_shapes(
    source: &TriMesh,
    target: &TriMesh,
    opts: &MatchOptions,
) -> Result<MatchResult, MatchError> {
    match_shapes_cancellable(source, target, opts, &|| false)
}

/// As [`match_shapes`], polling `cancel` in every long loop; returns
/// [`MatchError::Cancelled`] when it says so.
pub fn match_shapes_cancellable(
    source: &TriMesh,
    target: &TriMesh,
    opts: &MatchOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<MatchResult, MatchError> {
    check_options(source, target, opts)?;
    let t = Instant::now();
    let bx = basis(source, opts.k, "source", cancel)?;
    let by = basis(target, opts.k, "target", cancel)?;
    let secs = t.elapsed().as_secs_f64();
    let mut r = match_bases(source, target, &bx, &by, opts, cancel)?;
    r.seconds.insert(0, ("eigenbases", secs));
    Ok(r)
}

fn check_options(
    source: &TriMesh,
    target: &TriMesh,
    opts: &MatchOptions,
) -> Result<(), MatchError> {
    let max = spectral::max_k(source.n_vertices().min(target.n_vertices()));
    if opts.k_init < 2 || opts.k_init > opts.k || opts.k > max {
        return Err(MatchError::InvalidK { k_init: opts.k_init, k: opts.k, max });
    }
    for (row, &(s, t)) in opts.landmarks.iter().enumerate() {
        for (which, vertex, n) in
            [("source", s, source.n_vertices()), ("target", t, target.n_vertices())]
        {
            if vertex >= n {
                return Err(MatchError::LandmarkOutOfRange { row, which, vertex, n_vertices: n });
            }
        }
    }
    Ok(())
}

/// The pipeline after the eigenbases: `bx` and `by` are the bases of `source` and `target`
/// (as from [`basis`], possibly cached) with at least `opts.k` pairs each; only their first
/// `opts.k` pairs are used. The result's `seconds` has no "eigenbases" stage.
pub fn match_bases(
    source: &TriMesh,
    target: &TriMesh,
    bx: &SpectralBasis,
    by: &SpectralBasis,
    opts: &MatchOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<MatchResult, MatchError> {
    check_options(source, target, opts)?;
    for (which, b, mesh) in [("source", bx, source), ("target", by, target)] {
        if b.k() < opts.k || b.eigenvectors.nrows() != mesh.n_vertices() {
            return Err(MatchError::BasisMismatch {
                which,
                k: b.k(),
                rows: b.eigenvectors.nrows(),
                need_k: opts.k,
                n_vertices: mesh.n_vertices(),
            });
        }
    }
    let (tx, ty);
    let (bx, by) = if bx.k() > opts.k || by.k() > opts.k {
        tx = bx.truncated(opts.k);
        ty = by.truncated(opts.k);
        (&tx, &ty)
    } else {
        (bx, by)
    };
    let mut seconds = Vec::new();

    // Descriptors on the full basis, D-normalised per shape, zero columns dropped on both.
    let t = Instant::now();
    let wopts = WksOptions::default();
    let mut f = descriptors::wks(bx, &wopts)?;
    let mut g = descriptors::wks(by, &wopts)?;
    if !opts.landmarks.is_empty() {
        let lx: Vec<usize> = opts.landmarks.iter().map(|p| p.0).collect();
        let ly: Vec<usize> = opts.landmarks.iter().map(|p| p.1).collect();
        let lf = descriptors::landmark_wks(bx, &lx, &WksOptions::landmarks())?;
        let lg = descriptors::landmark_wks(by, &ly, &WksOptions::landmarks())?;
        f = hstack(&f, &lf);
        g = hstack(&g, &lg);
    }
    descriptors::normalize_columns(f.as_mut(), &bx.mass)?;
    descriptors::normalize_columns(g.as_mut(), &by.mass)?;
    let kept = descriptors::drop_zero_columns(f.as_ref(), &bx.mass, g.as_ref(), &by.mass)?;
    // Everything below works on unit-area copies (ALGORITHMS §1.1): Φ·sqrt(A_X), D_X/A_X and
    // the same on Y, so that C1 is orthogonal for an isometry whatever the two shapes' units,
    // and the spectral embeddings of both shapes have the same scale for nearest neighbours.
    let (phi_u, mass_x) = unit_area_basis(bx);
    let (psi_u, mass_y) = unit_area_basis(by);
    let ki = opts.k_init;
    let phi_i = phi_u.as_ref().subcols(0, ki);
    let psi_i = psi_u.as_ref().subcols(0, ki);
    let a = descriptors::project(phi_i, &mass_x, kept.f.as_ref())?;
    let b = descriptors::project(psi_i, &mass_y, kept.g.as_ref())?;
    seconds.push(("descriptors", t.elapsed().as_secs_f64()));

    let t = Instant::now();
    let (c1, c2, iterations, objective) = match opts.method {
        Method::Fm => {
            let lx = &bx.eigenvalues[..ki];
            let ly = &by.eigenvalues[..ki];
            let ux: Vec<f64> = lx.iter().map(|l| l * area(bx)).collect();
            let uy: Vec<f64> = ly.iter().map(|l| l * area(by)).collect();
            let m1 = fmap::funnel::laplacian_mask(&ux, &uy)?;
            let m2 = fmap::funnel::laplacian_mask(&uy, &ux)?;
            let c1 = fmap::fm::fm_regularized(a.as_ref(), b.as_ref(), m1.as_ref(), opts.fm_mu)?;
            let c2 = fmap::fm::fm_regularized(b.as_ref(), a.as_ref(), m2.as_ref(), opts.fm_mu)?;
            (c1, c2, 0, f64::NAN)
        }
        Method::Cfm => {
            let r = fmap::coupled::cfm(a.as_ref(), b.as_ref(), &opts.cfm, cancel)?;
            if cancel() {
                return Err(MatchError::Cancelled);
            }
            (r.c1, r.c2, r.iterations, r.objective)
        }
        Method::Fmn => {
            let r = fmap::fmn::fmn(a.as_ref(), b.as_ref(), &fmap::fmn::FmnOptions::default())?;
            (r.c1, r.c2, r.iterations, f64::NAN)
        }
    };
    let coupling_initial = fmap::coupling_residual(c1.as_ref(), c2.as_ref());
    seconds.push(("initial_maps", t.elapsed().as_secs_f64()));

    let t = Instant::now();
    let phi = phi_u.as_ref();
    let psi = psi_u.as_ref();
    let no = cancel;
    let (c1, c2, t2s, s2t) = match opts.refine {
        Refinement::None => {
            let t2s = pointmap::pointmap_from_c1(phi_i, psi_i, c1.as_ref());
            let s2t = pointmap::pointmap_from_c2(phi_i, psi_i, c2.as_ref());
            (c1, c2, t2s, s2t)
        }
        Refinement::Zoomout => {
            let zo = ZoomOutOptions { k_final: opts.k, step: 1 };
            let r1 = refine::zoomout(phi, psi, &mass_y, c1.as_ref(), &zo, no)?;
            let r2 = refine::zoomout(psi, phi, &mass_x, c2.as_ref(), &zo, no)?;
            (r1.c1, r2.c1, r1.pi_yx, r2.pi_yx)
        }
        Refinement::Icp => {
            let io = IcpOptions::default();
            let r1 = refine::icp(phi_i, psi_i, &mass_y, c1.as_ref(), &io, no)?;
            let r2 = refine::icp(psi_i, phi_i, &mass_x, c2.as_ref(), &io, no)?;
            (r1.c1, r2.c1, r1.pi_yx, r2.pi_yx)
        }
    };
    seconds.push(("refine_and_pointmaps", t.elapsed().as_secs_f64()));
    let diagnostics = Diagnostics {
        iterations,
        objective,
        coupling_residual_initial: coupling_initial,
        coupling_residual: fmap::coupling_residual(c1.as_ref(), c2.as_ref()),
        descriptors: kept.kept.len(),
    };
    Ok(MatchResult { target_to_source: t2s, source_to_target: s2t, c1, c2, diagnostics, seconds })
}

/// Total area of the shape a basis belongs to (the sum of its mass).
fn area(b: &SpectralBasis) -> f64 {
    b.mass.iter().sum()
}

/// The eigenvectors and mass of the unit-area copy of the shape: `Φ·sqrt(A)` and `D/A`.
fn unit_area_basis(b: &SpectralBasis) -> (Mat<f64>, Vec<f64>) {
    let a = area(b);
    let s = a.sqrt();
    let phi = Mat::from_fn(b.eigenvectors.nrows(), b.eigenvectors.ncols(), |i, j| {
        b.eigenvectors[(i, j)] * s
    });
    (phi, b.mass.iter().map(|m| m / a).collect())
}

fn hstack(a: &Mat<f64>, b: &Mat<f64>) -> Mat<f64> {
    let ka = a.ncols();
    Mat::from_fn(a.nrows(), ka + b.ncols(), |i, j| if j < ka { a[(i, j)] } else { b[(i, j - ka)] })
}
