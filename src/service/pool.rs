//! The bounded compute pool: `workers` jobs run at once on blocking threads, at most `queue`
//! more wait for a worker, and a job beyond that is refused at once ([`JobError::Overloaded`],
//! answered 503). Every job gets a [`Cancel`] flag that the library's loops poll; a job that
//! panics is caught and reported as [`JobError::Panicked`].
//!
//! A queued job that is dropped before it starts (its request timed out or its client went
//! away) never runs. A running job keeps its worker until it returns, so the number of jobs
//! holding memory is at most `workers + queue` whatever the callers do.

use std::panic::AssertUnwindSafe;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};

use tokio::sync::Semaphore;

/// A shared cancel flag. Clones share the flag.
#[derive(Debug, Clone, Default)]
pub struct Cancel(Arc<AtomicBool>);

impl Cancel {
    /// A new, unset flag.
    pub fn new() -> Self {
        Self::default()
    }
    /// Whether the flag is set.
    pub fn is_set(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
    /// Sets the flag.
    pub fn set(&self) {
        self.0.store(true, Ordering::Relaxed);
    }
    /// A guard that sets the flag when dropped (e.g. when a request future is dropped on a
    /// deadline or a disconnect).
    pub fn guard(&self) -> CancelOnDrop {
        CancelOnDrop(self.clone())
    }
}

/// Sets its [`Cancel`] flag when dropped.
#[derive(Debug)]
pub struct CancelOnDrop(Cancel);

impl Drop for CancelOnDrop {
    fn drop(&mut self) {
        self.0.set();
    }
}

/// Why a job did not produce a value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JobError {
    /// The queue was full.
    Overloaded,
    /// The cancel flag was set before the job started.
    Cancelled,
    /// The job panicked (the panic was caught).
    Panicked,
}

/// Counters of the pool, for `/metrics`.
#[derive(Debug, Default)]
pub struct PoolStats {
    /// Jobs admitted and not finished (queued + running).
    pub admitted: AtomicUsize,
    /// Jobs running.
    pub running: AtomicUsize,
    /// Jobs refused because the queue was full.
    pub rejected: AtomicU64,
    /// Jobs that finished (including cancelled and panicked ones).
    pub finished: AtomicU64,
    /// Jobs whose cancel flag was set when they ended or before they started.
    pub cancelled: AtomicU64,
    /// Jobs that panicked.
    pub panicked: AtomicU64,
    /// Mean run time of recent jobs in microseconds (exponentially weighted, 1/8 per job).
    pub mean_job_micros: AtomicU64,
}

impl PoolStats {
    fn record(&self, micros: u64) {
        let _ = self.mean_job_micros.fetch_update(Ordering::Relaxed, Ordering::Relaxed, |m| {
            Some(if m == 0 { micros } else { m - m / 8 + micros / 8 })
        });
    }
}

/// The pool. Cheap to share behind an `Arc`.
#[derive(Debug)]
pub struct Pool {
    workers: usize,
    capacity: usize,
    permits: Arc<Semaphore>,
    stats: Arc<PoolStats>,
}

struct Admitted(Arc<PoolStats>);

impl Drop for Admitted {
    fn drop(&mut self) {
        self.0.admitted.fetch_sub(1, Ordering::SeqCst);
    }
}

impl Pool {
    /// A pool of `workers` (at least 1) running jobs and `queue` waiting ones.
    pub(crate) fn new(workers: usize, queue: usize) -> Self {
        let workers = workers.max(1);
        Self {
            workers,
            capacity: workers + queue,
            permits: Arc::new(Semaphore::new(workers)),
            stats: Arc::new(PoolStats::default()),
        }
    }
    /// Number of workers.
    pub fn workers(&self) -> usize {
        self.workers
    }
    /// Jobs admitted at most (workers + queue).
    pub fn capacity(&self) -> usize {
        self.capacity
    }
    /// The counters.
    pub fn stats(&self) -> &PoolStats {
        &self.stats
    }
    /// Jobs waiting for a worker.
    pub fn queued(&self) -> usize {
        let a = self.stats.admitted.load(Ordering::SeqCst);
        a.saturating_sub(self.stats.running.load(Ordering::SeqCst))
    }
    /// Seconds a job submitted now is expected to wait for a worker: the mean job time ×
    /// (jobs queued + 1) / workers (0 before any job ran).
    pub fn expected_wait_secs(&self) -> f64 {
        let mean = self.stats.mean_job_micros.load(Ordering::Relaxed) as f64 * 1e-6;
        mean * (self.queued() + 1) as f64 / self.workers as f64
    }
    /// Whether a new job would be refused now.
    pub fn is_full(&self) -> bool {
        self.stats.admitted.load(Ordering::SeqCst) >= self.capacity
    }

