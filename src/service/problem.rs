//! RFC 9457 problem details (`application/problem+json`): every error answer of the service,
//! and the one place where errors become HTTP statuses.
//!
//! The library's errors and the compute pool's [`JobError`] convert into a [`Problem`] by the
//! `From` impls below (the table is in the [module docs of the service](super)); the routes
//! only name the offending request field ([`Problem::at`]) when they know it. Details are the
//! errors' `Display` texts, which name parameters, vertices and lines but never Rust types.

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::ToSchema;

use super::pool::JobError;
use crate::descriptors::DescriptorError;
use crate::descriptors::shot::ShotError;
use crate::fmap::FmapError;
use crate::mesh::MeshError;
use crate::pipeline::MatchError;
use crate::spectral::SpectralError;

/// Media type of problem answers.
pub(crate) const PROBLEM_JSON: &str = "application/problem+json";

/// A problem details object (RFC 9457). `type` is a URN naming the problem class; `field`
/// (an extension member) names the offending request field, multipart part or parameter
/// when there is one.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize, ToSchema)]
pub struct Problem {
    /// Problem class, e.g. `urn:cfm:problem:invalid-mesh`.
    #[serde(rename = "type")]
    pub kind: String,
    /// Short human-readable summary of the class.
    pub title: String,
    /// HTTP status code.
    pub status: u16,
    /// What went wrong with this request.
    pub detail: String,
    /// The offending field, part or parameter, when known.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
    /// Seconds to wait before retrying (429 and 503; also sent as `Retry-After`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub retry_after: Option<u64>,
}

