//! The end-to-end matching pipeline behind `cfm match` (and the service's `/match`):
//! two meshes in, two point maps and the functional maps out.
//!
//! Default stages (measured against pyFM 1.3.1 in `bench/MATCH.md`): Laplacian and
//! eigenbasis of each shape ([`crate::spectral`]), used as unit-area copies; WKS (every 5th of
//! 100 energies; plus landmark wave kernels when landmarks are given, plus user fields), each
//! column D-normalised per shape and projected on the first `k_init` eigenvectors; the
//! initial map by [`Method::Fm`]: the pyFM-style energy with descriptor commutativity and the
//! orientation-preserving term (ALGORITHMS §4.3; operators from
//! [`crate::descriptors::multiplication_operators`] and
//! [`crate::descriptors::orientation_operators`]), pyFM 1.3.1 weight normalisation, L-BFGS;
//! then ZoomOut from `k_init` to `k` (step 1) on 2000 farthest-point samples per shape (started
//! at the vertex farthest from the centroid, so nothing depends on the vertex order) with
//! one full-resolution iteration at `k`; finally both point maps from the refined C1 at full
//! resolution. More samples move the result towards full-resolution ZoomOut (pyFM's
//! pipeline): with the vertex-0 start of sessions 3–6, 1000 → 2000 samples took the FAUST
//! pair's mean error from 0.061 to 0.039, and FAUST-5k, horse and wolf down slightly, but
//! cat/lion up from 0.061 to 0.076; a second full-resolution iteration changed nothing
//! measurable at 2000 samples. Which vertex the samples start from moves single pairs about
//! as much (FAUST 0.039–0.049 over four starts; bench/MATCH.md, session 7).
//!
//! Orientation retry ([`MatchOptions::retry_below`], default 0.5): when the final map's
//! orientation score ([`crate::eval::orientation::map_orientation`]) is below the threshold, i.e.
//! more than a quarter of the target is mapped mirrored, the pipeline runs again from WKS on
//! half the eigenpairs and, when the score is negative (a mirror map), from the first map
//! composed with the source's reflective self-map ([`reflective_self_map`], refined by
//! [`match_bases_from`]); it returns the candidate of highest score. No ground truth is
//! involved. On the data folder it fires on cat/lion (first score 0.29; the half-band map,
//! 0.85, is kept: mean error 0.024) and on the held-out FAUST 012 → BCICP 001 (−0.32; the
//! mirror repair, 0.68, is kept: 0.246 against 0.37 mirrored), and on no other pair, whose
//! default maps score 0.85–0.99 (bench/MATCH.md, session 7).
//!
//! [`Method::Cfm`] (started from the oriented FM maps), [`Method::FmReg`] and [`Method::Fmn`]
//! return two independently computed maps, `target_to_source` from `C1` and
//! `source_to_target` from `C2`.
//!
//! Speed: every exact search after the first is hinted by the previous map
//! ([`pointmap::nearest_rows_hinted`], the same maps bit for bit), and independent coarse
//! tasks run on two threads: the two eigenbases, the two samplings, the two halves of every
//! ZoomOut search ([`pointmap::nearest_rows_two_threads`]) and the two final searches. On the
//! 2-vCPU development VM this took the FAUST match from 1.36–1.83 s to 0.97–1.40 s
//! (interleaved runs, bench/MATCH.md), where faer's own fine-grained rayon split was slower.
//!
//! Conventions: the source is X (basis Φ, n_X×k), the target is Y (Ψ, n_Y×k); `C1` is
//! k_Y×k_X and maps X-coefficients to Y-coefficients, `C2` is k_X×k_Y. `target_to_source[y]`
//! is the source vertex matched to target vertex `y`.

pub mod report;

use std::time::Instant;

use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::descriptors::shot::{self, ShotError, ShotOptions};
use crate::descriptors::{self, DescriptorError, HksOptions, WksOptions};
use crate::fmap::fm::{LapMask, PyFmOptions, PyFmProblem};
use crate::fmap::{self, FmapError};
use crate::mesh::{MeshId, TriMesh};
use crate::pointmap;
use crate::refine::{self, IcpOptions, RefineError, ZoomOutOptions};
use crate::spectral::laplacian::{BasisKey, Laplacian, LaplacianOptions, OperatorError};
use crate::spectral::{self, EigenOptions, SpectralBasis, SpectralError, UnitAreaBasis};

/// How the initial functional maps are computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Functional maps with the pyFM-style energy (ALGORITHMS §4.3): descriptor
    /// preservation, Laplacian and descriptor commutativity and the orientation-preserving
    /// term, minimised by L-BFGS; each direction solved on its own.
    Fm,
    /// Functional maps with the Laplacian-commutativity mask (closed form, §4.2), each
    /// direction solved on its own.
    #[serde(rename = "fm-reg")]
    FmReg,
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

/// Descriptor families of the pipeline. Serialised (and parsed, see
/// [`Descriptors::parse`]) as the lowercase names `wks`, `hks`, `landmarks`, `shot`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Descriptors {
    /// Wave kernel signature (plus landmark wave kernels when landmarks are given).
    Wks,
    /// Heat kernel signature (plus landmark heat kernels when landmarks are given).
    Hks,
    /// Landmark wave kernels only (needs landmarks).
    Landmarks,
    /// SHOT ([`crate::descriptors::shot`], options [`MatchOptions::shot`]) on both meshes, every column
    /// (plus landmark wave kernels when landmarks are given). Extrinsic: it tells left from
    /// right, which the intrinsic signatures cannot.
    Shot,
}

impl Descriptors {
    /// Every family, in documentation order.
    pub const ALL: [Descriptors; 4] =
        [Descriptors::Wks, Descriptors::Hks, Descriptors::Landmarks, Descriptors::Shot];

