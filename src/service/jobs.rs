//! Durable asynchronous jobs on the NATS backend (`POST /jobs`; [`super::nats`]).
//!
//! * A job's id is the hash of what it computes: its kind, its meshes, its options with every
//!   default filled in, the server's proxy plan and the crate version ([`JobSpec::id`]). The
//!   same request twice is one job; a batch pair's result is the result of the single job of
//!   that pair, shared.
//! * Submission writes the job record (`queued`) to the key-value bucket, then publishes the
//!   job to the work-queue stream and waits for the stream's acknowledgement; only then is
//!   the job accepted (202). A record left `queued` without a message (the publish failed) is
//!   published again by the next submission of the same request.
//! * A worker takes one job at a time per free slot from the stream's durable pull consumer,
//!   marks it `running`, and while it works acknowledges progress every third of the ack wait
//!   (so the stream does not hand it to another worker) and polls its record for a
//!   cancellation. It writes the result object (write-once, named by the job id), marks the
//!   record `done`, and only then acknowledges the message. A worker that dies leaves its
//!   message unacknowledged: the stream delivers it again after the ack wait, to any replica,
//!   which takes the job over; a duplicate delivery of a finished job is acknowledged and
//!   dropped.
//! * On SIGTERM the worker stops taking jobs; the jobs in hand get the grace period to finish,
//!   then are cancelled, recorded `queued` again and handed back (negative acknowledgement),
//!   so another replica picks them up at once.
//! * A job that fails for its inputs (a parameter out of range, a mesh the pipeline cannot
//!   use) is `failed` with the problem a synchronous request would have got; one that fails
//!   for the moment (overload, the backend away) is handed back and tried again, at most
//!   `max_deliver` times.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use async_nats::jetstream::AckKind;
use async_nats::jetstream::kv;
use futures_util::StreamExt;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::nats::{Backend, BackendError};
use super::problem::Problem;
use super::routes::matching::{MatchInput, MatchOptionsSpec, match_pair};
use super::routes::spectrum::{SpectrumRequest, spectrum_of};
use super::routes::stored;
use super::{AppState, Phase};

/// Where a job is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub(crate) enum JobState {
    /// Accepted, waiting for a worker.
    Queued,
    /// A worker is computing it.
    Running,
    /// Finished; the result is stored.
    Done,
    /// Ended with an error (`error` says which).
    Failed,
    /// Cancelled by `DELETE /jobs/{id}`.
    Cancelled,
}

impl JobState {
    /// Whether the job has ended.
    pub fn is_terminal(self) -> bool {
        matches!(self, Self::Done | Self::Failed | Self::Cancelled)
    }
}

/// What a job computes, with every option resolved (the message payload and part of the
/// record).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub(crate) enum JobSpec {
    /// `/match` on each pair `[source, target]` (mesh ids); `batch`: one sub-result per pair.
    Match { pairs: Vec<[String; 2]>, batch: bool, options: MatchOptionsSpec },
    /// `/spectrum` of one mesh.
    Spectrum { mesh: String, k: usize, eigenvectors: bool },
}

impl JobSpec {
    /// The job id: 64 hex digits of the hash of the spec, the server's proxy plan and the
    /// crate version.
    pub fn id(&self, state: &AppState) -> String {
        let mut h = blake3::Hasher::new();
        h.update(b"cfm job v1\0");
        h.update(env!("CARGO_PKG_VERSION").as_bytes());
        let p = state.config.proxy;
        h.update(format!("\0proxy {} {}\0", p.above, p.vertices).as_bytes());
        h.update(&serde_json::to_vec(self).unwrap_or_default());
        h.finalize().to_hex().to_string()
    }
    /// The name of the kind.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Match { .. } => "match",
            Self::Spectrum { .. } => "spectrum",
        }
    }
    /// The spec of the single job of pair `i` of a match job.
    fn pair(&self, i: usize) -> Option<JobSpec> {
        match self {
            Self::Match { pairs, options, .. } => Some(Self::Match {
                pairs: vec![pairs.get(i)?.clone()],
                batch: false,
                options: options.clone(),
            }),
            Self::Spectrum { .. } => None,
        }
    }
    fn n_pairs(&self) -> usize {
        match self {
            Self::Match { pairs, .. } => pairs.len(),
            Self::Spectrum { .. } => 1,
        }
    }
}

