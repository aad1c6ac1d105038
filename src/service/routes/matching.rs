//! `POST /match`: the whole pipeline ([`pipeline::match_bases`]) on two uploads or two stored
//! meshes, answered with the [`MatchReport`] that `cfm match` prints. Meshes above the
//! server's proxy threshold ([`crate::service::ServiceConfig::proxy`]) are matched through
//! their proxies ([`pipeline::Proxies`]), as by `cfm match`.

use std::sync::Arc;
use std::time::Instant;

use axum::Json;
use axum::body::Bytes;
use axum::extract::{FromRequest, Multipart, Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::meshes::{format_hint, import};
use super::{BusyProblems, JsonRequest, Shared, compute, stored, strict};
use crate::mesh::Format;
use crate::pipeline::report::MatchReport;
use crate::pipeline::{self, Descriptors, MatchOptions, Method, Refinement};
use crate::service::AppState;
use crate::service::cache::CacheStatus;
use crate::service::problem::Problem;
use crate::service::store::StoredMesh;
use crate::spectral;

/// Initial-map method of `/match`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub(crate) enum MatchMethod {
    /// Coupled functional maps (paper eq. 10).
    Cfm,
    /// Functional maps with the pyFM-style energy and the orientation term (default).
    Fm,
    /// Functional map network of the two shapes.
    Fmn,
}

/// Descriptor family of `/match` (the pipeline's `--descriptors`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub(crate) enum MatchDescriptors {
    /// Wave kernel signature (default).
    Wks,
    /// Heat kernel signature.
    Hks,
    /// Landmark wave kernels only (needs landmarks).
    Landmarks,
    /// SHOT (extrinsic; breaks left/right symmetry).
    Shot,
}

/// Refinement of `/match`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub(crate) enum MatchRefine {
    /// None.
    None,
    /// ZoomOut from `k_init` to `k` (default).
    Zoomout,
    /// ICP at `k_init`.
    Icp,
}

/// Options of `/match`, with the defaults of `cfm match`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct MatchOptionsSpec {
    /// Initial-map method (default `fm`, as `cfm match`).
    pub method: Option<MatchMethod>,
    /// Final basis size (default 100); at least `k_init`, and at most the server's `max_k`
    /// (default 300) and the smaller mesh's vertex count − 1.
    #[schema(minimum = 2, maximum = 1000)]
    pub k: Option<usize>,
    /// Basis size of the initial maps (default 20); at most `k`.
    #[schema(minimum = 2, maximum = 1000)]
    pub k_init: Option<usize>,
    /// Descriptor family (default `wks`, as `cfm match`).
    pub descriptors: Option<MatchDescriptors>,
    /// Refinement (default `zoomout`).
    pub refine: Option<MatchRefine>,
    /// Landmark pairs `[source_vertex, target_vertex]` (0-based; each a vertex of its mesh).
    #[serde(default)]
    #[schema(schema_with = super::landmark_pairs)]
    pub landmarks: Vec<[usize; 2]>,
    /// Orientation retry threshold (default 0.5, as `cfm match --retry-below`): when the
    /// final map's orientation score is below it, the default pipeline also runs from
    /// descriptors on half the eigenpairs and, for a negative score, from the map composed
    /// with the source's reflective self-map, and keeps the best-oriented map. −1 turns it off.
    pub retry_below: Option<f64>,
}

/// `POST /match` with stored meshes.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct MatchJsonRequest {
    /// Id of the stored source mesh X.
    #[schema(pattern = "^[0-9a-fA-F]{64}$")]
    pub source: String,
    /// Id of the stored target mesh Y.
    #[schema(pattern = "^[0-9a-fA-F]{64}$")]
    pub target: String,
    /// Options.
    #[serde(default)]
    pub options: MatchOptionsSpec,
}

/// `POST /match` with uploads: parts `source` and `target` (mesh files, OFF, PLY or OBJ; the
/// format from the part's Content-Type, its file name, or sniffed) and an optional part
/// `options`, a JSON object. Each part at most once; no other parts.
#[derive(Debug, ToSchema)]
#[allow(dead_code)]
pub(crate) struct MatchMultipart {
    /// Source mesh file.
    #[schema(value_type = String, format = Binary, content_media_type = "application/octet-stream")]
    pub source: Vec<u8>,
    /// Target mesh file.
    #[schema(value_type = String, format = Binary, content_media_type = "application/octet-stream")]
    pub target: Vec<u8>,
    /// Options, a JSON object (as `options` of the JSON form; not `null`).
    #[schema(required = false)]
    pub options: MatchOptionsSpec,
}

