//! `POST /fmap`, `POST /cfm` and `POST /pointmap`: functional maps between two stored meshes
//! and their point maps, all in the unit-area bases ([`UnitAreaBasis`]), so that the answers
//! do not depend on the meshes' units.

use std::sync::Arc;

use axum::Json;
use axum::extract::State;
use faer::Mat;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::{
    JsonProblems, JsonRequest, ParamProblems, Shared, check_k, compute, pair_bases, stored,
};
use crate::descriptors::shot::{self, ShotOptions};
use crate::descriptors::{self, HksOptions, WksOptions};
use crate::fmap;
use crate::mesh::TriMesh;
use crate::pipeline::report::{C1_DIRECTION, C2_DIRECTION, Matrix};
use crate::pointmap;
use crate::service::AppState;
use crate::service::cache::CacheStatus;
use crate::service::pool::Cancel;
use crate::service::problem::Problem;
use crate::service::store::StoredMesh;
use crate::spectral::{SpectralBasis, UnitAreaBasis};

// ---------------------------------------------------------------- bodies

/// Descriptor family.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub(crate) enum DescriptorKind {
    /// Wave kernel signature (default).
    #[default]
    Wks,
    /// Heat kernel signature.
    Hks,
    /// SHOT (extrinsic, 352 columns with the default 10 cosine bins; `count` is ignored;
    /// landmarks add wave-kernel columns). Tells left from right, which WKS/HKS cannot.
    Shot,
}

/// Which descriptors drive the functional map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct DescriptorSpec {
    /// Family (default `wks`).
    #[serde(default)]
    pub kind: DescriptorKind,
    /// Number of energies (WKS) or times (HKS), default 100 (ignored by SHOT).
    #[serde(default = "default_count")]
    #[schema(minimum = 1, maximum = 1000)]
    pub count: usize,
    /// Optional landmark pairs `[source_vertex, target_vertex]` (0-based, each a vertex of its
    /// mesh); each adds 10 landmark kernel columns of the same family.
    #[serde(default)]
    #[schema(schema_with = super::landmark_pairs)]
    pub landmarks: Vec<[usize; 2]>,
}

fn default_count() -> usize {
    100
}

impl Default for DescriptorSpec {
    fn default() -> Self {
        Self { kind: DescriptorKind::Wks, count: default_count(), landmarks: Vec::new() }
    }
}

fn default_fmap_k() -> usize {
    30
}

/// Closed-form functional-map method of `POST /fmap`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub(crate) enum FmapMethod {
    /// Least squares with the Laplacian-commutativity mask, weight `mu` (default).
    #[default]
    Fm,
    /// Plain (min-norm) least squares `C1 = B A⁺`.
    LeastSquares,
}

/// `POST /fmap`.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct FmapRequest {
    /// Id of the stored source mesh X.
    #[schema(pattern = "^[0-9a-fA-F]{64}$")]
    pub source: String,
    /// Id of the stored target mesh Y.
    #[schema(pattern = "^[0-9a-fA-F]{64}$")]
    pub target: String,
    /// Basis size on both shapes (default 30): at least 2 (the descriptors need an eigenvalue
    /// above zero), at most the server's `max_k` (default 300) and the smaller mesh's vertex
    /// count − 1.
    #[serde(default = "default_fmap_k")]
    #[schema(minimum = 2, maximum = 1000)]
    pub k: usize,
    /// Descriptors (default WKS with 100 energies).
    #[serde(default)]
    pub descriptors: DescriptorSpec,
    /// Method (default `fm`).
    #[serde(default)]
    pub method: FmapMethod,
    /// Mask weight μ of `fm` (default 0.1).
    #[serde(default = "default_mu")]
    #[schema(minimum = 0)]
    pub mu: f64,
}

fn default_mu() -> f64 {
    0.1
}

/// Cache status of the two bases of a request.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub(crate) struct PairCache {
    /// Source basis.
    pub source: CacheStatus,
    /// Target basis.
    pub target: CacheStatus,
}

