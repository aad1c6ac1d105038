//! The end-to-end matching pipeline behind `cfm match` (and the service's `/match`):
//! two meshes in, two point maps and the functional maps out.
//!
//! # The default path
//! Measured against pyFM 1.3.1 in bench/MATCH.md; every stage is one function:
//! 1. [`basis`]: Laplacian and eigenbasis of each shape ([`crate::spectral`], k = 100 pairs),
//!    on two threads; everything after works on the unit-area copies
//!    ([`crate::spectral::UnitAreaBasis`]).
//! 2. `initial::initial_maps`: WKS (every 5th of 100 energies; plus landmark wave kernels
//!    when landmarks are given, plus user fields), turned into coefficients on the first
//!    `k_init` = 20 eigenvectors by [`crate::descriptors::coefficients`]; the initial map by
//!    [`Method::Fm`]: the pyFM-style energy with descriptor commutativity and the
//!    orientation-preserving term (docs/MATH.md §4.3; operators from
//!    [`crate::descriptors::multiplication_operators`] and
//!    [`crate::descriptors::orientation_operators`]), pyFM 1.3.1 weight normalisation, L-BFGS.
//! 3. `refinement::refine`: ZoomOut from `k_init` to `k` (step 1) on 2000 farthest-point
//!    samples per shape (started at the vertex farthest from the centroid, so nothing depends
//!    on the vertex order), one full-resolution iteration at `k`, then both point maps from
//!    the refined C1 at full resolution ([`ZoomOutPlan`]).
//! 4. `retry::run_with_retry`: the orientation retry ([`MatchOptions::retry_below`], default
//!    0.5), on the sampled ZoomOut of step 3. The run pauses a quarter of the way from k_init
//!    to k ([`decision_size`]: 40 for 20 → 100), and its sample map, carried to every target
//!    vertex (each takes the match of its nearest target sample), is scored
//!    ([`crate::eval::orientation::map_orientation`]). When the score is below the threshold,
//!    i.e. more than a quarter of the target is mapped mirrored, the pipeline is also run to
//!    the same size from WKS on half the eigenpairs and, when the score is negative (a mirror
//!    map), from the first map composed with the source's reflective self-map
//!    ([`reflective_self_map`], its ZoomOut also stopped at that size); only the candidate of
//!    highest score goes on (the rest of its ZoomOut, its full-resolution iteration and final
//!    searches), so the returned map is that of its run alone. No ground truth is involved.
//!    On every pair of the data folder and the held-out pairs the decision falls as it would
//!    on the first full-resolution maps at the final size. It fires on cat/lion (first score
//!    0.33; the half-band map, 0.90, is kept), on the non-isometric gorilla/man pair (0.23;
//!    the first map is kept) and on the held-out FAUST 012 → BCICP 001 (−0.53; the mirror
//!    repair, 0.70, is kept), and on no other pair, whose scores there are 0.69–0.95
//!    (bench/MATCH.md).
//!
//! Not the default yet: with [`SampleSchedule::Both`], when the first run is kept, a second
//! ZoomOut from its initial map fits each size on a leading part of the samples that grows
//! with the size ([`SampleSchedule::Growing`]). Both are paused three quarters of the way
//! ([`schedule_decision_size`]: 80 for 20 → 100) and scored on the samples
//! ([`ScheduleScores`]: orientation, coverage, round trip, ‖C2C1 − I‖); the growing run goes
//! on only when it is better on all four ([`dominates`]). The two land in different basins on
//! some pairs (FAUST 000/012: 0.0455 with every sample, 0.0199 growing), and the scores tell
//! them apart without ground truth (bench/MATCH.md, which says why it is not the default).
//!
//! Meshes above [`MatchOptions::proxy`]'s threshold (60 000 vertices by default) are matched
//! through coarse proxies, and the point maps lifted to every vertex ([`proxy`]).
//!
//! [`Method::Cfm`] (started from the oriented FM maps), [`Method::FmReg`] and [`Method::Fmn`]
//! return two independently computed maps, `target_to_source` from `C1` and
//! `source_to_target` from `C2`.
//!
//! Conventions: the source is X (basis Φ, n_X×k), the target is Y (Ψ, n_Y×k); `C1` is
//! k_Y×k_X and maps X-coefficients to Y-coefficients, `C2` is k_X×k_Y. `target_to_source[y]`
//! is the source vertex matched to target vertex `y`.