/// The pipeline's options for `spec` (the defaults of `cfm match` where it says nothing).
pub(crate) fn match_options(spec: &MatchOptionsSpec) -> MatchOptions {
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
        o.descriptors.family = match d {
            MatchDescriptors::Wks => Descriptors::Wks,
            MatchDescriptors::Hks => Descriptors::Hks,
            MatchDescriptors::Landmarks => Descriptors::Landmarks,
            MatchDescriptors::Shot => Descriptors::Shot,
        };
    }
    if let Some(r) = spec.refine {
        o.refine = match r {
            MatchRefine::None => Refinement::None,
            MatchRefine::Zoomout => Refinement::ZoomOut(Default::default()),
            MatchRefine::Icp => Refinement::Icp(Default::default()),
        };
    }
    o.landmarks = spec.landmarks.iter().map(|p| (p[0], p[1])).collect();
    if let Some(t) = spec.retry_below {
        o.retry_below = Some(t);
    }
    o
}

/// `spec` with every option it leaves out set to its default (what a job's id is derived
/// from).
pub(crate) fn resolved(spec: &MatchOptionsSpec) -> MatchOptionsSpec {
    let o = match_options(spec);
    MatchOptionsSpec {
        method: Some(match o.method {
            Method::Cfm => MatchMethod::Cfm,
            Method::Fmn => MatchMethod::Fmn,
            // `/match` has no `fm-reg`; the default is `fm`.
            Method::Fm | Method::FmReg => MatchMethod::Fm,
        }),
        k: Some(o.k),
        k_init: Some(o.k_init),
        descriptors: Some(match o.descriptors.family {
            Descriptors::Wks => MatchDescriptors::Wks,
            Descriptors::Hks => MatchDescriptors::Hks,
            Descriptors::Landmarks => MatchDescriptors::Landmarks,
            Descriptors::Shot => MatchDescriptors::Shot,
        }),
        refine: Some(match o.refine {
            Refinement::None => MatchRefine::None,
            Refinement::ZoomOut(_) => MatchRefine::Zoomout,
            Refinement::Icp(_) => MatchRefine::Icp,
        }),
        landmarks: spec.landmarks.clone(),
        retry_below: Some(o.retry_below.unwrap_or(-1.0)),
    }
}

/// The checks of `/match` on `spec` for the pair `source`, `target` (422 naming the option).
pub(crate) fn check_spec(
    state: &AppState,
    spec: &MatchOptionsSpec,
    source: &StoredMesh,
    target: &StoredMesh,
) -> Result<(), Problem> {
    let mut opts = match_options(spec);
    opts.proxy = state.config.proxy;
    check_options(state, &opts, source, target)
}

/// 422 (naming the option) unless `2 ≤ k_init ≤ k ≤` the largest basis size and every
/// landmark is a vertex.
fn check_options(
    state: &AppState,
    opts: &MatchOptions,
    source: &StoredMesh,
    target: &StoredMesh,
) -> Result<(), Problem> {
    let (nx, ny) = (source.mesh.n_vertices(), target.mesh.n_vertices());
    let kmax = state.config.max_k.min(spectral::max_k(nx.min(ny)));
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
        for (side, v, n) in [(0, s, nx), (1, t, ny)] {
            if v >= n {
                return Err(Problem::invalid(
                    format!("options.landmarks[{i}][{side}]"),
                    format!("landmark {i}: vertex {v} is out of range ({n} vertices)"),
                ));
            }
        }
    }
    Ok(())
}

