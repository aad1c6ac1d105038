//! `POST /spectrum`: the eigenpairs of a stored mesh's Laplacian.

use axum::Json;
use axum::extract::State;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::{JsonRequest, ParamProblems, Shared, basis_of, check_k, stored};
use crate::pipeline::report::Matrix;
use crate::service::AppState;
use crate::service::cache::CacheStatus;
use crate::service::problem::Problem;

/// `POST /spectrum`.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct SpectrumRequest {
    /// Id of a stored mesh.
    #[schema(pattern = "^[0-9a-fA-F]{64}$")]
    pub mesh: String,
    /// Number of eigenpairs (including the null space), default 100; at most the server's
    /// `max_k` (default 300) and the mesh's vertex count − 1.
    #[serde(default = "default_k")]
    #[schema(minimum = 1, maximum = 1000)]
    pub k: usize,
    /// Also return the eigenvectors (|V|×k), default false.
    #[serde(default)]
    pub eigenvectors: bool,
}

fn default_k() -> usize {
    100
}

/// Answer of `POST /spectrum`.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub(crate) struct SpectrumResponse {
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

/// Eigenvalues (and optionally eigenvectors) of a stored mesh's Laplacian.
#[utoipa::path(
    post,
    path = "/spectrum",
    tag = "compute",
    request_body = SpectrumRequest,
    responses(
        (status = 200, description = "The eigenpairs; `cache` says whether the basis came from the cache", body = SpectrumResponse),
        ParamProblems,
    )
)]
pub(crate) async fn spectrum(
    State(state): Shared,
    JsonRequest(t, r): JsonRequest<SpectrumRequest>,
) -> Result<Json<SpectrumResponse>, Problem> {
    Ok(Json(spectrum_of(&state, &r, t).await?))
}

/// The answer of `/spectrum` to `r` (also a `spectrum` job's result); `t` is when the request
/// began.
pub(crate) async fn spectrum_of(
    state: &AppState,
    r: &SpectrumRequest,
    t: std::time::Instant,
) -> Result<SpectrumResponse, Problem> {
    let m = stored(state, "mesh", &r.mesh).await?;
    check_k(state, "k", r.k, m.mesh.n_vertices())?;
    let (b, cache) = basis_of(state, &m, r.k, "mesh").await?;
    let k = r.k;
    Ok(SpectrumResponse {
        mesh: m.info.id.clone(),
        k,
        eigenvalues: b.eigenvalues[..k].to_vec(),
        eigenvectors: r
            .eigenvectors
            .then(|| Matrix::new(b.eigenvectors.as_ref().subcols(0, k), Some("row v = vertex v"))),
        n_components: b.n_components,
        cache,
        seconds: t.elapsed().as_secs_f64(),
    })
}
