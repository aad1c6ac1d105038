//! The paper's Fig. 3 experiment (Eynard et al. 3DV 2016), reproducible from the command line
//! (`cfm experiment fig3`): accuracy of FM, FMN and CFM against the basis size k at a fixed
//! number q of Gaussian-blob descriptors.
//!
//! # Protocol (docs/MATH.md §3.4, §4.1, §5, §6, §8.1; the prototype settings of §5.5)
//! 1. **Pair.** Shape A is the source X, shape B the target Y. B's vertices are renumbered by a
//!    seeded permutation ([`crate::mesh::synthetic::permute`]) before anything else, and the ground
//!    truth rows `(b, a)` become `(perm[b], a)`, so nothing can profit from shared numbering.
//! 2. **Bases.** Default cotangent Laplacian and lumped mass per shape, `k_max` eigenpairs
//!    (the largest k of the sweep, the constant φ0 included); every k uses the first k pairs.
//!    All bases are used in their unit-area form ([`crate::spectral::UnitAreaBasis`]).
//! 3. **Landmarks.** `q` (default 50) farthest-point samples on X, seeded at vertex 0, among the
//!    X vertices that appear in the ground truth (every vertex for the dense pairs); each
//!    landmark's image on Y is the first ground-truth row that names it. Sampling is Euclidean
//!    by default (what the prototype of §5.5 did) or geodesic (heat method, §3.4's choice).
//!    This is the paper's "blobs centred at q = 50 corresponding vertices": the landmarks come
//!    from the source, the correspondence from the ground truth.
//! 4. **Descriptors.** Geodesic Gaussian blobs `exp(−d²/(2σ_b²))` (heat-method distances on the
//!    unit-area shape), each column D-normalised on its own shape, projected on the first k
//!    eigenvectors: `A` (k×q) on X, `B` (k×q) on Y. The data never change with k.
//! 5. **Maps.** One per [`Method`]; π_YX is R1 from C1 (§7.1) for every method, π_XY is R2
//!    from C2.
//! 6. **Evaluation.** Princeton protocol on X (§8.1): `e(y) = d_X(π_YX(y), π*(y))/√area_X`
//!    with heat-method geodesics, over **all** ground-truth rows (the 50 landmark vertices
//!    included), AUC = mean of the cumulative curve on 101 thresholds in [0, 0.25]. Coverage is
//!    the area fraction of X hit by π_YX (and of Y hit by π_XY).
//!
//! Geodesic distances for the evaluation are computed in batches of sources, so memory stays
//! `n_X × chunk` whatever the mesh size, and every map of a pair is scored in the same pass.

use std::path::{Path, PathBuf};
use std::time::Instant;

use faer::{Mat, MatRef};
use serde::Serialize;
use thiserror::Error;

use crate::descriptors::{self, DescriptorError};
use crate::eval::{self, CurveOptions, EvalError};
use crate::fmap::coupled::{self, CfmInit, CfmOptimizer, CfmOptions, CfmResult};
use crate::fmap::fmn::{self, FmnOptions};
use crate::fmap::optim::OptimOptions;
use crate::fmap::{self, FmapError};
use crate::geodesic::{GeodesicError, HeatGeodesics, HeatOptions};
use crate::mesh::synthetic;
use crate::mesh::{self, MeshError, MeshOptions, TriMesh};
use crate::pipeline::MatchError;
use crate::pointmap;
use crate::refine::{self, IcpOptions, RefineError};
use crate::spectral::laplacian::{Laplacian, LaplacianOptions};
use crate::spectral::{self, EigenOptions, UnitAreaBasis};

