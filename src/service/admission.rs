//! What a request passes before a handler sees it, outermost first:
//!
//! 1. [`screen`]: the request target's length (414) and the web origin (403 for a foreign
//!    `Origin`, which a browser sends on cross-site requests).
//! 2. `auth::authorize`: the API key and its role (401, 403).
//! 3. [`read_body`]: room in the byte budget of bodies in flight (waits, then 503), then the
//!    whole body within the body timeout (408) and the size limit (413). Nothing else is held
//!    while a body arrives: a slow client costs its budget share and its connection, no
//!    compute slot.
//! 4. [`admit`]: one of `max_inflight` slots (503), the deadline (504), the stop (503).

use std::sync::Arc;

use axum::body::Body;
use axum::extract::{Request, State};
use axum::http::{HeaderValue, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use http_body_util::BodyExt;

use super::AppState;
use super::metrics::Refusal;
use super::problem::Problem;

type Shared = State<Arc<AppState>>;

fn is_probe(path: &str) -> bool {
    path == "/healthz" || path == "/readyz"
}

/// 414 for a request target above [`super::ServiceConfig::max_uri_bytes`]; 403 for an
/// `Origin` that is neither the server's own (`http://` or `https://` and the `Host`) nor in
/// [`super::ServiceConfig::allowed_origins`]. The probes skip the origin check.
pub(crate) async fn screen(State(state): Shared, req: Request, next: Next) -> Response {
    let max = state.config.max_uri_bytes;
    let len = req.uri().path_and_query().map_or(0, |p| p.as_str().len());
    if len > max {
        state.metrics.refuse(Refusal::UriTooLong);
        return Problem::uri_too_long(format!(
            "the request target has {len} bytes, more than the limit of {max}"
        ))
        .into_response();
    }
    if !is_probe(req.uri().path())
        && let Some(origin) = req.headers().get(header::ORIGIN)
    {
        let origin = origin.to_str().unwrap_or("");
        let host = req.headers().get(header::HOST).and_then(|h| h.to_str().ok());
        let own = host.is_some_and(|h| {
            origin.strip_prefix("http://").or_else(|| origin.strip_prefix("https://")) == Some(h)
        });
        if !own && !state.config.allowed_origins.iter().any(|o| o == origin) {
            state.metrics.refuse(Refusal::Forbidden);
            return Problem::forbidden(format!(
                    "requests from the web origin '{}' are not allowed (the server's --allow-origin lists the allowed ones)",
                    origin.chars().take(100).collect::<String>()
                ))
                .into_response();
        }
    }
    next.run(req).await
}

/// Bytes charged for a declared body length: twice the length (the body, and what parsing
/// it allocates), at most the whole budget.
fn charge(state: &AppState, declared: Option<u64>) -> u32 {
    let limit = state.config.body_limit as u64;
    let bytes = 2 * declared.unwrap_or(limit).min(limit);
    let kib = bytes.div_ceil(1024).max(1);
    kib.min(state.body_budget_kib() as u64).min(u32::MAX as u64) as u32
}

/// Reads the whole body before the request goes on (module docs, step 3).
pub(crate) async fn read_body(State(state): Shared, req: Request, next: Next) -> Response {
    let headers = req.headers();
    let declared = headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().parse::<u64>().ok());
    let chunked = headers.contains_key(header::TRANSFER_ENCODING);
    if declared.unwrap_or(0) == 0 && !chunked {
        return next.run(req).await;
    }
    let limit = state.config.body_limit;
    if let Some(len) = declared.filter(|&n| n > limit as u64) {
        return too_large(req, len, limit).await;
    }
    let need = charge(&state, declared);
    let budget = state.body_budget.clone();
    let reserved = tokio::select! {
        r = tokio::time::timeout(state.config.budget_wait, budget.acquire_many_owned(need)) => r,
        _ = state.aborted() => return stopping(&state),
    };
    let Ok(Ok(_reserved)) = reserved else {
        state.metrics.refuse(Refusal::BodyBudget);
        return Problem::unavailable(
            "the server holds as many request bodies as its memory budget allows; retry later",
            Some(state.retry_after()),
        )
        .into_response();
    };
    let (parts, body) = req.into_parts();
    let read = http_body_util::Limited::new(body, limit).collect();
    let read = tokio::select! {
        r = tokio::time::timeout(state.config.body_timeout, read) => r,
        _ = state.aborted() => return stopping(&state),
    };
    let bytes = match read {
        Ok(Ok(collected)) => collected.to_bytes(),
        Ok(Err(e)) if e.is::<http_body_util::LengthLimitError>() => {
            return Problem::too_large(format!(
                "the body is larger than the limit of {limit} bytes"
            ))
            .into_response();
        }
        Ok(Err(_)) => return Problem::bad_request("the body could not be read").into_response(),
        Err(_) => {
            state.metrics.refuse(Refusal::BodyTimeout);
            let mut resp = Problem::request_timeout(format!(
                "the body did not arrive within {} s",
                state.config.body_timeout.as_secs_f64()
            ))
            .into_response();
            resp.headers_mut().insert(header::CONNECTION, HeaderValue::from_static("close"));
            return resp;
        }
    };
    next.run(Request::from_parts(parts, Body::from(bytes))).await
}

/// 413 for a declared length above the limit, after reading (and discarding) what the client
/// sends for a short while, so that a client still writing gets the answer rather than a reset.
async fn too_large(req: Request, len: u64, limit: usize) -> Response {
    let mut body = req.into_body();
    let cap = (4 * limit).max(16 << 20);
    let _ = tokio::time::timeout(std::time::Duration::from_secs(2), async {
        let mut read = 0usize;
        while let Some(Ok(frame)) = body.frame().await {
            read += frame.data_ref().map_or(0, |d| d.len());
            if read > cap {
                break;
            }
        }
    })
    .await;
    Problem::too_large(format!("the body has {len} bytes, more than the limit of {limit}"))
        .into_response()
}

fn stopping(state: &AppState) -> Response {
    state.metrics.refuse(Refusal::Stopping);
    Problem::unavailable(
        "the server is stopping; retry later or elsewhere",
        Some(state.retry_after()),
    )
    .into_response()
}

/// One of `max_inflight` slots, then the handler within the deadline (module docs, step 4).
/// A 503 from the pool (queue full) gets the `Retry-After` the queue suggests.
pub(crate) async fn admit(State(state): Shared, req: Request, next: Next) -> Response {
    let Ok(_slot) = state.inflight.clone().try_acquire_owned() else {
        state.metrics.refuse(Refusal::Inflight);
        return Problem::unavailable(
            format!(
                "the server is handling {} requests, its limit; retry later",
                state.config.max_inflight
            ),
            Some(state.retry_after()),
        )
        .into_response();
    };
    let resp = tokio::select! {
        r = tokio::time::timeout(state.config.deadline, next.run(req)) => match r {
            Ok(r) => r,
            Err(_) => return Problem::deadline().into_response(),
        },
        _ = state.aborted() => return stopping(&state),
    };
    match resp.extensions().get::<Problem>() {
        Some(p) if p.status == 503 && p.retry_after.is_none() => {
            let mut p = p.clone();
            p.retry_after = Some(state.retry_after());
            p.into_response()
        }
        _ => resp,
    }
}
