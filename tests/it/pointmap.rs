//! Point-map conversions (docs/MATH.md §7.1), exact nearest neighbours, and refinement (§7.2–7.3).

use cfm::mesh::synthetic::{self, RawMesh};
use cfm::mesh::{MeshOptions, TriMesh};
use cfm::pointmap::{
    fmap_c2_from_pointmap, fmap_from_pointmap, nearest_3d, nearest_rows, pointmap_from_c1,
    pointmap_from_c1_adjoint, pointmap_from_c2, pointmap_from_c2_adjoint,
};
use cfm::spectral::laplacian::{Laplacian, LaplacianOptions};
use cfm::spectral::{EigenOptions, SpectralBasis, eigenbasis};
use cfm::util::rng::SplitMix64;
use faer::{Mat, MatRef};

fn random_mat(rng: &mut SplitMix64, r: usize, c: usize) -> Mat<f64> {
    let mut m = Mat::<f64>::zeros(r, c);
    for j in 0..c {
        for i in 0..r {
            m[(i, j)] = rng.next_signed();
        }
    }
    m
}

fn naive_nearest(q: &Mat<f64>, r: &Mat<f64>) -> Vec<u32> {
    (0..q.nrows())
        .map(|i| {
            let mut best = (f64::INFINITY, 0u32);
            for j in 0..r.nrows() {
                let d: f64 = (0..q.ncols()).map(|c| (q[(i, c)] - r[(j, c)]).powi(2)).sum();
                if d < best.0 {
                    best = (d, j as u32);
                }
            }
            best.1
        })
        .collect()
}

/// An ellipsoid with a smooth off-centre bump: no symmetry, simple eigenvalues.
fn asymmetric_blob(levels: u32) -> RawMesh {
    let (v, f) = synthetic::icosphere(levels);
    let v = v
        .iter()
        .map(|p| {
            let bump = 0.35
                * (-((p[0] - 0.6).powi(2) + (p[1] - 0.3).powi(2) + (p[2] - 0.7).powi(2)) / 0.2)
                    .exp();
            let s = 1.0 + bump + 0.1 * p[0] * p[1];
            [1.3 * s * p[0], s * p[1], 0.8 * s * p[2]]
        })
        .collect();
    (v, f)
}

fn basis(raw: &RawMesh, k: usize) -> SpectralBasis {
    let m = TriMesh::try_new(raw.0.clone(), raw.1.clone(), &MeshOptions::default()).unwrap();
    let lap = Laplacian::new(&m, &LaplacianOptions::default()).unwrap();
    eigenbasis(&lap, &EigenOptions { k, ..Default::default() }, None).unwrap()
}

/// X = blob, Y = its permuted copy. Returns (basis X, basis Y, π*_YX, π*_XY).
fn permuted_pair(levels: u32, k: usize) -> (SpectralBasis, SpectralBasis, Vec<u32>, Vec<u32>) {
    let raw = asymmetric_blob(levels);
    let (raw_y, perm) = synthetic::permute(&raw, 7);
    let bx = basis(&raw, k);
    let by = basis(&raw_y, k);
    // perm[x] = y, so π*_XY = perm and π*_YX is its inverse.
    let mut pi_yx = vec![0u32; perm.len()];
    for (x, &y) in perm.iter().enumerate() {
        pi_yx[y as usize] = x as u32;
    }
    (bx, by, pi_yx, perm)
}

#[test]
fn blocked_nn_matches_naive_on_random_data() {
    let mut rng = SplitMix64::new(42);
    // Sizes straddle the block sizes (256 queries, 2048 references) to exercise partial tiles.
    for &(m, n, d) in &[(1, 1, 1), (7, 3, 5), (300, 2100, 12), (513, 4097, 3), (50, 10, 40)] {
        let q = random_mat(&mut rng, m, d);
        let r = random_mat(&mut rng, n, d);
        assert_eq!(
            nearest_rows(q.as_ref(), r.as_ref(), None).unwrap(),
            naive_nearest(&q, &r),
            "m={m} n={n} d={d}"
        );
    }
}

