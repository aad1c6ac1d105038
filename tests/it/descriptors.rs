//! Descriptor fields and projections (docs/MATH.md §3): shapes, normalisation, projection,
//! scale and permutation invariance, blobs, validation errors, farthest point sampling.

use cfm::descriptors::{
    self, DescriptorError, HksOptions, WksOptions, drop_zero_columns, farthest_point_sampling,
    gaussian_blobs, geodesic_blobs, hks, hks_times, landmark_hks, landmark_wks, normalize_columns,
    project, validate_field, validate_landmarks, wks, wks_grid,
};
use cfm::geodesic::{HeatGeodesics, HeatOptions, dijkstra_edge_graph};
use cfm::mesh::synthetic::{self, RawMesh};
use cfm::mesh::{MeshOptions, TriMesh};
use cfm::spectral::laplacian::{Laplacian, LaplacianOptions};
use cfm::spectral::{EigenOptions, SolverKind, SpectralBasis, UnitAreaBasis, eigenbasis};
use faer::Mat;

fn bumpy_sphere() -> RawMesh {
    let (mut v, f) = synthetic::icosphere(3); // 642 vertices
    let mut rng = cfm::util::rng::SplitMix64::new(3);
    for p in &mut v {
        let r = 1.0 + 0.08 * rng.next_signed();
        *p = p.map(|x| x * r);
    }
    (v, f)
}

fn mesh(raw: &RawMesh) -> TriMesh {
    TriMesh::try_new(raw.0.clone(), raw.1.clone(), &MeshOptions::default()).unwrap()
}

fn basis(raw: &RawMesh, k: usize) -> SpectralBasis {
    let lap = Laplacian::new(&mesh(raw), &LaplacianOptions::default()).unwrap();
    eigenbasis(&lap, &EigenOptions { k, solver: SolverKind::Dense, ..Default::default() }, None)
        .unwrap()
}

fn max_abs(m: &Mat<f64>) -> f64 {
    m.col_iter()
        .flat_map(|c| c.iter().copied().collect::<Vec<_>>())
        .fold(0.0, |a, x| a.max(x.abs()))
}

fn max_rel_diff(a: &Mat<f64>, b: &Mat<f64>) -> f64 {
    assert_eq!((a.nrows(), a.ncols()), (b.nrows(), b.ncols()));
    let scale = max_abs(a).max(1e-300);
    let mut w = 0.0f64;
    for c in 0..a.ncols() {
        for r in 0..a.nrows() {
            w = w.max((a[(r, c)] - b[(r, c)]).abs());
        }
    }
    w / scale
}

