//! The orientation retry of the default path ([`MatchOptions::retry_below`]) and the
//! reflective self-map its mirror repair composes with ([`reflective_self_map`]).

use std::time::Instant;

use faer::Mat;

use super::Started;
use super::diagnostics::{MatchResult, RetryCandidate, RetryStart};
use super::initial::{fm_operators, spectral_signature};
use super::options::{
    DescriptorOptions, Descriptors, MatchError, MatchOptions, Method, SampleSchedule, ZoomOutPlan,
};
use super::refinement::{
    SampledProbe, SharedSamples, finish_sampled, pointmap_maybe_hinted, probe_sampled, refine,
    samples,
};
use crate::descriptors;
use crate::eval::orientation::map_orientation;
use crate::fmap;
use crate::fmap::fm::{PyFmOptions, PyFmProblem};
use crate::mesh::TriMesh;
use crate::refine;
use crate::spectral::{self, SpectralBasis, UnitAreaBasis};

/// A candidate of the retry, probed: where it started, its descriptor band, its initial maps
/// (`run`, an index into the list of runs: the two sample schedules share one), its sample
/// schedule and its sampled ZoomOut up to the first full-resolution map, with that map's
/// orientation score.
struct Candidate {
    start: RetryStart,
    band: usize,
    run: usize,
    schedule: SampleSchedule,
    probe: SampledProbe,
    score: f64,
}