/// Errors of the experiment, naming the file, pair or option at fault.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum ExperimentError {
    /// A file could not be read.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        message: String,
    },
    /// A mesh file is invalid.
    #[error("{path}: {source}")]
    Mesh {
        /// The file.
        path: String,
        /// Cause.
        source: MeshError,
    },
    /// A ground-truth file is invalid.
    #[error("{path}: {source}")]
    Truth {
        /// The file.
        path: String,
        /// Cause.
        source: EvalError,
    },
    /// `pairs.tsv` is malformed.
    #[error("{path}: line {line}: {detail}")]
    PairsTable {
        /// The file.
        path: String,
        /// Line (1-based).
        line: usize,
        /// What is wrong.
        detail: String,
    },
    /// A requested pair is not in `pairs.tsv`.
    #[error("unknown pair {name:?}; known: {known}")]
    UnknownPair {
        /// The requested name.
        name: String,
        /// The known ids and aliases.
        known: String,
    },
    /// An option is out of range.
    #[error("invalid option {what}: {detail}")]
    InvalidOption {
        /// The option.
        what: &'static str,
        /// Why.
        detail: String,
    },
    /// The Laplacian or the eigenbasis of a shape failed (the pipeline's error, naming the
    /// shape "X" or "Y").
    #[error(transparent)]
    Basis(#[from] MatchError),
    /// The geodesic engine failed.
    #[error("geodesics: {0}")]
    Geodesic(#[from] GeodesicError),
    /// Descriptor computation failed.
    #[error("descriptors: {0}")]
    Descriptor(#[from] DescriptorError),
    /// A functional-map solver failed.
    #[error("{method} at k = {k}: {source}")]
    Fmap {
        /// Method name.
        method: &'static str,
        /// Basis size.
        k: usize,
        /// Cause.
        source: FmapError,
    },
    /// A refinement failed.
    #[error("{method} at k = {k}: {source}")]
    Refine {
        /// Method name.
        method: &'static str,
        /// Basis size.
        k: usize,
        /// Cause.
        source: RefineError,
    },
    /// Evaluation failed.
    #[error("evaluation: {0}")]
    Eval(#[from] EvalError),
}

/// One row of the data folder's `pairs.tsv`, paths resolved against the folder.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairSpec {
    /// `pair_id`.
    pub id: String,
    /// Shape A (source X).
    pub shape_a: PathBuf,
    /// Shape B (target Y).
    pub shape_b: PathBuf,
    /// Ground truth B → A.
    pub truth: PathBuf,
}

/// Short names accepted by [`resolve_pairs`] besides the `pair_id`s.
pub const PAIR_ALIASES: &[(&str, &str)] = &[
    ("faust", "faust_000_012"),
    ("wolf", "tosca_wolf0_wolf1"),
    ("horse", "tosca_horse0_horse7"),
    ("faust5k", "faust5k_001_021"),
    ("catlion", "pyfm_cat_lion"),
];

fn read_text(path: &Path) -> Result<String, ExperimentError> {
    std::fs::read_to_string(path).map_err(|e| ExperimentError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

/// Reads `DIR/pairs.tsv` (tab-separated, one header line; columns `pair_id shape_A shape_B
/// gt_file ...`).
pub fn read_pairs_table(data_dir: &Path) -> Result<Vec<PairSpec>, ExperimentError> {
    let path = data_dir.join("pairs.tsv");
    let text = read_text(&path)?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let cols: Vec<&str> = line.split('\t').collect();
        if cols.len() < 4 {
            return Err(ExperimentError::PairsTable {
                path: path.display().to_string(),
                line: i + 1,
                detail: format!("{} columns, need at least 4", cols.len()),
            });
        }
        out.push(PairSpec {
            id: cols[0].trim().to_string(),
            shape_a: data_dir.join(cols[1].trim()),
            shape_b: data_dir.join(cols[2].trim()),
            truth: data_dir.join(cols[3].trim()),
        });
    }
    Ok(out)
}

/// Resolves pair names (ids of `pairs.tsv` or [`PAIR_ALIASES`]) in the data folder.
pub fn resolve_pairs(data_dir: &Path, names: &[String]) -> Result<Vec<PairSpec>, ExperimentError> {
    let table = read_pairs_table(data_dir)?;
    names
        .iter()
        .map(|name| {
            let id = PAIR_ALIASES
                .iter()
                .find(|(alias, _)| alias == name)
                .map(|(_, id)| *id)
                .unwrap_or(name.as_str());
            table.iter().find(|p| p.id == id).cloned().ok_or_else(|| {
                let mut known: Vec<String> = table.iter().map(|p| p.id.clone()).collect();
                known.extend(PAIR_ALIASES.iter().map(|(a, _)| a.to_string()));
                ExperimentError::UnknownPair { name: name.clone(), known: known.join(", ") }
            })
        })
        .collect()
}

/// How the landmarks on X are sampled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum LandmarkSampling {
    /// Euclidean farthest-point sampling (the §5.5 prototype; default).
    #[default]
    Euclidean,
    /// Geodesic (heat-method) farthest-point sampling (§3.4). Needs a ground truth that covers
    /// every X vertex.
    Geodesic,
}

/// A pair ready for the sweep: meshes (Y permuted), ground truth, unit-area bases, geodesic
/// engines and landmarks.
pub struct PreparedPair {
    /// Pair name.
    pub id: String,
    /// Source X.
    pub mesh_x: TriMesh,
    /// Target Y (already renumbered).
    pub mesh_y: TriMesh,
    /// Ground-truth rows `(y, x)` in Y's (renumbered) indices.
    pub truth: Vec<(usize, usize)>,
    /// Unit-area basis of X (`k_max` pairs).
    pub basis_x: UnitAreaBasis,
    /// Unit-area basis of Y.
    pub basis_y: UnitAreaBasis,
    /// Heat-method geodesics on X (blobs and evaluation).
    pub geo_x: HeatGeodesics,
    /// Heat-method geodesics on Y (blobs).
    pub geo_y: HeatGeodesics,
    /// Landmarks `(x, y)`.
    pub landmarks: Vec<(usize, usize)>,
    /// Seconds spent preparing (eigenbases, geodesic factorisations, landmarks).
    pub seconds: f64,
}

/// Options of the preparation step.
#[derive(Debug, Clone, PartialEq)]
pub struct PrepareOptions {
    /// Eigenpairs per shape (≥ the largest k of the sweep).
    pub k_max: usize,
    /// Number of landmarks q.
    pub n_landmarks: usize,
    /// Landmark sampling.
    pub sampling: LandmarkSampling,
}

/// Prepares a pair from meshes already in memory. `mesh_y` must already be renumbered if the
/// numbering could leak (see [`load_pair`]); `truth` rows are `(y, x)`.
pub fn prepare_pair(
    id: &str,
    mesh_x: TriMesh,
    mesh_y: TriMesh,
    truth: Vec<(usize, usize)>,
    opts: &PrepareOptions,
) -> Result<PreparedPair, ExperimentError> {
    let t = Instant::now();
    let max = spectral::max_k(mesh_x.n_vertices().min(mesh_y.n_vertices()));
    if opts.k_max < 2 || opts.k_max > max {
        return Err(ExperimentError::InvalidOption {
            what: "k",
            detail: format!("largest k = {} must be in [2, {max}]", opts.k_max),
        });
    }
    if truth.is_empty() {
        return Err(ExperimentError::Eval(EvalError::EmptyTruth));
    }
    let prep = |mesh: &TriMesh, which: &'static str| {
        let (lap, basis) = laplacian_basis(mesh, opts.k_max, which)?;
        let geo = HeatGeodesics::new(mesh, &lap, &HeatOptions::default())?;
        Ok::<_, ExperimentError>((UnitAreaBasis::new(&basis), geo))
    };
    let (basis_x, geo_x) = prep(&mesh_x, "X")?;
    let (basis_y, geo_y) = prep(&mesh_y, "Y")?;
    let landmarks = sample_landmarks(&mesh_x, &geo_x, &truth, opts)?;
    Ok(PreparedPair {
        id: id.to_string(),
        mesh_x,
        mesh_y,
        truth,
        basis_x,
        basis_y,
        geo_x,
        geo_y,
        landmarks,
        seconds: t.elapsed().as_secs_f64(),
    })
}

/// Landmarks of step 3 of the module docs.
fn sample_landmarks(
    mesh_x: &TriMesh,
    geo_x: &HeatGeodesics,
    truth: &[(usize, usize)],
    opts: &PrepareOptions,
) -> Result<Vec<(usize, usize)>, ExperimentError> {
    let n = mesh_x.n_vertices();
    // First ground-truth row naming each X vertex.
    let mut image = vec![usize::MAX; n];
    for &(y, x) in truth {
        if x < n && image[x] == usize::MAX {
            image[x] = y;
        }
    }
    let candidates: Vec<usize> = (0..n).filter(|&x| image[x] != usize::MAX).collect();
    if opts.n_landmarks == 0 || opts.n_landmarks > candidates.len() {
        return Err(ExperimentError::InvalidOption {
            what: "landmarks",
            detail: format!(
                "{} landmarks requested, {} X vertices have a ground truth",
                opts.n_landmarks,
                candidates.len()
            ),
        });
    }
    let xs: Vec<usize> = match opts.sampling {
        LandmarkSampling::Euclidean => {
            let pts: Vec<[f64; 3]> = candidates.iter().map(|&x| mesh_x.vertices()[x]).collect();
            crate::geometry::sampling::euclidean_farthest_points(&pts, opts.n_landmarks, 0)
                .into_iter()
                .map(|i| candidates[i as usize])
                .collect()
        }
        LandmarkSampling::Geodesic => {
            if candidates.len() != n {
                return Err(ExperimentError::InvalidOption {
                    what: "landmarks",
                    detail: "geodesic sampling needs a ground truth for every X vertex".into(),
                });
            }
            descriptors::farthest_point_sampling(geo_x, opts.n_landmarks, 0)?
        }
    };
    Ok(xs.into_iter().map(|x| (x, image[x])).collect())
}

/// Reads a pair from files, renumbers Y with `seed` and remaps the ground truth.
pub fn load_pair(
    spec: &PairSpec,
    seed: u64,
    opts: &PrepareOptions,
) -> Result<PreparedPair, ExperimentError> {
    let mopts = MeshOptions::default();
    let read = |p: &Path| {
        mesh::read(p, None, &mopts)
            .map_err(|source| ExperimentError::Mesh { path: p.display().to_string(), source })
    };
    let mx = read(&spec.shape_a)?;
    let my = read(&spec.shape_b)?;
    let text = read_text(&spec.truth)?;
    let truth = eval::parse_truth(&text, my.n_vertices(), mx.n_vertices()).map_err(|source| {
        ExperimentError::Truth { path: spec.truth.display().to_string(), source }
    })?;
    let (my, truth) = permute_target(&my, &truth, seed)?;
    prepare_pair(&spec.id, mx, my, truth, opts)
}

/// Renumbers the vertices of `mesh_y` with [`synthetic::permute`] and maps the ground-truth
/// rows `(y, x)` to `(perm[y], x)`.
pub fn permute_target(
    mesh_y: &TriMesh,
    truth: &[(usize, usize)],
    seed: u64,
) -> Result<(TriMesh, Vec<(usize, usize)>), ExperimentError> {
    let raw = (mesh_y.vertices().to_vec(), mesh_y.faces().to_vec());
    let ((v, f), perm) = synthetic::permute(&raw, seed);
    let m = TriMesh::try_new(v, f, &MeshOptions::default())
        .map_err(|source| ExperimentError::Mesh { path: "permuted target".into(), source })?;
    let truth = truth.iter().map(|&(y, x)| (perm[y] as usize, x)).collect();
    Ok((m, truth))
}

/// A method of the sweep. All use the same A, B (k×q) and the same point-map conversion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Method {
    /// FM, min-norm least squares `C1 = BA⁺`, `C2 = AB⁺` (§4.1, the paper's baseline).
    #[serde(rename = "fm")]
    Fm,
    /// FM-Reg with the funnel mask `W∘W`, μ = 1e−2 (§4.2): CFM's default start.
    #[serde(rename = "fm-funnel")]
    FmFunnel,
    /// FMN, ADMM with SVT (§6, default parameters).
    #[serde(rename = "fmn")]
    Fmn,
    /// CFM (eq. 10) started from min-norm FM (the paper's literal reading).
    #[serde(rename = "cfm-ls")]
    CfmLs,
    /// CFM (eq. 10) started from FM-Reg with the funnel mask (§5.5's default).
    #[serde(rename = "cfm")]
    Cfm,
    /// Exact coupling over invertible C1 (§5.7), started from the [`Method::Cfm`] solution.
    #[serde(rename = "cfm-exact")]
    CfmExact,
    /// CFM with ε continuation 1e−4 → 1e−6 → ε and μ1 continuation 10 → 100 → 1000 (§5.1, §5.4),
    /// funnel start.
    #[serde(rename = "cfm-cont")]
    CfmCont,
    /// ICP (10 Procrustes steps, §7.3) at the same k from the FM map.
    #[serde(rename = "fm+icp")]
    FmIcp,
    /// ICP at the same k from the CFM map.
    #[serde(rename = "cfm+icp")]
    CfmIcp,
    /// Coupled refinement at the same k from CFM's two maps: alternately
    /// `π_YX ← R1(C1)`, `π_XY ← R2(C2)`, `C1 ← ½(Ψᵀ D_Y Φ[π_YX] + (Φᵀ D_X Ψ[π_XY])ᵀ)`,
    /// `C2 ← C1ᵀ`, then projected on the orthogonal matrices (10 steps).
    #[serde(rename = "cfm+bicp")]
    CfmBiIcp,
    /// The same coupled refinement from FM's two maps (control).
    #[serde(rename = "fm+bicp")]
    FmBiIcp,
}