#[test]
fn shapes_and_grids() {
    let b = basis(&bumpy_sphere(), 30);
    let n = b.eigenvectors.nrows();
    let h = hks(&b, &HksOptions::default()).unwrap();
    assert_eq!((h.nrows(), h.ncols()), (n, 100));
    let w = wks(&b, &WksOptions::default()).unwrap();
    assert_eq!((w.nrows(), w.ncols()), (n, 100));
    // Every 7th column computed alone: the same columns of the same grid.
    let w7 = descriptors::wks_every(&b, &WksOptions::default(), 7).unwrap();
    assert_eq!((w7.nrows(), w7.ncols()), (n, 15));
    let picked = Mat::<f64>::from_fn(n, 15, |i, j| w[(i, 7 * j)]);
    assert!(max_rel_diff(&picked, &w7) < 1e-14);
    let h3 = descriptors::hks_every(&b, &HksOptions::default(), 3).unwrap();
    assert_eq!((h3.nrows(), h3.ncols()), (n, 34));
    let picked = Mat::<f64>::from_fn(n, 34, |i, j| h[(i, 3 * j)]);
    assert!(max_rel_diff(&picked, &h3) < 1e-14);
    let lms = [0, 10, 100];
    let lh = landmark_hks(&b, &lms, &HksOptions::landmarks()).unwrap();
    assert_eq!((lh.nrows(), lh.ncols()), (n, 3 * descriptors::LANDMARK_NUM_SCALES));
    let lw = landmark_wks(&b, &lms, &WksOptions::landmarks()).unwrap();
    assert_eq!((lw.nrows(), lw.ncols()), (n, 30));
    let h10 = hks(&b, &HksOptions { k: Some(10), num_t: 7, ..Default::default() }).unwrap();
    assert_eq!(h10.ncols(), 7);

    // Grids on the unit-area spectrum.
    let u = UnitAreaBasis::new(&b);
    let c = 4.0 * std::f64::consts::LN_10;
    let t = hks_times(&b, &HksOptions::default()).unwrap();
    assert_eq!(t.len(), 100);
    assert!((t[0] - c / u.eigenvalues[29]).abs() <= 1e-12 * t[0]);
    assert!((t[99] - c / u.eigenvalues[1]).abs() <= 1e-12 * t[99]);
    let g = wks_grid(&b, &WksOptions::default()).unwrap();
    let (lo, hi) = (u.eigenvalues[1].ln(), u.eigenvalues[29].ln());
    let sigma = 7.0 * (hi - lo) / 100.0;
    assert!((g.sigma - sigma).abs() < 1e-12);
    assert!((g.energies[0] - (lo + 2.0 * sigma)).abs() < 1e-12);
    assert!((g.energies[99] - (hi - 2.0 * sigma)).abs() < 1e-12);

    // HKS/WKS against the formulas, naively, at a few vertices.
    for x in [0, 5, 333] {
        for s in [0, 50, 99] {
            let (mut num, mut den) = (0.0, 0.0);
            for i in 0..30 {
                let e = (-t[s] * u.eigenvalues[i]).exp();
                num += e * u.eigenvectors[(x, i)].powi(2);
                den += e;
            }
            assert!((h[(x, s)] - num / den).abs() <= 1e-12 * (num / den));
            let (mut num, mut den) = (0.0, 0.0);
            for i in 1..30 {
                let e = (-(g.energies[s] - u.eigenvalues[i].ln()).powi(2)
                    / (2.0 * g.sigma * g.sigma))
                    .exp();
                num += e * u.eigenvectors[(x, i)].powi(2);
                den += e;
            }
            assert!((w[(x, s)] - num / den).abs() <= 1e-12 * (num / den));
        }
        // Landmark HKS column for landmark 1 at time index 3.
        let tl = hks_times(&b, &HksOptions::landmarks()).unwrap();
        let (mut num, mut den) = (0.0, 0.0);
        for i in 0..30 {
            let e = (-tl[3] * u.eigenvalues[i]).exp();
            num += e * u.eigenvectors[(lms[1], i)] * u.eigenvectors[(x, i)];
            den += e;
        }
        let got = lh[(x, descriptors::LANDMARK_NUM_SCALES + 3)];
        assert!((got - num / den).abs() <= 1e-12 * (num / den).abs().max(1.0));
    }
}

