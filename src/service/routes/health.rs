//! The probes and documents: `/healthz`, `/readyz`, `/metrics`, `/openapi.json`,
//! `/openapi.yaml` (outside admission and the deadline).

use std::sync::atomic::Ordering;

use axum::Json;
use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::ToSchema;

use super::Shared;
use crate::service::AppState;

/// Answer of the probes.
#[derive(Debug, Serialize, ToSchema)]
pub(crate) struct Health {
    /// `ok` (healthz), `ready` or `overloaded` (readyz).
    pub status: String,
    /// Jobs waiting for a worker.
    pub queue_depth: usize,
    /// Jobs running.
    pub running: usize,
}

fn health(state: &AppState, status: &str) -> Health {
    Health {
        status: status.into(),
        queue_depth: state.pool.queued(),
        running: state.pool.stats().running.load(Ordering::SeqCst),
    }
}

/// Liveness: the process answers.
#[utoipa::path(get, path = "/healthz", tag = "probes",
    responses((status = 200, description = "Alive", body = Health)))]
pub(crate) async fn healthz(State(state): Shared) -> Json<Health> {
    Json(health(&state, "ok"))
}

/// Readiness: 200 while the compute queue has room, 503 when it is full.
#[utoipa::path(get, path = "/readyz", tag = "probes",
    responses(
        (status = 200, description = "Ready", body = Health),
        (status = 503, description = "The compute queue is full", body = Health),
    ))]
pub(crate) async fn readyz(State(state): Shared) -> Response {
    let full = state.pool.is_full();
    let h = health(&state, if full { "overloaded" } else { "ready" });
    let code = if full { StatusCode::SERVICE_UNAVAILABLE } else { StatusCode::OK };
    (code, Json(h)).into_response()
}

/// Prometheus metrics (text format 0.0.4).
#[utoipa::path(get, path = "/metrics", tag = "probes",
    responses((status = 200, description = "Requests and latencies by route and status, queue depth, running jobs, cache hits/misses/bytes", body = String, content_type = "text/plain")))]
pub(crate) async fn metrics(State(state): Shared) -> Response {
    let text = crate::service::metrics::render(&state);
    ([(header::CONTENT_TYPE, "text/plain; version=0.0.4; charset=utf-8")], text).into_response()
}

/// This OpenAPI document, as JSON.
#[utoipa::path(get, path = "/openapi.json", tag = "probes",
    responses((status = 200, description = "The OpenAPI 3.1 document", body = Object)))]
pub(crate) async fn openapi_json(State(state): Shared) -> Response {
    ([(header::CONTENT_TYPE, "application/json")], state.openapi_json.clone()).into_response()
}

/// This OpenAPI document, as YAML (the committed openapi/openapi.yaml).
#[utoipa::path(get, path = "/openapi.yaml", tag = "probes",
    responses((status = 200, description = "The OpenAPI 3.1 document", body = Object, content_type = "application/yaml")))]
pub(crate) async fn openapi_yaml() -> Response {
    ([(header::CONTENT_TYPE, "application/yaml")], crate::service::OPENAPI_YAML).into_response()
}
