//! The orientation retry of the default pipeline and its two parts: the reflective self-map of
//! a shape (`pipeline::reflective_self_map`) and the refinement from a given correspondence
//! (`pipeline::match_bases_from`), on a synthetic shape with exactly one mirror plane; on the
//! same pair, the bijective refinement that replaces the retry when it is planned.

use cfm::eval::orientation::map_orientation;
use cfm::mesh::TriMesh;
use cfm::mesh::synthetic::{self, RawMesh};
use cfm::pipeline::{
    self, BijectivePlan, DescriptorOptions, MatchError, MatchOptions, Method, Refinement,
    RetryStart, SampleSchedule, ZoomOutPlan,
};
use cfm::spectral::{SpectralBasis, UnitAreaBasis};

fn trimesh(m: &RawMesh) -> TriMesh {
    TriMesh::try_new(m.0.clone(), m.1.clone(), &Default::default()).unwrap()
}

/// An icosphere stretched and bent so that x → −x is its only mirror symmetry (the even
/// terms in y and z break the other two planes).
fn one_plane_shape() -> RawMesh {
    let (v, f) = synthetic::icosphere(3);
    let v = v.iter().map(|&[x, y, z]| [1.5 * x, y + 0.4 * y * y, 0.7 * z + 0.3 * z * z]).collect();
    (v, f)
}

/// `partner[i]`: the vertex at the mirror image (x → −x) of vertex `i`.
fn mirror_partner(m: &RawMesh) -> Vec<u32> {
    m.0.iter()
        .map(|&[x, y, z]| {
            let d = |p: &[f64; 3]| (p[0] + x).powi(2) + (p[1] - y).powi(2) + (p[2] - z).powi(2);
            (0..m.0.len()).min_by(|&a, &b| d(&m.0[a]).total_cmp(&d(&m.0[b]))).unwrap() as u32
        })
        .collect()
}

fn with_samples(samples: usize) -> MatchOptions {
    let plan = ZoomOutPlan { samples: Some(samples), ..Default::default() };
    MatchOptions { k: 30, k_init: 10, refine: Refinement::ZoomOut(plan), ..Default::default() }
}

fn small_opts() -> MatchOptions {
    with_samples(400)
}

/// Fraction of entries of `map` equal to `truth`.
fn exact(map: &[u32], truth: &[u32]) -> f64 {
    map.iter().zip(truth).filter(|(a, b)| a == b).count() as f64 / truth.len() as f64
}

/// The target (a permuted, rotated, scaled copy) and the true target→source map.
fn moved_copy(src: &RawMesh) -> (RawMesh, Vec<u32>) {
    let moved = synthetic::transform(src, [0.3, 1.0, -0.4], 1.2, 2.0, [1.0, -3.0, 2.0]);
    let (tgt, perm) = synthetic::permute(&moved, 11);
    let mut t2s = vec![0u32; src.0.len()];
    for (old, &new) in perm.iter().enumerate() {
        t2s[new as usize] = old as u32;
    }
    (tgt, t2s)
}

/// The one-plane shape, its moved copy, the true target→source map and both bases at
/// [`small_opts`]' k.
struct Pair {
    src: RawMesh,
    x: TriMesh,
    y: TriMesh,
    truth: Vec<u32>,
    bx: SpectralBasis,
    by: SpectralBasis,
}

fn pair() -> Pair {
    let src = one_plane_shape();
    let (tgt, truth) = moved_copy(&src);
    let (x, y) = (trimesh(&src), trimesh(&tgt));
    let k = small_opts().k;
    let bx = pipeline::basis(&x, k, "source", None).unwrap();
    let by = pipeline::basis(&y, k, "target", None).unwrap();
    Pair { src, x, y, truth, bx, by }
}

/// Fraction of target vertices `y` with `s2t[t2s[y]] == y`.
fn round_trip(t2s: &[u32], s2t: &[u32]) -> f64 {
    let back = t2s.iter().enumerate().filter(|&(y, &x)| s2t[x as usize] as usize == y).count();
    back as f64 / t2s.len() as f64
}

