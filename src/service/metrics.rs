//! Prometheus text exposition (format 0.0.4) of the service's counters.

use std::collections::BTreeMap;
use std::fmt::Write;
use std::sync::Mutex;
use std::sync::atomic::Ordering;

use super::AppState;

/// Upper bounds (seconds) of the latency histogram buckets.
pub const BUCKETS: [f64; 14] =
    [0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0];

#[derive(Debug, Default, Clone)]
struct Series {
    count: u64,
    sum: f64,
    buckets: [u64; BUCKETS.len()],
}

/// Why the service refused a request or closed a connection; each reason has its own count
/// (`cfm_refused_total{reason=…}`) and its own problem detail.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// A new connection beyond `max_connections` with none idle to close (503).
    Connections,
    /// A new connection beyond `max_connections_per_address` with none idle (429).
    ConnectionsPerAddress,
    /// Headers (or the next request on a kept-alive connection) not sent in time.
    HeaderTimeout,
    /// A body not sent in time (408).
    BodyTimeout,
    /// A connection with no traffic and nothing computing, closed.
    IdleTimeout,
    /// No room in the body budget in time (503).
    BodyBudget,
    /// `max_inflight` requests already handled (503).
    Inflight,
    /// The compute queue was full (503).
    QueueFull,
    /// Answered 503 because the server was stopping.
    Stopping,
    /// No API key, or an unknown one (401).
    Unauthorized,
    /// A key whose role does not allow the request, or a foreign web origin (403).
    Forbidden,
    /// A key at its limit of stored meshes (429).
    MeshQuota,
    /// A request target longer than `max_uri_bytes` (414).
    UriTooLong,
}

impl Refusal {
    /// Every reason, in the order of the exposition.
    pub const ALL: [Refusal; 13] = [
        Refusal::Connections,
        Refusal::ConnectionsPerAddress,
        Refusal::HeaderTimeout,
        Refusal::BodyTimeout,
        Refusal::IdleTimeout,
        Refusal::BodyBudget,
        Refusal::Inflight,
        Refusal::QueueFull,
        Refusal::Stopping,
        Refusal::Unauthorized,
        Refusal::Forbidden,
        Refusal::MeshQuota,
        Refusal::UriTooLong,
    ];
    /// The `reason` label.
    pub fn label(self) -> &'static str {
        match self {
            Refusal::Connections => "connections",
            Refusal::ConnectionsPerAddress => "connections_per_address",
            Refusal::HeaderTimeout => "header_timeout",
            Refusal::BodyTimeout => "body_timeout",
            Refusal::IdleTimeout => "idle_timeout",
            Refusal::BodyBudget => "body_budget",
            Refusal::Inflight => "inflight",
            Refusal::QueueFull => "queue_full",
            Refusal::Stopping => "stopping",
            Refusal::Unauthorized => "unauthorized",
            Refusal::Forbidden => "forbidden",
            Refusal::MeshQuota => "mesh_quota",
            Refusal::UriTooLong => "uri_too_long",
        }
    }
}

/// Request counters and latency histograms by (method, route, status), and refusals by
/// reason.
#[derive(Debug, Default)]
pub struct Metrics {
    series: Mutex<BTreeMap<(String, String, u16), Series>>,
    refused: [std::sync::atomic::AtomicU64; Refusal::ALL.len()],
}

impl Metrics {
    /// Counts one refusal.
    pub(crate) fn refuse(&self, why: Refusal) {
        self.refused[why as usize].fetch_add(1, Ordering::Relaxed);
    }
    /// Refusals counted for `why` so far.
    pub fn refused(&self, why: Refusal) -> u64 {
        self.refused[why as usize].load(Ordering::Relaxed)
    }

    /// Records one answered request.
    pub(crate) fn observe(&self, method: &str, route: &str, status: u16, seconds: f64) {
        let mut m = self.series.lock().unwrap_or_else(|e| e.into_inner());
        let s = m.entry((method.to_owned(), route.to_owned(), status)).or_default();
        s.count += 1;
        s.sum += seconds;
        for (b, &le) in s.buckets.iter_mut().zip(BUCKETS.iter()) {
            if seconds <= le {
                *b += 1;
            }
        }
    }

    /// Requests recorded for (method, route, status) so far.
    pub fn count(&self, method: &str, route: &str, status: u16) -> u64 {
        let m = self.series.lock().unwrap_or_else(|e| e.into_inner());
        m.get(&(method.to_owned(), route.to_owned(), status)).map_or(0, |s| s.count)
    }
}

fn esc(s: &str) -> String {
    s.replace('\\', "\\\\").replace('"', "\\\"").replace('\n', "\\n")
}

fn scalar(out: &mut String, name: &str, kind: &str, help: &str, value: f64) {
    let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} {kind}\n{name} {value}");
}

