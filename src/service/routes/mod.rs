//! The endpoints, grouped by resource; each module owns its request and response bodies.
//!
//! * [`meshes`]: `POST /meshes`, `GET`/`DELETE /meshes/{id}`.
//! * [`spectrum`]: `POST /spectrum`.
//! * [`fmap`]: `POST /fmap`, `POST /cfm`, `POST /pointmap`.
//! * [`matching`]: `POST /match`.
//! * [`health`]: `/healthz`, `/readyz`, `/metrics`, `/openapi.json`, `/openapi.yaml`.
//!
//! A handler parses and validates its request, calls the library on the compute pool and
//! serialises the answer; errors become problems by `?` ([`super::problem`]). This module has
//! the steps they share, and the problem answers they document alike ([`BusyProblems`],
//! [`JsonProblems`], [`ParamProblems`]).

pub(crate) mod fmap;
pub(crate) mod health;
pub(crate) mod matching;
pub(crate) mod meshes;
pub(crate) mod spectrum;

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Instant;

use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{FromRequest, Request, State};
use axum::http::{HeaderMap, StatusCode, header};
use serde::de::DeserializeOwned;
use utoipa::openapi::{ContentBuilder, Ref, RefOr, Response, ResponseBuilder};
use utoipa::{IntoResponses, ToSchema};

use super::AppState;
use super::cache::CacheStatus;
use super::pool::Cancel;
use super::problem::Problem;
use super::store::StoredMesh;
use crate::mesh::MeshId;
use crate::pipeline;
use crate::spectral::{self, SpectralBasis};

pub(crate) type Shared = State<Arc<AppState>>;

/// Removes Rust type names from serde's messages ("expected struct FmapRequest" becomes
/// "expected an object"): problem details never show code internals.
fn plain_serde_message(msg: &str) -> String {
    let mut out = String::with_capacity(msg.len());
    let mut rest = msg;
    while let Some(i) = rest.find("expected ") {
        let (head, tail) = rest.split_at(i + "expected ".len());
        out.push_str(head);
        let mut replaced = false;
        for (prefix, plain) in [
            ("struct variant ", "an object"),
            ("tuple struct ", "an array"),
            ("unit struct ", "null"),
            ("struct ", "an object"),
            ("enum ", "one of the documented values"),
        ] {
            if let Some(after) = tail.strip_prefix(prefix) {
                let end = after
                    .find(|c: char| !(c.is_alphanumeric() || c == '_' || c == ':'))
                    .unwrap_or(after.len());
                out.push_str(plain);
                rest = &after[end..];
                replaced = true;
                break;
            }
        }
        if !replaced {
            rest = tail;
        }
    }
    out.push_str(rest);
    out
}

/// A JSON deserialisation failure as a problem: 422 naming the field (prefixed by `prefix`)
/// for well-formed JSON of the wrong shape, 400 for malformed JSON.
pub(crate) fn json_problem(
    e: serde_path_to_error::Error<serde_json::Error>,
    prefix: &str,
) -> Problem {
    let path = e.path().to_string();
    let inner = e.into_inner();
    let msg = plain_serde_message(&inner.to_string());
    match inner.classify() {
        serde_json::error::Category::Data => {
            let field = if path == "." { field_from_message(&msg) } else { path };
            Problem::invalid(format!("{prefix}{field}"), format!("invalid request body: {msg}"))
        }
        _ => Problem::bad_request(format!("malformed JSON: {msg}")),
    }
}

