//! The OpenAPI document of the service, assembled from the routes' annotations and the bodies
//! they own ([`super::routes`]); the `/match` answer is the library's
//! [`crate::pipeline::report::MatchReport`].

use utoipa::OpenApi;

use super::cache::CacheStatus;
use super::problem::Problem;
use super::routes::{fmap, health, matching, meshes, spectrum};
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
        spectrum::spectrum,
        fmap::fmap,
        fmap::cfm,
        fmap::pointmap,
        matching::match_shapes,
        health::healthz,
        health::readyz,
        health::metrics,
        health::openapi_json,
        health::openapi_yaml,
    ),
    components(schemas(Problem, MeshInfo, CacheStatus, Matrix))
)]
struct ApiDoc;

/// The OpenAPI document as pretty JSON.
pub fn openapi_json() -> String {
    ApiDoc::openapi().to_pretty_json().unwrap_or_else(|_| "{}".into())
}