/// Answer of `POST /fmap`.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub(crate) struct FmapResponse {
    /// Source id.
    pub source: String,
    /// Target id.
    pub target: String,
    /// Basis size.
    pub k: usize,
    /// `C1` (k_Y×k_X) in the unit-area bases: maps source coefficients to target
    /// coefficients.
    pub c1: Matrix,
    /// `[rows, cols]` of `C1`.
    pub shape: [usize; 2],
    /// `source_to_target` (C1 maps source coefficients to target coefficients).
    pub direction: String,
    /// Descriptor columns used (after dropping zero columns).
    pub descriptors: usize,
    /// Whether the bases came from the cache.
    pub cache: PairCache,
    /// Wall-clock seconds spent on the request.
    pub seconds: f64,
}

/// `POST /cfm`.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct CfmRequest {
    /// Id of the stored source mesh X.
    #[schema(pattern = "^[0-9a-fA-F]{64}$")]
    pub source: String,
    /// Id of the stored target mesh Y.
    #[schema(pattern = "^[0-9a-fA-F]{64}$")]
    pub target: String,
    /// Basis size on both shapes (default 30): at least 2 (the descriptors need an eigenvalue
    /// above zero), at most the server's `max_k` (default 300) and the smaller mesh's vertex
    /// count − 1.
    #[serde(default = "default_fmap_k")]
    #[schema(minimum = 2, maximum = 1000)]
    pub k: usize,
    /// Descriptors (default WKS with 100 energies).
    #[serde(default)]
    pub descriptors: DescriptorSpec,
    /// Coupling weight μ1 (default 10).
    #[serde(default = "default_mu1")]
    #[schema(minimum = 0)]
    pub mu1: f64,
    /// Funnel weight μ2 (default 0.01).
    #[serde(default = "default_mu2")]
    #[schema(minimum = 0)]
    pub mu2: f64,
    /// Largest number of NCG iterations (default 80).
    #[serde(default = "default_iterations")]
    #[schema(minimum = 1, maximum = 100000)]
    pub iterations: usize,
}

fn default_mu1() -> f64 {
    10.0
}
fn default_mu2() -> f64 {
    1e-2
}
fn default_iterations() -> usize {
    80
}

/// Solver diagnostics of `POST /cfm`.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub(crate) struct CfmDiagnostics {
    /// NCG iterations.
    pub iterations: usize,
    /// Energy/gradient evaluations.
    pub evaluations: usize,
    /// Final energy (null if not finite).
    pub objective: Option<f64>,
    /// Final gradient norm (null if not finite).
    pub grad_norm: Option<f64>,
    /// `‖C2 C1 − I‖_F` (null if not finite).
    pub coupling_residual: Option<f64>,
    /// Whether the solver stopped on a convergence test.
    pub converged: bool,
}

/// Answer of `POST /cfm`.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub(crate) struct CfmResponse {
    /// Source id.
    pub source: String,
    /// Target id.
    pub target: String,
    /// Basis size.
    pub k: usize,
    /// `C1` (k_Y×k_X, source → target coefficients, unit-area bases).
    pub c1: Matrix,
    /// `C2` (k_X×k_Y, target → source coefficients).
    pub c2: Matrix,
    /// Descriptor columns used.
    pub descriptors: usize,
    /// Solver diagnostics.
    pub diagnostics: CfmDiagnostics,
    /// Whether the bases came from the cache.
    pub cache: PairCache,
    /// Wall-clock seconds spent on the request.
    pub seconds: f64,
}

/// Order of the entries of a [`MapMatrix`]: row after row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
pub(crate) enum MapOrder {
    /// Row after row (the only order).
    #[default]
    #[serde(rename = "row-major")]
    RowMajor,
}