impl Problem {
    /// A problem of class `slug` with status `status`.
    pub(crate) fn new(
        status: StatusCode,
        slug: &str,
        title: &str,
        detail: impl Into<String>,
    ) -> Self {
        Self {
            kind: format!("urn:cfm:problem:{slug}"),
            title: title.into(),
            status: status.as_u16(),
            detail: detail.into(),
            field: None,
            retry_after: None,
        }
    }
    /// Names the offending field.
    pub(crate) fn with_field(mut self, field: impl Into<String>) -> Self {
        self.field = Some(field.into());
        self
    }
    /// Names the offending field and prefixes the detail with it (`"source: …"`).
    pub(crate) fn at(mut self, field: &str) -> Self {
        self.detail = format!("{field}: {}", self.detail);
        self.with_field(field)
    }
    /// 400: the request cannot be read (malformed JSON, multipart, query).
    pub(crate) fn bad_request(detail: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, "malformed-request", "Malformed request", detail)
    }
    /// 404: no such resource.
    pub(crate) fn not_found(detail: impl Into<String>) -> Self {
        Self::new(StatusCode::NOT_FOUND, "not-found", "Not found", detail)
    }
    /// 405: the route exists, the method does not.
    pub(crate) fn method_not_allowed(detail: impl Into<String>) -> Self {
        Self::new(
            StatusCode::METHOD_NOT_ALLOWED,
            "method-not-allowed",
            "Method not allowed",
            detail,
        )
    }
    /// 413: the body is larger than the limit.
    pub(crate) fn too_large(detail: impl Into<String>) -> Self {
        Self::new(StatusCode::PAYLOAD_TOO_LARGE, "too-large", "Content too large", detail)
    }
    /// 415: unknown or unsupported media type / mesh format.
    pub(crate) fn unsupported(detail: impl Into<String>) -> Self {
        Self::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "unsupported-format",
            "Unsupported format",
            detail,
        )
    }
    /// 422: a well-formed request with an invalid parameter; `field` names it.
    pub(crate) fn invalid(field: impl Into<String>, detail: impl Into<String>) -> Self {
        Self::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid-parameter",
            "Invalid parameter",
            detail,
        )
        .with_field(field)
    }
    /// 422: an invalid mesh.
    pub(crate) fn invalid_mesh(detail: impl Into<String>) -> Self {
        Self::new(StatusCode::UNPROCESSABLE_ENTITY, "invalid-mesh", "Invalid mesh", detail)
    }
    /// 422: a computation failed on valid input (e.g. the eigensolver did not converge).
    pub(crate) fn computation_failed(detail: impl Into<String>) -> Self {
        Self::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "computation-failed",
            "Computation failed",
            detail,
        )
    }
    /// 503: the compute queue is full. With `retry_after` `None`, the admission layer fills
    /// in the time it expects a slot to free up (body and `Retry-After` header).
    pub(crate) fn overloaded(retry_after: Option<u64>) -> Self {
        Self::unavailable("the compute queue is full; retry later", retry_after)
    }
    /// 503 `overloaded` for the reason `detail` (queue full, body budget spent, shutting
    /// down, ...), with `Retry-After` when `retry_after` is given.
    pub(crate) fn unavailable(detail: impl Into<String>, retry_after: Option<u64>) -> Self {
        let mut p =
            Self::new(StatusCode::SERVICE_UNAVAILABLE, "overloaded", "Service overloaded", detail);
        p.retry_after = retry_after;
        p
    }
    /// 503 `backend-unavailable`: the shared store (NATS) cannot be reached or failed.
    pub(crate) fn backend_unavailable(detail: impl Into<String>, retry_after: Option<u64>) -> Self {
        let mut p = Self::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "backend-unavailable",
            "Shared store unavailable",
            detail,
        );
        p.retry_after = retry_after;
        p
    }
    /// 409 `conflict`: the request does not fit the resource's state.
    pub(crate) fn conflict(detail: impl Into<String>) -> Self {
        Self::new(StatusCode::CONFLICT, "conflict", "Conflict", detail)
    }
    /// 501 `not-configured`: the route needs a part of the server it was started without.
    pub(crate) fn not_configured(detail: impl Into<String>) -> Self {
        Self::new(StatusCode::NOT_IMPLEMENTED, "not-configured", "Not configured", detail)
    }
    /// 401: no API key, or one the server does not know (sent with `WWW-Authenticate`).
    pub(crate) fn unauthorized(detail: impl Into<String>) -> Self {
        Self::new(StatusCode::UNAUTHORIZED, "unauthorized", "Unauthorized", detail)
    }
    /// 403: the key's role does not allow the request, the mesh belongs to another key, or
    /// the request comes from a foreign web origin.
    pub(crate) fn forbidden(detail: impl Into<String>) -> Self {
        Self::new(StatusCode::FORBIDDEN, "forbidden", "Forbidden", detail)
    }
    /// 408: the client did not send its body in time (the connection is closed after it).
    pub(crate) fn request_timeout(detail: impl Into<String>) -> Self {
        Self::new(StatusCode::REQUEST_TIMEOUT, "request-timeout", "Request timeout", detail)
    }
    /// 414: the request target is longer than the server reads.
    pub(crate) fn uri_too_long(detail: impl Into<String>) -> Self {
        Self::new(StatusCode::URI_TOO_LONG, "uri-too-long", "URI too long", detail)
    }
    /// 429: this client is over one of its own limits (connections from its address, meshes
    /// stored under its key); retry after `retry_after` seconds.
    pub(crate) fn too_many(detail: impl Into<String>, retry_after: u64) -> Self {
        let mut p = Self::new(
            StatusCode::TOO_MANY_REQUESTS,
            "too-many-requests",
            "Too many requests",
            detail,
        );
        p.retry_after = Some(retry_after);
        p
    }
    /// 507: the server cannot store the resource (the cache directory's byte cap is taken by
    /// stored meshes, or its disk is full).
    pub(crate) fn insufficient_storage(detail: impl Into<String>) -> Self {
        Self::new(
            StatusCode::INSUFFICIENT_STORAGE,
            "insufficient-storage",
            "Insufficient storage",
            detail,
        )
    }
    /// 504: the request was cancelled because it ran past its deadline; its job was stopped.
    /// The one status of cancellation, whichever layer notices it (the deadline timer, the
    /// pool, or a library loop polling the cancel flag).
    pub(crate) fn deadline() -> Self {
        Self::new(
            StatusCode::GATEWAY_TIMEOUT,
            "deadline-exceeded",
            "Deadline exceeded",
            "the request did not finish within the server's deadline; its job was cancelled",
        )
    }
    /// 500, without internals.
    pub(crate) fn internal() -> Self {
        Self::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            "Internal error",
            "the server failed to complete the request",
        )
    }

    /// The status as a [`StatusCode`].
    pub fn status_code(&self) -> StatusCode {
        StatusCode::from_u16(self.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR)
    }
}

