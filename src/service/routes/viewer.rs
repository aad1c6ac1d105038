//! `GET /` and `/viewer/*`: the correspondence viewer's page and scripts ([`crate::viewer`]),
//! embedded in the binary. They need no key and take no compute slot; the page's own calls
//! (`/meshes`, `/match`, `/evaluate`) go through every check.

use axum::body::Body;
use axum::http::{HeaderName, HeaderValue, header};
use axum::response::{IntoResponse, Response};

use crate::viewer;

/// Whether `path` is one of the viewer's (answered without a key).
pub(crate) fn is_viewer_path(path: &str) -> bool {
    path == "/" || path == viewer::THREE_PATH || path == viewer::VIEWER_PATH
}

/// The page may load scripts, styles and data from this server only (three.js is embedded,
/// nothing comes from a CDN); the inline import map needs `'unsafe-inline'`.
const PAGE_POLICY: &str = "default-src 'none'; script-src 'self' 'unsafe-inline'; \
    style-src 'unsafe-inline'; connect-src 'self'; img-src 'self' data:; \
    frame-ancestors 'none'; base-uri 'none'; form-action 'none'";

fn answer(
    body: impl Into<Body>,
    content_type: &'static str,
    policy: Option<&'static str>,
) -> Response {
    let mut resp = body.into().into_response();
    let h = resp.headers_mut();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    h.insert(header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff"));
    if let Some(p) = policy {
        h.insert(HeaderName::from_static("content-security-policy"), HeaderValue::from_static(p));
    }
    resp
}

/// `GET /`: the viewer's page.
pub(crate) async fn page() -> Response {
    answer(viewer::served_page(), "text/html; charset=utf-8", Some(PAGE_POLICY))
}

/// `GET /viewer/three.js`: three.js, one ES module.
pub(crate) async fn three_js() -> Response {
    answer(viewer::THREE_JS, "text/javascript; charset=utf-8", None)
}

/// `GET /viewer/viewer.js`: the viewer's script.
pub(crate) async fn viewer_js() -> Response {
    answer(viewer::VIEWER_JS, "text/javascript; charset=utf-8", None)
}