#[test]
fn unit_area_helper() {
    let b = basis(&bumpy_sphere(), 12);
    // A synthetic 10× scaled basis: λ/100, Φ/10, D·100.
    let mut s = b.clone();
    s.eigenvalues.iter_mut().for_each(|l| *l /= 100.0);
    s.eigenvectors = Mat::from_fn(b.eigenvectors.nrows(), 12, |i, j| b.eigenvectors[(i, j)] / 10.0);
    s.mass.iter_mut().for_each(|m| *m *= 100.0);
    let (u, us) = (UnitAreaBasis::new(&b), UnitAreaBasis::new(&s));
    assert!((us.area - 100.0 * u.area).abs() <= 1e-12 * us.area);
    assert!((u.mass.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    for i in 0..12 {
        assert!((u.eigenvalues[i] - us.eigenvalues[i]).abs() <= 1e-12 * u.eigenvalues[i].max(1.0));
    }
    assert!(max_rel_diff(&u.eigenvectors, &us.eigenvectors) < 1e-13);
    // Unit-area eigenvectors are orthonormal in the unit-area mass.
    for i in 0..12 {
        for j in 0..12 {
            let d: f64 = (0..u.n())
                .map(|x| u.mass[x] * u.eigenvectors[(x, i)] * u.eigenvectors[(x, j)])
                .sum();
            assert!((d - if i == j { 1.0 } else { 0.0 }).abs() < 1e-10);
        }
    }
}

#[test]
fn scale_invariance_of_spectral_descriptors() {
    let raw = bumpy_sphere();
    let scaled = synthetic::transform(&raw, [0.3, 1.0, -0.2], 1.1, 1000.0, [4.0, 5.0, 6.0]);
    let (b, bs) = (basis(&raw, 30), basis(&scaled, 30));
    let lms = [3, 77, 400];
    let pairs = [
        (hks(&b, &HksOptions::default()).unwrap(), hks(&bs, &HksOptions::default()).unwrap()),
        (wks(&b, &WksOptions::default()).unwrap(), wks(&bs, &WksOptions::default()).unwrap()),
        (
            landmark_hks(&b, &lms, &HksOptions::landmarks()).unwrap(),
            landmark_hks(&bs, &lms, &HksOptions::landmarks()).unwrap(),
        ),
        (
            landmark_wks(&b, &lms, &WksOptions::landmarks()).unwrap(),
            landmark_wks(&bs, &lms, &WksOptions::landmarks()).unwrap(),
        ),
    ];
    for (i, (x, y)) in pairs.iter().enumerate() {
        let d = max_rel_diff(x, y);
        assert!(d < 1e-10, "descriptor {i}: relative difference {d:e}");
    }
}

#[test]
fn permutation_invariance() {
    let raw = bumpy_sphere();
    let (praw, perm) = synthetic::permute(&raw, 5);
    let (b, bp) = (basis(&raw, 30), basis(&praw, 30));
    let lms = [3, 77];
    let plms: Vec<usize> = lms.iter().map(|&l| perm[l] as usize).collect();
    let pairs = [
        (hks(&b, &HksOptions::default()).unwrap(), hks(&bp, &HksOptions::default()).unwrap()),
        (wks(&b, &WksOptions::default()).unwrap(), wks(&bp, &WksOptions::default()).unwrap()),
        (
            landmark_hks(&b, &lms, &HksOptions::landmarks()).unwrap(),
            landmark_hks(&bp, &plms, &HksOptions::landmarks()).unwrap(),
        ),
        (
            landmark_wks(&b, &lms, &WksOptions::landmarks()).unwrap(),
            landmark_wks(&bp, &plms, &WksOptions::landmarks()).unwrap(),
        ),
    ];
    for (i, (x, y)) in pairs.iter().enumerate() {
        let back = Mat::from_fn(x.nrows(), x.ncols(), |r, c| y[(perm[r] as usize, c)]);
        let d = max_rel_diff(x, &back);
        assert!(d < 1e-10, "descriptor {i}: relative difference {d:e}");
    }
}

#[test]
fn normalisation_drop_and_projection() {
    let raw = bumpy_sphere();
    let b = basis(&raw, 20);
    let n = b.eigenvectors.nrows();
    let mut f = wks(&b, &WksOptions { num_e: 8, ..Default::default() }).unwrap();
    // Add a zero column to F and a tiny one to G.
    let mut f2 = Mat::<f64>::zeros(n, 10);
    f2.as_mut().subcols_mut(0, 8).copy_from(&f);
    let mut g2 = f2.clone();
    for r in 0..n {
        g2[(r, 8)] = 1e-20;
        g2[(r, 9)] = 1.0;
    }
    let kc = drop_zero_columns(f2.as_ref(), &b.mass, g2.as_ref(), &b.mass).unwrap();
    assert_eq!(kc.kept, (0..8).collect::<Vec<_>>());
    assert_eq!((kc.f.ncols(), kc.g.ncols()), (8, 8));
    assert!(max_rel_diff(&kc.f, &f) == 0.0);
    assert!(matches!(
        drop_zero_columns(f2.as_ref(), &b.mass, f.as_ref(), &b.mass),
        Err(DescriptorError::ColumnMismatch { x: 10, y: 8 })
    ));

    let before = normalize_columns(f.as_mut(), &b.mass).unwrap();
    assert!(before.iter().all(|&x| x > 0.0));
    let after = descriptors::column_norms(f.as_ref(), &b.mass).unwrap();
    for a in after {
        assert!((a - 1.0).abs() < 1e-12, "norm {a}");
    }
    // Zero columns stay zero (no NaN).
    let mut z = Mat::<f64>::zeros(n, 2);
    normalize_columns(z.as_mut(), &b.mass).unwrap();
    assert!(z.col_iter().all(|c| c.iter().all(|&x| x == 0.0)));

    let a = project(b.eigenvectors.as_ref(), &b.mass, f.as_ref()).unwrap();
    assert_eq!((a.nrows(), a.ncols()), (20, 8));
    for i in 0..20 {
        for p in 0..8 {
            let naive: f64 = (0..n).map(|x| b.eigenvectors[(x, i)] * b.mass[x] * f[(x, p)]).sum();
            assert!((a[(i, p)] - naive).abs() < 1e-12);
        }
    }
    // Projecting an eigenvector gives a unit vector.
    let e3 = b.eigenvectors.as_ref().subcols(3, 1).to_owned();
    let a3 = project(b.eigenvectors.as_ref(), &b.mass, e3.as_ref()).unwrap();
    for i in 0..20 {
        assert!((a3[(i, 0)] - if i == 3 { 1.0 } else { 0.0 }).abs() < 1e-10);
    }
    assert!(matches!(
        project(b.eigenvectors.as_ref(), &b.mass[1..], f.as_ref()),
        Err(DescriptorError::WrongRows { .. })
    ));
}

/// The one coefficient recipe: unit-area normalisation, zero columns dropped on both shapes,
/// projection; the same coefficients for a mesh and a scaled, rotated, translated copy.
#[test]
fn coefficient_recipe() {
    let raw = bumpy_sphere();
    let scaled = synthetic::transform(&raw, [0.3, 1.0, -0.2], 1.1, 1000.0, [4.0, 5.0, 6.0]);
    let (b, bs) = (basis(&raw, 30), basis(&scaled, 30));
    let (u, us) = (UnitAreaBasis::new(&b), UnitAreaBasis::new(&bs));
    let n = u.n();
    let wo = WksOptions { num_e: 8, ..Default::default() };
    // Eight WKS columns, a zero column and a constant one.
    let field = |w: Mat<f64>| {
        Mat::from_fn(n, 10, |r, c| match c {
            0..8 => w[(r, c)],
            8 => 0.0,
            _ => 2.5,
        })
    };
    let (f, g) = (field(wks(&b, &wo).unwrap()), field(wks(&bs, &wo).unwrap()));
    let c = descriptors::coefficients(&u, &us, f.clone(), g.clone(), 12).unwrap();
    assert_eq!(c.kept, vec![0, 1, 2, 3, 4, 5, 6, 7, 9]);
    assert_eq!(c.q(), 9);
    assert_eq!((c.a.nrows(), c.a.ncols(), c.b.nrows(), c.b.ncols()), (12, 9, 12, 9));
    assert_eq!((c.f.nrows(), c.f.ncols(), c.g.nrows(), c.g.ncols()), (n, 9, n, 9));
    // Unit D-norms in the unit-area mass, and A is the projection of the kept fields.
    for x in descriptors::column_norms(c.f.as_ref(), &u.mass).unwrap() {
        assert!((x - 1.0).abs() < 1e-12, "norm {x}");
    }
    let a = project(u.phi(12), &u.mass, c.f.as_ref()).unwrap();
    assert_eq!(max_rel_diff(&a, &c.a), 0.0);
    // The constant column has coefficients (1, 0, …, 0).
    assert!((c.a[(0, 8)] - 1.0).abs() < 1e-12);
    assert!((1..12).all(|i| c.a[(i, 8)].abs() < 1e-9));
    // Scale invariance: the scaled copy gives the same coefficients.
    let d = max_rel_diff(&c.a, &c.b);
    assert!(d < 1e-9, "A and B differ by {d:e}");

    // Errors.
    let k_err = |k| descriptors::coefficients(&u, &us, f.clone(), g.clone(), k).unwrap_err();
    assert!(matches!(k_err(0), DescriptorError::InvalidParameter { name: "k", .. }));
    assert!(matches!(k_err(31), DescriptorError::InvalidParameter { name: "k", .. }));
    let zeros = Mat::<f64>::zeros(n, 3);
    let e = descriptors::coefficients(&u, &us, zeros.clone(), zeros, 5).unwrap_err();
    assert_eq!(e, DescriptorError::Empty);
    let e = descriptors::coefficients(&u, &us, f.clone(), Mat::zeros(n, 4), 5).unwrap_err();
    assert_eq!(e, DescriptorError::ColumnMismatch { x: 10, y: 4 });
    let e = descriptors::coefficients(&u, &us, f, Mat::zeros(n - 1, 10), 5).unwrap_err();
    assert_eq!(e, DescriptorError::WrongRows { expected: n, got: n - 1 });
}

#[test]
fn blobs() {
    let m = mesh(&bumpy_sphere());
    let geo = HeatGeodesics::from_mesh(&m, &HeatOptions::default()).unwrap();
    let lms = [0, 50, 600];
    let bl = geodesic_blobs(&geo, &lms, descriptors::DEFAULT_BLOB_SIGMA).unwrap();
    assert_eq!((bl.nrows(), bl.ncols()), (m.n_vertices(), 3));
    for (l, &v) in lms.iter().enumerate() {
        assert_eq!(bl[(v, l)], 1.0);
        for x in 0..m.n_vertices() {
            assert!(bl[(x, l)] >= 0.0 && bl[(x, l)] <= 1.0);
        }
    }
    // Same blob on a 1000× scaled copy (distances are taken in unit-area units).
    let raw = bumpy_sphere();
    let ms = mesh(&synthetic::transform(&raw, [1.0, 0.0, 0.0], 0.0, 1000.0, [0.0; 3]));
    let geos = HeatGeodesics::from_mesh(&ms, &HeatOptions::default()).unwrap();
    let bls = geodesic_blobs(&geos, &lms, descriptors::DEFAULT_BLOB_SIGMA).unwrap();
    assert!(max_rel_diff(&bl, &bls) < 1e-8);

    let d = Mat::from_fn(3, 2, |r, c| [0.0, 0.1, f64::INFINITY][r] * (c + 1) as f64);
    let g = gaussian_blobs(d.as_ref(), 0.1).unwrap();
    assert_eq!(g[(0, 0)], 1.0);
    assert!((g[(1, 0)] - (-0.5f64).exp()).abs() < 1e-15);
    assert!((g[(1, 1)] - (-2.0f64).exp()).abs() < 1e-15);
    assert_eq!(g[(2, 1)], 0.0);
    let mut bad = d.clone();
    bad[(1, 1)] = f64::NAN;
    assert_eq!(
        gaussian_blobs(bad.as_ref(), 0.1),
        Err(DescriptorError::NonFinite { row: 1, col: 1 })
    );
    assert!(matches!(
        gaussian_blobs(d.as_ref(), 0.0),
        Err(DescriptorError::InvalidParameter { name: "sigma_b", .. })
    ));
}

#[test]
fn validation_errors() {
    let f = Mat::<f64>::zeros(10, 3);
    assert_eq!(validate_field(f.as_ref(), 10), Ok(()));
    assert_eq!(
        validate_field(f.as_ref(), 11),
        Err(DescriptorError::WrongRows { expected: 11, got: 10 })
    );
    assert_eq!(validate_field(Mat::<f64>::zeros(10, 0).as_ref(), 10), Err(DescriptorError::Empty));
    let mut g = f.clone();
    g[(7, 2)] = f64::INFINITY;
    g[(4, 1)] = f64::NAN;
    assert_eq!(validate_field(g.as_ref(), 10), Err(DescriptorError::NonFinite { row: 4, col: 1 }));
    assert_eq!(
        validate_landmarks(&[1, 2, 10], 10),
        Err(DescriptorError::LandmarkOutOfRange { index: 2, landmark: 10, n_vertices: 10 })
    );
    assert_eq!(validate_landmarks(&[], 10), Err(DescriptorError::Empty));

    let b = basis(&bumpy_sphere(), 10);
    let n = b.eigenvectors.nrows();
    assert!(matches!(
        landmark_hks(&b, &[n], &HksOptions::landmarks()),
        Err(DescriptorError::LandmarkOutOfRange { index: 0, .. })
    ));
    assert!(matches!(
        landmark_wks(&b, &[0, n + 5], &WksOptions::landmarks()),
        Err(DescriptorError::LandmarkOutOfRange { index: 1, .. })
    ));
    assert!(matches!(
        hks(&b, &HksOptions { k: Some(11), ..Default::default() }),
        Err(DescriptorError::InvalidParameter { name: "k", .. })
    ));
    // Only the null eigenvalue: no time range.
    assert!(matches!(
        hks(&b, &HksOptions { k: Some(1), ..Default::default() }),
        Err(DescriptorError::TooFewEigenvalues { .. })
    ));
    assert_eq!(
        wks(&b, &WksOptions { num_e: 0, ..Default::default() }),
        Err(DescriptorError::Empty)
    );
}

#[test]
fn farthest_point_sampling_spreads() {
    let raw = synthetic::icosphere(3);
    let m = mesh(&raw);
    let geo = HeatGeodesics::from_mesh(&m, &HeatOptions::default()).unwrap();
    let s = farthest_point_sampling(&geo, 12, 0).unwrap();
    assert_eq!(s.len(), 12);
    assert_eq!(s[0], 0);
    let mut u = s.clone();
    u.sort_unstable();
    u.dedup();
    assert_eq!(u.len(), 12, "samples must be distinct");
    // The second sample is (nearly) antipodal to the first.
    let (p, q) = (m.vertices()[s[0]], m.vertices()[s[1]]);
    assert!(p[0] * q[0] + p[1] * q[1] + p[2] * q[2] < -0.98);
    // With Dijkstra: the covering radius shrinks monotonically.
    let sd = cfm::geometry::sampling::farthest_points(m.n_vertices(), 20, 5, |v| {
        dijkstra_edge_graph(&m, v)
    })
    .unwrap();
    assert_eq!(sd[0], 5);
    assert!(matches!(
        farthest_point_sampling(&geo, m.n_vertices() + 1, 0),
        Err(DescriptorError::TooManySamples { .. })
    ));
    // Two components: the second sample lands in the other one.
    let two = mesh(&synthetic::union(
        &raw,
        &synthetic::transform(&raw, [0.0, 0.0, 1.0], 0.0, 1.0, [4.0, 0.0, 0.0]),
    ));
    let g2 = HeatGeodesics::from_mesh(&two, &HeatOptions::default()).unwrap();
    let s2 = farthest_point_sampling(&g2, 2, 0).unwrap();
    assert!(s2[1] >= raw.0.len());
}

/// A spectrum with one distinct value above zero (the first eigenspace of a sphere) gives the
/// documented one-unit band: finite descriptors, the HKS times `4 ln10 / λ_1 · e^{∓1/2}`.
#[test]
fn one_distinct_eigenvalue_gives_a_band_around_it() {
    let b = basis(&synthetic::icosphere(3), 4);
    let u = UnitAreaBasis::new(&b);
    let l1 = u.eigenvalues[1];
    assert!((u.eigenvalues[3] / l1 - 1.0).abs() < 1e-6, "{:?}", u.eigenvalues);
    let t = hks_times(&b, &HksOptions::default()).unwrap();
    let c = 4.0 * std::f64::consts::LN_10;
    assert!((t[0] - c / l1 * (-0.5f64).exp()).abs() <= 1e-12 * t[0]);
    assert!((t[t.len() - 1] - c / l1 * 0.5f64.exp()).abs() <= 1e-12 * t[0]);
    let g = wks_grid(&b, &WksOptions::default()).unwrap();
    assert!(g.sigma > 0.0 && g.energies.iter().all(|e| e.is_finite()));
    for d in [hks(&b, &HksOptions::default()).unwrap(), wks(&b, &WksOptions::default()).unwrap()] {
        assert!(d.col_iter().all(|c| c.iter().all(|x| x.is_finite())));
    }
}

/// The functional-map operators of §4.3 against their definitions, entry by entry: the
/// multiplication operator `Σ_v D_v f_v φ_a(v) φ_b(v)` and the orientation operator
/// `Σ_t (A_t/3) Σ_{v∈t} φ_a(v) ⟨n_t × ∇f, ∇φ_b⟩_t`, with face gradients from the 2×2 metric of
/// two edges (not the hat-function formula of the library). 2562 vertices, so the products
/// run over several vertex blocks, and 70 fields, so that the orientation operators come in
/// more than one batch; the fields are passed as a strided view too.
#[test]
fn functional_map_operators_match_their_definitions() {
    let (mut v, f) = synthetic::icosphere(4);
    let mut rng = cfm::util::rng::SplitMix64::new(11);
    for p in &mut v {
        let r = 1.0 + 0.05 * rng.next_signed();
        *p = p.map(|x| x * r);
    }
    let m = mesh(&(v, f));
    let lap = Laplacian::new(&m, &LaplacianOptions::default()).unwrap();
    let b = eigenbasis(&lap, &EigenOptions { k: 12, ..Default::default() }, None).unwrap();
    let (n, k, q) = (m.n_vertices(), 12, 70);
    let phi = b.eigenvectors.as_ref();
    let coef: Vec<[f64; 4]> = (0..q).map(|_| [0.0; 4].map(|_| 3.0 * rng.next_signed())).collect();
    let fields_t = Mat::<f64>::from_fn(q, n, |p, i| {
        let (x, c) = (m.vertices()[i], coef[p]);
        (c[0] * x[0] + c[1] * x[1] + c[2] * x[2] + c[3]).sin()
    });
    let fields = fields_t.transpose().to_owned();
    let faces = m.outward_orientation().faces;

    let mult = descriptors::multiplication_operators(phi, &b.mass, fields.as_ref()).unwrap();
    let mult_strided =
        descriptors::multiplication_operators(phi, &b.mass, fields_t.transpose()).unwrap();
    let orient =
        descriptors::orientation_operators(m.vertices(), &faces, phi, fields.as_ref(), 1.0)
            .unwrap();
    let orient_strided =
        descriptors::orientation_operators(m.vertices(), &faces, phi, fields_t.transpose(), -1.0)
            .unwrap();
    assert_eq!((mult.len(), orient.len()), (q, q));

    let grad = |t: &[u32; 3], g: &dyn Fn(usize) -> f64| -> [f64; 3] {
        let p: Vec<[f64; 3]> = t.iter().map(|&i| m.vertices()[i as usize]).collect();
        let e1: Vec<f64> = (0..3).map(|c| p[1][c] - p[0][c]).collect();
        let e2: Vec<f64> = (0..3).map(|c| p[2][c] - p[0][c]).collect();
        let d = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        let (g11, g12, g22) = (d(&e1, &e1), d(&e1, &e2), d(&e2, &e2));
        let det = g11 * g22 - g12 * g12;
        let (d1, d2) = (g(t[1] as usize) - g(t[0] as usize), g(t[2] as usize) - g(t[0] as usize));
        let (a1, a2) = ((g22 * d1 - g12 * d2) / det, (g11 * d2 - g12 * d1) / det);
        [0, 1, 2].map(|c| a1 * e1[c] + a2 * e2[c])
    };
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    };
    for p in [0, 1, 37, 69] {
        let mut want_m = Mat::<f64>::zeros(k, k);
        let mut want_o = Mat::<f64>::zeros(k, k);
        for a in 0..k {
            for c in 0..k {
                want_m[(a, c)] =
                    (0..n).map(|i| b.mass[i] * fields[(i, p)] * phi[(i, a)] * phi[(i, c)]).sum();
            }
        }
        for t in &faces {
            let p3: Vec<[f64; 3]> = t.iter().map(|&i| m.vertices()[i as usize]).collect();
            let nn = cross(
                [0, 1, 2].map(|c| p3[1][c] - p3[0][c]),
                [0, 1, 2].map(|c| p3[2][c] - p3[0][c]),
            );
            let len = (nn[0] * nn[0] + nn[1] * nn[1] + nn[2] * nn[2]).sqrt();
            let (normal, area) = (nn.map(|x| x / len), 0.5 * len);
            let x = cross(normal, grad(t, &|i| fields[(i, p)]));
            for c in 0..k {
                let gc = grad(t, &|i| phi[(i, c)]);
                let inner = x[0] * gc[0] + x[1] * gc[1] + x[2] * gc[2];
                for a in 0..k {
                    let avg: f64 = t.iter().map(|&i| phi[(i as usize, a)]).sum();
                    want_o[(a, c)] += area / 3.0 * avg * inner;
                }
            }
        }
        assert!(max_rel_diff(&want_m, &mult[p]) < 1e-12, "multiplication operator {p}");
        assert!(max_rel_diff(&want_o, &orient[p]) < 1e-10, "orientation operator {p}");
        assert!(max_rel_diff(&mult[p], &mult_strided[p]) < 1e-14);
        assert!(max_rel_diff(&orient[p], &-&orient_strided[p]) < 1e-14, "sign");
        for a in 0..k {
            for c in 0..k {
                assert_eq!(mult[p][(a, c)], mult[p][(c, a)], "exactly symmetric");
            }
        }
    }
    // Identities: the constant field multiplies by one; it has no gradient to rotate.
    let ones = Mat::<f64>::from_fn(n, 1, |_, _| 1.0);
    let id = descriptors::multiplication_operators(phi, &b.mass, ones.as_ref()).unwrap();
    assert!(max_rel_diff(&Mat::identity(k, k), &id[0]) < 1e-10);
    let zero =
        descriptors::orientation_operators(m.vertices(), &faces, phi, ones.as_ref(), 1.0).unwrap();
    assert!(max_abs(&zero[0]) < 1e-12);
}
