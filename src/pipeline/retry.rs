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
    SampledRun, SharedSamples, finish_sampled, pointmap_maybe_hinted, refine, samples,
    seed_from_samples, start_sampled,
};
use super::schedules::{ScheduleScores, dominates};
use crate::descriptors;
use crate::eval::orientation::map_orientation;
use crate::fmap;
use crate::fmap::fm::{PyFmOptions, PyFmProblem};
use crate::mesh::TriMesh;
use crate::refine::{self, ZoomOutOptions};
use crate::spectral::{self, SpectralBasis, UnitAreaBasis};
use SampleSchedule::Growing;

/// A candidate of the retry, paused at the decision size: where it started, its descriptor
/// band, its initial maps (`run`, an index into the list of runs), its sample schedule, its
/// sampled ZoomOut so far, and the orientation score and spectral energy of that ZoomOut's
/// sample map carried to every target vertex.
struct Candidate {
    start: RetryStart,
    band: usize,
    run: usize,
    schedule: SampleSchedule,
    zoomout: SampledRun,
    score: f64,
    energy: f64,
}

/// The size at which the retry compares its candidates: a quarter of the way from k_init to
/// k (40 for 20 → 100), at least one size increase when k > k_init. A run up to there costs
/// about an eighth of the ZoomOut on the samples (each iteration's search grows with the size).
pub fn decision_size(k_init: usize, k: usize) -> usize {
    (k_init + k.saturating_sub(k_init).div_ceil(4)).min(k)
}