/// A job record, as kept in the key-value bucket.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct JobRecord {
    pub id: String,
    pub state: JobState,
    pub stage: String,
    pub spec: JobSpec,
    /// Publications of the job (the message id is `id.generation`: a job queued again after a
    /// cancellation is a new message, not a duplicate).
    pub generation: u32,
    pub attempts: u32,
    pub replica: Option<String>,
    pub submitted_at: f64,
    pub started_at: Option<f64>,
    pub finished_at: Option<f64>,
    pub pairs_done: usize,
    pub pairs_failed: usize,
    pub error: Option<Problem>,
    pub result_bytes: Option<u64>,
}

/// Seconds since the Unix epoch.
pub(crate) fn now() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

impl JobRecord {
    pub fn new(id: String, spec: JobSpec) -> Self {
        Self {
            id,
            state: JobState::Queued,
            stage: "queued".into(),
            spec,
            generation: 0,
            attempts: 0,
            replica: None,
            submitted_at: now(),
            started_at: None,
            finished_at: None,
            pairs_done: 0,
            pairs_failed: 0,
            error: None,
            result_bytes: None,
        }
    }
    fn to_bytes(&self) -> axum::body::Bytes {
        serde_json::to_vec(self).unwrap_or_default().into()
    }
}

/// Counters of the jobs, for `/metrics`.
#[derive(Debug, Default)]
pub struct JobStats {
    /// Jobs running on this replica.
    pub running: AtomicU64,
    /// Jobs this replica finished.
    pub done: AtomicU64,
    /// Jobs this replica recorded as failed.
    pub failed: AtomicU64,
    /// Deliveries this replica received of jobs delivered before.
    pub redelivered: AtomicU64,
    /// Jobs this replica handed back (stopping, overload).
    pub handed_back: AtomicU64,
    /// Jobs waiting in the stream for a worker (all replicas; polled every 2 s).
    pub queued: AtomicU64,
    /// Jobs delivered and not yet acknowledged (all replicas; polled every 2 s).
    pub unacked: AtomicU64,
    /// Age in milliseconds of the oldest job in the stream, queued or running (polled every
    /// 2 s).
    pub oldest_ms: AtomicU64,
}

/// Reads and changes job records (key-value bucket).
#[derive(Clone, Copy)]
pub(crate) struct Records<'a>(pub &'a Backend);

impl Records<'_> {
    fn bucket(&self) -> Result<&kv::Store, BackendError> {
        Ok(&self.0.handles()?.jobs)
    }

    /// The record of `id` and its revision.
    pub async fn get(&self, id: &str) -> Result<Option<(JobRecord, u64)>, BackendError> {
        let e = self.bucket()?.entry(id).await.map_err(|e| self.0.failed("read a job", e))?;
        Ok(e.filter(|e| e.operation == kv::Operation::Put).and_then(|e| {
            serde_json::from_slice::<JobRecord>(&e.value).ok().map(|r| (r, e.revision))
        }))
    }

    /// Creates the record; `Ok(false)` when one exists.
    pub async fn create(&self, rec: &JobRecord) -> Result<bool, BackendError> {
        match self.bucket()?.create(&rec.id, rec.to_bytes()).await {
            Ok(_) => Ok(true),
            Err(e) if e.kind() == kv::CreateErrorKind::AlreadyExists => Ok(false),
            Err(e) => Err(self.0.failed("create a job", e)),
        }
    }

    /// Applies `f` to the record of `id` (compare-and-set, retried on a concurrent change);
    /// `f` returns whether to write. The record after the call, `None` when there is none.
    pub async fn modify(
        &self,
        id: &str,
        mut f: impl FnMut(&mut JobRecord) -> bool,
    ) -> Result<Option<JobRecord>, BackendError> {
        for _ in 0..20 {
            let Some((mut rec, rev)) = self.get(id).await? else { return Ok(None) };
            if !f(&mut rec) {
                return Ok(Some(rec));
            }
            match self.bucket()?.update(id, rec.to_bytes(), rev).await {
                Ok(_) => return Ok(Some(rec)),
                Err(e) if e.kind() == kv::UpdateErrorKind::WrongLastRevision => continue,
                Err(e) => return Err(self.0.failed("update a job", e)),
            }
        }
        Err(BackendError("the job record kept changing; try again".into()))
    }
}