/// The pipeline with the orientation retry ([`MatchOptions::retry_below`]), on the path it
/// applies to ([`Method::Fm`] with the sampled ZoomOut; any other path is one plain run).
/// `bx`, `by` have exactly `opts.k` pairs.
///
/// The first run goes as far as its probe ([`probe_sampled`]: the ZoomOut on the samples and
/// the first full-resolution map π_YX). When the orientation score of that map is below the
/// threshold, the half-band run and, for a negative score, the mirror repair are probed too;
/// only the candidate of the highest probe score (the first one on ties, NaN never wins) is
/// finished ([`finish_sampled`]), so a retry costs each further candidate's initial map and
/// probe, not its full-resolution iterations and final searches.
pub(crate) fn run_with_retry(
    source: &TriMesh,
    target: &TriMesh,
    bx: &SpectralBasis,
    by: &SpectralBasis,
    opts: &MatchOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<MatchResult, MatchError> {
    let meshes = (source, target);
    let (plan, below) = match (opts.zoomout_plan(), opts.retry_below) {
        (Some(plan), Some(below)) if opts.method == Method::Fm => (*plan, below),
        _ => return super::run_once(source, target, bx, by, opts, None, cancel),
    };
    // With both schedules the first run is probed with every sample first, then growing.
    let schedules: &[SampleSchedule] = match plan.schedule {
        SampleSchedule::Both => &[SampleSchedule::All, SampleSchedule::Growing],
        _ => std::slice::from_ref(&plan.schedule),
    };
    // Every candidate runs on the same samples: drawn by the first probe, reused by the rest.
    let drawn = SharedSamples::new();
    let probe = |run: &Started, schedule: SampleSchedule| {
        crate::util::progress::stage("ZoomOut on the samples");
        let plan = ZoomOutPlan { schedule, ..plan };
        let units = (&run.ux, &run.uy);
        probe_sampled(meshes, units, run.init.c1.as_ref(), (&plan, &drawn), opts.k, cancel)
    };
    let first = Started::new(meshes, (bx, by), opts, None, cancel)?;
    let t = Instant::now();
    let Some(p) = probe(&first, schedules[0])? else {
        // Not on samples: no probe, no retry.
        let mut first = first;
        let maps = (first.init.c1.clone(), first.init.c2.clone());
        let r = refine((source, target), (&first.ux, &first.uy), maps, opts, cancel)?;
        first.seconds.push(("refine_and_pointmaps", t.elapsed().as_secs_f64()));
        return Ok(first.finish(meshes, r));
    };
    let score = map_orientation(source, target, &p.t2s);
    let first_probe = t.elapsed().as_secs_f64();
    let first_probe_seconds = p.seconds;
    let band = opts.descriptors.band(opts.k);
    let start = RetryStart::Descriptors;
    let mut candidates =
        vec![Candidate { start, band, run: 0, schedule: schedules[0], probe: p, score }];
    let mut runs = vec![first];
    let t_schedules = Instant::now();
    for &schedule in &schedules[1..] {
        let c = probed(meshes, (start, band, schedule), (&runs, 0), &probe)?;
        candidates.extend(c);
    }
    let schedule_seconds = t_schedules.elapsed().as_secs_f64();
    // The retry fires on the first probe's score (the first schedule's), as with one schedule,
    // and its candidates run with that schedule; the selection is over all candidates.
    let (score, schedule) = (candidates[0].score, schedules[0]);
    let fired = score < below;
    let t_retry = Instant::now();
    if fired {
        crate::util::progress::stage("orientation retry");
        // SHOT alone does not depend on the eigenpairs: a half-band run would repeat the first.
        let spectral = opts.descriptors.family != Descriptors::Shot || !opts.landmarks.is_empty();
        if spectral && band / 2 >= 2 {
            let d = DescriptorOptions { band: Some(band / 2), ..opts.descriptors.clone() };
            let alt = MatchOptions { descriptors: d, ..opts.clone() };
            runs.push(Started::new(meshes, (bx, by), &alt, None, cancel)?);
            let kind = (RetryStart::HalfBand, band / 2, schedule);
            candidates.extend(probed(meshes, kind, (&runs, runs.len() - 1), &probe)?);
        }
        if score < 0.0 && mirror_repair_applies(opts) {
            let s = reflective_self_map(source, bx, opts, Some(cancel))?;
            let t2s0: Vec<u32> = candidates[0].probe.t2s.iter().map(|&x| s[x as usize]).collect();
            runs.push(Started::new(meshes, (bx, by), opts, Some(&t2s0), cancel)?);
            let kind = (RetryStart::Mirrored, band, schedule);
            candidates.extend(probed(meshes, kind, (&runs, runs.len() - 1), &probe)?);
        }
    }
    let retry_seconds = t_retry.elapsed().as_secs_f64();
    let best = best_of(&candidates);
    let report: Vec<RetryCandidate> = candidates
        .iter()
        .enumerate()
        .map(|(i, c)| RetryCandidate {
            start: c.start,
            descr_k: c.band,
            schedule: c.schedule,
            orientation: c.score,
            spectral_energy: spectral_energy_of_probe(&runs[c.run], &c.probe),
            selected: i == best,
        })
        .collect();
    let mut seconds = runs[0].seconds.clone();
    let chosen = candidates.swap_remove(best);
    let run = runs.swap_remove(chosen.run);
    let t = Instant::now();
    crate::util::progress::stage("full-resolution maps");
    let r = finish_sampled(source.vertices(), (&run.ux, &run.uy), chosen.probe, &plan, cancel)?;
    let t_finish = t.elapsed().as_secs_f64();
    seconds.push(("refine_and_pointmaps", first_probe + schedule_seconds + t_finish));
    // Where the first run's refinement went (a retry's candidates are in orientation_retry).
    seconds.extend(first_probe_seconds);
    if schedules.len() > 1 {
        seconds.push(("second_schedule", schedule_seconds));
    }
    seconds.push(("full_resolution", t_finish));
    let mut result = run.finish(meshes, r);
    if fired {
        seconds.push(("orientation_retry", retry_seconds));
    }
    if fired || schedules.len() > 1 {
        result.diagnostics.orientation_retry = report;
    }
    result.seconds = seconds;
    Ok(result)
}

/// The candidate of the highest probe score, the first one on ties (NaN never wins).
fn best_of(candidates: &[Candidate]) -> usize {
    let mut best = 0;
    for (i, c) in candidates.iter().enumerate() {
        if c.score > candidates[best].score {
            best = i;
        }
    }
    best
}

/// A run's sampled ZoomOut up to its probe, with the given schedule ([`probe_sampled`]).
type Probe<'a> = dyn Fn(&Started, SampleSchedule) -> Result<Option<SampledProbe>, MatchError> + 'a;

/// The candidate `(start, band, schedule)` of `runs[run]` probed by `probe` with that schedule,
/// with its score (`None` if the plan does not probe, which the first run has already ruled
/// out).
fn probed(
    (source, target): (&TriMesh, &TriMesh),
    (start, band, schedule): (RetryStart, usize, SampleSchedule),
    (runs, run): (&[Started], usize),
    probe: &Probe<'_>,
) -> Result<Option<Candidate>, MatchError> {
    Ok(probe(&runs[run], schedule)?.map(|p| {
        let score = map_orientation(source, target, &p.t2s);
        Candidate { start, band, run, schedule, probe: p, score }
    }))
}

/// The spectral energy of a probe's map (C1 and its first full-resolution π_YX).
fn spectral_energy_of_probe(run: &Started, p: &SampledProbe) -> f64 {
    let (phi, psi) = (run.ux.eigenvectors.as_ref(), run.uy.eigenvectors.as_ref());
    super::diagnostics::spectral_energy(phi, psi, &run.uy.mass, p.c1.as_ref(), &p.t2s)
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