impl Method {
    /// All methods, in table order.
    pub const ALL: [Method; 11] = [
        Method::Fm,
        Method::FmFunnel,
        Method::Fmn,
        Method::CfmLs,
        Method::Cfm,
        Method::CfmExact,
        Method::CfmCont,
        Method::FmIcp,
        Method::CfmIcp,
        Method::FmBiIcp,
        Method::CfmBiIcp,
    ];

    /// The name used on the command line and in the tables.
    pub fn name(self) -> &'static str {
        match self {
            Method::Fm => "fm",
            Method::FmFunnel => "fm-funnel",
            Method::Fmn => "fmn",
            Method::CfmLs => "cfm-ls",
            Method::Cfm => "cfm",
            Method::CfmExact => "cfm-exact",
            Method::CfmCont => "cfm-cont",
            Method::FmIcp => "fm+icp",
            Method::CfmIcp => "cfm+icp",
            Method::FmBiIcp => "fm+bicp",
            Method::CfmBiIcp => "cfm+bicp",
        }
    }

    /// Parses a name of [`Method::name`].
    pub fn parse(s: &str) -> Option<Method> {
        Method::ALL.iter().copied().find(|m| m.name() == s)
    }
}

/// Options of the sweep.
#[derive(Debug, Clone)]
pub struct Fig3Options {
    /// Basis sizes.
    pub k_values: Vec<usize>,
    /// Blob widths σ_b (unit-area units).
    pub sigmas: Vec<f64>,
    /// Methods.
    pub methods: Vec<Method>,
    /// CFM settings (μ, ε, optimiser, iteration budget); the init is set per method.
    pub cfm: CfmOptions,
    /// FMN settings.
    pub fmn: FmnOptions,
    /// Sources per batch of the evaluation's geodesic solves.
    pub eval_chunk: usize,
}

