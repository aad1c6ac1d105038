//! The Fig. 3 experiment (`cfm::experiments::fig3`): end to end on synthetic meshes, the identity on
//! an exactly permuted mesh, the batched evaluator, the exact-coupling energy; and, when the
//! development data is present, agreement with the docs/MATH.md §5.5 prototype on the wolf pair.

use cfm::eval;
use cfm::experiments::fig3::{self, Fig3Options, LandmarkSampling, Method, PrepareOptions};
use cfm::fmap::coupled::{self, CfmOptions};
use cfm::mesh::synthetic;
use cfm::mesh::{MeshOptions, TriMesh};
use faer::Mat;

/// An ellipsoid-like bumpy sphere (642 vertices) without repeated eigenvalues.
fn blob_mesh() -> TriMesh {
    let (v, f) = synthetic::icosphere(3);
    let v = v
        .iter()
        .map(|p| {
            let r = 1.0 + 0.15 * (3.0 * p[0]).sin() * (2.0 * p[1]).cos();
            [1.4 * p[0] * r, 1.0 * p[1] * r, 0.7 * p[2] * r]
        })
        .collect();
    TriMesh::try_new(v, f, &MeshOptions::default()).unwrap()
}

/// X and its renumbered copy Y with the identity ground truth remapped.
fn permuted_pair(q: usize, k_max: usize) -> fig3::PreparedPair {
    let x = blob_mesh();
    let truth = eval::truth_from_map(&(0..x.n_vertices() as u32).collect::<Vec<_>>());
    let (y, truth) = fig3::permute_target(&x, &truth, 7).unwrap();
    assert!(truth.iter().any(|&(b, a)| b != a), "the permutation must renumber");
    let opts = PrepareOptions { k_max, n_landmarks: q, sampling: LandmarkSampling::Euclidean };
    fig3::prepare_pair("synthetic", x, y, truth, &opts).unwrap()
}

#[test]
fn fm_with_blobs_recovers_the_identity_on_a_permuted_mesh() {
    let pair = permuted_pair(30, 20);
    // Landmark images come from the (remapped) ground truth.
    for &(x, y) in &pair.landmarks {
        assert!(pair.truth.contains(&(y, x)));
    }
    let opts = Fig3Options {
        k_values: vec![20],
        sigmas: vec![0.15],
        methods: vec![Method::Fm],
        ..Default::default()
    };
    let rep = fig3::run_fig3(&pair, &opts, &mut |_| {}).unwrap();
    let r = &rep.records[0];
    // q = 30 ≥ k = 20: C1 = BA⁺ is the exact (orthogonal) map, so π_YX is the identity.
    assert!(r.mean_error < 1e-3, "mean error {}", r.mean_error);
    assert!(r.auc > 0.995, "AUC {}", r.auc);
    assert!(r.coupling_residual_rel < 1e-3, "‖C2C1 − I‖/√k = {}", r.coupling_residual_rel);
    assert!(r.coverage_yx > 0.95, "coverage {}", r.coverage_yx);
}

#[test]
fn every_method_runs_end_to_end() {
    let pair = permuted_pair(12, 16);
    let mut opts = Fig3Options {
        k_values: vec![8, 16],
        sigmas: vec![0.2],
        methods: Method::ALL.to_vec(),
        cfm: Fig3Options::default_cfm(40),
        ..Default::default()
    };
    opts.fmn.max_iter = 30;
    let mut lines = 0;
    let rep = fig3::run_fig3(&pair, &opts, &mut |_| lines += 1).unwrap();
    assert_eq!(rep.records.len(), 2 * Method::ALL.len());
    assert_eq!(lines, rep.records.len());
    for r in &rep.records {
        assert!((0.0..=1.0).contains(&r.auc), "{} k={}: AUC {}", r.method, r.k, r.auc);
        assert_eq!(r.curve.len(), 101);
        assert!(r.mean_error.is_finite() && r.coverage_yx > 0.0 && r.coverage_xy > 0.0);
        if matches!(r.method, "cfm-exact" | "fm+bicp" | "cfm+bicp") {
            // C2 is C1's exact inverse (LU, or the transpose of an orthogonal C1).
            assert!(r.coupling_residual_rel < 1e-8, "{}: {}", r.method, r.coupling_residual_rel);
        }
    }
    let md = fig3::markdown(&[rep]);
    assert!(md.contains("| cfm-exact |") && md.contains("k = 16"));
}

