//! `cfm serve`: the REST service (see `cfm::service` and the README's "Service" section).

use std::time::{Duration, Instant};

use cfm::pipeline::ProxyPlan;
use cfm::service::{self, AppState, Backend, NatsConfig, ServiceConfig};

#[derive(Debug, clap::Args)]
pub struct ServeArgs {
    /// Address to listen on.
    #[arg(long, env = "CFM_ADDR", default_value = "127.0.0.1:8080")]
    addr: String,
    /// Compute workers (jobs running at once); 0 = the number of cores.
    #[arg(long, env = "CFM_WORKERS", default_value_t = 0)]
    workers: usize,
    /// Jobs that may wait for a worker; beyond that requests get 503 at once.
    #[arg(long, env = "CFM_QUEUE", default_value_t = 32)]
    queue: usize,
    /// Byte cap of the eigenbasis cache.
    #[arg(long, env = "CFM_CACHE_BYTES", default_value_t = 1 << 30)]
    cache_bytes: u64,
    /// Byte cap of the mesh store.
    #[arg(long, env = "CFM_STORE_BYTES", default_value_t = 512 << 20)]
    store_bytes: u64,
    /// Largest request body in bytes.
    #[arg(long, env = "CFM_BODY_LIMIT", default_value_t = 192 << 20)]
    body_limit: usize,
    /// Largest mesh vertex count.
    #[arg(long, env = "CFM_MAX_VERTICES", default_value_t = 2_000_000)]
    max_vertices: usize,
    /// `/match` runs meshes with more vertices than this through a coarse proxy of
    /// `--proxy-vertices` vertices (the point maps are lifted to every vertex); 0 = never.
    #[arg(long, env = "CFM_PROXY_ABOVE", default_value_t = ProxyPlan::default().above)]
    proxy_above: usize,
    /// Vertices of a proxy (at least 4).
    #[arg(long, env = "CFM_PROXY_VERTICES", default_value_t = ProxyPlan::default().vertices)]
    proxy_vertices: usize,
    /// Largest basis size k a request may ask for.
    #[arg(long, env = "CFM_MAX_K", default_value_t = 300)]
    max_k: usize,
    /// Request deadline in seconds (then 504 and the job is cancelled).
    #[arg(long, env = "CFM_DEADLINE", default_value_t = 120.0)]
    deadline: f64,
    /// Threads of the dense kernels (faer's shared pool, 0 = all cores). The default, 1, keeps
    /// every job's kernels sequential, so the parallelism comes from concurrent jobs (splitting
    /// one job's kernels measured slower; bench/MATCH.md).
    #[arg(long, env = "CFM_THREADS", default_value_t = 1)]
    threads: usize,
    /// Requests handled at once (probes excluded); beyond that 503 at once.
    #[arg(long, env = "CFM_MAX_INFLIGHT", default_value_t = 64)]
    max_inflight: usize,
    /// Directory of the persistent eigenbasis cache and of the uploaded meshes
    /// (content-addressed, checksummed files readable by their owner only, that survive
    /// restarts). None: memory only.
    #[arg(long, env = "CFM_CACHE_DIR", value_name = "DIR")]
    cache_dir: Option<std::path::PathBuf>,
    /// With --cache-dir: byte cap of the directory, eigenbases and uploaded meshes together
    /// (must be positive; default 8 GiB). The least recently used bases are deleted to make
    /// room; meshes are deleted only by DELETE /meshes/{id}, and an upload that does not fit
    /// beside the other meshes is answered 507.
    #[arg(
        long,
        env = "CFM_CACHE_DIR_BYTES",
        value_name = "BYTES",
        default_value_t = ServiceConfig::DEFAULT_CACHE_DIR_BYTES,
        value_parser = clap::value_parser!(u64).range(1..)
    )]
    cache_dir_bytes: u64,
    /// With --cache-dir: at start-up, load the most recently written bases from the directory
    /// into the in-memory cache (in the background, up to half the cache cap), so that a
    /// restarted server answers for the meshes it knew from memory again.
    #[arg(long, env = "CFM_WARM_UP", default_value_t = true, action = clap::ArgAction::Set)]
    warm_up: bool,
    /// Seconds that running requests get to finish after SIGTERM (or Ctrl-C) before the
    /// process exits anyway. New connections are refused as soon as the signal arrives.
    #[arg(long, env = "CFM_GRACE", default_value_t = 30.0)]
    grace: f64,
    /// Bytes of request bodies held at once; a request is charged twice its body's length
    /// before the body is read, and waits (then 503) when the budget is spent.
    #[arg(long, env = "CFM_BODY_BUDGET", default_value_t = 512 << 20)]
    body_budget: u64,
    /// Seconds a client has to send its request headers (and to start its next request on a
    /// kept-alive connection).
    #[arg(long, env = "CFM_HEADER_TIMEOUT", default_value_t = 10.0)]
    header_timeout: f64,
    /// Seconds a client has to send a whole request body (then 408).
    #[arg(long, env = "CFM_BODY_TIMEOUT", default_value_t = 60.0)]
    body_timeout: f64,
    /// Seconds after which a connection with no traffic and no request in progress is closed.
    #[arg(long, env = "CFM_IDLE_TIMEOUT", default_value_t = 30.0)]
    idle_timeout: f64,
    /// Open connections at most (beyond it the longest-idle one is closed, or 503).
    #[arg(long, env = "CFM_MAX_CONNECTIONS", default_value_t = 1024)]
    max_connections: usize,
    /// Open connections per client address at most (beyond it as above, or 429).
    #[arg(long, env = "CFM_MAX_CONNECTIONS_PER_ADDRESS", default_value_t = 256)]
    max_connections_per_address: usize,
    /// File of API keys, one `ROLE KEY` line each (roles read, write, admin); readable by the
    /// service user only. Without it every client may do everything.
    #[arg(long, env = "CFM_API_KEYS", value_name = "FILE")]
    api_keys: Option<std::path::PathBuf>,
    /// Meshes one API key may hold at most.
    #[arg(long, env = "CFM_MAX_MESHES_PER_KEY", default_value_t = 1000)]
    max_meshes_per_key: usize,
    /// A web origin (`scheme://host[:port]`) whose pages may call the service from a browser,
    /// besides the server's own; repeat it or separate origins by commas.
    #[arg(long, env = "CFM_ALLOW_ORIGIN", value_delimiter = ',')]
    allow_origin: Vec<String>,
    /// Also serve `/metrics` (and the probes) without keys on this address, e.g. one that only
    /// the monitoring network reaches.
    #[arg(long, env = "CFM_METRICS_ADDR", value_name = "ADDR")]
    metrics_addr: Option<String>,
    /// NATS server URL (`nats://host:4222`, several separated by commas): the shared backend
    /// of several replicas. Uploaded meshes, eigenbases and jobs go to JetStream buckets and a
    /// work-queue stream (docs/SCALING.md); the in-memory caches stay in front. Without it the
    /// server keeps everything in memory (and --cache-dir) and `/jobs` answers 501.
    #[arg(long, env = "CFM_NATS_URL", value_name = "URL")]
    nats: Option<String>,
    /// With --nats: prefix of the bucket, stream and subject names.
    #[arg(long, env = "CFM_NATS_PREFIX", default_value = "cfm", value_parser = nats_prefix)]
    nats_prefix: String,
    /// With --nats: this replica's name in job records (default: the host name and the pid).
    #[arg(long, env = "CFM_REPLICA_NAME")]
    replica_name: Option<String>,
    /// With --nats: JetStream replicas of each bucket and of the stream (1, 3 or 5; at most the
    /// NATS cluster's size).
    #[arg(long, env = "CFM_NATS_REPLICAS", default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=5))]
    nats_replicas: u8,
    /// With --nats: seconds after which bases, results, job records and queued jobs expire
    /// (0 = never; meshes never expire).
    #[arg(long, env = "CFM_NATS_MAX_AGE", default_value_t = 30 * 86_400)]
    nats_max_age: u64,
    /// With --nats: byte cap of the mesh bucket (JetStream reserves the caps of all buckets in
    /// its storage at creation; the server's `max_file_store` must hold them).
    #[arg(long, env = "CFM_NATS_MESH_BYTES", default_value_t = 4 << 30)]
    nats_mesh_bytes: i64,
    /// With --nats: byte cap of the basis bucket.
    #[arg(long, env = "CFM_NATS_BASIS_BYTES", default_value_t = 16 << 30)]
    nats_basis_bytes: i64,
    /// With --nats: byte cap of the result bucket.
    #[arg(long, env = "CFM_NATS_RESULT_BYTES", default_value_t = 4 << 30)]
    nats_result_bytes: i64,
    /// With --nats: jobs this replica runs at once (0 = --workers).
    #[arg(long, env = "CFM_JOB_WORKERS", default_value_t = 0)]
    job_workers: usize,
    /// With --nats: seconds a job may go unacknowledged before the stream gives it to another
    /// replica (a running job renews it every third of it; a replica that dies loses its jobs
    /// to the others after this long).
    #[arg(long, env = "CFM_JOB_ACK_WAIT", default_value_t = 30.0)]
    job_ack_wait: f64,
    /// With --nats: deliveries of a job at most (a job that fails for the moment is tried
    /// again; after this many it is recorded as failed).
    #[arg(long, env = "CFM_JOB_MAX_DELIVER", default_value_t = 5, value_parser = clap::value_parser!(i64).range(1..))]
    job_max_deliver: i64,
    /// With --nats: seconds a job may run (then it is recorded as failed).
    #[arg(long, env = "CFM_JOB_DEADLINE", default_value_t = 3600.0)]
    job_deadline: f64,
    /// With --nats: results up to this many bytes are included in `GET /jobs/{id}`; larger
    /// ones only through `result_url`.
    #[arg(long, env = "CFM_JOB_INLINE_BYTES", default_value_t = 1 << 20)]
    job_inline_bytes: usize,
    /// Log format on stderr: `text` or `json` (one JSON object per line).
    #[arg(long, env = "CFM_LOG_FORMAT", value_enum, default_value = "text")]
    log_format: LogFormat,
}

