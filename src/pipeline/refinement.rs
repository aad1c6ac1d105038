//! The refinement stage of the pipeline ([`MatchOptions::refine`]) and the conversions of the
//! refined functional maps to the two point maps, in the unit-area bases.
//!
//! Speed: every exact search after the first is hinted by the previous map
//! ([`pointmap::nearest_rows_hinted`], the same maps bit for bit), and independent tasks run
//! on two threads: the two samplings, the two halves of every ZoomOut search
//! ([`pointmap::nearest_rows_two_threads`]) and the two final searches.

use std::cell::OnceCell;
use std::time::Instant;

use faer::{Mat, MatRef};

use super::options::{BijectivePlan, MatchError, MatchOptions, Method, Refinement, ZoomOutPlan};
use crate::mesh::TriMesh;
use crate::pointmap;
use crate::refine::{self, IcpOptions, ZoomOutOptions};
use crate::spectral::UnitAreaBasis;

/// The refined maps: C1 (k_Y×k_X), C2 (k_X×k_Y), `t2s` (one source vertex per target vertex)
/// and `s2t` (one target vertex per source vertex).
pub(crate) struct Refined {
    pub c1: Mat<f64>,
    pub c2: Mat<f64>,
    pub t2s: Vec<u32>,
    pub s2t: Vec<u32>,
}