impl Fig3Options {
    /// The sweep's default CFM settings: the §5.1/§5.4 energy (μ1 = 10, μ2 = 1e−2, ε = 1e−8,
    /// L2,1 by descriptor) minimised by L-BFGS (memory 10, the §5.5 prototype's optimiser,
    /// scipy-like stopping tests) with at most `max_iter` iterations.
    pub fn default_cfm(max_iter: usize) -> CfmOptions {
        let mut optim = OptimOptions::lbfgs_default();
        optim.max_iter = max_iter;
        CfmOptions { optimizer: CfmOptimizer::Lbfgs, optim, ..CfmOptions::default() }
    }
}

impl Default for Fig3Options {
    /// k = 40, 80, 120, 200; σ_b = 0.05; fm, fmn, cfm-ls, cfm; CFM budget 300 iterations
    /// (measured in bench/FIG3.md: AUC moves by ≤ 0.013 between 100 and 2000 iterations).
    fn default() -> Self {
        Self {
            k_values: vec![40, 80, 120, 200],
            sigmas: vec![0.05],
            methods: vec![Method::Fm, Method::Fmn, Method::CfmLs, Method::Cfm],
            cfm: Self::default_cfm(300),
            fmn: FmnOptions::default(),
            eval_chunk: 256,
        }
    }
}