pub(crate) struct MatchInput {
    pub source: Arc<StoredMesh>,
    pub target: Arc<StoredMesh>,
    pub labels: (String, String),
    pub options: MatchOptionsSpec,
    pub read_seconds: f64,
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
    let mut seen_options = false;
    while let Some(field) = mp.next_field().await.map_err(multipart_err)? {
        let name = field.name().unwrap_or("").to_owned();
        let twice = |name: &str| {
            Problem::invalid(
                name.to_owned(),
                format!("{name}: the multipart body has this part more than once"),
            )
        };
        match name.as_str() {
            "source" | "target" => {
                let i = usize::from(name == "target");
                let which: &'static str = if i == 0 { "source" } else { "target" };
                if parts[i].is_some() {
                    return Err(twice(which));
                }
                let fmt = format_hint(None, field.content_type(), field.file_name(), which)?;
                let label = field.file_name().unwrap_or(which).to_owned();
                let bytes = field.bytes().await.map_err(multipart_err)?;
                parts[i] = Some((bytes, fmt, label));
            }
            "options" => {
                if seen_options {
                    return Err(twice("options"));
                }
                seen_options = true;
                let bytes = field.bytes().await.map_err(multipart_err)?;
                options = strict::parse(&bytes, &MatchOptionsSpec::name(), "options")
                    .map_err(|p| if p.status == 400 { p.at("options") } else { p })?;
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

/// Matches `input` as `/match` does (proxies above the server's threshold, cached bases, the
/// pipeline on the pool): the report and where the two bases came from. `t_start` is when
/// the request began (for `seconds.total`).
pub(crate) async fn match_pair(
    state: &AppState,
    input: MatchInput,
    t_start: Instant,
) -> Result<(MatchReport, (CacheStatus, CacheStatus)), Problem> {
    let mut opts = match_options(&input.options);
    opts.proxy = state.config.proxy;
    check_options(state, &opts, &input.source, &input.target)?;
    let t = Instant::now();
    // Meshes above the proxy threshold: their proxies (compute), whose bases are cached under
    // the proxies' own content hashes.
    let (nx, ny) = (input.source.mesh.n_vertices(), input.target.mesh.n_vertices());
    let proxies = if opts.proxy.applies(nx) || opts.proxy.applies(ny) {
        let (ms, mt, plan) = (input.source.mesh.clone(), input.target.mesh.clone(), opts.proxy);
        compute(state, move |_| pipeline::Proxies::new(&ms, &mt, &plan)).await??
    } else {
        pipeline::Proxies::default()
    };
    let working = |p: &Option<crate::mesh::simplify::Proxy>, m: &StoredMesh| match p {
        Some(p) => {
            let mesh = Arc::new(p.mesh.clone());
            let id = mesh.content_hash();
            (mesh, id)
        }
        None => (m.mesh.clone(), m.id),
    };
    let (ws, wt) =
        (working(&proxies.source, &input.source), working(&proxies.target, &input.target));
    let t_proxy = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let ((bx, cx), (by, cy)) = tokio::try_join!(
        state.bases.get(&state.pool, ws.0.clone(), pipeline::basis_key(ws.1), opts.k, "source"),
        state.bases.get(&state.pool, wt.0.clone(), pipeline::basis_key(wt.1), opts.k, "target"),
    )?;
    let t_bases = t.elapsed().as_secs_f64();
    let (src, tgt) = (input.source.clone(), input.target.clone());
    let o2 = proxies.working_options(&src.mesh, &tgt.mesh, &opts);
    let r = compute(state, move |c| {
        let r = pipeline::match_bases(&ws.0, &wt.0, &bx, &by, &o2, Some(&|| c.is_set()))?;
        Ok::<_, pipeline::MatchError>(proxies.lift(&src.mesh, &tgt.mesh, r))
    })
    .await??;
    let mut stages = vec![
        ("read", input.read_seconds),
        ("eigenbases", t_bases),
        ("total", t_start.elapsed().as_secs_f64()),
    ];
    if r.diagnostics.proxy.is_some() {
        stages.push(("proxy", t_proxy));
    }
    let report = MatchReport::new(&input.labels.0, &input.labels.1, &opts, r, &stages);
    Ok((report, (cx, cy)))
}

fn cache_tag(c: CacheStatus) -> &'static str {
    match c {
        CacheStatus::Hit => "hit",
        CacheStatus::Miss => "miss",
        CacheStatus::Shared => "shared",
        CacheStatus::Tier => "tier",
    }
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
        (status = 200, description = "The match, as `cfm match` prints it. Header `x-cfm-basis-cache` says where the bases came from.", body = MatchReport,
            headers(("x-cfm-basis-cache" = String, description = "e.g. `source=hit, target=miss`"))),
        (status = 400, description = "Malformed JSON or multipart", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "Unknown mesh id", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Neither JSON nor multipart, or an unknown mesh format", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid mesh or parameter (names it)", body = Problem, content_type = "application/problem+json"),
        BusyProblems,
    )
)]
pub(crate) async fn match_shapes(State(state): Shared, req: Request) -> Result<Response, Problem> {
    let t_start = Instant::now();
    let ct = req.headers().get(header::CONTENT_TYPE).and_then(|v| v.to_str().ok()).unwrap_or("");
    let input = if ct.trim_start().to_ascii_lowercase().starts_with("multipart/form-data") {
        match_input_multipart(&state, req).await?
    } else {
        let JsonRequest(_, r) = JsonRequest::<MatchJsonRequest>::from_request(req, &()).await?;
        let s = stored(&state, "source", &r.source).await?;
        let t = stored(&state, "target", &r.target).await?;
        MatchInput {
            labels: (s.info.id.clone(), t.info.id.clone()),
            source: s,
            target: t,
            options: r.options,
            read_seconds: 0.0,
        }
    };
    let (report, (cx, cy)) = match_pair(&state, input, t_start).await?;
    let mut resp = Json(report).into_response();
    let tags = format!("source={}, target={}", cache_tag(cx), cache_tag(cy));
    if let Ok(v) = HeaderValue::from_str(&tags) {
        resp.headers_mut().insert("x-cfm-basis-cache", v);
    }
    Ok(resp)
}