    /// Runs `f` on a worker once one is free, or fails at once with
    /// [`JobError::Overloaded`] when `workers + queue` jobs are already admitted.
    ///
    /// `f` gets the cancel flag to poll. Dropping the returned future before the job starts
    /// removes it from the queue; after it started, the job runs to its end (set `cancel` to
    /// make it end early) and keeps its worker until then.
    pub(crate) async fn run<T, F>(&self, cancel: Cancel, f: F) -> Result<T, JobError>
    where
        T: Send + 'static,
        F: FnOnce(&Cancel) -> T + Send + 'static,
    {
        let prev = self.stats.admitted.fetch_add(1, Ordering::SeqCst);
        let slot = Admitted(self.stats.clone());
        if prev >= self.capacity {
            self.stats.rejected.fetch_add(1, Ordering::Relaxed);
            return Err(JobError::Overloaded);
        }
        let permit = self.permits.clone().acquire_owned().await.map_err(|_| JobError::Cancelled)?;
        if cancel.is_set() {
            self.stats.cancelled.fetch_add(1, Ordering::Relaxed);
            self.stats.finished.fetch_add(1, Ordering::Relaxed);
            return Err(JobError::Cancelled);
        }
        let stats = self.stats.clone();
        let handle = tokio::task::spawn_blocking(move || {
            let _slot = slot;
            let _permit = permit;
            stats.running.fetch_add(1, Ordering::SeqCst);
            let t = std::time::Instant::now();
            let out = std::panic::catch_unwind(AssertUnwindSafe(|| f(&cancel)));
            stats.record(t.elapsed().as_micros().min(u64::MAX as u128) as u64);
            stats.running.fetch_sub(1, Ordering::SeqCst);
            stats.finished.fetch_add(1, Ordering::Relaxed);
            if cancel.is_set() {
                stats.cancelled.fetch_add(1, Ordering::Relaxed);
            }
            if out.is_err() {
                stats.panicked.fetch_add(1, Ordering::Relaxed);
            }
            out
        });
        match handle.await {
            Ok(Ok(v)) => Ok(v),
            Ok(Err(_)) | Err(_) => Err(JobError::Panicked),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn full_queue_is_refused_and_panics_are_caught() {
        let pool = Arc::new(Pool::new(1, 1));
        let gate = Arc::new(AtomicBool::new(false));
        let g = gate.clone();
        let p = pool.clone();
        let first = tokio::spawn(async move {
            p.run(Cancel::new(), move |_| {
                while !g.load(Ordering::SeqCst) {
                    std::thread::sleep(std::time::Duration::from_millis(1));
                }
                1
            })
            .await
        });
        while pool.stats().running.load(Ordering::SeqCst) == 0 {
            tokio::time::sleep(std::time::Duration::from_millis(1)).await;
        }
        let p = pool.clone();
        let second = tokio::spawn(async move { p.run(Cancel::new(), |_| 2).await });
        while pool.queued() == 0 {
            tokio::time::sleep(std::time::Duration::from_millis(1)).await;
        }
        assert_eq!(pool.run(Cancel::new(), |_| 3).await, Err(JobError::Overloaded));
        gate.store(true, Ordering::SeqCst);
        assert_eq!(first.await.unwrap(), Ok(1));
        assert_eq!(second.await.unwrap(), Ok(2));
        let r: Result<(), _> = pool.run(Cancel::new(), |_| panic!("boom")).await;
        assert_eq!(r, Err(JobError::Panicked));
        assert_eq!(pool.stats().admitted.load(Ordering::SeqCst), 0);
    }

    #[test]
    fn the_expected_wait_follows_the_mean_job_time_and_the_queue() {
        let pool = Pool::new(2, 4);
        assert_eq!(pool.expected_wait_secs(), 0.0);
        pool.stats().record(4_000_000);
        // One job of 4 s, nothing queued, two workers: 4 × 1 / 2.
        assert!((pool.expected_wait_secs() - 2.0).abs() < 1e-9);
        pool.stats().record(12_000_000);
        // The mean moves by 1/8 of the difference: 4 + 8/8 = 5 s.
        assert!((pool.expected_wait_secs() - 2.5).abs() < 1e-9);
        pool.stats().admitted.store(5, Ordering::SeqCst);
        pool.stats().running.store(2, Ordering::SeqCst);
        // Three queued: 5 × 4 / 2.
        assert!((pool.expected_wait_secs() - 10.0).abs() < 1e-9);
    }
}
