//! `cfm match SOURCE TARGET ...` and `cfm eval SOURCE TRUTH MAP.json`.

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use cfm::eval::{self, CurveOptions};
use cfm::fmap;
use cfm::geodesic::GeodesicError;
use cfm::mesh::{self, MeshOptions};
use cfm::pipeline::report::Matrix;
use cfm::pipeline::{
    self, DescriptorOptions, Descriptors, MatchOptions, Method, ProxyPlan, Refinement,
    SampleSchedule, ZoomOutPlan,
};
use cfm::spectral::laplacian::{Laplacian, LaplacianOptions};
use faer::Mat;
use serde_json::{Value, json};

#[derive(Debug, clap::Args)]
pub struct MatchArgs {
    /// Source mesh X (OFF, PLY or OBJ).
    source: PathBuf,
    /// Target mesh Y.
    target: PathBuf,
    /// Initial-map method.
    #[arg(long, value_enum, default_value = "fm")]
    method: MethodArg,
    /// Final basis size (ZoomOut target).
    #[arg(long, default_value_t = 100)]
    k: usize,
    /// Basis size of the initial maps.
    #[arg(long, default_value_t = 20)]
    k_init: usize,
    /// Descriptors: WKS, HKS, landmark kernels only, or SHOT; landmark wave kernels are
    /// added when --landmarks is given.
    #[arg(long, value_enum, default_value = "wks")]
    descriptors: DescriptorArg,
    /// SHOT cosine bins nb (`--descriptors shot`): 32·(nb + 1) columns (9 → 320, 10 → 352).
    #[arg(long, default_value_t = 10)]
    shot_bins: usize,
    /// SHOT support radius relative to √(total area).
    #[arg(long, default_value_t = 0.05)]
    shot_radius: f64,
    /// Landmark file: one `source_vertex target_vertex` pair per line (0-based).
    #[arg(long)]
    landmarks: Option<PathBuf>,
    /// Refinement of the initial maps.
    #[arg(long, value_enum, default_value = "zoomout")]
    refine: RefineArg,
    /// Weight of the orientation-preserving term of `--method fm` (and of the oriented FM
    /// start of `--method cfm`), relative to the other terms at C = I; 0 switches it off.
    #[arg(long, default_value_t = 1.0)]
    w_orient: f64,
    /// Relative weights `descr,lap,dcomm` of the FM energy (pyFM 1.3.1 normalisation).
    #[arg(long, value_delimiter = ',', default_values_t = [0.1, 0.001, 1.0])]
    fm_weights: Vec<f64>,
    /// Keep every n-th WKS/HKS column (pyFM's `subsample_step`).
    #[arg(long, default_value_t = 5)]
    descr_step: usize,
    /// `--refine zoomout`: ZoomOut on this many farthest-point samples per shape; 0 = full
    /// resolution at every iteration.
    #[arg(long, default_value_t = 2000)]
    zoomout_samples: usize,
    /// `--refine zoomout`: size increase per iteration.
    #[arg(long, default_value_t = 1)]
    zoomout_step: usize,
    /// `--refine zoomout` with `--method fm`: full-resolution iterations at the final size
    /// after the ZoomOut.
    #[arg(long, default_value_t = 1)]
    zoomout_full_iters: usize,
    /// `--refine zoomout` with samples: which samples the iterations use. `all` at every
    /// size (the default); `growing`, a leading part that grows with the size (all of them in
    /// the last eighth); `both`, the two from the same initial map to three quarters
    /// of the sizes, `growing` going on only when its scores on the samples are better on
    /// all four (`diagnostics.schedules`; with `--method fm` and the retry on, else `all`).
    #[arg(long, value_enum, default_value_t = ScheduleArg::All)]
    zoomout_schedule: ScheduleArg,
    /// `--refine zoomout` with samples: bijective ZoomOut of both directions from size
    /// K_START on (with `--method fm` from C1 and its converse, otherwise from C1 and C2), as `K_START,STEP,FINAL_ITERS,FULL_ITERS` (see
    /// `BijectivePlan`); `off` for none.
    #[arg(long, default_value = "off")]
    bijective: String,
    /// Eigenpairs the spectral descriptors are computed from (0 = all k).
    #[arg(long, default_value_t = 0)]
    descr_k: usize,
    /// Orientation retry: when the orientation score of the map a quarter of the way through
    /// the ZoomOut is below this, also run that far from descriptors on half the eigenpairs
    /// and (for a negative score) from the map composed with the source's reflective
    /// self-map, and finish the best-oriented one; −1 turns it off.
    #[arg(long, default_value_t = 0.5, allow_hyphen_values = true)]
    retry_below: f64,
    /// For `--method cfm`: start from the oriented FM maps (true) or from CFM's own default
    /// start (false).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    cfm_init_oriented: bool,
    /// Meshes with more vertices than this are matched through a coarse proxy of
    /// `--proxy-vertices` vertices (quadric edge collapses; the point maps are lifted to every
    /// vertex); 0 = never.
    #[arg(long, default_value_t = ProxyPlan::default().above)]
    proxy_above: usize,
    /// Vertices of a proxy (at least 4).
    #[arg(long, default_value_t = ProxyPlan::default().vertices)]
    proxy_vertices: usize,
    /// Threads of faer's parallel kernels (0 = all cores). The default is 1: faer's split of
    /// the pipeline's many small products and factorisations was measured slower than one
    /// thread (bench/MATCH.md). Independent coarse tasks run on two threads either way: the
    /// two eigenbases, the two farthest-point samplings, the two halves of every ZoomOut
    /// search and the two final point-map searches.
    #[arg(long, default_value_t = 1)]
    threads: usize,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum MethodArg {
    Cfm,
    Fm,
    FmReg,
    Fmn,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum DescriptorArg {
    Wks,
    Hks,
    Landmarks,
    /// SHOT (extrinsic, 352 columns with the default 10 cosine bins; radius 0.05·√area).
    Shot,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum ScheduleArg {
    All,
    Growing,
    Both,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum RefineArg {
    None,
    Zoomout,
    Icp,
}

/// Parses a landmark file: `source target` per line, 0-based; blank lines and `#` comments
/// are skipped. An empty list is an error.
fn read_landmarks(path: &PathBuf) -> Result<Vec<(usize, usize)>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let toks: Vec<&str> = line.split_whitespace().collect();
        let parse = |t: &str| {
            t.parse::<usize>().map_err(|_| {
                format!("{}: line {}: '{t}' is not a vertex index", path.display(), i + 1)
            })
        };
        if toks.len() != 2 {
            return Err(format!(
                "{}: line {}: expected 'source_vertex target_vertex', found {} fields",
                path.display(),
                i + 1,
                toks.len()
            ));
        }
        out.push((parse(toks[0])?, parse(toks[1])?));
    }
    if out.is_empty() {
        return Err(format!("{}: the landmark file has no landmarks", path.display()));
    }
    Ok(out)
}

/// `off` or `K_START,STEP,FINAL_ITERS,FULL_ITERS`.
fn parse_bijective(s: &str) -> Result<Option<cfm::pipeline::BijectivePlan>, String> {
    if s == "off" {
        return Ok(None);
    }
    let v: Vec<usize> = s
        .split(',')
        .map(|t| t.trim().parse::<usize>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("--bijective: '{s}' is not 'off' or four counts"))?;
    match v[..] {
        [k_start, step, final_iters, full_iters] => {
            Ok(Some(cfm::pipeline::BijectivePlan { k_start, step, final_iters, full_iters }))
        }
        _ => Err(format!("--bijective: '{s}' is not 'off' or four counts")),
    }
}

pub fn run_match(a: MatchArgs, progress: &super::progress::Spinner) -> Result<(), String> {
    let t_start = Instant::now();
    super::parallelism(a.threads);
    let t = Instant::now();
    progress.stage("reading the meshes");
    let mopts = MeshOptions::default();
    let src =
        mesh::read(&a.source, None, &mopts).map_err(|e| format!("{}: {e}", a.source.display()))?;
    let tgt =
        mesh::read(&a.target, None, &mopts).map_err(|e| format!("{}: {e}", a.target.display()))?;
    let t_read = t.elapsed().as_secs_f64();
    let landmarks = match (&a.landmarks, a.descriptors) {
        (Some(p), _) => read_landmarks(p)?,
        (None, DescriptorArg::Landmarks) => {
            return Err("--descriptors landmarks needs --landmarks FILE".into());
        }
        (None, _) => Vec::new(),
    };
    let refine = match a.refine {
        RefineArg::None => Refinement::None,
        RefineArg::Zoomout => Refinement::ZoomOut(ZoomOutPlan {
            samples: (a.zoomout_samples > 0).then_some(a.zoomout_samples),
            step: a.zoomout_step,
            full_iters: a.zoomout_full_iters,
            bijective: parse_bijective(&a.bijective)?,
            schedule: match a.zoomout_schedule {
                ScheduleArg::All => SampleSchedule::All,
                ScheduleArg::Growing => SampleSchedule::Growing,
                ScheduleArg::Both => SampleSchedule::Both,
            },
        }),
        RefineArg::Icp => Refinement::Icp(Default::default()),
    };
    let descriptors = DescriptorOptions {
        family: match a.descriptors {
            DescriptorArg::Wks => Descriptors::Wks,
            DescriptorArg::Hks => Descriptors::Hks,
            DescriptorArg::Landmarks => Descriptors::Landmarks,
            DescriptorArg::Shot => Descriptors::Shot,
        },
        step: a.descr_step,
        band: (a.descr_k > 0).then_some(a.descr_k),
        shot: cfm::descriptors::shot::ShotOptions {
            bins: a.shot_bins,
            radius_rel: a.shot_radius,
            ..Default::default()
        },
        user_fields: None,
    };
    let opts = MatchOptions {
        k: a.k,
        k_init: a.k_init,
        method: match a.method {
            MethodArg::Cfm => Method::Cfm,
            MethodArg::Fm => Method::Fm,
            MethodArg::FmReg => Method::FmReg,
            MethodArg::Fmn => Method::Fmn,
        },
        descriptors,
        refine,
        // Scores are at least −1, so a threshold of −1 or less never fires.
        retry_below: (a.retry_below > -1.0).then_some(a.retry_below),
        cfm_init_oriented: a.cfm_init_oriented,
        landmarks,
        proxy: ProxyPlan {
            above: if a.proxy_above == 0 { usize::MAX } else { a.proxy_above },
            vertices: a.proxy_vertices,
        },
        ..Default::default()
    };
    if a.proxy_vertices < 4 {
        return Err(format!("--proxy-vertices needs at least 4, got {}", a.proxy_vertices));
    }
    if a.retry_below.is_nan() {
        return Err("--retry-below needs a number (−1 or less turns the retry off), got NaN".into());
    }
    if a.fm_weights.len() != 3 || a.fm_weights.iter().any(|w| w.is_nan() || *w < 0.0) {
        return Err(format!(
            "--fm-weights needs three non-negative numbers descr,lap,dcomm, got {:?}",
            a.fm_weights
        ));
    }
    let mut opts = opts;
    opts.pyfm.w_orient = a.w_orient;
    opts.pyfm.w_descr = a.fm_weights[0];
    opts.pyfm.w_lap = a.fm_weights[1];
    opts.pyfm.w_dcomm = a.fm_weights[2];
    let r = pipeline::match_shapes(&src, &tgt, &opts, None).map_err(|e| e.to_string())?;
    let out = cfm::pipeline::report::MatchReport::new(
        &a.source.display().to_string(),
        &a.target.display().to_string(),
        &opts,
        r,
        &[("read", t_read), ("total", t_start.elapsed().as_secs_f64())],
    );
    print_json(&out)
}

fn print_json(v: &impl serde::Serialize) -> Result<(), String> {
    let mut stdout = std::io::stdout().lock();
    serde_json::to_writer(&mut stdout, v).map_err(|e| e.to_string())?;
    writeln!(stdout).map_err(|e| e.to_string())
}

#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Source mesh X (the errors are geodesic distances on it).
    source: PathBuf,
    /// Ground truth: lines `target_vertex source_vertex`, or one source vertex per target line.
    truth: PathBuf,
    /// Output of `cfm match` (its `target_to_source` is evaluated), or any JSON object with a
    /// `target_to_source` array and optionally `source_to_target`, `c1` and `c2`.
    map: PathBuf,
    /// Largest threshold of the curve, in units of sqrt(area).
    #[arg(long, default_value_t = 0.25)]
    t_max: f64,
    /// Target mesh Y (as given to `cfm match`): also report `orientation`, `coverage_area`,
    /// `round_trip_within_0_01` (with `source_to_target`) and `coupling_residual` (with `c1`
    /// and `c2`).
    #[arg(long)]
    target: Option<PathBuf>,
    /// Evaluate about this many truth rows, evenly spaced in the file (every ⌈rows/N⌉-th row;
    /// 0 = all): one heat solve per distinct source vertex of the rows is what a large mesh
    /// pays for.
    #[arg(long, default_value_t = 0)]
    rows: usize,
}

/// The vertex-index array `map[key]`: `None` when the key is absent or null, an error when it
/// is something else or an entry is not a `u32`.
pub(super) fn index_array(
    map: &Value,
    key: &str,
    path: &std::path::Path,
) -> Result<Option<Vec<u32>>, String> {
    let v = &map[key];
    if v.is_null() {
        return Ok(None);
    }
    let arr = v.as_array().ok_or_else(|| format!("{}: '{key}' is not an array", path.display()))?;
    arr.iter()
        .enumerate()
        .map(|(i, v)| {
            v.as_u64()
                .and_then(|x| u32::try_from(x).ok())
                .ok_or_else(|| format!("{}: {key}[{i}] is not a vertex index", path.display()))
        })
        .collect::<Result<_, _>>()
        .map(Some)
}

/// Checks the point map `key` of the map file `path`, from the shape `from` to the shape `to`
/// (`"source"`, `"target"`): one entry per `from` vertex when `n_from` is known, each a
/// vertex of `to` (`n_to` vertices).
pub(super) fn check_point_map(
    path: &std::path::Path,
    key: &str,
    map: &[u32],
    (from, n_from): (&str, Option<usize>),
    (to, n_to): (&str, usize),
) -> Result<(), String> {
    let p = path.display();
    if let Some(n) = n_from
        && map.len() != n
    {
        return Err(format!(
            "{p}: {key} has {} entries, but the {from} has {n} vertices",
            map.len()
        ));
    }
    if let Some(&bad) = map.iter().find(|&&v| v as usize >= n_to) {
        return Err(format!(
            "{p}: {key} refers to {to} vertex {bad}, but the {to} has {n_to} vertices"
        ));
    }
    Ok(())
}

/// The matrix `map[key]` in the layout of `cfm match` (`{rows, cols, order, data}`, see
/// `pipeline::report::Matrix`): `None` when the key is absent or null.
fn matrix(map: &Value, key: &str, path: &std::path::Path) -> Result<Option<Mat<f64>>, String> {
    let v = &map[key];
    if v.is_null() {
        return Ok(None);
    }
    let m: Matrix = serde_json::from_value(v.clone()).map_err(|e| {
        format!("{}: '{key}' is not a matrix {{rows, cols, data}}: {e}", path.display())
    })?;
    if m.order != "row-major" || m.rows.checked_mul(m.cols) != Some(m.data.len()) {
        return Err(format!(
            "{}: '{key}' needs {} × {} row-major entries, has {} ({})",
            path.display(),
            m.rows,
            m.cols,
            m.data.len(),
            m.order
        ));
    }
    Ok(Some(Mat::from_fn(m.rows, m.cols, |i, j| m.data[i * m.cols + j])))
}

pub fn run_eval(a: EvalArgs) -> Result<(), String> {
    let mopts = MeshOptions::default();
    let src =
        mesh::read(&a.source, None, &mopts).map_err(|e| format!("{}: {e}", a.source.display()))?;
    let map_text =
        std::fs::read_to_string(&a.map).map_err(|e| format!("{}: {e}", a.map.display()))?;
    let map: Value =
        serde_json::from_str(&map_text).map_err(|e| format!("{}: {e}", a.map.display()))?;
    let t2s = index_array(&map, "target_to_source", &a.map)?
        .ok_or_else(|| format!("{}: no 'target_to_source' array", a.map.display()))?;
    check_point_map(
        &a.map,
        "target_to_source",
        &t2s,
        ("target", None),
        ("source", src.n_vertices()),
    )?;
    let truth_text =
        std::fs::read_to_string(&a.truth).map_err(|e| format!("{}: {e}", a.truth.display()))?;
    let truth = eval::parse_truth(&truth_text, t2s.len(), src.n_vertices())
        .map_err(|e| format!("{}: {e}", a.truth.display()))?;
    let truth = eval::thin_rows(truth, a.rows);
    let curve = CurveOptions { t_max: a.t_max, steps: 101 };
    let ev =
        eval::evaluate_map(&src, &t2s, &truth, &curve, &|| false).map_err(|e| e.to_string())?;
    let mut out = json!({
        "n_truth_rows": truth.len(),
        "mean_error": ev.mean,
        "auc": ev.auc,
        "t_max": a.t_max,
        "thresholds": ev.thresholds,
        "curve": ev.curve,
        "coverage": eval::coverage_vertices(&t2s, src.n_vertices()),
        "distance": "heat-method geodesic on the source / sqrt(source area)",
    });
    if let Some(target) = &a.target {
        let tgt =
            mesh::read(target, None, &mopts).map_err(|e| format!("{}: {e}", target.display()))?;
        let lap = Laplacian::new(&src, &LaplacianOptions::default())
            .map_err(|e| GeodesicError::from(e).to_string())?;
        let extra = target_fields(&a.map, &map, &src, &tgt, &t2s, &lap.mass)?;
        if let (Some(o), Value::Object(extra)) = (out.as_object_mut(), extra) {
            o.extend(extra);
        }
    }
    print_json(&out)
}

/// The fields of `cfm eval --target`: `orientation` and `coverage_area` of `t2s`, and, when
/// `map` has their inputs, `round_trip_within_0_01` and `coupling_residual` (else `null`).
/// `mass_x`: the lumped masses of the source.
fn target_fields(
    path: &std::path::Path,
    map: &Value,
    src: &mesh::TriMesh,
    tgt: &mesh::TriMesh,
    t2s: &[u32],
    mass_x: &[f64],
) -> Result<Value, String> {
    let (nx, ny) = (src.n_vertices(), tgt.n_vertices());
    check_point_map(path, "target_to_source", t2s, ("target", Some(ny)), ("source", nx))?;
    let s2t = index_array(map, "source_to_target", path)?;
    if let Some(s2t) = &s2t {
        check_point_map(path, "source_to_target", s2t, ("source", Some(nx)), ("target", ny))?;
    }
    let round_trip = match &s2t {
        Some(s2t) => Some(
            eval::round_trip_share(tgt, t2s, s2t, 0.01 * tgt.total_area().sqrt())
                .map_err(|e| format!("{}: {e}", path.display()))?,
        ),
        None => None,
    };
    let coupling = match (matrix(map, "c1", path)?, matrix(map, "c2", path)?) {
        (Some(c1), Some(c2)) => {
            if c2.nrows() != c1.ncols() || c2.ncols() != c1.nrows() {
                return Err(format!(
                    "{}: c1 is {}×{} and c2 {}×{}; C2·C1 needs c1 k_Y×k_X and c2 k_X×k_Y",
                    path.display(),
                    c1.nrows(),
                    c1.ncols(),
                    c2.nrows(),
                    c2.ncols()
                ));
            }
            Some(fmap::coupling_residual(c1.as_ref(), c2.as_ref()))
        }
        _ => None,
    };
    let orientation = eval::orientation::map_orientation(src, tgt, t2s);
    Ok(json!({
        "orientation": orientation.is_finite().then_some(orientation),
        "coverage_area": eval::coverage_area(t2s, mass_x),
        "round_trip_within_0_01": round_trip,
        "round_trip_distance": "edge-graph distance on the target <= 0.01 sqrt(target area)",
        "coupling_residual": coupling.filter(|c| c.is_finite()),
        "coupling_residual_norm": "Frobenius: ||C2 C1 - I||_F",
    }))
}
