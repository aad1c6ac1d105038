//! The options of the matching pipeline ([`MatchOptions`]), typed so that every value a caller
//! can build is one the pipeline runs as written, and its errors ([`MatchError`]).

use faer::Mat;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::descriptors::shot::{ShotError, ShotOptions};
use crate::descriptors::{self, DescriptorError};
use crate::fmap::fm::{LapMask, PyFmOptions};
use crate::fmap::{self, FmapError};
use crate::mesh::TriMesh;
use crate::mesh::simplify::SimplifyError;
use crate::refine::{IcpOptions, RefineError, ZoomOutOptions};
use crate::spectral::laplacian::OperatorError;
use crate::spectral::{self, SpectralBasis, SpectralError};

use super::proxy::ProxyPlan;

/// How the initial functional maps are computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Functional maps with the pyFM-style energy (docs/MATH.md §4.3): descriptor
    /// preservation, Laplacian and descriptor commutativity and the orientation-preserving
    /// term ([`MatchOptions::pyfm`]), minimised by L-BFGS. The default, and the only
    /// single-direction method: only C1 is solved and refined, both point maps come from the
    /// refined C1 (`target_to_source` by R1 for each target vertex, `source_to_target` by R1
    /// for each source vertex) and C2 is the map induced by `source_to_target`.
    Fm,
    /// Functional maps with the Laplacian-commutativity mask (closed form, §4.2, weight
    /// [`MatchOptions::fm_mu`]), each direction solved and refined on its own.
    #[serde(rename = "fm-reg")]
    FmReg,
    /// Coupled functional maps (paper eq. 10; [`MatchOptions::cfm`]), started from the
    /// oriented FM maps when [`MatchOptions::cfm_init_oriented`]; both directions refined.
    Cfm,
    /// Functional map network of the two shapes (paper eq. 11); both directions refined.
    Fmn,
}

/// The ZoomOut refinement of [`Refinement::ZoomOut`]: from `k_init` to `k`, one basis function
/// more per side every iteration (or `step`).
///
/// With [`Method::Fm`] (one direction): the ZoomOut of C1 on the samples (or at full
/// resolution), then `full_iters` full-resolution iterations at size k, then both point maps
/// from C1 at full resolution. With the other methods C1 and C2 are refined on their own by
/// the same ZoomOut (`full_iters` is not used) and each gives its point map.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ZoomOutPlan {
    /// `Some(n)`: every iteration on n Euclidean farthest-point samples per shape (at least
    /// `k` are taken), started at the vertex farthest from the centroid so that nothing
    /// depends on the vertex order. `None`: every iteration at full resolution.
    pub samples: Option<usize>,
    /// Size increase per iteration (0 counts as 1).
    pub step: usize,
    /// Full-resolution iterations at the final size k after the ZoomOut ([`Method::Fm`]
    /// only), each one exact nearest-neighbour search of the target's vertices.
    pub full_iters: usize,
    /// The bijective refinement that takes over from the ZoomOut on the samples (with samples
    /// only; `full_iters` is then not used): with [`Method::Fm`] from C1's sample map and its
    /// converse, with the other methods from the sample maps of C1 and C2. `None`: none.
    pub bijective: Option<BijectivePlan>,
    /// With samples: which of them the iterations use ([`SampleSchedule`]).
    pub schedule: SampleSchedule,
}

/// Which samples the iterations of the sampled ZoomOut use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SampleSchedule {
    /// Every sample at every size (the default).
    #[default]
    All,
    /// A leading part that grows with the size ([`crate::refine::active_samples`]: about
    /// `samples · k / k_final`, in eighths), all of them in the last eighth of the sizes.
    Growing,
    /// With [`Method::Fm`] and the orientation retry on
    /// ([`MatchOptions::retry_below`]): the run and the retry as with [`Self::All`]; when the
    /// first run is kept, the growing schedule also runs from its initial map, both are
    /// paused at [`super::schedule_decision_size`] and scored on the samples
    /// ([`super::ScheduleScores`]), and the growing one goes on only when it is better on all
    /// four measures ([`super::dominates`]). Otherwise as [`Self::All`].
    Both,
}

