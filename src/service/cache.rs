//! The eigenbasis cache: bases keyed by [`BasisKey`] (mesh hash + Laplacian options), weighted
//! by their bytes under a cap (moka), with single-flight computation.
//!
//! * A request for `k` pairs is served by any cached basis of the same key with `k' ≥ k`
//!   (the caller uses its first `k` pairs). A computed basis replaces a smaller one.
//! * Concurrent requests for one key share one computation when its `k` is large enough
//!   ([`CacheStatus::Shared`]). The computation is a task of its own, so a request that is
//!   dropped (deadline, disconnect) does not restart it for the others; it is cancelled only
//!   when its last waiter is gone.
//! * A second tier ([`BasisTier`], e.g. the on-disk store of `disk`) can be consulted before
//!   computing and fed after computing; both calls run on the compute pool, where blocking
//!   file I/O is fine.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;

use serde::Serialize;
use tokio::sync::watch;
use utoipa::ToSchema;

use super::pool::{Cancel, Pool};
use super::problem::Problem;
use crate::mesh::TriMesh;
use crate::pipeline;
use crate::spectral::SpectralBasis;
use crate::spectral::laplacian::BasisKey;

/// Where a basis came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub(crate) enum CacheStatus {
    /// Found in the cache (possibly a larger basis whose prefix is used).
    Hit,
    /// Computed for this request.
    Miss,
    /// Computed once for this and other concurrent requests; this one joined a computation
    /// already running.
    Shared,
    /// Loaded from the second tier.
    Tier,
}

/// A slower, larger store behind the in-memory cache (for instance files on disk). Both
/// methods are called on a compute worker and may block.
pub trait BasisTier: Send + Sync + std::fmt::Debug {
    /// A stored basis for `key` with at least `k` pairs, if any (`k = 0`: all stored pairs).
    fn load(&self, key: &BasisKey, k: usize) -> Option<SpectralBasis>;
    /// Stores a freshly computed basis (errors are the tier's to log; they do not fail the
    /// request).
    fn save(&self, basis: &SpectralBasis);
    /// Keys held, most useful first, with an estimate of their size in bytes (for the
    /// start-up warm-up, [`BasisCache::warm_up`]); none by default.
    fn keys(&self) -> Vec<(BasisKey, u64)> {
        Vec::new()
    }
}

/// Several tiers consulted in order: a basis found in a later tier is also saved in the
/// earlier ones, and a computed basis is saved in all (e.g. the cache directory in front of
/// the NATS backend).
#[derive(Debug)]
pub struct TierChain(pub Vec<Arc<dyn BasisTier>>);

impl BasisTier for TierChain {
    fn load(&self, key: &BasisKey, k: usize) -> Option<SpectralBasis> {
        for (i, t) in self.0.iter().enumerate() {
            if let Some(b) = t.load(key, k) {
                for earlier in &self.0[..i] {
                    earlier.save(&b);
                }
                return Some(b);
            }
        }
        None
    }
    fn save(&self, basis: &SpectralBasis) {
        for t in &self.0 {
            t.save(basis);
        }
    }
    fn keys(&self) -> Vec<(BasisKey, u64)> {
        self.0.first().map(|t| t.keys()).unwrap_or_default()
    }
}

type FlightResult = Option<Result<(Arc<SpectralBasis>, bool), Problem>>;

struct Flight {
    id: u64,
    k: usize,
    waiters: usize,
    cancel: Cancel,
    rx: watch::Receiver<FlightResult>,
}

/// Counters of the cache, for `/metrics`.
#[derive(Debug, Default)]
pub struct CacheStats {
    /// Requests served from memory.
    pub hits: AtomicU64,
    /// Requests that started a computation (found neither in memory nor in the second tier;
    /// loads from the tier count in `tier_loads` only).
    pub misses: AtomicU64,
    /// Requests that joined a running computation.
    pub shared: AtomicU64,
    /// Computations that finished with a basis.
    pub computed: AtomicU64,
    /// Bases loaded from the second tier.
    pub tier_loads: AtomicU64,
}

/// The cache. Share it behind an `Arc`.
pub struct BasisCache {
    store: moka::sync::Cache<BasisKey, Arc<SpectralBasis>>,
    flights: Mutex<HashMap<BasisKey, Flight>>,
    next_id: AtomicU64,
    stats: CacheStats,
    tier: Option<Arc<dyn BasisTier>>,
}

impl std::fmt::Debug for BasisCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BasisCache")
            .field("entries", &self.store.entry_count())
            .field("bytes", &self.store.weighted_size())
            .finish()
    }
}