/// A sampled ZoomOut, the samples of both shapes and the unit-area bases ([`sampled_run`]).
type SampledRun =
    (cfm::refine::SampledZoomOut, (Vec<u32>, Vec<u32>), (UnitAreaBasis, UnitAreaBasis));

/// A run's sampled ZoomOut rebuilt from public parts, paused at size `pause`: the run's
/// initial C1 (the pipeline without refinement), the farthest-point samples of both shapes
/// (as many as `opts`' plan asks for) and the ZoomOut of `schedule` on them. Also returns the
/// samples and the unit-area bases.
fn sampled_run(
    (x, y): (&TriMesh, &TriMesh),
    (bx, by): (&SpectralBasis, &SpectralBasis),
    opts: &MatchOptions,
    (schedule, pause): (SampleSchedule, usize),
) -> SampledRun {
    use cfm::geometry::sampling::{euclidean_farthest_points, farthest_from_centroid};
    use cfm::refine::{SampledZoomOut, ZoomOutOptions};
    let Refinement::ZoomOut(plan) = &opts.refine else { panic!("a ZoomOut plan") };
    let none = MatchOptions { refine: Refinement::None, retry_below: None, ..opts.clone() };
    let c0 = pipeline::match_bases(x, y, bx, by, &none, None).unwrap().c1;
    let (ux, uy) = (UnitAreaBasis::new(bx), UnitAreaBasis::new(by));
    let ns = plan.samples.unwrap().max(opts.k);
    let sample = |m: &TriMesh| {
        euclidean_farthest_points(m.vertices(), ns, farthest_from_centroid(m.vertices()))
    };
    let (sx, sy) = (sample(x), sample(y));
    let grow = schedule == SampleSchedule::Growing;
    let zo = ZoomOutOptions { k_final: opts.k, step: 1, grow };
    let (phi, psi) = (ux.eigenvectors.as_ref(), uy.eigenvectors.as_ref());
    let mut run = SampledZoomOut::new(phi, psi, c0.as_ref(), &sx, &sy, &zo).unwrap();
    run.run_to(pause, &|| false).unwrap();
    (run, (sx, sy), (ux, uy))
}

/// The score the retry compares runs by, recomputed from public parts: the run's sampled
/// ZoomOut ([`sampled_run`]) paused at the decision size, the sample map carried to every
/// target vertex (the match of its nearest target sample) and scored. `opts` says the
/// descriptors and the plan (samples, schedule).
fn decision_score(
    (x, y): (&TriMesh, &TriMesh),
    (bx, by): (&SpectralBasis, &SpectralBasis),
    opts: &MatchOptions,
) -> f64 {
    let Refinement::ZoomOut(plan) = &opts.refine else { panic!("a ZoomOut plan") };
    let pause = pipeline::decision_size(opts.k_init, opts.k);
    let (run, (sx, sy), _) = sampled_run((x, y), (bx, by), opts, (plan.schedule, pause));
    let map = run.current_sample_map(&|| false).unwrap();
    // The samples the map covers: a leading part of them in early growing iterations.
    let used = &sy[..map.len()];
    let centres: Vec<[f64; 3]> = used.iter().map(|&v| y.vertices()[v as usize]).collect();
    let owner = cfm::pointmap::nearest_3d(&centres, y.vertices());
    let t2s: Vec<u32> = owner.iter().map(|&s| sx[map[s as usize] as usize]).collect();
    map_orientation(x, y, &t2s)
}