/// Refines the initial maps `c1`, `c2` (k_init×k_init) by `opts.refine`: one direction for
/// [`Method::Fm`] (both point maps from C1), both directions otherwise.
pub(crate) fn refine(
    (source, target): (&TriMesh, &TriMesh),
    (ux, uy): (&UnitAreaBasis, &UnitAreaBasis),
    (c1, c2): (Mat<f64>, Mat<f64>),
    opts: &MatchOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<Refined, MatchError> {
    let single = opts.method == Method::Fm;
    let ki = opts.k_init;
    let (phi_i, psi_i) = (ux.phi(ki), uy.phi(ki));
    match &opts.refine {
        Refinement::None => {
            let (t2s, s2t) = if single {
                pointmaps_from_one(phi_i, psi_i, c1.as_ref(), cancel)?
            } else {
                both_pointmaps(phi_i, psi_i, c1.as_ref(), c2.as_ref(), cancel)?
            };
            Ok(Refined { c1, c2, t2s, s2t })
        }
        Refinement::ZoomOut(plan) if single => {
            zoomout_one((source, target), (ux, uy), c1.as_ref(), plan, opts.k, cancel)
        }
        Refinement::ZoomOut(plan) => {
            zoomout_both((source, target), (ux, uy), (c1, c2), plan, opts.k, cancel)
        }
        Refinement::Icp(io) => icp_both((ux, uy), (c1, c2), io, ki, cancel),
    }
}

/// The single-direction ZoomOut of [`Method::Fm`]: C1 from k_init to `k` (on the plan's
/// samples, or at full resolution), then `plan.full_iters` full-resolution iterations at size
/// k, then both point maps from C1 (R1 both ways) and C2 induced by `source_to_target`. On
/// samples without the bijective stage: [`start_sampled`], [`SampledRun::probe`], then
/// [`finish_sampled`].
fn zoomout_one(
    (source, target): (&TriMesh, &TriMesh),
    (ux, uy): (&UnitAreaBasis, &UnitAreaBasis),
    c1_init: MatRef<'_, f64>,
    plan: &ZoomOutPlan,
    k: usize,
    cancel: &dyn Fn() -> bool,
) -> Result<Refined, MatchError> {
    let fresh = SharedSamples::new();
    let meshes = (source, target);
    if let Some(run) = start_sampled(meshes, (ux, uy), c1_init, (plan, &fresh), (k, k), cancel)? {
        let p = run.probe(target, (ux, uy), &fresh, cancel)?;
        return finish_sampled(source.vertices(), (ux, uy), p, plan, cancel);
    }
    let (phi, psi) = (ux.eigenvectors.as_ref(), uy.eigenvectors.as_ref());
    let zo = plan.options(k);
    if let (Some(ns), Some(bp)) = (plan.sample_count(k), &plan.bijective) {
        // The plain ZoomOut up to k_start, the bijective one from there.
        let (sx, sy) = samples_of_both(source, target, ns);
        let k_start = bp.k_start.clamp(c1_init.nrows().max(c1_init.ncols()), k);
        let zo = ZoomOutOptions { k_final: k_start, ..zo };
        let r = refine::zoomout_subsampled(phi, psi, c1_init, &sx, &sy, &zo, cancel)?;
        // The converse sample map by R1 of C1 the other way.
        let (ky, kx) = (r.c1.nrows(), r.c1.ncols());
        let phi_s = Mat::<f64>::from_fn(sx.len(), kx, |i, j| phi[(sx[i] as usize, j)]);
        let psi_s = Mat::<f64>::from_fn(sy.len(), ky, |i, j| psi[(sy[i] as usize, j)]);
        let emb: Mat<f64> = &phi_s * r.c1.transpose();
        let map_xy = pointmap::nearest_rows_two_threads(emb.as_ref(), psi_s.as_ref(), None, cancel)
            .ok_or(MatchError::Cancelled)?;
        let points = (source.vertices(), target.vertices());
        let bp = BijectivePlan { k_start, ..*bp };
        let maps = (r.sample_map, map_xy);
        return bijective_stage(points, (ux, uy), (&sx, &sy), maps, &bp, k, cancel);
    }
    // At full resolution: the ZoomOut, then `full_iters` more iterations at size k (each
    // search after the first hinted by the previous π_YX).
    let mut c1 = refine::zoomout(phi, psi, &uy.mass, c1_init, &zo, cancel)?.c1;
    let mut last_pi: Option<Vec<u32>> = None;
    for _ in 0..plan.full_iters {
        let pi = pointmap_maybe_hinted(phi, psi, c1.as_ref(), last_pi.as_deref(), cancel)?;
        c1 = pointmap::fmap_from_pointmap(phi, psi, &uy.mass, &pi);
        last_pi = Some(pi);
    }
    let (t2s, s2t) = match &last_pi {
        Some(h) => pointmaps_from_one_hinted(phi, psi, c1.as_ref(), h, source.vertices(), cancel)?,
        None => pointmaps_from_one(phi, psi, c1.as_ref(), cancel)?,
    };
    let c2 = pointmap::fmap_from_pointmap(psi, phi, &ux.mass, &s2t);
    Ok(Refined { c1, c2, t2s, s2t })
}

/// The sampled single-direction ZoomOut ([`Method::Fm`]) up to its first full-resolution
/// search: the map [`finish_sampled`] continues from.
pub(crate) struct SampledProbe {
    /// C1 (k×k) after the ZoomOut on the samples.
    pub c1: Mat<f64>,
    /// π_YX = R1(C1) at full resolution, n_Y indices into X: the first full-resolution map.
    pub t2s: Vec<u32>,
    /// Seconds of its parts: `sampling` (the farthest-point samples), `zoomout_samples` (the
    /// ZoomOut on them) and `probe_search` (the first full-resolution search).
    pub seconds: [(&'static str, f64); 3],
}

/// The farthest-point samples of both shapes (source, target), drawn by the first run that
/// needs them ([`start_sampled`]).
pub(crate) type SharedSamples = OnceCell<(Vec<u32>, Vec<u32>)>;

/// A sampled single-direction ZoomOut paused at an intermediate size ([`start_sampled`]):
/// where the orientation retry compares its candidates before it pays for the rest.
pub(crate) struct SampledRun {
    chain: refine::SampledZoomOut,
    sampling: f64,
    zoomout: f64,
}

impl SampledRun {
    /// The sample map of the size reached, carried to every Y vertex: each gets the X match of
    /// its nearest Y sample ([`seed_from_samples`]); n_Y indices into X. Before the first
    /// iteration (an initial map of the final size) the sample map is searched for.
    pub(crate) fn spread_map(
        &self,
        target: &TriMesh,
        samples: &SharedSamples,
        cancel: &dyn Fn() -> bool,
    ) -> Result<Vec<u32>, MatchError> {
        let (sx, sy) = samples.get().expect("a started run has drawn its samples");
        let map = self.chain.current_sample_map(cancel)?;
        Ok(seed_from_samples(target.vertices(), sx, sy, &map))
    }

    /// Seconds its samples took to draw (0 when an earlier run of the pair drew them).
    pub(crate) fn sampling(&self) -> f64 {
        self.sampling
    }

    /// The current C1 (k_Y×k_X).
    pub(crate) fn c1(&self) -> MatRef<'_, f64> {
        self.chain.c1()
    }

    /// The sample map of the last iteration run ([`refine::SampledZoomOut::sample_map`]).
    pub(crate) fn sample_map(&self) -> Option<&[u32]> {
        self.chain.sample_map()
    }

    /// Runs on to size `k` (at most the final size); its time counts as the ZoomOut's.
    pub(crate) fn run_to(&mut self, k: usize, cancel: &dyn Fn() -> bool) -> Result<(), MatchError> {
        let t = Instant::now();
        self.chain.run_to(k, cancel)?;
        self.zoomout += t.elapsed().as_secs_f64();
        Ok(())
    }

    /// The rest of the ZoomOut on the samples, to size k, then π_YX = R1(C1) at full
    /// resolution, hinted by the samples' map.
    pub(crate) fn probe(
        self,
        target: &TriMesh,
        (ux, uy): (&UnitAreaBasis, &UnitAreaBasis),
        samples: &SharedSamples,
        cancel: &dyn Fn() -> bool,
    ) -> Result<SampledProbe, MatchError> {
        let t = Instant::now();
        let r = self.chain.finish(cancel)?;
        let t_zoomout = self.zoomout + t.elapsed().as_secs_f64();
        let t = Instant::now();
        let (sx, sy) = samples.get().expect("a started run has drawn its samples");
        // For each Y vertex a guess of its X match (the match of its nearest Y sample), the
        // hint of the first full-resolution search.
        let seed = seed_from_samples(target.vertices(), sx, sy, &r.sample_map);
        let (phi, psi) = (ux.eigenvectors.as_ref(), uy.eigenvectors.as_ref());
        let t2s = pointmap_maybe_hinted(phi, psi, r.c1.as_ref(), Some(&seed), cancel)?;
        let seconds = [
            ("sampling", self.sampling),
            ("zoomout_samples", t_zoomout),
            ("probe_search", t.elapsed().as_secs_f64()),
        ];
        Ok(SampledProbe { c1: r.c1, t2s, seconds })
    }
}

/// The ZoomOut of C1 from k_init towards `k` on the plan's samples, run as far as size
/// `pause` (≤ k); `None` (nothing computed) when the plan does not run on samples or hands
/// over to the bijective stage. [`SampledRun::probe`] goes on from there. `samples` holds the
/// farthest-point samples of both shapes once the first run of the pair has drawn them; later
/// runs of the same pair and plan (the retry's candidates) reuse them.
pub(crate) fn start_sampled(
    (source, target): (&TriMesh, &TriMesh),
    (ux, uy): (&UnitAreaBasis, &UnitAreaBasis),
    c1_init: MatRef<'_, f64>,
    (plan, samples): (&ZoomOutPlan, &SharedSamples),
    (pause, k): (usize, usize),
    cancel: &dyn Fn() -> bool,
) -> Result<Option<SampledRun>, MatchError> {
    let Some(ns) = plan.sample_count(k).filter(|_| plan.bijective.is_none()) else {
        return Ok(None);
    };
    let (phi, psi) = (ux.eigenvectors.as_ref(), uy.eigenvectors.as_ref());
    let t = Instant::now();
    let (sx, sy) = samples.get_or_init(|| samples_of_both(source, target, ns));
    let sampling = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let mut chain = refine::SampledZoomOut::new(phi, psi, c1_init, sx, sy, &plan.options(k))?;
    chain.run_to(pause, cancel)?;
    Ok(Some(SampledRun { chain, sampling, zoomout: t.elapsed().as_secs_f64() }))
}

/// The rest of the sampled ZoomOut after [`SampledRun::probe`]: `plan.full_iters` full-resolution
/// iterations at size k (C1 from π_YX, then π_YX = R1(C1), the first π being the probe's),
/// then both point maps from C1 (R1 both ways, hinted by the last π_YX) and C2 induced by
/// `source_to_target`. `points_x`: the source's vertices.
pub(crate) fn finish_sampled(
    points_x: &[[f64; 3]],
    (ux, uy): (&UnitAreaBasis, &UnitAreaBasis),
    probe: SampledProbe,
    plan: &ZoomOutPlan,
    cancel: &dyn Fn() -> bool,
) -> Result<Refined, MatchError> {
    let (phi, psi) = (ux.eigenvectors.as_ref(), uy.eigenvectors.as_ref());
    let SampledProbe { mut c1, t2s: mut pi, .. } = probe;
    for it in 0..plan.full_iters {
        if it > 0 {
            pi = pointmap_maybe_hinted(phi, psi, c1.as_ref(), Some(&pi), cancel)?;
        }
        c1 = pointmap::fmap_from_pointmap(phi, psi, &uy.mass, &pi);
    }
    let (t2s, s2t) = pointmaps_from_one_hinted(phi, psi, c1.as_ref(), &pi, points_x, cancel)?;
    let c2 = pointmap::fmap_from_pointmap(psi, phi, &ux.mass, &s2t);
    Ok(Refined { c1, c2, t2s, s2t })
}

/// The bijective stage of [`BijectivePlan`] from the sample point maps `map_yx` (one index
/// into `sx` per entry of `sy`) and `map_xy` (one index into `sy` per entry of `sx`): the
/// bijective ZoomOut on the samples, `bp.full_iters` bijective iterations at full resolution
/// (the fit weighted by the lumped masses), and both point maps from the stacked embeddings,
/// every full-resolution search hinted by the sample maps.
fn bijective_stage(
    (points_x, points_y): (&[[f64; 3]], &[[f64; 3]]),
    (ux, uy): (&UnitAreaBasis, &UnitAreaBasis),
    (sx, sy): (&[u32], &[u32]),
    (map_yx, map_xy): (Vec<u32>, Vec<u32>),
    bp: &BijectivePlan,
    k: usize,
    cancel: &dyn Fn() -> bool,
) -> Result<Refined, MatchError> {
    let (phi, psi) = (ux.phi(k), uy.phi(k));
    let bo = refine::BijectiveOptions {
        k_start: bp.k_start.min(k),
        k_final: k,
        step: bp.step,
        final_iters: bp.final_iters,
        w_bij: 1.0,
    };
    let b =
        refine::bijective_zoomout_subsampled(phi, psi, (sx, sy), (map_yx, map_xy), &bo, cancel)?;
    let mut t2s = seed_from_samples(points_y, sx, sy, &b.map_yx);
    let mut s2t = seed_from_samples(points_x, sy, sx, &b.map_xy);
    let (mut c1, mut c2) = (b.c1, b.c2);
    for it in 0..=bp.full_iters {
        if it > 0 {
            let masses = (&uy.mass[..], &ux.mass[..]);
            c1 = refine::bijective_fit(psi, phi, (&t2s, &s2t), Some(masses), 1.0)?;
            let masses = (&ux.mass[..], &uy.mass[..]);
            c2 = refine::bijective_fit(phi, psi, (&s2t, &t2s), Some(masses), 1.0)?;
        }
        let (q1, r1) = refine::stacked(psi, phi, c1.as_ref(), c2.as_ref());
        let (q2, r2) = refine::stacked(phi, psi, c2.as_ref(), c1.as_ref());
        let (h1, h2) = (&t2s, &s2t);
        let (a, b) = two_searches(
            cancel,
            |c| pointmap::nearest_rows_hinted(q1.as_ref(), r1.as_ref(), h1, Some(c)),
            |c| pointmap::nearest_rows_hinted(q2.as_ref(), r2.as_ref(), h2, Some(c)),
        )?;
        (t2s, s2t) = (a, b);
    }
    Ok(Refined { c1, c2, t2s, s2t })
}

/// ZoomOut of C1 and of C2 on their own (the methods other than [`Method::Fm`]), each giving
/// its point map.
fn zoomout_both(
    (source, target): (&TriMesh, &TriMesh),
    (ux, uy): (&UnitAreaBasis, &UnitAreaBasis),
    (c1, c2): (Mat<f64>, Mat<f64>),
    plan: &ZoomOutPlan,
    k: usize,
    cancel: &dyn Fn() -> bool,
) -> Result<Refined, MatchError> {
    let (phi, psi) = (ux.eigenvectors.as_ref(), uy.eigenvectors.as_ref());
    let zo = plan.options(k);
    match plan.sample_count(k) {
        Some(ns) => {
            let (sx, sy) = samples_of_both(source, target, ns);
            if let Some(bp) = &plan.bijective {
                // Each direction's plain ZoomOut up to k_start, the bijective one of both from
                // there, started from the two sample maps.
                let k_start = bp.k_start.clamp(c1.nrows().max(c1.ncols()), k);
                let zo = ZoomOutOptions { k_final: k_start, ..zo };
                let r1 = refine::zoomout_subsampled(phi, psi, c1.as_ref(), &sx, &sy, &zo, cancel)?;
                let r2 = refine::zoomout_subsampled(psi, phi, c2.as_ref(), &sy, &sx, &zo, cancel)?;
                let points = (source.vertices(), target.vertices());
                let bp = BijectivePlan { k_start, ..*bp };
                let maps = (r1.sample_map, r2.sample_map);
                return bijective_stage(points, (ux, uy), (&sx, &sy), maps, &bp, k, cancel);
            }
            let r1 = refine::zoomout_subsampled(phi, psi, c1.as_ref(), &sx, &sy, &zo, cancel)?;
            let r2 = refine::zoomout_subsampled(psi, phi, c2.as_ref(), &sy, &sx, &zo, cancel)?;
            let (t2s, s2t) = both_pointmaps(phi, psi, r1.c1.as_ref(), r2.c1.as_ref(), cancel)?;
            Ok(Refined { c1: r1.c1, c2: r2.c1, t2s, s2t })
        }
        None => {
            let r1 = refine::zoomout(phi, psi, &uy.mass, c1.as_ref(), &zo, cancel)?;
            let r2 = refine::zoomout(psi, phi, &ux.mass, c2.as_ref(), &zo, cancel)?;
            Ok(Refined { c1: r1.c1, c2: r2.c1, t2s: r1.pi_yx, s2t: r2.pi_yx })
        }
    }
}

/// ICP of C1 and of C2 at size `k` (k_init), each giving its point map.
fn icp_both(
    (ux, uy): (&UnitAreaBasis, &UnitAreaBasis),
    (c1, c2): (Mat<f64>, Mat<f64>),
    io: &IcpOptions,
    k: usize,
    cancel: &dyn Fn() -> bool,
) -> Result<Refined, MatchError> {
    let (phi, psi) = (ux.phi(k), uy.phi(k));
    let r1 = refine::icp(phi, psi, &uy.mass, c1.as_ref(), io, cancel)?;
    let r2 = refine::icp(psi, phi, &ux.mass, c2.as_ref(), io, cancel)?;
    Ok(Refined { c1: r1.c1, c2: r2.c1, t2s: r1.pi_yx, s2t: r2.pi_yx })
}

/// Both point maps from one C1 (k_Y×k_X): `target_to_source[y] = argmin_x ‖Ψ[y] −
/// (ΦC1ᵀ)[x]‖` and `source_to_target[x] = argmin_y ‖(ΦC1ᵀ)[x] − Ψ[y]‖` (R1 both ways), the
/// two searches on two threads.
fn pointmaps_from_one(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c1: MatRef<'_, f64>,
    cancel: &dyn Fn() -> bool,
) -> Result<(Vec<u32>, Vec<u32>), MatchError> {
    let (ky, kx) = (c1.nrows(), c1.ncols());
    let psi = psi.subcols(0, ky);
    let mut emb = Mat::<f64>::zeros(phi.nrows(), ky);
    faer::linalg::matmul::matmul(
        emb.as_mut(),
        faer::Accum::Replace,
        phi.subcols(0, kx),
        c1.transpose(),
        1.0,
        faer::Par::Seq,
    );
    let emb = emb.as_ref();
    two_searches(
        cancel,
        |c| pointmap::nearest_rows(psi, emb, Some(c)),
        |c| pointmap::nearest_rows(emb, psi, Some(c)),
    )
}

/// As [`pointmaps_from_one`], with `hint_t2s` (one X vertex per Y vertex, e.g. the previous
/// iteration's π_YX) as the hint of the target→source search and its inverse
/// ([`inverse_hint`]) as the hint of the other one. The same maps as [`pointmaps_from_one`].
fn pointmaps_from_one_hinted(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c1: MatRef<'_, f64>,
    hint_t2s: &[u32],
    points_x: &[[f64; 3]],
    cancel: &dyn Fn() -> bool,
) -> Result<(Vec<u32>, Vec<u32>), MatchError> {
    let (ky, kx) = (c1.nrows(), c1.ncols());
    let psi = psi.subcols(0, ky);
    let emb: Mat<f64> = phi.subcols(0, kx) * c1.transpose();
    let emb = emb.as_ref();
    let hint_s2t = inverse_hint(points_x, hint_t2s);
    two_searches(
        cancel,
        |c| pointmap::nearest_rows_hinted(psi, emb, hint_t2s, Some(c)),
        |c| pointmap::nearest_rows_hinted(emb, psi, &hint_s2t, Some(c)),
    )
}

/// π_YX = R1(`c1`), by a hinted search when `hint` is given (the same map either way), on two
/// threads ([`pointmap::nearest_rows_two_threads`]).
pub(crate) fn pointmap_maybe_hinted(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c1: MatRef<'_, f64>,
    hint: Option<&[u32]>,
    cancel: &dyn Fn() -> bool,
) -> Result<Vec<u32>, MatchError> {
    let (ky, kx) = (c1.nrows(), c1.ncols());
    let emb: Mat<f64> = phi.subcols(0, kx) * c1.transpose();
    pointmap::nearest_rows_two_threads(psi.subcols(0, ky), emb.as_ref(), hint, cancel)
        .ok_or(MatchError::Cancelled)
}

/// For each Y vertex, the X match of its nearest Y sample (Euclidean, in 3D): `sample_map`
/// holds, for each of the leading `sample_map.len()` entries of `sy` (all of them but in the
/// early iterations of the growing schedule), an index into `sx`.
pub(crate) fn seed_from_samples(
    points_y: &[[f64; 3]],
    sx: &[u32],
    sy: &[u32],
    sample_map: &[u32],
) -> Vec<u32> {
    let used = &sy[..sample_map.len()];
    let centres: Vec<[f64; 3]> = used.iter().map(|&v| points_y[v as usize]).collect();
    let owner = pointmap::nearest_3d(&centres, points_y);
    owner.iter().map(|&s| sx[sample_map[s as usize] as usize]).collect()
}

/// A guess of π_XY from π_YX (`pi_yx`: one X vertex per Y vertex; `points_x`: the X vertices):
/// an X vertex hit by π_YX gets the first Y vertex that hits it, any other the guess of the
/// nearest hit X vertex (Euclidean, in 3D). Used only as a search hint.
pub(crate) fn inverse_hint(points_x: &[[f64; 3]], pi_yx: &[u32]) -> Vec<u32> {
    let mut inv = vec![u32::MAX; points_x.len()];
    for (y, &x) in pi_yx.iter().enumerate() {
        if inv[x as usize] == u32::MAX {
            inv[x as usize] = y as u32;
        }
    }
    let hit: Vec<u32> =
        (0..points_x.len() as u32).filter(|&x| inv[x as usize] != u32::MAX).collect();
    let missing: Vec<usize> = (0..points_x.len()).filter(|&x| inv[x] == u32::MAX).collect();
    if !missing.is_empty() && !hit.is_empty() {
        let centres: Vec<[f64; 3]> = hit.iter().map(|&x| points_x[x as usize]).collect();
        let queries: Vec<[f64; 3]> = missing.iter().map(|&x| points_x[x]).collect();
        let owner = pointmap::nearest_3d(&centres, &queries);
        for (&x, &o) in missing.iter().zip(&owner) {
            inv[x] = inv[hit[o as usize] as usize];
        }
    }
    for v in &mut inv {
        if *v == u32::MAX {
            *v = 0;
        }
    }
    inv
}

/// Both point maps at full resolution: `target_to_source` by R1 from `c1` (for each y) and
/// `source_to_target` by R1 from `c2` with the bases swapped (for each x), the two searches
/// run on two threads.
fn both_pointmaps(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c1: MatRef<'_, f64>,
    c2: MatRef<'_, f64>,
    cancel: &dyn Fn() -> bool,
) -> Result<(Vec<u32>, Vec<u32>), MatchError> {
    two_searches(
        cancel,
        |c| pointmap::pointmap_from_c1(phi, psi, c1, Some(c)),
        |c| pointmap::pointmap_from_c1(psi, phi, c2, Some(c)),
    )
}

/// Runs two cancellable nearest-neighbour searches, `first` here and `second` on a scoped
/// thread, and returns `(first, second)`. `cancel` is polled by `first`; when it fires (or
/// `first` gives up) a shared flag stops `second` too, so neither outlives the request.
fn two_searches(
    cancel: &dyn Fn() -> bool,
    first: impl FnOnce(&dyn Fn() -> bool) -> Option<Vec<u32>>,
    second: impl FnOnce(&dyn Fn() -> bool) -> Option<Vec<u32>> + Send,
) -> Result<(Vec<u32>, Vec<u32>), MatchError> {
    let (a, b) = crate::util::join::join_cancellable(cancel, first, second, Option::is_none);
    match (a, b.flatten()) {
        (Some(a), Some(b)) => Ok((a, b)),
        _ => Err(MatchError::Cancelled),
    }
}

/// The ZoomOut samples of a shape: `count` Euclidean farthest points
/// ([`crate::geometry::sampling::euclidean_farthest_points`]) started at the vertex farthest
/// from the centroid ([`crate::geometry::sampling::farthest_from_centroid`]), so that the
/// samples, and with them the point maps, do not depend on the mesh's vertex order (a start at
/// vertex 0 did: renumbering the FAUST target changed 30 % of the map; bench/MATCH.md).
pub(crate) fn samples(points: &[[f64; 3]], count: usize) -> Vec<u32> {
    crate::geometry::sampling::euclidean_farthest_points(
        points,
        count,
        crate::geometry::sampling::farthest_from_centroid(points),
    )
}

/// The ZoomOut samples ([`samples`]) of both shapes, on two threads.
fn samples_of_both(source: &TriMesh, target: &TriMesh, count: usize) -> (Vec<u32>, Vec<u32>) {
    crate::util::join::join(
        || samples(source.vertices(), count),
        || samples(target.vertices(), count),
    )
}
