//! The REST service behind `cfm serve`: a thin HTTP shell (axum) over the library.
//!
//! * `routes`: the endpoints, one module per resource (meshes, spectrum, functional maps
//!   and point maps, matching, probes), each owning its request and response bodies; they
//!   parse, validate, call the library on the pool and serialise. `/match` answers the
//!   library's [`crate::pipeline::report::MatchReport`], the object `cfm match` prints.
//! * `api`: the OpenAPI document assembled from them ([`openapi_json`], committed as
//!   `openapi/openapi.yaml`).
//! * `problem`: RFC 9457 errors; every error becomes a status there, once.
//! * `pool`: the bounded compute pool (N workers, bounded queue, cancel flags, caught
//!   panics); `cache`: the eigenbasis cache (bytes-weighted, single-flight, prefix reuse,
//!   keyed by [`crate::pipeline::basis_key`]) with an optional second tier ([`BasisTier`],
//!   e.g. `disk`); `store`: the bounded mesh store; `metrics`: Prometheus text;
//!   [`ServiceConfig`]: limits and sizes.
//!
//! # Errors
//!
//! Every error answer is `application/problem+json` with a `type` URN, a `detail` that names
//! what went wrong in the request's terms (never code internals) and, when known, the
//! offending `field`:
//!
//! | error | status |
//! |---|---|
//! | malformed JSON (also data after the value), multipart or query | 400 `malformed-request` |
//! | unknown or evicted mesh id, unknown route | 404 `not-found` |
//! | method not allowed on a route | 405 |
//! | body above the limit; `MeshError::TooManyBytes` | 413 `too-large` |
//! | body not JSON; unknown mesh format (`MeshError::UnknownFormat…`) | 415 `unsupported-format` |
//! | other `MeshError`; `MatchError::Operator` | 422 `invalid-mesh` |
//! | a body the document's schema refuses, a key or multipart part twice (`routes::strict`) | 422 `invalid-parameter` naming the field |
//! | invalid request parameter; `DescriptorError`, `ShotError`; `FmapError::InvalidParameter`; `MatchError::{InvalidK, LandmarkOutOfRange, NoLandmarks, UserDescriptors}` | 422 `invalid-parameter` |
//! | other `FmapError`; `MatchError::{Spectral, Shot, Refine}` | 422 `computation-failed` |
//! | `JobError::Overloaded` (queue full), too many requests in flight | 503 `overloaded` + `Retry-After` |
//! | cancellation: the deadline passed (`JobError::Cancelled`, `MatchError::Cancelled`, a cancelled search) | 504 `deadline-exceeded` |
//! | `JobError::Panicked`, a panic in a handler, `MatchError::{BasisMismatch, StartMap}` | 500 `internal` |
//!
//! # Cancellation
//!
//! Every computation runs on the pool. A request past the deadline
//! ([`ServiceConfig::deadline`]) is answered **504** and the cancel flag of its jobs is set
//! (the library's loops poll it), and so is the flag of a request whose client disconnects
//! (the handler future is dropped). 504 is the one status of cancellation: a job that notices
//! the flag itself also ends in 504. The numerical core never imports this module.

mod api;
mod cache;
mod config;
mod disk;
mod metrics;
mod pool;
mod problem;
mod routes;
mod store;

use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use axum::Router;
use axum::extract::{DefaultBodyLimit, MatchedPath, Request, State};
use axum::http::HeaderValue;
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use tokio::sync::Semaphore;
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::request_id::{
    MakeRequestId, PropagateRequestIdLayer, RequestId, SetRequestIdLayer,
};

pub use api::openapi_json;
pub use cache::{BasisCache, BasisTier, CacheStats};
pub use config::ServiceConfig;
pub use metrics::Metrics;
pub use pool::{Pool, PoolStats};
use problem::Problem;
pub use store::{MeshInfo, MeshStore};

/// The committed OpenAPI document (a test keeps it equal to the generated one).
pub const OPENAPI_YAML: &str = include_str!("../../openapi/openapi.yaml");

/// Everything the handlers share.
#[derive(Debug)]
pub struct AppState {
    /// The configuration.
    pub config: ServiceConfig,
    /// The compute pool.
    pub pool: Arc<pool::Pool>,
    /// The eigenbasis cache.
    pub bases: Arc<cache::BasisCache>,
    /// The mesh store.
    pub meshes: store::MeshStore,
    /// Request metrics.
    pub metrics: metrics::Metrics,
    /// Permits of requests in flight ([`ServiceConfig::max_inflight`]).
    pub inflight: Arc<Semaphore>,
    /// The OpenAPI document as JSON.
    pub openapi_json: String,
}

impl AppState {
    /// A fresh state for `config` (no second cache tier).
    pub fn new(config: ServiceConfig) -> Arc<Self> {
        Self::with_tier(config, None)
    }
    /// A fresh state whose basis cache has the second tier `tier`.
    pub fn with_tier(config: ServiceConfig, tier: Option<Arc<dyn cache::BasisTier>>) -> Arc<Self> {
        Arc::new(Self {
            pool: Arc::new(pool::Pool::new(config.workers, config.queue)),
            bases: Arc::new(cache::BasisCache::new(config.cache_bytes, tier)),
            meshes: store::MeshStore::new(config.store_bytes),
            metrics: metrics::Metrics::default(),
            inflight: Arc::new(Semaphore::new(config.max_inflight)),
            openapi_json: api::openapi_json(),
            config,
        })
    }
}

