//! `POST /jobs`, `GET`/`DELETE /jobs/{id}`, `GET /results/{id}`: asynchronous jobs on the NATS
//! backend ([`crate::service::jobs`]). Without `--nats` these routes answer 501.

use axum::Json;
use axum::body::Body;
use axum::extract::{Path, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::matching::{MatchOptionsSpec, resolved};
use super::{BusyProblems, JsonRequest, Shared, parse_id, stored};
use crate::service::AppState;
use crate::service::jobs::{JobRecord, JobSpec, JobState, Records, now, publish};
use crate::service::nats::{Backend, BackendError};
use crate::service::problem::Problem;

/// Pairs of one batch at most: the job's message and its record each hold the list of pairs
/// (about 140 bytes a pair), within NATS's default payload limit of 1 MiB.
pub(crate) const MAX_PAIRS: usize = 4000;

/// The kind of a job.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub(crate) enum JobKind {
    /// `/match` on one pair, or a batch of pairs.
    Match,
    /// `/spectrum` of one mesh.
    Spectrum,
}

/// `POST /jobs`. A `match` job names `source` and `target` (one pair), `source` and `targets`
/// (one template against many meshes: a batch), or `meshes` (every pair `[meshes[i],
/// meshes[j]]`, i < j: a batch); `options` are those of `/match`. A `spectrum` job names
/// `mesh`, `k` and `eigenvectors` as `/spectrum` does.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct JobRequest {
    /// What to compute.
    pub kind: JobKind,
    /// match: id of the source mesh.
    #[schema(pattern = "^[0-9a-fA-F]{64}$")]
    pub source: Option<String>,
    /// match: id of the target mesh (one pair).
    #[schema(pattern = "^[0-9a-fA-F]{64}$")]
    pub target: Option<String>,
    /// match: ids of the target meshes of a batch against `source` (at most 4000).
    #[schema(schema_with = target_ids)]
    pub targets: Option<Vec<String>>,
    /// match: ids of meshes whose every pair is matched (a batch; at most 89 meshes, 3916
    /// pairs).
    #[schema(schema_with = mesh_ids)]
    pub meshes: Option<Vec<String>>,
    /// match: the options of `/match`.
    pub options: Option<MatchOptionsSpec>,
    /// spectrum: id of the mesh.
    #[schema(pattern = "^[0-9a-fA-F]{64}$")]
    pub mesh: Option<String>,
    /// spectrum: number of eigenpairs (default 100).
    #[schema(minimum = 1, maximum = 1000)]
    pub k: Option<usize>,
    /// spectrum: also return the eigenvectors (default false).
    pub eigenvectors: Option<bool>,
}

/// An array of `min..=max` mesh ids.
fn ids(min: usize, max: usize) -> utoipa::openapi::schema::Array {
    use utoipa::openapi::schema::{ArrayBuilder, ObjectBuilder, Type};
    let id = ObjectBuilder::new().schema_type(Type::String).pattern(Some("^[0-9a-fA-F]{64}$"));
    ArrayBuilder::new().items(id).min_items(Some(min)).max_items(Some(max)).build()
}

fn target_ids() -> utoipa::openapi::schema::Array {
    ids(1, MAX_PAIRS)
}

/// At most 89 meshes (3916 pairs, below [`MAX_PAIRS`]).
fn mesh_ids() -> utoipa::openapi::schema::Array {
    ids(2, 89)
}

/// Progress of a batch.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub(crate) struct JobPairs {
    /// Pairs in the job.
    pub total: usize,
    /// Pairs finished with a result.
    pub done: usize,
    /// Pairs finished with an error.
    pub failed: usize,
}

/// Seconds a job has spent so far.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub(crate) struct JobSeconds {
    /// From submission to the start of its latest attempt (or to now).
    pub queued: f64,
    /// Of its latest attempt, to its end (or to now).
    pub running: f64,
}

/// A job, as `GET /jobs/{id}` and `POST /jobs` answer.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub(crate) struct JobView {
    /// The job id (64 hex digits, derived from what it computes).
    pub id: String,
    /// What it computes.
    pub kind: JobKind,
    /// Where it is.
    pub state: JobState,
    /// What it is doing (`queued`, `matching`, `pair 3/10`, `done`, ...).
    pub stage: String,
    /// Deliveries to a worker so far (above 1: it was taken over or handed back).
    pub attempts: u32,
    /// The replica that ran its latest attempt.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replica: Option<String>,
    /// Submission time, seconds since the Unix epoch.
    pub submitted_at: f64,
    /// Start of the latest attempt.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub started_at: Option<f64>,
    /// End of the job.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub finished_at: Option<f64>,
    /// Timings.
    pub seconds: JobSeconds,
    /// Progress of a batch.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pairs: Option<JobPairs>,
    /// Why it failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<Problem>,
    /// When done: where the result is (`GET`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub result_url: Option<String>,
    /// When done and small enough (the server's `--job-inline-bytes`): the result itself, the
    /// object `/match` (or `/spectrum`) answers, or for a batch one entry per pair.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub result: Option<serde_json::Value>,
}