/// The functional map of `POST /pointmap`: a dense matrix, row-major, as `/fmap` and `/cfm`
/// return it (`rows × cols` entries; its `direction` text is ignored).
#[derive(Debug, Clone, PartialEq, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct MapMatrix {
    /// Rows: k_Y for `C1`, k_X for `C2` (at most the server's `max_k` and the mesh's vertex
    /// count − 1).
    #[schema(minimum = 1, maximum = 1000)]
    pub rows: usize,
    /// Columns: k_X for `C1`, k_Y for `C2` (same limits).
    #[schema(minimum = 1, maximum = 1000)]
    pub cols: usize,
    /// `row-major` (the default).
    #[serde(default)]
    pub order: MapOrder,
    /// What the matrix maps (ignored).
    #[serde(default)]
    pub direction: Option<String>,
    /// `rows × cols` entries, row after row.
    pub data: Vec<f64>,
}

/// Which map a `POST /pointmap` matrix is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub(crate) enum MapDirection {
    /// `C1`, k_Y×k_X: source coefficients → target coefficients; gives `target_to_source`.
    SourceToTarget,
    /// `C2`, k_X×k_Y: target coefficients → source coefficients; gives `source_to_target`.
    TargetToSource,
}

/// `POST /pointmap`.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct PointmapRequest {
    /// Id of the stored source mesh X.
    #[schema(pattern = "^[0-9a-fA-F]{64}$")]
    pub source: String,
    /// Id of the stored target mesh Y.
    #[schema(pattern = "^[0-9a-fA-F]{64}$")]
    pub target: String,
    /// The functional map, in the unit-area bases (as returned by `/fmap` and `/cfm`).
    pub map: MapMatrix,
    /// Which map `map` is.
    pub direction: MapDirection,
    /// Use the adjoint relation (`Ψ C1` against `Φ`) instead of the standard one.
    #[serde(default)]
    pub adjoint: bool,
}

/// Answer of `POST /pointmap`: one of the two maps, as asked.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub(crate) struct PointmapResponse {
    /// Source id.
    pub source: String,
    /// Target id.
    pub target: String,
    /// For each target vertex, its source vertex (from `C1`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub target_to_source: Option<Vec<u32>>,
    /// For each source vertex, its target vertex (from `C2`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub source_to_target: Option<Vec<u32>>,
    /// Whether the bases came from the cache.
    pub cache: PairCache,
    /// Wall-clock seconds spent on the request.
    pub seconds: f64,
}

// ---------------------------------------------------------------- shared steps

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// The unit-area copy of the first `k` pairs of `b` (a cached basis may have more).
fn unit_area(b: &SpectralBasis, k: usize) -> UnitAreaBasis {
    if b.k() > k { UnitAreaBasis::new(&b.truncated(k)) } else { UnitAreaBasis::new(b) }
}

fn check_descriptors(spec: &DescriptorSpec, nx: usize, ny: usize) -> Result<(), Problem> {
    for (i, p) in spec.landmarks.iter().enumerate() {
        for (side, v, n) in [(0, p[0], nx), (1, p[1], ny)] {
            if v >= n {
                let which = if side == 0 { "source" } else { "target" };
                return Err(Problem::invalid(
                    format!("descriptors.landmarks[{i}][{side}]"),
                    format!(
                        "landmark {i}: {which} vertex {v} is out of range (the {which} has {n} vertices)"
                    ),
                ));
            }
        }
    }
    if spec.count == 0 || spec.count > 1000 {
        return Err(Problem::invalid(
            "descriptors.count",
            format!("descriptors.count = {} must be between 1 and 1000", spec.count),
        ));
    }
    Ok(())
}

