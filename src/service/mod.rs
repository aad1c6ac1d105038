//! The REST service behind `cfm serve`: a thin HTTP shell (axum) over the library.
//!
//! * `routes`: the endpoints, one module per resource (meshes, spectrum, functional maps
//!   and point maps, matching, probes), each owning its request and response bodies; they
//!   parse, validate, call the library on the pool and serialise. `/match` answers the
//!   library's [`crate::pipeline::report::MatchReport`], the object `cfm match` prints.
//! * `api`: the OpenAPI document assembled from them ([`openapi_json`], committed as
//!   `openapi/openapi.yaml`).
//! * `conn`: the accept loop: connection caps, header and idle timeouts, the graceful stop;
//!   `admission`: what a request passes before its handler (target length, web origin, body
//!   budget and timeout, in-flight slots, deadline); [`auth`]: API keys and roles.
//! * `problem`: RFC 9457 errors; every error becomes a status there, once.
//! * `pool`: the bounded compute pool (N workers, bounded queue, cancel flags, caught
//!   panics); `cache`: the eigenbasis cache (bytes-weighted, single-flight, prefix reuse,
//!   keyed by [`crate::pipeline::basis_key`]) with an optional second tier ([`BasisTier`],
//!   e.g. `disk`); `store`: the bounded mesh store; `metrics`: Prometheus text;
//!   [`ServiceConfig`]: limits and sizes.
//! * [`nats`]: the shared backend of several replicas (`--nats`: meshes, bases, job records,
//!   results and the work queue on JetStream); `jobs`: the durable jobs of `/jobs` and the
//!   worker that takes them ([`start_worker`]).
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
//! | no API key, or an unknown one | 401 `unauthorized` + `WWW-Authenticate` |
//! | a role too low, another key's mesh, a foreign `Origin` | 403 `forbidden` |
//! | the body did not arrive within the body timeout | 408 `request-timeout` |
//! | a request target above the limit | 414 `uri-too-long` |
//! | connections per address, meshes per key | 429 `too-many-requests` + `Retry-After` |
//! | unknown or evicted mesh id, unknown job or result, unknown route | 404 `not-found` |
//! | method not allowed on a route | 405 |
//! | `DELETE /jobs/{id}` of a job that has ended | 409 `conflict` |
//! | body above the limit; `MeshError::TooManyBytes` | 413 `too-large` |
//! | body not JSON; unknown mesh format (`MeshError::UnknownFormat…`) | 415 `unsupported-format` |
//! | other `MeshError`; `MatchError::Operator` | 422 `invalid-mesh` |
//! | a body the document's schema refuses, a key or multipart part twice (`routes::strict`) | 422 `invalid-parameter` naming the field |
//! | invalid request parameter; `DescriptorError`, `ShotError`; `FmapError::InvalidParameter`; `MatchError::{InvalidK, LandmarkOutOfRange, NoLandmarks, UserDescriptors}` | 422 `invalid-parameter` |
//! | other `FmapError`; `MatchError::{Spectral, Shot, Proxy, Refine}` | 422 `computation-failed` |
//! | `JobError::Overloaded` (queue full), too many requests in flight, the body budget spent, all connections busy, stopping | 503 `overloaded` + `Retry-After` |
//! | the NATS backend unreachable or failing (`--nats`) | 503 `backend-unavailable` + `Retry-After` |
//! | the meshes fill the cache directory's cap, or its disk is full | 507 `insufficient-storage` |
//! | `/jobs` on a server without `--nats` | 501 `not-configured` |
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

mod admission;
mod api;
pub mod auth;
mod cache;
mod config;
mod conn;
mod disk;
mod jobs;
mod metrics;
pub mod nats;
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
use axum::http::{HeaderName, HeaderValue};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use tokio::sync::Semaphore;
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::request_id::{
    MakeRequestId, PropagateRequestIdLayer, RequestId, SetRequestIdLayer,
};

pub use api::openapi_json;
pub use cache::{BasisCache, BasisTier, CacheStats, TierChain};
pub use config::ServiceConfig;
pub use jobs::{JobStats, Worker};
pub use metrics::{Metrics, Refusal};
pub use nats::{Backend, NatsConfig};
pub use pool::{Pool, PoolStats};
use problem::Problem;
pub use store::{MeshInfo, MeshStore, Removal, Remover};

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
    /// The shared backend of several replicas (`--nats`), if any.
    pub backend: Option<Arc<nats::Backend>>,
    /// Job counters.
    pub jobs: jobs::JobStats,
    /// The jobs this replica holds.
    pub worker: Arc<jobs::Worker>,
    /// Permits of requests in flight ([`ServiceConfig::max_inflight`]).
    pub inflight: Arc<Semaphore>,
    /// The budget of request bodies held at once, in KiB ([`ServiceConfig::body_budget`]).
    pub(crate) body_budget: Arc<Semaphore>,
    /// The open connections.
    pub(crate) connections: Arc<conn::Registry>,
    phase: tokio::sync::watch::Sender<Phase>,
    /// The OpenAPI document as JSON.
    pub openapi_json: String,
}

