//! The endpoints, grouped by resource; each module owns its request and response bodies.
//!
//! * [`meshes`]: `POST /meshes`, `GET`/`DELETE /meshes/{id}`, `GET /meshes/{id}/geometry`.
//! * [`spectrum`]: `POST /spectrum`.
//! * [`fmap`]: `POST /fmap`, `POST /cfm`, `POST /pointmap`.
//! * [`matching`]: `POST /match`.
//! * [`evaluate`]: `POST /evaluate`.
//! * [`viewer`]: `GET /` and the viewer's scripts.
//! * [`health`]: `/healthz`, `/readyz`, `/metrics`, `/openapi.json`, `/openapi.yaml`.
//!
//! A handler parses and validates its request, calls the library on the compute pool and
//! serialises the answer; errors become problems by `?` ([`super::problem`]). This module has
//! the steps they share, and the problem answers they document alike ([`BusyProblems`],
//! [`JsonProblems`], [`ParamProblems`]).

pub(crate) mod evaluate;
pub(crate) mod fmap;
pub(crate) mod health;
pub(crate) mod jobs;
pub(crate) mod matching;
pub(crate) mod meshes;
pub(crate) mod spectrum;
pub(crate) mod strict;
pub(crate) mod viewer;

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

/// What serde calls a type after "expected ", in the request's words.
const EXPECTED_PLAIN: [(&str, &str); 24] = [
    ("usize", "a non-negative integer"),
    ("u8", "a non-negative integer"),
    ("u16", "a non-negative integer"),
    ("u32", "a non-negative integer"),
    ("u64", "a non-negative integer"),
    ("u128", "a non-negative integer"),
    ("isize", "an integer"),
    ("i8", "an integer"),
    ("i16", "an integer"),
    ("i32", "an integer"),
    ("i64", "an integer"),
    ("i128", "an integer"),
    ("f32", "a number"),
    ("f64", "a number"),
    ("a sequence", "an array"),
    ("a map", "an object"),
    ("option", "null or a value"),
    ("unit", "null"),
    ("a borrowed string", "a string"),
    ("a tuple of size", "an array of length"),
    ("struct variant", "an object"),
    ("tuple struct", "an array"),
    ("unit struct", "null"),
    ("struct", "an object"),
];

/// What serde calls a value after "invalid type: ", in the request's words.
const FOUND_PLAIN: [(&str, &str); 5] = [
    ("floating point", "number"),
    ("sequence", "array"),
    ("map", "object"),
    ("unit value", "null"),
    ("Option value", "a value"),
];

/// Whether `rest` starts with the word `word` (not followed by a letter, digit or `_`).
fn starts_with_word(rest: &str, word: &str) -> bool {
    rest.strip_prefix(word)
        .is_some_and(|after| !after.starts_with(|c: char| c.is_alphanumeric() || c == '_'))
}

/// Removes Rust type names from serde's messages ("expected struct FmapRequest" becomes
/// "expected an object", "expected usize" "expected a non-negative integer", "invalid type:
/// floating point" "invalid type: number"): problem details never show code internals.
pub(crate) fn plain_serde_message(msg: &str) -> String {
    let mut out = String::with_capacity(msg.len());
    let mut rest = msg;
    loop {
        let next = [("expected ", true), ("invalid type: ", false)]
            .into_iter()
            .filter_map(|(m, expected)| rest.find(m).map(|i| (i, m, expected)))
            .min_by_key(|&(i, ..)| i);
        let Some((i, marker, expected)) = next else { break };
        let (head, tail) = rest.split_at(i + marker.len());
        out.push_str(head);
        rest = tail;
        if expected {
            if let Some(after) = rest.strip_prefix("enum ") {
                let end = after
                    .find(|c: char| !(c.is_alphanumeric() || c == '_' || c == ':'))
                    .unwrap_or(after.len());
                out.push_str("one of the documented values");
                rest = &after[end..];
                continue;
            }
            if let Some(&(word, plain)) =
                EXPECTED_PLAIN.iter().find(|(w, _)| starts_with_word(rest, w))
            {
                out.push_str(plain);
                rest = &rest[word.len()..];
                // A struct's name follows "struct" (and its kin).
                if plain == "an object" || word == "tuple struct" || word == "unit struct" {
                    let after = rest.trim_start_matches(' ');
                    if after.len() < rest.len() {
                        let end = after
                            .find(|c: char| !(c.is_alphanumeric() || c == '_' || c == ':'))
                            .unwrap_or(after.len());
                        if end > 0 && after[..end].starts_with(|c: char| c.is_uppercase()) {
                            rest = &after[end..];
                        }
                    }
                }
            }
        } else if let Some(&(word, plain)) =
            FOUND_PLAIN.iter().find(|(w, _)| starts_with_word(rest, w))
        {
            out.push_str(plain);
            rest = &rest[word.len()..];
        }
    }
    out.push_str(rest);
    out
}