/// The pipeline with the orientation retry ([`MatchOptions::retry_below`]), on the path it
/// applies to ([`Method::Fm`] with the sampled ZoomOut; any other path is one plain run).
/// `bx`, `by` have exactly `opts.k` pairs.
///
/// The first run's ZoomOut on the samples pauses at [`decision_size`], and its sample map,
/// carried to every target vertex, is scored ([`map_orientation`]). When the score is below
/// the threshold, the half-band run and, for a negative score, the mirror repair (started from
/// that map composed with the reflective self-map, itself refined to the decision size) are
/// run as far and scored alike. Only the candidate of the highest score (the first one on
/// ties, NaN never wins) goes on: the rest of its ZoomOut, its first full-resolution map, its
/// full-resolution iterations and final searches. So a retry costs each further candidate's
/// initial map and the first part of its ZoomOut, and a map that wins is the map of its run
/// alone, bit for bit. With [`SampleSchedule::Both`] and the first run kept, the growing
/// schedule competes with it at [`schedule_decision_size`] ([`choose_schedule`]; stage
/// `second_schedule`: the growing run to there and the scoring), and again only the kept
/// run goes on.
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
    // With both schedules, the first run and the retry's candidates use every sample; the
    // growing schedule runs from the first run's initial map when the retry keeps it.
    let both = plan.schedule == SampleSchedule::Both;
    let schedule = if both { SampleSchedule::All } else { plan.schedule };
    let pause = decision_size(opts.k_init, opts.k);
    // Every candidate runs on the same samples: drawn by the first run, reused by the rest.
    let drawn = SharedSamples::new();
    let begin_to = |run: &Started, schedule: SampleSchedule, pause: usize| {
        crate::util::progress::stage("ZoomOut on the samples");
        let plan = ZoomOutPlan { schedule, ..plan };
        let units = (&run.ux, &run.uy);
        let c1 = run.init.c1.as_ref();
        start_sampled(meshes, units, c1, (&plan, &drawn), (pause, opts.k), cancel)
    };
    let begin = |run: &Started, schedule: SampleSchedule| begin_to(run, schedule, pause);
    let first = Started::new(meshes, (bx, by), opts, None, cancel)?;
    let t_refine = Instant::now();
    let Some(z) = begin(&first, schedule)? else {
        // Not on samples: no decision point, no retry.
        let mut first = first;
        let maps = (first.init.c1.clone(), first.init.c2.clone());
        let r = refine((source, target), (&first.ux, &first.uy), maps, opts, cancel)?;
        first.seconds.push(("refine_and_pointmaps", t_refine.elapsed().as_secs_f64()));
        return Ok(first.finish(meshes, r));
    };
    let band = opts.descriptors.band(opts.k);
    let start = RetryStart::Descriptors;
    let mut runs = vec![first];
    let first = scored(meshes, (start, band, schedule), (&runs, 0), (z, &drawn), cancel)?;
    let mut candidates = vec![first];
    // The candidate `kind` (start, band, schedule) of `runs[run]`, paused at the decision size
    // and scored.
    let candidate = |runs: &[Started], run: usize, kind: (RetryStart, usize, SampleSchedule)| {
        begin(&runs[run], kind.2)?
            .map(|z| scored(meshes, kind, (runs, run), (z, &drawn), cancel))
            .transpose()
    };
    let score = candidates[0].score;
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
            candidates.extend(candidate(&runs, runs.len() - 1, kind)?);
        }
        if score < 0.0 && mirror_repair_applies(opts) {
            let source_samples = drawn.get().map(|(sx, _)| sx.as_slice());
            let s = self_map(source, bx, opts, (pause, source_samples), cancel)?;
            let first_map = candidates[0].zoomout.spread_map(target, &drawn, cancel)?;
            let t2s0: Vec<u32> = first_map.iter().map(|&x| s[x as usize]).collect();
            runs.push(Started::new(meshes, (bx, by), opts, Some(&t2s0), cancel)?);
            let kind = (RetryStart::Mirrored, band, schedule);
            candidates.extend(candidate(&runs, runs.len() - 1, kind)?);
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
            spectral_energy: c.energy,
            selected: i == best,
        })
        .collect();
    let mut seconds = runs[0].seconds.clone();
    let sampling = candidates[0].zoomout.sampling();
    let chosen = candidates.swap_remove(best);
    let run = runs.swap_remove(chosen.run);
    // The growing schedule competes with the first run only: a retry candidate that won goes
    // on with every sample, as it was chosen.
    let (zoomout, schedule_choice) = if both && chosen.start == RetryStart::Descriptors {
        let at = schedule_decision_size(opts.k_init, opts.k);
        let mut all = chosen.zoomout;
        all.run_to(at, cancel)?;
        let t = Instant::now();
        let growing = begin_to(&run, Growing, at)?;
        let (kept, choice) = choose_schedule(meshes, &run, all, growing, &drawn, cancel)?;
        (kept, Some((choice, t.elapsed().as_secs_f64())))
    } else {
        (chosen.zoomout, None)
    };
    let probe = zoomout.probe(target, (&run.ux, &run.uy), &drawn, cancel)?;
    let t = Instant::now();
    crate::util::progress::stage("full-resolution maps");
    let [_, zoomout_samples, probe_search] = probe.seconds;
    let r = finish_sampled(source.vertices(), (&run.ux, &run.uy), probe, &plan, cancel)?;
    let t_finish = t.elapsed().as_secs_f64();
    let refine_seconds = t_refine.elapsed().as_secs_f64() - retry_seconds;
    seconds.push(("refine_and_pointmaps", refine_seconds));
    // Where the returned run's refinement went (the other candidates are in
    // orientation_retry and second_schedule).
    seconds.extend([("sampling", sampling), zoomout_samples, probe_search]);
    seconds.push(("full_resolution", t_finish));
    let mut result = run.finish(meshes, r);
    if fired {
        seconds.push(("orientation_retry", retry_seconds));
        result.diagnostics.orientation_retry = report;
    }
    if let Some((choice, secs)) = schedule_choice {
        seconds.push(("second_schedule", secs));
        result.diagnostics.schedules = choice.to_vec();
    }
    result.seconds = seconds;
    Ok(result)
}

/// The size at which [`SampleSchedule::Both`] compares its two schedules: three quarters of
/// the way from k_init to k (80 for 20 → 100). Comparing there, instead of at k, saves the
/// last quarter of one of the two runs, its most expensive part (bench/MATCH.md).
pub fn schedule_decision_size(k_init: usize, k: usize) -> usize {
    (k_init + (3 * k.saturating_sub(k_init)).div_ceil(4)).min(k)
}