#[test]
fn bijective_plan_gives_consistent_maps_of_a_moved_copy() {
    let Pair { src, x, y, truth, bx, by } = pair();
    let partner = mirror_partner(&src);
    let mirrored: Vec<u32> = truth.iter().map(|&v| partner[v as usize]).collect();
    let bp = BijectivePlan { k_start: 10, step: 5, final_iters: 1, full_iters: 1 };
    let plan = ZoomOutPlan { samples: Some(400), bijective: Some(bp), ..Default::default() };
    for method in [Method::Fm, Method::Cfm] {
        let o = MatchOptions { method, refine: Refinement::ZoomOut(plan), ..small_opts() };
        let r = pipeline::match_bases(&x, &y, &bx, &by, &o, None).unwrap();
        // The shape has one mirror plane: either the map or its mirror image is the truth.
        let e = exact(&r.target_to_source, &truth).max(exact(&r.target_to_source, &mirrored));
        let rt = round_trip(&r.target_to_source, &r.source_to_target);
        let c = r.diagnostics.coupling_residual;
        println!("{method:?} bijective: exact {e:.3}, round trip {rt:.3}, ||C2C1 - I|| {c:.3}");
        assert!(e > 0.99, "{method:?}: exact fraction {e}");
        assert!(rt > 0.99, "{method:?}: round trip {rt}");
        assert!(c < 1e-3, "{method:?}: coupling residual {c}");
        // The retry needs the plain ZoomOut's probe: not run.
        assert!(r.diagnostics.orientation_retry.is_empty());
    }
}

#[test]
fn basis_key_is_the_key_of_the_pipeline_basis() {
    let p = pair();
    assert_eq!(p.bx.key, pipeline::basis_key(p.x.content_hash()));
    assert_eq!(p.by.key, pipeline::basis_key(p.y.content_hash()));
}

#[test]
fn reflective_self_map_is_the_mirror_symmetry() {
    let raw = one_plane_shape();
    let partner = mirror_partner(&raw);
    // The construction really is mirror-symmetric: the partner map is an involution.
    assert!(
        exact(
            &partner.iter().map(|&p| partner[p as usize]).collect::<Vec<_>>(),
            &(0..partner.len() as u32).collect::<Vec<_>>()
        ) > 0.99
    );
    let x = trimesh(&raw);
    let opts = small_opts();
    let bx = pipeline::basis(&x, opts.k, "source", None).unwrap();
    let s = pipeline::reflective_self_map(&x, &bx, &opts, None).unwrap();
    assert_eq!(s.len(), raw.0.len());
    let o = map_orientation(&x, &x, &s);
    // Mean distance of each image from the true mirror partner, relative to the shape's size.
    let diam = 3.0;
    let err: f64 = s
        .iter()
        .zip(&partner)
        .map(|(&a, &b)| {
            let (p, q) = (raw.0[a as usize], raw.0[b as usize]);
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
        })
        .sum::<f64>()
        / (s.len() as f64 * diam);
    println!("self-map: orientation {o:.3}, mean distance to the mirror partner {err:.4}");
    assert!(o < -0.9, "orientation of the self-map {o}");
    assert!(err < 0.02, "mean distance from the mirror partner {err}");
    // Not the identity.
    assert!(exact(&s, &(0..s.len() as u32).collect::<Vec<_>>()) < 0.1);
}

#[test]
fn refinement_from_a_mirrored_start_is_repaired_by_the_self_map() {
    let Pair { src, x, y, truth, bx, by } = pair();
    let opts = small_opts();
    let partner = mirror_partner(&src);
    // From the truth, the refinement stays on the truth.
    let r = pipeline::match_bases_from(&x, &y, &bx, &by, &truth, &opts, None).unwrap();
    assert!(exact(&r.target_to_source, &truth) > 0.95);
    assert!(r.diagnostics.orientation > 0.95);
    // The mirror map (truth then x → −x) is a fixed point too, and the score says so.
    let mirrored: Vec<u32> = truth.iter().map(|&v| partner[v as usize]).collect();
    let r = pipeline::match_bases_from(&x, &y, &bx, &by, &mirrored, &opts, None).unwrap();
    println!(
        "from the mirror map: orientation {:.3}, exact {:.3}",
        r.diagnostics.orientation,
        exact(&r.target_to_source, &truth)
    );
    assert!(r.diagnostics.orientation < -0.9);
    // Composed with the self-map found without ground truth, it refines back to the truth.
    let s = pipeline::reflective_self_map(&x, &bx, &opts, None).unwrap();
    let repaired: Vec<u32> = r.target_to_source.iter().map(|&v| s[v as usize]).collect();
    let r = pipeline::match_bases_from(&x, &y, &bx, &by, &repaired, &opts, None).unwrap();
    let e = exact(&r.target_to_source, &truth);
    println!("repaired: orientation {:.3}, exact {e:.3}", r.diagnostics.orientation);
    assert!(e > 0.95, "exact fraction after the repair {e}");
    assert!(r.diagnostics.orientation > 0.95);
}

