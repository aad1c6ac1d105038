//! `cfm match SOURCE TARGET ...` and `cfm eval SOURCE TRUTH MAP.json`.

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use cfm::eval::{self, CurveOptions};
use cfm::geodesic::{HeatGeodesics, HeatOptions};
use cfm::mesh::{self, MeshOptions};
use cfm::pipeline::{
    self, DescriptorOptions, Descriptors, MatchOptions, Method, Refinement, ZoomOutPlan,
};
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
    /// Eigenpairs the spectral descriptors are computed from (0 = all k).
    #[arg(long, default_value_t = 0)]
    descr_k: usize,
    /// Orientation retry: when the final map's orientation score is below this, also run
    /// from descriptors on half the eigenpairs and (for a negative score) from the map
    /// composed with the source's reflective self-map, and keep the best-oriented map;
    /// −1 turns it off.
    #[arg(long, default_value_t = 0.5, allow_hyphen_values = true)]
    retry_below: f64,
    /// For `--method cfm`: start from the oriented FM maps (true) or from CFM's own default
    /// start (false).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    cfm_init_oriented: bool,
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

pub fn run_match(a: MatchArgs) -> Result<(), String> {
    let t_start = Instant::now();
    super::parallelism(a.threads);
    let t = Instant::now();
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
        ..Default::default()
    };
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
    /// Output of `cfm match` (its `target_to_source` is evaluated).
    map: PathBuf,
    /// Largest threshold of the curve, in units of sqrt(area).
    #[arg(long, default_value_t = 0.25)]
    t_max: f64,
}

pub fn run_eval(a: EvalArgs) -> Result<(), String> {
    let src = mesh::read(&a.source, None, &MeshOptions::default())
        .map_err(|e| format!("{}: {e}", a.source.display()))?;
    let map_text =
        std::fs::read_to_string(&a.map).map_err(|e| format!("{}: {e}", a.map.display()))?;
    let map: Value =
        serde_json::from_str(&map_text).map_err(|e| format!("{}: {e}", a.map.display()))?;
    let t2s: Vec<u32> = map["target_to_source"]
        .as_array()
        .ok_or_else(|| format!("{}: no 'target_to_source' array", a.map.display()))?
        .iter()
        .enumerate()
        .map(|(i, v)| {
            v.as_u64().and_then(|x| u32::try_from(x).ok()).ok_or_else(|| {
                format!("{}: target_to_source[{i}] is not a vertex index", a.map.display())
            })
        })
        .collect::<Result<_, _>>()?;
    if let Some(&bad) = t2s.iter().find(|&&x| x as usize >= src.n_vertices()) {
        return Err(format!(
            "{}: target_to_source refers to source vertex {bad}, but the source has {} vertices",
            a.map.display(),
            src.n_vertices()
        ));
    }
    let truth_text =
        std::fs::read_to_string(&a.truth).map_err(|e| format!("{}: {e}", a.truth.display()))?;
    let truth = eval::parse_truth(&truth_text, t2s.len(), src.n_vertices())
        .map_err(|e| format!("{}: {e}", a.truth.display()))?;
    let geo = HeatGeodesics::from_mesh(&src, &HeatOptions::default()).map_err(|e| e.to_string())?;
    let dist =
        |s: usize| geo.distances_from(&[s]).unwrap_or_else(|_| vec![f64::NAN; src.n_vertices()]);
    let scale = src.total_area().sqrt();
    let errors = eval::geodesic_errors(&t2s, &truth, &dist, scale).map_err(|e| e.to_string())?;
    let s = eval::summarize(&errors, &CurveOptions { t_max: a.t_max, steps: 101 });
    let out = json!({
        "n_truth_rows": truth.len(),
        "mean_error": s.mean,
        "auc": s.auc,
        "t_max": a.t_max,
        "thresholds": s.thresholds,
        "curve": s.curve,
        "coverage": eval::coverage_vertices(&t2s, src.n_vertices()),
        "distance": "heat-method geodesic on the source / sqrt(source area)",
    });
    print_json(&out)
}