/// Parses a JSON body strictly ([`strict::parse`] against the component schema `schema`): 415
/// unless the Content-Type is JSON, 413 past the body limit, 400 for malformed JSON or data
/// after it, 422 (naming the field) for anything the document does not allow.
fn parse_json<T: DeserializeOwned>(
    headers: &HeaderMap,
    body: Result<Bytes, BytesRejection>,
    schema: &str,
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
    strict::parse(&body, schema, "")
}

/// A JSON request body, parsed by [`parse_json`] against the component schema of `T` (its
/// problems are the extractor's rejection), and the instant it was read at, from which an
/// answer's `seconds` count.
pub(crate) struct JsonRequest<T>(pub Instant, pub T);

impl<S: Send + Sync, T: DeserializeOwned + ToSchema> FromRequest<S> for JsonRequest<T> {
    type Rejection = Problem;

    /// Reads the body, then parses it by the request's headers.
    async fn from_request(req: Request, state: &S) -> Result<Self, Problem> {
        let headers = req.headers().clone();
        let body = Bytes::from_request(req, state).await;
        let started = Instant::now();
        Ok(JsonRequest(started, parse_json(&headers, body, &T::name())?))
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

/// The stored mesh named by `field`: from memory, else (with the NATS backend) from the
/// shared store, kept in memory again. 404 when unknown or evicted, 503 when the shared store
/// is unreachable.
pub(crate) async fn stored(
    state: &AppState,
    field: &str,
    id: &str,
) -> Result<Arc<StoredMesh>, Problem> {
    let mid = parse_id(field, id)?;
    if let Some(m) = state.meshes.get(&mid) {
        return Ok(m);
    }
    let absent = || {
        Problem::not_found(format!("{field}: no mesh with id {mid} (unknown or evicted)"))
            .with_field(field)
    };
    let Some(backend) = &state.backend else { return Err(absent()) };
    match backend.get_mesh(&mid).await {
        Ok(Some(m)) => keep(state, Arc::new(m), None).await,
        Ok(None) => Err(absent()),
        Err(e) => Err(Problem::backend_unavailable(e.0, Some(state.retry_after()))),
    }
}

/// Puts `m` in the mesh store with the claim of `owner` (on the pool when the store writes
/// files).
pub(crate) async fn keep(
    state: &AppState,
    m: Arc<StoredMesh>,
    owner: Option<String>,
) -> Result<Arc<StoredMesh>, Problem> {
    if state.meshes.is_persistent() {
        let meshes = state.meshes.clone();
        compute(state, move |_| meshes.insert(m, owner.as_deref())).await?
    } else {
        state.meshes.insert(m, owner.as_deref())
    }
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

/// Largest vertex index a mesh can have (vertex counts stay below 2^32).
const MAX_VERTEX: u64 = u32::MAX as u64 - 1;

/// The schema of landmark pairs: an array of `[source_vertex, target_vertex]`, exactly two
/// vertex indices each.
pub(crate) fn landmark_pairs() -> utoipa::openapi::schema::Array {
    use utoipa::openapi::schema::{ArrayBuilder, ObjectBuilder, Type};
    let vertex = ObjectBuilder::new()
        .schema_type(Type::Integer)
        .minimum(Some(0))
        .maximum(Some(MAX_VERTEX))
        .description(Some("A 0-based vertex index"));
    let pair = ArrayBuilder::new()
        .items(vertex)
        .min_items(Some(2))
        .max_items(Some(2))
        .description(Some("`[source_vertex, target_vertex]`"));
    ArrayBuilder::new()
        .items(pair)
        .description(Some("Landmark pairs `[source_vertex, target_vertex]` (0-based)"))
        .build()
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
        let invalid = [(
            422,
            "Invalid parameter (names it): a value the schema does not allow, a key given twice, or one that does not fit the meshes or the configuration (k at most the server's max_k and the vertex count − 1, landmark vertices that exist)",
        )];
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
            "invalid type: object, expected one of the documented values at line 1"
        );
        assert_eq!(
            plain_serde_message("invalid type: floating point `1.5`, expected usize"),
            "invalid type: number `1.5`, expected a non-negative integer"
        );
        assert_eq!(
            plain_serde_message("invalid type: sequence, expected a map"),
            "invalid type: array, expected an object"
        );
        assert_eq!(
            plain_serde_message("invalid type: string \"x\", expected f64"),
            "invalid type: string \"x\", expected a number"
        );
        assert_eq!(
            plain_serde_message("invalid type: unit value, expected u32 at line 3"),
            "invalid type: null, expected a non-negative integer at line 3"
        );
        assert_eq!(
            plain_serde_message("invalid length 3, expected a tuple of size 2"),
            "invalid length 3, expected an array of length 2"
        );
        assert_eq!(
            plain_serde_message("invalid type: integer `1`, expected u8x"),
            "invalid type: integer `1`, expected u8x"
        );
        assert_eq!(
            plain_serde_message("unknown variant `magic`, expected `fm` or `least_squares`"),
            "unknown variant `magic`, expected `fm` or `least_squares`"
        );
    }
}