/// The bijective ZoomOut ([`crate::refine::bijective_zoomout_subsampled`]) that takes over
/// from the ZoomOut of C1 on the samples at size `k_start` (at k_init or below: from the
/// initial map): both directions from `k_start` to k by `step`, `final_iters` more
/// iterations at k, then `full_iters` bijective iterations at full resolution and both point
/// maps from the stacked embeddings (instead of `ZoomOutPlan::full_iters`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BijectivePlan {
    /// Size at which the bijective stage takes over (clamped to [k_init, k]).
    pub k_start: usize,
    /// Size increase per bijective iteration (0 counts as 1).
    pub step: usize,
    /// Iterations at k after the size has reached it.
    pub final_iters: usize,
    /// Bijective iterations at full resolution.
    pub full_iters: usize,
}

impl Default for ZoomOutPlan {
    /// 2000 samples, step 1, one full-resolution iteration (bench/MATCH.md).
    fn default() -> Self {
        Self {
            samples: Some(2000),
            step: 1,
            full_iters: 1,
            bijective: None,
            schedule: SampleSchedule::All,
        }
    }
}

impl ZoomOutPlan {
    /// The ZoomOut options to the final size `k`.
    pub(crate) fn options(&self, k: usize) -> ZoomOutOptions {
        ZoomOutOptions {
            k_final: k,
            step: self.step.max(1),
            grow: self.schedule == SampleSchedule::Growing,
        }
    }

    /// The number of samples per shape for final size `k`, `None` at full resolution.
    pub(crate) fn sample_count(&self, k: usize) -> Option<usize> {
        self.samples.map(|n| n.max(k))
    }
}

/// Refinement of the initial maps. Serialised (in reports) as its [`Refinement::name`].
#[derive(Debug, Clone, PartialEq)]
pub enum Refinement {
    /// None: point maps straight from the initial maps at `k_init`.
    None,
    /// ZoomOut from `k_init` to `k` (the default, [`ZoomOutPlan::default`]).
    ZoomOut(ZoomOutPlan),
    /// ICP at `k_init`, in both directions.
    Icp(IcpOptions),
}

impl Default for Refinement {
    fn default() -> Self {
        Refinement::ZoomOut(ZoomOutPlan::default())
    }
}

impl Refinement {
    /// `none`, `zoomout` or `icp`.
    pub fn name(&self) -> &'static str {
        match self {
            Refinement::None => "none",
            Refinement::ZoomOut(_) => "zoomout",
            Refinement::Icp(_) => "icp",
        }
    }
}

impl Serialize for Refinement {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

/// Descriptor families of the pipeline. Serialised (and parsed, see
/// [`Descriptors::parse`]) as the lowercase names `wks`, `hks`, `landmarks`, `shot`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Descriptors {
    /// Wave kernel signature (plus landmark wave kernels when landmarks are given).
    Wks,
    /// Heat kernel signature (plus landmark heat kernels when landmarks are given).
    Hks,
    /// Landmark wave kernels only (needs landmarks).
    Landmarks,
    /// SHOT ([`crate::descriptors::shot`], options [`DescriptorOptions::shot`]) on both
    /// meshes, every column (plus landmark wave kernels when landmarks are given). Extrinsic:
    /// it tells left from right, which the intrinsic signatures cannot.
    Shot,
}

impl Descriptors {
    /// Every family, in documentation order.
    pub const ALL: [Descriptors; 4] =
        [Descriptors::Wks, Descriptors::Hks, Descriptors::Landmarks, Descriptors::Shot];

    /// The lowercase name (the serde and command-line spelling).
    pub fn name(self) -> &'static str {
        match self {
            Descriptors::Wks => "wks",
            Descriptors::Hks => "hks",
            Descriptors::Landmarks => "landmarks",
            Descriptors::Shot => "shot",
        }
    }

    /// Parses a name of [`Descriptors::name`].
    pub fn parse(s: &str) -> Option<Descriptors> {
        Descriptors::ALL.into_iter().find(|d| d.name() == s)
    }
}