#[test]
fn retry_keeps_the_best_oriented_candidate() {
    let Pair { x, y, truth, bx, by, .. } = pair();
    // The default threshold: a good map is not retried.
    let opts = small_opts();
    let first = pipeline::match_bases(&x, &y, &bx, &by, &opts, None).unwrap();
    println!(
        "default: orientation {:.3}, exact {:.3}",
        first.diagnostics.orientation,
        exact(&first.target_to_source, &truth)
    );
    assert!(first.diagnostics.orientation >= opts.retry_below.unwrap());
    assert!(first.diagnostics.orientation_retry.is_empty());
    // Off: the same map.
    let off = MatchOptions { retry_below: None, ..small_opts() };
    let r = pipeline::match_bases(&x, &y, &bx, &by, &off, None).unwrap();
    assert_eq!(r.target_to_source, first.target_to_source);
    assert!(r.diagnostics.orientation_retry.is_empty());
    // A threshold above every score forces the retry: the first run and the half-band run
    // are reported, exactly one is selected, it has the highest score, and it is returned.
    // A candidate's score is that of its sample map at the decision size (k_init 10 → k 30:
    // size 15), carried to every target vertex.
    assert_eq!(pipeline::decision_size(10, 30), 15);
    let always = MatchOptions { retry_below: Some(2.0), ..small_opts() };
    let r = pipeline::match_bases(&x, &y, &bx, &by, &always, None).unwrap();
    let c = &r.diagnostics.orientation_retry;
    assert_eq!(c.len(), 2, "{c:?}");
    assert_eq!((c[0].start, c[0].descr_k), (RetryStart::Descriptors, 30));
    assert_eq!((c[1].start, c[1].descr_k), (RetryStart::HalfBand, 15));
    let half_band = || DescriptorOptions { band: Some(15), ..Default::default() };
    let score_of = |descriptors: DescriptorOptions| {
        decision_score((&x, &y), (&bx, &by), &MatchOptions { descriptors, ..small_opts() })
    };
    assert_eq!(c[0].orientation, score_of(DescriptorOptions::default()));
    assert_eq!(c[1].orientation, score_of(half_band()));
    assert_eq!(c.iter().filter(|c| c.selected).count(), 1);
    let sel = c.iter().find(|c| c.selected).unwrap();
    assert!(c.iter().all(|o| o.orientation <= sel.orientation));
    let direct = if sel.start == RetryStart::Descriptors {
        first.clone()
    } else {
        let half = MatchOptions { descriptors: half_band(), retry_below: None, ..small_opts() };
        pipeline::match_bases(&x, &y, &bx, &by, &half, None).unwrap()
    };
    assert_eq!(r.target_to_source, direct.target_to_source);
    assert_eq!(r.diagnostics.orientation, direct.diagnostics.orientation);
    assert!(r.seconds.iter().any(|(s, _)| *s == "orientation_retry"));
    // At full resolution there is no probe, so no retry.
    let full = ZoomOutPlan { samples: None, ..Default::default() };
    let o = MatchOptions { refine: Refinement::ZoomOut(full), ..always.clone() };
    let r = pipeline::match_bases(&x, &y, &bx, &by, &o, None).unwrap();
    assert!(r.diagnostics.orientation_retry.is_empty());
    // SHOT alone does not depend on the eigenpairs: no half-band run, only the first reported.
    let d = DescriptorOptions { family: pipeline::Descriptors::Shot, ..Default::default() };
    let shot = MatchOptions { descriptors: d, ..always };
    let r = pipeline::match_bases(&x, &y, &bx, &by, &shot, None).unwrap();
    let c = &r.diagnostics.orientation_retry;
    assert_eq!(c.len(), 1, "{c:?}");
    assert!(c[0].selected && c[0].start == RetryStart::Descriptors);
}