    /// The lowercase name (the serde and command-line spelling).
    pub fn name(self) -> &'static str {
        match self {
            Descriptors::Wks => "wks",
            Descriptors::Hks => "hks",
            Descriptors::Landmarks => "landmarks",
            Descriptors::Shot => "shot",
        }
    }

    /// Parses a name of [`Descriptors::name`].
    pub fn parse(s: &str) -> Option<Descriptors> {
        Descriptors::ALL.into_iter().find(|d| d.name() == s)
    }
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
    /// For [`Method::Cfm`]: start CFM from the oriented FM maps of [`Method::Fm`] instead of
    /// `cfm.init` (CFM's energy has no orientation term of its own).
    pub cfm_init_oriented: bool,
    /// Descriptor family.
    pub descriptors: Descriptors,
    /// Keep every `descr_step`-th column of the WKS/HKS signature (pyFM `subsample_step`;
    /// SHOT keeps every column).
    pub descr_step: usize,
    /// SHOT settings of [`Descriptors::Shot`] (radius relative to √area, so the descriptor is
    /// scale-invariant).
    pub shot: ShotOptions,
    /// Weights and L-BFGS settings of [`Method::Fm`] (`c00` is set by the pipeline).
    pub pyfm: PyFmOptions,
    /// ZoomOut on this many Euclidean farthest-point samples per shape, with one
    /// full-resolution conversion at the end; 0 = every iteration at full resolution.
    pub zoomout_samples: usize,
    /// ZoomOut size increase per iteration.
    pub zoomout_step: usize,
    /// Full-resolution ZoomOut iterations at the final size `k` after the subsampled ones
    /// (each costs one full nearest-neighbour search per direction).
    pub zoomout_full_iters: usize,
    /// For [`Method::Fm`]: solve and refine both directions independently (true), or only
    /// C1 and derive both point maps from the refined C1 (false: `target_to_source` by R1
    /// for each target vertex, `source_to_target` by R1 for each source vertex, and C2 the
    /// map induced by `source_to_target`).
    pub fm_both_directions: bool,
    /// Extra user descriptor fields `(F, G)`: F is n_source×q, G is n_target×q, appended to
    /// the built-in descriptors (checked: one row per vertex, equal q, all finite).
    pub user_descriptors: Option<(Mat<f64>, Mat<f64>)>,
    /// Final coupled conversion (single-direction FM path): after the point maps from C1 and
    /// the C2 they induce, recompute both point maps by nearest neighbours in the stacked
    /// embeddings `[Ψ, ΨC2ᵀ]` vs `[ΦC1ᵀ, Φ]`, which uses both maps at once.
    pub coupled_final: bool,
    /// Single-direction FM path: ZoomOut at full resolution with point maps updated by descent
    /// on the meshes ([`refine::zoomout_descent`]) instead of the subsampled ZoomOut (then
    /// `zoomout_samples` and `zoomout_full_iters` are not used).
    pub zoomout_descent: bool,
    /// With `zoomout_descent`: the bijective update (both point maps each iteration).
    pub zoomout_bijective: bool,
    /// With `zoomout_descent`: exact point-map searches every this many iterations (0 = only
    /// the first).
    pub zoomout_exact_every: usize,
    /// With `zoomout_descent`: the final point maps by exact searches instead of descent.
    pub zoomout_exact_final: bool,
    /// Subsampled path: run the `zoomout_full_iters` full-resolution iterations with point
    /// maps updated by propagation ([`refine::fixed_size_iterations`]: two exact searches in
    /// all) instead of one exact search per iteration plus two for the final maps.
    pub zoomout_full_propagate: bool,
    /// With `zoomout_full_propagate`: start the full-resolution maps from the nearest
    /// ZoomOut sample instead of exact searches (no full n_X×n_Y search at all).
    pub zoomout_seeded_final: bool,
    /// Subsampled ZoomOut: weight each Y sample's row of the least-squares fit by the mass of
    /// its Voronoi cell ([`refine::zoomout_subsampled_weighted_only`]).
    pub zoomout_weighted: bool,
    /// Subsampled path: when > 0, also run the subsampled ZoomOut with this step and keep,
    /// after one full-resolution iteration of each, the run of lower spectral energy
    /// ([`Diagnostics::spectral_energy`]). 0 = off.
    pub zoomout_alt_step: usize,
    /// Subsampled path: refine C1 and C2 together by the coupled ZoomOut
    /// ([`refine::zoomout_subsampled_coupled`], C2 starting from C1ᵀ) instead of C1 alone.
    pub zoomout_coupled: Option<refine::CoupledForm>,
    /// Eigenpairs the spectral descriptors (WKS, HKS, landmark kernels) are computed from;
    /// 0 (the default) = all k. Fewer eigenpairs give smoother signatures (bench/MATCH.md,
    /// session 6: 50 of 100 fixes the cat/lion pair but flips FAUST).
    pub descr_k: usize,
    /// Orientation retry (the single-direction FM path with ZoomOut, the default): when the
    /// final map's orientation score ([`Diagnostics::orientation`]) is below this value, the
    /// pipeline runs again from descriptors on half the eigenpairs (not for SHOT without
    /// landmarks, which does not depend on them) and, when the score is negative (a mirror
    /// map) and the descriptors are intrinsic (WKS/HKS without landmarks or user fields), from
    /// the first map composed with the source's reflective self-map; the best-oriented map is
    /// kept. The score is 1 − 2·(area fraction mapped mirrored), so 0.5 (the default) retries
    /// when more than a quarter of the target is folded onto its mirror image. Any value ≤ −1
    /// turns the retry off. Like the FM's orientation term, the score takes each mesh's
    /// outward side from [`descriptors::winding_sign`]; for open surfaces whose windings
    /// disagree both are wrong, and the retry should be off. See bench/MATCH.md, session 7.
    pub retry_below: f64,
}