/// Bytes a basis is charged in the cache (its matrices plus a fixed overhead).
pub fn basis_weight(b: &SpectralBasis) -> u32 {
    (b.heap_bytes() + 512).min(u32::MAX as usize) as u32
}

/// Decrements the waiter count of a flight when a request stops waiting; the last one
/// cancels the computation.
struct Waiter<'a> {
    cache: &'a BasisCache,
    key: BasisKey,
    id: u64,
}

impl Drop for Waiter<'_> {
    fn drop(&mut self) {
        let mut map = self.cache.lock();
        if let Some(f) = map.get_mut(&self.key)
            && f.id == self.id
        {
            f.waiters = f.waiters.saturating_sub(1);
            if f.waiters == 0 {
                f.cancel.set();
                map.remove(&self.key);
            }
        }
        // Otherwise the flight already finished, or was replaced by a larger one and keeps
        // running for the waiters it has (it then ends with them: its result is cached).
    }
}

impl BasisCache {
    /// A cache of at most `max_bytes` bytes of bases.
    pub(crate) fn new(max_bytes: u64, tier: Option<Arc<dyn BasisTier>>) -> Self {
        let store = moka::sync::Cache::builder()
            .max_capacity(max_bytes)
            .weigher(|_k: &BasisKey, v: &Arc<SpectralBasis>| basis_weight(v))
            .build();
        Self {
            store,
            flights: Mutex::new(HashMap::new()),
            next_id: AtomicU64::new(1),
            stats: CacheStats::default(),
            tier,
        }
    }

    fn lock(&self) -> MutexGuard<'_, HashMap<BasisKey, Flight>> {
        self.flights.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Loads bases from the second tier into memory, most useful first, while their sizes fit
    /// in `budget` bytes (and the cache's own cap); returns how many were loaded. Blocking:
    /// run it off the async runtime. A restarted server calls it once at start-up so that the
    /// bases it held before are memory hits again; requests that arrive before their basis is
    /// loaded fall back to the tier as usual, and nothing is loaded twice into the cache.
    pub fn warm_up(&self, budget: u64) -> usize {
        let Some(tier) = &self.tier else { return 0 };
        // Chosen most useful first; loaded least useful first, so that a tier which counts
        // loads as uses (the disk store's recency) keeps its order.
        let mut chosen = Vec::new();
        let mut planned = 0u64;
        for (key, size) in tier.keys() {
            if planned.saturating_add(size) > budget || self.store.contains_key(&key) {
                continue;
            }
            planned += size;
            chosen.push(key);
        }
        let mut loaded = 0;
        for key in chosen.into_iter().rev() {
            if self.store.contains_key(&key) {
                continue;
            }
            if let Some(b) = tier.load(&key, 0)
                && b.key == key
            {
                loaded += 1;
                self.stats.tier_loads.fetch_add(1, Ordering::Relaxed);
                let b = Arc::new(b);
                // A basis computed meanwhile with more pairs wins.
                if self.store.get(&key).is_none_or(|old| old.k() < b.k()) {
                    self.store.insert(key, b);
                }
            }
        }
        self.store.run_pending_tasks();
        loaded
    }

    /// The counters.
    pub fn stats(&self) -> &CacheStats {
        &self.stats
    }
    /// Bytes held (after pending evictions are applied).
    pub fn bytes(&self) -> u64 {
        self.store.run_pending_tasks();
        self.store.weighted_size()
    }
    /// Bases held.
    pub fn entries(&self) -> u64 {
        self.store.entry_count()
    }
    /// Computations running.
    pub fn in_flight(&self) -> usize {
        self.lock().len()
    }

    /// A cached basis for `key` with at least `k` pairs, if any (counts no hit).
    pub fn peek(&self, key: &BasisKey, k: usize) -> Option<Arc<SpectralBasis>> {
        self.store.get(key).filter(|b| b.k() >= k)
    }