impl IntoResponse for Problem {
    fn into_response(self) -> Response {
        let status = self.status_code();
        let retry = self.retry_after;
        let body = serde_json::to_vec(&self).unwrap_or_else(|_| b"{}".to_vec());
        let mut resp = (status, body).into_response();
        let h = resp.headers_mut();
        h.insert(header::CONTENT_TYPE, HeaderValue::from_static(PROBLEM_JSON));
        if let Some(s) = retry {
            h.insert(header::RETRY_AFTER, HeaderValue::from(s));
        }
        if status == StatusCode::UNAUTHORIZED {
            h.insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer realm=\"cfm\""));
        }
        // For the admission layer, which completes 503s with the configured Retry-After.
        resp.extensions_mut().insert(self);
        resp
    }
}

/// Pool errors: 503 when the queue is full, 504 when the job was cancelled, 500 when it
/// panicked.
impl From<JobError> for Problem {
    fn from(e: JobError) -> Self {
        match e {
            JobError::Overloaded => Self::overloaded(None),
            JobError::Cancelled => Self::deadline(),
            JobError::Panicked => Self::internal(),
        }
    }
}

/// Mesh import errors: 415 for an unknown format, 413 past the byte limit, else 422
/// `invalid-mesh` (the detail names the face, vertex or line). The route names the part.
impl From<MeshError> for Problem {
    fn from(e: MeshError) -> Self {
        match e {
            MeshError::UnknownFormat | MeshError::UnknownFormatName { .. } => {
                Self::unsupported(e.to_string())
            }
            MeshError::TooManyBytes { .. } => Self::too_large(e.to_string()),
            _ => Self::invalid_mesh(e.to_string()),
        }
    }
}

/// Descriptor errors: 422 `invalid-parameter` on `descriptors`.
impl From<DescriptorError> for Problem {
    fn from(e: DescriptorError) -> Self {
        Self::invalid("descriptors", format!("descriptors: {e}"))
    }
}

/// SHOT errors: 422 `invalid-parameter` on `descriptors`.
impl From<ShotError> for Problem {
    fn from(e: ShotError) -> Self {
        Self::invalid("descriptors", format!("SHOT: {e}"))
    }
}

/// Functional-map solver errors: 422 `invalid-parameter` for a parameter out of range, else
/// 422 `computation-failed`.
impl From<FmapError> for Problem {
    fn from(e: FmapError) -> Self {
        match e {
            FmapError::InvalidParameter { what, .. } => {
                Self::invalid(what, format!("functional map: {e}"))
            }
            _ => Self::computation_failed(format!("functional map: {e}")),
        }
    }
}

/// Pipeline and basis errors: 504 when cancelled; 422 `invalid-parameter` for basis sizes,
/// landmarks and descriptor choices; 422 `invalid-mesh` when the Laplacian cannot be built;
/// 422 `computation-failed` when a solver fails; 500 for a basis that does not fit its mesh
/// (the service computes the bases, so that would be its own fault).
impl From<MatchError> for Problem {
    fn from(e: MatchError) -> Self {
        match e {
            MatchError::Cancelled => Self::deadline(),
            MatchError::InvalidK { .. }
            | MatchError::Spectral { source: SpectralError::InvalidK { .. }, .. } => {
                Self::invalid("k", e.to_string())
            }
            MatchError::LandmarkOutOfRange { .. } => Self::invalid("landmarks", e.to_string()),
            MatchError::NoLandmarks | MatchError::UserDescriptors { .. } => {
                Self::invalid("descriptors", e.to_string())
            }
            MatchError::Operator { which, .. } => {
                Self::invalid_mesh(e.to_string()).with_field(which)
            }
            MatchError::Spectral { which, .. }
            | MatchError::Shot { which, .. }
            | MatchError::Proxy { which, .. } => {
                Self::computation_failed(e.to_string()).with_field(which)
            }
            MatchError::Descriptor(d) => d.into(),
            MatchError::Fmap(f) => f.into(),
            MatchError::Refine(_) => Self::computation_failed(e.to_string()),
            MatchError::BasisMismatch { .. } | MatchError::StartMap(_) => {
                tracing::error!(target: "cfm::http", error = %e, "internal pipeline error");
                Self::internal()
            }
        }
    }
}
