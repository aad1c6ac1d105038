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
use crate::service::{AppState, Phase};

/// Answer of the probes.
#[derive(Debug, Serialize, ToSchema)]
pub(crate) struct Health {
    /// `ok` (healthz); `ready`, `overloaded`, `backend-unavailable` or `stopping` (readyz).
    pub status: String,
    /// Jobs waiting for a worker.
    pub queue_depth: usize,
    /// Jobs running.
    pub running: usize,
    /// Requests being handled (their bodies read).
    pub requests_in_flight: usize,
    /// Bytes left in the budget of request bodies held at once.
    pub body_budget_free_bytes: u64,
    /// Open client connections.
    pub connections: usize,
    /// What is saturated (`compute queue`, `requests in flight`, `body budget`,
    /// `connections`); empty when ready.
    pub saturated: Vec<String>,
    /// With the NATS backend (`--nats`): why it cannot serve now; absent when it can (or when
    /// the server has none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub backend: Option<String>,
}

fn health(state: &AppState, status: &str) -> Health {
    let cfg = &state.config;
    let in_flight = cfg.max_inflight - state.inflight.available_permits().min(cfg.max_inflight);
    let free = state.body_budget_free();
    let connections = state.open_connections();
    let mut saturated = Vec::new();
    if state.pool.is_full() {
        saturated.push("compute queue".to_owned());
    }
    if in_flight >= cfg.max_inflight {
        saturated.push("requests in flight".to_owned());
    }
    // Full when a body of a megabyte would have to wait.
    if free < (2 << 20).min(cfg.body_budget) {
        saturated.push("body budget".to_owned());
    }
    if connections >= cfg.max_connections {
        saturated.push("connections".to_owned());
    }
    Health {
        status: status.into(),
        queue_depth: state.pool.queued(),
        running: state.pool.stats().running.load(Ordering::SeqCst),
        requests_in_flight: in_flight,
        body_budget_free_bytes: free,
        connections,
        saturated,
        backend: state.backend.as_ref().and_then(|b| b.unavailable()),
    }
}

/// Liveness: the process answers.
#[utoipa::path(get, path = "/healthz", tag = "probes",
    responses((status = 200, description = "Alive", body = Health)))]
pub(crate) async fn healthz(State(state): Shared) -> Json<Health> {
    Json(health(&state, "ok"))
}

/// Readiness: 200 while a request would be taken; 503 while the compute queue, the requests
/// in flight, the body budget or the connections are saturated (`overloaded`, naming them),
/// the NATS backend cannot serve (`backend-unavailable`, with the reason in `backend`), or the
/// server is stopping (`stopping`).
#[utoipa::path(get, path = "/readyz", tag = "probes",
    responses(
        (status = 200, description = "Ready", body = Health),
        (status = 503, description = "Saturated, the shared backend unreachable, or stopping", body = Health),
    ))]
pub(crate) async fn readyz(State(state): Shared) -> Response {
    let mut h = health(&state, "ready");
    if state.phase() != Phase::Running {
        h.status = "stopping".into();
    } else if h.backend.is_some() {
        h.status = "backend-unavailable".into();
    } else if !h.saturated.is_empty() {
        h.status = "overloaded".into();
    }
    let code = if h.status == "ready" { StatusCode::OK } else { StatusCode::SERVICE_UNAVAILABLE };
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