mod diagnostics;
mod initial;
mod options;
pub mod proxy;
mod refinement;
pub mod report;
mod retry;
mod schedules;

use std::time::Instant;

pub use diagnostics::{Diagnostics, MatchResult, RetryCandidate, RetryStart, spectral_energy_of};
pub use options::{
    BijectivePlan, DescriptorOptions, Descriptors, MatchError, MatchOptions, Method, Refinement,
    SampleSchedule, ZoomOutPlan,
};
pub use proxy::{Proxies, ProxyPlan};
pub use retry::{decision_size, reflective_self_map, schedule_decision_size};
pub use schedules::{ScheduleScores, dominates};

use crate::fmap;
use crate::mesh::{MeshId, TriMesh};
use crate::spectral::laplacian::{BasisKey, Laplacian, LaplacianOptions};
use crate::spectral::{self, EigenOptions, SpectralBasis, SpectralError, UnitAreaBasis};
use crate::util::progress;

/// The cache key of the basis [`basis`] computes for the mesh of content hash `mesh`
/// ([`TriMesh::content_hash`]): the default Laplacian options (lumped mass, no mollification).
/// A cache of pipeline bases keys them by this and nothing else.
pub fn basis_key(mesh: MeshId) -> BasisKey {
    let o = LaplacianOptions::default();
    BasisKey { mesh, mass: o.mass, mollify: o.mollify }
}

/// The eigenbasis the pipeline uses for `mesh`: default Laplacian options (cotangent S, lumped
/// mass), `k` pairs, under the key [`basis_key`]`(mesh.content_hash())`. `which` ("source" or
/// "target") names the shape in errors. This is the value a cache may keep and hand to
/// [`match_bases`].
pub fn basis(
    mesh: &TriMesh,
    k: usize,
    which: &'static str,
    cancel: Option<&dyn Fn() -> bool>,
) -> Result<SpectralBasis, MatchError> {
    let lap = Laplacian::new(mesh, &LaplacianOptions::default())
        .map_err(|source| MatchError::Operator { which, source })?;
    spectral::eigenbasis(&lap, &EigenOptions { k, ..Default::default() }, cancel).map_err(
        |source| match source {
            SpectralError::Cancelled => MatchError::Cancelled,
            source => MatchError::Spectral { which, source },
        },
    )
}

/// Matches `source` (X) to `target` (Y); see the module docs. A mesh above the threshold of
/// `opts.proxy` is matched through its proxy ([`Proxies`]): the pipeline runs on the proxies
/// and both point maps are lifted to every vertex (stages `proxy` and `lift` in `seconds`,
/// the proxies' sizes in [`Diagnostics::proxy`]). `cancel`, when given, is polled in every
/// long loop; [`MatchError::Cancelled`] when it says so.
pub fn match_shapes(
    source: &TriMesh,
    target: &TriMesh,
    opts: &MatchOptions,
    cancel: Option<&dyn Fn() -> bool>,
) -> Result<MatchResult, MatchError> {
    let cancel = crate::util::cancel_or_never(cancel);
    options::check_options(source, target, opts)?;
    let t = Instant::now();
    if opts.proxy.applies(source.n_vertices()) || opts.proxy.applies(target.n_vertices()) {
        progress::stage("proxies of the large meshes");
    }
    let proxies = Proxies::new(source, target, &opts.proxy)?;
    let proxy_secs = t.elapsed().as_secs_f64();
    let (ws, wt) = proxies.working(source, target);
    let wopts = proxies.working_options(source, target, opts);
    let t = Instant::now();
    progress::stage("eigenbases");
    // The two eigenbases on two threads, stopped together.
    let (bx, by) = crate::util::join::join_cancellable(
        cancel,
        |c| basis(ws, opts.k, "source", Some(c)),
        |c| basis(wt, opts.k, "target", Some(c)),
        Result::is_err,
    );
    let by = by.unwrap_or(Err(MatchError::Cancelled));
    let (bx, by) = (bx?, by?);
    let secs = t.elapsed().as_secs_f64();
    let mut r = match_bases(ws, wt, &bx, &by, &wopts, Some(cancel))?;
    r.seconds.insert(0, ("eigenbases", secs));
    if proxies.any() {
        r.seconds.insert(0, ("proxy", proxy_secs));
    }
    Ok(proxies.lift(source, target, r))
}