/// Publishes generation `generation` of job `id` and waits for the stream's acknowledgement.
pub(crate) async fn publish(
    backend: &Backend,
    spec: &JobSpec,
    id: &str,
    generation: u32,
) -> Result<(), BackendError> {
    backend.handles()?;
    let payload = serde_json::to_vec(spec).unwrap_or_default();
    let msg = async_nats::jetstream::message::PublishMessage::build()
        .payload(payload.into())
        .message_id(format!("{id}.{generation}"));
    let ack = backend
        .jetstream()
        .send_publish(backend.config.subject(), msg)
        .await
        .map_err(|e| backend.failed("queue a job", e))?;
    ack.await.map_err(|e| backend.failed("queue a job", e))?;
    Ok(())
}

/// How a job's run ended.
enum Outcome {
    /// The result bytes.
    Done(Vec<u8>),
    /// Failed for its inputs: recorded, not retried.
    Failed(Problem),
    /// Failed for now (overload, the backend away): handed back to the stream.
    Retry(String),
    /// Cancelled by a client.
    Cancelled,
    /// This replica is stopping: handed back.
    Stopping,
}

/// Whether a problem is worth another attempt.
fn transient(p: &Problem) -> bool {
    p.status == 503 || p.status == 504 || p.status == 500
}

/// The jobs this replica holds, so that a stop can hand them back.
#[derive(Debug, Default)]
pub struct Worker {
    in_hand: Mutex<HashMap<String, tokio::sync::watch::Sender<bool>>>,
    done: tokio::sync::Notify,
}

impl Worker {
    fn held(&self) -> usize {
        self.in_hand.lock().unwrap_or_else(|e| e.into_inner()).len()
    }

    /// Waits until every job in hand has ended or been handed back; asks them to hand back
    /// when `until` passes.
    pub async fn drain(&self, until: Instant) {
        loop {
            if self.held() == 0 {
                return;
            }
            let left = until.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            let _ =
                tokio::time::timeout(left.min(Duration::from_millis(200)), self.done.notified())
                    .await;
        }
        for tx in self.in_hand.lock().unwrap_or_else(|e| e.into_inner()).values() {
            let _ = tx.send(true);
        }
        let end = Instant::now() + Duration::from_secs(3);
        while self.held() > 0 && Instant::now() < end {
            let _ = tokio::time::timeout(Duration::from_millis(100), self.done.notified()).await;
        }
    }
}

