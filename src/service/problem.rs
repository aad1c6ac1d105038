//! RFC 9457 problem details (`application/problem+json`): every error answer of the service.

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::ToSchema;

use crate::mesh::MeshError;

/// Media type of problem answers.
pub const PROBLEM_JSON: &str = "application/problem+json";

/// A problem details object (RFC 9457). `type` is a URN naming the problem class; `field`
/// (an extension member) names the offending request field, multipart part or parameter
/// when there is one.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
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
    /// Seconds to wait before retrying (503 only; also sent as `Retry-After`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub retry_after: Option<u64>,
}

impl Problem {
    /// A problem of class `slug` with status `status`.
    pub fn new(status: StatusCode, slug: &str, title: &str, detail: impl Into<String>) -> Self {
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
    pub fn with_field(mut self, field: impl Into<String>) -> Self {
        self.field = Some(field.into());
        self
    }
    /// 400: the request cannot be read (malformed JSON, multipart, query).
    pub fn bad_request(detail: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, "malformed-request", "Malformed request", detail)
    }
    /// 404: no such resource.
    pub fn not_found(detail: impl Into<String>) -> Self {
        Self::new(StatusCode::NOT_FOUND, "not-found", "Not found", detail)
    }
    /// 405: the route exists, the method does not.
    pub fn method_not_allowed(detail: impl Into<String>) -> Self {
        Self::new(
            StatusCode::METHOD_NOT_ALLOWED,
            "method-not-allowed",
            "Method not allowed",
            detail,
        )
    }
    /// 413: the body is larger than the limit.
    pub fn too_large(detail: impl Into<String>) -> Self {
        Self::new(StatusCode::PAYLOAD_TOO_LARGE, "too-large", "Content too large", detail)
    }
    /// 415: unknown or unsupported media type / mesh format.
    pub fn unsupported(detail: impl Into<String>) -> Self {
        Self::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "unsupported-format",
            "Unsupported format",
            detail,
        )
    }
    /// 422: a well-formed request with an invalid parameter; `field` names it.
    pub fn invalid(field: impl Into<String>, detail: impl Into<String>) -> Self {
        Self::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid-parameter",
            "Invalid parameter",
            detail,
        )
        .with_field(field)
    }
    /// 422: the mesh in `field` is invalid.
    pub fn invalid_mesh(field: impl Into<String>, detail: impl Into<String>) -> Self {
        Self::new(StatusCode::UNPROCESSABLE_ENTITY, "invalid-mesh", "Invalid mesh", detail)
            .with_field(field)
    }
    /// 503: the compute queue is full.
    pub fn overloaded(retry_after: u64) -> Self {
        let mut p = Self::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "overloaded",
            "Service overloaded",
            "the compute queue is full; retry later",
        );
        p.retry_after = Some(retry_after);
        p
    }
    /// 504: the request ran past its deadline; its job was cancelled.
    pub fn deadline(secs: f64) -> Self {
        Self::new(
            StatusCode::GATEWAY_TIMEOUT,
            "deadline-exceeded",
            "Deadline exceeded",
            format!("the request did not finish within {secs} s; its job was cancelled"),
        )
    }
    /// 500, without internals.
    pub fn internal() -> Self {
        Self::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            "Internal error",
            "the server failed to complete the request",
        )
    }

    /// The problem for a mesh that failed to import from `field`.
    pub fn from_mesh_error(field: &str, e: &MeshError) -> Self {
        match e {
            MeshError::UnknownFormat | MeshError::UnknownFormatName { .. } => {
                Self::unsupported(format!("{field}: {e}")).with_field(field)
            }
            MeshError::TooManyBytes { .. } => Self::too_large(format!("{field}: {e}")),
            _ => Self::invalid_mesh(field, format!("{field}: {e}")),
        }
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
        resp
    }
}
