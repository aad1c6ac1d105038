//! Evaluation (docs/MATH.md §8): errors, curves, AUC, coverage, cycles, ground-truth parsing.

use cfm::eval::{
    CurveOptions, EvalError, best_of_symmetric, coverage_area, coverage_vertices, cycle_errors,
    cycle_exact_fraction, cycle_one_ring_fraction, diameter_double_sweep, geodesic_errors,
    parse_truth, round_trip_share, summarize, truth_from_map,
};
use cfm::geodesic::{EdgeGraph, dijkstra_edge_graph};
use cfm::mesh::synthetic;
use cfm::mesh::{MeshOptions, TriMesh};

fn grid(nx: usize, ny: usize) -> TriMesh {
    let (v, f) = synthetic::rectangle(1.0, 1.0, nx, ny);
    TriMesh::try_new(v, f, &MeshOptions::default()).unwrap()
}

#[test]
fn perfect_map_has_zero_error_and_auc_one() {
    let m = grid(8, 8);
    let g = EdgeGraph::new(&m);
    let n = m.n_vertices();
    let id: Vec<u32> = (0..n as u32).collect();
    let truth = truth_from_map(&id);
    let e = geodesic_errors(&id, &truth, &|a| g.distances(a), 1.0).unwrap();
    assert!(e.iter().all(|&x| x == 0.0));
    let s = summarize(&e, &CurveOptions::default());
    assert_eq!(s.thresholds.len(), 101);
    assert_eq!(s.mean, 0.0);
    assert_eq!(s.auc, 1.0);
    assert!(s.curve.iter().all(|&p| p == 1.0));
    assert_eq!(coverage_vertices(&id, n), 1.0);
    assert!((coverage_area(&id, &vec![0.5; n]) - 1.0).abs() < 1e-15);
    assert_eq!(cycle_exact_fraction(&id, &id).unwrap(), 1.0);
    assert!(cycle_errors(&id, &id, &|a| g.distances(a), 1.0).unwrap().iter().all(|&x| x == 0.0));
}

#[test]
fn shifted_map_on_a_grid_has_the_expected_error() {
    // Unit square, 10×10 cells (h = 0.1, area 1). Map every vertex one column to the right
    // (the last column maps to itself): the error is h along a straight edge, or 0.
    let (nx, ny) = (10, 10);
    let m = grid(nx, ny);
    let g = EdgeGraph::new(&m);
    let id = |i: usize, j: usize| (j * (nx + 1) + i) as u32;
    let mut pi = vec![0u32; m.n_vertices()];
    for j in 0..=ny {
        for i in 0..=nx {
            pi[id(i, j) as usize] = id((i + 1).min(nx), j);
        }
    }
    let truth: Vec<(usize, usize)> = (0..m.n_vertices()).map(|v| (v, v)).collect();
    let e = geodesic_errors(&pi, &truth, &|a| g.distances(a), 1.0).unwrap();
    for j in 0..=ny {
        for i in 0..=nx {
            let want = if i < nx { 0.1 } else { 0.0 };
            assert!((e[id(i, j) as usize] - want).abs() < 1e-12);
        }
    }
    let s = summarize(&e, &CurveOptions::default());
    let frac0 = 1.0 / 11.0; // the last column is exact
    assert!((s.mean - 0.1 * 10.0 / 11.0).abs() < 1e-12);
    // thresholds r_i = 0.0025 i; r_39 < 0.1 < r_41
    assert!((s.curve[39] - frac0).abs() < 1e-12);
    assert_eq!(s.curve[41], 1.0);
    let lo = (40.0 * frac0 + 60.0) / 101.0;
    let hi = (40.0 * frac0 + 61.0) / 101.0;
    assert!(s.auc >= lo - 1e-12 && s.auc <= hi + 1e-12, "auc {}", s.auc);
    // Scale: with sqrt(area) = 2 the errors halve.
    let e2 = geodesic_errors(&pi, &truth, &|a| g.distances(a), 2.0).unwrap();
    assert!((e2[0] - 0.05).abs() < 1e-12);
    // Coverage: the first column is never hit.
    assert!((coverage_vertices(&pi, m.n_vertices()) - 10.0 / 11.0).abs() < 1e-12);
    // Round trip with the identity: exact fraction 1/11, all within one ring.
    let ident: Vec<u32> = (0..m.n_vertices() as u32).collect();
    assert!((cycle_exact_fraction(&pi, &ident).unwrap() - frac0).abs() < 1e-12);
    assert_eq!(cycle_one_ring_fraction(&pi, &ident, &m).unwrap(), 1.0);
    let ce = cycle_errors(&pi, &ident, &|a| g.distances(a), 1.0).unwrap();
    assert!((ce.iter().sum::<f64>() / ce.len() as f64 - s.mean).abs() < 1e-12);
}