/// Takes jobs from the stream while the server runs (module docs); also polls the queue
/// depth for `/metrics` and listens for mesh deletions on other replicas.
pub async fn run_worker(state: Arc<AppState>, backend: Arc<Backend>, worker: Arc<Worker>) {
    let slots = Arc::new(tokio::sync::Semaphore::new(backend.config.job_workers.max(1)));
    tokio::spawn(poll_depth(state.clone(), backend.clone()));
    tokio::spawn(listen_for_deletions(state.clone(), backend.clone()));
    let mut phase = state.phase.subscribe();
    loop {
        if state.phase() != Phase::Running {
            return;
        }
        let permit = tokio::select! {
            p = slots.clone().acquire_owned() => match p { Ok(p) => p, Err(_) => return },
            _ = phase.changed() => continue,
        };
        let Ok(h) = backend.handles() else {
            tokio::time::sleep(Duration::from_millis(500)).await;
            continue;
        };
        let batch =
            h.consumer.fetch().max_messages(1).expires(Duration::from_secs(2)).messages().await;
        let mut batch = match batch {
            Ok(b) => b,
            Err(e) => {
                backend.failed("take a job", e);
                tokio::time::sleep(Duration::from_millis(500)).await;
                continue;
            }
        };
        let msg = tokio::select! {
            m = batch.next() => m,
            _ = phase.changed() => None,
        };
        match msg {
            Some(Ok(msg)) => {
                let (st, b, w) = (state.clone(), backend.clone(), worker.clone());
                tokio::spawn(async move {
                    handle(&st, &b, &w, msg).await;
                    drop(permit);
                });
            }
            Some(Err(e)) => {
                backend.failed("take a job", e);
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
            None => {}
        }
    }
}

/// One delivery of a job.
async fn handle(
    state: &AppState,
    backend: &Backend,
    worker: &Worker,
    msg: async_nats::jetstream::Message,
) {
    let records = Records(backend);
    let delivered = msg.info().map(|i| i.delivered).unwrap_or(1);
    if delivered > 1 {
        state.jobs.redelivered.fetch_add(1, Ordering::Relaxed);
    }
    let Ok(spec) = serde_json::from_slice::<JobSpec>(&msg.payload) else {
        tracing::warn!(target: "cfm::jobs", "unreadable job message dropped");
        let _ = msg.ack_with(AckKind::Term).await;
        return;
    };
    let id = spec.id(state);
    let replica = backend.config.replica.clone();
    // Take the job over (a record that ended means a duplicate delivery: drop it).
    let taken = records
        .modify(&id, |r| {
            if r.state.is_terminal() {
                return false;
            }
            r.state = JobState::Running;
            r.stage = "starting".into();
            r.attempts += 1;
            r.replica = Some(replica.clone());
            r.started_at = Some(now());
            true
        })
        .await;
    let rec = match taken {
        Ok(Some(r)) => r,
        Ok(None) => {
            // The record is gone (expired): nothing to report to.
            let _ = msg.ack().await;
            return;
        }
        Err(_) => {
            let _ = msg.ack_with(AckKind::Nak(Some(Duration::from_secs(1)))).await;
            return;
        }
    };
    if rec.state.is_terminal() {
        let _ = msg.ack().await;
        return;
    }
    tracing::info!(target: "cfm::jobs", job = %id, kind = spec.kind(), delivered, "job started");
    let (stop_tx, mut stop_rx) = tokio::sync::watch::channel(false);
    worker.in_hand.lock().unwrap_or_else(|e| e.into_inner()).insert(id.clone(), stop_tx);
    state.jobs.running.fetch_add(1, Ordering::Relaxed);

    // Extends the ack deadline while the job runs; ends when a client cancels the job.
    let ticker = {
        let (ack_wait, progress, id) = (backend.config.ack_wait, msg.clone(), id.clone());
        async move {
            let tick = Duration::from_millis(500);
            let every = (ack_wait / 3).max(tick);
            let mut last = Instant::now();
            loop {
                tokio::time::sleep(tick).await;
                if last.elapsed() >= every {
                    let _ = progress.ack_with(AckKind::Progress).await;
                    last = Instant::now();
                }
                if let Ok(Some((r, _))) = records.get(&id).await
                    && r.state == JobState::Cancelled
                {
                    return;
                }
            }
        }
    };
    let outcome = tokio::select! {
        o = run(state, backend, &spec, &id) => o,
        _ = ticker => Outcome::Cancelled,
        _ = stop_rx.wait_for(|s| *s) => Outcome::Stopping,
        _ = tokio::time::sleep(backend.config.job_deadline) => Outcome::Failed(Problem::deadline()),
    };
    let outcome = match outcome {
        Outcome::Retry(why) if delivered >= backend.config.max_deliver => Outcome::Failed(
            Problem::unavailable(format!("gave up after {delivered} attempts: {why}"), None),
        ),
        o => o,
    };
    finish(state, backend, &msg, &spec, &id, outcome).await;
    state.jobs.running.fetch_sub(1, Ordering::Relaxed);
    worker.in_hand.lock().unwrap_or_else(|e| e.into_inner()).remove(&id);
    worker.done.notify_waiters();
}

/// Records the outcome, then acknowledges (or hands back) the message.
async fn finish(
    state: &AppState,
    backend: &Backend,
    msg: &async_nats::jetstream::Message,
    spec: &JobSpec,
    id: &str,
    outcome: Outcome,
) {
    let records = Records(backend);
    let hand_back = |delay: Option<Duration>| async move {
        state.jobs.handed_back.fetch_add(1, Ordering::Relaxed);
        let _ = records
            .modify(id, |r| {
                if r.state != JobState::Running {
                    return false;
                }
                r.state = JobState::Queued;
                r.stage = "queued".into();
                true
            })
            .await;
        let _ = msg.ack_with(AckKind::Nak(delay)).await;
    };
    match outcome {
        Outcome::Done(bytes) => {
            let Ok(h) = backend.handles() else {
                return hand_back(Some(Duration::from_secs(1))).await;
            };
            if backend.write_once(&h.results, id, &bytes, "store a result").await.is_err() {
                return hand_back(Some(Duration::from_secs(1))).await;
            }
            let n = bytes.len() as u64;
            let pairs = spec.n_pairs();
            let written = records
                .modify(id, |r| {
                    if r.state.is_terminal() {
                        return false;
                    }
                    r.state = JobState::Done;
                    r.stage = "done".into();
                    r.finished_at = Some(now());
                    r.result_bytes = Some(n);
                    if !matches!(spec, JobSpec::Match { batch: true, .. }) {
                        r.pairs_done = pairs;
                    }
                    true
                })
                .await;
            if written.is_err() {
                return hand_back(Some(Duration::from_secs(1))).await;
            }
            state.jobs.done.fetch_add(1, Ordering::Relaxed);
            tracing::info!(target: "cfm::jobs", job = %id, bytes = n, "job done");
            let _ = msg.double_ack().await;
        }
        Outcome::Failed(p) => {
            tracing::info!(target: "cfm::jobs", job = %id, status = p.status, detail = %p.detail, "job failed");
            let written = records
                .modify(id, |r| {
                    if r.state.is_terminal() {
                        return false;
                    }
                    r.state = JobState::Failed;
                    r.stage = "failed".into();
                    r.finished_at = Some(now());
                    r.error = Some(p.clone());
                    true
                })
                .await;
            if written.is_err() {
                return hand_back(Some(Duration::from_secs(1))).await;
            }
            state.jobs.failed.fetch_add(1, Ordering::Relaxed);
            let _ = msg.ack_with(AckKind::Term).await;
        }
        Outcome::Cancelled => {
            tracing::info!(target: "cfm::jobs", job = %id, "job cancelled");
            let _ = records
                .modify(id, |r| {
                    if r.state == JobState::Cancelled && r.finished_at.is_none() {
                        r.finished_at = Some(now());
                        return true;
                    }
                    false
                })
                .await;
            let _ = msg.ack().await;
        }
        Outcome::Retry(why) => {
            tracing::info!(target: "cfm::jobs", job = %id, reason = %why, "job handed back");
            hand_back(Some(Duration::from_secs(2))).await
        }
        Outcome::Stopping => {
            tracing::info!(target: "cfm::jobs", job = %id, "stopping: job handed back");
            hand_back(None).await
        }
    }
}

/// Sets the stage of the record of `id` (best effort).
async fn stage(backend: &Backend, id: &str, stage: String, pairs: Option<(usize, usize)>) {
    let _ = Records(backend)
        .modify(id, |r| {
            if r.state != JobState::Running {
                return false;
            }
            r.stage = stage.clone();
            if let Some((done, failed)) = pairs {
                r.pairs_done = done;
                r.pairs_failed = failed;
            }
            true
        })
        .await;
}

/// One sub-result of a batch.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub(crate) struct PairResult {
    /// Source mesh id.
    pub source: String,
    /// Target mesh id.
    pub target: String,
    /// The pair's own job id (its result is `GET /results/{id}`).
    pub id: String,
    /// Where the pair's result is, when it succeeded.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub result_url: Option<String>,
    /// Why the pair failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<Problem>,
}