#[test]
fn blocked_nn_is_exact_below_f32_resolution() {
    // Reference rows come in clusters of near-copies 1e-9 apart (far below f32 resolution),
    // shifted by a large common offset: the f32 filter cannot separate them, the f64 rescoring
    // must, and the answer must equal the naive f64 search.
    let mut rng = SplitMix64::new(77);
    let d = 30;
    let base = random_mat(&mut rng, 60, d);
    let r = Mat::<f64>::from_fn(3000, d, |i, j| 1e3 + base[(i % 60, j)] + 1e-9 * rng.next_signed());
    let q = Mat::<f64>::from_fn(500, d, |i, j| 1e3 + base[(i % 60, j)] + 1e-9 * rng.next_signed());
    assert_eq!(nearest_rows(q.as_ref(), r.as_ref(), None).unwrap(), naive_nearest(&q, &r));
    // More near-copies than the candidate cap (4 clusters × 300 copies): the direct fallback.
    let r = Mat::<f64>::from_fn(1200, d, |i, j| base[(i % 4, j)] + 1e-9 * rng.next_signed());
    let q = Mat::<f64>::from_fn(100, d, |i, j| base[(i % 4, j)] + 1e-9 * rng.next_signed());
    assert_eq!(nearest_rows(q.as_ref(), r.as_ref(), None).unwrap(), naive_nearest(&q, &r));
}

#[test]
fn hinted_nn_equals_naive_whatever_the_hints() {
    use cfm::pointmap::{PREFIX_MIN_DIM, nearest_rows_hinted};
    let mut rng = SplitMix64::new(43);
    // Widths below and above the prefix threshold, sizes straddling the block sizes.
    for &(m, n, d) in &[(1, 1, 1), (7, 3, 5), (300, 2100, 12), (513, 4097, 40), (50, 10, 101)] {
        assert!(d < PREFIX_MIN_DIM || d.div_ceil(2) < d);
        let q = random_mat(&mut rng, m, d);
        let r = random_mat(&mut rng, n, d);
        let want = naive_nearest(&q, &r);
        // Perfect hints, hints one off, constant hints and random hints.
        let perfect = want.clone();
        let off: Vec<u32> = want.iter().map(|&w| (w + 1) % n as u32).collect();
        let zero = vec![0u32; m];
        let random: Vec<u32> = (0..m).map(|_| (rng.next_u64() % n as u64) as u32).collect();
        for (name, h) in
            [("perfect", &perfect), ("off", &off), ("zero", &zero), ("random", &random)]
        {
            assert_eq!(
                nearest_rows_hinted(q.as_ref(), r.as_ref(), h, None).unwrap(),
                want,
                "m={m} n={n} d={d} {name}"
            );
        }
    }
    // Smooth embeddings like ZoomOut's (decaying columns): a near-identity match of a jittered copy.
    let d = 64;
    let r = Mat::<f64>::from_fn(3000, d, |_, j| rng.next_signed() / (1.0 + j as f64).sqrt());
    let q = Mat::<f64>::from_fn(3000, d, |i, j| r[(i, j)] + 0.05 * rng.next_signed());
    let want = naive_nearest(&q, &r);
    let ident: Vec<u32> = (0..3000).collect();
    assert_eq!(nearest_rows_hinted(q.as_ref(), r.as_ref(), &ident, None).unwrap(), want);
    // Clusters of near-copies below f32 resolution, more of them than the candidate cap, so
    // full lists are rescored and tightened, and some queries fall back to the direct scan.
    let base = random_mat(&mut rng, 4, 40);
    let r = Mat::<f64>::from_fn(1200, 40, |i, j| 1e3 + base[(i % 4, j)] + 1e-9 * rng.next_signed());
    let q = Mat::<f64>::from_fn(100, 40, |i, j| 1e3 + base[(i % 4, j)] + 1e-9 * rng.next_signed());
    let h: Vec<u32> = (0..100).map(|i| (1199 - i) as u32).collect();
    assert_eq!(
        nearest_rows_hinted(q.as_ref(), r.as_ref(), &h, None).unwrap(),
        naive_nearest(&q, &r)
    );
    // Duplicates: ties still go to the lowest index, even when the hint names a later copy.
    let base = random_mat(&mut rng, 100, 50);
    let r = Mat::<f64>::from_fn(3000, 50, |i, j| base[(i % 100, j)]);
    let q = Mat::<f64>::from_fn(400, 50, |i, j| base[(i % 100, j)]);
    let h: Vec<u32> = (0..400).map(|i| (2900 + i % 100) as u32).collect();
    let got = nearest_rows_hinted(q.as_ref(), r.as_ref(), &h, None).unwrap();
    assert!(got.iter().enumerate().all(|(i, &g)| g as usize == i % 100));
}