/// The descriptor fields `spec` asks for on one shape (n×q): the family on the first `k`
/// pairs of `b`, then the landmark kernels of `landmarks`.
fn fields(
    spec: &DescriptorSpec,
    mesh: &TriMesh,
    b: &SpectralBasis,
    k: usize,
    landmarks: &[usize],
) -> Result<Mat<f64>, Problem> {
    let f = match spec.kind {
        DescriptorKind::Wks => descriptors::wks(
            b,
            &WksOptions { num_e: spec.count, k: Some(k), ..WksOptions::default() },
        )?,
        DescriptorKind::Hks => descriptors::hks(
            b,
            &HksOptions { num_t: spec.count, k: Some(k), ..HksOptions::default() },
        )?,
        DescriptorKind::Shot => shot::shot(mesh, &ShotOptions::default())?,
    };
    if landmarks.is_empty() {
        return Ok(f);
    }
    let l = match spec.kind {
        DescriptorKind::Wks | DescriptorKind::Shot => descriptors::landmark_wks(
            b,
            landmarks,
            &WksOptions { k: Some(k), ..WksOptions::landmarks() },
        )?,
        DescriptorKind::Hks => descriptors::landmark_hks(
            b,
            landmarks,
            &HksOptions { k: Some(k), ..HksOptions::landmarks() },
        )?,
    };
    let q = f.ncols();
    Ok(Mat::from_fn(f.nrows(), q + l.ncols(), |i, j| if j < q { f[(i, j)] } else { l[(i, j - q)] }))
}

/// What `/fmap` and `/cfm` share: both stored meshes, their unit-area bases and the
/// descriptor coefficients `A`, `B` (k×q) by the library's one recipe
/// ([`descriptors::coefficients`]).
struct Pair {
    sx: Arc<StoredMesh>,
    sy: Arc<StoredMesh>,
    cache: PairCache,
    k: usize,
    spec: DescriptorSpec,
    bx: Arc<SpectralBasis>,
    by: Arc<SpectralBasis>,
}

impl Pair {
    /// Looks both meshes up, checks `k` and the descriptors against them, and fetches both
    /// bases.
    async fn new(
        state: &AppState,
        source: &str,
        target: &str,
        k: usize,
        spec: &DescriptorSpec,
    ) -> Result<Arc<Pair>, Problem> {
        let sx = stored(state, "source", source).await?;
        let sy = stored(state, "target", target).await?;
        let (nx, ny) = (sx.mesh.n_vertices(), sy.mesh.n_vertices());
        check_k(state, "k", k, nx.min(ny))?;
        check_descriptors(spec, nx, ny)?;
        let ((bx, cx), (by, cy)) = pair_bases(state, &sx, &sy, k, k).await?;
        let cache = PairCache { source: cx, target: cy };
        Ok(Arc::new(Pair { sx, sy, cache, k, spec: spec.clone(), bx, by }))
    }

    /// The unit-area bases and the coefficients (on a compute worker).
    fn coefficients(
        &self,
    ) -> Result<(UnitAreaBasis, UnitAreaBasis, descriptors::Coefficients), Problem> {
        let k = self.k;
        let lx: Vec<usize> = self.spec.landmarks.iter().map(|p| p[0]).collect();
        let ly: Vec<usize> = self.spec.landmarks.iter().map(|p| p[1]).collect();
        let f = fields(&self.spec, &self.sx.mesh, &self.bx, k, &lx)?;
        let g = fields(&self.spec, &self.sy.mesh, &self.by, k, &ly)?;
        let (ux, uy) = (unit_area(&self.bx, k), unit_area(&self.by, k));
        let coef = descriptors::coefficients(&ux, &uy, f, g, k)?;
        Ok((ux, uy, coef))
    }

    /// Runs `solve` on the compute pool with the unit-area bases, the coefficients and the
    /// cancel flag; returns its answer and the number of descriptor columns used.
    async fn solve<T, F>(
        self: &Arc<Self>,
        state: &AppState,
        solve: F,
    ) -> Result<(T, usize), Problem>
    where
        T: Send + 'static,
        F: FnOnce(
                &UnitAreaBasis,
                &UnitAreaBasis,
                &descriptors::Coefficients,
                &Cancel,
            ) -> Result<T, Problem>
            + Send
            + 'static,
    {
        let p = self.clone();
        compute(state, move |c| {
            let (ux, uy, coef) = p.coefficients()?;
            Ok((solve(&ux, &uy, &coef, c)?, coef.q()))
        })
        .await?
    }
}