/// The result of a batch job.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub(crate) struct BatchResult {
    /// One entry per pair, in the order of the request.
    pub pairs: Vec<PairResult>,
    /// Pairs that succeeded.
    pub done: usize,
    /// Pairs that failed.
    pub failed: usize,
}

/// Runs a job: the result bytes, or why not.
async fn run(state: &AppState, backend: &Backend, spec: &JobSpec, id: &str) -> Outcome {
    match spec {
        JobSpec::Spectrum { mesh, k, eigenvectors } => {
            stage(backend, id, "eigenbasis".into(), None).await;
            let req = SpectrumRequest { mesh: mesh.clone(), k: *k, eigenvectors: *eigenvectors };
            match spectrum_of(state, &req, Instant::now()).await {
                Ok(r) => Outcome::Done(serde_json::to_vec(&r).unwrap_or_default()),
                Err(p) if transient(&p) => Outcome::Retry(p.detail),
                Err(p) => Outcome::Failed(p),
            }
        }
        JobSpec::Match { pairs, batch: false, options } => {
            stage(backend, id, "matching".into(), None).await;
            let [s, t] = &pairs[0];
            match run_pair(state, s, t, options).await {
                Ok(bytes) => Outcome::Done(bytes),
                Err(p) if transient(&p) => Outcome::Retry(p.detail),
                Err(p) => Outcome::Failed(p),
            }
        }
        JobSpec::Match { pairs, batch: true, options } => {
            let Ok(h) = backend.handles() else {
                return Outcome::Retry("the shared store is away".into());
            };
            let mut out = Vec::with_capacity(pairs.len());
            let (mut done, mut failed) = (0, 0);
            for (i, [s, t]) in pairs.iter().enumerate() {
                let pid = spec.pair(i).map(|p| p.id(state)).unwrap_or_default();
                stage(backend, id, format!("pair {}/{}", i + 1, pairs.len()), Some((done, failed)))
                    .await;
                // A pair finished by an earlier attempt (or by its own single job) is kept.
                let known = match backend.has_object(&h.results, &pid, "read a result").await {
                    Ok(k) => k,
                    Err(e) => return Outcome::Retry(e.0),
                };
                let error = if known {
                    None
                } else {
                    match run_pair(state, s, t, options).await {
                        Ok(bytes) => {
                            if let Err(e) =
                                backend.write_once(&h.results, &pid, &bytes, "store a result").await
                            {
                                return Outcome::Retry(e.0);
                            }
                            None
                        }
                        Err(p) if transient(&p) => return Outcome::Retry(p.detail),
                        Err(p) => Some(p),
                    }
                };
                if error.is_some() {
                    failed += 1;
                } else {
                    done += 1;
                }
                out.push(PairResult {
                    source: s.clone(),
                    target: t.clone(),
                    result_url: error.is_none().then(|| format!("/results/{pid}")),
                    id: pid,
                    error,
                });
            }
            stage(backend, id, "writing the result".into(), Some((done, failed))).await;
            let r = BatchResult { pairs: out, done, failed };
            Outcome::Done(serde_json::to_vec(&r).unwrap_or_default())
        }
    }
}

