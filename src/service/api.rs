//! Request and response bodies of the service, and the OpenAPI document generated from them
//! and from the handlers ([`ApiDoc`]).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use utoipa::{OpenApi, ToSchema};

use super::cache::CacheStatus;
use super::handlers;
use super::problem::Problem;
use super::store::MeshInfo;

/// A dense matrix, row-major. As input, `order` may be omitted (only `row-major` is
/// accepted) and `direction` is ignored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Matrix {
    /// Rows.
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// Always `row-major`.
    #[serde(default = "row_major")]
    pub order: String,
    /// What the matrix maps (output only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub direction: Option<String>,
    /// `rows × cols` entries, row after row.
    pub data: Vec<f64>,
}

fn row_major() -> String {
    "row-major".into()
}

/// Descriptor family.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum DescriptorKind {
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
pub struct DescriptorSpec {
    /// Family (default `wks`).
    #[serde(default)]
    pub kind: DescriptorKind,
    /// Number of energies (WKS) or times (HKS), default 100 (ignored by SHOT).
    #[serde(default = "default_count")]
    pub count: usize,
    /// Optional landmark pairs `[source_vertex, target_vertex]` (0-based); each adds 10
    /// landmark kernel columns of the same family.
    #[serde(default)]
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

/// `POST /spectrum`.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SpectrumRequest {
    /// Id of a stored mesh.
    pub mesh: String,
    /// Number of eigenpairs (including the null space), default 100.
    #[serde(default = "default_k")]
    pub k: usize,
    /// Also return the eigenvectors (|V|×k), default false.
    #[serde(default)]
    pub eigenvectors: bool,
}

fn default_k() -> usize {
    100
}

fn default_fmap_k() -> usize {
    30
}

/// Answer of `POST /spectrum`.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct SpectrumResponse {
    /// The mesh id.
    pub mesh: String,
    /// Number of eigenpairs returned.
    pub k: usize,
    /// Eigenvalues of `S φ = λ D φ`, ascending, in the mesh's units.
    pub eigenvalues: Vec<f64>,
    /// The D-orthonormal eigenvectors, |V|×k (when asked for).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eigenvectors: Option<Matrix>,
    /// Connected components (zero eigenvalues).
    pub n_components: usize,
    /// Whether the basis came from the cache.
    pub cache: CacheStatus,
    /// Wall-clock seconds spent on the request.
    pub seconds: f64,
}

/// Closed-form functional-map method of `POST /fmap`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum FmapMethod {
    /// Least squares with the Laplacian-commutativity mask, weight `mu` (default).
    #[default]
    Fm,
    /// Plain (min-norm) least squares `C1 = B A⁺`.
    LeastSquares,
}

/// `POST /fmap`.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FmapRequest {
    /// Id of the stored source mesh X.
    pub source: String,
    /// Id of the stored target mesh Y.
    pub target: String,
    /// Basis size on both shapes (default 30).
    #[serde(default = "default_fmap_k")]
    pub k: usize,
    /// Descriptors (default WKS with 100 energies).
    #[serde(default)]
    pub descriptors: DescriptorSpec,
    /// Method (default `fm`).
    #[serde(default)]
    pub method: FmapMethod,
    /// Mask weight μ of `fm` (default 0.1).
    #[serde(default = "default_mu")]
    pub mu: f64,
}

fn default_mu() -> f64 {
    0.1
}

/// Cache status of the two bases of a request.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct PairCache {
    /// Source basis.
    pub source: CacheStatus,
    /// Target basis.
    pub target: CacheStatus,
}

