//! `POST /meshes`, `GET /meshes/{id}`, `DELETE /meshes/{id}`: the mesh store.

use std::sync::Arc;

use axum::body::Bytes;
use axum::extract::{FromRequest, Path, Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::{Extension, Json};

use super::{BusyProblems, Shared, bytes_rejection, compute, keep, parse_id, stored};
use crate::mesh::{self, Format, MeshError, MeshOptions};
use crate::service::AppState;
use crate::service::auth::{Caller, Role};
use crate::service::metrics::Refusal;
use crate::service::nats::BackendError;
use crate::service::problem::Problem;
use crate::service::store::{MeshInfo, Removal, Remover, StoredMesh};

/// A mesh format name, as the `format` query parameter spells it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
#[allow(dead_code)]
pub(crate) enum FormatName {
    /// Object File Format.
    Off,
    /// Polygon File Format (ascii or binary).
    Ply,
    /// Wavefront OBJ.
    Obj,
}

/// Query of `POST /meshes`.
#[derive(Debug, serde::Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub(crate) struct UploadQuery {
    /// Mesh format (`off`, `ply`, `obj`, lowercase); overrides the Content-Type. Omitted with
    /// a generic Content-Type (or none), the format is sniffed from the content.
    #[param(value_type = Option<FormatName>)]
    pub format: Option<String>,
}

fn mesh_options(state: &AppState) -> MeshOptions {
    MeshOptions {
        max_vertices: state.config.max_vertices,
        max_faces: state.config.max_vertices.saturating_mul(4),
        max_bytes: state.config.body_limit,
        ..MeshOptions::default()
    }
}

/// The format of an upload: the explicit `format` (query parameter), else the media type,
/// else the file name's extension; `None` means sniff the content.
pub(crate) fn format_hint(
    explicit: Option<&str>,
    media_type: Option<&str>,
    file_name: Option<&str>,
    field: &str,
) -> Result<Option<Format>, Problem> {
    if let Some(f) = explicit {
        // Exactly the documented names (`Format`'s parser would also take `OFF` or `.off`).
        return match f {
            "off" | "ply" | "obj" => f.parse::<Format>().map(Some),
            _ => Err(MeshError::UnknownFormatName { found: f.chars().take(64).collect() }),
        }
        .map_err(|e| Problem::unsupported(e.to_string()).with_field("format"));
    }
    if let Some(mt) = media_type {
        if let Some(f) = Format::from_mime(mt) {
            return Ok(Some(f));
        }
        let essence = mt.split(';').next().unwrap_or("").trim().to_ascii_lowercase();
        let generic = matches!(
            essence.as_str(),
            "" | "application/octet-stream" | "text/plain" | "application/x-www-form-urlencoded"
        );
        if !generic {
            return Err(Problem::unsupported(format!(
                "{field}: media type '{}' is not a mesh format (OFF, PLY or OBJ)",
                mt.chars().take(100).collect::<String>()
            ))
            .with_field(field));
        }
    }
    if let Some(ext) = file_name.and_then(|n| n.rsplit_once('.')).map(|(_, e)| e)
        && let Some(f) = Format::from_extension(ext)
    {
        return Ok(Some(f));
    }
    Ok(None)
}

/// Parses and summarises an uploaded mesh on the pool; errors name `field`.
pub(crate) async fn import(
    state: &AppState,
    bytes: Bytes,
    format: Option<Format>,
    field: &'static str,
) -> Result<StoredMesh, Problem> {
    let opts = mesh_options(state);
    compute(state, move |_| {
        let fmt = format.or_else(|| Format::sniff(&bytes));
        let m = mesh::parse(&bytes, fmt, &opts).map_err(|e| Problem::from(e).at(field))?;
        Ok(StoredMesh::new(m, fmt.unwrap_or(Format::Off)))
    })
    .await?
}

