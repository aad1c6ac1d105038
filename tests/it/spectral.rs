//! Eigenbasis tests against identities and closed forms (docs/MATH.md §2). Always run; no data.

use cfm::mesh::synthetic::{self, RawMesh};
use cfm::mesh::{MeshOptions, TriMesh};
use cfm::spectral::laplacian::{Laplacian, LaplacianOptions};
use cfm::spectral::{EigenOptions, SolverKind, SpectralBasis, SpectralError, eigenbasis};

fn basis(raw: &RawMesh, k: usize, solver: SolverKind) -> (TriMesh, Laplacian, SpectralBasis) {
    let m = TriMesh::try_new(raw.0.clone(), raw.1.clone(), &MeshOptions::default()).unwrap();
    let lap = Laplacian::new(&m, &LaplacianOptions::default()).unwrap();
    let b = eigenbasis(&lap, &EigenOptions { k, solver, ..Default::default() }, None).unwrap();
    (m, lap, b)
}

/// Checks the output contract: ascending, D-orthonormal, residuals, null vectors.
fn check_contract(lap: &Laplacian, b: &SpectralBasis) {
    let k = b.k();
    assert!(b.eigenvalues.windows(2).all(|w| w[0] <= w[1]), "not ascending");
    assert!(
        b.report.orthonormality_error <= 1e-10,
        "orthonormality {}",
        b.report.orthonormality_error
    );
    assert!(b.report.max_relative_residual <= 1e-9, "residual {}", b.report.max_relative_residual);
    // independent residual check of every pair
    let n = lap.n();
    let lam_ref = b.eigenvalues.get(b.n_components).copied().unwrap_or(1.0);
    for j in 0..k {
        let x: Vec<f64> = (0..n).map(|v| b.eigenvectors[(v, j)]).collect();
        let mut sx = vec![0.0; n];
        lap.apply_stiffness(&x, &mut sx);
        let r: f64 = (0..n)
            .map(|v| (sx[v] - b.eigenvalues[j] * lap.mass[v] * x[v]).powi(2) / lap.mass[v])
            .sum::<f64>()
            .sqrt();
        assert!(r / b.eigenvalues[j].max(lam_ref) <= 1e-9, "pair {j}: residual {r}");
    }
    // exact null vectors
    for j in 0..b.n_components.min(k) {
        assert_eq!(b.eigenvalues[j], 0.0);
        assert!((0..n).all(|v| b.eigenvectors[(v, j)] >= 0.0));
    }
}

#[test]
fn sphere_multiplicities_and_values() {
    // Unit sphere: λ = l(l+1) with multiplicity 2l+1 (discretisation error O(h²)).
    for solver in [SolverKind::Dense, SolverKind::Lanczos] {
        let raw = synthetic::icosphere(4); // 2562 vertices
        let (_m, lap, b) = basis(&raw, 49, solver);
        check_contract(&lap, &b);
        let mut i = 0;
        for l in 0..7usize {
            let exact = (l * (l + 1)) as f64;
            for _ in 0..2 * l + 1 {
                let got = b.eigenvalues[i];
                assert!(
                    (got - exact).abs() <= 0.025 * exact.max(1.0),
                    "{solver:?}: λ_{i} = {got}, want {exact}"
                );
                i += 1;
            }
        }
        assert_eq!(i, 49);
    }
}

#[test]
fn lanczos_agrees_with_dense_including_clusters() {
    // The icosphere keeps exact multiplicities of up to 5 (icosahedral symmetry), and the
    // torus has exact pairs: a missed copy would shift every later eigenvalue.
    for raw in [synthetic::icosphere(3), synthetic::torus(2.0, 0.6, 48, 20)] {
        let k = 120;
        let (_, lap, d) = basis(&raw, k, SolverKind::Dense);
        let (_, _, l) = basis(&raw, k, SolverKind::Lanczos);
        check_contract(&lap, &l);
        check_contract(&lap, &d);
        for i in 1..k {
            let rel = (l.eigenvalues[i] - d.eigenvalues[i]).abs() / d.eigenvalues[i];
            assert!(rel <= 1e-9, "λ_{i}: lanczos {} dense {}", l.eigenvalues[i], d.eigenvalues[i]);
        }
    }
}

#[test]
fn rectangle_neumann_eigenvalues() {
    let (a, bb) = (2.0, 1.0);
    let raw = synthetic::rectangle(a, bb, 80, 40);
    let (_, lap, b) = basis(&raw, 12, SolverKind::Auto);
    check_contract(&lap, &b);
    let pi2 = std::f64::consts::PI.powi(2);
    let mut exact: Vec<f64> = (0..6)
        .flat_map(|m| {
            (0..6).map(move |n| pi2 * ((m * m) as f64 / (a * a) + (n * n) as f64 / (bb * bb)))
        })
        .collect();
    exact.sort_by(f64::total_cmp);
    for i in 1..12 {
        let rel = (b.eigenvalues[i] - exact[i]).abs() / exact[i];
        assert!(rel < 5e-3, "λ_{i} = {} vs {}", b.eigenvalues[i], exact[i]);
    }
}