/// The index of the nearest row of `refs` to each row of `queries`, by brute force.
fn brute_nearest(queries: faer::MatRef<'_, f64>, refs: faer::MatRef<'_, f64>) -> Vec<u32> {
    let d = |i: usize, r: usize| -> f64 {
        (0..queries.ncols()).map(|j| (queries[(i, j)] - refs[(r, j)]).powi(2)).sum()
    };
    (0..queries.nrows())
        .map(|i| (0..refs.nrows()).min_by(|&a, &b| d(i, a).total_cmp(&d(i, b))).unwrap() as u32)
        .collect()
}

/// The four scores of `pipeline::ScheduleScores` (orientation, coverage, round trip, coupling
/// residual) of `schedule`'s map where the schedules are compared
/// (`pipeline::schedule_decision_size`), recomputed here from their definitions: brute-force
/// searches both ways and C2 by faer's least squares.
fn schedule_scores(
    (x, y): (&TriMesh, &TriMesh),
    (bx, by): (&SpectralBasis, &SpectralBasis),
    opts: &MatchOptions,
    schedule: SampleSchedule,
) -> [f64; 4] {
    use faer::linalg::solvers::SolveLstsq;
    let pause = pipeline::schedule_decision_size(opts.k_init, opts.k);
    let (run, (sx, sy), (ux, uy)) = sampled_run((x, y), (bx, by), opts, (schedule, pause));
    let (phi, psi) = (ux.eigenvectors.as_ref(), uy.eigenvectors.as_ref());
    let c1 = run.c1();
    let ns = sx.len();
    let k = c1.nrows();
    let phi_s = faer::Mat::<f64>::from_fn(ns, k, |i, j| phi[(sx[i] as usize, j)]);
    let psi_s = faer::Mat::<f64>::from_fn(ns, k, |i, j| psi[(sy[i] as usize, j)]);
    let emb = &phi_s * c1.transpose();
    let t2s = brute_nearest(psi_s.as_ref(), emb.as_ref());
    let s2t = brute_nearest(emb.as_ref(), psi_s.as_ref());
    let centres: Vec<[f64; 3]> = sy.iter().map(|&v| y.vertices()[v as usize]).collect();
    let owner = cfm::pointmap::nearest_3d(&centres, y.vertices());
    let spread: Vec<u32> = owner.iter().map(|&s| sx[t2s[s as usize] as usize]).collect();
    let mut hit = t2s.clone();
    hit.sort_unstable();
    hit.dedup();
    let back = (0..ns).filter(|&i| s2t[t2s[i] as usize] as usize == i).count();
    let rhs = faer::Mat::<f64>::from_fn(ns, k, |i, j| psi_s[(s2t[i] as usize, j)]);
    let c2 = phi_s.qr().solve_lstsq(&rhs);
    let residual = &c2 * c1 - faer::Mat::<f64>::identity(k, k);
    [
        map_orientation(x, y, &spread),
        hit.len() as f64 / ns as f64,
        back as f64 / ns as f64,
        residual.norm_l2(),
    ]
}