#[test]
fn symmetric_choice_is_per_map_and_diameter_is_found() {
    let (flip, e) = best_of_symmetric(vec![0.3, 0.0], vec![0.1, 0.1]);
    assert!(flip);
    assert_eq!(e, vec![0.1, 0.1]);
    let (flip, _) = best_of_symmetric(vec![0.0, 0.1], vec![0.1, 0.1]);
    assert!(!flip);
    // Grid 10×10: Dijkstra along edges; the diagonal split gives the corner-to-corner
    // diagonal either as 10 diagonal steps (√2) or, on the other diagonal, 2.
    let m = grid(10, 10);
    let g = EdgeGraph::new(&m);
    let d = diameter_double_sweep(m.n_vertices(), &|a| g.distances(a));
    assert!((1.414..=2.0 + 1e-12).contains(&d), "diameter {d}");
    assert_eq!(dijkstra_edge_graph(&m, 0).unwrap(), g.distances(0));
}

#[test]
fn dijkstra_is_an_upper_bound_on_a_sphere() {
    let (v, f) = synthetic::icosphere(3);
    let m = TriMesh::try_new(v.clone(), f, &MeshOptions::default()).unwrap();
    let d = dijkstra_edge_graph(&m, 0).unwrap();
    for (i, p) in v.iter().enumerate() {
        let c = v[0][0] * p[0] + v[0][1] * p[1] + v[0][2] * p[2];
        let arc = c.clamp(-1.0, 1.0).acos();
        let chord =
            ((p[0] - v[0][0]).powi(2) + (p[1] - v[0][1]).powi(2) + (p[2] - v[0][2]).powi(2)).sqrt();
        // Any path is at least the chord; edge paths overestimate the arc by a few percent.
        assert!(
            d[i] >= chord - 1e-12 && d[i] <= arc * 1.2 + 0.05,
            "vertex {i}: {} vs arc {arc}",
            d[i]
        );
    }
}

#[test]
fn parse_dense_and_pairs() {
    let dense = "2\n0\n1\n\n";
    assert_eq!(parse_truth(dense, 3, 3).unwrap(), vec![(0, 2), (1, 0), (2, 1)]);
    let pairs = "4 1\n0\t2 \n\n4 3\n";
    assert_eq!(parse_truth(pairs, 5, 4).unwrap(), vec![(4, 1), (0, 2), (4, 3)]);
}

#[test]
fn parse_errors_are_typed() {
    assert_eq!(parse_truth("", 3, 3), Err(EvalError::EmptyTruth));
    assert_eq!(parse_truth(" \n\n", 3, 3), Err(EvalError::EmptyTruth));
    assert_eq!(
        parse_truth("1\n-2\n0\n", 3, 3),
        Err(EvalError::BadToken { line: 2, token: "-2".into() })
    );
    assert_eq!(
        parse_truth("1 2\nx 0\n", 3, 3),
        Err(EvalError::BadToken { line: 2, token: "x".into() })
    );
    assert_eq!(
        parse_truth("1\n2\n7\n", 3, 3),
        Err(EvalError::IndexOutOfRange { line: 3, index: 7, shape: "A", limit: 3 })
    );
    assert_eq!(
        parse_truth("0 1\n9 1\n", 3, 3),
        Err(EvalError::IndexOutOfRange { line: 2, index: 9, shape: "B", limit: 3 })
    );
    assert_eq!(parse_truth("0\n1\n", 3, 3), Err(EvalError::DenseLength { lines: 2, expected: 3 }));
    assert_eq!(
        parse_truth("0\n1\n2\n0\n", 3, 3),
        Err(EvalError::DenseLength { lines: 4, expected: 3 })
    );
    assert_eq!(
        parse_truth("0\n1 2\n", 3, 3),
        Err(EvalError::TokenCount { line: 2, count: 2, expected: 1 })
    );
    assert_eq!(
        parse_truth("0\n\n1\n", 3, 3),
        Err(EvalError::TokenCount { line: 2, count: 0, expected: 1 })
    );
    assert_eq!(
        parse_truth("1 2 3\n", 3, 3),
        Err(EvalError::TokenCount { line: 1, count: 3, expected: 2 })
    );
    assert_eq!(
        parse_truth("0 1\n2\n", 3, 3),
        Err(EvalError::TokenCount { line: 2, count: 1, expected: 2 })
    );
    // Evaluation errors.
    let pi = vec![0u32, 1];
    assert!(matches!(
        geodesic_errors(&pi, &[(5, 0)], &|_| vec![0.0; 2], 1.0),
        Err(EvalError::QueryOutOfRange { row: 0, vertex: 5, len: 2 })
    ));
    assert!(matches!(
        geodesic_errors(&[9], &[(0, 0)], &|_| vec![0.0; 2], 1.0),
        Err(EvalError::DistanceRowTooShort { .. })
    ));
    assert!(matches!(cycle_exact_fraction(&[3], &[0]), Err(EvalError::Compose { .. })));
}

