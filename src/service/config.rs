//! Service configuration (the flags and `CFM_…` variables of `cfm serve` map onto this).

use std::time::Duration;

/// Limits and sizes of the service. [`ServiceConfig::default`] gives the documented defaults.
#[derive(Debug, Clone, PartialEq)]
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
    /// Largest request body in bytes (default 64 MiB).
    pub body_limit: usize,
    /// Largest mesh vertex count (default 250 000).
    pub max_vertices: usize,
    /// Largest basis size k a request may ask for (default 300).
    pub max_k: usize,
    /// Deadline of one request; past it the answer is 504 and its job is cancelled
    /// (default 120 s).
    pub deadline: Duration,
    /// Requests handled at once (all routes but the probes); one more is answered 503 at once.
    /// With the body limit it bounds the memory held by request bodies (default 64).
    pub max_inflight: usize,
    /// Seconds suggested by `Retry-After` on 503 answers (default 1).
    pub retry_after_secs: u64,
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
            body_limit: 64 << 20,
            max_vertices: 250_000,
            max_k: 300,
            deadline: Duration::from_secs(120),
            max_inflight: 64,
            retry_after_secs: 1,
        }
    }
}