#[test]
fn both_schedules_keep_growing_only_when_it_dominates() {
    let Pair { x, y, bx, by, .. } = pair();
    let with = |schedule, retry_below| {
        let plan = ZoomOutPlan { samples: Some(400), schedule, ..Default::default() };
        let o = MatchOptions { refine: Refinement::ZoomOut(plan), retry_below, ..small_opts() };
        pipeline::match_bases(&x, &y, &bx, &by, &o, None).unwrap()
    };
    let below = small_opts().retry_below;
    let both = with(SampleSchedule::Both, below);
    // The retry does not fire on this pair: the two schedules are reported, all first.
    assert!(both.diagnostics.orientation_retry.is_empty());
    let c = &both.diagnostics.schedules;
    println!("{c:?}");
    assert_eq!(c.len(), 2, "{c:?}");
    assert_eq!((c[0].schedule, c[1].schedule), (SampleSchedule::All, SampleSchedule::Growing));
    for s in c {
        let plan = ZoomOutPlan { samples: Some(400), schedule: s.schedule, ..Default::default() };
        let o = MatchOptions { refine: Refinement::ZoomOut(plan), ..small_opts() };
        let want = schedule_scores((&x, &y), (&bx, &by), &o, s.schedule);
        let got = [s.orientation, s.coverage, s.round_trip, s.coupling_residual];
        for (g, w) in got.iter().zip(want) {
            assert!(
                (g - w).abs() <= 1e-9 * w.abs().max(1.0),
                "{:?}: {got:?} against {want:?}",
                s.schedule
            );
        }
        assert!(s.coverage > 0.0 && s.coverage <= 1.0 && s.round_trip <= 1.0, "{s:?}");
    }
    // Growing is kept exactly when it dominates, and the map is then that schedule's alone.
    let keep = pipeline::dominates(&c[1], &c[0]);
    assert!(c[usize::from(keep)].selected && !c[usize::from(!keep)].selected);
    let alone = with(c[usize::from(keep)].schedule, below);
    assert_eq!(both.target_to_source, alone.target_to_source);
    assert_eq!(both.source_to_target, alone.source_to_target);
    assert!(both.seconds.iter().any(|(s, _)| *s == "second_schedule"));
    // One schedule: nothing reported.
    assert!(alone.diagnostics.schedules.is_empty());
    // A forced retry runs its candidates with every sample; the two schedules compete only
    // when the first run is kept.
    let forced = with(SampleSchedule::Both, Some(2.0));
    let r = &forced.diagnostics.orientation_retry;
    assert_eq!(r.len(), 2, "{r:?}");
    assert!(r.iter().all(|c| c.schedule == SampleSchedule::All), "{r:?}");
    assert_eq!(r.iter().filter(|c| c.selected).count(), 1);
    let first_kept = r[0].selected;
    assert_eq!(forced.diagnostics.schedules.len(), if first_kept { 2 } else { 0 });
}

#[test]
fn dominance_is_strict_on_all_four_scores() {
    use cfm::pipeline::ScheduleScores;
    let a = ScheduleScores {
        schedule: SampleSchedule::All,
        orientation: 0.8,
        coverage: 0.6,
        round_trip: 0.3,
        coupling_residual: 2.0,
        selected: false,
    };
    let b = ScheduleScores {
        schedule: SampleSchedule::Growing,
        orientation: 0.81,
        coverage: 0.61,
        round_trip: 0.31,
        coupling_residual: 1.9,
        ..a
    };
    assert!(pipeline::dominates(&b, &a) && !pipeline::dominates(&a, &b));
    assert!(!pipeline::dominates(&a, &a), "a tie is not better");
    for worse in [
        ScheduleScores { orientation: 0.8, ..b },
        ScheduleScores { coverage: 0.5, ..b },
        ScheduleScores { round_trip: f64::NAN, ..b },
        ScheduleScores { coupling_residual: 2.0, ..b },
    ] {
        assert!(!pipeline::dominates(&worse, &a), "{worse:?}");
    }
}

#[test]
fn bad_start_maps_are_named() {
    let src = one_plane_shape();
    let x = trimesh(&src);
    let opts = small_opts();
    let bx = pipeline::basis(&x, opts.k, "source", None).unwrap();
    let n = src.0.len();
    let short = vec![0u32; n - 1];
    let e = pipeline::match_bases_from(&x, &x, &bx, &bx, &short, &opts, None).unwrap_err();
    assert!(matches!(e, MatchError::StartMap(_)), "{e}");
    assert!(e.to_string().contains(&format!("{} entries", n - 1)), "{e}");
    let mut bad: Vec<u32> = (0..n as u32).collect();
    bad[7] = n as u32;
    let e = pipeline::match_bases_from(&x, &x, &bx, &bx, &bad, &opts, None).unwrap_err();
    assert!(e.to_string().contains("entry 7"), "{e}");
    let e =
        pipeline::reflective_self_map(&x, &bx, &MatchOptions { k: 40, ..opts }, None).unwrap_err();
    assert!(matches!(e, MatchError::InvalidK { .. }), "{e}");
}