#[test]
fn shared_ground_truth_files_parse() {
    // The development data (docs/MATH.md §8, data README); skipped when absent.
    let test = "eval::shared_ground_truth_files_parse";
    if crate::support::data_dir_or_skip(test).is_none() {
        return;
    }
    for (file, nb, na) in [
        ("tosca_wolf0_wolf1.txt", 4344, 4344),
        ("faust5k_001_021.txt", 5001, 5000),
        ("pyfm_cat_lion.txt", 5000, 7207),
    ] {
        let Some(path) = crate::support::data_file_or_skip(test, &format!("gt/{file}")) else {
            continue;
        };
        let text = std::fs::read_to_string(path).unwrap();
        let t = parse_truth(&text, nb, na).unwrap();
        assert!(t.len() == nb || file.starts_with("faust5k"), "{file}: {} rows", t.len());
        if file.starts_with("faust5k") {
            assert_eq!(t.len(), 5000);
        }
    }
}

#[test]
fn wolf_pair_zoomout_end_to_end() {
    // TOSCA wolf0 (X) ↔ wolf1 (Y, randomly renumbered), ground truth from the data folder.
    // Skipped when the development data is absent. Timings of the two ZoomOut variants:
    // `cargo bench --bench kernels -- zoomout`.
    use cfm::geometry::sampling::euclidean_farthest_points;
    use cfm::pointmap::{fmap_from_pointmap, pointmap_from_c1, pointmap_from_c2};
    use cfm::refine::{ZoomOutOptions, zoomout, zoomout_subsampled};
    use cfm::spectral::laplacian::{Laplacian, LaplacianOptions};
    use cfm::spectral::{EigenOptions, eigenbasis};
    let test = "eval::wolf_pair_zoomout_end_to_end";
    if crate::support::data_dir_or_skip(test).is_none() {
        return;
    }
    let file = |f: &str| crate::support::data_file_or_skip(test, f);
    let (Some(px), Some(py), Some(pgt)) =
        (file("tosca/wolf0.off"), file("tosca/wolf1.off"), file("gt/tosca_wolf0_wolf1.txt"))
    else {
        return;
    };
    let mx = cfm::mesh::read(&px, None, &MeshOptions::default()).unwrap();
    let my0 = cfm::mesh::read(&py, None, &MeshOptions::default()).unwrap();
    let gt = std::fs::read_to_string(pgt).unwrap();
    let ((vy, fy), perm) = synthetic::permute(&(my0.vertices().to_vec(), my0.faces().to_vec()), 99);
    let my = TriMesh::try_new(vy, fy, &MeshOptions::default()).unwrap();
    // Ground truth rows (b, a) for the original B; renumber b.
    let truth0 = parse_truth(&gt, my0.n_vertices(), mx.n_vertices()).unwrap();
    let truth: Vec<(usize, usize)> = truth0.iter().map(|&(b, a)| (perm[b] as usize, a)).collect();
    let mut pi_true = vec![0u32; my.n_vertices()];
    for &(b, a) in &truth {
        pi_true[b] = a as u32;
    }
    let k = 60;
    let opts = EigenOptions { k, ..Default::default() };
    let lx = Laplacian::new(&mx, &LaplacianOptions::default()).unwrap();
    let ly = Laplacian::new(&my, &LaplacianOptions::default()).unwrap();
    let bx = eigenbasis(&lx, &opts, None).unwrap();
    let by = eigenbasis(&ly, &opts, None).unwrap();
    let (phi, psi) = (bx.eigenvectors.as_ref(), by.eigenvectors.as_ref());
    // Ground-truth map at k0 = 15, perturbed.
    let k0 = 15;
    let mut c0 = fmap_from_pointmap(phi.subcols(0, k0), psi.subcols(0, k0), &by.mass, &pi_true);
    let mut rng = cfm::util::rng::SplitMix64::new(5);
    for j in 0..k0 {
        for i in 0..k0 {
            c0[(i, j)] += 0.1 * rng.next_signed();
        }
    }
    let pi0 = pointmap_from_c1(phi, psi, c0.as_ref(), None).unwrap();
    let z = zoomout(
        phi,
        psi,
        &by.mass,
        c0.as_ref(),
        &ZoomOutOptions { k_final: k, ..Default::default() },
        &|| false,
    )
    .unwrap();
    // Evaluate on 300 FPS queries of Y (state it), Dijkstra distances on X, scale sqrt(area_X).
    let queries = euclidean_farthest_points(my.vertices(), 300, 0);
    let sub: Vec<(usize, usize)> =
        queries.iter().map(|&y| (y as usize, pi_true[y as usize] as usize)).collect();
    let g = EdgeGraph::new(&mx);
    let scale = mx.total_area().sqrt();
    let e0 = geodesic_errors(&pi0, &sub, &|a| g.distances(a), scale).unwrap();
    let ez = geodesic_errors(&z.pi_yx, &sub, &|a| g.distances(a), scale).unwrap();
    let (s0, sz) =
        (summarize(&e0, &CurveOptions::default()), summarize(&ez, &CurveOptions::default()));
    // CFM-style second map from the transpose (C1 orthogonal-ish), for the cycle diagnostics.
    let c2 = z.c1.transpose().to_owned();
    let pi_xy = pointmap_from_c2(phi, psi, c2.as_ref());
    let cyc = cycle_exact_fraction(&pi_xy, &z.pi_yx).unwrap();
    let ring = cycle_one_ring_fraction(&pi_xy, &z.pi_yx, &mx).unwrap();
    println!(
        "wolf0↔wolf1 (n={}, k={k}): init k0={k0}: mean {:.4} auc {:.3}; \
         zoomout→{k}: mean {:.4} auc {:.3}; coverage {:.3}; cycle exact {:.3}, one-ring {:.3}",
        mx.n_vertices(),
        s0.mean,
        s0.auc,
        sz.mean,
        sz.auc,
        coverage_area(&z.pi_yx, &bx.mass),
        cyc,
        ring
    );
    // Fast variant: 1000 FPS samples per shape, full-resolution conversion at the end.
    let (sx, sy) = (
        euclidean_farthest_points(mx.vertices(), 1000, 0),
        euclidean_farthest_points(my.vertices(), 1000, 0),
    );
    let zs = zoomout_subsampled(
        phi,
        psi,
        c0.as_ref(),
        &sx,
        &sy,
        &ZoomOutOptions { k_final: k, ..Default::default() },
        &|| false,
    )
    .unwrap();
    let zs_pi = cfm::pointmap::pointmap_from_c1(phi, psi, zs.c1.as_ref(), None).unwrap();
    let es = geodesic_errors(&zs_pi, &sub, &|a| g.distances(a), scale).unwrap();
    let ss = summarize(&es, &CurveOptions::default());
    println!("  subsampled zoomout (1000 FPS): mean {:.4} auc {:.3}", ss.mean, ss.auc);
    assert!(ss.mean < s0.mean);
    assert!(sz.mean < s0.mean, "zoomout did not improve: {} → {}", s0.mean, sz.mean);
    assert!(sz.auc > s0.auc);
}