#[test]
#[should_panic(expected = "out of range")]
fn hinted_nn_rejects_out_of_range_hints() {
    let r = Mat::<f64>::zeros(5, 3);
    let q = Mat::<f64>::zeros(2, 3);
    cfm::pointmap::nearest_rows_hinted(q.as_ref(), r.as_ref(), &[0, 5], None).unwrap();
}

#[test]
fn blocked_nn_breaks_ties_by_lowest_index() {
    // Duplicated reference rows: every query must get the first copy.
    let mut rng = SplitMix64::new(5);
    let base = random_mat(&mut rng, 100, 6);
    let r = Mat::<f64>::from_fn(3000, 6, |i, j| base[(i % 100, j)]);
    let q = Mat::<f64>::from_fn(400, 6, |i, j| base[(i % 100, j)]);
    let got = nearest_rows(q.as_ref(), r.as_ref(), None).unwrap();
    for (i, &g) in got.iter().enumerate() {
        assert_eq!(g as usize, i % 100);
    }
    // All-equal references: index 0.
    let r0 = Mat::<f64>::zeros(5000, 4);
    let q0 = random_mat(&mut rng, 10, 4);
    assert!(nearest_rows(q0.as_ref(), r0.as_ref(), None).unwrap().iter().all(|&g| g == 0));
}

#[test]
fn ground_truth_fmap_converts_back_to_the_permutation() {
    let k = 30;
    let (bx, by, pi_yx, pi_xy) = permuted_pair(3, k);
    let (phi, psi) = (bx.eigenvectors.as_ref(), by.eigenvectors.as_ref());
    let c1 = fmap_from_pointmap(phi, psi, &by.mass, &pi_yx);
    assert_eq!((c1.nrows(), c1.ncols()), (k, k));
    // C1 is orthogonal for an isometry (same mesh, renumbered).
    let ctc = c1.transpose() * &c1;
    for i in 0..k {
        for j in 0..k {
            let want = if i == j { 1.0 } else { 0.0 };
            assert!((ctc[(i, j)] - want).abs() < 1e-8, "C1ᵀC1[{i},{j}] = {}", ctc[(i, j)]);
        }
    }
    assert_eq!(pointmap_from_c1(phi, psi, c1.as_ref(), None).unwrap(), pi_yx);
    assert_eq!(pointmap_from_c1_adjoint(phi, psi, c1.as_ref()), pi_yx);
    let c2 = fmap_c2_from_pointmap(phi, psi, &bx.mass, &pi_xy);
    assert_eq!(pointmap_from_c2(phi, psi, c2.as_ref()), pi_xy);
    assert_eq!(pointmap_from_c2_adjoint(phi, psi, c2.as_ref()), pi_xy);
    // Coupling: C2 C1 = I.
    let c2c1 = &c2 * &c1;
    for i in 0..k {
        assert!((c2c1[(i, i)] - 1.0).abs() < 1e-8);
    }
    // A larger basis than the map is accepted (first k columns are used).
    let c_small = c1.as_ref().submatrix(0, 0, 10, 10).to_owned();
    let pi_small = pointmap_from_c1(phi, psi, c_small.as_ref(), None).unwrap();
    assert_eq!(pi_small.len(), psi.nrows());
}

