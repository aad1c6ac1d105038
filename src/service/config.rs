//! Service configuration (the flags and `CFM_…` variables of `cfm serve` map onto this).

use std::time::Duration;

use crate::pipeline::ProxyPlan;

/// Limits and sizes of the service. [`ServiceConfig::default`] gives the documented defaults.
#[derive(Debug, Clone)]
pub struct ServiceConfig {
    /// Compute workers: jobs running at once (default: the number of cores).
    pub workers: usize,
    /// Jobs that may wait for a worker; one more is answered 503 at once (default 32).
    pub queue: usize,
    /// Byte cap of the eigenbasis cache (default 1 GiB).
    pub cache_bytes: u64,
    /// Byte cap of the mesh store in memory (default 512 MiB).
    pub store_bytes: u64,
    /// Byte cap of the cache directory, when there is one ([`super::AppState::with_cache_dir`]):
    /// the eigenbasis files and the uploaded meshes together (default 8 GiB). The least
    /// recently used bases are deleted to make room; meshes are never deleted to make room,
    /// and an upload the cap cannot hold beside the other meshes is refused (507). Must be
    /// positive.
    pub cache_dir_bytes: u64,
    /// Largest request body in bytes (default 192 MiB: a multipart `/match` of two binary PLY
    /// meshes of a million vertices each).
    pub body_limit: usize,
    /// Largest mesh vertex count (default 2 000 000). `/match` runs meshes above
    /// [`ServiceConfig::proxy`]'s threshold through proxies, so its cost stays bounded; the
    /// other routes work at full resolution.
    pub max_vertices: usize,
    /// When `/match` uses coarse proxies (default [`ProxyPlan::default`]: above 60 000
    /// vertices, proxies of 30 000).
    pub proxy: ProxyPlan,
    /// Largest basis size k a request may ask for (default 300).
    pub max_k: usize,
    /// Deadline of one request; past it the answer is 504 and its job is cancelled
    /// (default 120 s).
    pub deadline: Duration,
    /// Requests handled at once once their bodies arrived (all routes but the probes); one
    /// more is answered 503 at once (default 64).
    pub max_inflight: usize,
    /// Least `Retry-After` of 503 answers, in seconds; the service suggests more when its
    /// queue is deep (the measured job time × jobs ahead / workers; default 1).
    pub retry_after_secs: u64,
    /// Bytes of request bodies held at once (default 512 MiB). A request with a body is
    /// charged twice its length (the body and what parsing it allocates) before its body is
    /// read; beyond the budget it waits up to [`ServiceConfig::budget_wait`], then gets 503.
    pub body_budget: u64,
    /// How long a request waits for room in the body budget (default 10 s).
    pub budget_wait: Duration,
    /// Time a client has to send a request's headers, and to start the next request on a
    /// kept-alive connection (default 10 s); then the connection is closed.
    pub header_timeout: Duration,
    /// Time a client has to send a whole body once its headers arrived (default 60 s); then
    /// 408 and the connection is closed.
    pub body_timeout: Duration,
    /// A connection with no byte read or written for this long is closed, unless a request of
    /// it is in progress (default 30 s).
    pub idle_timeout: Duration,
    /// Open connections at most (default 1024). A new one beyond the cap closes the
    /// connection idle the longest, or is answered 503 when none is idle.
    pub max_connections: usize,
    /// Open connections per client address at most (default 256); beyond it as above, with 429.
    pub max_connections_per_address: usize,
    /// Longest request target (path and query) in bytes (default 8 KiB); longer ones get 414.
    pub max_uri_bytes: usize,
    /// Time running requests get after the stop signal; past it they are answered 503 before
    /// the server exits (default 30 s).
    pub grace: Duration,
    /// Web origins (`scheme://host[:port]`) allowed to send requests from a browser besides the
    /// server's own; a request with another `Origin` gets 403 (default none).
    pub allowed_origins: Vec<String>,
    /// API keys and their roles; `None`: every client may do everything (see `auth`).
    pub keys: Option<std::sync::Arc<super::auth::KeyRing>>,
    /// Meshes one API key may hold at most (default 1000); one more upload gets 429.
    pub max_meshes_per_key: usize,
}

impl ServiceConfig {
    /// Default of [`ServiceConfig::cache_dir_bytes`]: 8 GiB.
    pub const DEFAULT_CACHE_DIR_BYTES: u64 = 8 << 30;

    /// The number of cores (at least 1).
    pub fn default_workers() -> usize {
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
    }
}

impl Default for ServiceConfig {
    fn default() -> Self {
        Self {
            workers: Self::default_workers(),
            queue: 32,
            cache_bytes: 1 << 30,
            store_bytes: 512 << 20,
            cache_dir_bytes: Self::DEFAULT_CACHE_DIR_BYTES,
            body_limit: 192 << 20,
            max_vertices: 2_000_000,
            proxy: ProxyPlan::default(),
            max_k: 300,
            deadline: Duration::from_secs(120),
            max_inflight: 64,
            retry_after_secs: 1,
            body_budget: 512 << 20,
            budget_wait: Duration::from_secs(10),
            header_timeout: Duration::from_secs(10),
            body_timeout: Duration::from_secs(60),
            idle_timeout: Duration::from_secs(30),
            max_connections: 1024,
            max_connections_per_address: 256,
            max_uri_bytes: 8 << 10,
            grace: Duration::from_secs(30),
            allowed_origins: Vec::new(),
            keys: None,
            max_meshes_per_key: 1000,
        }
    }
}
