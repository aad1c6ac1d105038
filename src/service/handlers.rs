//! The HTTP handlers: request parsing and validation, then library calls on the compute pool.

use std::sync::Arc;
use std::time::Instant;

use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{FromRequest, Multipart, Path, Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use faer::{Mat, MatRef};
use serde::de::DeserializeOwned;
use serde_json::json;

use super::AppState;
use super::api::*;
use super::cache::{CacheStatus, basis_problem};
use super::pool::{Cancel, JobError};
use super::problem::Problem;
use super::store::{MeshInfo, StoredMesh};
use crate::descriptors::shot::{self, ShotOptions};
use crate::descriptors::{self, HksOptions, WksOptions};
use crate::fmap;
use crate::mesh::TriMesh;
use crate::mesh::{self, Format, MeshId, MeshOptions};
use crate::pipeline::{self, Descriptors, MatchOptions, Method, Refinement};
use crate::pointmap;
use crate::spectral::laplacian::{BasisKey, MassKind};
use crate::spectral::{self, SpectralBasis};

type Shared = State<Arc<AppState>>;

// ---------------------------------------------------------------- helpers

/// Parses a JSON body: 415 unless the Content-Type is JSON, 413 past the body limit, 400 for
/// malformed JSON, 422 (naming the field) for well-formed JSON of the wrong shape.
pub(crate) fn parse_json<T: DeserializeOwned>(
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
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        match inner.classify() {
            serde_json::error::Category::Data => {
                let field = if path == "." { field_from_message(&inner.to_string()) } else { path };
                Problem::invalid(field, format!("invalid request body: {inner}"))
            }
            _ => Problem::bad_request(format!("malformed JSON: {inner}")),
        }
    })
}

/// For errors at the top level ("missing field `k`"), the name between backticks.
fn field_from_message(msg: &str) -> String {
    let mut it = msg.split('`');
    match (it.next(), it.next()) {
        (Some(_), Some(name)) if !name.is_empty() => name.to_owned(),
        _ => "body".to_owned(),
    }
}

fn bytes_rejection(r: BytesRejection) -> Problem {
    if r.status() == StatusCode::PAYLOAD_TOO_LARGE {
        Problem::too_large(r.body_text())
    } else {
        Problem::bad_request(r.body_text())
    }
}

fn job_problem(e: JobError, state: &AppState) -> Problem {
    match e {
        JobError::Overloaded => Problem::overloaded(state.config.retry_after_secs),
        JobError::Cancelled => Problem::deadline(state.config.deadline.as_secs_f64()),
        JobError::Panicked => Problem::internal(),
    }
}

/// Runs `f` on the pool with a cancel flag that is set when this future is dropped.
async fn compute<T, F>(state: &AppState, f: F) -> Result<T, Problem>
where
    T: Send + 'static,
    F: FnOnce(&Cancel) -> T + Send + 'static,
{
    let cancel = Cancel::new();
    let _guard = cancel.guard();
    state.pool.run(cancel.clone(), f).await.map_err(|e| job_problem(e, state))
}

fn parse_id(field: &str, id: &str) -> Result<MeshId, Problem> {
    id.parse::<MeshId>().map_err(|_| {
        Problem::not_found(format!(
            "{field}: '{}' is not a mesh id (64 hex digits)",
            id.chars().take(80).collect::<String>()
        ))
        .with_field(field)
    })
}

fn stored(state: &AppState, field: &str, id: &str) -> Result<Arc<StoredMesh>, Problem> {
    let mid = parse_id(field, id)?;
    state.meshes.get(&mid).ok_or_else(|| {
        Problem::not_found(format!("{field}: no mesh with id {mid} (unknown or evicted)"))
            .with_field(field)
    })
}

fn basis_key(id: MeshId) -> BasisKey {
    BasisKey { mesh: id, mass: MassKind::Lumped, mollify: false }
}

fn check_k(state: &AppState, field: &str, k: usize, n: usize) -> Result<(), Problem> {
    let max = state.config.max_k.min(spectral::max_k(n));
    if k == 0 || k > max {
        return Err(Problem::invalid(
            field,
            format!("{field} = {k} is out of range: it must be between 1 and {max} here"),
        ));
    }
    Ok(())
}