#[test]
fn two_components_give_two_zero_eigenvalues_and_merged_spectra() {
    let s1 = synthetic::icosphere(3);
    let s2 = synthetic::transform(
        &synthetic::torus(1.5, 0.5, 30, 12),
        [1.0, 1.0, 0.0],
        0.4,
        0.8,
        [5.0, 0.0, 0.0],
    );
    let both = synthetic::union(&s1, &s2);
    let k = 60;
    for solver in [SolverKind::Dense, SolverKind::Lanczos] {
        let (_, lap, b) = basis(&both, k, solver);
        check_contract(&lap, &b);
        assert_eq!(b.n_components, 2);
        assert_eq!(&b.eigenvalues[..2], &[0.0, 0.0]);
        assert!(b.eigenvalues[2] > 0.1);
        // the null vectors are the two component indicators
        let n1 = s1.0.len();
        assert!((0..n1).all(|v| b.eigenvectors[(v, 0)] > 0.0 && b.eigenvectors[(v, 1)] == 0.0));
        let (_, _, b1) = basis(&s1, k, SolverKind::Dense);
        let (_, _, b2) = basis(&s2, k, SolverKind::Dense);
        let mut merged: Vec<f64> = b1.eigenvalues.iter().chain(&b2.eigenvalues).copied().collect();
        merged.sort_by(f64::total_cmp);
        for i in 2..k {
            assert!((b.eigenvalues[i] - merged[i]).abs() <= 1e-9 * merged[i], "{solver:?} λ_{i}");
        }
    }
}

#[test]
fn eigenvalues_scale_as_inverse_square() {
    let raw = synthetic::torus(2.0, 0.7, 40, 16);
    let (_, _, b0) = basis(&raw, 30, SolverKind::Lanczos);
    for s in [1e-3, 1e3] {
        let scaled = synthetic::transform(&raw, [0.0, 1.0, 0.0], 1.0, s, [1.0, 2.0, 3.0]);
        let (_, lap, b1) = basis(&scaled, 30, SolverKind::Lanczos);
        check_contract(&lap, &b1);
        for i in 1..30 {
            let want = b0.eigenvalues[i] / (s * s);
            assert!((b1.eigenvalues[i] - want).abs() <= 1e-9 * want, "s={s} λ_{i}");
        }
    }
}

#[test]
fn signs_are_deterministic_and_permutation_only_permutes() {
    // A torus with a smooth asymmetric bump, so that most eigenvalues are simple.
    let (tv, tf) = synthetic::torus(2.0, 0.9, 36, 14);
    let tv = tv
        .iter()
        .map(|p| {
            let s = 1.0 + 0.15 * (1.3 * p[0] + 0.4).sin() * (0.7 * p[1]).cos();
            [p[0] * s, p[1], p[2] * s]
        })
        .collect();
    let raw = (tv, tf);
    let (_, _, a) = basis(&raw, 20, SolverKind::Lanczos);
    let (_, _, again) = basis(&raw, 20, SolverKind::Lanczos);
    assert_eq!(a.eigenvalues, again.eigenvalues);
    let ((pv, pf), perm) = synthetic::permute(&raw, 11);
    let (_, _, p) = basis(&(pv, pf), 20, SolverKind::Lanczos);
    for i in 1..20 {
        assert!((a.eigenvalues[i] - p.eigenvalues[i]).abs() <= 1e-9 * a.eigenvalues[i]);
    }
    // For simple eigenvalues, the eigenvector is the permuted one up to sign.
    let mut checked = 0;
    for j in 1..19 {
        let simple = (a.eigenvalues[j] - a.eigenvalues[j - 1]).abs() > 1e-6 * a.eigenvalues[j]
            && (a.eigenvalues[j + 1] - a.eigenvalues[j]).abs() > 1e-6 * a.eigenvalues[j];
        if !simple {
            continue;
        }
        let dot: f64 = (0..raw.0.len())
            .map(|v| a.eigenvectors[(v, j)] * p.eigenvectors[(perm[v] as usize, j)] * a.mass[v])
            .sum();
        assert!((dot.abs() - 1.0).abs() < 1e-8, "φ_{j}: |⟨a, p⟩| = {}", dot.abs());
        checked += 1;
    }
    assert!(checked >= 3, "too few simple eigenvalues to check ({checked})");
}

