//! Connections: the accept loop, caps on open connections (in all and per client address),
//! the header and idle timeouts, and the graceful stop.
//!
//! * **Header timeout** ([`ServiceConfig::header_timeout`]): hyper's header read timer; it
//!   also bounds the wait for the next request on a kept-alive connection.
//! * **Idle timeout** ([`ServiceConfig::idle_timeout`]): a connection that has read and
//!   written nothing for that long is closed unless a request of it is in progress (a
//!   client that stops reading its answer is let go; one that stops sending its body gets
//!   the body timeout's 408).
//! * **Caps** ([`ServiceConfig::max_connections`],
//!   [`ServiceConfig::max_connections_per_address`]): a connection beyond a cap closes the
//!   connection of the same scope that has been idle the longest (no request in progress);
//!   when there is none it is answered 503 (all connections) or 429 (its address) and closed.
//! * **Stop** ([`serve`]): on the shutdown signal the listener closes, idle connections close,
//!   and running requests get [`ServiceConfig::grace`] to finish; past it every request still
//!   running is answered 503 (`the server is stopping`) and the connections get a moment to
//!   send it before [`serve`] returns.
//!
//! [`ServiceConfig::header_timeout`]: super::ServiceConfig::header_timeout
//! [`ServiceConfig::idle_timeout`]: super::ServiceConfig::idle_timeout
//! [`ServiceConfig::max_connections`]: super::ServiceConfig::max_connections
//! [`ServiceConfig::max_connections_per_address`]: super::ServiceConfig::max_connections_per_address
//! [`ServiceConfig::grace`]: super::ServiceConfig::grace

use std::collections::HashMap;
use std::future::Future;
use std::io;
use std::net::IpAddr;
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::{Duration, Instant};

use axum::body::Body;
use hyper::body::Incoming;
use hyper_util::rt::{TokioIo, TokioTimer};
use tokio::io::{AsyncRead, AsyncWrite, AsyncWriteExt, ReadBuf};
use tokio::net::TcpStream;
use tower::ServiceExt;

use super::metrics::Refusal;
use super::problem::Problem;
use super::{AppState, Phase};

/// One open connection, as the registry sees it.
#[derive(Debug)]
pub(crate) struct ConnInfo {
    id: u64,
    addr: IpAddr,
    /// Milliseconds since the registry's epoch at the last byte read or written.
    last: AtomicU64,
    /// Requests dispatched on it and not answered yet.
    requests: AtomicUsize,
    close: tokio::sync::Notify,
}

/// The open connections.
#[derive(Debug)]
pub(crate) struct Registry {
    epoch: Instant,
    next_id: AtomicU64,
    open: Mutex<HashMap<u64, Arc<ConnInfo>>>,
    /// Connections closed to make room for new ones.
    pub(crate) evicted: AtomicU64,
}

impl Default for Registry {
    fn default() -> Self {
        Self {
            epoch: Instant::now(),
            next_id: AtomicU64::new(1),
            open: Mutex::new(HashMap::new()),
            evicted: AtomicU64::new(0),
        }
    }
}

/// Why a new connection was refused.
enum Full {
    /// All connections are taken and none is idle: 503.
    All,
    /// The client's address has all its connections and none is idle: 429.
    Address,
}

impl Registry {
    fn now_ms(&self) -> u64 {
        self.epoch.elapsed().as_millis() as u64
    }
    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<u64, Arc<ConnInfo>>> {
        self.open.lock().unwrap_or_else(|e| e.into_inner())
    }
    /// Open connections.
    pub(crate) fn len(&self) -> usize {
        self.lock().len()
    }

    /// Registers a connection from `addr`, closing the longest-idle connection of the full
    /// scope when a cap is reached.
    fn admit(&self, addr: IpAddr, max: usize, per_address: usize) -> Result<Arc<ConnInfo>, Full> {
        let mut open = self.lock();
        let idle_victim = |open: &HashMap<u64, Arc<ConnInfo>>, same_address: bool| {
            open.values()
                .filter(|c| !same_address || c.addr == addr)
                .filter(|c| c.requests.load(Ordering::SeqCst) == 0)
                .min_by_key(|c| (c.last.load(Ordering::Relaxed), c.id))
                .map(|c| c.id)
        };
        let from_address = open.values().filter(|c| c.addr == addr).count();
        let victim = if from_address >= per_address.max(1) {
            Some(idle_victim(&open, true).ok_or(Full::Address)?)
        } else if open.len() >= max.max(1) {
            Some(idle_victim(&open, false).ok_or(Full::All)?)
        } else {
            None
        };
        if let Some(id) = victim
            && let Some(c) = open.remove(&id)
        {
            c.close.notify_one();
            self.evicted.fetch_add(1, Ordering::Relaxed);
        }
        let info = Arc::new(ConnInfo {
            id: self.next_id.fetch_add(1, Ordering::Relaxed),
            addr,
            last: AtomicU64::new(self.now_ms()),
            requests: AtomicUsize::new(0),
            close: tokio::sync::Notify::new(),
        });
        open.insert(info.id, info.clone());
        Ok(info)
    }

    fn remove(&self, info: &ConnInfo) {
        self.lock().remove(&info.id);
    }
}

/// A socket that records the time of its last byte read or written.
struct Tracked {
    inner: TcpStream,
    info: Arc<ConnInfo>,
    registry: Arc<Registry>,
}

impl Tracked {
    fn touch(&self) {
        self.info.last.store(self.registry.now_ms(), Ordering::Relaxed);
    }
}

impl AsyncRead for Tracked {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        let before = buf.filled().len();
        let r = Pin::new(&mut this.inner).poll_read(cx, buf);
        if buf.filled().len() > before {
            this.touch();
        }
        r
    }
}