#[test]
fn rectangular_maps_have_documented_shapes() {
    let mut rng = SplitMix64::new(9);
    let (nx, ny, kx, ky) = (200, 150, 12, 8);
    let phi = random_mat(&mut rng, nx, kx);
    let psi = random_mat(&mut rng, ny, ky);
    let pi_yx: Vec<u32> = (0..ny as u32).map(|y| (y * 7) % nx as u32).collect();
    let mass_y = vec![1.0; ny];
    let c1 = fmap_from_pointmap(phi.as_ref(), psi.as_ref(), &mass_y, &pi_yx);
    assert_eq!((c1.nrows(), c1.ncols()), (ky, kx));
    let p = pointmap_from_c1(phi.as_ref(), psi.as_ref(), c1.as_ref(), None).unwrap();
    assert_eq!(p.len(), ny);
    assert!(p.iter().all(|&x| (x as usize) < nx));
    let pa = pointmap_from_c1_adjoint(phi.as_ref(), psi.as_ref(), c1.as_ref());
    assert_eq!(pa.len(), ny);
    let c2 = Mat::<f64>::from_fn(kx, ky, |i, j| if i == j { 1.0 } else { 0.0 });
    let q = pointmap_from_c2(phi.as_ref(), psi.as_ref(), c2.as_ref());
    assert_eq!(q.len(), nx);
    assert!(q.iter().all(|&y| (y as usize) < ny));
    assert_eq!(pointmap_from_c2_adjoint(phi.as_ref(), psi.as_ref(), c2.as_ref()).len(), nx);
}

#[test]
fn nearest_3d_matches_brute_force() {
    let mut rng = SplitMix64::new(3);
    let pts: Vec<[f64; 3]> =
        (0..5000).map(|_| [rng.next_signed(), rng.next_signed(), rng.next_signed()]).collect();
    let qs: Vec<[f64; 3]> =
        (0..1000).map(|_| [rng.next_signed(), rng.next_signed(), rng.next_signed()]).collect();
    let got = nearest_3d(&pts, &qs);
    let p = Mat::<f64>::from_fn(pts.len(), 3, |i, j| pts[i][j]);
    let q = Mat::<f64>::from_fn(qs.len(), 3, |i, j| qs[i][j]);
    assert_eq!(got, naive_nearest(&q, &p));
    assert!(nearest_3d(&pts, &[]).is_empty());
}

// ---------------------------------------------------------------------------------------------
// Refinement (docs/MATH.md §7.2, §7.3)

use cfm::geometry::sampling::{euclidean_farthest_points, random_sample};
use cfm::refine::{
    IcpOptions, RefineError, SampledZoomOut, ZoomOutOptions, active_samples, icp, zoomout,
    zoomout_subsampled,
};

/// Fraction of exactly recovered vertices and mean Euclidean error (positions of X).
fn accuracy(pi: &[u32], truth: &[u32], pos_x: &[[f64; 3]]) -> (f64, f64) {
    let exact = pi.iter().zip(truth).filter(|(a, b)| a == b).count() as f64 / pi.len() as f64;
    let mean = pi
        .iter()
        .zip(truth)
        .map(|(&a, &b)| {
            let (p, q) = (pos_x[a as usize], pos_x[b as usize]);
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
        })
        .sum::<f64>()
        / pi.len() as f64;
    (exact, mean)
}

/// Ground-truth C1 at size k0, plus uniform noise of amplitude `noise`.
fn perturbed_c1(
    bx: &SpectralBasis,
    by: &SpectralBasis,
    pi_yx: &[u32],
    k0: usize,
    noise: f64,
) -> Mat<f64> {
    let phi = bx.eigenvectors.as_ref().subcols(0, k0);
    let psi = by.eigenvectors.as_ref().subcols(0, k0);
    let mut c = fmap_from_pointmap(phi, psi, &by.mass, pi_yx);
    let mut rng = SplitMix64::new(1234);
    for j in 0..k0 {
        for i in 0..k0 {
            c[(i, j)] += noise * rng.next_signed();
        }
    }
    c
}