/// Every number of one (pair, σ_b, k, method) cell.
#[derive(Debug, Clone, Serialize)]
pub struct Fig3Record {
    /// Pair id.
    pub pair: String,
    /// Blob width σ_b.
    pub sigma: f64,
    /// Basis size.
    pub k: usize,
    /// Number of descriptors q.
    pub q: usize,
    /// Method name.
    pub method: &'static str,
    /// AUC of the cumulative error curve over [0, 0.25] (101 thresholds).
    pub auc: f64,
    /// Mean geodesic error / √area_X.
    pub mean_error: f64,
    /// Cumulative curve (101 values).
    pub curve: Vec<f64>,
    /// Area fraction of X hit by π_YX.
    pub coverage_yx: f64,
    /// Area fraction of Y hit by π_XY.
    pub coverage_xy: f64,
    /// `‖C2C1 − I‖_F`.
    pub coupling_residual: f64,
    /// `‖C2C1 − I‖_F / √k`.
    pub coupling_residual_rel: f64,
    /// `‖C1A − B‖_F / ‖B‖_F`.
    pub data_residual_rel: f64,
    /// Solver iterations (0 for closed forms; ADMM iterations for FMN; refinement steps).
    pub iterations: usize,
    /// Solver stop reason (or "closed form").
    pub stop: String,
    /// Seconds of the map computation (solver and refinement, not the point maps).
    pub seconds: f64,
}

/// The output of [`run_fig3`] for one pair.
#[derive(Debug, Clone, Serialize)]
pub struct Fig3PairReport {
    /// Pair id.
    pub pair: String,
    /// |V_X|.
    pub n_x: usize,
    /// |V_Y|.
    pub n_y: usize,
    /// Ground-truth rows evaluated.
    pub n_truth: usize,
    /// Landmarks `(x, y)` (Y in renumbered indices).
    pub landmarks: Vec<(usize, usize)>,
    /// Seconds of the preparation.
    pub seconds_prepare: f64,
    /// Seconds of the evaluation pass.
    pub seconds_eval: f64,
    /// One record per σ_b × k × method.
    pub records: Vec<Fig3Record>,
}

/// Maps of one method before evaluation.
#[derive(Debug, Clone)]
pub struct Maps {
    /// `C1` (k×k, X coefficients → Y coefficients).
    pub c1: Mat<f64>,
    /// `C2` (k×k, Y → X).
    pub c2: Mat<f64>,
    /// Solver iterations (0 for closed forms).
    pub iterations: usize,
    /// Stop reason.
    pub stop: String,
    /// Seconds of the solve.
    pub seconds: f64,
}

/// The maps of `method` from the data `A` (k×q on X) and `B` (k×q on Y), in the unit-area
/// bases `phi` (n_X×k) and `psi` (n_Y×k) with unit-area masses `mass_x`, `mass_y`, with the
/// solver settings of `opts` (as one cell of [`run_fig3`]).
#[allow(clippy::too_many_arguments)]
pub fn method_maps(
    method: Method,
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    mass_x: &[f64],
    mass_y: &[f64],
    opts: &Fig3Options,
) -> Result<Maps, ExperimentError> {
    let k = a.nrows();
    let mut cache = Vec::new();
    compute(method, a, b, phi, psi, (mass_x, mass_y), opts, &mut cache, k)
}

fn cfm_maps(r: CfmResult, seconds: f64) -> Maps {
    Maps { c1: r.c1, c2: r.c2, iterations: r.iterations, stop: format!("{:?}", r.stop), seconds }
}