/// The choice of [`SampleSchedule::Both`]: `all`, the first run's ZoomOut on every sample, and
/// `growing`, the ZoomOut of the growing schedule from the same run's initial map (`None`: not
/// on samples), both paused at [`schedule_decision_size`], are scored on the samples
/// ([`super::schedules::score`]); `growing` is returned to go on only when its scores
/// dominate ([`dominates`]). Also returns both scores, `all`'s first.
fn choose_schedule(
    meshes: (&TriMesh, &TriMesh),
    run: &Started,
    all: SampledRun,
    growing: Option<SampledRun>,
    drawn: &SharedSamples,
    cancel: &dyn Fn() -> bool,
) -> Result<(SampledRun, [ScheduleScores; 2]), MatchError> {
    let growing = growing.expect("the growing schedule runs on the same samples");
    let (sx, sy) = drawn.get().expect("a started run has drawn its samples");
    let bases = (run.ux.eigenvectors.as_ref(), run.uy.eigenvectors.as_ref());
    let score = |z: &SampledRun, schedule| {
        let hint = z.sample_map().unwrap_or_default();
        let c = (schedule, z.c1(), hint);
        super::schedules::score(meshes, bases, (sx, sy), c, cancel)
    };
    let mut a = score(&all, SampleSchedule::All)?;
    let mut g = score(&growing, Growing)?;
    let keep = dominates(&g, &a);
    (a.selected, g.selected) = (!keep, keep);
    Ok((if keep { growing } else { all }, [a, g]))
}

/// The candidate of the highest score, the first one on ties (NaN never wins).
fn best_of(candidates: &[Candidate]) -> usize {
    let mut best = 0;
    for (i, c) in candidates.iter().enumerate() {
        if c.score > candidates[best].score {
            best = i;
        }
    }
    best
}

/// The candidate `(start, band, schedule)` of `runs[run]`, paused at the decision size as
/// `zoomout`, with its score and spectral energy.
fn scored(
    (source, target): (&TriMesh, &TriMesh),
    (start, band, schedule): (RetryStart, usize, SampleSchedule),
    (runs, run): (&[Started], usize),
    (zoomout, drawn): (SampledRun, &SharedSamples),
    cancel: &dyn Fn() -> bool,
) -> Result<Candidate, MatchError> {
    let map = zoomout.spread_map(target, drawn, cancel)?;
    let score = map_orientation(source, target, &map);
    let (ux, uy) = (&runs[run].ux, &runs[run].uy);
    let (phi, psi) = (ux.eigenvectors.as_ref(), uy.eigenvectors.as_ref());
    let energy = super::diagnostics::spectral_energy(phi, psi, &uy.mass, zoomout.c1(), &map);
    Ok(Candidate { start, band, run, schedule, zoomout, score, energy })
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
    self_map(mesh, basis, opts, (opts.k, None), crate::util::cancel_or_never(cancel))
}

/// [`reflective_self_map`] with its ZoomOut stopped at size `k_zoom` (≤ `opts.k`; the
/// descriptors and samples are those of `opts.k`), on `drawn` when given (the samples
/// [`samples`] gives the mesh for `opts.k`, drawn before). The retry's mirror repair needs the
/// self-map only to start a run at k_init, and takes it at the decision size.
fn self_map(
    mesh: &TriMesh,
    basis: &SpectralBasis,
    opts: &MatchOptions,
    (k_zoom, drawn): (usize, Option<&[u32]>),
    cancel: &dyn Fn() -> bool,
) -> Result<Vec<u32>, MatchError> {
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
    let sizes = (k_zoom.clamp(opts.k_init, opts.k), opts.k);
    self_zoomout(mesh, &u, c_init, (&plan, drawn), sizes, cancel)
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

/// ZoomOut of the self-map's C (k_init×k_init) to `k_zoom` by `plan` (on its samples, as
/// many as for size `k`, `drawn` when given; or at full resolution), then its point map at
/// full resolution (hinted by the samples' map).
fn self_zoomout(
    mesh: &TriMesh,
    u: &UnitAreaBasis,
    c_init: Mat<f64>,
    (plan, drawn): (&ZoomOutPlan, Option<&[u32]>),
    (k_zoom, k): (usize, usize),
    cancel: &dyn Fn() -> bool,
) -> Result<Vec<u32>, MatchError> {
    let phi = u.eigenvectors.as_ref();
    let zo = ZoomOutOptions { k_final: k_zoom, ..plan.options(k) };
    match plan.sample_count(k) {
        Some(ns) => {
            let fresh;
            let sx = match drawn {
                Some(sx) => sx,
                None => {
                    fresh = samples(mesh.vertices(), ns);
                    &fresh
                }
            };
            let r = refine::zoomout_subsampled(phi, phi, c_init.as_ref(), sx, sx, &zo, cancel)?;
            let seed = seed_from_samples(mesh.vertices(), sx, sx, &r.sample_map);
            pointmap_maybe_hinted(phi, phi, r.c1.as_ref(), Some(&seed), cancel)
        }
        None => Ok(refine::zoomout(phi, phi, &u.mass, c_init.as_ref(), &zo, cancel)?.pi_yx),
    }
}