/// A prefix of JetStream names: 1 to 32 of `A-Z a-z 0-9 _ -`.
fn nats_prefix(s: &str) -> Result<String, String> {
    let ok = (1..=32).contains(&s.len())
        && s.bytes().all(|c| c.is_ascii_alphanumeric() || c == b'_' || c == b'-');
    if ok { Ok(s.to_owned()) } else { Err("1 to 32 of A-Z a-z 0-9 _ -".into()) }
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum LogFormat {
    Text,
    Json,
}

/// Resolves when SIGTERM or SIGINT arrives.
async fn termination() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = term.recv() => {}
                    _ = tokio::signal::ctrl_c() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

pub fn run(a: ServeArgs) -> Result<(), String> {
    if !(a.deadline.is_finite() && a.deadline > 0.0) {
        return Err(format!("--deadline {} must be a positive number of seconds", a.deadline));
    }
    if !(a.grace.is_finite() && a.grace >= 0.0) {
        return Err(format!("--grace {} must be a non-negative number of seconds", a.grace));
    }
    let seconds = |flag: &str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(Duration::from_secs_f64(v))
        } else {
            Err(format!("{flag} {v} must be a positive number of seconds"))
        }
    };
    let keys = match &a.api_keys {
        Some(path) => Some(std::sync::Arc::new(
            service::auth::KeyRing::from_file(path).map_err(|e| format!("--api-keys {e}"))?,
        )),
        None => None,
    };
    let config = ServiceConfig {
        workers: if a.workers == 0 { ServiceConfig::default_workers() } else { a.workers },
        queue: a.queue,
        cache_bytes: a.cache_bytes,
        store_bytes: a.store_bytes,
        cache_dir_bytes: a.cache_dir_bytes,
        body_limit: a.body_limit,
        max_vertices: a.max_vertices,
        proxy: ProxyPlan {
            above: if a.proxy_above == 0 { usize::MAX } else { a.proxy_above },
            vertices: a.proxy_vertices,
        },
        max_k: a.max_k.max(1),
        deadline: Duration::from_secs_f64(a.deadline),
        max_inflight: a.max_inflight.max(1),
        body_budget: a.body_budget.max(1 << 20),
        header_timeout: seconds("--header-timeout", a.header_timeout)?,
        body_timeout: seconds("--body-timeout", a.body_timeout)?,
        idle_timeout: seconds("--idle-timeout", a.idle_timeout)?,
        max_connections: a.max_connections.max(1),
        max_connections_per_address: a.max_connections_per_address.max(1),
        grace: Duration::from_secs_f64(a.grace),
        allowed_origins: a.allow_origin.iter().map(|o| o.trim().to_owned()).collect(),
        keys,
        max_meshes_per_key: a.max_meshes_per_key,
        ..ServiceConfig::default()
    };
    super::parallelism(a.threads);
    let filter = tracing_subscriber::EnvFilter::try_from_env("CFM_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let logs = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr);
    match a.log_format {
        LogFormat::Text => logs.init(),
        LogFormat::Json => logs.json().flatten_event(true).with_ansi(false).init(),
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| format!("cannot start the runtime: {e}"))?;
    let nats = match &a.nats {
        Some(url) => {
            let mut n = NatsConfig::new(url.clone());
            n.prefix = a.nats_prefix.clone();
            n.replica = a.replica_name.clone().unwrap_or_else(|| {
                let host = std::fs::read_to_string("/etc/hostname").unwrap_or_default();
                let host = host.trim();
                let host = if host.is_empty() { "cfm" } else { host };
                format!("{host}-{}", std::process::id())
            });
            n.replicas = usize::from(a.nats_replicas);
            n.max_age = Duration::from_secs(a.nats_max_age);
            n.mesh_bytes = a.nats_mesh_bytes;
            n.basis_bytes = a.nats_basis_bytes;
            n.result_bytes = a.nats_result_bytes;
            n.job_workers = if a.job_workers == 0 { config.workers } else { a.job_workers };
            n.ack_wait = seconds("--job-ack-wait", a.job_ack_wait)?;
            n.max_deliver = a.job_max_deliver;
            n.job_deadline = seconds("--job-deadline", a.job_deadline)?;
            n.inline_bytes = a.job_inline_bytes;
            Some(n)
        }
        None => None,
    };
    rt.block_on(async move {
        let backend = match nats {
            Some(n) => Some(Backend::start(n).await?),
            None => None,
        };
        let state = AppState::build(config, a.cache_dir.as_deref(), backend).map_err(|e| {
            format!("--cache-dir {}: {e}", a.cache_dir.as_deref().unwrap_or(std::path::Path::new("")).display())
        })?;
        service::start_worker(&state);
        let listener = tokio::net::TcpListener::bind(&a.addr)
            .await
            .map_err(|e| format!("cannot listen on {}: {e}", a.addr))?;
        let local = listener.local_addr().map_err(|e| e.to_string())?;
        tracing::info!(target: "cfm::http", addr = %local, workers = state.config.workers, queue = state.config.queue, "cfm serve listening");
        if matches!(a.log_format, LogFormat::Text) {
            eprintln!("cfm serve: listening on http://{local}");
        }
        if state.config.keys.is_none() && !local.ip().is_loopback() {
            tracing::warn!(
                target: "cfm::http",
                addr = %local,
                "no --api-keys file: every client that reaches this address may upload, compute and delete"
            );
        }
        let metrics_listener = match &a.metrics_addr {
            Some(addr) => Some(
                tokio::net::TcpListener::bind(addr)
                    .await
                    .map_err(|e| format!("cannot listen on --metrics-addr {addr}: {e}"))?,
            ),
            None => None,
        };
        if a.warm_up && a.cache_dir.is_some() {
            let st = state.clone();
            std::thread::spawn(move || {
                let t = std::time::Instant::now();
                let n = st.bases.warm_up(st.config.cache_bytes / 2);
                tracing::info!(
                    target: "cfm::cache",
                    loaded = n,
                    seconds = t.elapsed().as_secs_f64(),
                    "basis cache warmed up from disk"
                );
            });
        }
        // On the signal: stop accepting, let running requests finish within the grace period,
        // then answer those still running 503 (exit 0 either way: the stop was asked for).
        let (tx, rx) = tokio::sync::watch::channel(false);
        let grace_secs = a.grace;
        let stop_at = std::sync::Arc::new(std::sync::Mutex::new(None));
        let at = stop_at.clone();
        tokio::spawn(async move {
            termination().await;
            tracing::info!(target: "cfm::http", grace_secs, "shutting down");
            *at.lock().unwrap_or_else(|e| e.into_inner()) = Some(Instant::now());
            let _ = tx.send(true);
        });
        let stop = |mut rx: tokio::sync::watch::Receiver<bool>| async move {
            let _ = rx.wait_for(|s| *s).await;
        };
        if let Some(l) = metrics_listener {
            let app = service::metrics_router(state.clone());
            tokio::spawn(service::serve_router(l, state.clone(), app, stop(rx.clone())));
        }
        service::serve(listener, state.clone(), stop(rx)).await.map_err(|e| e.to_string())?;
        // The jobs in hand: finished within the grace period, else handed back.
        let until = stop_at.lock().unwrap_or_else(|e| e.into_inner()).unwrap_or_else(Instant::now)
            + Duration::from_secs_f64(grace_secs);
        state.worker.drain(until).await;
        tracing::info!(target: "cfm::http", "stopped");
        Ok::<(), String>(())
    })?;
    // Jobs still running on blocking threads (only after an expired grace period) are not
    // waited for.
    rt.shutdown_timeout(Duration::from_millis(100));
    Ok(())
}