#[test]
fn zoomout_improves_and_icp_does_not_hurt() {
    let (k0, kf) = (8, 40);
    let (bx, by, pi_yx, _) = permuted_pair(3, kf);
    let pos_x = asymmetric_blob(3).0;
    let (phi, psi) = (bx.eigenvectors.as_ref(), by.eigenvectors.as_ref());
    let c0 = perturbed_c1(&bx, &by, &pi_yx, k0, 0.1);
    let never = || false;

    let pi0 = pointmap_from_c1(phi, psi, c0.as_ref(), None).unwrap();
    let acc0 = accuracy(&pi0, &pi_yx, &pos_x);

    let z = zoomout(
        phi,
        psi,
        &by.mass,
        c0.as_ref(),
        &ZoomOutOptions { k_final: kf, ..Default::default() },
        &never,
    )
    .unwrap();
    assert_eq!((z.c1.nrows(), z.c1.ncols()), (kf, kf));
    assert_eq!(z.iterations, kf - k0);
    let accz = accuracy(&z.pi_yx, &pi_yx, &pos_x);

    let i = icp(phi, psi, &by.mass, c0.as_ref(), &IcpOptions::default(), &never).unwrap();
    let acci = accuracy(&i.pi_yx, &pi_yx, &pos_x);
    // ICP output is orthogonal.
    let ctc = i.c1.transpose() * &i.c1;
    for a in 0..k0 {
        for b in 0..k0 {
            let want = if a == b { 1.0 } else { 0.0 };
            assert!((ctc[(a, b)] - want).abs() < 1e-10);
        }
    }

    println!(
        "n={} k0={k0}: init exact {:.3} mean {:.4}; zoomout→{kf} exact {:.3} mean {:.4}; \
         icp exact {:.3} mean {:.4} ({} it)",
        pos_x.len(),
        acc0.0,
        acc0.1,
        accz.0,
        accz.1,
        acci.0,
        acci.1,
        i.iterations
    );
    assert!(accz.0 > acc0.0 && accz.1 < acc0.1, "zoomout did not improve: {acc0:?} → {accz:?}");
    assert!(accz.0 > 0.9, "zoomout exact fraction {}", accz.0);
    assert!(acci.1 <= acc0.1 * 1.001, "icp made it worse: {acc0:?} → {acci:?}");
}

#[test]
fn zoomout_subsampled_accuracy() {
    // Timings: `cargo bench --bench kernels -- zoomout`.
    let (k0, kf) = (8, 40);
    let (bx, by, pi_yx, perm) = permuted_pair(4, kf); // 2562 vertices
    let raw = asymmetric_blob(4);
    let pos_x = raw.0.clone();
    // Positions of Y: vertex perm[x] of Y is vertex x of X.
    let mut pos_y = vec![[0.0; 3]; pos_x.len()];
    for (x, &y) in perm.iter().enumerate() {
        pos_y[y as usize] = pos_x[x];
    }
    let (phi, psi) = (bx.eigenvectors.as_ref(), by.eigenvectors.as_ref());
    let c0 = perturbed_c1(&bx, &by, &pi_yx, k0, 0.1);
    let opts = ZoomOutOptions { k_final: kf, ..Default::default() };
    let never = || false;

    let full = zoomout(phi, psi, &by.mass, c0.as_ref(), &opts, &never).unwrap();
    let acc_full = accuracy(&full.pi_yx, &pi_yx, &pos_x);
    println!(
        "full zoomout n={} {k0}→{kf}: exact {:.3} mean {:.4}",
        pos_x.len(),
        acc_full.0,
        acc_full.1
    );

    for (name, sx, sy) in [
        (
            "fps 500",
            euclidean_farthest_points(&pos_x, 500, 0),
            euclidean_farthest_points(&pos_y, 500, 0),
        ),
        ("random 500", random_sample(pos_x.len(), 500, 1), random_sample(pos_y.len(), 500, 2)),
    ] {
        let s = zoomout_subsampled(phi, psi, c0.as_ref(), &sx, &sy, &opts, &never).unwrap();
        let s_pi = pointmap_from_c1(phi, psi, s.c1.as_ref(), None).unwrap();
        let acc = accuracy(&s_pi, &pi_yx, &pos_x);
        println!("{name} zoomout: exact {:.3} mean {:.4}", acc.0, acc.1);
        assert_eq!((s.c1.nrows(), s.c1.ncols()), (kf, kf));
        assert!(
            acc.1
                < accuracy(&pointmap_from_c1(phi, psi, c0.as_ref(), None).unwrap(), &pi_yx, &pos_x)
                    .1
        );
    }
    assert!(acc_full.0 > 0.9);
}