/// Runs every σ_b × k × method of `opts` on a prepared pair and evaluates the maps.
/// `progress` receives one line per finished cell.
pub fn run_fig3(
    pair: &PreparedPair,
    opts: &Fig3Options,
    progress: &mut dyn FnMut(&str),
) -> Result<Fig3PairReport, ExperimentError> {
    let kmax = pair.basis_x.k().min(pair.basis_y.k());
    if opts.k_values.is_empty() || opts.k_values.iter().any(|&k| k < 2 || k > kmax) {
        return Err(ExperimentError::InvalidOption {
            what: "k",
            detail: format!("{:?} must be non-empty with values in [2, {kmax}]", opts.k_values),
        });
    }
    if opts.sigmas.is_empty() || opts.sigmas.iter().any(|s| !(*s > 0.0 && s.is_finite())) {
        return Err(ExperimentError::InvalidOption {
            what: "sigma",
            detail: format!("{:?} must be non-empty and positive", opts.sigmas),
        });
    }
    let lx: Vec<usize> = pair.landmarks.iter().map(|p| p.0).collect();
    let ly: Vec<usize> = pair.landmarks.iter().map(|p| p.1).collect();
    let (phi, psi) = (pair.basis_x.eigenvectors.as_ref(), pair.basis_y.eigenvectors.as_ref());
    let mut cells: Vec<(Fig3Record, Vec<u32>)> = Vec::new();
    for &sigma in &opts.sigmas {
        let f = descriptors::geodesic_blobs(&pair.geo_x, &lx, sigma)?;
        let g = descriptors::geodesic_blobs(&pair.geo_y, &ly, sigma)?;
        // A blob is 1 at its landmark, so no column is dropped: column p stays landmark p.
        let coef = descriptors::coefficients(&pair.basis_x, &pair.basis_y, f, g, kmax)?;
        let (a_full, b_full) = (coef.a, coef.b);
        for &k in &opts.k_values {
            let a = a_full.as_ref().subrows(0, k);
            let b = b_full.as_ref().subrows(0, k);
            let (phi_k, psi_k) = (phi.subcols(0, k), psi.subcols(0, k));
            let mut cache: Vec<(Method, Maps)> = Vec::new();
            for &m in &opts.methods {
                let masses = (pair.basis_x.mass.as_slice(), pair.basis_y.mass.as_slice());
                let maps = compute(m, a, b, phi_k, psi_k, masses, opts, &mut cache, k)?;
                let t2s = pointmap::pointmap_from_c1(phi_k, psi_k, maps.c1.as_ref(), None)
                    .expect("a search without a cancel poll finishes");
                let s2t = pointmap::pointmap_from_c2(phi_k, psi_k, maps.c2.as_ref());
                let cr = fmap::coupling_residual(maps.c1.as_ref(), maps.c2.as_ref());
                let rec = Fig3Record {
                    pair: pair.id.clone(),
                    sigma,
                    k,
                    q: lx.len(),
                    method: m.name(),
                    auc: f64::NAN,
                    mean_error: f64::NAN,
                    curve: Vec::new(),
                    coverage_yx: eval::coverage_area(&t2s, &pair.basis_x.mass),
                    coverage_xy: eval::coverage_area(&s2t, &pair.basis_y.mass),
                    coupling_residual: cr,
                    coupling_residual_rel: cr / (k as f64).sqrt(),
                    data_residual_rel: data_residual(maps.c1.as_ref(), a, b),
                    iterations: maps.iterations,
                    stop: maps.stop.clone(),
                    seconds: maps.seconds,
                };
                progress(&format!(
                    "{} σ_b={sigma} k={k} {}: {} it ({}), {:.2} s, ‖C2C1−I‖/√k = {:.3e}",
                    pair.id,
                    m.name(),
                    rec.iterations,
                    rec.stop,
                    rec.seconds,
                    rec.coupling_residual_rel
                ));
                cells.push((rec, t2s));
                cache.push((m, maps));
            }
        }
    }
    let (records, seconds_eval) =
        score_cells(cells, &pair.geo_x, &pair.truth, opts.eval_chunk, |rec, s| {
            (rec.auc, rec.mean_error, rec.curve) = (s.auc, s.mean, s.curve);
        })?;
    Ok(Fig3PairReport {
        pair: pair.id.clone(),
        n_x: pair.mesh_x.n_vertices(),
        n_y: pair.mesh_y.n_vertices(),
        n_truth: pair.truth.len(),
        landmarks: pair.landmarks.clone(),
        seconds_prepare: pair.seconds,
        seconds_eval,
        records,
    })
}

/// `‖C1A − B‖_F / ‖B‖_F`.
fn data_residual(c1: MatRef<'_, f64>, a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
    let r: Mat<f64> = c1 * a - b;
    let nb: f64 = (0..b.ncols())
        .flat_map(|j| (0..b.nrows()).map(move |i| (i, j)))
        .map(|(i, j)| b[(i, j)] * b[(i, j)])
        .sum::<f64>()
        .sqrt();
    let nr: f64 = (0..r.ncols())
        .flat_map(|j| (0..r.nrows()).map(move |i| (i, j)))
        .map(|(i, j)| r[(i, j)] * r[(i, j)])
        .sum::<f64>()
        .sqrt();
    nr / nb.max(f64::MIN_POSITIVE)
}