/// Where the server is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Serving.
    Running,
    /// The stop signal arrived: no new connections, running requests finish.
    Draining,
    /// The grace period is over: running requests are answered 503.
    Aborting,
}

impl AppState {
    /// A fresh state for `config` (no second cache tier).
    pub fn new(config: ServiceConfig) -> Arc<Self> {
        Self::with_tier(config, None)
    }
    /// A fresh state whose basis cache has the second tier `tier` (meshes in memory only).
    pub fn with_tier(config: ServiceConfig, tier: Option<Arc<dyn cache::BasisTier>>) -> Arc<Self> {
        let meshes = store::MeshStore::new(config.store_bytes);
        Self::with_stores(config, tier, meshes)
    }
    /// A fresh state that keeps eigenbases and uploaded meshes (with their owners) in the
    /// directory `dir`, created if needed, under the cap [`ServiceConfig::cache_dir_bytes`]:
    /// the bases as the basis cache's second tier (`disk`), the meshes in `dir/meshes/`
    /// ([`MeshStore::persistent`]). Fails when the directory cannot be created or listed.
    pub fn with_cache_dir(
        config: ServiceConfig,
        dir: &std::path::Path,
    ) -> Result<Arc<Self>, crate::spectral::store::StoreError> {
        Self::build(config, Some(dir), None)
    }
    /// A fresh state with an optional cache directory (as [`AppState::with_cache_dir`]) and an
    /// optional NATS backend: with one, uploaded meshes are also kept in the shared store and
    /// looked up there when not in memory, the backend is the last tier of the basis cache
    /// (behind the cache directory), and `/jobs` works ([`start_worker`] takes the jobs).
    pub fn build(
        config: ServiceConfig,
        dir: Option<&std::path::Path>,
        backend: Option<Arc<nats::Backend>>,
    ) -> Result<Arc<Self>, crate::spectral::store::StoreError> {
        let mut tiers: Vec<Arc<dyn cache::BasisTier>> = Vec::new();
        let meshes = match dir {
            Some(dir) => {
                let disk = Arc::new(crate::spectral::store::BasisStore::open_with_cap(
                    dir,
                    config.cache_dir_bytes,
                )?);
                tiers.push(disk.clone());
                store::MeshStore::persistent(config.store_bytes, disk)?
            }
            None => store::MeshStore::new(config.store_bytes),
        };
        if let Some(b) = &backend {
            tiers.push(b.clone());
        }
        let tier: Option<Arc<dyn cache::BasisTier>> = match tiers.len() {
            0 => None,
            1 => tiers.pop(),
            _ => Some(Arc::new(cache::TierChain(tiers))),
        };
        let mut state = Self::with_stores(config, tier, meshes);
        if let Some(s) = Arc::get_mut(&mut state) {
            s.backend = backend;
        }
        Ok(state)
    }
    fn with_stores(
        config: ServiceConfig,
        tier: Option<Arc<dyn cache::BasisTier>>,
        meshes: store::MeshStore,
    ) -> Arc<Self> {
        Arc::new(Self {
            pool: Arc::new(pool::Pool::new(config.workers, config.queue)),
            bases: Arc::new(cache::BasisCache::new(config.cache_bytes, tier)),
            meshes,
            metrics: metrics::Metrics::default(),
            backend: None,
            jobs: jobs::JobStats::default(),
            worker: Arc::default(),
            inflight: Arc::new(Semaphore::new(config.max_inflight)),
            body_budget: Arc::new(Semaphore::new(Self::kib(config.body_budget))),
            connections: Arc::default(),
            phase: tokio::sync::watch::Sender::new(Phase::Running),
            openapi_json: api::openapi_json(),
            config,
        })
    }