/// Answer of `POST /fmap`.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct FmapResponse {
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
pub struct CfmRequest {
    /// Id of the stored source mesh X.
    pub source: String,
    /// Id of the stored target mesh Y.
    pub target: String,
    /// Basis size on both shapes (default 30).
    #[serde(default = "default_fmap_k")]
    pub k: usize,
    /// Descriptors (default WKS with 100 energies).
    #[serde(default)]
    pub descriptors: DescriptorSpec,
    /// Coupling weight μ1 (default 10).
    #[serde(default = "default_mu1")]
    pub mu1: f64,
    /// Funnel weight μ2 (default 0.01).
    #[serde(default = "default_mu2")]
    pub mu2: f64,
    /// Largest number of NCG iterations (default 80).
    #[serde(default = "default_iterations")]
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
pub struct CfmDiagnostics {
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
pub struct CfmResponse {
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

/// Which map a `POST /pointmap` matrix is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum MapDirection {
    /// `C1`, k_Y×k_X: source coefficients → target coefficients; gives `target_to_source`.
    SourceToTarget,
    /// `C2`, k_X×k_Y: target coefficients → source coefficients; gives `source_to_target`.
    TargetToSource,
}

/// `POST /pointmap`.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PointmapRequest {
    /// Id of the stored source mesh X.
    pub source: String,
    /// Id of the stored target mesh Y.
    pub target: String,
    /// The functional map, in the unit-area bases (as returned by `/fmap` and `/cfm`).
    pub map: Matrix,
    /// Which map `map` is.
    pub direction: MapDirection,
    /// Use the adjoint relation (`Ψ C1` against `Φ`) instead of the standard one.
    #[serde(default)]
    pub adjoint: bool,
}

/// Answer of `POST /pointmap`: one of the two maps, as asked.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct PointmapResponse {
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

/// Initial-map method of `/match`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum MatchMethod {
    /// Coupled functional maps (paper eq. 10).
    Cfm,
    /// Functional maps with the pyFM-style energy and the orientation term (default).
    Fm,
    /// Functional map network of the two shapes.
    Fmn,
}

/// Descriptor family of `/match` (the pipeline's `--descriptors`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum MatchDescriptors {
    /// Wave kernel signature (default).
    Wks,
    /// Heat kernel signature.
    Hks,
    /// Landmark wave kernels only (needs landmarks).
    Landmarks,
    /// SHOT (extrinsic; breaks left/right symmetry).
    Shot,
}

/// Refinement of `/match`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum MatchRefine {
    /// None.
    None,
    /// ZoomOut from `k_init` to `k` (default).
    Zoomout,
    /// ICP at `k_init`.
    Icp,
}

/// Options of `/match`, with the defaults of `cfm match`.
#[derive(Debug, Clone, Default, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MatchOptionsSpec {
    /// Initial-map method (default `fm`, as `cfm match`).
    pub method: Option<MatchMethod>,
    /// Final basis size (default 100).
    pub k: Option<usize>,
    /// Basis size of the initial maps (default 20).
    pub k_init: Option<usize>,
    /// Descriptor family (default `wks`, as `cfm match`).
    pub descriptors: Option<MatchDescriptors>,
    /// Refinement (default `zoomout`).
    pub refine: Option<MatchRefine>,
    /// Landmark pairs `[source_vertex, target_vertex]` (0-based).
    #[serde(default)]
    pub landmarks: Vec<[usize; 2]>,
    /// Orientation retry threshold (default 0.5, as `cfm match --retry-below`): when the
    /// final map's orientation score is below it, the default pipeline also runs from
    /// descriptors on half the eigenpairs and, for a negative score, from the map composed
    /// with the source's reflective self-map, and keeps the best-oriented map. −1 turns it off.
    pub retry_below: Option<f64>,
}

/// `POST /match` with stored meshes.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MatchJsonRequest {
    /// Id of the stored source mesh X.
    pub source: String,
    /// Id of the stored target mesh Y.
    pub target: String,
    /// Options.
    #[serde(default)]
    pub options: MatchOptionsSpec,
}

/// `POST /match` with uploads: parts `source` and `target` (mesh files; the format from
/// the part's Content-Type, its file name, or sniffed) and an optional JSON part `options`.
#[derive(Debug, ToSchema)]
#[allow(dead_code)]
pub struct MatchMultipart {
    /// Source mesh file.
    #[schema(content_media_type = "application/octet-stream")]
    pub source: Vec<u8>,
    /// Target mesh file.
    #[schema(content_media_type = "application/octet-stream")]
    pub target: Vec<u8>,
    /// Options as JSON.
    pub options: Option<MatchOptionsSpec>,
}