/// `/match` of two stored meshes, as JSON bytes.
async fn run_pair(
    state: &AppState,
    source: &str,
    target: &str,
    options: &MatchOptionsSpec,
) -> Result<Vec<u8>, Problem> {
    let t = Instant::now();
    let s = stored(state, "source", source).await?;
    let g = stored(state, "target", target).await?;
    let input = MatchInput {
        labels: (s.info.id.clone(), g.info.id.clone()),
        source: s,
        target: g,
        options: options.clone(),
        read_seconds: t.elapsed().as_secs_f64(),
    };
    let (report, _) = match_pair(state, input, t).await?;
    Ok(serde_json::to_vec(&report).unwrap_or_default())
}

/// Every 2 s: the jobs waiting, those delivered and unacknowledged, and the age of the oldest.
async fn poll_depth(state: Arc<AppState>, backend: Arc<Backend>) {
    loop {
        tokio::time::sleep(Duration::from_secs(2)).await;
        let Ok(h) = backend.handles() else { continue };
        if let Ok(info) = h.consumer.get_info().await {
            state.jobs.queued.store(info.num_pending, Ordering::Relaxed);
            state.jobs.unacked.store(info.num_ack_pending as u64, Ordering::Relaxed);
        }
        if let Ok(info) = h.work.get_info().await {
            let age = if info.state.messages == 0 {
                0
            } else {
                let first = info.state.first_timestamp.unix_timestamp_nanos() as f64 / 1e9;
                ((now() - first).max(0.0) * 1e3) as u64
            };
            state.jobs.oldest_ms.store(age, Ordering::Relaxed);
        }
        if state.phase() == Phase::Aborting {
            return;
        }
    }
}

/// Drops from memory the meshes that another replica deleted.
async fn listen_for_deletions(state: Arc<AppState>, backend: Arc<Backend>) {
    let subject = format!("{}.meshes.deleted", backend.config.prefix);
    let mut sub = loop {
        match backend.subscribe(subject.clone()).await {
            Ok(s) => break s,
            Err(_) => tokio::time::sleep(Duration::from_secs(1)).await,
        }
    };
    while let Some(m) = sub.next().await {
        let Ok(id) = std::str::from_utf8(&m.payload).unwrap_or("").parse::<crate::mesh::MeshId>()
        else {
            continue;
        };
        state.meshes.remove(&id, super::Remover::Admin);
    }
}