/// The round-trip share of `π_XY ∘ π_YX` on Y, on a strip where the edge-graph balls are known.
#[test]
fn round_trip_share_has_the_closed_form_values() {
    // Strip [0,10]×[0,1], 10×1 cells: 22 vertices (i, j) at index 11 j + i, unit edges along
    // the sides and the rungs, the first cell's diagonal from vertex 0 to vertex 12 (√2).
    let (v, f) = synthetic::rectangle(10.0, 1.0, 10, 1);
    let y = TriMesh::try_new(v, f, &MeshOptions::default()).unwrap();
    let n = y.n_vertices();
    assert_eq!(n, 22);
    let id: Vec<u32> = (0..n as u32).collect();
    // Identity maps: every round trip is exact, even at radius 0.
    for r in [0.0, 0.01, 100.0] {
        assert_eq!(round_trip_share(&y, &id, &id, r).unwrap(), 1.0);
    }
    // A source X of 5 vertices: Y → X sends everything to x = 3 and X → Y sends x = 3 to the
    // corner 0, so every y comes back to 0. Within 0.5 of it: itself; within 1.2: also its
    // two unit neighbours 1 and 11 (12 is √2 away); within 1.5: 12 as well; within 100: all.
    let t2s = vec![3u32; n];
    let s2t = vec![7u32, 7, 7, 0, 7];
    for (r, hits) in [(0.5, 1.0), (1.2, 3.0), (1.5, 4.0), (100.0, 22.0)] {
        let share = round_trip_share(&y, &t2s, &s2t, r).unwrap();
        assert!((share - hits / 22.0).abs() < 1e-15, "radius {r}: {share}");
    }
    assert_eq!(round_trip_share(&y, &t2s, &s2t, -1.0).unwrap(), 0.0);
    // Shapes that do not compose.
    for (t, s) in [(&t2s[1..], &s2t[..]), (&t2s[..], &s2t[..3]), (&t2s[..], &[22u32; 5][..])] {
        assert!(matches!(round_trip_share(&y, t, s, 1.0), Err(EvalError::Compose { .. })));
    }
}