/// The permuted blob pair of [`permuted_pair`] at `kf` pairs, its true π_YX, the source's
/// positions, a perturbed k0×k0 start and 600 farthest-point samples per shape.
struct SampledPair {
    bx: SpectralBasis,
    by: SpectralBasis,
    pi_yx: Vec<u32>,
    pos_x: Vec<[f64; 3]>,
    c0: Mat<f64>,
    sx: Vec<u32>,
    sy: Vec<u32>,
}

fn sampled_pair(k0: usize, kf: usize) -> SampledPair {
    let (bx, by, pi_yx, perm) = permuted_pair(4, kf);
    let pos_x = asymmetric_blob(4).0;
    let mut pos_y = vec![[0.0; 3]; pos_x.len()];
    for (x, &y) in perm.iter().enumerate() {
        pos_y[y as usize] = pos_x[x];
    }
    let c0 = perturbed_c1(&bx, &by, &pi_yx, k0, 0.1);
    let (sx, sy) =
        (euclidean_farthest_points(&pos_x, 600, 0), euclidean_farthest_points(&pos_y, 600, 0));
    SampledPair { bx, by, pi_yx, pos_x, c0, sx, sy }
}

#[test]
fn growing_samples_follow_their_schedule() {
    // The schedule: eighths of the samples in proportion to the size, at least k_next rows,
    // never more than there are, every sample in the last eighth of the sizes.
    assert_eq!(active_samples(2000, 21, 100), 500);
    assert_eq!(active_samples(2000, 50, 100), 1000);
    assert_eq!(active_samples(2000, 88, 100), 2000);
    assert_eq!(active_samples(2000, 100, 100), 2000);
    assert_eq!(active_samples(90, 30, 40), 68);
    assert_eq!(active_samples(90, 36, 40), 90);
    assert_eq!(active_samples(100, 5, 40), 13);
    let mut last = 0;
    for k in 1..=120 {
        let a = active_samples(1000, k, 120);
        assert!(a >= last && a >= k && a <= 1000, "k {k}: {a} after {last}");
        last = a;
    }
    // A growing run is the chain of one-step runs on the leading samples that the schedule
    // names (each from the previous C1): the same exact searches, the same fits up to the
    // rounding of QRs of different widths.
    let (k0, kf) = (8, 40);
    let SampledPair { bx, by, pi_yx, pos_x, c0, sx, sy } = sampled_pair(k0, kf);
    let (phi, psi) = (bx.eigenvectors.as_ref(), by.eigenvectors.as_ref());
    let never = || false;
    let grow = ZoomOutOptions { k_final: kf, step: 1, grow: true };
    let g = zoomout_subsampled(phi, psi, c0.as_ref(), &sx, &sy, &grow, &never).unwrap();
    assert_eq!((g.c1.nrows(), g.c1.ncols(), g.iterations), (kf, kf, kf - k0));
    assert_eq!(g.sample_map.len(), sy.len());
    let mut c = c0.clone();
    let mut map = Vec::new();
    for k in k0..kf {
        let a = active_samples(600, k + 1, kf);
        let one = ZoomOutOptions { k_final: k + 1, step: 1, grow: false };
        let r = zoomout_subsampled(phi, psi, c.as_ref(), &sx[..a], &sy[..a], &one, &never).unwrap();
        (c, map) = (r.c1, r.sample_map);
    }
    assert_eq!(map, g.sample_map);
    let diff = (0..kf)
        .flat_map(|i| (0..kf).map(move |j| (i, j)))
        .map(|(i, j)| (c[(i, j)] - g.c1[(i, j)]).abs())
        .fold(0.0f64, f64::max);
    assert!(diff < 1e-9, "max |ΔC1| = {diff:e}");
    // And it refines: the mean error of its C1's full-resolution map is under half the start's.
    let acc = accuracy(&pointmap_from_c1(phi, psi, g.c1.as_ref(), None).unwrap(), &pi_yx, &pos_x);
    let acc0 = accuracy(&pointmap_from_c1(phi, psi, c0.as_ref(), None).unwrap(), &pi_yx, &pos_x);
    println!(
        "growing samples: exact {:.3} mean {:.4} (start {:.3} / {:.4})",
        acc.0, acc.1, acc0.0, acc0.1
    );
    assert!(acc.1 < 0.5 * acc0.1, "{acc0:?} → {acc:?}");
}