#[test]
fn invalid_k_is_an_error() {
    let raw = synthetic::icosphere(1);
    let m = TriMesh::try_new(raw.0, raw.1, &MeshOptions::default()).unwrap();
    let lap = Laplacian::new(&m, &LaplacianOptions::default()).unwrap();
    for k in [0, m.n_vertices(), 5000] {
        let e = eigenbasis(&lap, &EigenOptions { k, ..Default::default() }, None).unwrap_err();
        assert!(matches!(e, SpectralError::InvalidK { .. }), "{e:?}");
    }
    // k = n − 1 is allowed
    let b = eigenbasis(&lap, &EigenOptions { k: m.n_vertices() - 1, ..Default::default() }, None)
        .unwrap();
    assert_eq!(b.k(), m.n_vertices() - 1);
}

#[test]
fn truncated_prefix_matches_smaller_run() {
    let raw = synthetic::torus(2.0, 0.7, 40, 16);
    let (_, _, big) = basis(&raw, 60, SolverKind::Lanczos);
    let (_, _, small) = basis(&raw, 25, SolverKind::Lanczos);
    let t = big.truncated(25);
    for i in 1..25 {
        assert!((t.eigenvalues[i] - small.eigenvalues[i]).abs() <= 1e-9 * small.eigenvalues[i]);
    }
}

#[test]
fn many_components_are_deflated_exactly() {
    // 20 disjoint spheres of different sizes: 20 zero eigenvalues, then each sphere's l = 1
    // triplet at 2/r².
    let mut raw = synthetic::icosphere(2);
    for i in 1..20 {
        let s = synthetic::transform(
            &synthetic::icosphere(2),
            [0.0, 0.0, 1.0],
            0.0,
            1.0 + 0.05 * i as f64,
            [5.0 * i as f64, 0.0, 0.0],
        );
        raw = synthetic::union(&raw, &s);
    }
    for solver in [SolverKind::Dense, SolverKind::Lanczos] {
        let (_, lap, b) = basis(&raw, 50, solver);
        check_contract(&lap, &b);
        assert_eq!(b.n_components, 20);
        assert!(b.eigenvalues[..20].iter().all(|&l| l == 0.0));
        assert!(b.eigenvalues[20] > 0.5, "{solver:?}: λ_20 = {}", b.eigenvalues[20]);
    }
}

#[test]
fn cancellation_stops_the_solver() {
    let raw = synthetic::torus(2.0, 0.7, 60, 24);
    let m = TriMesh::try_new(raw.0, raw.1, &MeshOptions::default()).unwrap();
    let lap = Laplacian::new(&m, &LaplacianOptions::default()).unwrap();
    let opts = EigenOptions { k: 40, solver: SolverKind::Lanczos, ..Default::default() };
    let e = cfm::spectral::eigenbasis(&lap, &opts, Some(&|| true)).unwrap_err();
    assert_eq!(e, SpectralError::Cancelled);
}

#[test]
fn forced_lanczos_on_a_tiny_mesh_falls_back_to_dense() {
    let raw = synthetic::icosphere(1); // 42 vertices
    let (_, lap, b) = basis(&raw, 41, SolverKind::Lanczos);
    check_contract(&lap, &b);
    assert_eq!(b.report.solver, "dense");
}

/// A basis of null vectors only (k = the number of components) is the exact constants, its
/// residual measured against the operator's scale: large, moved and scaled meshes included
/// (a moved torus at k = 1 once failed the check on rounding alone).
#[test]
fn null_vectors_only() {
    let torus = synthetic::transform(
        &synthetic::torus(2.0, 0.5, 60, 24),
        [1.0, 2.0, 0.5],
        0.8,
        250.0,
        [3.0, -1.0, 0.5],
    );
    let two = synthetic::union(&synthetic::icosphere(3), &torus);
    for (i, (raw, k)) in
        [(&torus, 1), (&synthetic::icosphere(4), 1), (&two, 2), (&two, 1)].into_iter().enumerate()
    {
        for solver in [SolverKind::Auto, SolverKind::Dense] {
            let (m, _, b) = basis(raw, k, solver);
            assert_eq!(b.k(), k);
            assert!(b.eigenvalues.iter().all(|&l| l == 0.0));
            // Far below the solver's limit (1e-8 by default).
            let r = b.report.max_relative_residual;
            assert!(r <= 1e-10, "case {i}, {solver:?}: {r}");
            let area = m.total_area();
            if b.n_components == 1 {
                let want = 1.0 / area.sqrt();
                for v in 0..m.n_vertices() {
                    assert!((b.eigenvectors[(v, 0)] - want).abs() <= 1e-12 * want);
                }
            }
        }
    }
}