fn view(r: &JobRecord) -> JobView {
    let t = now();
    let started = r.started_at.unwrap_or(t).max(r.submitted_at);
    let end = r.finished_at.unwrap_or(t);
    let queued = if r.state == JobState::Queued { t } else { started } - r.submitted_at;
    let running = if r.started_at.is_some() && r.state != JobState::Queued {
        (end - started).max(0.0)
    } else {
        0.0
    };
    let batch = matches!(r.spec, JobSpec::Match { batch: true, .. });
    let total = match &r.spec {
        JobSpec::Match { pairs, .. } => pairs.len(),
        JobSpec::Spectrum { .. } => 1,
    };
    JobView {
        id: r.id.clone(),
        kind: match r.spec {
            JobSpec::Match { .. } => JobKind::Match,
            JobSpec::Spectrum { .. } => JobKind::Spectrum,
        },
        state: r.state,
        stage: r.stage.clone(),
        attempts: r.attempts,
        replica: r.replica.clone(),
        submitted_at: r.submitted_at,
        started_at: r.started_at,
        finished_at: r.finished_at,
        seconds: JobSeconds { queued: queued.max(0.0), running },
        pairs: batch.then_some(JobPairs { total, done: r.pairs_done, failed: r.pairs_failed }),
        error: r.error.clone(),
        result_url: (r.state == JobState::Done).then(|| format!("/results/{}", r.id)),
        result: None,
    }
}

fn backend(state: &AppState) -> Result<&Backend, Problem> {
    state.backend.as_deref().ok_or_else(|| {
        Problem::not_configured(
            "jobs need the shared backend: this server was started without --nats",
        )
    })
}

fn unavailable(state: &AppState) -> impl Fn(BackendError) -> Problem + '_ {
    move |e| Problem::backend_unavailable(e.0, Some(state.retry_after()))
}

/// A job id from the path: 404 unless it is 64 hex digits.
fn job_id(id: &str) -> Result<String, Problem> {
    parse_id("id", id)
        .map(|m| m.to_hex())
        .map_err(|_| Problem::not_found("id: not a job id (64 hex digits)").with_field("id"))
}

/// Checks `req` and resolves it into the job's spec; the meshes it names must be stored.
async fn spec_of(state: &AppState, req: JobRequest) -> Result<JobSpec, Problem> {
    let only = |allowed: &[&str]| -> Result<(), Problem> {
        let given = [
            ("source", req.source.is_some()),
            ("target", req.target.is_some()),
            ("targets", req.targets.is_some()),
            ("meshes", req.meshes.is_some()),
            ("options", req.options.is_some()),
            ("mesh", req.mesh.is_some()),
            ("k", req.k.is_some()),
            ("eigenvectors", req.eigenvectors.is_some()),
        ];
        match given.iter().find(|(name, set)| *set && !allowed.contains(name)) {
            Some((name, _)) => Err(Problem::invalid(
                *name,
                format!(
                    "{name}: not a field of a {} job",
                    match req.kind {
                        JobKind::Match => "match",
                        JobKind::Spectrum => "spectrum",
                    }
                ),
            )),
            None => Ok(()),
        }
    };
    match req.kind {
        JobKind::Spectrum => {
            only(&["mesh", "k", "eigenvectors"])?;
            let Some(mesh) = &req.mesh else {
                return Err(Problem::invalid("mesh", "mesh: a spectrum job needs a mesh id"));
            };
            let m = stored(state, "mesh", mesh).await?;
            let k = req.k.unwrap_or(100);
            super::check_k(state, "k", k, m.mesh.n_vertices())?;
            Ok(JobSpec::Spectrum {
                mesh: m.info.id.clone(),
                k,
                eigenvectors: req.eigenvectors.unwrap_or(false),
            })
        }
        JobKind::Match => {
            only(&["source", "target", "targets", "meshes", "options"])?;
            let options = resolved(&req.options.clone().unwrap_or_default());
            let (pairs, batch) = match (&req.source, &req.target, &req.targets, &req.meshes) {
                (Some(s), Some(t), None, None) => (vec![[s.clone(), t.clone()]], false),
                (Some(s), None, Some(ts), None) => {
                    (ts.iter().map(|t| [s.clone(), t.clone()]).collect(), true)
                }
                (None, None, None, Some(ms)) => {
                    let mut pairs = Vec::new();
                    for i in 0..ms.len() {
                        for j in i + 1..ms.len() {
                            pairs.push([ms[i].clone(), ms[j].clone()]);
                        }
                    }
                    (pairs, true)
                }
                _ => {
                    return Err(Problem::invalid(
                        "source",
                        "a match job names source and target, source and targets, or meshes",
                    ));
                }
            };
            if pairs.len() > MAX_PAIRS {
                return Err(Problem::invalid(
                    "meshes",
                    format!("{} pairs; a batch has at most {MAX_PAIRS}", pairs.len()),
                ));
            }
            let pairs = if !batch {
                // One pair: both meshes are loaded and every option is checked now, as
                // `/match` would.
                let s = stored(state, "source", &pairs[0][0]).await?;
                let t = stored(state, "target", &pairs[0][1]).await?;
                super::matching::check_spec(state, &options, &s, &t)?;
                vec![[s.info.id.clone(), t.info.id.clone()]]
            } else {
                lowercase_and_check(state, pairs, &req).await?
            };
            if batch && !options.landmarks.is_empty() {
                return Err(Problem::invalid(
                    "options.landmarks",
                    "options.landmarks: landmarks name vertices of one pair; a batch cannot have them",
                ));
            }
            Ok(JobSpec::Match { pairs, batch, options })
        }
    }
}

