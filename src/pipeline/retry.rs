//! The orientation retry of the default path ([`MatchOptions::retry_below`]) and the
//! reflective self-map its mirror repair composes with ([`reflective_self_map`]).

use std::time::Instant;

use faer::Mat;

use super::diagnostics::{MatchResult, RetryCandidate, RetryStart};
use super::initial::{fm_operators, spectral_signature};
use super::options::{
    DescriptorOptions, Descriptors, MatchError, MatchOptions, Method, ZoomOutPlan,
};
use super::refinement::{pointmap_maybe_hinted, samples};
use crate::descriptors;
use crate::fmap;
use crate::fmap::fm::{PyFmOptions, PyFmProblem};
use crate::mesh::TriMesh;
use crate::refine;
use crate::spectral::{self, SpectralBasis, UnitAreaBasis};

/// A candidate of the retry: where it started, its descriptor band and its result.
type Candidate = (RetryStart, usize, MatchResult);

/// One run of the pipeline ([`super::run_once`]) and, when its orientation score is below
/// `opts.retry_below` on the path the retry applies to ([`Method::Fm`] with ZoomOut), the
/// half-band and mirror-repair runs; returns the best-oriented candidate. `bx`, `by` have
/// exactly `opts.k` pairs.
pub(crate) fn run_with_retry(
    source: &TriMesh,
    target: &TriMesh,
    bx: &SpectralBasis,
    by: &SpectralBasis,
    opts: &MatchOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<MatchResult, MatchError> {
    let first = super::run_once(source, target, bx, by, opts, None, cancel)?;
    let score = first.diagnostics.orientation;
    let applies = opts.method == Method::Fm && opts.zoomout_plan().is_some();
    match opts.retry_below {
        Some(below) if applies && score < below => {}
        _ => return Ok(first),
    }
    let t = Instant::now();
    let band = opts.descriptors.band(opts.k);
    let mut candidates: Vec<Candidate> = vec![(RetryStart::Descriptors, band, first)];
    // SHOT alone does not depend on the eigenpairs: a half-band run would repeat the first.
    let spectral = opts.descriptors.family != Descriptors::Shot || !opts.landmarks.is_empty();
    if spectral && band / 2 >= 2 {
        let d = DescriptorOptions { band: Some(band / 2), ..opts.descriptors.clone() };
        let alt = MatchOptions { descriptors: d, ..opts.clone() };
        let r = super::run_once(source, target, bx, by, &alt, None, cancel)?;
        candidates.push((RetryStart::HalfBand, band / 2, r));
    }
    if score < 0.0 && mirror_repair_applies(opts) {
        let s = reflective_self_map(source, bx, opts, Some(cancel))?;
        let t2s0: Vec<u32> =
            candidates[0].2.target_to_source.iter().map(|&x| s[x as usize]).collect();
        let r = super::run_once(source, target, bx, by, opts, Some(&t2s0), cancel)?;
        candidates.push((RetryStart::Mirrored, band, r));
    }
    Ok(best_oriented(candidates, t.elapsed().as_secs_f64()))
}

/// The candidate of highest orientation score (the first one on ties, NaN never wins), with
/// the report of all candidates and the first run's stage times plus an "orientation_retry"
/// stage of `retry_seconds`.
fn best_oriented(mut candidates: Vec<Candidate>, retry_seconds: f64) -> MatchResult {
    let mut best = 0;
    for (i, c) in candidates.iter().enumerate() {
        if c.2.diagnostics.orientation > candidates[best].2.diagnostics.orientation {
            best = i;
        }
    }
    let report: Vec<RetryCandidate> = candidates
        .iter()
        .enumerate()
        .map(|(i, (start, descr_k, r))| RetryCandidate {
            start: *start,
            descr_k: *descr_k,
            orientation: r.diagnostics.orientation,
            spectral_energy: r.diagnostics.spectral_energy,
            selected: i == best,
        })
        .collect();
    let mut seconds = candidates[0].2.seconds.clone();
    seconds.push(("orientation_retry", retry_seconds));
    let mut chosen = candidates.swap_remove(best).2;
    chosen.diagnostics.orientation_retry = report;
    chosen.seconds = seconds;
    chosen
}

/// Whether the mirror repair may run: WKS or HKS only (intrinsic, so the same on a shape and
/// its mirror image), no landmarks and no user fields (which would tie the self-map to the
/// identity).
fn mirror_repair_applies(opts: &MatchOptions) -> bool {
    matches!(opts.descriptors.family, Descriptors::Wks | Descriptors::Hks)
        && opts.landmarks.is_empty()
        && opts.descriptors.user_fields.is_none()
}

/// An orientation-reversing self-map S of `mesh` (`s[i]` is the vertex matched to vertex `i`
/// under the shape's intrinsic reflective symmetry, e.g. left ↔ right on a human; length
/// n_vertices), found without landmarks: the pyFM-style FM from the shape to itself at
/// `opts.k_init` with its WKS/HKS (`opts.descriptors`' family, band and step; landmarks and
/// user fields are ignored, they would tie the map to the identity) on both sides, turned into
/// coefficients by [`descriptors::coefficients`], and the orientation term reversed (the second
/// copy's orientation operators negated, so the identity is penalised and a reflection
/// preferred), refined by ZoomOut to `opts.k` as `opts.refine` plans it (the default plan when
/// the refinement is not ZoomOut; its full-resolution iterations are not used), then one
/// full-resolution search. `basis` is the shape's basis as from [`super::basis`] with at least
/// `opts.k` pairs. A shape without a reflective symmetry gets the least distorted
/// orientation-reversing map the energy finds; its [`crate::eval::orientation::map_orientation`]
/// against the shape itself says how mirror-like it is.
///
/// # Errors
/// [`MatchError::InvalidK`] when k_init or k does not fit, and the descriptor and solver errors
/// of the pipeline.
pub fn reflective_self_map(
    mesh: &TriMesh,
    basis: &SpectralBasis,
    opts: &MatchOptions,
    cancel: Option<&dyn Fn() -> bool>,
) -> Result<Vec<u32>, MatchError> {
    let cancel = crate::util::cancel_or_never(cancel);
    let max = spectral::max_k(mesh.n_vertices()).min(basis.k());
    if opts.k_init < 2 || opts.k_init > opts.k || opts.k > max {
        return Err(MatchError::InvalidK { k_init: opts.k_init, k: opts.k, max });
    }
    let owned;
    let bx = if basis.k() > opts.k {
        owned = basis.truncated(opts.k);
        &owned
    } else {
        basis
    };
    let d = &opts.descriptors;
    let d = DescriptorOptions {
        family: if d.family == Descriptors::Hks { Descriptors::Hks } else { Descriptors::Wks },
        step: d.step,
        band: d.band,
        shot: d.shot,
        user_fields: None,
    };
    let band;
    let bd = if d.band(bx.k()) < bx.k() {
        band = bx.truncated(d.band(bx.k()));
        &band
    } else {
        bx
    };
    let f = spectral_signature(bd, &d)?.ok_or(MatchError::NoLandmarks)?;
    let u = UnitAreaBasis::new(bx);
    let c_init = reversed_fm(mesh, &u, f, opts, cancel)?;
    let plan = opts.zoomout_plan().copied().unwrap_or_default();
    self_zoomout(mesh, &u, c_init, &plan, opts.k, cancel)
}

/// The FM of the self-map at size k_init: the pyFM energy from the shape (fields `f`) to
/// itself with the second copy's orientation operators negated (`w_orient` at least 1).
fn reversed_fm(
    mesh: &TriMesh,
    u: &UnitAreaBasis,
    f: Mat<f64>,
    opts: &MatchOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<Mat<f64>, MatchError> {
    let ki = opts.k_init;
    let coef = descriptors::coefficients(u, u, f.clone(), f, ki)?;
    let ev = &u.eigenvalues[..ki];
    let po = PyFmOptions { c00: 1.0, w_orient: opts.pyfm.w_orient.max(1.0), ..opts.pyfm.clone() };
    let (dops, rops) = fm_operators(mesh, u.phi(ki), &u.mass, coef.f.as_ref(), po.w_orient)?;
    let reversed: Vec<Mat<f64>> =
        rops.iter().map(|m| Mat::from_fn(m.nrows(), m.ncols(), |i, j| -m[(i, j)])).collect();
    let p = PyFmProblem {
        a: coef.a.as_ref(),
        b: coef.a.as_ref(),
        evals_x: ev,
        evals_y: ev,
        descr_ops_x: &dops,
        descr_ops_y: &dops,
        orient_ops_x: &rops,
        orient_ops_y: &reversed,
    };
    Ok(fmap::fm::fm_pyfm(p, &po, cancel)?.c)
}

/// ZoomOut of the self-map's C (k_init×k_init) to `k` by `plan` (on its samples, or at full
/// resolution), then its point map at full resolution.
fn self_zoomout(
    mesh: &TriMesh,
    u: &UnitAreaBasis,
    c_init: Mat<f64>,
    plan: &ZoomOutPlan,
    k: usize,
    cancel: &dyn Fn() -> bool,
) -> Result<Vec<u32>, MatchError> {
    let phi = u.eigenvectors.as_ref();
    let zo = plan.options(k);
    match plan.sample_count(k) {
        Some(ns) => {
            let sx = samples(mesh.vertices(), ns);
            let c =
                refine::zoomout_subsampled(phi, phi, c_init.as_ref(), &sx, &sx, &zo, cancel)?.c1;
            pointmap_maybe_hinted(phi, phi, c.as_ref(), None, cancel)
        }
        None => Ok(refine::zoomout(phi, phi, &u.mass, c_init.as_ref(), &zo, cancel)?.pi_yx),
    }
}