/// The descriptor fields of the initial maps: the family, its settings, and extra user fields.
/// They become coefficients by [`crate::descriptors::coefficients`] at size `k_init`.
#[derive(Debug, Clone)]
pub struct DescriptorOptions {
    /// Descriptor family (default WKS).
    pub family: Descriptors,
    /// Keep every `step`-th column of the WKS/HKS signature (pyFM `subsample_step`; default 5,
    /// 0 counts as 1; SHOT keeps every column).
    pub step: usize,
    /// Eigenpairs the spectral descriptors (WKS, HKS, landmark kernels) are computed from:
    /// `Some(b)` with `0 < b < k` takes the first b, anything else (the default `None`) all k.
    /// Fewer eigenpairs give smoother signatures (bench/MATCH.md: 50 of 100 fixes the
    /// cat/lion pair but flips FAUST).
    pub band: Option<usize>,
    /// SHOT settings of [`Descriptors::Shot`] (radius relative to √area, so the descriptor is
    /// scale-invariant).
    pub shot: ShotOptions,
    /// Extra user fields `(F, G)`: F is n_source×q, G is n_target×q, appended to the built-in
    /// descriptors (checked: one row per vertex, equal q, all finite).
    pub user_fields: Option<(Mat<f64>, Mat<f64>)>,
}

impl Default for DescriptorOptions {
    fn default() -> Self {
        Self {
            family: Descriptors::Wks,
            step: 5,
            band: None,
            shot: ShotOptions::default(),
            user_fields: None,
        }
    }
}

impl DescriptorOptions {
    /// The number of eigenpairs the spectral descriptors use with bases of `k` pairs.
    pub(crate) fn band(&self, k: usize) -> usize {
        match self.band {
            Some(b) if b > 0 && b < k => b,
            _ => k,
        }
    }
}

/// Options of [`super::match_shapes`]. The default is the measured default path (module docs
/// of [`crate::pipeline`]): WKS, [`Method::Fm`] at k_init = 20, ZoomOut to k = 100 on 2000
/// samples, orientation retry below 0.5.
#[derive(Debug, Clone)]
pub struct MatchOptions {
    /// Final basis size (ZoomOut target); the eigenbases are computed with this many pairs.
    pub k: usize,
    /// Basis size of the initial maps.
    pub k_init: usize,
    /// Initial-map method.
    pub method: Method,
    /// Optional landmark pairs `(source_vertex, target_vertex)`: their wave (or, with HKS,
    /// heat) kernels are added to the descriptors.
    pub landmarks: Vec<(usize, usize)>,
    /// Descriptor fields.
    pub descriptors: DescriptorOptions,
    /// Weights and L-BFGS settings of [`Method::Fm`], of the oriented start of
    /// [`Method::Cfm`] and of the reflective self-map (`c00` is set by the pipeline).
    pub pyfm: PyFmOptions,
    /// Weight μ of the Laplacian-commutativity mask of [`Method::FmReg`].
    pub fm_mu: f64,
    /// CFM options of [`Method::Cfm`] (its iteration budget bounds the solve time; its `init`
    /// is used only without `cfm_init_oriented`).
    pub cfm: fmap::coupled::CfmOptions,
    /// For [`Method::Cfm`]: start CFM from the oriented FM maps of [`Method::Fm`] instead of
    /// `cfm.init` (CFM's energy has no orientation term of its own).
    pub cfm_init_oriented: bool,
    /// Refinement.
    pub refine: Refinement,
    /// Orientation retry of [`Method::Fm`] with the ZoomOut on samples (the default path; not
    /// used otherwise): `Some(t)` (default 0.5) retries when the orientation score
    /// ([`super::Diagnostics::orientation`]) of the first run's map at
    /// [`super::decision_size`] (its sample map carried to every target vertex) is below t,
    /// `None` never. The retry runs the pipeline to that size again from descriptors on half
    /// the eigenpairs (not for SHOT without landmarks, which does not depend on them) and, when
    /// the score is negative (a mirror map) and the descriptors are intrinsic (WKS/HKS without
    /// landmarks or user fields), from the first map composed with the source's reflective
    /// self-map; only the best-oriented candidate is refined to the end. The score is
    /// 1 − 2·(area fraction mapped mirrored), so 0.5 retries when more than a quarter of the
    /// target is folded onto its mirror image, and any t ≤ −1 never fires. Like the FM's
    /// orientation term, the score takes each mesh's outward side per component from
    /// [`TriMesh::outward_orientation`]; a surface without a clear outward side (a flat or
    /// saddle-like open piece) gets none, and the retry is best off there. See bench/MATCH.md.
    pub retry_below: Option<f64>,
    /// Which meshes are matched through coarse proxies and how coarse ([`ProxyPlan`]): the
    /// default leaves meshes up to 60 000 vertices as they are.
    pub proxy: ProxyPlan,
}