/// The pairs of a batch with lowercase ids, each mesh known to the store (404 naming the first
/// unknown); the meshes are not loaded.
async fn lowercase_and_check(
    state: &AppState,
    pairs: Vec<[String; 2]>,
    req: &JobRequest,
) -> Result<Vec<[String; 2]>, Problem> {
    let b = backend(state)?;
    let mut known = std::collections::HashSet::new();
    let field = |id: &str| -> String {
        let pos = |v: &Option<Vec<String>>| v.as_ref().and_then(|v| v.iter().position(|x| x == id));
        if let Some(i) = pos(&req.targets) {
            format!("targets[{i}]")
        } else if let Some(i) = pos(&req.meshes) {
            format!("meshes[{i}]")
        } else if req.source.as_deref() == Some(id) {
            "source".into()
        } else {
            "target".into()
        }
    };
    let mut out = Vec::with_capacity(pairs.len());
    for pair in pairs {
        let mut lower = [String::new(), String::new()];
        for (slot, id) in lower.iter_mut().zip(&pair) {
            let f = field(id);
            let mid = parse_id(&f, id)?;
            if known.insert(mid) {
                let here = state.meshes.contains(&mid);
                if !here && !b.has_mesh(&mid).await.map_err(unavailable(state))? {
                    return Err(Problem::not_found(format!(
                        "{f}: no mesh with id {mid} (unknown or deleted)"
                    ))
                    .with_field(f));
                }
            }
            *slot = mid.to_hex();
        }
        out.push(lower);
    }
    Ok(out)
}

/// Answers `rec` with `status` and `Location: /jobs/{id}`.
fn answer(status: StatusCode, rec: &JobRecord) -> Response {
    let mut resp = (status, Json(view(rec))).into_response();
    if let Ok(v) = HeaderValue::from_str(&format!("/jobs/{}", rec.id)) {
        resp.headers_mut().insert(header::LOCATION, v);
    }
    resp
}

/// Submits a job. The id is derived from what the job computes: the same request again names
/// the same job (202 with its current state; a job that failed or was cancelled is queued
/// again, one that is done keeps its result).
#[utoipa::path(
    post,
    path = "/jobs",
    tag = "jobs",
    request_body = JobRequest,
    responses(
        (status = 202, description = "Accepted (queued, or the same job already known); poll `Location`", body = JobView,
            headers(("location" = String, description = "/jobs/{id}"))),
        (status = 400, description = "Malformed JSON", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "A mesh id that is not stored (names the field)", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Not JSON", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid parameter (names it)", body = Problem, content_type = "application/problem+json"),
        (status = 501, description = "The server runs without the shared backend (`--nats`)", body = Problem, content_type = "application/problem+json"),
        BusyProblems,
    )
)]
pub(crate) async fn submit(
    State(state): Shared,
    JsonRequest(_, req): JsonRequest<JobRequest>,
) -> Result<Response, Problem> {
    let b = backend(&state)?;
    let spec = spec_of(&state, req).await?;
    let id = spec.id(&state);
    let records = Records(b);
    let fresh = JobRecord::new(id.clone(), spec.clone());
    let e = unavailable(&state);
    if records.create(&fresh).await.map_err(&e)? {
        if let Err(err) = publish(b, &spec, &id, 0).await {
            // Not accepted: the record goes, so that the next submission starts afresh.
            let _ = records
                .modify(&id, |r| {
                    r.state = JobState::Failed;
                    r.stage = "not queued".into();
                    r.error = Some(Problem::backend_unavailable(err.0.clone(), None));
                    true
                })
                .await;
            return Err(e(err));
        }
        return Ok(answer(StatusCode::ACCEPTED, &fresh));
    }
    // Known: queue it again if it ended without a result, or publish again a queued one
    // whose message may be lost (the stream drops a duplicate within its window).
    let mut requeue = false;
    let rec = records
        .modify(&id, |r| {
            requeue = false;
            match r.state {
                JobState::Failed | JobState::Cancelled => {
                    let keep = r.generation + 1;
                    *r = JobRecord::new(id.clone(), spec.clone());
                    r.generation = keep;
                    requeue = true;
                    true
                }
                JobState::Queued => {
                    requeue = true;
                    false
                }
                JobState::Running | JobState::Done => false,
            }
        })
        .await
        .map_err(&e)?
        .ok_or_else(|| Problem::backend_unavailable("the job record vanished; retry", Some(1)))?;
    if requeue {
        publish(b, &spec, &id, rec.generation).await.map_err(&e)?;
    }
    Ok(answer(StatusCode::ACCEPTED, &rec))
}