/// Request ids: a per-process sequence number, sent back in `x-request-id` unless the client
/// sent one.
#[derive(Debug, Clone, Default)]
struct SeqId(Arc<AtomicU64>);

impl MakeRequestId for SeqId {
    fn make_request_id<B>(&mut self, _req: &axum::http::Request<B>) -> Option<RequestId> {
        let n = self.0.fetch_add(1, Ordering::Relaxed) + 1;
        HeaderValue::from_str(&format!("cfm-{n}")).ok().map(RequestId::new)
    }
}

/// Records metrics and a log line for every request.
async fn observe(State(state): State<Arc<AppState>>, req: Request, next: Next) -> Response {
    let t = Instant::now();
    let method = req.method().as_str().to_owned();
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map(|m| m.as_str().to_owned())
        .unwrap_or_else(|| "unmatched".into());
    let id =
        req.headers().get("x-request-id").and_then(|v| v.to_str().ok()).unwrap_or("").to_owned();
    let resp = next.run(req).await;
    let secs = t.elapsed().as_secs_f64();
    let status = resp.status().as_u16();
    state.metrics.observe(&method, &route, status, secs);
    tracing::info!(target: "cfm::http", request_id = %id, %method, %route, status, ms = secs * 1e3, "request");
    resp
}

/// Admission (at most `max_inflight` requests) and the deadline of compute routes: 503 when
/// full, 504 past the deadline. A 503 problem without `retry_after` (the pool's full queue)
/// gets the configured one here.
async fn admit(State(state): State<Arc<AppState>>, req: Request, next: Next) -> Response {
    let retry = state.config.retry_after_secs;
    let Ok(_permit) = state.inflight.clone().try_acquire_owned() else {
        return Problem::overloaded(Some(retry)).into_response();
    };
    let resp = match tokio::time::timeout(state.config.deadline, next.run(req)).await {
        Ok(r) => r,
        Err(_) => return Problem::deadline().into_response(),
    };
    match resp.extensions().get::<Problem>() {
        Some(p) if p.status == 503 && p.retry_after.is_none() => {
            let mut p = p.clone();
            p.retry_after = Some(retry);
            p.into_response()
        }
        _ => resp,
    }
}

/// Answers 413 at once for a declared `Content-Length` above the body limit, after reading
/// (and discarding) what the client sends for a short while: a client still writing its body
/// then gets the 413 instead of a reset connection. Bodies without a length are limited by
/// the extractors (413 as well).
async fn reject_oversized(
    State(state): State<Arc<AppState>>,
    req: Request,
    next: Next,
) -> Response {
    let limit = state.config.body_limit;
    let declared = req
        .headers()
        .get(axum::http::header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().parse::<u64>().ok());
    let Some(len) = declared.filter(|&n| n > limit as u64) else {
        return next.run(req).await;
    };
    let mut body = req.into_body();
    let cap = (4 * limit).max(16 << 20);
    let _ = tokio::time::timeout(std::time::Duration::from_secs(2), async {
        let mut read = 0usize;
        while let Some(Ok(frame)) = http_body_util::BodyExt::frame(&mut body).await {
            read += frame.data_ref().map_or(0, |d| d.len());
            if read > cap {
                break;
            }
        }
    })
    .await;
    Problem::too_large(format!("the body has {len} bytes, more than the limit of {limit}"))
        .into_response()
}

async fn not_found(req: Request) -> Problem {
    Problem::not_found(format!(
        "no route {}",
        req.uri().path().chars().take(200).collect::<String>()
    ))
}

async fn method_not_allowed(req: Request) -> Problem {
    Problem::method_not_allowed(format!(
        "{} is not allowed on {}",
        req.method(),
        req.uri().path().chars().take(200).collect::<String>()
    ))
}

fn panic_response(_: Box<dyn std::any::Any + Send + 'static>) -> Response {
    Problem::internal().into_response()
}

/// The service's router over `state`.
pub fn router(state: Arc<AppState>) -> Router {
    use routes::{fmap, health, matching, meshes, spectrum};
    let compute = Router::new()
        .route("/meshes", post(meshes::upload_mesh))
        .route("/meshes/{id}", get(meshes::get_mesh).delete(meshes::delete_mesh))
        .route("/spectrum", post(spectrum::spectrum))
        .route("/fmap", post(fmap::fmap))
        .route("/cfm", post(fmap::cfm))
        .route("/pointmap", post(fmap::pointmap))
        .route("/match", post(matching::match_shapes))
        .route_layer(middleware::from_fn_with_state(state.clone(), admit));
    let probes = Router::new()
        .route("/healthz", get(health::healthz))
        .route("/readyz", get(health::readyz))
        .route("/metrics", get(health::metrics))
        .route("/openapi.json", get(health::openapi_json))
        .route("/openapi.yaml", get(health::openapi_yaml));
    compute
        .merge(probes)
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(state.config.body_limit))
        .layer(middleware::from_fn_with_state(state.clone(), reject_oversized))
        .layer(CatchPanicLayer::custom(panic_response))
        .layer(middleware::from_fn_with_state(state.clone(), observe))
        .layer(PropagateRequestIdLayer::x_request_id())
        .layer(SetRequestIdLayer::x_request_id(SeqId::default()))
        .with_state(state)
}

/// Serves on `listener` until `shutdown` completes.
pub async fn serve(
    listener: tokio::net::TcpListener,
    state: Arc<AppState>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    axum::serve(listener, router(state)).with_graceful_shutdown(shutdown).await
}