impl Default for MatchOptions {
    fn default() -> Self {
        let mut cfm = fmap::coupled::CfmOptions::default();
        // 80 NCG iterations: measured to reach most of the attainable accuracy at k = q = 100
        // in under 0.3 s (bench/MATCH.md).
        cfm.optim.max_iter = 80;
        Self {
            k: 100,
            k_init: 20,
            method: Method::Fm,
            landmarks: Vec::new(),
            descriptors: DescriptorOptions::default(),
            pyfm: PyFmOptions {
                w_descr: 1e-1,
                w_lap: 1e-3,
                w_dcomm: 1.0,
                w_orient: 1.0,
                canonical_weights: true,
                lap_mask: LapMask::Resolvent { gamma: 0.5 },
                ..PyFmOptions::default()
            },
            fm_mu: 1e-1,
            cfm,
            cfm_init_oriented: true,
            refine: Refinement::default(),
            retry_below: Some(0.5),
            proxy: ProxyPlan::default(),
        }
    }
}

impl MatchOptions {
    /// The ZoomOut plan when the refinement is ZoomOut.
    pub(crate) fn zoomout_plan(&self) -> Option<&ZoomOutPlan> {
        match &self.refine {
            Refinement::ZoomOut(plan) => Some(plan),
            _ => None,
        }
    }
}

/// Errors of the pipeline, naming the stage and the offending value.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum MatchError {
    /// `k_init` or `k` is out of range.
    #[error("invalid basis sizes: k_init = {k_init}, k = {k} (need 2 ≤ k_init ≤ k ≤ {max})")]
    InvalidK {
        /// Requested initial size.
        k_init: usize,
        /// Requested final size.
        k: usize,
        /// Largest k the smaller mesh allows.
        max: usize,
    },
    /// A landmark index is out of range.
    #[error(
        "landmark {row}: {which} vertex {vertex} is out of range (the {which} has {n_vertices} vertices)"
    )]
    LandmarkOutOfRange {
        /// Row of the landmark list (0-based).
        row: usize,
        /// "source" or "target".
        which: &'static str,
        /// The index.
        vertex: usize,
        /// Vertex count of that mesh.
        n_vertices: usize,
    },
    /// Operator construction failed.
    #[error("{which}: {source}")]
    Operator {
        /// "source" or "target".
        which: &'static str,
        /// Cause.
        source: OperatorError,
    },
    /// The eigensolver failed.
    #[error("{which}: {source}")]
    Spectral {
        /// "source" or "target".
        which: &'static str,
        /// Cause.
        source: SpectralError,
    },
    /// Descriptor computation failed.
    #[error("descriptors: {0}")]
    Descriptor(#[from] DescriptorError),
    /// SHOT failed on one shape.
    #[error("SHOT on the {which}: {source}")]
    Shot {
        /// "source" or "target".
        which: &'static str,
        /// Cause.
        source: ShotError,
    },
    /// A functional-map solver failed.
    #[error("functional map: {0}")]
    Fmap(#[from] FmapError),
    /// Refinement failed.
    #[error("refinement: {0}")]
    Refine(RefineError),
    /// A basis handed to [`super::match_bases`] does not fit its mesh or has too few pairs.
    #[error(
        "{which} basis has {k} pairs on {rows} vertices; need at least {need_k} pairs on {n_vertices} vertices"
    )]
    BasisMismatch {
        /// "source" or "target".
        which: &'static str,
        /// Pairs in the basis.
        k: usize,
        /// Rows of its eigenvectors.
        rows: usize,
        /// Pairs needed (`opts.k`).
        need_k: usize,
        /// Vertices of the mesh.
        n_vertices: usize,
    },
    /// A user descriptor field is invalid (wrong row count, non-finite entry, or the two
    /// shapes' fields have different column counts).
    #[error("user descriptors of the {which}: {source}")]
    UserDescriptors {
        /// "source", "target" or "source/target".
        which: &'static str,
        /// Cause.
        source: DescriptorError,
    },
    /// Landmark descriptors were asked for without landmarks.
    #[error("landmark descriptors need at least one landmark pair")]
    NoLandmarks,
    /// A start map handed to [`super::match_bases_from`] does not fit the meshes.
    #[error("start map: {0}")]
    StartMap(String),
    /// The proxy of a large mesh could not be built ([`ProxyPlan`]).
    #[error("proxy of the {which}: {source}")]
    Proxy {
        /// "source" or "target".
        which: &'static str,
        /// Cause.
        source: SimplifyError,
    },
    /// The caller's cancel flag was raised.
    #[error("cancelled")]
    Cancelled,
}