/// 422 on the first of `weights` (name, value) that is not finite and ≥ 0.
fn check_weights(weights: &[(&str, f64)]) -> Result<(), Problem> {
    for &(name, v) in weights {
        if !(v.is_finite() && v >= 0.0) {
            return Err(Problem::invalid(name, format!("{name} = {v} must be finite and ≥ 0")));
        }
    }
    Ok(())
}

// ---------------------------------------------------------------- handlers

/// A functional map `C1` (source → target coefficients) by a closed-form method.
#[utoipa::path(
    post,
    path = "/fmap",
    tag = "compute",
    request_body = FmapRequest,
    responses(
        (status = 200, description = "C1 with its shape and direction", body = FmapResponse),
        ParamProblems,
    )
)]
pub(crate) async fn fmap(
    State(state): Shared,
    JsonRequest(t, r): JsonRequest<FmapRequest>,
) -> Result<Json<FmapResponse>, Problem> {
    check_weights(&[("mu", r.mu)])?;
    let pair = Pair::new(&state, &r.source, &r.target, r.k, &r.descriptors).await?;
    let (method, mu) = (r.method, r.mu);
    let (c1, q) = pair
        .solve(&state, move |ux, uy, coef, _| {
            let (a, b) = (coef.a.as_ref(), coef.b.as_ref());
            Ok(match method {
                FmapMethod::LeastSquares => fmap::fm_least_squares(a, b)?,
                FmapMethod::Fm => {
                    let mask = fmap::laplacian_mask(&ux.eigenvalues, &uy.eigenvalues)?;
                    fmap::fm_regularized(a, b, mask.as_ref(), mu)?
                }
            })
        })
        .await?;
    Ok(Json(FmapResponse {
        source: pair.sx.info.id.clone(),
        target: pair.sy.info.id.clone(),
        k: pair.k,
        shape: [c1.nrows(), c1.ncols()],
        c1: Matrix::new(c1.as_ref(), Some(C1_DIRECTION)),
        direction: "source_to_target".into(),
        descriptors: q,
        cache: pair.cache.clone(),
        seconds: t.elapsed().as_secs_f64(),
    }))
}

/// Coupled functional maps `C1`, `C2` (paper eq. 10).
#[utoipa::path(
    post,
    path = "/cfm",
    tag = "compute",
    request_body = CfmRequest,
    responses(
        (status = 200, description = "C1, C2 and diagnostics", body = CfmResponse),
        ParamProblems,
    )
)]
pub(crate) async fn cfm(
    State(state): Shared,
    JsonRequest(t, r): JsonRequest<CfmRequest>,
) -> Result<Json<CfmResponse>, Problem> {
    check_weights(&[("mu1", r.mu1), ("mu2", r.mu2)])?;
    if r.iterations == 0 || r.iterations > 100_000 {
        return Err(Problem::invalid(
            "iterations",
            format!("iterations = {} must be between 1 and 100000", r.iterations),
        ));
    }
    let pair = Pair::new(&state, &r.source, &r.target, r.k, &r.descriptors).await?;
    let mut opts = fmap::CfmOptions { mu1: r.mu1, mu2: r.mu2, ..Default::default() };
    opts.optim.max_iter = r.iterations;
    let (res, q) = pair
        .solve(&state, move |_, _, coef, c| {
            Ok(fmap::cfm(coef.a.as_ref(), coef.b.as_ref(), &opts, &|| c.is_set())?)
        })
        .await?;
    Ok(Json(CfmResponse {
        source: pair.sx.info.id.clone(),
        target: pair.sy.info.id.clone(),
        k: pair.k,
        c1: Matrix::new(res.c1.as_ref(), Some(C1_DIRECTION)),
        c2: Matrix::new(res.c2.as_ref(), Some(C2_DIRECTION)),
        descriptors: q,
        diagnostics: CfmDiagnostics {
            iterations: res.iterations,
            evaluations: res.evaluations,
            objective: finite(res.objective),
            grad_norm: finite(res.grad_norm),
            coupling_residual: finite(res.coupling_residual),
            converged: res.converged,
        },
        cache: pair.cache.clone(),
        seconds: t.elapsed().as_secs_f64(),
    }))
}

