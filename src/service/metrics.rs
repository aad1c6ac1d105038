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

/// Request counters and latency histograms by (method, route, status).
#[derive(Debug, Default)]
pub struct Metrics {
    series: Mutex<BTreeMap<(String, String, u16), Series>>,
}

impl Metrics {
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
    out
}