/// A job's state, timings and, when done, its result (inline when small, else `result_url`).
#[utoipa::path(
    get,
    path = "/jobs/{id}",
    tag = "jobs",
    params(("id" = String, Path, description = "Job id (64 hex digits)")),
    responses(
        (status = 200, description = "The job", body = JobView),
        (status = 404, description = "Unknown job", body = Problem, content_type = "application/problem+json"),
        (status = 501, description = "The server runs without the shared backend (`--nats`)", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(crate) async fn status(
    State(state): Shared,
    Path(id): Path<String>,
) -> Result<Json<JobView>, Problem> {
    let b = backend(&state)?;
    let id = job_id(&id)?;
    let e = unavailable(&state);
    let Some((rec, _)) = Records(b).get(&id).await.map_err(&e)? else {
        return Err(Problem::not_found(format!("id: no job {id}")).with_field("id"));
    };
    let mut v = view(&rec);
    if rec.state == JobState::Done
        && rec.result_bytes.is_some_and(|n| n <= b.config.inline_bytes as u64)
    {
        let h = b.handles().map_err(&e)?;
        if let Some(bytes) = b.read_object(&h.results, &id, "read a result").await.map_err(&e)? {
            v.result = serde_json::from_slice(&bytes).ok();
        }
    }
    Ok(Json(v))
}

/// Cancels a queued or running job (a running one stops at its next cancellation check).
#[utoipa::path(
    delete,
    path = "/jobs/{id}",
    tag = "jobs",
    params(("id" = String, Path, description = "Job id (64 hex digits)")),
    responses(
        (status = 200, description = "Cancelled (or cancelled before)", body = JobView),
        (status = 404, description = "Unknown job", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "The job has ended (done or failed)", body = Problem, content_type = "application/problem+json"),
        (status = 501, description = "The server runs without the shared backend (`--nats`)", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(crate) async fn cancel(
    State(state): Shared,
    Path(id): Path<String>,
) -> Result<Json<JobView>, Problem> {
    let b = backend(&state)?;
    let id = job_id(&id)?;
    let rec = Records(b)
        .modify(&id, |r| {
            if r.state.is_terminal() {
                return false;
            }
            r.state = JobState::Cancelled;
            r.stage = "cancelled".into();
            if r.started_at.is_none() {
                r.finished_at = Some(now());
            }
            true
        })
        .await
        .map_err(unavailable(&state))?
        .ok_or_else(|| Problem::not_found(format!("id: no job {id}")).with_field("id"))?;
    match rec.state {
        JobState::Cancelled => Ok(Json(view(&rec))),
        s => Err(Problem::conflict(format!(
            "the job has ended ({}); it cannot be cancelled",
            if s == JobState::Done { "done" } else { "failed" }
        ))),
    }
}

/// A result by id: of a job, or of one pair of a batch (the pair's own job id).
#[utoipa::path(
    get,
    path = "/results/{id}",
    tag = "jobs",
    params(("id" = String, Path, description = "Job id (64 hex digits)")),
    responses(
        (status = 200, description = "The result: the object `/match` or `/spectrum` answers, or for a batch one entry per pair", body = Object),
        (status = 404, description = "No result under this id (yet)", body = Problem, content_type = "application/problem+json"),
        (status = 501, description = "The server runs without the shared backend (`--nats`)", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(crate) async fn result(
    State(state): Shared,
    Path(id): Path<String>,
) -> Result<Response, Problem> {
    let b = backend(&state)?;
    let id = job_id(&id)?;
    let e = unavailable(&state);
    let h = b.handles().map_err(&e)?;
    let bytes = b
        .read_object(&h.results, &id, "read a result")
        .await
        .map_err(&e)?
        .ok_or_else(|| Problem::not_found(format!("id: no result {id}")).with_field("id"))?;
    Ok(([(header::CONTENT_TYPE, "application/json")], Body::from(bytes)).into_response())
}