/// The point map of a functional map.
#[utoipa::path(
    post,
    path = "/pointmap",
    tag = "compute",
    request_body = PointmapRequest,
    responses(
        (status = 200, description = "`target_to_source` (from C1) or `source_to_target` (from C2)", body = PointmapResponse),
        (status = 422, description = "Invalid parameter (names it, e.g. map.data): besides what the schema states, `rows × cols` must be the number of entries, and rows and cols at most the configured `max_k` and the mesh's vertex count − 1", body = Problem, content_type = "application/problem+json"),
        JsonProblems,
    )
)]
pub(crate) async fn pointmap(
    State(state): Shared,
    JsonRequest(t, r): JsonRequest<PointmapRequest>,
) -> Result<Json<PointmapResponse>, Problem> {
    let sx = stored(&state, "source", &r.source).await?;
    let sy = stored(&state, "target", &r.target).await?;
    let mm = &r.map;
    if mm.rows.checked_mul(mm.cols) != Some(mm.data.len()) {
        return Err(Problem::invalid(
            "map.data",
            format!(
                "map has {} entries, expected rows × cols = {} × {}",
                mm.data.len(),
                mm.rows,
                mm.cols
            ),
        ));
    }
    if let Some(i) = mm.data.iter().position(|x| !x.is_finite()) {
        return Err(Problem::invalid(format!("map.data[{i}]"), "entry is not finite"));
    }
    // C1 is k_Y×k_X, C2 is k_X×k_Y.
    let (dir, adjoint) = (r.direction, r.adjoint);
    let ((kx, fx), (ky, fy)) = match dir {
        MapDirection::SourceToTarget => ((mm.cols, "map.cols"), (mm.rows, "map.rows")),
        MapDirection::TargetToSource => ((mm.rows, "map.rows"), (mm.cols, "map.cols")),
    };
    check_k(&state, fx, kx, sx.mesh.n_vertices())?;
    check_k(&state, fy, ky, sy.mesh.n_vertices())?;
    let ((bx, cx), (by, cy)) = pair_bases(&state, &sx, &sy, kx, ky).await?;
    let (rows, cols, data) = (mm.rows, mm.cols, r.map.data);
    let map = compute(&state, move |c| {
        let m = Mat::from_fn(rows, cols, |i, j| data[i * cols + j]);
        let (ux, uy) = (unit_area(&bx, kx), unit_area(&by, ky));
        let (phi, psi) = (ux.eigenvectors.as_ref(), uy.eigenvectors.as_ref());
        let cancel: &dyn Fn() -> bool = &|| c.is_set();
        match (dir, adjoint) {
            (MapDirection::SourceToTarget, false) => {
                pointmap::pointmap_from_c1(phi, psi, m.as_ref(), Some(cancel))
            }
            (MapDirection::SourceToTarget, true) => {
                Some(pointmap::pointmap_from_c1_adjoint(phi, psi, m.as_ref()))
            }
            (MapDirection::TargetToSource, false) => {
                pointmap::pointmap_from_c1(psi, phi, m.as_ref(), Some(cancel))
            }
            (MapDirection::TargetToSource, true) => {
                Some(pointmap::pointmap_from_c2_adjoint(phi, psi, m.as_ref()))
            }
        }
    })
    .await?
    .ok_or_else(Problem::deadline)?;
    let (t2s, s2t) = match dir {
        MapDirection::SourceToTarget => (Some(map), None),
        MapDirection::TargetToSource => (None, Some(map)),
    };
    Ok(Json(PointmapResponse {
        source: sx.info.id.clone(),
        target: sy.info.id.clone(),
        target_to_source: t2s,
        source_to_target: s2t,
        cache: PairCache { source: cx, target: cy },
        seconds: t.elapsed().as_secs_f64(),
    }))
}