/// Pipeline diagnostics in `/match` answers (as `cfm match`).
#[derive(Debug, Serialize, ToSchema)]
#[allow(dead_code)]
pub struct MatchDiagnostics {
    /// Iterations of the method's solver.
    pub iterations: usize,
    /// Final objective (null for closed-form methods).
    pub objective: Option<f64>,
    /// `‖C2 C1 − I‖_F` of the initial maps.
    pub coupling_residual_initial: Option<f64>,
    /// `‖C2 C1 − I‖_F` of the final maps.
    pub coupling_residual: Option<f64>,
    /// Descriptor columns used.
    pub descriptors: usize,
    /// ZoomOut energy of the final maps, `Σ_y m_y ‖Ψ[y] − (Φ C1ᵀ)[π_YX(y)]‖²` on unit-area
    /// shapes (no ground truth needed; lower is more consistent).
    pub spectral_energy: Option<f64>,
    /// Spectral energies of the candidate ZoomOut runs (empty unless two were run).
    pub candidate_energies: Vec<f64>,
    /// ZoomOut step of the kept candidate (null unless two were run).
    pub zoomout_step_selected: Option<usize>,
    /// Orientation score of `target_to_source` in [−1, 1]: +1 when every image triangle keeps
    /// its orientation, −1 for a mirror (left/right flipped) map (no ground truth needed; null
    /// when every image triangle is degenerate).
    pub orientation: Option<f64>,
    /// The candidates of the orientation retry, the first run first (empty when its score
    /// was not below `retry_below`).
    pub orientation_retry: Vec<MatchRetryCandidate>,
}

/// Where a candidate of the orientation retry started from.
#[derive(Debug, Serialize, ToSchema)]
#[serde(rename_all = "kebab-case")]
#[allow(dead_code)]
pub enum MatchRetryStart {
    /// The first run (descriptors as configured).
    Descriptors,
    /// Descriptors on half as many eigenpairs.
    HalfBand,
    /// The first run's map composed with the source's orientation-reversing self-map.
    Mirrored,
}

/// One candidate of the orientation retry.
#[derive(Debug, Serialize, ToSchema)]
#[allow(dead_code)]
pub struct MatchRetryCandidate {
    /// Where it started.
    pub start: MatchRetryStart,
    /// Eigenpairs its descriptors were computed from.
    pub descr_k: usize,
    /// Its orientation score (highest is kept; null when degenerate).
    pub orientation: Option<f64>,
    /// Its spectral energy (reported only).
    pub spectral_energy: Option<f64>,
    /// Whether it is the returned map.
    pub selected: bool,
}

/// Answer of `POST /match`: the object `cfm match` prints.
#[derive(Debug, Serialize, ToSchema)]
#[allow(dead_code)]
pub struct MatchResponse {
    /// The source: its id, or the upload's file name (else `source`).
    pub source: String,
    /// The target, likewise.
    pub target: String,
    /// Source vertices.
    pub n_source: usize,
    /// Target vertices.
    pub n_target: usize,
    /// Method used.
    pub method: MatchMethod,
    /// Refinement used.
    pub refine: MatchRefine,
    /// Final basis size.
    pub k: usize,
    /// Initial basis size.
    pub k_init: usize,
    /// For each target vertex, a source vertex.
    pub target_to_source: Vec<u32>,
    /// For each source vertex, a target vertex.
    pub source_to_target: Vec<u32>,
    /// Final `C1` (k×k, source → target coefficients).
    pub c1: Matrix,
    /// Final `C2` (k×k, target → source coefficients).
    pub c2: Matrix,
    /// Diagnostics.
    pub diagnostics: MatchDiagnostics,
    /// Seconds per stage (`read`, `eigenbases`, `descriptors`, `initial_maps`,
    /// `refine_and_pointmaps`, `total`).
    pub seconds: BTreeMap<String, f64>,
}

/// Answer of the probes.
#[derive(Debug, Serialize, ToSchema)]
pub struct Health {
    /// `ok` (healthz), `ready` or `overloaded` (readyz).
    pub status: String,
    /// Jobs waiting for a worker.
    pub queue_depth: usize,
    /// Jobs running.
    pub running: usize,
}

/// The OpenAPI document of the service (generated from the handlers).
#[derive(OpenApi)]
#[openapi(
    info(
        title = "cfm service",
        description = "Dense shape correspondence with (coupled) functional maps. Every error is an RFC 9457 problem (application/problem+json). Functional maps are in the unit-area eigenbases (the basis of a mesh scaled to area 1); C1 is k_Y×k_X and maps source coefficients to target coefficients."
    ),
    paths(
        handlers::upload_mesh,
        handlers::get_mesh,
        handlers::delete_mesh,
        handlers::spectrum,
        handlers::fmap,
        handlers::cfm,
        handlers::pointmap,
        handlers::match_shapes,
        handlers::healthz,
        handlers::readyz,
        handlers::metrics,
        handlers::openapi_json,
        handlers::openapi_yaml,
    ),
    components(schemas(Problem, MeshInfo, CacheStatus, Matrix))
)]
pub struct ApiDoc;

/// The OpenAPI document as pretty JSON.
pub fn openapi_json() -> String {
    ApiDoc::openapi().to_pretty_json().unwrap_or_else(|_| "{}".into())
}