impl Default for MatchOptions {
    fn default() -> Self {
        let mut cfm = fmap::coupled::CfmOptions::default();
        // 80 NCG iterations: measured to reach most of the attainable accuracy at k = q = 100
        // in under 0.3 s (see fmap::coupled).
        cfm.optim.max_iter = 80;
        Self {
            k: 100,
            k_init: 20,
            method: Method::Fm,
            refine: Refinement::Zoomout,
            landmarks: Vec::new(),
            fm_mu: 1e-1,
            cfm,
            cfm_init_oriented: true,
            descriptors: Descriptors::Wks,
            descr_step: 5,
            shot: ShotOptions::default(),
            pyfm: PyFmOptions {
                w_descr: 1e-1,
                w_lap: 1e-3,
                w_dcomm: 1.0,
                w_orient: 1.0,
                canonical_weights: true,
                lap_mask: LapMask::Resolvent { gamma: 0.5 },
                ..PyFmOptions::default()
            },
            zoomout_samples: 2000,
            zoomout_step: 1,
            zoomout_full_iters: 1,
            fm_both_directions: false,
            user_descriptors: None,
            coupled_final: false,
            zoomout_descent: false,
            zoomout_bijective: false,
            zoomout_exact_every: 0,
            zoomout_exact_final: false,
            zoomout_full_propagate: false,
            zoomout_seeded_final: false,
            zoomout_weighted: false,
            zoomout_alt_step: 0,
            zoomout_coupled: None,
            descr_k: 0,
            retry_below: 0.5,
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
    /// SHOT failed on one shape.
    #[error("SHOT on the {which}: {source}")]
    Shot {
        /// "source" or "target".
        which: &'static str,
        /// Cause.
        source: ShotError,
    },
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
    /// A user descriptor field is invalid (wrong row count, non-finite entry, or the two
    /// shapes' fields have different column counts).
    #[error("user descriptors of the {which}: {source}")]
    UserDescriptors {
        /// "source", "target" or "source/target".
        which: &'static str,
        /// Cause.
        source: DescriptorError,
    },
    /// Landmark descriptors were asked for without landmarks.
    #[error("landmark descriptors need at least one landmark pair")]
    NoLandmarks,
    /// A start map handed to [`match_bases_from`] does not fit the meshes.
    #[error("start map: {0}")]
    StartMap(String),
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
    /// The ZoomOut energy of the final maps on the unit-area shapes,
    /// `Σ_y m_y ‖Ψ[y, :k_Y] − (Φ[:, :k_X] C1ᵀ)[π_YX(y)]‖²` (m_y the unit-area lumped mass of
    /// Y): how far `target_to_source` is from being the point map of a k-band functional map.
    /// Needs no ground truth; lower is more consistent.
    pub spectral_energy: f64,
    /// With `zoomout_alt_step`: the spectral energies of the candidate ZoomOut runs after one
    /// full-resolution iteration (configured step first); empty otherwise.
    pub candidate_energies: Vec<f64>,
    /// With `zoomout_alt_step`: the ZoomOut step of the candidate that was kept.
    pub zoomout_step_selected: Option<usize>,
    /// Orientation score of `target_to_source` ([`crate::eval::orientation::map_orientation`]): +1
    /// when every image triangle keeps its orientation, −1 for a mirror (left/right flipped)
    /// map. Needs no ground truth. NaN when every image triangle is degenerate.
    pub orientation: f64,
    /// The candidates of the orientation retry ([`MatchOptions::retry_below`]), the first
    /// run first; empty when the first run's orientation score was not below the threshold.
    pub orientation_retry: Vec<RetryCandidate>,
}

/// Where a candidate of the orientation retry started from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RetryStart {
    /// The first run: the initial map from the descriptors as configured.
    Descriptors,
    /// The initial map from descriptors on half as many eigenpairs (smoother signatures).
    HalfBand,
    /// The first run's map composed with the source's orientation-reversing self-map (the
    /// mirror repair, only when the first run's score is negative).
    Mirrored,
}

/// One candidate of the orientation retry.
#[derive(Debug, Clone, Serialize)]
pub struct RetryCandidate {
    /// Where it started.
    pub start: RetryStart,
    /// Eigenpairs its descriptors were computed from.
    pub descr_k: usize,
    /// Its orientation score (the selection criterion: highest wins).
    pub orientation: f64,
    /// Its spectral energy (reported, not used).
    pub spectral_energy: f64,
    /// Whether it is the returned map.
    pub selected: bool,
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

/// The cache key of the basis [`basis`] computes for the mesh of content hash `mesh`
/// ([`TriMesh::content_hash`]): the default Laplacian options (lumped mass, no mollification).
/// A cache of pipeline bases keys them by this and nothing else.
pub fn basis_key(mesh: MeshId) -> BasisKey {
    let o = LaplacianOptions::default();
    BasisKey { mesh, mass: o.mass, mollify: o.mollify }
}

/// The eigenbasis the pipeline uses for `mesh`: default Laplacian options (cotangent S, lumped
/// mass), `k` pairs, under the key [`basis_key`]`(mesh.content_hash())`. `which` ("source" or
/// "target") names the shape in errors. This is the value a cache may keep and hand to
/// [`match_bases`].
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
    // The two eigenbases on two threads, stopped together.
    let (bx, by) = crate::util::join::join_cancellable(
        cancel,
        |c| basis(source, opts.k, "source", c),
        |c| basis(target, opts.k, "target", c),
        Result::is_err,
    );
    let by = by.unwrap_or(Err(MatchError::Cancelled));
    let (bx, by) = (bx?, by?);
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
    if let Some((f, g)) = &opts.user_descriptors {
        for (which, m, n) in
            [("source", f, source.n_vertices()), ("target", g, target.n_vertices())]
        {
            descriptors::validate_field(m.as_ref(), n)
                .map_err(|source| MatchError::UserDescriptors { which, source })?;
        }
        if f.ncols() != g.ncols() {
            return Err(MatchError::UserDescriptors {
                which: "source/target",
                source: DescriptorError::ColumnMismatch { x: f.ncols(), y: g.ncols() },
            });
        }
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

/// [`check_options`], and that each basis has at least `opts.k` pairs on its mesh's vertices.
fn check_inputs(
    source: &TriMesh,
    target: &TriMesh,
    bx: &SpectralBasis,
    by: &SpectralBasis,
    opts: &MatchOptions,
) -> Result<(), MatchError> {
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
    Ok(())
}

/// The pipeline after the eigenbases: `bx` and `by` are the bases of `source` and `target`
/// (as from [`basis`], possibly cached) with at least `opts.k` pairs each; only their first
/// `opts.k` pairs are used. The result's `seconds` has no "eigenbases" stage; when the
/// orientation retry ([`MatchOptions::retry_below`]) runs, they are the first run's stages plus
/// an "orientation_retry" stage with the time of the extra runs, and the returned maps and
/// diagnostics are those of the kept candidate.
pub fn match_bases(
    source: &TriMesh,
    target: &TriMesh,
    bx: &SpectralBasis,
    by: &SpectralBasis,
    opts: &MatchOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<MatchResult, MatchError> {
    check_inputs(source, target, bx, by, opts)?;
    let (tx, ty);
    let (bx, by) = if bx.k() > opts.k || by.k() > opts.k {
        tx = bx.truncated(opts.k);
        ty = by.truncated(opts.k);
        (&tx, &ty)
    } else {
        (bx, by)
    };
    let first = run_once(source, target, bx, by, opts, None, cancel)?;
    let score = first.diagnostics.orientation;
    let retry_path = opts.method == Method::Fm
        && !opts.fm_both_directions
        && opts.refine == Refinement::Zoomout
        && !opts.zoomout_descent;
    if !retry_path || !(score < opts.retry_below) {
        return Ok(first);
    }
    let t = Instant::now();
    let band = if opts.descr_k == 0 || opts.descr_k >= opts.k { opts.k } else { opts.descr_k };
    let mut candidates = vec![(RetryStart::Descriptors, band, first)];
    // SHOT alone does not depend on the eigenpairs: a half-band run would repeat the first.
    let spectral = opts.descriptors != Descriptors::Shot || !opts.landmarks.is_empty();
    if spectral && band / 2 >= 2 {
        let alt = MatchOptions { descr_k: band / 2, ..opts.clone() };
        let r = run_once(source, target, bx, by, &alt, None, cancel)?;
        candidates.push((RetryStart::HalfBand, band / 2, r));
    }
    if score < 0.0 && mirror_repair_applies(opts) {
        let s = reflective_self_map(source, bx, opts, cancel)?;
        let t2s0: Vec<u32> =
            candidates[0].2.target_to_source.iter().map(|&x| s[x as usize]).collect();
        let r = run_once(source, target, bx, by, opts, Some(&t2s0), cancel)?;
        candidates.push((RetryStart::Mirrored, band, r));
    }
    // The best-oriented candidate; the first one on ties, NaN never wins.
    let mut best = 0;
    for (i, c) in candidates.iter().enumerate() {
        if c.2.diagnostics.orientation > candidates[best].2.diagnostics.orientation {
            best = i;
        }
    }
    let report: Vec<RetryCandidate> = candidates
        .iter()
        .enumerate()
        .map(|(i, (start, descr_k, r))| RetryCandidate {
            start: *start,
            descr_k: *descr_k,
            orientation: r.diagnostics.orientation,
            spectral_energy: r.diagnostics.spectral_energy,
            selected: i == best,
        })
        .collect();
    let mut seconds = candidates[0].2.seconds.clone();
    seconds.push(("orientation_retry", t.elapsed().as_secs_f64()));
    let mut chosen = candidates.swap_remove(best).2;
    chosen.diagnostics.orientation_retry = report;
    chosen.seconds = seconds;
    Ok(chosen)
}

/// Whether the mirror repair of [`match_bases`] may run: WKS or HKS only (intrinsic, so the
/// same on a shape and its mirror image), no landmarks and no user fields (which would tie the
/// self-map to the identity).
fn mirror_repair_applies(opts: &MatchOptions) -> bool {
    matches!(opts.descriptors, Descriptors::Wks | Descriptors::Hks)
        && opts.landmarks.is_empty()
        && opts.user_descriptors.is_none()
}

/// An orientation-reversing self-map S of `mesh` (`s[i]` is the vertex matched to vertex `i`
/// under the shape's intrinsic reflective symmetry, e.g. left ↔ right on a human; length
/// n_vertices), found without landmarks: the pyFM-style FM from the shape to itself at
/// `opts.k_init` with its WKS/HKS (`opts.descriptors`; landmarks and user fields are ignored,
/// they would tie the map to the identity) on both sides and the orientation term reversed
/// (the second copy's orientation operators negated, so the identity is penalised and a
/// reflection preferred), refined by the subsampled ZoomOut to `opts.k`, then one
/// full-resolution search. `basis` is the shape's basis as from [`basis`] with at least
/// `opts.k` pairs. A shape without a reflective symmetry gets the least distorted
/// orientation-reversing map the energy finds; its [`crate::eval::orientation::map_orientation`]
/// against the shape itself says how mirror-like it is.
///
/// # Errors
/// [`MatchError::InvalidK`] when k_init or k does not fit, and the descriptor and solver errors
/// of the pipeline.
pub fn reflective_self_map(
    mesh: &TriMesh,
    basis: &SpectralBasis,
    opts: &MatchOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<Vec<u32>, MatchError> {
    let max = spectral::max_k(mesh.n_vertices()).min(basis.k());
    if opts.k_init < 2 || opts.k_init > opts.k || opts.k > max {
        return Err(MatchError::InvalidK { k_init: opts.k_init, k: opts.k, max });
    }
    let opts = &MatchOptions {
        landmarks: Vec::new(),
        user_descriptors: None,
        descriptors: match opts.descriptors {
            Descriptors::Hks => Descriptors::Hks,
            _ => Descriptors::Wks,
        },
        ..opts.clone()
    };
    let owned;
    let bx = if basis.k() > opts.k {
        owned = basis.truncated(opts.k);
        &owned
    } else {
        basis
    };
    let source = mesh;
    let u = UnitAreaBasis::new(bx);
    let mass_x = &u.mass;
    let ki = opts.k_init;
    let phi_i = u.phi(ki);
    let band;
    let bd = if opts.descr_k > 0 && opts.descr_k < bx.k() {
        band = bx.truncated(opts.descr_k);
        &band
    } else {
        bx
    };
    let f = spectral_signature(bd, opts)?.ok_or(MatchError::NoLandmarks)?;
    let coef = descriptors::coefficients(&u, &u, f.clone(), f, ki)?;
    let a = coef.a;
    let ux = &u.eigenvalues[..ki];
    let po = PyFmOptions { c00: 1.0, w_orient: opts.pyfm.w_orient.max(1.0), ..opts.pyfm.clone() };
    let (dops, rops) = fm_operators(source, phi_i, mass_x, coef.f.as_ref(), po.w_orient)?;
    let reversed: Vec<Mat<f64>> =
        rops.iter().map(|m| Mat::from_fn(m.nrows(), m.ncols(), |i, j| -m[(i, j)])).collect();
    let p = PyFmProblem {
        a: a.as_ref(),
        b: a.as_ref(),
        evals_x: ux,
        evals_y: ux,
        descr_ops_x: &dops,
        descr_ops_y: &dops,
        orient_ops_x: &rops,
        orient_ops_y: &reversed,
    };
    let c_init = fmap::fm::fm_pyfm(p, &po, cancel)?.c;
    let phi = u.eigenvectors.as_ref();
    let ns = opts.zoomout_samples.max(opts.k);
    let sx = samples(source.vertices(), ns);
    let zo = ZoomOutOptions { k_final: opts.k, step: opts.zoomout_step.max(1) };
    let c = refine::zoomout_subsampled_only(phi, phi, c_init.as_ref(), &sx, &sx, &zo, cancel)?.c1;
    pointmap_maybe_hinted(phi, phi, c.as_ref(), None, cancel)
}

/// The pipeline's refinement from a given correspondence instead of descriptors: the
/// functional map (k_init×k_init) of `start` (for each target vertex a source vertex, length
/// n_target) is refined as [`match_bases`] refines its initial map (the single-direction
/// path: `opts.method`, the descriptors and the orientation retry are not used). With the
/// default options this is the mirror repair's second half.
///
/// # Errors
/// [`MatchError::StartMap`] when `start` has the wrong length or an out-of-range entry, and
/// the errors of [`match_bases`].
pub fn match_bases_from(
    source: &TriMesh,
    target: &TriMesh,
    bx: &SpectralBasis,
    by: &SpectralBasis,
    start: &[u32],
    opts: &MatchOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<MatchResult, MatchError> {
    let (nx, ny) = (source.n_vertices(), target.n_vertices());
    if start.len() != ny {
        return Err(MatchError::StartMap(format!(
            "{} entries for a target of {ny} vertices",
            start.len()
        )));
    }
    if let Some((y, &x)) = start.iter().enumerate().find(|(_, x)| **x as usize >= nx) {
        return Err(MatchError::StartMap(format!(
            "entry {y} is source vertex {x}, but the source has {nx} vertices"
        )));
    }
    let opts = &MatchOptions {
        method: Method::Fm,
        fm_both_directions: false,
        refine: Refinement::Zoomout,
        zoomout_descent: false,
        ..opts.clone()
    };
    check_inputs(source, target, bx, by, opts)?;
    let (bx, by) = (&bx.truncated(opts.k), &by.truncated(opts.k));
    run_once(source, target, bx, by, opts, Some(start), cancel)
}

/// One pass of the pipeline (see [`match_bases`]): from the descriptors' initial maps, or, when
/// `start` is given (one source vertex per target vertex), from that point map's functional
/// map at size k_init.
fn run_once(
    source: &TriMesh,
    target: &TriMesh,
    bx: &SpectralBasis,
    by: &SpectralBasis,
    opts: &MatchOptions,
    start: Option<&[u32]>,
    cancel: &dyn Fn() -> bool,
) -> Result<MatchResult, MatchError> {
    let mut seconds = Vec::new();

    // Everything below works on unit-area copies (ALGORITHMS §1.1): Φ·sqrt(A_X), D_X/A_X and
    // the same on Y, so that C1 is orthogonal for an isometry whatever the two shapes' units,
    // and the spectral embeddings of both shapes have the same scale for nearest neighbours.
    let t = Instant::now();
    let (ux, uy) = (UnitAreaBasis::new(bx), UnitAreaBasis::new(by));
    let (phi_u, mass_x) = (&ux.eigenvectors, &ux.mass);
    let (psi_u, mass_y) = (&uy.eigenvectors, &uy.mass);
    let ki = opts.k_init;
    let phi_i = ux.phi(ki);
    let psi_i = uy.phi(ki);
    let InitialMaps { c1, c2, iterations, objective, descriptors: n_descriptors } = match start {
        // A given target→source map: its functional map at size k_init (C2 = C1ᵀ, only the
        // single-direction path takes this start).
        Some(t2s0) => {
            let c1 = pointmap::fmap_from_pointmap(phi_i, psi_i, &mass_y, t2s0);
            let c2 = c1.transpose().to_owned();
            seconds.push(("initial_maps", t.elapsed().as_secs_f64()));
            InitialMaps { c1, c2, iterations: 0, objective: f64::NAN, descriptors: 0 }
        }
        None => initial_maps(source, target, bx, by, (&ux, &uy), opts, &mut seconds, cancel)?,
    };
    let coupling_initial = fmap::coupling_residual(c1.as_ref(), c2.as_ref());

    let t = Instant::now();
    let phi = phi_u.as_ref();
    let psi = psi_u.as_ref();
    let no = cancel;
    let single = opts.method == Method::Fm && !opts.fm_both_directions;
    let mut energies: Vec<f64> = Vec::new();
    let mut selected_step: Option<usize> = None;
    let (c1, c2, t2s, s2t) = match opts.refine {
        Refinement::Zoomout if single && opts.zoomout_descent => {
            let adj_x = refine::Adjacency::from_faces(source.n_vertices(), source.faces());
            let adj_y = refine::Adjacency::from_faces(target.n_vertices(), target.faces());
            let zo = refine::DescentZoomOutOptions {
                zoomout: ZoomOutOptions { k_final: opts.k, step: opts.zoomout_step.max(1) },
                bijective: opts.zoomout_bijective,
                exact_every: opts.zoomout_exact_every,
            };
            let r = refine::zoomout_descent(
                phi,
                psi,
                &mass_x,
                &mass_y,
                &adj_x,
                &adj_y,
                c1.as_ref(),
                &zo,
                no,
            )?;
            let (t2s, s2t) = if opts.zoomout_exact_final {
                pointmaps_from_one(phi, psi, r.c1.as_ref(), cancel)?
            } else {
                (r.pi_yx, r.pi_xy)
            };
            let c2 = pointmap::fmap_from_pointmap(psi, phi, &mass_x, &s2t);
            (r.c1, c2, t2s, s2t)
        }
        Refinement::Zoomout if single => {
            let ns = if opts.zoomout_samples > 0 { opts.zoomout_samples.max(opts.k) } else { 0 };
            let (sx, sy) = crate::util::join::join(
                || samples(source.vertices(), ns),
                || samples(target.vertices(), ns),
            );
            let c1_init = c1;
            // The plain subsampled ZoomOut from C1_init with a given step.
            let sample_zoomout = |step: usize| {
                let zo = ZoomOutOptions { k_final: opts.k, step };
                refine::zoomout_subsampled_only(phi, psi, c1_init.as_ref(), &sx, &sy, &zo, no)
            };
            // `seed`: for each Y vertex a guess of its X match (the match of its nearest Y
            // sample), the hint of the first full-resolution search.
            let (c1, seed) = if opts.zoomout_samples > 0 {
                let zo = ZoomOutOptions { k_final: opts.k, step: opts.zoomout_step.max(1) };
                if let Some(form) = opts.zoomout_coupled {
                    let c2_init = c1_init.transpose().to_owned();
                    let r = refine::zoomout_subsampled_coupled(
                        phi,
                        psi,
                        c1_init.as_ref(),
                        c2_init.as_ref(),
                        &sx,
                        &sy,
                        &zo,
                        form,
                        no,
                    )?;
                    (r.0, None)
                } else {
                    let r = if opts.zoomout_weighted {
                        let wy = refine::sample_cell_masses(target.vertices(), &mass_y, &sy);
                        refine::zoomout_subsampled_weighted_only(
                            phi,
                            psi,
                            c1_init.as_ref(),
                            &sx,
                            &sy,
                            &wy,
                            &zo,
                            no,
                        )?
                    } else {
                        sample_zoomout(opts.zoomout_step.max(1))?
                    };
                    let seed = seed_from_samples(target.vertices(), &sx, &sy, &r.sample_map);
                    (r.c1, Some(seed))
                }
            } else {
                let zo = ZoomOutOptions { k_final: opts.k, step: opts.zoomout_step.max(1) };
                (refine::zoomout(phi, psi, &mass_y, c1_init.as_ref(), &zo, no)?.c1, None)
            };
            if opts.zoomout_full_propagate {
                let adj_x = refine::Adjacency::from_faces(source.n_vertices(), source.faces());
                let adj_y = refine::Adjacency::from_faces(target.n_vertices(), target.faces());
                let r = refine::fixed_size_iterations(
                    phi,
                    psi,
                    &mass_y,
                    &adj_x,
                    &adj_y,
                    c1.as_ref(),
                    opts.zoomout_full_iters,
                    if opts.zoomout_seeded_final && ns > 0 {
                        Some((&sx[..], &sy[..]))
                    } else {
                        None
                    },
                    no,
                )?;
                let c2 = pointmap::fmap_from_pointmap(psi, phi, &mass_x, &r.pi_xy);
                (r.c1, c2, r.pi_yx, r.pi_xy)
            } else {
                // One full-resolution ZoomOut iteration at size k: π_YX = R1(C1), then C1 from π
                // (the search hinted by the previous π_YX or the sample seed, when there is one).
                let full_iteration = |c: &Mat<f64>,
                                      hint: Option<&[u32]>|
                 -> Result<(Vec<u32>, Mat<f64>), MatchError> {
                    let pi = pointmap_maybe_hinted(phi, psi, c.as_ref(), hint, cancel)?;
                    let c_next = pointmap::fmap_from_pointmap(phi, psi, &mass_y, &pi);
                    Ok((pi, c_next))
                };
                let mut last_pi = seed;
                let mut c1 = c1;
                let mut full_iters = opts.zoomout_full_iters;
                if opts.zoomout_alt_step > 0 && ns > 0 && full_iters > 0 {
                    // Two subsampled ZoomOut runs (the configured step and the alternative);
                    // after one full-resolution iteration each, keep the one of lower spectral
                    // energy (no ground truth involved).
                    let c1_alt = sample_zoomout(opts.zoomout_alt_step)?;
                    let (pi_a, c_a) = full_iteration(&c1, last_pi.as_deref())?;
                    let (pi_b, c_b) = full_iteration(&c1_alt.c1, None)?;
                    let e_a = spectral_energy(phi, psi, &mass_y, c_a.as_ref(), &pi_a);
                    let e_b = spectral_energy(phi, psi, &mass_y, c_b.as_ref(), &pi_b);
                    energies = vec![e_a, e_b];
                    (c1, selected_step, last_pi) = if e_b < e_a {
                        (c_b, Some(opts.zoomout_alt_step), Some(pi_b))
                    } else {
                        (c_a, Some(opts.zoomout_step.max(1)), Some(pi_a))
                    };
                    full_iters -= 1;
                }
                for _ in 0..full_iters {
                    let (pi, c_next) = full_iteration(&c1, last_pi.as_deref())?;
                    (c1, last_pi) = (c_next, Some(pi));
                }
                let (t2s, s2t) = match &last_pi {
                    Some(h) => pointmaps_from_one_hinted(
                        phi,
                        psi,
                        c1.as_ref(),
                        h,
                        source.vertices(),
                        cancel,
                    )?,
                    None => pointmaps_from_one(phi, psi, c1.as_ref(), cancel)?,
                };
                let c2 = pointmap::fmap_from_pointmap(psi, phi, &mass_x, &s2t);
                if opts.coupled_final {
                    let (t2s, s2t) = coupled_pointmaps(phi, psi, c1.as_ref(), c2.as_ref(), cancel)?;
                    let c2 = pointmap::fmap_from_pointmap(psi, phi, &mass_x, &s2t);
                    let c1 = pointmap::fmap_from_pointmap(phi, psi, &mass_y, &t2s);
                    (c1, c2, t2s, s2t)
                } else {
                    (c1, c2, t2s, s2t)
                }
            }
        }
        Refinement::None if single => {
            let (t2s, s2t) = pointmaps_from_one(phi_i, psi_i, c1.as_ref(), cancel)?;
            (c1, c2, t2s, s2t)
        }
        Refinement::None => {
            let (t2s, s2t) = both_pointmaps(phi_i, psi_i, c1.as_ref(), c2.as_ref(), cancel)?;
            (c1, c2, t2s, s2t)
        }
        Refinement::Zoomout if opts.zoomout_samples > 0 => {
            let zo = ZoomOutOptions { k_final: opts.k, step: opts.zoomout_step.max(1) };
            let ns = opts.zoomout_samples.max(opts.k);
            let sx = samples(source.vertices(), ns);
            let sy = samples(target.vertices(), ns);
            let r1 = refine::zoomout_subsampled_only(phi, psi, c1.as_ref(), &sx, &sy, &zo, no)?.c1;
            let r2 = refine::zoomout_subsampled_only(psi, phi, c2.as_ref(), &sy, &sx, &zo, no)?.c1;
            let (t2s, s2t) = both_pointmaps(phi, psi, r1.as_ref(), r2.as_ref(), cancel)?;
            (r1, r2, t2s, s2t)
        }
        Refinement::Zoomout => {
            let zo = ZoomOutOptions { k_final: opts.k, step: opts.zoomout_step.max(1) };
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
    let spectral_energy =
        spectral_energy(phi_u.as_ref(), psi_u.as_ref(), &mass_y, c1.as_ref(), &t2s);
    let diagnostics = Diagnostics {
        spectral_energy,
        candidate_energies: energies,
        zoomout_step_selected: selected_step,
        orientation: crate::eval::orientation::map_orientation(source, target, &t2s),
        iterations,
        objective,
        coupling_residual_initial: coupling_initial,
        coupling_residual: fmap::coupling_residual(c1.as_ref(), c2.as_ref()),
        descriptors: n_descriptors,
        orientation_retry: Vec::new(),
    };
    Ok(MatchResult { target_to_source: t2s, source_to_target: s2t, c1, c2, diagnostics, seconds })
}

/// The initial maps of [`match_bases`] and their solver figures.
struct InitialMaps {
    c1: Mat<f64>,
    c2: Mat<f64>,
    iterations: usize,
    objective: f64,
    descriptors: usize,
}

/// Descriptors, their projections and the initial maps (k_init×k_init) by `opts.method`; pushes
/// the "descriptors" and "initial_maps" stage times.
#[allow(clippy::too_many_arguments)]
fn initial_maps(
    source: &TriMesh,
    target: &TriMesh,
    bx: &SpectralBasis,
    by: &SpectralBasis,
    (unit_x, unit_y): (&UnitAreaBasis, &UnitAreaBasis),
    opts: &MatchOptions,
    seconds: &mut Vec<(&'static str, f64)>,
    cancel: &dyn Fn() -> bool,
) -> Result<InitialMaps, MatchError> {
    let ki = opts.k_init;
    let (phi_i, psi_i) = (unit_x.phi(ki), unit_y.phi(ki));
    let (mass_x, mass_y) = (&unit_x.mass[..], &unit_y.mass[..]);
    let t = Instant::now();
    let (f, g) = descriptor_fields(source, target, bx, by, opts)?;
    let kept = descriptors::coefficients(unit_x, unit_y, f, g, ki)?;
    let (a, b) = (&kept.a, &kept.b);
    seconds.push(("descriptors", t.elapsed().as_secs_f64()));

    let t = Instant::now();
    let ux = &unit_x.eigenvalues[..ki];
    let uy = &unit_y.eigenvalues[..ki];
    let c00 = (phi_i[(0, 0)] * psi_i[(0, 0)]).signum();
    let oriented_fm =
        |cancel: &dyn Fn() -> bool| -> Result<(Mat<f64>, Mat<f64>, usize), MatchError> {
            // The descriptor-commutativity and orientation operators of one shape; the two
            // shapes' run on two threads.
            let w = opts.pyfm.w_orient;
            let (ops_x, ops_y) = crate::util::join::join(
                || fm_operators(source, phi_i, mass_x, kept.f.as_ref(), w),
                || fm_operators(target, psi_i, mass_y, kept.g.as_ref(), w),
            );
            let ((dox, rox), (doy, roy)) = (ops_x?, ops_y?);
            let po = PyFmOptions { c00, ..opts.pyfm.clone() };
            let p1 = PyFmProblem {
                a: a.as_ref(),
                b: b.as_ref(),
                evals_x: ux,
                evals_y: uy,
                descr_ops_x: &dox,
                descr_ops_y: &doy,
                orient_ops_x: &rox,
                orient_ops_y: &roy,
            };
            let r1 = fmap::fm::fm_pyfm(p1, &po, cancel)?;
            if !opts.fm_both_directions && opts.method == Method::Fm {
                let c2 = r1.c.transpose().to_owned();
                return Ok((r1.c, c2, r1.report.iterations));
            }
            let p2 = PyFmProblem {
                a: b.as_ref(),
                b: a.as_ref(),
                evals_x: uy,
                evals_y: ux,
                descr_ops_x: &doy,
                descr_ops_y: &dox,
                orient_ops_x: &roy,
                orient_ops_y: &rox,
            };
            let r2 = fmap::fm::fm_pyfm(p2, &po, cancel)?;
            if cancel() {
                return Err(MatchError::Cancelled);
            }
            Ok((r1.c, r2.c, r1.report.iterations + r2.report.iterations))
        };
    let (c1, c2, iterations, objective) = match opts.method {
        Method::Fm => {
            let (c1, c2, it) = oriented_fm(cancel)?;
            (c1, c2, it, f64::NAN)
        }
        Method::FmReg => {
            let m1 = fmap::funnel::laplacian_mask(ux, uy)?;
            let m2 = fmap::funnel::laplacian_mask(uy, ux)?;
            let c1 = fmap::fm::fm_regularized(a.as_ref(), b.as_ref(), m1.as_ref(), opts.fm_mu)?;
            let c2 = fmap::fm::fm_regularized(b.as_ref(), a.as_ref(), m2.as_ref(), opts.fm_mu)?;
            (c1, c2, 0, f64::NAN)
        }
        Method::Cfm => {
            let mut co = opts.cfm.clone();
            let mut it0 = 0;
            if opts.cfm_init_oriented {
                let (c1, c2, it) = oriented_fm(cancel)?;
                it0 = it;
                co.init = fmap::coupled::CfmInit::Given { c1, c2 };
            }
            let r = fmap::coupled::cfm(a.as_ref(), b.as_ref(), &co, cancel)?;
            if cancel() {
                return Err(MatchError::Cancelled);
            }
            (r.c1, r.c2, it0 + r.iterations, r.objective)
        }
        Method::Fmn => {
            let r = fmap::fmn::fmn(a.as_ref(), b.as_ref(), &fmap::fmn::FmnOptions::default())?;
            (r.c1, r.c2, r.iterations, f64::NAN)
        }
    };
    seconds.push(("initial_maps", t.elapsed().as_secs_f64()));
    Ok(InitialMaps { c1, c2, iterations, objective, descriptors: kept.q() })
}

/// The descriptor fields F (n_X×q) and G (n_Y×q) chosen by `opts.descriptors`, every
/// `opts.descr_step`-th column of the full-spectrum signature, plus (or only, for
/// [`Descriptors::Landmarks`]) the landmark kernels; for [`Descriptors::Shot`] every SHOT
/// column of each mesh.
fn descriptor_fields(
    source: &TriMesh,
    target: &TriMesh,
    bx: &SpectralBasis,
    by: &SpectralBasis,
    opts: &MatchOptions,
) -> Result<(Mat<f64>, Mat<f64>), MatchError> {
    let (tx, ty);
    let (bx, by) = if opts.descr_k > 0 && opts.descr_k < bx.k().min(by.k()) {
        tx = bx.truncated(opts.descr_k);
        ty = by.truncated(opts.descr_k);
        (&tx, &ty)
    } else {
        (bx, by)
    };
    let lx: Vec<usize> = opts.landmarks.iter().map(|p| p.0).collect();
    let ly: Vec<usize> = opts.landmarks.iter().map(|p| p.1).collect();
    let (mut f, mut g) = match opts.descriptors {
        Descriptors::Wks | Descriptors::Hks => {
            (spectral_signature(bx, opts)?, spectral_signature(by, opts)?)
        }
        Descriptors::Landmarks => {
            if opts.landmarks.is_empty() {
                return Err(MatchError::NoLandmarks);
            }
            (None, None)
        }
        Descriptors::Shot => {
            // shot() splits its rows over every core itself.
            let fx = shot::shot(source, &opts.shot)
                .map_err(|source| MatchError::Shot { which: "source", source })?;
            let fy = shot::shot(target, &opts.shot)
                .map_err(|source| MatchError::Shot { which: "target", source })?;
            (Some(fx), Some(fy))
        }
    };
    if !opts.landmarks.is_empty() {
        let (lf, lg) = match opts.descriptors {
            Descriptors::Hks => (
                descriptors::landmark_hks(bx, &lx, &HksOptions::landmarks())?,
                descriptors::landmark_hks(by, &ly, &HksOptions::landmarks())?,
            ),
            _ => (
                descriptors::landmark_wks(bx, &lx, &WksOptions::landmarks())?,
                descriptors::landmark_wks(by, &ly, &WksOptions::landmarks())?,
            ),
        };
        f = Some(match f {
            Some(f) => hstack(&f, &lf),
            None => lf,
        });
        g = Some(match g {
            Some(g) => hstack(&g, &lg),
            None => lg,
        });
    }
    if let Some((uf, ug)) = &opts.user_descriptors {
        f = Some(match f {
            Some(f) => hstack(&f, uf),
            None => uf.clone(),
        });
        g = Some(match g {
            Some(g) => hstack(&g, ug),
            None => ug.clone(),
        });
    }
    match (f, g) {
        (Some(f), Some(g)) => Ok((f, g)),
        _ => Err(MatchError::NoLandmarks),
    }
}

/// The WKS or HKS of `opts.descriptors` on every eigenpair of `b` (the caller truncates it to
/// `opts.descr_k`), every `opts.descr_step`-th column (n×q); `None` for the other families.
fn spectral_signature(
    b: &SpectralBasis,
    opts: &MatchOptions,
) -> Result<Option<Mat<f64>>, MatchError> {
    let m = match opts.descriptors {
        Descriptors::Wks => descriptors::wks(b, &WksOptions::default())?,
        Descriptors::Hks => descriptors::hks(b, &HksOptions::default())?,
        _ => return Ok(None),
    };
    let cols: Vec<usize> = (0..m.ncols()).step_by(opts.descr_step.max(1)).collect();
    Ok(Some(Mat::from_fn(m.nrows(), cols.len(), |i, j| m[(i, cols[j])])))
}

/// Both point maps from one C1 (k_Y×k_X): `target_to_source[y] = argmin_x ‖Ψ[y] −
/// (ΦC1ᵀ)[x]‖` and `source_to_target[x] = argmin_y ‖(ΦC1ᵀ)[x] − Ψ[y]‖` (R1 both ways), the
/// two searches on two threads.
fn pointmaps_from_one(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c1: MatRef<'_, f64>,
    cancel: &dyn Fn() -> bool,
) -> Result<(Vec<u32>, Vec<u32>), MatchError> {
    let (ky, kx) = (c1.nrows(), c1.ncols());
    let psi = psi.subcols(0, ky);
    let mut emb = Mat::<f64>::zeros(phi.nrows(), ky);
    faer::linalg::matmul::matmul(
        emb.as_mut(),
        faer::Accum::Replace,
        phi.subcols(0, kx),
        c1.transpose(),
        1.0,
        faer::Par::Seq,
    );
    let emb = emb.as_ref();
    two_searches(
        cancel,
        |c| pointmap::nearest_rows_cancellable(psi, emb, c),
        |c| pointmap::nearest_rows_cancellable(emb, psi, c),
    )
}

/// As [`pointmaps_from_one`], with `hint_t2s` (one X vertex per Y vertex, e.g. the previous
/// iteration's π_YX) as the hint of the target→source search and its inverse
/// ([`inverse_hint`]) as the hint of the other one. The same maps as [`pointmaps_from_one`].
fn pointmaps_from_one_hinted(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c1: MatRef<'_, f64>,
    hint_t2s: &[u32],
    points_x: &[[f64; 3]],
    cancel: &dyn Fn() -> bool,
) -> Result<(Vec<u32>, Vec<u32>), MatchError> {
    let (ky, kx) = (c1.nrows(), c1.ncols());
    let psi = psi.subcols(0, ky);
    let emb: Mat<f64> = phi.subcols(0, kx) * c1.transpose();
    let emb = emb.as_ref();
    let hint_s2t = inverse_hint(points_x, hint_t2s);
    two_searches(
        cancel,
        |c| pointmap::nearest_rows_hinted_cancellable(psi, emb, hint_t2s, c),
        |c| pointmap::nearest_rows_hinted_cancellable(emb, psi, &hint_s2t, c),
    )
}

/// π_YX = R1(`c1`), by a hinted search when `hint` is given (the same map either way), on two
/// threads ([`pointmap::nearest_rows_two_threads`]).
fn pointmap_maybe_hinted(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c1: MatRef<'_, f64>,
    hint: Option<&[u32]>,
    cancel: &dyn Fn() -> bool,
) -> Result<Vec<u32>, MatchError> {
    let (ky, kx) = (c1.nrows(), c1.ncols());
    let emb: Mat<f64> = phi.subcols(0, kx) * c1.transpose();
    pointmap::nearest_rows_two_threads(psi.subcols(0, ky), emb.as_ref(), hint, cancel)
        .ok_or(MatchError::Cancelled)
}

/// For each Y vertex, the X match of its nearest Y sample (Euclidean, in 3D): `sample_map`
/// holds, for each entry of `sy`, an index into `sx`. A guess, used only as a search hint.
fn seed_from_samples(
    points_y: &[[f64; 3]],
    sx: &[u32],
    sy: &[u32],
    sample_map: &[u32],
) -> Vec<u32> {
    let centres: Vec<[f64; 3]> = sy.iter().map(|&v| points_y[v as usize]).collect();
    let owner = pointmap::nearest_3d(&centres, points_y);
    owner.iter().map(|&s| sx[sample_map[s as usize] as usize]).collect()
}

/// A guess of π_XY from π_YX (`pi_yx`: one X vertex per Y vertex; `points_x`: the X vertices):
/// an X vertex hit by π_YX gets the first Y vertex that hits it, any other the guess of the
/// nearest hit X vertex (Euclidean, in 3D). Used only as a search hint.
fn inverse_hint(points_x: &[[f64; 3]], pi_yx: &[u32]) -> Vec<u32> {
    let mut inv = vec![u32::MAX; points_x.len()];
    for (y, &x) in pi_yx.iter().enumerate() {
        if inv[x as usize] == u32::MAX {
            inv[x as usize] = y as u32;
        }
    }
    let hit: Vec<u32> =
        (0..points_x.len() as u32).filter(|&x| inv[x as usize] != u32::MAX).collect();
    let missing: Vec<usize> = (0..points_x.len()).filter(|&x| inv[x] == u32::MAX).collect();
    if !missing.is_empty() && !hit.is_empty() {
        let centres: Vec<[f64; 3]> = hit.iter().map(|&x| points_x[x as usize]).collect();
        let queries: Vec<[f64; 3]> = missing.iter().map(|&x| points_x[x]).collect();
        let owner = pointmap::nearest_3d(&centres, &queries);
        for (&x, &o) in missing.iter().zip(&owner) {
            inv[x] = inv[hit[o as usize] as usize];
        }
    }
    for v in &mut inv {
        if *v == u32::MAX {
            *v = 0;
        }
    }
    inv
}

/// Both point maps by nearest neighbours in stacked embeddings: rows `[Ψ[y], (ΨC2ᵀ)[y]]` of
/// Y against rows `[(ΦC1ᵀ)[x], Φ[x]]` of X (`c1` k_Y×k_X, `c2` k_X×k_Y), for each y and for
/// each x, on two threads.
fn coupled_pointmaps(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c1: MatRef<'_, f64>,
    c2: MatRef<'_, f64>,
    cancel: &dyn Fn() -> bool,
) -> Result<(Vec<u32>, Vec<u32>), MatchError> {
    let (ky, kx) = (c1.nrows(), c1.ncols());
    let (phi, psi) = (phi.subcols(0, kx), psi.subcols(0, ky));
    let ex: Mat<f64> = phi * c1.transpose();
    let ey: Mat<f64> = psi * c2.transpose();
    let sx = Mat::from_fn(
        phi.nrows(),
        ky + kx,
        |i, j| if j < ky { ex[(i, j)] } else { phi[(i, j - ky)] },
    );
    let sy = Mat::from_fn(
        psi.nrows(),
        ky + kx,
        |i, j| if j < ky { psi[(i, j)] } else { ey[(i, j - ky)] },
    );
    let (sx, sy) = (sx.as_ref(), sy.as_ref());
    two_searches(
        cancel,
        |c| pointmap::nearest_rows_cancellable(sy, sx, c),
        |c| pointmap::nearest_rows_cancellable(sx, sy, c),
    )
}

/// Both point maps at full resolution: `target_to_source` by R1 from `c1` (for each y) and
/// `source_to_target` by R1 from `c2` with the bases swapped (for each x), the two searches
/// run on two threads.
fn both_pointmaps(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c1: MatRef<'_, f64>,
    c2: MatRef<'_, f64>,
    cancel: &dyn Fn() -> bool,
) -> Result<(Vec<u32>, Vec<u32>), MatchError> {
    two_searches(
        cancel,
        |c| pointmap::pointmap_from_c1_cancellable(phi, psi, c1, c),
        |c| pointmap::pointmap_from_c1_cancellable(psi, phi, c2, c),
    )
}

/// Runs two cancellable nearest-neighbour searches, `first` here and `second` on a scoped
/// thread, and returns `(first, second)`. `cancel` is polled by `first`; when it fires (or
/// `first` gives up) a shared flag stops `second` too, so neither outlives the request.
fn two_searches(
    cancel: &dyn Fn() -> bool,
    first: impl FnOnce(&dyn Fn() -> bool) -> Option<Vec<u32>>,
    second: impl FnOnce(&dyn Fn() -> bool) -> Option<Vec<u32>> + Send,
) -> Result<(Vec<u32>, Vec<u32>), MatchError> {
    let (a, b) = crate::util::join::join_cancellable(cancel, first, second, Option::is_none);
    match (a, b.flatten()) {
        (Some(a), Some(b)) => Ok((a, b)),
        _ => Err(MatchError::Cancelled),
    }
}

/// The spectral energy ([`Diagnostics::spectral_energy`]) of a point map `pi_yx` (one X
/// vertex per Y vertex) under `c1` (k_Y×k_X, at most the bases' sizes), from the eigenbases of
/// X and Y as [`basis`] computes them; the unit-area scaling is applied here.
///
/// # Panics
/// If `pi_yx` does not have one in-range entry per row of `by`, or `c1` is larger than the
/// bases.
pub fn spectral_energy_of(
    bx: &SpectralBasis,
    by: &SpectralBasis,
    c1: MatRef<'_, f64>,
    pi_yx: &[u32],
) -> f64 {
    let (ux, uy) = (UnitAreaBasis::new(bx), UnitAreaBasis::new(by));
    spectral_energy(ux.eigenvectors.as_ref(), uy.eigenvectors.as_ref(), &uy.mass, c1, pi_yx)
}

/// `Σ_y m_y ‖Ψ[y, :k_Y] − (Φ[:, :k_X] C1ᵀ)[π(y)]‖²` for `c1` k_Y×k_X (see
/// [`Diagnostics::spectral_energy`]).
fn spectral_energy(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    mass_y: &[f64],
    c1: MatRef<'_, f64>,
    pi_yx: &[u32],
) -> f64 {
    let (ky, kx) = (c1.nrows(), c1.ncols());
    let rows = Mat::<f64>::from_fn(pi_yx.len(), kx, |y, j| phi[(pi_yx[y] as usize, j)]);
    let mut emb = Mat::<f64>::zeros(pi_yx.len(), ky);
    faer::linalg::matmul::matmul(
        emb.as_mut(),
        faer::Accum::Replace,
        rows.as_ref(),
        c1.transpose(),
        1.0,
        faer::Par::Seq,
    );
    let mut e = 0.0;
    for j in 0..ky {
        for (y, &m) in mass_y.iter().enumerate() {
            let t = psi[(y, j)] - emb[(y, j)];
            e += m * t * t;
        }
    }
    e
}

/// One k×k operator per descriptor column.
type Operators = Vec<Mat<f64>>;

/// The descriptor-commutativity operators of one shape and, when `w_orient > 0`, its
/// orientation operators (outward normals by [`descriptors::winding_sign`]), for `fields`
/// (n×q) in `basis` (n×k, D-orthonormal in `mass`): the shape half of a [`PyFmProblem`].
fn fm_operators(
    mesh: &TriMesh,
    basis: MatRef<'_, f64>,
    mass: &[f64],
    fields: MatRef<'_, f64>,
    w_orient: f64,
) -> Result<(Operators, Operators), MatchError> {
    let dops = descriptors::multiplication_operators(basis, mass, fields)?;
    let rops = if w_orient > 0.0 {
        let sign = descriptors::winding_sign(mesh.vertices(), mesh.faces());
        descriptors::orientation_operators(mesh.vertices(), mesh.faces(), basis, fields, sign)?
    } else {
        Vec::new()
    };
    Ok((dops, rops))
}

/// The ZoomOut samples of a shape: `count` Euclidean farthest points
/// ([`crate::geometry::sampling::euclidean_farthest_points`]) started at the vertex farthest from the centroid
/// ([`crate::geometry::sampling::farthest_from_centroid`]), so that the samples, and with them the point maps, do
/// not depend on the mesh's vertex order (a start at vertex 0 did: renumbering the FAUST target
/// changed 30 % of the map; bench/MATCH.md, session 7).
fn samples(points: &[[f64; 3]], count: usize) -> Vec<u32> {
    crate::geometry::sampling::euclidean_farthest_points(
        points,
        count,
        crate::geometry::sampling::farthest_from_centroid(points),
    )
}

fn hstack(a: &Mat<f64>, b: &Mat<f64>) -> Mat<f64> {
    let ka = a.ncols();
    Mat::from_fn(a.nrows(), ka + b.ncols(), |i, j| if j < ka { a[(i, j)] } else { b[(i, j - ka)] })
}