/// The whole exposition text.
pub fn render(state: &AppState) -> String {
    let mut out = String::new();
    {
        let m = state.metrics.series.lock().unwrap_or_else(|e| e.into_inner());
        out += "# HELP cfm_http_requests_total Requests answered, by method, route and status.\n";
        out += "# TYPE cfm_http_requests_total counter\n";
        for ((method, route, status), s) in m.iter() {
            let _ = writeln!(
                out,
                "cfm_http_requests_total{{method=\"{}\",route=\"{}\",status=\"{status}\"}} {}",
                esc(method),
                esc(route),
                s.count
            );
        }
        out += "# HELP cfm_http_request_duration_seconds Request latency, by method, route and status.\n";
        out += "# TYPE cfm_http_request_duration_seconds histogram\n";
        for ((method, route, status), s) in m.iter() {
            let labels =
                format!("method=\"{}\",route=\"{}\",status=\"{status}\"", esc(method), esc(route));
            for (b, le) in s.buckets.iter().zip(BUCKETS.iter()) {
                let _ = writeln!(
                    out,
                    "cfm_http_request_duration_seconds_bucket{{{labels},le=\"{le}\"}} {b}"
                );
            }
            let _ = writeln!(
                out,
                "cfm_http_request_duration_seconds_bucket{{{labels},le=\"+Inf\"}} {}",
                s.count
            );
            let _ = writeln!(out, "cfm_http_request_duration_seconds_sum{{{labels}}} {}", s.sum);
            let _ =
                writeln!(out, "cfm_http_request_duration_seconds_count{{{labels}}} {}", s.count);
        }
    }
    out += "# HELP cfm_refused_total Requests refused and connections closed by the service, by reason.\n";
    out += "# TYPE cfm_refused_total counter\n";
    for why in Refusal::ALL {
        let n = if why == Refusal::QueueFull {
            state.pool.stats().rejected.load(Ordering::Relaxed)
        } else {
            state.metrics.refused(why)
        };
        let _ = writeln!(out, "cfm_refused_total{{reason=\"{}\"}} {n}", why.label());
    }
    let p = state.pool.stats();
    let ld = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed) as f64;
    scalar(
        &mut out,
        "cfm_queue_depth",
        "gauge",
        "Jobs waiting for a worker.",
        state.pool.queued() as f64,
    );
    scalar(
        &mut out,
        "cfm_jobs_running",
        "gauge",
        "Jobs running on a worker.",
        p.running.load(Ordering::SeqCst) as f64,
    );
    scalar(&mut out, "cfm_workers", "gauge", "Compute workers.", state.pool.workers() as f64);
    scalar(
        &mut out,
        "cfm_queue_capacity",
        "gauge",
        "Jobs admitted at most (workers + queue).",
        state.pool.capacity() as f64,
    );
    scalar(
        &mut out,
        "cfm_jobs_rejected_total",
        "counter",
        "Jobs refused with 503 (queue full).",
        ld(&p.rejected),
    );
    scalar(&mut out, "cfm_jobs_finished_total", "counter", "Jobs that ended.", ld(&p.finished));
    scalar(
        &mut out,
        "cfm_jobs_cancelled_total",
        "counter",
        "Jobs cancelled (deadline, disconnect).",
        ld(&p.cancelled),
    );
    scalar(
        &mut out,
        "cfm_jobs_panicked_total",
        "counter",
        "Jobs that panicked (caught).",
        ld(&p.panicked),
    );
    if let Some(b) = &state.backend {
        jobs(&mut out, state, b);
    }
    let c = state.bases.stats();
    scalar(
        &mut out,
        "cfm_basis_cache_hits_total",
        "counter",
        "Eigenbasis requests served from the cache.",
        ld(&c.hits),
    );
    scalar(
        &mut out,
        "cfm_basis_cache_misses_total",
        "counter",
        "Eigenbasis requests that started a computation (loads from the cache directory are counted by cfm_basis_tier_loads_total only).",
        ld(&c.misses),
    );
    scalar(
        &mut out,
        "cfm_basis_cache_shared_total",
        "counter",
        "Eigenbasis requests that joined a running computation.",
        ld(&c.shared),
    );
    scalar(
        &mut out,
        "cfm_basis_computed_total",
        "counter",
        "Eigenbases computed.",
        ld(&c.computed),
    );
    scalar(
        &mut out,
        "cfm_basis_tier_loads_total",
        "counter",
        "Eigenbases loaded from the persistent cache directory (requests and start-up warm-up).",
        ld(&c.tier_loads),
    );
    scalar(
        &mut out,
        "cfm_basis_cache_bytes",
        "gauge",
        "Bytes held by the eigenbasis cache.",
        state.bases.bytes() as f64,
    );
    scalar(
        &mut out,
        "cfm_basis_cache_entries",
        "gauge",
        "Eigenbases held.",
        state.bases.entries() as f64,
    );
    scalar(
        &mut out,
        "cfm_basis_cache_capacity_bytes",
        "gauge",
        "Byte cap of the eigenbasis cache.",
        state.config.cache_bytes as f64,
    );
    scalar(
        &mut out,
        "cfm_mesh_store_bytes",
        "gauge",
        "Bytes held by the mesh store in memory.",
        state.meshes.bytes() as f64,
    );
    scalar(
        &mut out,
        "cfm_mesh_store_entries",
        "gauge",
        "Meshes held in memory.",
        state.meshes.entries() as f64,
    );
    scalar(
        &mut out,
        "cfm_mesh_store_capacity_bytes",
        "gauge",
        "Byte cap of the mesh store in memory.",
        state.config.store_bytes as f64,
    );
    if let Some(disk) = state.meshes.disk_usage() {
        scalar(
            &mut out,
            "cfm_cache_dir_bytes",
            "gauge",
            "Bytes of the cache directory counted against its cap (eigenbases, meshes, writes in progress).",
            disk.used() as f64,
        );
        scalar(
            &mut out,
            "cfm_cache_dir_capacity_bytes",
            "gauge",
            "Byte cap of the cache directory.",
            disk.cap as f64,
        );
        scalar(
            &mut out,
            "cfm_cache_dir_bases",
            "gauge",
            "Eigenbasis files in the cache directory.",
            disk.entries as f64,
        );
        scalar(
            &mut out,
            "cfm_mesh_store_persisted",
            "gauge",
            "Meshes kept in the cache directory.",
            state.meshes.persisted() as f64,
        );
        scalar(
            &mut out,
            "cfm_mesh_store_persisted_bytes",
            "gauge",
            "Bytes of the mesh files (and their owners files) in the cache directory.",
            state.meshes.persisted_bytes() as f64,
        );
    }
    scalar(
        &mut out,
        "cfm_requests_in_flight",
        "gauge",
        "Requests being handled (probes excluded).",
        (state.config.max_inflight
            - state.inflight.available_permits().min(state.config.max_inflight)) as f64,
    );
    scalar(
        &mut out,
        "cfm_connections_open",
        "gauge",
        "Open client connections.",
        state.connections.len() as f64,
    );
    scalar(
        &mut out,
        "cfm_connections_evicted_total",
        "counter",
        "Idle connections closed to make room for new ones.",
        state.connections.evicted.load(Ordering::Relaxed) as f64,
    );
    scalar(
        &mut out,
        "cfm_body_budget_free_bytes",
        "gauge",
        "Room left in the budget of request bodies held at once.",
        state.body_budget_free() as f64,
    );
    out
}