/// Parses a JSON body: 415 unless the Content-Type is JSON, 413 past the body limit, 400 for
/// malformed JSON, 422 (naming the field) for well-formed JSON of the wrong shape.
fn parse_json<T: DeserializeOwned>(
    headers: &HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<T, Problem> {
    let ct = headers.get(header::CONTENT_TYPE).and_then(|v| v.to_str().ok()).unwrap_or("");
    let essence = ct.split(';').next().unwrap_or("").trim().to_ascii_lowercase();
    if !(essence == "application/json" || essence.ends_with("+json")) {
        return Err(Problem::unsupported(format!(
            "expected Content-Type application/json, got '{}'",
            ct.chars().take(100).collect::<String>()
        )));
    }
    let body = body.map_err(bytes_rejection)?;
    let de = &mut serde_json::Deserializer::from_slice(&body);
    serde_path_to_error::deserialize(de).map_err(|e| json_problem(e, ""))
}

/// A JSON request body, parsed by [`parse_json`] (its problems are the extractor's
/// rejection), and the instant it was read at, from which an answer's `seconds` count.
pub(crate) struct JsonRequest<T>(pub Instant, pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequest<S> for JsonRequest<T> {
    type Rejection = Problem;

    /// Reads the body, then parses it by the request's headers.
    async fn from_request(req: Request, state: &S) -> Result<Self, Problem> {
        let headers = req.headers().clone();
        let body = Bytes::from_request(req, state).await;
        let started = Instant::now();
        Ok(JsonRequest(started, parse_json(&headers, body)?))
    }
}

/// For errors at the top level ("missing field `k`"), the name between backticks.
fn field_from_message(msg: &str) -> String {
    let mut it = msg.split('`');
    match (it.next(), it.next()) {
        (Some(_), Some(name)) if !name.is_empty() => name.to_owned(),
        _ => "body".to_owned(),
    }
}

/// A body that could not be read: 413 past the limit, else 400.
pub(crate) fn bytes_rejection(r: BytesRejection) -> Problem {
    if r.status() == StatusCode::PAYLOAD_TOO_LARGE {
        Problem::too_large(r.body_text())
    } else {
        Problem::bad_request(r.body_text())
    }
}

/// Runs `f` on the pool with a cancel flag that is set when this future is dropped (deadline
/// or disconnect). A full queue is a 503, a cancelled job a 504.
pub(crate) async fn compute<T, F>(state: &AppState, f: F) -> Result<T, Problem>
where
    T: Send + 'static,
    F: FnOnce(&Cancel) -> T + Send + 'static,
{
    let cancel = Cancel::new();
    let _guard = cancel.guard();
    Ok(state.pool.run(cancel.clone(), f).await?)
}

/// A mesh id from the request: 404 (naming `field`) unless it is 64 hex digits.
pub(crate) fn parse_id(field: &str, id: &str) -> Result<MeshId, Problem> {
    id.parse::<MeshId>().map_err(|_| {
        Problem::not_found(format!(
            "{field}: '{}' is not a mesh id (64 hex digits)",
            id.chars().take(80).collect::<String>()
        ))
        .with_field(field)
    })
}

/// The stored mesh named by `field`: 404 when unknown or evicted.
pub(crate) fn stored(state: &AppState, field: &str, id: &str) -> Result<Arc<StoredMesh>, Problem> {
    let mid = parse_id(field, id)?;
    state.meshes.get(&mid).ok_or_else(|| {
        Problem::not_found(format!("{field}: no mesh with id {mid} (unknown or evicted)"))
            .with_field(field)
    })
}

/// 422 on `field` unless `1 ≤ k ≤` the configured and the mesh's largest basis size.
pub(crate) fn check_k(state: &AppState, field: &str, k: usize, n: usize) -> Result<(), Problem> {
    let max = state.config.max_k.min(spectral::max_k(n));
    if k == 0 || k > max {
        return Err(Problem::invalid(
            field,
            format!("{field} = {k} is out of range: it must be between 1 and {max} here"),
        ));
    }
    Ok(())
}

/// The cached or computed pipeline basis ([`pipeline::basis`], keyed by
/// [`pipeline::basis_key`]) of `m` with at least `k` pairs.
pub(crate) async fn basis_of(
    state: &AppState,
    m: &StoredMesh,
    k: usize,
    which: &'static str,
) -> Result<(Arc<SpectralBasis>, CacheStatus), Problem> {
    state.bases.get(&state.pool, m.mesh.clone(), pipeline::basis_key(m.id), k, which).await
}

/// The bases of a source and a target, fetched concurrently.
pub(crate) async fn pair_bases(
    state: &AppState,
    sx: &StoredMesh,
    sy: &StoredMesh,
    kx: usize,
    ky: usize,
) -> Result<((Arc<SpectralBasis>, CacheStatus), (Arc<SpectralBasis>, CacheStatus)), Problem> {
    tokio::try_join!(basis_of(state, sx, kx, "source"), basis_of(state, sy, ky, "target"))
}

/// The documented answers of `problems` (status, description): each an RFC 9457 body
/// ([`Problem`]) of type `application/problem+json`.
fn problem_responses(problems: &[(u16, &str)]) -> BTreeMap<String, RefOr<Response>> {
    let content =
        ContentBuilder::new().schema(Some(Ref::from_schema_name(Problem::name()))).build();
    problems
        .iter()
        .map(|&(status, description)| {
            let response = ResponseBuilder::new()
                .description(description)
                .content("application/problem+json", content.clone())
                .build();
            (status.to_string(), response.into())
        })
        .collect()
}

/// The problems of a request that the pool computes on: 413, 503 and 504.
const BUSY: [(u16, &str); 3] = [
    (413, "Body larger than the limit"),
    (503, "Overloaded"),
    (504, "Deadline exceeded: the request was cancelled"),
];

/// The problems of a JSON request naming stored meshes, besides [`BUSY`]: 400, 404 and 415.
const JSON: [(u16, &str); 3] =
    [(400, "Malformed JSON"), (404, "Unknown mesh id"), (415, "Not JSON")];

/// The documented problems of an endpoint that computes on the pool ([`BUSY`]); an endpoint
/// lists its other problems itself.
pub(crate) struct BusyProblems;

impl IntoResponses for BusyProblems {
    /// 413, 503 and 504.
    fn responses() -> BTreeMap<String, RefOr<Response>> {
        problem_responses(&BUSY)
    }
}

/// The documented problems of a JSON request on stored meshes ([`JSON`] and [`BUSY`]) but its
/// 422.
pub(crate) struct JsonProblems;

impl IntoResponses for JsonProblems {
    /// 400, 404, 413, 415, 503 and 504.
    fn responses() -> BTreeMap<String, RefOr<Response>> {
        problem_responses(&[JSON.as_slice(), &BUSY].concat())
    }
}

/// [`JsonProblems`] with a 422 that names the invalid parameter.
pub(crate) struct ParamProblems;

impl IntoResponses for ParamProblems {
    /// 400, 404, 413, 415, 422, 503 and 504.
    fn responses() -> BTreeMap<String, RefOr<Response>> {
        let invalid = [(422, "Invalid parameter (names it)")];
        problem_responses(&[JSON.as_slice(), &invalid, &BUSY].concat())
    }
}

#[cfg(test)]
mod tests {
    use super::plain_serde_message;

    #[test]
    fn serde_messages_lose_type_names() {
        assert_eq!(
            plain_serde_message("invalid type: integer `5`, expected struct MatchOptionsSpec"),
            "invalid type: integer `5`, expected an object"
        );
        assert_eq!(
            plain_serde_message("invalid type: map, expected enum FmapMethod at line 1"),
            "invalid type: map, expected one of the documented values at line 1"
        );
        assert_eq!(
            plain_serde_message("unknown variant `magic`, expected `fm` or `least_squares`"),
            "unknown variant `magic`, expected `fm` or `least_squares`"
        );
    }
}
