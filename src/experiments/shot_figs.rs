//! Figs. 5–7 of the paper (Eynard et al. 3DV 2016) with SHOT inputs, and the default
//! automatic pipeline on the same pairs as the practical reference (`cfm experiment report`).
//!
//! # Protocol
//! 1. **Pair.** As in [`crate::experiments::fig3`]: X = shape A, Y = shape B renumbered by a seeded
//!    permutation before anything else, ground truth remapped.
//! 2. **Setting.** Humans (pair ids starting with `faust`): q = 320 SHOT columns (nb = 9),
//!    k = 30; animals (every other pair): q = 352 (nb = 10), k = 100 — the paper's Figs. 5–6.
//!    SHOT radius 0.05·√area ([`crate::descriptors::shot::ShotOptions`] default), so it is scale-invariant.
//! 3. **Data.** SHOT on both meshes, turned into coefficients `A`, `B` (k×q') by
//!    [`crate::descriptors::coefficients`]: every column D-normalised on its own shape in the
//!    unit-area mass, columns that vanish on either shape dropped, projected on the first k
//!    unit-area eigenvectors.
//! 4. **Maps.** FM, FMN, CFM (and any other [`Method`]) exactly as one cell of Fig. 3
//!    ([`crate::experiments::fig3::method_maps`]); π_YX = R1 from C1, π_XY = R2 from C2.
//! 5. **References.** The default automatic pipeline ([`pipeline::match_bases`]: WKS, oriented
//!    FM at k_init = 20, ZoomOut to k = 100) on the same permuted pair, once with its default
//!    WKS and once with `Descriptors::Shot` (the setting's nb).
//! 6. **Evaluation.** Princeton errors on X over every ground-truth row, AUC on [0, 0.25]
//!    (Fig. 5–6), and coverage, the area fraction of X hit by π_YX (Fig. 7), all maps of a pair
//!    scored in one batched geodesic pass ([`crate::eval::heat_geodesic_errors`]).

use std::path::Path;
use std::time::Instant;

use serde::Serialize;

use crate::descriptors;
use crate::descriptors::shot::{self, ShotOptions};
use crate::eval;
use crate::experiments::fig3::{self, ExperimentError, Fig3Options, Method, PairSpec};
use crate::fmap;
use crate::geodesic::{HeatGeodesics, HeatOptions};
use crate::mesh::{self, MeshOptions, TriMesh};
use crate::pipeline::{self, Descriptors, MatchOptions};
use crate::pointmap;
use crate::spectral::{self, SpectralBasis, UnitAreaBasis};

/// The SHOT setting of one pair (module docs, step 2).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ShotSetting {
    /// "humans" or "animals".
    pub name: &'static str,
    /// Cosine bins nb (q = 32·(nb + 1)).
    pub bins: usize,
    /// Basis size k.
    pub k: usize,
    /// SHOT radius relative to √area.
    pub radius_rel: f64,
}

impl ShotSetting {
    /// The paper's setting for a pair id: humans (`faust…`) q = 320, k = 30; otherwise
    /// animals q = 352, k = 100.
    pub fn for_pair(id: &str) -> ShotSetting {
        let radius_rel = ShotOptions::default().radius_rel;
        if id.starts_with("faust") {
            ShotSetting { name: "humans", bins: 9, k: 30, radius_rel }
        } else {
            ShotSetting { name: "animals", bins: 10, k: 100, radius_rel }
        }
    }

    /// Nominal descriptor count q = 32·(nb + 1).
    pub fn q(&self) -> usize {
        32 * (self.bins + 1)
    }
}

/// Options of [`run_shot`].
#[derive(Debug, Clone)]
pub struct ShotExperimentOptions {
    /// Methods on the SHOT data.
    pub methods: Vec<Method>,
    /// Solver settings (CFM, FMN, evaluation batch), as in Fig. 3.
    pub solvers: Fig3Options,
    /// Run the default pipeline (WKS and SHOT) as references.
    pub references: bool,
    /// Pipeline options of the references (descriptors set per reference).
    pub pipeline: MatchOptions,
}

impl Default for ShotExperimentOptions {
    fn default() -> Self {
        Self {
            methods: vec![Method::Fm, Method::Fmn, Method::Cfm],
            solvers: Fig3Options::default(),
            references: true,
            pipeline: MatchOptions::default(),
        }
    }
}