#[test]
fn paused_sample_zoomout_is_the_uninterrupted_run() {
    // Paused at an intermediate size, looked at and resumed, the run is the uninterrupted one
    // bit for bit, with both schedules; before any iteration its sample map is R1 of the
    // initial C1 on the samples.
    let (k0, kf) = (8, 40);
    let SampledPair { bx, by, pi_yx, c0, sx, sy, .. } = sampled_pair(k0, kf);
    let (phi, psi) = (bx.eigenvectors.as_ref(), by.eigenvectors.as_ref());
    let never = || false;
    for grow in [false, true] {
        let opts = ZoomOutOptions { k_final: kf, step: 1, grow };
        let whole = zoomout_subsampled(phi, psi, c0.as_ref(), &sx, &sy, &opts, &never).unwrap();
        let mut run = SampledZoomOut::new(phi, psi, c0.as_ref(), &sx, &sy, &opts).unwrap();
        assert!(run.sample_map().is_none());
        let at_start = run.current_sample_map(&never).unwrap();
        let emb = gather(phi, &sx, k0) * c0.transpose();
        let q = gather(psi, &sy, k0);
        assert_eq!(at_start, nearest_rows(q.as_ref(), emb.as_ref(), None).unwrap());
        run.run_to(17, &never).unwrap();
        assert_eq!((run.c1().nrows(), run.c1().ncols(), run.iterations()), (17, 17, 9));
        let paused = run.current_sample_map(&never).unwrap();
        assert_eq!(run.sample_map(), Some(paused.as_slice()));
        // A size already reached, or beyond the final one, runs nothing more / stops at it.
        run.run_to(12, &never).unwrap();
        assert_eq!(run.iterations(), 9);
        let mut copy = run.clone();
        let resumed = run.finish(&never).unwrap();
        assert_eq!(resumed.c1, whole.c1, "grow {grow}");
        assert_eq!(resumed.sample_map, whole.sample_map);
        assert_eq!(resumed.iterations, whole.iterations);
        copy.run_to(1000, &never).unwrap();
        assert_eq!(copy.c1().nrows(), kf);
        assert_eq!(copy.c1().to_owned(), whole.c1);
    }
    // An initial map of the final size: no iteration, the map of R1 on the samples.
    let c_full = perturbed_c1(&bx, &by, &pi_yx, kf, 0.1);
    let opts = ZoomOutOptions { k_final: kf, step: 1, grow: false };
    let r = zoomout_subsampled(phi, psi, c_full.as_ref(), &sx, &sy, &opts, &never).unwrap();
    let run = SampledZoomOut::new(phi, psi, c_full.as_ref(), &sx, &sy, &opts).unwrap();
    assert_eq!(r.iterations, 0);
    assert_eq!(run.current_sample_map(&never).unwrap(), r.sample_map);
    // A cancelled pause says so.
    let mut run = SampledZoomOut::new(phi, psi, c0.as_ref(), &sx, &sy, &opts).unwrap();
    assert_eq!(run.run_to(20, &|| true), Err(RefineError::Cancelled));
}