/// The maps of method `m`, reusing earlier methods of the same cell from `cache` (or
/// computing them) when `m` starts from them.
#[allow(clippy::too_many_arguments)]
fn compute(
    m: Method,
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    masses: (&[f64], &[f64]),
    opts: &Fig3Options,
    cache: &mut Vec<(Method, Maps)>,
    k: usize,
) -> Result<Maps, ExperimentError> {
    let (mass_x, mass_y) = masses;
    let name = m.name();
    let fe = |source| ExperimentError::Fmap { method: name, k, source };
    let re = |source| ExperimentError::Refine { method: name, k, source };
    let no = &|| false;
    let t = Instant::now();
    let base = |cache: &mut Vec<(Method, Maps)>,
                dep: Method|
     -> Result<(Mat<f64>, Mat<f64>, usize), ExperimentError> {
        if let Some((_, mp)) = cache.iter().find(|(d, _)| *d == dep) {
            return Ok((mp.c1.clone(), mp.c2.clone(), mp.iterations));
        }
        let mp = compute(dep, a, b, phi, psi, masses, opts, cache, k)?;
        let out = (mp.c1.clone(), mp.c2.clone(), mp.iterations);
        cache.push((dep, mp));
        Ok(out)
    };
    let closed = |c1, c2| Maps {
        c1,
        c2,
        iterations: 0,
        stop: "closed form".into(),
        seconds: t.elapsed().as_secs_f64(),
    };
    Ok(match m {
        Method::Fm => closed(
            fmap::fm_least_squares(a, b).map_err(fe)?,
            fmap::fm_least_squares(b, a).map_err(fe)?,
        ),
        Method::FmFunnel => {
            let (c1, c2) = coupled::cfm_initial_maps(
                a,
                b,
                &CfmInit::FmFunnel { mu: 1e-2 },
                opts.cfm.funnel_sigma,
            )
            .map_err(fe)?;
            closed(c1, c2)
        }
        Method::Fmn => {
            let r = fmn::fmn(a, b, &opts.fmn).map_err(fe)?;
            let stop = if r.converged { "converged" } else { "max iterations" };
            Maps {
                c1: r.c1,
                c2: r.c2,
                iterations: r.iterations,
                stop: stop.into(),
                seconds: t.elapsed().as_secs_f64(),
            }
        }
        Method::CfmLs | Method::Cfm | Method::CfmCont => {
            let mut o = opts.cfm.clone();
            o.init =
                if m == Method::CfmLs { CfmInit::FmLs } else { CfmInit::FmFunnel { mu: 1e-2 } };
            if m == Method::CfmCont {
                o.eps_continuation = vec![1e-4, 1e-6];
                o.mu1_continuation = vec![100.0, 1000.0];
            }
            let r = coupled::cfm(a, b, &o, no).map_err(fe)?;
            cfm_maps(r, t.elapsed().as_secs_f64())
        }
        Method::CfmExact => {
            let (c1, _, it0) = base(cache, Method::Cfm)?;
            let t = Instant::now();
            let r = coupled::cfm_exact(a, b, c1.as_ref(), &opts.cfm, no).map_err(fe)?;
            let mut mp = cfm_maps(r, t.elapsed().as_secs_f64());
            mp.stop = format!("{} (after {it0} penalised)", mp.stop);
            mp
        }
        Method::FmIcp | Method::CfmIcp => {
            let dep = if m == Method::FmIcp { Method::Fm } else { Method::Cfm };
            let (c1, c2, _) = base(cache, dep)?;
            let t = Instant::now();
            let io = IcpOptions::default();
            let r1 = refine::icp(phi, psi, mass_y, c1.as_ref(), &io, no).map_err(re)?;
            let r2 = refine::icp(psi, phi, mass_x, c2.as_ref(), &io, no).map_err(re)?;
            Maps {
                c1: r1.c1,
                c2: r2.c1,
                iterations: r1.iterations,
                stop: "icp".into(),
                seconds: t.elapsed().as_secs_f64(),
            }
        }
        Method::FmBiIcp | Method::CfmBiIcp => {
            let dep = if m == Method::FmBiIcp { Method::Fm } else { Method::Cfm };
            let (c1, c2, _) = base(cache, dep)?;
            let t = Instant::now();
            let (c1, c2, it) = coupled_icp(phi, psi, masses, c1, c2, 10).map_err(fe)?;
            Maps { c1, c2, iterations: it, stop: "bicp".into(), seconds: t.elapsed().as_secs_f64() }
        }
    })
}

/// The coupled refinement of [`Method::CfmBiIcp`]: both point maps vote for one orthogonal
/// C1, with `C2 = C1ᵀ` (its exact inverse).
fn coupled_icp(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    (mass_x, mass_y): (&[f64], &[f64]),
    mut c1: Mat<f64>,
    mut c2: Mat<f64>,
    steps: usize,
) -> Result<(Mat<f64>, Mat<f64>, usize), FmapError> {
    let k = c1.nrows();
    let mut it = 0;
    for _ in 0..steps {
        let t2s = pointmap::pointmap_from_c1(phi, psi, c1.as_ref(), None)
            .expect("a search without a cancel poll finishes");
        let s2t = pointmap::pointmap_from_c2(phi, psi, c2.as_ref());
        let m1 = pointmap::fmap_from_pointmap(phi, psi, mass_y, &t2s);
        let m2 = pointmap::fmap_c2_from_pointmap(phi, psi, mass_x, &s2t);
        let m = Mat::from_fn(k, k, |i, j| 0.5 * (m1[(i, j)] + m2[(j, i)]));
        let svd = m.thin_svd().map_err(|e| FmapError::Decomposition(format!("SVD: {e:?}")))?;
        let new: Mat<f64> = svd.U() * svd.V().transpose();
        let mut diff = 0.0f64;
        for j in 0..k {
            for i in 0..k {
                diff = diff.max((new[(i, j)] - c1[(i, j)]).abs());
            }
        }
        c1 = new;
        c2 = c1.transpose().to_owned();
        it += 1;
        if diff < 1e-4 {
            break;
        }
    }
    Ok((c1, c2, it))
}