/// A pair ready for [`run_shot`]: meshes (Y renumbered), ground truth, bases, geodesics on X.
pub struct ShotPair {
    /// Pair id.
    pub id: String,
    /// Source X.
    pub mesh_x: TriMesh,
    /// Target Y (renumbered).
    pub mesh_y: TriMesh,
    /// Ground-truth rows `(y, x)`.
    pub truth: Vec<(usize, usize)>,
    /// Eigenbasis of X (as stored, not unit-area).
    pub basis_x: SpectralBasis,
    /// Eigenbasis of Y.
    pub basis_y: SpectralBasis,
    /// Heat-method geodesics on X (evaluation).
    pub geo_x: HeatGeodesics,
    /// Seconds of the preparation.
    pub seconds: f64,
}

/// Prepares a pair from meshes in memory (`mesh_y` already renumbered), with `k_max`
/// eigenpairs per shape.
pub fn prepare(
    id: &str,
    mesh_x: TriMesh,
    mesh_y: TriMesh,
    truth: Vec<(usize, usize)>,
    k_max: usize,
) -> Result<ShotPair, ExperimentError> {
    let t = Instant::now();
    let max = spectral::max_k(mesh_x.n_vertices().min(mesh_y.n_vertices()));
    if k_max < 2 || k_max > max {
        return Err(ExperimentError::InvalidOption {
            what: "k",
            detail: format!("k = {k_max} must be in [2, {max}] for pair {id}"),
        });
    }
    if truth.is_empty() {
        return Err(ExperimentError::Eval(eval::EvalError::EmptyTruth));
    }
    let (lap_x, basis_x) = fig3::laplacian_basis(&mesh_x, k_max, "X")?;
    let (_, basis_y) = fig3::laplacian_basis(&mesh_y, k_max, "Y")?;
    let geo_x = HeatGeodesics::new(&mesh_x, &lap_x, &HeatOptions::default())?;
    Ok(ShotPair {
        id: id.to_string(),
        mesh_x,
        mesh_y,
        truth,
        basis_x,
        basis_y,
        geo_x,
        seconds: t.elapsed().as_secs_f64(),
    })
}

/// Reads a pair, renumbers Y with `seed` and prepares it with `k_max` eigenpairs.
pub fn load(spec: &PairSpec, seed: u64, k_max: usize) -> Result<ShotPair, ExperimentError> {
    let mopts = MeshOptions::default();
    let read = |p: &Path| {
        mesh::read(p, None, &mopts)
            .map_err(|source| ExperimentError::Mesh { path: p.display().to_string(), source })
    };
    let mx = read(&spec.shape_a)?;
    let my = read(&spec.shape_b)?;
    let text = std::fs::read_to_string(&spec.truth).map_err(|e| ExperimentError::Io {
        path: spec.truth.display().to_string(),
        message: e.to_string(),
    })?;
    let truth = eval::parse_truth(&text, my.n_vertices(), mx.n_vertices()).map_err(|source| {
        ExperimentError::Truth { path: spec.truth.display().to_string(), source }
    })?;
    let (my, truth) = fig3::permute_target(&my, &truth, seed)?;
    prepare(&spec.id, mx, my, truth, k_max)
}

/// Every number of one map of a pair.
#[derive(Debug, Clone, Serialize)]
pub struct MapRecord {
    /// Method name (`fm`, `fmn`, `cfm`, … or `pipeline-wks`, `pipeline-shot`).
    pub method: String,
    /// Basis size of the map (the pipeline's final k for references).
    pub k: usize,
    /// AUC of the cumulative error curve over [0, 0.25] (101 thresholds).
    pub auc: f64,
    /// Mean geodesic error / √area_X.
    pub mean_error: f64,
    /// Cumulative curve (101 values in [0, 1]).
    pub curve: Vec<f64>,
    /// Area fraction of X hit by π_YX (Fig. 7).
    pub coverage_yx: f64,
    /// Area fraction of Y hit by π_XY.
    pub coverage_xy: f64,
    /// `‖C2C1 − I‖_F / √k`.
    pub coupling_residual_rel: f64,
    /// Solver iterations.
    pub iterations: usize,
    /// Stop reason.
    pub stop: String,
    /// Seconds of the map computation.
    pub seconds: f64,
}