#[test]
fn batched_errors_and_the_evaluation_match_the_one_source_evaluator() {
    let x = blob_mesh();
    let geo = cfm::geodesic::HeatGeodesics::from_mesh(&x, &Default::default()).unwrap();
    let n = x.n_vertices();
    let map: Vec<u32> = (0..n as u32).map(|v| (v * 7 + 3) % n as u32).collect();
    let truth: Vec<(usize, usize)> = (0..n).step_by(5).map(|y| (y, (y * 3) % n)).collect();
    let got = eval::heat_geodesic_errors(&geo, &[&map, &map[..]], &truth, 7, &|| false).unwrap();
    let dist = |s: usize| geo.distances_from(&[s]).unwrap();
    let want = eval::geodesic_errors(&map, &truth, &dist, x.total_area().sqrt()).unwrap();
    for (g, w) in got[1].iter().zip(&want) {
        assert!((g - w).abs() <= 1e-9 * (1.0 + w.abs()), "{g} vs {w}");
    }
    assert_eq!(got[0], got[1]);
    // A map entry out of range is an error, not a panic.
    let bad = vec![n as u32; n];
    assert!(eval::heat_geodesic_errors(&geo, &[&bad], &truth, 7, &|| false).is_err());
    // A set cancel flag stops before the first solve.
    let cancelled = eval::heat_geodesic_errors(&geo, &[&map], &truth, 7, &|| true);
    assert_eq!(cancelled, Err(eval::EvalError::Cancelled));
    // The whole evaluation: its errors are the batched ones, its curve their summary.
    let ev =
        eval::evaluate_map(&x, &map, &truth, &eval::CurveOptions::default(), &|| false).unwrap();
    let rows: Vec<usize> = truth.iter().map(|r| r.0).collect();
    assert_eq!(ev.rows, rows);
    for (g, w) in ev.errors.iter().zip(&got[0]) {
        assert!((g.unwrap() - w).abs() <= 1e-12 * (1.0 + w.abs()), "{g:?} vs {w}");
    }
    let s = eval::summarize(&got[0], &eval::CurveOptions::default());
    assert_eq!((ev.curve, ev.thresholds, ev.auc), (s.curve, s.thresholds, s.auc));
    assert!((ev.mean.unwrap() - s.mean).abs() <= 1e-12);
}

fn pseudo(r: usize, c: usize, seed: u64) -> Mat<f64> {
    let mut g = cfm::util::rng::SplitMix64::new(seed);
    Mat::from_fn(r, c, |_, _| g.next_signed())
}

#[test]
fn exact_coupling_gradient_matches_finite_differences() {
    let (k, q) = (5, 7);
    let a = pseudo(k, q, 1);
    let b = pseudo(k, q, 2);
    let c1 = Mat::from_fn(k, k, |i, j| if i == j { 1.0 } else { 0.0 }) + pseudo(k, k, 3) * 0.2;
    let opts = CfmOptions::default();
    let mut g = Mat::zeros(k, k);
    let e0 =
        coupled::cfm_exact_energy(a.as_ref(), b.as_ref(), c1.as_ref(), &opts, Some(g.as_mut()))
            .unwrap();
    assert!(e0.is_finite());
    let h = 1e-6;
    for i in 0..k {
        for j in 0..k {
            let mut p = c1.clone();
            p[(i, j)] += h;
            let mut m = c1.clone();
            m[(i, j)] -= h;
            let ep =
                coupled::cfm_exact_energy(a.as_ref(), b.as_ref(), p.as_ref(), &opts, None).unwrap();
            let em =
                coupled::cfm_exact_energy(a.as_ref(), b.as_ref(), m.as_ref(), &opts, None).unwrap();
            let fd = (ep - em) / (2.0 * h);
            assert!(
                (fd - g[(i, j)]).abs() <= 1e-6 * (1.0 + fd.abs()),
                "({i},{j}): fd {fd} vs {}",
                g[(i, j)]
            );
        }
    }
    // The solver decreases Ẽ from its start and returns C2 = C1⁻¹.
    let r = coupled::cfm_exact(a.as_ref(), b.as_ref(), c1.as_ref(), &opts, &|| false).unwrap();
    let e1 = coupled::cfm_exact_energy(a.as_ref(), b.as_ref(), r.c1.as_ref(), &opts, None).unwrap();
    assert!(e1 < e0, "{e1} ≥ {e0}");
    assert!(r.coupling_residual < 1e-9);
    // A singular start is rejected with a typed error.
    let z = Mat::<f64>::zeros(k, k);
    assert!(coupled::cfm_exact(a.as_ref(), b.as_ref(), z.as_ref(), &opts, &|| false).is_err());
}

/// docs/MATH.md §5.5 prototype, wolf, σ_b = 0.05, k = 80: FM 0.973, CFM from the funnel FM 0.978.
#[test]
fn wolf_agrees_with_the_prototype_at_k80() {
    let test = "experiment::wolf_agrees_with_the_prototype_at_k80";
    let Some(dir) = crate::support::data_dir_or_skip(test) else { return };
    if crate::support::data_file_or_skip(test, "pairs.tsv").is_none() {
        return;
    }
    let spec = fig3::resolve_pairs(&dir, &["wolf".to_string()]).unwrap().remove(0);
    let popts =
        PrepareOptions { k_max: 80, n_landmarks: 50, sampling: LandmarkSampling::Euclidean };
    let pair = fig3::load_pair(&spec, 20161025, &popts).unwrap();
    let opts = Fig3Options {
        k_values: vec![80],
        methods: vec![Method::Fm, Method::Cfm],
        ..Default::default()
    };
    let rep = fig3::run_fig3(&pair, &opts, &mut |_| {}).unwrap();
    let auc = |m: &str| rep.records.iter().find(|r| r.method == m).unwrap().auc;
    assert!((auc("fm") - 0.973).abs() <= 0.02, "FM AUC {}", auc("fm"));
    assert!((auc("cfm") - 0.978).abs() <= 0.02, "CFM AUC {}", auc("cfm"));
}