impl AsyncWrite for Tracked {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        let r = Pin::new(&mut this.inner).poll_write(cx, buf);
        if matches!(r, Poll::Ready(Ok(n)) if n > 0) {
            this.touch();
        }
        r
    }
    fn poll_write_vectored(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        let r = Pin::new(&mut this.inner).poll_write_vectored(cx, bufs);
        if matches!(r, Poll::Ready(Ok(n)) if n > 0) {
            this.touch();
        }
        r
    }
    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }
    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_flush(cx)
    }
    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_shutdown(cx)
    }
}

/// Counts a request of a connection from dispatch to answer.
struct InProgress(Arc<ConnInfo>);

impl Drop for InProgress {
    fn drop(&mut self) {
        self.0.requests.fetch_sub(1, Ordering::SeqCst);
    }
}

/// Answers a refused connection with `problem` (and `Connection: close`) without reading
/// its request, then closes it.
async fn refuse(mut stream: TcpStream, problem: Problem) {
    let body = serde_json::to_string(&problem).unwrap_or_default();
    let reason = problem.status_code().canonical_reason().unwrap_or("");
    let mut head = format!(
        "HTTP/1.1 {} {reason}\r\ncontent-type: application/problem+json\r\ncontent-length: {}\r\nconnection: close\r\n",
        problem.status,
        body.len()
    );
    if let Some(s) = problem.retry_after {
        head += &format!("retry-after: {s}\r\n");
    }
    head += "\r\n";
    let _ = tokio::time::timeout(Duration::from_secs(2), async {
        stream.write_all(head.as_bytes()).await?;
        stream.write_all(body.as_bytes()).await?;
        stream.shutdown().await
    })
    .await;
}

/// Serves `state`'s router on `listener` until `shutdown` completes, then stops as the
/// [module docs](self) say.
pub(crate) async fn serve(
    listener: tokio::net::TcpListener,
    state: Arc<AppState>,
    router: axum::Router,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> io::Result<()> {
    let registry = state.connections.clone();
    let cfg = &state.config;
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder
        .timer(TokioTimer::new())
        .header_read_timeout(cfg.header_timeout)
        .max_buf_size((cfg.max_uri_bytes + (16 << 10)).max(64 << 10));
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let tick = (cfg.idle_timeout / 4).clamp(Duration::from_millis(50), Duration::from_secs(1));
    tokio::pin!(shutdown);
    loop {
        let (stream, peer) = tokio::select! {
            _ = &mut shutdown => break,
            r = listener.accept() => match r {
                Ok(x) => x,
                Err(e) => {
                    // Out of file descriptors and the like: wait for connections to close.
                    tracing::warn!(target: "cfm::http", error = %e, "accept failed");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
        };
        let info = match registry.admit(
            peer.ip(),
            cfg.max_connections,
            cfg.max_connections_per_address,
        ) {
            Ok(info) => info,
            Err(full) => {
                let problem = match full {
                    Full::All => {
                        state.metrics.refuse(Refusal::Connections);
                        Problem::unavailable(
                            format!(
                                "the server has {} connections open, its limit, and none is idle",
                                cfg.max_connections
                            ),
                            Some(state.retry_after()),
                        )
                    }
                    Full::Address => {
                        state.metrics.refuse(Refusal::ConnectionsPerAddress);
                        Problem::too_many(
                            format!(
                                "your address has {} connections open, its limit, and none is idle",
                                cfg.max_connections_per_address
                            ),
                            1,
                        )
                    }
                };
                tokio::spawn(refuse(stream, problem));
                continue;
            }
        };
        let _ = stream.set_nodelay(true);
        let io = Tracked { inner: stream, info: info.clone(), registry: registry.clone() };
        let svc_info = info.clone();
        let router = router.clone();
        let svc = tower::service_fn(move |req: hyper::Request<Incoming>| {
            let info = svc_info.clone();
            let router = router.clone();
            async move {
                info.requests.fetch_add(1, Ordering::SeqCst);
                let _in_progress = InProgress(info);
                router.oneshot(req.map(Body::new)).await
            }
        });
        let conn = builder
            .serve_connection(TokioIo::new(io), hyper_util::service::TowerToHyperService::new(svc));
        let registry = registry.clone();
        let mut stop = stop_rx.clone();
        let idle = cfg.idle_timeout;
        let st = state.clone();
        tokio::spawn(async move {
            tokio::pin!(conn);
            let mut graceful = false;
            loop {
                tokio::select! {
                    r = conn.as_mut() => {
                        if let Err(e) = r
                            && e.is_timeout() {
                                st.metrics.refuse(Refusal::HeaderTimeout);
                            }
                        break;
                    }
                    _ = info.close.notified() => break,
                    _ = stop.wait_for(|s| *s), if !graceful => {
                        conn.as_mut().graceful_shutdown();
                        graceful = true;
                    }
                    _ = tokio::time::sleep(tick) => {
                        let quiet = registry.now_ms().saturating_sub(info.last.load(Ordering::Relaxed));
                        if info.requests.load(Ordering::SeqCst) == 0
                            && quiet >= idle.as_millis() as u64
                        {
                            st.metrics.refuse(Refusal::IdleTimeout);
                            break;
                        }
                    }
                }
            }
            registry.remove(&info);
        });
    }
    drop(listener);
    state.set_phase(Phase::Draining);
    let _ = stop_tx.send(true);
    let until = Instant::now() + cfg.grace;
    while registry.len() > 0 && Instant::now() < until {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    if registry.len() > 0 {
        tracing::warn!(target: "cfm::http", open = registry.len(), "grace period over: answering the running requests 503");
        state.set_phase(Phase::Aborting);
        let until = Instant::now() + Duration::from_secs(2);
        while registry.len() > 0 && Instant::now() < until {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
    Ok(())
}