/// Rows `idx` of the first `k` columns of `m`.
fn gather(m: MatRef<'_, f64>, idx: &[u32], k: usize) -> Mat<f64> {
    Mat::from_fn(idx.len(), k, |i, j| m[(idx[i] as usize, j)])
}

#[test]
fn refinements_honour_cancel_and_check_sizes() {
    let mut rng = SplitMix64::new(2);
    let phi = random_mat(&mut rng, 300, 20);
    let psi = random_mat(&mut rng, 280, 20);
    let mass = vec![1.0 / 280.0; 280];
    let c0 = Mat::<f64>::identity(5, 5);
    let yes = || true;
    let opts = ZoomOutOptions { k_final: 10, step: 2, grow: false };
    assert_eq!(
        zoomout(phi.as_ref(), psi.as_ref(), &mass, c0.as_ref(), &opts, &yes).unwrap_err(),
        RefineError::Cancelled
    );
    assert_eq!(
        icp(phi.as_ref(), psi.as_ref(), &mass, c0.as_ref(), &IcpOptions::default(), &yes)
            .unwrap_err(),
        RefineError::Cancelled
    );
    let big = ZoomOutOptions { k_final: 30, ..Default::default() };
    assert!(matches!(
        zoomout(phi.as_ref(), psi.as_ref(), &mass, c0.as_ref(), &big, &|| false),
        Err(RefineError::BasisTooSmall { have: 20, need: 30, .. })
    ));
    let few: Vec<u32> = (0..5).collect();
    assert!(matches!(
        zoomout_subsampled(phi.as_ref(), psi.as_ref(), c0.as_ref(), &few, &few, &opts, &|| false),
        Err(RefineError::BadSubsample { .. })
    ));
    // step 2 from 5 to 10: 7, 9, 10.
    let z = zoomout(phi.as_ref(), psi.as_ref(), &mass, c0.as_ref(), &opts, &|| false).unwrap();
    assert_eq!(z.iterations, 3);
    assert_eq!((z.c1.nrows(), z.c1.ncols()), (10, 10));
    // samples are distinct
    let pts: Vec<[f64; 3]> = (0..50).map(|i| [(i % 5) as f64, 0.0, 0.0]).collect();
    let mut s = euclidean_farthest_points(&pts, 50, 0);
    s.sort();
    s.dedup();
    assert_eq!(s.len(), 50);
    let mut r = random_sample(100, 40, 9);
    r.sort();
    r.dedup();
    assert_eq!(r.len(), 40);
}

#[test]
fn two_thread_search_equals_one_thread_and_stops_on_cancel() {
    use cfm::pointmap::{nearest_rows_hinted, nearest_rows_two_threads};
    let mut rng = SplitMix64::new(99);
    for &(m, n, d) in &[(100, 300, 8), (1001, 1500, 40), (2048, 700, 64)] {
        let q = random_mat(&mut rng, m, d);
        let r = random_mat(&mut rng, n, d);
        let want = nearest_rows(q.as_ref(), r.as_ref(), None).unwrap();
        assert_eq!(
            nearest_rows_two_threads(q.as_ref(), r.as_ref(), None, &|| false).unwrap(),
            want
        );
        let hint: Vec<u32> = (0..m).map(|i| (i % n) as u32).collect();
        assert_eq!(nearest_rows_hinted(q.as_ref(), r.as_ref(), &hint, None).unwrap(), want);
        let got = nearest_rows_two_threads(q.as_ref(), r.as_ref(), Some(&hint), &|| false).unwrap();
        assert_eq!(got, want, "m={m} n={n} d={d}");
        // A raised cancel flag stops both halves.
        assert!(nearest_rows_two_threads(q.as_ref(), r.as_ref(), Some(&hint), &|| true).is_none());
    }
}