/// The pipeline after the eigenbases: `bx` and `by` are the bases of `source` and `target`
/// (as from [`basis`], possibly cached) with at least `opts.k` pairs each; only their first
/// `opts.k` pairs are used. The result's `seconds` has no "eigenbases" stage; when the
/// orientation retry ([`MatchOptions::retry_below`]) runs, they are the first run's stages plus
/// an "orientation_retry" stage with the time of the extra runs, and the returned maps and
/// diagnostics are those of the kept candidate. `cancel` as in [`match_shapes`].
pub fn match_bases(
    source: &TriMesh,
    target: &TriMesh,
    bx: &SpectralBasis,
    by: &SpectralBasis,
    opts: &MatchOptions,
    cancel: Option<&dyn Fn() -> bool>,
) -> Result<MatchResult, MatchError> {
    let cancel = crate::util::cancel_or_never(cancel);
    options::check_inputs(source, target, bx, by, opts)?;
    let (tx, ty);
    let (bx, by) = if bx.k() > opts.k || by.k() > opts.k {
        tx = bx.truncated(opts.k);
        ty = by.truncated(opts.k);
        (&tx, &ty)
    } else {
        (bx, by)
    };
    retry::run_with_retry(source, target, bx, by, opts, cancel)
}

/// The pipeline's refinement from a given correspondence instead of descriptors: the
/// functional map (k_init×k_init) of `start` (for each target vertex a source vertex, length
/// n_target) is refined as [`match_bases`] refines the initial map of [`Method::Fm`] (the
/// single-direction path, with `opts.refine`'s ZoomOut plan, or the default plan when the
/// refinement is not ZoomOut; the method, the descriptors and the orientation retry are not
/// used). With the default options this is the mirror repair's second half.
///
/// # Errors
/// [`MatchError::StartMap`] when `start` has the wrong length or an out-of-range entry, and
/// the errors of [`match_bases`].
pub fn match_bases_from(
    source: &TriMesh,
    target: &TriMesh,
    bx: &SpectralBasis,
    by: &SpectralBasis,
    start: &[u32],
    opts: &MatchOptions,
    cancel: Option<&dyn Fn() -> bool>,
) -> Result<MatchResult, MatchError> {
    let cancel = crate::util::cancel_or_never(cancel);
    let (nx, ny) = (source.n_vertices(), target.n_vertices());
    if start.len() != ny {
        return Err(MatchError::StartMap(format!(
            "{} entries for a target of {ny} vertices",
            start.len()
        )));
    }
    if let Some((y, &x)) = start.iter().enumerate().find(|(_, x)| **x as usize >= nx) {
        return Err(MatchError::StartMap(format!(
            "entry {y} is source vertex {x}, but the source has {nx} vertices"
        )));
    }
    let plan = opts.zoomout_plan().copied().unwrap_or_default();
    let opts =
        &MatchOptions { method: Method::Fm, refine: Refinement::ZoomOut(plan), ..opts.clone() };
    options::check_inputs(source, target, bx, by, opts)?;
    let (bx, by) = (&bx.truncated(opts.k), &by.truncated(opts.k));
    run_once(source, target, bx, by, opts, Some(start), cancel)
}