/// Scores the point maps of `cells` (each a record and its target→source map, n_Y indices
/// into X) against `truth`: geodesic errors on X by [`eval::heat_geodesic_errors`] (`chunk` maps
/// at a time), summarised by [`eval::summarize`] with the default [`CurveOptions`] and stored
/// into each record by `set`. Returns the records in order and the seconds the scoring took.
pub(crate) fn score_cells<R>(
    cells: Vec<(R, Vec<u32>)>,
    geo_x: &HeatGeodesics,
    truth: &[(usize, usize)],
    chunk: usize,
    set: impl Fn(&mut R, eval::ErrorSummary),
) -> Result<(Vec<R>, f64), ExperimentError> {
    let t = Instant::now();
    let maps: Vec<&[u32]> = cells.iter().map(|c| c.1.as_slice()).collect();
    let errors = eval::heat_geodesic_errors(geo_x, &maps, truth, chunk, &|| false)?;
    let seconds = t.elapsed().as_secs_f64();
    let curve_opts = CurveOptions::default();
    let records = cells
        .into_iter()
        .zip(errors)
        .map(|((mut rec, _), e)| {
            set(&mut rec, eval::summarize(&e, &curve_opts));
            rec
        })
        .collect();
    Ok((records, seconds))
}

/// The default Laplacian of `mesh` (cotangent S, lumped mass) and its `k` smallest eigenpairs
/// (default [`EigenOptions`], no cancel poll); `which` ("X" or "Y") names the shape in errors.
pub(crate) fn laplacian_basis(
    mesh: &TriMesh,
    k: usize,
    which: &'static str,
) -> Result<(Laplacian, spectral::SpectralBasis), ExperimentError> {
    let lap = Laplacian::new(mesh, &LaplacianOptions::default())
        .map_err(|source| MatchError::Operator { which, source })?;
    let basis = spectral::eigenbasis(&lap, &EigenOptions { k, ..Default::default() }, None)
        .map_err(|source| MatchError::Spectral { which, source })?;
    Ok((lap, basis))
}

fn fmt3(x: f64) -> String {
    if x.is_finite() { format!("{x:.3}") } else { "—".into() }
}

/// Markdown tables of the reports: per pair and σ_b an AUC table (methods × k), then one
/// row per cell with every diagnostic.
pub fn markdown(reports: &[Fig3PairReport]) -> String {
    let mut s = String::new();
    for rep in reports {
        let mut sigmas: Vec<f64> = rep.records.iter().map(|r| r.sigma).collect();
        sigmas.dedup();
        sigmas.sort_by(f64::total_cmp);
        sigmas.dedup();
        let mut ks: Vec<usize> = rep.records.iter().map(|r| r.k).collect();
        ks.sort_unstable();
        ks.dedup();
        let mut methods: Vec<&str> = Vec::new();
        for r in &rep.records {
            if !methods.contains(&r.method) {
                methods.push(r.method);
            }
        }
        s += &format!(
            "\n### {} (n_X = {}, n_Y = {}, {} ground-truth rows, q = {})\n",
            rep.pair,
            rep.n_x,
            rep.n_y,
            rep.n_truth,
            rep.landmarks.len()
        );
        for &sigma in &sigmas {
            s += &format!("\nAUC over [0, 0.25], σ_b = {sigma}\n\n| method |");
            for k in &ks {
                s += &format!(" k = {k} |");
            }
            s += "\n|---|";
            s += &"---|".repeat(ks.len());
            s += "\n";
            for m in &methods {
                s += &format!("| {m} |");
                for &k in &ks {
                    let v = rep
                        .records
                        .iter()
                        .find(|r| r.sigma == sigma && r.k == k && r.method == *m)
                        .map(|r| fmt3(r.auc))
                        .unwrap_or_else(|| "—".into());
                    s += &format!(" {v} |");
                }
                s += "\n";
            }
        }
        s += "\n| σ_b | k | method | AUC | mean err | cov π_YX | cov π_XY | ‖C2C1−I‖_F/√k | ‖C1A−B‖/‖B‖ | iters | stop | s |\n";
        s += "|---|---|---|---|---|---|---|---|---|---|---|---|\n";
        for r in &rep.records {
            s += &format!(
                "| {} | {} | {} | {} | {:.4} | {:.3} | {:.3} | {:.2e} | {:.2e} | {} | {} | {:.2} |\n",
                r.sigma,
                r.k,
                r.method,
                fmt3(r.auc),
                r.mean_error,
                r.coverage_yx,
                r.coverage_xy,
                r.coupling_residual_rel,
                r.data_residual_rel,
                r.iterations,
                r.stop,
                r.seconds
            );
        }
    }
    s
}