/// The output of [`run_shot`] for one pair.
#[derive(Debug, Clone, Serialize)]
pub struct ShotPairReport {
    /// Pair id.
    pub pair: String,
    /// |V_X|.
    pub n_x: usize,
    /// |V_Y|.
    pub n_y: usize,
    /// Ground-truth rows evaluated.
    pub n_truth: usize,
    /// The setting.
    pub setting: ShotSetting,
    /// Nominal q = 32·(nb + 1).
    pub q: usize,
    /// Columns kept after dropping columns that vanish on either shape.
    pub q_kept: usize,
    /// Seconds of SHOT on both shapes.
    pub seconds_shot: f64,
    /// Seconds of the preparation (eigenbases, geodesic factorisation).
    pub seconds_prepare: f64,
    /// Seconds of the evaluation pass.
    pub seconds_eval: f64,
    /// One record per method on the SHOT data.
    pub records: Vec<MapRecord>,
    /// The default pipeline's maps (empty when references are off).
    pub references: Vec<MapRecord>,
}

/// Runs the SHOT methods (and the references) on a prepared pair; `progress` receives one
/// line per map.
pub fn run_shot(
    pair: &ShotPair,
    setting: &ShotSetting,
    opts: &ShotExperimentOptions,
    progress: &mut dyn FnMut(&str),
) -> Result<ShotPairReport, ExperimentError> {
    let kb = pair.basis_x.k().min(pair.basis_y.k());
    if setting.k < 2 || setting.k > kb {
        return Err(ExperimentError::InvalidOption {
            what: "k",
            detail: format!("{} k = {} exceeds the {kb} eigenpairs", pair.id, setting.k),
        });
    }
    let t = Instant::now();
    let so =
        ShotOptions { bins: setting.bins, radius_rel: setting.radius_rel, ..Default::default() };
    let shot_err = |which: &str, e: shot::ShotError| ExperimentError::InvalidOption {
        what: "shot",
        detail: format!("{} {which}: {e}", pair.id),
    };
    let f = shot::shot(&pair.mesh_x, &so).map_err(|e| shot_err("X", e))?;
    let g = shot::shot(&pair.mesh_y, &so).map_err(|e| shot_err("Y", e))?;
    let seconds_shot = t.elapsed().as_secs_f64();
    let ux = UnitAreaBasis::new(&pair.basis_x);
    let uy = UnitAreaBasis::new(&pair.basis_y);
    let k = setting.k;
    let kept = descriptors::coefficients(&ux, &uy, f, g, k)?;
    let (phi, psi) = (ux.phi(k), uy.phi(k));
    let (a, b) = (kept.a, kept.b);

    let mut cells: Vec<(MapRecord, Vec<u32>)> = Vec::new();
    for &m in &opts.methods {
        let maps = fig3::method_maps(
            m,
            a.as_ref(),
            b.as_ref(),
            phi,
            psi,
            &ux.mass,
            &uy.mass,
            &opts.solvers,
        )?;
        let t2s = pointmap::pointmap_from_c1(phi, psi, maps.c1.as_ref(), None)
            .expect("a search without a cancel poll finishes");
        let s2t = pointmap::pointmap_from_c2(phi, psi, maps.c2.as_ref());
        let rec = record(
            m.name().to_string(),
            k,
            &t2s,
            &s2t,
            (&ux.mass, &uy.mass),
            &maps.c1,
            &maps.c2,
            maps.iterations,
            maps.stop.clone(),
            maps.seconds,
        );
        progress(&format!(
            "{} SHOT q={} k={k} {}: {} it ({}), {:.2} s",
            pair.id,
            kept.kept.len(),
            rec.method,
            rec.iterations,
            rec.stop,
            rec.seconds
        ));
        cells.push((rec, t2s));
    }
    let n_methods = cells.len();
    if opts.references {
        for (name, d) in [("pipeline-wks", Descriptors::Wks), ("pipeline-shot", Descriptors::Shot)]
        {
            let mut po = opts.pipeline.clone();
            po.descriptors.family = d;
            po.descriptors.shot = so;
            let t = Instant::now();
            let r = pipeline::match_bases(
                &pair.mesh_x,
                &pair.mesh_y,
                &pair.basis_x,
                &pair.basis_y,
                &po,
                None,
            )
            .map_err(|e| ExperimentError::InvalidOption {
                what: "pipeline",
                detail: format!("{} {name}: {e}", pair.id),
            })?;
            let secs = t.elapsed().as_secs_f64();
            let rec = record(
                name.to_string(),
                po.k,
                &r.target_to_source,
                &r.source_to_target,
                (&ux.mass, &uy.mass),
                &r.c1,
                &r.c2,
                r.diagnostics.iterations,
                "pipeline".into(),
                secs,
            );
            progress(&format!("{} {name} k={}: {:.2} s", pair.id, po.k, secs));
            cells.push((rec, r.target_to_source));
        }
    }
    let chunk = opts.solvers.eval_chunk;
    let (mut all, seconds_eval) =
        fig3::score_cells(cells, &pair.geo_x, &pair.truth, chunk, |rec: &mut MapRecord, s| {
            (rec.auc, rec.mean_error, rec.curve) = (s.auc, s.mean, s.curve);
        })?;
    let references = all.split_off(n_methods);
    Ok(ShotPairReport {
        pair: pair.id.clone(),
        n_x: pair.mesh_x.n_vertices(),
        n_y: pair.mesh_y.n_vertices(),
        n_truth: pair.truth.len(),
        setting: setting.clone(),
        q: setting.q(),
        q_kept: kept.kept.len(),
        seconds_shot,
        seconds_prepare: pair.seconds,
        seconds_eval,
        records: all,
        references,
    })
}