/// `perm[old] = new`: renumbers a mesh's vertices (faces rewritten to match).
fn renumbered(m: &RawMesh, seed: u64) -> (RawMesh, Vec<u32>) {
    synthetic::permute(m, seed)
}

#[test]
fn default_maps_do_not_depend_on_the_vertex_order() {
    // The same geometric pair, the target numbered two ways: the maps must agree exactly once
    // the numbering is undone (the ZoomOut samples start at the vertex farthest from the
    // centroid, not at vertex 0).
    let src = synthetic::bumpy_torus(36, 14, 0.0, 0);
    let moved = synthetic::transform(&src, [0.2, 1.0, 0.3], 0.7, 1.7, [0.5, 2.0, -1.0]);
    let (y1, _) = renumbered(&moved, 21);
    let (y2, perm) = renumbered(&y1, 22);
    let opts = with_samples(300);
    let x = trimesh(&src);
    let r1 = pipeline::match_shapes(&x, &trimesh(&y1), &opts, None).unwrap();
    let r2 = pipeline::match_shapes(&x, &trimesh(&y2), &opts, None).unwrap();
    for (old, &new) in perm.iter().enumerate() {
        assert_eq!(r2.target_to_source[new as usize], r1.target_to_source[old], "target {old}");
    }
    for (a, b) in r1.source_to_target.iter().zip(&r2.source_to_target) {
        assert_eq!(*b, perm[*a as usize]);
    }
    // The start itself: the same point whatever the numbering, motion and scale.
    let p1 = cfm::geometry::sampling::farthest_from_centroid(&y1.0);
    let p2 = cfm::geometry::sampling::farthest_from_centroid(&y2.0);
    assert_eq!(perm[p1] as usize, p2);
    let m = synthetic::transform(&y1, [1.0, 0.0, 0.0], 1.1, 0.01, [9.0, 9.0, 9.0]);
    assert_eq!(cfm::geometry::sampling::farthest_from_centroid(&m.0), p1);
}

#[test]
fn retry_on_cat_lion_keeps_the_half_band_run() {
    // The development pair on which the default retry fires with a spectral candidate
    // (bench/MATCH.md): the first run scores below 0.5 at the decision size, the half-band
    // run above it; the returned map is the half-band run's alone, bit for bit, and keeps its
    // orientation to the end. Skipped without the data folder.
    let test = "retry::retry_on_cat_lion_keeps_the_half_band_run";
    let file = |f: &str| crate::support::data_file_or_skip(test, f);
    let (Some(pc), Some(pl)) =
        (file("nonisometric_pyfm/cat-00.off"), file("nonisometric_pyfm/lion-00.off"))
    else {
        return;
    };
    let read = |p| cfm::mesh::read(p, None, &Default::default()).unwrap();
    let (x, y) = (read(&pc), read(&pl));
    let opts = MatchOptions::default();
    let bx = pipeline::basis(&x, opts.k, "source", None).unwrap();
    let by = pipeline::basis(&y, opts.k, "target", None).unwrap();
    let r = pipeline::match_bases(&x, &y, &bx, &by, &opts, None).unwrap();
    let c = &r.diagnostics.orientation_retry;
    println!("{c:?}; final orientation {:.3}", r.diagnostics.orientation);
    assert_eq!(c.len(), 2, "{c:?}");
    assert_eq!((c[0].start, c[1].start), (RetryStart::Descriptors, RetryStart::HalfBand));
    assert!(c[0].orientation < 0.5 && c[1].orientation > 0.8, "{c:?}");
    assert!(c[1].selected && !c[0].selected);
    assert!(r.diagnostics.orientation > 0.8);
    let d = DescriptorOptions { band: Some(50), ..Default::default() };
    let half = MatchOptions { descriptors: d, retry_below: None, ..Default::default() };
    let alone = pipeline::match_bases(&x, &y, &bx, &by, &half, None).unwrap();
    assert_eq!(r.target_to_source, alone.target_to_source);
    assert_eq!(r.source_to_target, alone.source_to_target);
}