impl From<RefineError> for MatchError {
    fn from(e: RefineError) -> Self {
        match e {
            RefineError::Cancelled => MatchError::Cancelled,
            e => MatchError::Refine(e),
        }
    }
}

/// The sizes, the user fields and the landmarks of `opts` against the two meshes.
pub(crate) fn check_options(
    source: &TriMesh,
    target: &TriMesh,
    opts: &MatchOptions,
) -> Result<(), MatchError> {
    let max = spectral::max_k(source.n_vertices().min(target.n_vertices()));
    if opts.k_init < 2 || opts.k_init > opts.k || opts.k > max {
        return Err(MatchError::InvalidK { k_init: opts.k_init, k: opts.k, max });
    }
    if let Some((f, g)) = &opts.descriptors.user_fields {
        for (which, m, n) in
            [("source", f, source.n_vertices()), ("target", g, target.n_vertices())]
        {
            descriptors::validate_field(m.as_ref(), n)
                .map_err(|source| MatchError::UserDescriptors { which, source })?;
        }
        if f.ncols() != g.ncols() {
            return Err(MatchError::UserDescriptors {
                which: "source/target",
                source: DescriptorError::ColumnMismatch { x: f.ncols(), y: g.ncols() },
            });
        }
    }
    for (row, &(s, t)) in opts.landmarks.iter().enumerate() {
        for (which, vertex, n) in
            [("source", s, source.n_vertices()), ("target", t, target.n_vertices())]
        {
            if vertex >= n {
                return Err(MatchError::LandmarkOutOfRange { row, which, vertex, n_vertices: n });
            }
        }
    }
    Ok(())
}

/// [`check_options`], and that each basis has at least `opts.k` pairs on its mesh's vertices.
pub(crate) fn check_inputs(
    source: &TriMesh,
    target: &TriMesh,
    bx: &SpectralBasis,
    by: &SpectralBasis,
    opts: &MatchOptions,
) -> Result<(), MatchError> {
    check_options(source, target, opts)?;
    for (which, b, mesh) in [("source", bx, source), ("target", by, target)] {
        if b.k() < opts.k || b.eigenvectors.nrows() != mesh.n_vertices() {
            return Err(MatchError::BasisMismatch {
                which,
                k: b.k(),
                rows: b.eigenvectors.nrows(),
                need_k: opts.k,
                n_vertices: mesh.n_vertices(),
            });
        }
    }
    Ok(())
}