/// Uploads a mesh file; stores it under its content hash.
#[utoipa::path(
    post,
    path = "/meshes",
    tag = "meshes",
    params(UploadQuery),
    request_body(
        description = "A mesh file (OFF, PLY or OBJ). The format comes from the `format` query parameter, the Content-Type (model/obj, model/ply, model/off, ...), or is sniffed.",
        content(("application/octet-stream"), ("model/obj"), ("model/ply"), ("model/off"), ("text/plain"))
    ),
    responses(
        (status = 201, description = "Stored (the same geometry always gets the same id, whatever the format). `format` is the format of this upload; `GET /meshes/{id}` reports the format of the upload that first stored the geometry.", body = MeshInfo,
            headers(("location" = String, description = "/meshes/{id}"))),
        (status = 400, description = "Malformed query", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Unknown format", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid mesh (names the face, vertex or line)", body = Problem, content_type = "application/problem+json"),
        (status = 507, description = "No room to keep the mesh (the cache directory's cap is taken by stored meshes, or its disk is full)", body = Problem, content_type = "application/problem+json"),
        BusyProblems,
    )
)]
pub(crate) async fn upload_mesh(
    State(state): Shared,
    Extension(caller): Extension<Caller>,
    req: Request,
) -> Result<Response, Problem> {
    let query: UploadQuery = match req.uri().query() {
        None => UploadQuery { format: None },
        Some(_) => {
            axum::extract::Query::try_from_uri(req.uri())
                .map_err(|e| {
                    Problem::bad_request(format!("query: {}", e.body_text())).with_field("query")
                })?
                .0
        }
    };
    let ct =
        req.headers().get(header::CONTENT_TYPE).and_then(|v| v.to_str().ok()).map(str::to_owned);
    let fmt = format_hint(query.format.as_deref(), ct.as_deref(), None, "body")?;
    let bytes = Bytes::from_request(req, &()).await.map_err(bytes_rejection)?;
    let m = Arc::new(import(&state, bytes, fmt, "body").await?);
    // The store keeps the first upload's record; the answer names this upload's format.
    let format = m.info.format.clone();
    let owner = caller.owner.clone();
    if let Some(o) = &owner {
        let limit = state.config.max_meshes_per_key;
        if !state.meshes.is_owner(&m.id, o) && state.meshes.owned_by(o) >= limit {
            state.metrics.refuse(Refusal::MeshQuota);
            return Err(Problem::too_many(
                format!("this key holds {limit} meshes, its limit; delete one to upload another"),
                state.retry_after(),
            ));
        }
    }
    let m = keep(&state, m, owner.clone()).await?;
    if let Some(backend) = &state.backend {
        // Answered only once the shared store holds the mesh (and the claim), so every replica
        // serves it and the owner may delete it through any replica.
        let e = |e: BackendError| Problem::backend_unavailable(e.0, Some(state.retry_after()));
        backend.put_mesh(&m).await.map_err(e)?;
        if let Some(o) = &owner {
            backend.claim(&m.id, o).await.map_err(e)?;
        }
    }
    let info = MeshInfo { format, ..m.info.clone() };
    let loc = format!("/meshes/{}", info.id);
    let mut resp = (StatusCode::CREATED, Json(info)).into_response();
    if let Ok(v) = HeaderValue::from_str(&loc) {
        resp.headers_mut().insert(header::LOCATION, v);
    }
    Ok(resp)
}

