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
    /// Byte cap of the mesh store (default 512 MiB).
    pub store_bytes: u64,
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
            body_limit: 64 << 20,
            max_vertices: 250_000,
            max_k: 300,
            deadline: Duration::from_secs(120),
            max_inflight: 64,
            retry_after_secs: 1,
        }
    }
}