/// The durable jobs and the NATS backend (`--nats`).
fn jobs(out: &mut String, state: &AppState, b: &super::nats::Backend) {
    let j = &state.jobs;
    let ld = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed) as f64;
    let rows = [
        (
            "cfm_jobs_queued",
            "gauge",
            "Durable jobs waiting for a worker, all replicas (polled every 2 s).",
            ld(&j.queued),
        ),
        (
            "cfm_jobs_unacked",
            "gauge",
            "Durable jobs delivered to a worker and not yet acknowledged, all replicas (polled every 2 s).",
            ld(&j.unacked),
        ),
        (
            "cfm_jobs_oldest_queued_seconds",
            "gauge",
            "Age of the oldest durable job not yet finished, all replicas (polled every 2 s).",
            ld(&j.oldest_ms) / 1e3,
        ),
        ("cfm_jobs_held", "gauge", "Durable jobs this replica is running.", ld(&j.running)),
        ("cfm_jobs_done_total", "counter", "Durable jobs this replica finished.", ld(&j.done)),
        (
            "cfm_jobs_failed_total",
            "counter",
            "Durable jobs this replica recorded as failed.",
            ld(&j.failed),
        ),
        (
            "cfm_jobs_redelivered_total",
            "counter",
            "Deliveries to this replica of durable jobs delivered before.",
            ld(&j.redelivered),
        ),
        (
            "cfm_jobs_handed_back_total",
            "counter",
            "Durable jobs this replica handed back to the stream (stopping, overload, the backend away).",
            ld(&j.handed_back),
        ),
        (
            "cfm_backend_up",
            "gauge",
            "1 while the NATS backend can serve, else 0.",
            f64::from(u8::from(b.unavailable().is_none())),
        ),
        (
            "cfm_backend_connects_total",
            "counter",
            "Connections to NATS made (the first and every reconnection).",
            ld(&b.reconnects),
        ),
    ];
    for (name, kind, help, v) in rows {
        scalar(out, name, kind, help, v);
    }
    *out += "# HELP cfm_backend_errors_total Failed calls to the NATS backend, by operation.\n";
    *out += "# TYPE cfm_backend_errors_total counter\n";
    for (op, n) in b.error_counts() {
        let _ = writeln!(out, "cfm_backend_errors_total{{op=\"{}\"}} {n}", esc(op));
    }
}
