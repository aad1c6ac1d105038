//! The OpenAPI document of the service, assembled from the routes' annotations and the bodies
//! they own ([`super::routes`]); the `/match` answer is the library's
//! [`crate::pipeline::report::MatchReport`].

use serde_json::{Value, json};
use utoipa::OpenApi;

use super::cache::CacheStatus;
use super::problem::Problem;
use super::routes::{evaluate, fmap, health, jobs, matching, meshes, spectrum};
use super::store::MeshInfo;
use crate::pipeline::report::Matrix;

/// The OpenAPI document of the service (generated from the handlers).
#[derive(OpenApi)]
#[openapi(
    info(
        title = "cfm service",
        description = "Dense shape correspondence with (coupled) functional maps. Every error is an RFC 9457 problem (application/problem+json). A request that runs past the server's deadline is cancelled and answered 504 (the one status of cancellation). Functional maps are in the unit-area eigenbases (the basis of a mesh scaled to area 1), so answers do not depend on the meshes' units; C1 is k_Y×k_X and maps source coefficients to target coefficients."
    ),
    paths(
        meshes::upload_mesh,
        meshes::get_mesh,
        meshes::delete_mesh,
        meshes::get_geometry,
        spectrum::spectrum,
        fmap::fmap,
        fmap::cfm,
        fmap::pointmap,
        matching::match_shapes,
        evaluate::evaluate,
        jobs::submit,
        jobs::status,
        jobs::cancel,
        jobs::result,
        health::healthz,
        health::readyz,
        health::metrics,
        health::openapi_json,
        health::openapi_yaml,
    ),
    components(schemas(Problem, MeshInfo, CacheStatus, Matrix, meshes::FormatName))
)]
struct ApiDoc;

/// Paths that answer without a key and outside admission (the liveness and readiness probes).
const OPEN_PATHS: [&str; 2] = ["/healthz", "/readyz"];

/// The pattern of a mesh id.
const MESH_ID_PATTERN: &str = "^[0-9a-fA-F]{64}$";

/// A problem answer (`application/problem+json`) described by `description`, with a
/// `Retry-After` header when `retry` is set.
fn problem_answer(description: &str, retry: bool) -> Value {
    let mut answer = json!({
        "description": description,
        "content": {"application/problem+json": {"schema": {"$ref": "#/components/schemas/Problem"}}},
    });
    if retry {
        answer["headers"] = json!({"retry-after": {
            "description": "Seconds to wait before retrying",
            "schema": {"type": "integer", "minimum": 0},
        }});
    }
    answer
}

/// What the handlers' annotations cannot say, added to the generated document:
///
/// * the bearer scheme (API keys), optional on every operation but the open probes (the
///   server runs without keys unless it has a key file), and the answers of the layers in
///   front of the handlers: 401, 403, 414, 429 and 503 on every operation but the open
///   probes, 408 on every operation with a body, 405 on every operation;
/// * the `/meshes` body: required, any of the mesh media types, bytes; no parts but the
///   documented ones in the multipart `/match`;
/// * the pattern of the `{id}` path parameter.
fn complete(doc: &mut Value) {
    doc["components"]["securitySchemes"] = json!({"bearer": {
        "type": "http",
        "scheme": "bearer",
        "description": "An API key, `Authorization: Bearer <key>`. Needed only when the server has a key file; without one it runs open and ignores the header.",
    }});
    let auth = [
        (
            401,
            "No API key, or one the server does not know (only when the server has a key file); sent with `WWW-Authenticate: Bearer`",
            false,
        ),
        (
            403,
            "The key's role does not allow this request, the mesh belongs to another key, or the request comes from a foreign web origin",
            false,
        ),
        (414, "The request target (path and query) is longer than 8 KiB", false),
        (
            429,
            "This client is over one of its own limits (connections from its address, meshes stored under its key); retry after `Retry-After` seconds",
            true,
        ),
        (
            503,
            "Overloaded (the compute queue, the request slots, the body budget or the connections are full), stopping, or the shared backend (NATS) unreachable (`backend-unavailable`); retry after `Retry-After` seconds",
            true,
        ),
    ];
    let Some(paths) = doc["paths"].as_object_mut() else { return };
    for (path, item) in paths.iter_mut() {
        let open = OPEN_PATHS.contains(&path.as_str());
        let Some(ops) = item.as_object_mut() else { continue };
        for (method, op) in ops.iter_mut() {
            if !open {
                op["security"] = json!([{"bearer": []}, {}]);
            }
            let has_body = method == "post";
            let Some(responses) = op["responses"].as_object_mut() else { continue };
            if has_body {
                responses.entry("408").or_insert_with(|| {
                    problem_answer(
                        "The body did not arrive within the server's body timeout; the connection is closed",
                        false,
                    )
                });
            }
            let extra = auth.iter().filter(|_| !open).chain(&[(
                405,
                "Method not allowed on this path (the `Allow` header lists the methods)",
                false,
            )]);
            for &(status, description, retry) in extra {
                responses
                    .entry(status.to_string())
                    .or_insert_with(|| problem_answer(description, retry));
            }
        }
    }
    for (path, methods) in [
        ("/meshes/{id}", &["get", "delete"][..]),
        ("/jobs/{id}", &["get", "delete"][..]),
        ("/results/{id}", &["get"][..]),
    ] {
        for method in methods {
            if let Some(params) = doc["paths"][path][method]["parameters"].as_array_mut() {
                for p in params {
                    p["schema"]["pattern"] = json!(MESH_ID_PATTERN);
                }
            }
        }
    }
    // The multipart /match has no other parts (the server answers 422 naming one).
    doc["components"]["schemas"]["MatchMultipart"]["additionalProperties"] = json!(false);
    let upload = &mut doc["paths"]["/meshes"]["post"]["requestBody"];
    upload["required"] = json!(true);
    if let Some(content) = upload["content"].as_object_mut() {
        for media in content.values_mut() {
            media["schema"] = json!({"type": "string", "format": "binary"});
        }
    }
}

/// The OpenAPI document as a JSON value.
fn document() -> Value {
    let mut doc = serde_json::to_value(ApiDoc::openapi()).unwrap_or(Value::Null);
    complete(&mut doc);
    doc
}

/// The OpenAPI document as pretty JSON.
pub fn openapi_json() -> String {
    serde_json::to_string_pretty(&document()).unwrap_or_else(|_| "{}".into())
}