/// One pass of the pipeline (see [`match_bases`]; `bx`, `by` with exactly `opts.k` pairs):
/// the initial maps from the descriptors, or, when `start` is given (one source vertex per
/// target vertex), that point map's functional map at size k_init; then the refinement and
/// the diagnostics.
fn run_once(
    source: &TriMesh,
    target: &TriMesh,
    bx: &SpectralBasis,
    by: &SpectralBasis,
    opts: &MatchOptions,
    start: Option<&[u32]>,
    cancel: &dyn Fn() -> bool,
) -> Result<MatchResult, MatchError> {
    let mut run = Started::new((source, target), (bx, by), opts, start, cancel)?;
    let t = Instant::now();
    let maps = (run.init.c1.clone(), run.init.c2.clone());
    let r = refinement::refine((source, target), (&run.ux, &run.uy), maps, opts, cancel)?;
    run.seconds.push(("refine_and_pointmaps", t.elapsed().as_secs_f64()));
    Ok(run.finish((source, target), r))
}

/// A pass of the pipeline up to its refinement: the unit-area bases, the initial maps and the
/// stage times so far ([`run_once`] without its refinement).
struct Started {
    ux: UnitAreaBasis,
    uy: UnitAreaBasis,
    init: initial::InitialMaps,
    coupling_residual_initial: f64,
    seconds: Vec<(&'static str, f64)>,
}

impl Started {
    /// The unit-area bases and the initial maps (from `start` when given), as [`run_once`].
    fn new(
        (source, target): (&TriMesh, &TriMesh),
        (bx, by): (&SpectralBasis, &SpectralBasis),
        opts: &MatchOptions,
        start: Option<&[u32]>,
        cancel: &dyn Fn() -> bool,
    ) -> Result<Self, MatchError> {
        let mut seconds = Vec::new();
        // Everything below works on unit-area copies (docs/MATH.md §1.1), so that C1 is
        // orthogonal for an isometry whatever the two shapes' units, and the spectral
        // embeddings of both shapes have the same scale for nearest neighbours.
        let t = Instant::now();
        let (ux, uy) = (UnitAreaBasis::new(bx), UnitAreaBasis::new(by));
        let init = match start {
            Some(t2s0) => {
                let init = initial::from_start_map(&ux, &uy, t2s0, opts);
                seconds.push(("initial_maps", t.elapsed().as_secs_f64()));
                init
            }
            None => {
                let (meshes, bases, units) = ((source, target), (bx, by), (&ux, &uy));
                initial::initial_maps(meshes, bases, units, opts, &mut seconds, cancel)?
            }
        };
        let coupling_residual_initial = fmap::coupling_residual(init.c1.as_ref(), init.c2.as_ref());
        Ok(Self { ux, uy, init, coupling_residual_initial, seconds })
    }

    /// The result of the refined maps `r`, with their diagnostics.
    fn finish(self, (source, target): (&TriMesh, &TriMesh), r: refinement::Refined) -> MatchResult {
        let (phi, psi) = (self.ux.eigenvectors.as_ref(), self.uy.eigenvectors.as_ref());
        let diagnostics = Diagnostics {
            spectral_energy: diagnostics::spectral_energy(
                phi,
                psi,
                &self.uy.mass,
                r.c1.as_ref(),
                &r.t2s,
            ),
            orientation: crate::eval::orientation::map_orientation(source, target, &r.t2s),
            iterations: self.init.iterations,
            objective: self.init.objective,
            coupling_residual_initial: self.coupling_residual_initial,
            coupling_residual: fmap::coupling_residual(r.c1.as_ref(), r.c2.as_ref()),
            descriptors: self.init.descriptors,
            orientation_retry: Vec::new(),
            schedules: Vec::new(),
            proxy: None,
        };
        MatchResult {
            target_to_source: r.t2s,
            source_to_target: r.s2t,
            c1: r.c1,
            c2: r.c2,
            diagnostics,
            seconds: self.seconds,
        }
    }
}
