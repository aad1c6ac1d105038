//! `POST /spectrum`: the eigenpairs of a stored mesh's Laplacian.

use std::time::Instant;

use axum::Json;
use axum::body::Bytes;
use axum::extract::State;
use axum::extract::rejection::BytesRejection;
use axum::http::HeaderMap;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::{Shared, basis_of, check_k, parse_json, stored};
use crate::pipeline::report::Matrix;
use crate::service::cache::CacheStatus;
use crate::service::problem::Problem;

/// `POST /spectrum`.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct SpectrumRequest {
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
        (status = 400, description = "Malformed JSON", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "Unknown mesh id", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body larger than the limit", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Not JSON", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid parameter (names it)", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "Overloaded", body = Problem, content_type = "application/problem+json"),
        (status = 504, description = "Deadline exceeded: the request was cancelled", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(crate) async fn spectrum(
    State(state): Shared,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<SpectrumResponse>, Problem> {
    let t = Instant::now();
    let r: SpectrumRequest = parse_json(&headers, body)?;
    let m = stored(&state, "mesh", &r.mesh)?;
    check_k(&state, "k", r.k, m.mesh.n_vertices())?;
    let (b, cache) = basis_of(&state, &m, r.k, "mesh").await?;
    let k = r.k;
    Ok(Json(SpectrumResponse {
        mesh: m.info.id.clone(),
        k,
        eigenvalues: b.eigenvalues[..k].to_vec(),
        eigenvectors: r
            .eigenvectors
            .then(|| Matrix::new(b.eigenvectors.as_ref().subcols(0, k), Some("row v = vertex v"))),
        n_components: b.n_components,
        cache,
        seconds: t.elapsed().as_secs_f64(),
    }))
}