    /// The basis of `mesh` (whose content hash is in `key`) with at least `k` pairs: from
    /// the cache, from a running computation, or computed now on `pool`. `which` names the
    /// mesh in errors (`"source"`, `"target"`, `"mesh"`).
    pub(crate) async fn get(
        self: &Arc<Self>,
        pool: &Arc<Pool>,
        mesh: Arc<TriMesh>,
        key: BasisKey,
        k: usize,
        which: &'static str,
    ) -> Result<(Arc<SpectralBasis>, CacheStatus), Problem> {
        let (mut rx, waiter, status) = {
            let mut map = self.lock();
            // Checked under the lock: a finished flight inserts into the store before it
            // leaves the map, so a miss here with no flight means nobody is computing it.
            if let Some(b) = self.peek(&key, k) {
                self.stats.hits.fetch_add(1, Ordering::Relaxed);
                return Ok((b, CacheStatus::Hit));
            }
            match map.get_mut(&key) {
                Some(f) if f.k >= k && !f.cancel.is_set() => {
                    f.waiters += 1;
                    self.stats.shared.fetch_add(1, Ordering::Relaxed);
                    let w = Waiter { cache: self, key, id: f.id };
                    (f.rx.clone(), w, CacheStatus::Shared)
                }
                _ => {
                    let id = self.next_id.fetch_add(1, Ordering::Relaxed);
                    let cancel = Cancel::new();
                    let (tx, rx) = watch::channel(None);
                    // A smaller flight of the same key keeps running for its own waiters; it
                    // just leaves the map.
                    map.insert(
                        key,
                        Flight { id, k, waiters: 1, cancel: cancel.clone(), rx: rx.clone() },
                    );
                    self.spawn_flight(pool.clone(), mesh, key, k, which, id, cancel.clone(), tx);
                    (rx, Waiter { cache: self, key, id }, CacheStatus::Miss)
                }
            }
        };
        let out = match rx.wait_for(|v| v.is_some()).await {
            Ok(v) => v.clone().unwrap_or_else(|| Err(Problem::internal())),
            Err(_) => Err(Problem::internal()),
        };
        drop(waiter);
        let (b, from_tier) = out?;
        let status =
            if from_tier && status == CacheStatus::Miss { CacheStatus::Tier } else { status };
        Ok((b, status))
    }

    #[allow(clippy::too_many_arguments)]
    fn spawn_flight(
        self: &Arc<Self>,
        pool: Arc<Pool>,
        mesh: Arc<TriMesh>,
        key: BasisKey,
        k: usize,
        which: &'static str,
        id: u64,
        cancel: Cancel,
        tx: watch::Sender<FlightResult>,
    ) {
        let cache = self.clone();
        tokio::spawn(async move {
            let tq = Instant::now();
            let tier = cache.tier.clone();
            let counters = cache.clone();
            let job = pool
                .run(cancel.clone(), move |c| {
                    if let Some(t) = &tier {
                        let t0 = Instant::now();
                        let found = t.load(&key, k);
                        tracing::debug!(
                            which,
                            k,
                            found = found.is_some(),
                            seconds = t0.elapsed().as_secs_f64(),
                            "second-tier lookup"
                        );
                        if let Some(b) = found
                            && b.key == key
                            && b.k() >= k
                            && b.eigenvectors.nrows() == mesh.n_vertices()
                        {
                            return Ok((b, true));
                        }
                    }
                    // Neither in memory nor in the second tier: a computation starts.
                    counters.stats.misses.fetch_add(1, Ordering::Relaxed);
                    let t0 = Instant::now();
                    let r = pipeline::basis(&mesh, k, which, Some(&|| c.is_set()));
                    if let (Ok(b), Some(t)) = (&r, &tier) {
                        t.save(b);
                    }
                    tracing::debug!(
                        which,
                        k,
                        seconds = t0.elapsed().as_secs_f64(),
                        "basis computed"
                    );
                    r.map(|b| (b, false))
                })
                .await;
            tracing::debug!(seconds = tq.elapsed().as_secs_f64(), "basis job returned");
            let out = match job {
                Ok(Ok((b, from_tier))) => {
                    let b = Arc::new(b);
                    if from_tier {
                        cache.stats.tier_loads.fetch_add(1, Ordering::Relaxed);
                    } else {
                        cache.stats.computed.fetch_add(1, Ordering::Relaxed);
                    }
                    let keep = cache.store.get(&key).is_none_or(|old| old.k() < b.k());
                    if keep {
                        cache.store.insert(key, b.clone());
                        cache.store.run_pending_tasks();
                    }
                    tracing::debug!(seconds = tq.elapsed().as_secs_f64(), "basis cached");
                    Ok((b, from_tier))
                }
                Ok(Err(e)) => Err(Problem::from(e)),
                Err(e) => Err(Problem::from(e)),
            };
            {
                let mut map = cache.lock();
                if map.get(&key).is_some_and(|f| f.id == id) {
                    map.remove(&key);
                }
            }
            let _ = tx.send(Some(out));
        });
    }
}