/// The cached or computed basis of `m` with at least `k` pairs.
async fn basis_of(
    state: &AppState,
    m: &StoredMesh,
    k: usize,
    which: &'static str,
) -> Result<(Arc<SpectralBasis>, CacheStatus), Problem> {
    state.bases.get(&state.pool, m.mesh.clone(), basis_key(m.id), k, which).await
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
fn format_hint(
    explicit: Option<&str>,
    media_type: Option<&str>,
    file_name: Option<&str>,
    field: &str,
) -> Result<Option<Format>, Problem> {
    if let Some(f) = explicit {
        return f
            .parse::<Format>()
            .map(Some)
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
    if let Some(ext) = file_name.and_then(|n| n.rsplit_once('.')).map(|(_, e)| e) {
        if let Some(f) = Format::from_extension(ext) {
            return Ok(Some(f));
        }
    }
    Ok(None)
}

/// Parses and summarises an uploaded mesh on the pool.
async fn import(
    state: &AppState,
    bytes: Bytes,
    format: Option<Format>,
    field: &'static str,
) -> Result<StoredMesh, Problem> {
    let opts = mesh_options(state);
    compute(state, move |_| {
        let fmt = format.or_else(|| Format::sniff(&bytes));
        let m = mesh::parse(&bytes, fmt, &opts).map_err(|e| Problem::from_mesh_error(field, &e))?;
        Ok(StoredMesh::new(m, fmt.unwrap_or(Format::Off)))
    })
    .await?
}

fn matrix(m: MatRef<'_, f64>, direction: Option<&str>) -> Matrix {
    let data = (0..m.nrows()).flat_map(|i| (0..m.ncols()).map(move |j| m[(i, j)])).collect();
    Matrix {
        rows: m.nrows(),
        cols: m.ncols(),
        order: "row-major".into(),
        direction: direction.map(str::to_owned),
        data,
    }
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// `Φ·sqrt(A)` restricted to the first `k` columns and `D/A`: the unit-area basis
/// (ALGORITHMS §1.1) in which the service's functional maps live.
fn unit_area(b: &SpectralBasis, k: usize) -> (Mat<f64>, Vec<f64>) {
    let a: f64 = b.mass.iter().sum();
    let s = a.sqrt();
    let phi = Mat::from_fn(b.eigenvectors.nrows(), k, |i, j| b.eigenvectors[(i, j)] * s);
    (phi, b.mass.iter().map(|m| m / a).collect())
}

fn check_landmarks(spec: &DescriptorSpec, nx: usize, ny: usize) -> Result<(), Problem> {
    for (i, p) in spec.landmarks.iter().enumerate() {
        for (side, v, n) in [(0, p[0], nx), (1, p[1], ny)] {
            if v >= n {
                let which = if side == 0 { "source" } else { "target" };
                return Err(Problem::invalid(
                    format!("descriptors.landmarks[{i}][{side}]"),
                    format!(
                        "landmark {i}: {which} vertex {v} is out of range (the {which} has {n} vertices)"
                    ),
                ));
            }
        }
    }
    if spec.count == 0 || spec.count > 1000 {
        return Err(Problem::invalid(
            "descriptors.count",
            format!("descriptors.count = {} must be between 1 and 1000", spec.count),
        ));
    }
    Ok(())
}

/// Descriptor coefficients `A` (k×q) and `B` (k×q) in the unit-area bases, as the pipeline
/// builds them: fields on the first `k` pairs, D-normalised per shape, zero columns dropped on
/// both, projected.
fn coefficients(
    (mx, bx): (&TriMesh, &SpectralBasis),
    (my, by): (&TriMesh, &SpectralBasis),
    k: usize,
    spec: &DescriptorSpec,
) -> Result<(Mat<f64>, Mat<f64>), Problem> {
    let err = |e: descriptors::DescriptorError| Problem::invalid("descriptors", e.to_string());
    let field = |mesh: &TriMesh, b: &SpectralBasis, lm: &[usize]| -> Result<Mat<f64>, Problem> {
        let mut f = match spec.kind {
            DescriptorKind::Wks => descriptors::wks(
                b,
                &WksOptions { num_e: spec.count, k: Some(k), ..WksOptions::default() },
            )
            .map_err(err)?,
            DescriptorKind::Hks => descriptors::hks(
                b,
                &HksOptions { num_t: spec.count, k: Some(k), ..HksOptions::default() },
            )
            .map_err(err)?,
            DescriptorKind::Shot => shot::shot(mesh, &ShotOptions::default())
                .map_err(|e| Problem::invalid("descriptors", e.to_string()))?,
        };
        if !lm.is_empty() {
            let l = match spec.kind {
                DescriptorKind::Wks | DescriptorKind::Shot => descriptors::landmark_wks(
                    b,
                    lm,
                    &WksOptions { k: Some(k), ..WksOptions::landmarks() },
                ),
                DescriptorKind::Hks => descriptors::landmark_hks(
                    b,
                    lm,
                    &HksOptions { k: Some(k), ..HksOptions::landmarks() },
                ),
            }
            .map_err(err)?;
            let q = f.ncols();
            f = Mat::from_fn(f.nrows(), q + l.ncols(), |i, j| {
                if j < q { f[(i, j)] } else { l[(i, j - q)] }
            });
        }
        Ok(f)
    };
    let lx: Vec<usize> = spec.landmarks.iter().map(|p| p[0]).collect();
    let ly: Vec<usize> = spec.landmarks.iter().map(|p| p[1]).collect();
    let mut f = field(mx, bx, &lx)?;
    let mut g = field(my, by, &ly)?;
    descriptors::normalize_columns(f.as_mut(), &bx.mass).map_err(err)?;
    descriptors::normalize_columns(g.as_mut(), &by.mass).map_err(err)?;
    let kept =
        descriptors::drop_zero_columns(f.as_ref(), &bx.mass, g.as_ref(), &by.mass).map_err(err)?;
    if kept.kept.is_empty() {
        return Err(Problem::invalid("descriptors", "every descriptor column is zero"));
    }
    let (phi, mx) = unit_area(bx, k);
    let (psi, my) = unit_area(by, k);
    let a = descriptors::project(phi.as_ref(), &mx, kept.f.as_ref()).map_err(err)?;
    let b = descriptors::project(psi.as_ref(), &my, kept.g.as_ref()).map_err(err)?;
    Ok((a, b))
}

fn fmap_problem(e: fmap::FmapError) -> Problem {
    Problem::new(
        StatusCode::UNPROCESSABLE_ENTITY,
        "computation-failed",
        "Computation failed",
        format!("functional map: {e}"),
    )
}

/// Both bases of a request, fetched concurrently.
async fn pair_bases(
    state: &AppState,
    sx: &StoredMesh,
    sy: &StoredMesh,
    kx: usize,
    ky: usize,
) -> Result<((Arc<SpectralBasis>, CacheStatus), (Arc<SpectralBasis>, CacheStatus)), Problem> {
    tokio::try_join!(basis_of(state, sx, kx, "source"), basis_of(state, sy, ky, "target"))
}

/// What `/fmap` and `/cfm` share: both stored meshes, `k` checked against both, the
/// landmarks checked, and both bases (fetched concurrently).
struct PairSetup {
    sx: Arc<StoredMesh>,
    sy: Arc<StoredMesh>,
    bx: Arc<SpectralBasis>,
    by: Arc<SpectralBasis>,
    cache: PairCache,
}

async fn pair_setup(
    state: &AppState,
    source: &str,
    target: &str,
    k: usize,
    descriptors: &DescriptorSpec,
) -> Result<PairSetup, Problem> {
    let sx = stored(state, "source", source)?;
    let sy = stored(state, "target", target)?;
    check_k(state, "k", k, sx.mesh.n_vertices().min(sy.mesh.n_vertices()))?;
    check_landmarks(descriptors, sx.mesh.n_vertices(), sy.mesh.n_vertices())?;
    let ((bx, cx), (by, cy)) = pair_bases(state, &sx, &sy, k, k).await?;
    Ok(PairSetup { sx, sy, bx, by, cache: PairCache { source: cx, target: cy } })
}

// ---------------------------------------------------------------- meshes

/// Query of `POST /meshes`.
#[derive(Debug, serde::Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct UploadQuery {
    /// Mesh format (`off`, `ply`, `obj`); overrides the Content-Type. Omitted with a generic
    /// Content-Type (or none), the format is sniffed from the content.
    pub format: Option<String>,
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
        (status = 201, description = "Stored (the same content always gets the same id)", body = MeshInfo,
            headers(("location" = String, description = "/meshes/{id}"))),
        (status = 400, description = "Malformed query", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body larger than the limit", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Unknown format", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid mesh (names the face, vertex or line)", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "Overloaded", body = Problem, content_type = "application/problem+json"),
        (status = 504, description = "Deadline exceeded", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn upload_mesh(State(state): Shared, req: Request) -> Result<Response, Problem> {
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
    let m = import(&state, bytes, fmt, "body").await?;
    let m = state.meshes.insert(Arc::new(m));
    let loc = format!("/meshes/{}", m.info.id);
    let mut resp = (StatusCode::CREATED, Json(m.info.clone())).into_response();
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
        (status = 200, description = "The mesh", body = MeshInfo),
        (status = 404, description = "Unknown or evicted id", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn get_mesh(
    State(state): Shared,
    Path(id): Path<String>,
) -> Result<Json<MeshInfo>, Problem> {
    Ok(Json(stored(&state, "id", &id)?.info.clone()))
}

/// Removes a stored mesh (its cached bases stay until evicted).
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
pub async fn delete_mesh(
    State(state): Shared,
    Path(id): Path<String>,
) -> Result<StatusCode, Problem> {
    let mid = parse_id("id", &id)?;
    if state.meshes.remove(&mid) {
        Ok(StatusCode::NO_CONTENT)
    } else {
        Err(Problem::not_found(format!("id: no mesh with id {mid}")).with_field("id"))
    }
}

// ---------------------------------------------------------------- spectral

/// Eigenvalues (and optionally eigenvectors) of a stored mesh's Laplacian.
#[utoipa::path(
    post,
    path = "/spectrum",
    tag = "compute",
    request_body = SpectrumRequest,
    responses(
        (status = 200, description = "The eigenpairs; `cache` says whether the basis came from the cache", body = SpectrumResponse),
        (status = 400, description = "Malformed JSON", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "Unknown mesh id", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body larger than the limit", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Not JSON", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid parameter (names it)", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "Overloaded", body = Problem, content_type = "application/problem+json"),
        (status = 504, description = "Deadline exceeded", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn spectrum(
    State(state): Shared,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<SpectrumResponse>, Problem> {
    let t = Instant::now();
    let r: SpectrumRequest = parse_json(&headers, body)?;
    let m = stored(&state, "mesh", &r.mesh)?;
    check_k(&state, "k", r.k, m.mesh.n_vertices())?;
    let (b, cache) = basis_of(&state, &m, r.k, "mesh").await?;
    let k = r.k;
    Ok(Json(SpectrumResponse {
        mesh: m.info.id.clone(),
        k,
        eigenvalues: b.eigenvalues[..k].to_vec(),
        eigenvectors: r
            .eigenvectors
            .then(|| matrix(b.eigenvectors.as_ref().subcols(0, k), Some("row v = vertex v"))),
        n_components: b.n_components,
        cache,
        seconds: t.elapsed().as_secs_f64(),
    }))
}

/// A functional map `C1` (source → target coefficients) by a closed-form method.
#[utoipa::path(
    post,
    path = "/fmap",
    tag = "compute",
    request_body = FmapRequest,
    responses(
        (status = 200, description = "C1 with its shape and direction", body = FmapResponse),
        (status = 400, description = "Malformed JSON", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "Unknown mesh id", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body larger than the limit", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Not JSON", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid parameter (names it)", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "Overloaded", body = Problem, content_type = "application/problem+json"),
        (status = 504, description = "Deadline exceeded", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn fmap(
    State(state): Shared,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<FmapResponse>, Problem> {
    let t = Instant::now();
    let r: FmapRequest = parse_json(&headers, body)?;
    if !(r.mu.is_finite() && r.mu >= 0.0) {
        return Err(Problem::invalid("mu", format!("mu = {} must be finite and ≥ 0", r.mu)));
    }
    let PairSetup { sx, sy, bx, by, cache } =
        pair_setup(&state, &r.source, &r.target, r.k, &r.descriptors).await?;
    let (k, spec, method, mu) = (r.k, r.descriptors.clone(), r.method, r.mu);
    let (mx, my) = (sx.mesh.clone(), sy.mesh.clone());
    let (c1, q) = compute(&state, move |_| {
        let (a, b) = coefficients((&mx, &bx), (&my, &by), k, &spec)?;
        let c1 = match method {
            FmapMethod::LeastSquares => fmap::fm_least_squares(a.as_ref(), b.as_ref()),
            FmapMethod::Fm => {
                let ax: f64 = bx.mass.iter().sum();
                let ay: f64 = by.mass.iter().sum();
                let ux: Vec<f64> = bx.eigenvalues[..k].iter().map(|l| l * ax).collect();
                let uy: Vec<f64> = by.eigenvalues[..k].iter().map(|l| l * ay).collect();
                fmap::laplacian_mask(&ux, &uy)
                    .and_then(|m| fmap::fm_regularized(a.as_ref(), b.as_ref(), m.as_ref(), mu))
            }
        }
        .map_err(fmap_problem)?;
        Ok::<_, Problem>((c1, a.ncols()))
    })
    .await??;
    Ok(Json(FmapResponse {
        source: sx.info.id.clone(),
        target: sy.info.id.clone(),
        k,
        shape: [c1.nrows(), c1.ncols()],
        c1: matrix(c1.as_ref(), Some(crate::pipeline::report::C1_DIRECTION)),
        direction: "source_to_target".into(),
        descriptors: q,
        cache,
        seconds: t.elapsed().as_secs_f64(),
    }))
}

/// Coupled functional maps `C1`, `C2` (paper eq. 10).
#[utoipa::path(
    post,
    path = "/cfm",
    tag = "compute",
    request_body = CfmRequest,
    responses(
        (status = 200, description = "C1, C2 and diagnostics", body = CfmResponse),
        (status = 400, description = "Malformed JSON", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "Unknown mesh id", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body larger than the limit", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Not JSON", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid parameter (names it)", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "Overloaded", body = Problem, content_type = "application/problem+json"),
        (status = 504, description = "Deadline exceeded", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn cfm(
    State(state): Shared,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<CfmResponse>, Problem> {
    let t = Instant::now();
    let r: CfmRequest = parse_json(&headers, body)?;
    for (name, v) in [("mu1", r.mu1), ("mu2", r.mu2)] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(Problem::invalid(name, format!("{name} = {v} must be finite and ≥ 0")));
        }
    }
    if r.iterations == 0 || r.iterations > 100_000 {
        return Err(Problem::invalid(
            "iterations",
            format!("iterations = {} must be between 1 and 100000", r.iterations),
        ));
    }
    let PairSetup { sx, sy, bx, by, cache } =
        pair_setup(&state, &r.source, &r.target, r.k, &r.descriptors).await?;
    let k = r.k;
    let spec = r.descriptors.clone();
    let mut opts = fmap::CfmOptions { mu1: r.mu1, mu2: r.mu2, ..Default::default() };
    opts.optim.max_iter = r.iterations;
    let (mx, my) = (sx.mesh.clone(), sy.mesh.clone());
    let (res, q) = compute(&state, move |c| {
        let (a, b) = coefficients((&mx, &bx), (&my, &by), k, &spec)?;
        let res = fmap::cfm(a.as_ref(), b.as_ref(), &opts, &|| c.is_set()).map_err(fmap_problem)?;
        Ok::<_, Problem>((res, a.ncols()))
    })
    .await??;
    Ok(Json(CfmResponse {
        source: sx.info.id.clone(),
        target: sy.info.id.clone(),
        k,
        c1: matrix(res.c1.as_ref(), Some(crate::pipeline::report::C1_DIRECTION)),
        c2: matrix(res.c2.as_ref(), Some(crate::pipeline::report::C2_DIRECTION)),
        descriptors: q,
        diagnostics: CfmDiagnostics {
            iterations: res.iterations,
            evaluations: res.evaluations,
            objective: finite(res.objective),
            grad_norm: finite(res.grad_norm),
            coupling_residual: finite(res.coupling_residual),
            converged: res.converged,
        },
        cache,
        seconds: t.elapsed().as_secs_f64(),
    }))
}

/// The point map of a functional map.
#[utoipa::path(
    post,
    path = "/pointmap",
    tag = "compute",
    request_body = PointmapRequest,
    responses(
        (status = 200, description = "`target_to_source` (from C1) or `source_to_target` (from C2)", body = PointmapResponse),
        (status = 400, description = "Malformed JSON", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "Unknown mesh id", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body larger than the limit", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Not JSON", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid parameter (names it, e.g. map.data[12])", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "Overloaded", body = Problem, content_type = "application/problem+json"),
        (status = 504, description = "Deadline exceeded", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn pointmap(
    State(state): Shared,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<PointmapResponse>, Problem> {
    let t = Instant::now();
    let r: PointmapRequest = parse_json(&headers, body)?;
    let sx = stored(&state, "source", &r.source)?;
    let sy = stored(&state, "target", &r.target)?;
    let mm = &r.map;
    if mm.order != "row-major" {
        return Err(Problem::invalid("map.order", "only 'row-major' is supported"));
    }
    if mm.rows.checked_mul(mm.cols) != Some(mm.data.len()) {
        return Err(Problem::invalid(
            "map.data",
            format!(
                "map has {} entries, expected rows × cols = {} × {}",
                mm.data.len(),
                mm.rows,
                mm.cols
            ),
        ));
    }
    if let Some(i) = mm.data.iter().position(|x| !x.is_finite()) {
        return Err(Problem::invalid(format!("map.data[{i}]"), "entry is not finite"));
    }
    // C1 is k_Y×k_X, C2 is k_X×k_Y.
    let (kx, ky) = match r.direction {
        MapDirection::SourceToTarget => (mm.cols, mm.rows),
        MapDirection::TargetToSource => (mm.rows, mm.cols),
    };
    let (fx, fy) = match r.direction {
        MapDirection::SourceToTarget => ("map.cols", "map.rows"),
        MapDirection::TargetToSource => ("map.rows", "map.cols"),
    };
    check_k(&state, fx, kx, sx.mesh.n_vertices())?;
    check_k(&state, fy, ky, sy.mesh.n_vertices())?;
    let ((bx, cx), (by, cy)) = pair_bases(&state, &sx, &sy, kx, ky).await?;
    let (rows, cols) = (mm.rows, mm.cols);
    let data = r.map.data;
    let (dir, adjoint) = (r.direction, r.adjoint);
    let map = compute(&state, move |c| {
        let m = Mat::from_fn(rows, cols, |i, j| data[i * cols + j]);
        let (phi, _) = unit_area(&bx, kx);
        let (psi, _) = unit_area(&by, ky);
        let cancel = || c.is_set();
        match (dir, adjoint) {
            (MapDirection::SourceToTarget, false) => pointmap::pointmap_from_c1_cancellable(
                phi.as_ref(),
                psi.as_ref(),
                m.as_ref(),
                &cancel,
            ),
            (MapDirection::SourceToTarget, true) => {
                Some(pointmap::pointmap_from_c1_adjoint(phi.as_ref(), psi.as_ref(), m.as_ref()))
            }
            (MapDirection::TargetToSource, false) => pointmap::pointmap_from_c1_cancellable(
                psi.as_ref(),
                phi.as_ref(),
                m.as_ref(),
                &cancel,
            ),
            (MapDirection::TargetToSource, true) => {
                Some(pointmap::pointmap_from_c2_adjoint(phi.as_ref(), psi.as_ref(), m.as_ref()))
            }
        }
    })
    .await?
    .ok_or_else(|| Problem::deadline(state.config.deadline.as_secs_f64()))?;
    let (t2s, s2t) = match dir {
        MapDirection::SourceToTarget => (Some(map), None),
        MapDirection::TargetToSource => (None, Some(map)),
    };
    Ok(Json(PointmapResponse {
        source: sx.info.id.clone(),
        target: sy.info.id.clone(),
        target_to_source: t2s,
        source_to_target: s2t,
        cache: PairCache { source: cx, target: cy },
        seconds: t.elapsed().as_secs_f64(),
    }))
}

// ---------------------------------------------------------------- match

fn match_options(spec: &MatchOptionsSpec) -> MatchOptions {
    let mut o = MatchOptions::default();
    if let Some(k) = spec.k {
        o.k = k;
    }
    if let Some(k) = spec.k_init {
        o.k_init = k;
    }
    if let Some(m) = spec.method {
        o.method = match m {
            MatchMethod::Cfm => Method::Cfm,
            MatchMethod::Fm => Method::Fm,
            MatchMethod::Fmn => Method::Fmn,
        };
    }
    if let Some(d) = spec.descriptors {
        o.descriptors = match d {
            MatchDescriptors::Wks => Descriptors::Wks,
            MatchDescriptors::Hks => Descriptors::Hks,
            MatchDescriptors::Landmarks => Descriptors::Landmarks,
            MatchDescriptors::Shot => Descriptors::Shot,
        };
    }
    if let Some(r) = spec.refine {
        o.refine = match r {
            MatchRefine::None => Refinement::None,
            MatchRefine::Zoomout => Refinement::Zoomout,
            MatchRefine::Icp => Refinement::Icp,
        };
    }
    o.landmarks = spec.landmarks.iter().map(|p| (p[0], p[1])).collect();
    if let Some(t) = spec.retry_below {
        o.retry_below = t;
    }
    o
}

struct MatchInput {
    source: Arc<StoredMesh>,
    target: Arc<StoredMesh>,
    labels: (String, String),
    options: MatchOptionsSpec,
    read_seconds: f64,
}

async fn match_input_multipart(state: &AppState, req: Request) -> Result<MatchInput, Problem> {
    let mut mp = Multipart::from_request(req, &())
        .await
        .map_err(|e| Problem::bad_request(format!("multipart: {}", e.body_text())))?;
    let mut parts: [Option<(Bytes, Option<Format>, String)>; 2] = [None, None];
    let mut options = MatchOptionsSpec::default();
    let multipart_err = |e: axum::extract::multipart::MultipartError| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            Problem::too_large(format!("multipart: {}", e.body_text()))
        } else {
            Problem::bad_request(format!("multipart: {}", e.body_text()))
        }
    };
    while let Some(field) = mp.next_field().await.map_err(multipart_err)? {
        let name = field.name().unwrap_or("").to_owned();
        match name.as_str() {
            "source" | "target" => {
                let i = usize::from(name == "target");
                let which: &'static str = if i == 0 { "source" } else { "target" };
                let fmt = format_hint(None, field.content_type(), field.file_name(), which)?;
                let label = field.file_name().unwrap_or(which).to_owned();
                let bytes = field.bytes().await.map_err(multipart_err)?;
                parts[i] = Some((bytes, fmt, label));
            }
            "options" => {
                let bytes = field.bytes().await.map_err(multipart_err)?;
                let de = &mut serde_json::Deserializer::from_slice(&bytes);
                options = serde_path_to_error::deserialize(de).map_err(|e| {
                    let path = e.path().to_string();
                    let inner = e.into_inner();
                    match inner.classify() {
                        serde_json::error::Category::Data => {
                            let f = if path == "." {
                                field_from_message(&inner.to_string())
                            } else {
                                path
                            };
                            Problem::invalid(format!("options.{f}"), format!("options: {inner}"))
                        }
                        _ => Problem::bad_request(format!("options: malformed JSON: {inner}"))
                            .with_field("options"),
                    }
                })?;
            }
            other => {
                return Err(Problem::invalid(
                    other.to_owned(),
                    format!(
                        "unknown part '{}' (expected source, target, options)",
                        other.chars().take(64).collect::<String>()
                    ),
                ));
            }
        }
    }
    let t = Instant::now();
    let [Some(ps), Some(pt)] = parts else {
        let missing = if parts[0].is_none() { "source" } else { "target" };
        return Err(Problem::invalid(
            missing,
            format!("the multipart body has no '{missing}' part"),
        ));
    };
    let (ms, mt) =
        tokio::try_join!(import(state, ps.0, ps.1, "source"), import(state, pt.0, pt.1, "target"))?;
    Ok(MatchInput {
        source: Arc::new(ms),
        target: Arc::new(mt),
        labels: (ps.2, pt.2),
        options,
        read_seconds: t.elapsed().as_secs_f64(),
    })
}

/// Dense correspondence between two meshes: the object `cfm match` prints.
#[utoipa::path(
    post,
    path = "/match",
    tag = "compute",
    request_body(
        description = "Either multipart with parts `source`, `target` (mesh files) and optional `options` (JSON), or JSON naming two stored meshes.",
        content(
            (MatchMultipart = "multipart/form-data"),
            (MatchJsonRequest = "application/json"),
        )
    ),
    responses(
        (status = 200, description = "The match, as `cfm match` prints it. Header `x-cfm-basis-cache` says where the bases came from.", body = MatchResponse,
            headers(("x-cfm-basis-cache" = String, description = "e.g. `source=hit, target=miss`"))),
        (status = 400, description = "Malformed JSON or multipart", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "Unknown mesh id", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body larger than the limit", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Neither JSON nor multipart, or an unknown mesh format", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid mesh or parameter (names it)", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "Overloaded", body = Problem, content_type = "application/problem+json"),
        (status = 504, description = "Deadline exceeded", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn match_shapes(State(state): Shared, req: Request) -> Result<Response, Problem> {
    let t_start = Instant::now();
    let ct = req.headers().get(header::CONTENT_TYPE).and_then(|v| v.to_str().ok()).unwrap_or("");
    let input = if ct.trim_start().to_ascii_lowercase().starts_with("multipart/form-data") {
        match_input_multipart(&state, req).await?
    } else {
        let headers = req.headers().clone();
        let body = Bytes::from_request(req, &()).await;
        let r: MatchJsonRequest = parse_json(&headers, body)?;
        let s = stored(&state, "source", &r.source)?;
        let t = stored(&state, "target", &r.target)?;
        MatchInput {
            labels: (s.info.id.clone(), t.info.id.clone()),
            source: s,
            target: t,
            options: r.options,
            read_seconds: 0.0,
        }
    };
    let opts = match_options(&input.options);
    let n = input.source.mesh.n_vertices().min(input.target.mesh.n_vertices());
    let kmax = state.config.max_k.min(spectral::max_k(n));
    if opts.k_init < 2 || opts.k_init > opts.k || opts.k > kmax {
        return Err(Problem::invalid(
            if opts.k > kmax { "options.k" } else { "options.k_init" },
            format!(
                "invalid basis sizes: k_init = {}, k = {} (need 2 ≤ k_init ≤ k ≤ {kmax})",
                opts.k_init, opts.k
            ),
        ));
    }
    for (i, &(s, t)) in opts.landmarks.iter().enumerate() {
        for (side, v, n) in
            [(0, s, input.source.mesh.n_vertices()), (1, t, input.target.mesh.n_vertices())]
        {
            if v >= n {
                return Err(Problem::invalid(
                    format!("options.landmarks[{i}][{side}]"),
                    format!("landmark {i}: vertex {v} is out of range ({n} vertices)"),
                ));
            }
        }
    }
    let t = Instant::now();
    let ((bx, cx), (by, cy)) =
        pair_bases(&state, &input.source, &input.target, opts.k, opts.k).await?;
    let t_bases = t.elapsed().as_secs_f64();
    let (src, tgt) = (input.source.clone(), input.target.clone());
    let o2 = opts.clone();
    let r = compute(&state, move |c| {
        pipeline::match_bases(&src.mesh, &tgt.mesh, &bx, &by, &o2, &|| c.is_set())
    })
    .await?
    .map_err(|e| match e {
        pipeline::MatchError::Cancelled => Problem::deadline(state.config.deadline.as_secs_f64()),
        pipeline::MatchError::InvalidK { .. } => Problem::invalid("options.k", e.to_string()),
        pipeline::MatchError::LandmarkOutOfRange { .. } => {
            Problem::invalid("options.landmarks", e.to_string())
        }
        e => basis_problem("match", &e),
    })?;
    let mut seconds = serde_json::Map::new();
    seconds.insert("read".into(), json!(input.read_seconds));
    seconds.insert("eigenbases".into(), json!(t_bases));
    seconds.insert("total".into(), json!(t_start.elapsed().as_secs_f64()));
    let out = crate::pipeline::report::match_json(
        &input.labels.0,
        &input.labels.1,
        input.source.mesh.n_vertices(),
        input.target.mesh.n_vertices(),
        &opts,
        &r,
        seconds,
    );
    let mut resp = Json(out).into_response();
    let tag = |c: CacheStatus| match c {
        CacheStatus::Hit => "hit",
        CacheStatus::Miss => "miss",
        CacheStatus::Shared => "shared",
        CacheStatus::Tier => "tier",
    };
    if let Ok(v) = HeaderValue::from_str(&format!("source={}, target={}", tag(cx), tag(cy))) {
        resp.headers_mut().insert("x-cfm-basis-cache", v);
    }
    Ok(resp)
}

// ---------------------------------------------------------------- probes

/// Liveness: the process answers.
#[utoipa::path(get, path = "/healthz", tag = "probes",
    responses((status = 200, description = "Alive", body = Health)))]
pub async fn healthz(State(state): Shared) -> Json<Health> {
    Json(Health {
        status: "ok".into(),
        queue_depth: state.pool.queued(),
        running: state.pool.stats().running.load(std::sync::atomic::Ordering::SeqCst),
    })
}

/// Readiness: 200 while the compute queue has room, 503 when it is full.
#[utoipa::path(get, path = "/readyz", tag = "probes",
    responses(
        (status = 200, description = "Ready", body = Health),
        (status = 503, description = "The compute queue is full", body = Health),
    ))]
pub async fn readyz(State(state): Shared) -> Response {
    let full = state.pool.is_full();
    let h = Health {
        status: if full { "overloaded" } else { "ready" }.into(),
        queue_depth: state.pool.queued(),
        running: state.pool.stats().running.load(std::sync::atomic::Ordering::SeqCst),
    };
    let code = if full { StatusCode::SERVICE_UNAVAILABLE } else { StatusCode::OK };
    (code, Json(h)).into_response()
}

/// Prometheus metrics (text format 0.0.4).
#[utoipa::path(get, path = "/metrics", tag = "probes",
    responses((status = 200, description = "Requests and latencies by route and status, queue depth, running jobs, cache hits/misses/bytes", body = String, content_type = "text/plain")))]
pub async fn metrics(State(state): Shared) -> Response {
    let text = super::metrics::render(&state);
    ([(header::CONTENT_TYPE, "text/plain; version=0.0.4; charset=utf-8")], text).into_response()
}

/// This OpenAPI document, as JSON.
#[utoipa::path(get, path = "/openapi.json", tag = "probes",
    responses((status = 200, description = "The OpenAPI 3.1 document", body = Object)))]
pub async fn openapi_json(State(state): Shared) -> Response {
    ([(header::CONTENT_TYPE, "application/json")], state.openapi_json.clone()).into_response()
}

/// This OpenAPI document, as YAML (the committed openapi/openapi.yaml).
#[utoipa::path(get, path = "/openapi.yaml", tag = "probes",
    responses((status = 200, description = "The OpenAPI 3.1 document", body = String, content_type = "application/yaml")))]
pub async fn openapi_yaml() -> Response {
    ([(header::CONTENT_TYPE, "application/yaml")], super::OPENAPI_YAML).into_response()
}