/// A stored mesh's summary.
#[utoipa::path(
    get,
    path = "/meshes/{id}",
    tag = "meshes",
    params(("id" = String, Path, description = "Mesh id (64 hex digits)")),
    responses(
        (status = 200, description = "The mesh; `format` is that of the upload that first stored it", body = MeshInfo),
        (status = 404, description = "Unknown or evicted id", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(crate) async fn get_mesh(
    State(state): Shared,
    Path(id): Path<String>,
) -> Result<Json<MeshInfo>, Problem> {
    Ok(Json(stored(&state, "id", &id).await?.info.clone()))
}

/// A stored mesh's geometry, as the viewer draws it.
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
pub(crate) struct MeshGeometry {
    /// The mesh id.
    pub id: String,
    /// `3·n` coordinates, vertex after vertex, as stored (in the upload's units).
    pub vertices: Vec<f64>,
    /// `3·m` vertex indices (0-based), triangle after triangle; polygons were fan-triangulated
    /// on import.
    pub faces: Vec<u32>,
}

/// A stored mesh's vertices and triangles, in the order every map's indices refer to.
#[utoipa::path(
    get,
    path = "/meshes/{id}/geometry",
    tag = "meshes",
    params(("id" = String, Path, description = "Mesh id (64 hex digits)")),
    responses(
        (status = 200, description = "The vertices and triangles, flattened", body = MeshGeometry),
        (status = 404, description = "Unknown or evicted id", body = Problem, content_type = "application/problem+json"),
        BusyProblems,
    )
)]
pub(crate) async fn get_geometry(
    State(state): Shared,
    Path(id): Path<String>,
) -> Result<Response, Problem> {
    let m = stored(&state, "id", &id).await?;
    // A large mesh's text is tens of megabytes: written on the pool, not on the event loop.
    let body = compute(&state, move |_| {
        let g = MeshGeometry {
            id: m.info.id.clone(),
            vertices: m.mesh.vertices().iter().flatten().copied().collect(),
            faces: m.mesh.faces().iter().flatten().copied().collect(),
        };
        serde_json::to_vec(&g)
    })
    .await?
    .map_err(|_| Problem::internal())?;
    Ok(([(header::CONTENT_TYPE, "application/json")], body).into_response())
}

/// `DELETE /meshes/{id}` with the NATS backend: the claims are the shared ones, and the mesh
/// goes from the shared store (and, by an announcement, from every replica's memory) with its
/// last claim, or at once for an administrator or on a server without keys.
async fn delete_shared(
    state: &AppState,
    backend: &crate::service::nats::Backend,
    mid: crate::mesh::MeshId,
    by: Remover<'_>,
) -> Result<StatusCode, Problem> {
    let e = |e: BackendError| Problem::backend_unavailable(e.0, Some(state.retry_after()));
    if !state.meshes.contains(&mid) && !backend.has_mesh(&mid).await.map_err(e)? {
        return Err(Problem::not_found(format!("id: no mesh with id {mid}")).with_field("id"));
    }
    if let Remover::Owner(o) = by {
        let (was, left) = backend.unclaim(&mid, o).await.map_err(e)?;
        if !was {
            return Err(Problem::forbidden(format!(
                "id: the mesh {mid} was stored by other clients; only they can remove it"
            ))
            .with_field("id"));
        }
        state.meshes.remove(&mid, by);
        if left > 0 {
            return Ok(StatusCode::NO_CONTENT);
        }
    }
    backend.delete_mesh(&mid).await.map_err(e)?;
    backend.drop_owners(&mid).await.map_err(e)?;
    state.meshes.remove(&mid, Remover::Admin);
    let subject = format!("{}.meshes.deleted", backend.config.prefix);
    backend.announce(subject, mid.to_hex().into()).await;
    Ok(StatusCode::NO_CONTENT)
}

/// Removes a stored mesh, from memory and from the cache directory (its cached bases stay until
/// evicted).
#[utoipa::path(
    delete,
    path = "/meshes/{id}",
    tag = "meshes",
    params(("id" = String, Path, description = "Mesh id (64 hex digits)")),
    responses(
        (status = 204, description = "Removed"),
        (status = 404, description = "Unknown or evicted id", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(crate) async fn delete_mesh(
    State(state): Shared,
    Extension(caller): Extension<Caller>,
    Path(id): Path<String>,
) -> Result<StatusCode, Problem> {
    let mid = parse_id("id", &id)?;
    let by = match (&caller.owner, caller.role) {
        (_, Role::Admin) => Remover::Admin,
        (Some(o), _) => Remover::Owner(o),
        (None, _) => Remover::Anyone,
    };
    if let Some(backend) = &state.backend {
        return delete_shared(&state, backend, mid, by).await;
    }
    let removal = state.meshes.remove(&mid, by);
    match removal {
        Removal::Removed => Ok(StatusCode::NO_CONTENT),
        Removal::NotFound => {
            Err(Problem::not_found(format!("id: no mesh with id {mid}")).with_field("id"))
        }
        Removal::NotOwner => Err(Problem::forbidden(format!(
            "id: the mesh {mid} was stored by other clients; only they can remove it"
        ))
        .with_field("id")),
    }
}