    fn kib(bytes: u64) -> usize {
        (bytes / 1024).clamp(1, Semaphore::MAX_PERMITS as u64) as usize
    }
    /// The body budget in KiB.
    pub(crate) fn body_budget_kib(&self) -> usize {
        Self::kib(self.config.body_budget)
    }
    /// Bytes left in the body budget.
    pub fn body_budget_free(&self) -> u64 {
        self.body_budget.available_permits() as u64 * 1024
    }
    /// Open client connections.
    pub fn open_connections(&self) -> usize {
        self.connections.len()
    }
    /// Idle connections closed so far to make room for new ones.
    pub fn connections_evicted(&self) -> u64 {
        self.connections.evicted.load(Ordering::Relaxed)
    }
    /// The current phase.
    pub fn phase(&self) -> Phase {
        *self.phase.borrow()
    }
    pub(crate) fn set_phase(&self, p: Phase) {
        self.phase.send_replace(p);
    }
    /// Resolves once the grace period is over ([`Phase::Aborting`]).
    pub(crate) async fn aborted(&self) {
        let mut rx = self.phase.subscribe();
        let _ = rx.wait_for(|p| *p == Phase::Aborting).await;
    }
    /// Seconds a refused client should wait: the time the queue ahead of it is expected to
    /// take (the mean job time × (jobs queued + 1) / workers), at least
    /// [`ServiceConfig::retry_after_secs`] and at most the deadline.
    pub fn retry_after(&self) -> u64 {
        let expected = self.pool.expected_wait_secs().ceil() as u64;
        let most = self.config.deadline.as_secs().max(1);
        expected.clamp(self.config.retry_after_secs.min(most), most)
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

/// Drops a client's `x-request-id` unless it is 1 to 64 characters of `A-Z a-z 0-9 - _ . : /`
/// (a fresh id replaces it): ids are echoed and logged, so they must be short and plain.
async fn filter_request_id(mut req: Request, next: Next) -> Response {
    let name = HeaderName::from_static("x-request-id");
    let plain = |v: &HeaderValue| {
        let b = v.as_bytes();
        (1..=64).contains(&b.len())
            && b.iter().all(|c| c.is_ascii_alphanumeric() || b"-_.:/".contains(c))
    };
    let all_plain = req.headers().get_all(&name).iter().all(plain);
    if !all_plain || req.headers().get_all(&name).iter().count() > 1 {
        req.headers_mut().remove(&name);
    }
    next.run(req).await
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
    use routes::{evaluate, fmap, health, jobs, matching, meshes, spectrum, viewer};
    let compute = Router::new()
        .route("/meshes", post(meshes::upload_mesh))
        .route("/meshes/{id}", get(meshes::get_mesh).delete(meshes::delete_mesh))
        .route("/meshes/{id}/geometry", get(meshes::get_geometry))
        .route("/evaluate", post(evaluate::evaluate))
        .route("/spectrum", post(spectrum::spectrum))
        .route("/fmap", post(fmap::fmap))
        .route("/cfm", post(fmap::cfm))
        .route("/pointmap", post(fmap::pointmap))
        .route("/match", post(matching::match_shapes))
        .route("/jobs", post(jobs::submit))
        .route("/jobs/{id}", get(jobs::status).delete(jobs::cancel))
        .route("/results/{id}", get(jobs::result))
        .route_layer(middleware::from_fn_with_state(state.clone(), admission::admit))
        .route_layer(middleware::from_fn_with_state(state.clone(), admission::read_body));
    let probes = Router::new()
        .route("/healthz", get(health::healthz))
        .route("/readyz", get(health::readyz))
        .route("/metrics", get(health::metrics))
        .route("/openapi.json", get(health::openapi_json))
        .route("/openapi.yaml", get(health::openapi_yaml))
        .route("/", get(viewer::page))
        .route(crate::viewer::THREE_PATH, get(viewer::three_js))
        .route(crate::viewer::VIEWER_PATH, get(viewer::viewer_js));
    compute
        .merge(probes)
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(state.config.body_limit))
        .layer(middleware::from_fn_with_state(state.clone(), auth::authorize))
        .layer(middleware::from_fn_with_state(state.clone(), admission::screen))
        .layer(CatchPanicLayer::custom(panic_response))
        .layer(middleware::from_fn_with_state(state.clone(), observe))
        .layer(PropagateRequestIdLayer::x_request_id())
        .layer(SetRequestIdLayer::x_request_id(SeqId::default()))
        .layer(middleware::from_fn(filter_request_id))
        .with_state(state)
}

/// The router of a private metrics address (`--metrics-addr`): `/metrics` and the probes,
/// without keys.
pub fn metrics_router(state: Arc<AppState>) -> Router {
    use routes::health;
    Router::new()
        .route("/metrics", get(health::metrics))
        .route("/healthz", get(health::healthz))
        .route("/readyz", get(health::readyz))
        .fallback(not_found)
        .with_state(state)
}

/// Starts taking jobs from the NATS backend, if the state has one (until the server stops).
pub fn start_worker(state: &Arc<AppState>) {
    if let Some(b) = &state.backend {
        tokio::spawn(jobs::run_worker(state.clone(), b.clone(), state.worker.clone()));
    }
}

/// Serves the service's [`router`] on `listener` until `shutdown` completes, with the
/// connection limits, timeouts and graceful stop of the configuration (`conn`).
pub async fn serve(
    listener: tokio::net::TcpListener,
    state: Arc<AppState>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let app = router(state.clone());
    conn::serve(listener, state, app, shutdown).await
}

/// Serves `app` (e.g. [`metrics_router`]) on `listener` with the same connection handling as
/// [`serve`].
pub async fn serve_router(
    listener: tokio::net::TcpListener,
    state: Arc<AppState>,
    app: Router,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    conn::serve(listener, state, app, shutdown).await
}