#[allow(clippy::too_many_arguments)]
fn record(
    method: String,
    k: usize,
    t2s: &[u32],
    s2t: &[u32],
    (mass_x, mass_y): (&[f64], &[f64]),
    c1: &faer::Mat<f64>,
    c2: &faer::Mat<f64>,
    iterations: usize,
    stop: String,
    seconds: f64,
) -> MapRecord {
    let cr = if c1.nrows() == c2.ncols() && c1.ncols() == c2.nrows() {
        fmap::coupling_residual(c1.as_ref(), c2.as_ref()) / (c2.nrows() as f64).sqrt()
    } else {
        f64::NAN
    };
    MapRecord {
        method,
        k,
        auc: f64::NAN,
        mean_error: f64::NAN,
        curve: Vec::new(),
        coverage_yx: eval::coverage_area(t2s, mass_x),
        coverage_xy: eval::coverage_area(s2t, mass_y),
        coupling_residual_rel: cr,
        iterations,
        stop,
        seconds,
    }
}

/// One line of the must-reach check (issue 6): in the SHOT setting of a pair, is CFM's AUC at
/// least FM's and FMN's, and CFM's coverage at least FM's?
#[derive(Debug, Clone, Serialize)]
pub struct MustReach {
    /// Pair id.
    pub pair: String,
    /// CFM's AUC.
    pub auc_cfm: f64,
    /// FM's AUC.
    pub auc_fm: f64,
    /// FMN's AUC.
    pub auc_fmn: f64,
    /// CFM's coverage of X.
    pub coverage_cfm: f64,
    /// FM's coverage of X.
    pub coverage_fm: f64,
    /// `auc_cfm ≥ auc_fm` and `auc_cfm ≥ auc_fmn`.
    pub auc_holds: bool,
    /// `coverage_cfm ≥ coverage_fm`.
    pub coverage_holds: bool,
}

/// The must-reach lines of the reports that have `fm`, `fmn` and `cfm` records.
pub fn must_reach(reports: &[ShotPairReport]) -> Vec<MustReach> {
    reports
        .iter()
        .filter_map(|r| {
            let get = |m: &str| r.records.iter().find(|x| x.method == m);
            let (fm, fmn, cfm) = (get("fm")?, get("fmn")?, get("cfm")?);
            Some(MustReach {
                pair: r.pair.clone(),
                auc_cfm: cfm.auc,
                auc_fm: fm.auc,
                auc_fmn: fmn.auc,
                coverage_cfm: cfm.coverage_yx,
                coverage_fm: fm.coverage_yx,
                auc_holds: cfm.auc >= fm.auc && cfm.auc >= fmn.auc,
                coverage_holds: cfm.coverage_yx >= fm.coverage_yx,
            })
        })
        .collect()
}
