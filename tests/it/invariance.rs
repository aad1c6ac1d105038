//! Invariance of every map under the similarity and relabelling of the source: a scaled,
//! rotated, translated and vertex-permuted copy X' of the source X must give the same maps as
//! X itself, through every endpoint of the service (`/fmap`, `/cfm` then `/pointmap`,
//! `/match`) and every library entry point (`pipeline::match_shapes`, `match_bases`,
//! `descriptors::coefficients` with the `fmap` solvers and the point-map conversion).
//!
//! "The same" means: point maps equal after undoing the permutation, on at least
//! [`MAP_AGREEMENT`] of the vertices; functional maps equal entry by entry within
//! [`C_TOL`] (relative to the largest entry) after aligning the signs of the source's
//! eigenvectors, which an eigensolver may flip (C1 = C1'·diag(s), C2 = diag(s)·C2').
//! Everything is computed in the unit-area bases, so nothing may depend on the scale; with
//! the raw mass in the descriptor normalisation (the service's old recipe) C1 scales by 1/s.

use cfm::descriptors::{self, WksOptions};
use cfm::fmap;
use cfm::mesh::synthetic::{self, RawMesh};
use cfm::mesh::{MeshOptions, TriMesh};
use cfm::pipeline::{self, MatchOptions, MatchResult};
use cfm::pointmap;
use cfm::service::ServiceConfig;
use cfm::spectral::{SpectralBasis, UnitAreaBasis};
use faer::Mat;
use serde_json::{Value, json};

use crate::support::server::Server;

/// Fraction of vertices on which the point maps of X and X' must agree (after the permutation).
const MAP_AGREEMENT: f64 = 0.99;
/// Largest entry-wise difference of sign-aligned functional maps, relative to their largest
/// entry.
const C_TOL: f64 = 1e-4;
/// Basis sizes of the checks.
const K: usize = 30;
const K_INIT: usize = 10;
/// The similarity applied to the source: scale, rotation (axis, angle), translation.
const SCALE: f64 = 2.5;

struct Fixture {
    x: RawMesh,
    moved: RawMesh,
    y: RawMesh,
    /// `perm[old] = new`: vertex `old` of X is vertex `perm[old]` of X'.
    perm: Vec<u32>,
}

fn fixture() -> Fixture {
    let x = synthetic::bumpy_torus(40, 16, 0.0, 0);
    let (moved, perm) = synthetic::permute(
        &synthetic::transform(&x, [1.0, 2.0, 0.5], 0.8, SCALE, [3.0, -1.0, 0.5]),
        5,
    );
    // The target: the same shape with jittered vertices, so that the maps are not the identity.
    let y = synthetic::bumpy_torus(40, 16, 0.02, 7);
    Fixture { x, moved, y, perm }
}

fn mesh(m: &RawMesh) -> TriMesh {
    TriMesh::try_new(m.0.clone(), m.1.clone(), &MeshOptions::default()).unwrap()
}

/// Row-major entries of a matrix.
fn row_major(m: &Mat<f64>) -> Vec<f64> {
    (0..m.nrows()).flat_map(|i| (0..m.ncols()).map(move |j| m[(i, j)])).collect()
}

/// `(rows, cols, data)` of a `{rows, cols, data}` JSON matrix.
fn json_matrix(v: &Value) -> (usize, usize, Vec<f64>) {
    let data = v["data"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    (v["rows"].as_u64().unwrap() as usize, v["cols"].as_u64().unwrap() as usize, data)
}

/// Largest |a − s·b| relative to max |a|, with one sign s per source index: the columns of a
/// C1 (`source_axis_cols`) or the rows of a C2.
fn sign_aligned_diff(
    rows: usize,
    cols: usize,
    a: &[f64],
    b: &[f64],
    source_axis_cols: bool,
) -> f64 {
    assert_eq!((a.len(), b.len()), (rows * cols, rows * cols));
    let at = |m: &[f64], i: usize, j: usize| m[i * cols + j];
    let scale = a.iter().fold(0.0f64, |m, x| m.max(x.abs())).max(1e-300);
    let (n_src, n_other) = if source_axis_cols { (cols, rows) } else { (rows, cols) };
    let mut worst = 0.0f64;
    for s in 0..n_src {
        let entry = |m: &[f64], o: usize| {
            if source_axis_cols { at(m, o, s) } else { at(m, s, o) }
        };
        let dot: f64 = (0..n_other).map(|o| entry(a, o) * entry(b, o)).sum();
        let sign = if dot < 0.0 { -1.0 } else { 1.0 };
        for o in 0..n_other {
            worst = worst.max((entry(a, o) - sign * entry(b, o)).abs());
        }
    }
    worst / scale
}

/// Fraction of target vertices y with `t2s_moved[y] = perm[t2s[y]]`.
fn t2s_agreement(t2s: &[u32], t2s_moved: &[u32], perm: &[u32]) -> f64 {
    assert_eq!(t2s.len(), t2s_moved.len());
    let same = t2s.iter().zip(t2s_moved).filter(|&(&a, &b)| perm[a as usize] == b).count();
    same as f64 / t2s.len() as f64
}

/// Fraction of source vertices x with `s2t_moved[perm[x]] = s2t[x]`.
fn s2t_agreement(s2t: &[u32], s2t_moved: &[u32], perm: &[u32]) -> f64 {
    assert_eq!(s2t.len(), s2t_moved.len());
    let same = (0..s2t.len()).filter(|&x| s2t_moved[perm[x] as usize] == s2t[x]).count();
    same as f64 / s2t.len() as f64
}

fn u32s(v: &Value) -> Vec<u32> {
    v.as_array().unwrap().iter().map(|x| x.as_u64().unwrap() as u32).collect()
}

fn check_maps(what: &str, t2s: (&[u32], &[u32]), s2t: Option<(&[u32], &[u32])>, perm: &[u32]) {
    let a = t2s_agreement(t2s.0, t2s.1, perm);
    println!("{what}: target_to_source agrees on {:.2} % of the target", 100.0 * a);
    assert!(a >= MAP_AGREEMENT, "{what}: target_to_source agrees on only {:.2} %", 100.0 * a);
    if let Some((s, sm)) = s2t {
        let a = s2t_agreement(s, sm, perm);
        println!("{what}: source_to_target agrees on {:.2} % of the source", 100.0 * a);
        assert!(a >= MAP_AGREEMENT, "{what}: source_to_target agrees on only {:.2} %", 100.0 * a);
    }
}

fn check_c(what: &str, rows: usize, cols: usize, a: &[f64], b: &[f64], c1: bool) {
    let d = sign_aligned_diff(rows, cols, a, b, c1);
    println!("{what}: largest sign-aligned difference {d:.2e} (relative)");
    assert!(d <= C_TOL, "{what}: entries differ by {d:.3e} relative to the largest");
}

fn match_options() -> MatchOptions {
    MatchOptions { k: K, k_init: K_INIT, ..MatchOptions::default() }
}

fn check_match(what: &str, r: &MatchResult, rm: &MatchResult, perm: &[u32]) {
    check_maps(
        what,
        (&r.target_to_source, &rm.target_to_source),
        Some((&r.source_to_target, &rm.source_to_target)),
        perm,
    );
    check_c(&format!("{what} C1"), K, K, &row_major(&r.c1), &row_major(&rm.c1), true);
    check_c(&format!("{what} C2"), K, K, &row_major(&r.c2), &row_major(&rm.c2), false);
}

#[test]
fn library_match_is_invariant() {
    let f = fixture();
    let (x, xm, y) = (mesh(&f.x), mesh(&f.moved), mesh(&f.y));
    let opts = match_options();
    let r = pipeline::match_shapes(&x, &y, &opts, None).unwrap();
    let rm = pipeline::match_shapes(&xm, &y, &opts, None).unwrap();
    check_match("match_shapes", &r, &rm, &f.perm);

    let bases = |m: &TriMesh, which| pipeline::basis(m, K, which, None).unwrap();
    let (bx, bxm, by) = (bases(&x, "source"), bases(&xm, "source"), bases(&y, "target"));
    let r = pipeline::match_bases(&x, &y, &bx, &by, &opts, None).unwrap();
    let rm = pipeline::match_bases(&xm, &y, &bxm, &by, &opts, None).unwrap();
    check_match("match_bases", &r, &rm, &f.perm);
}

/// WKS on both shapes, coefficients by the one recipe, then every solver and the point map.
#[test]
fn library_coefficients_and_solvers_are_invariant() {
    let f = fixture();
    let (x, xm, y) = (mesh(&f.x), mesh(&f.moved), mesh(&f.y));
    let no = || false;
    let basis = |m: &TriMesh| pipeline::basis(m, K, "shape", None).unwrap();
    let (bx, bxm, by) = (basis(&x), basis(&xm), basis(&y));
    let wks = |b: &SpectralBasis| descriptors::wks(b, &WksOptions::default()).unwrap();
    let uy = UnitAreaBasis::new(&by);
    let solve = |b: &SpectralBasis| {
        let ux = UnitAreaBasis::new(b);
        let c = descriptors::coefficients(&ux, &uy, wks(b), wks(&by), K).unwrap();
        let (a, bb) = (c.a.as_ref(), c.b.as_ref());
        let ls = fmap::fm_least_squares(a, bb).unwrap();
        let mask = fmap::laplacian_mask(&ux.eigenvalues, &uy.eigenvalues).unwrap();
        let reg = fmap::fm_regularized(a, bb, mask.as_ref(), 0.1).unwrap();
        let mut o = fmap::CfmOptions::default();
        o.optim.max_iter = 80;
        let cf = fmap::cfm(a, bb, &o, &no).unwrap();
        let t2s = pointmap::pointmap_from_c1(ux.phi(K), uy.phi(K), reg.as_ref(), None).unwrap();
        let s2t = pointmap::pointmap_from_c2(ux.phi(K), uy.phi(K), cf.c2.as_ref());
        (c.a, ls, reg, cf.c1, cf.c2, t2s, s2t)
    };
    let (a, ls, reg, c1, c2, t2s, s2t) = solve(&bx);
    let (am, lsm, regm, c1m, c2m, t2sm, s2tm) = solve(&bxm);
    // A (k×q): the rows are the source's eigenvectors.
    check_c("coefficients A", a.nrows(), a.ncols(), &row_major(&a), &row_major(&am), false);
    check_c("fm_least_squares C1", K, K, &row_major(&ls), &row_major(&lsm), true);
    check_c("fm_regularized C1", K, K, &row_major(&reg), &row_major(&regm), true);
    check_c("cfm C1", K, K, &row_major(&c1), &row_major(&c1m), true);
    check_c("cfm C2", K, K, &row_major(&c2), &row_major(&c2m), false);
    check_maps("pointmap_from_c1 / c2", (&t2s, &t2sm), Some((&s2t, &s2tm)), &f.perm);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn service_endpoints_are_invariant() {
    let f = fixture();
    let srv = Server::start(ServiceConfig::default()).await;
    let (ix, ixm, iy) =
        (srv.upload_raw(&f.x).await, srv.upload_raw(&f.moved).await, srv.upload_raw(&f.y).await);
    let perm = &f.perm;

    // /fmap, both methods.
    for method in ["fm", "least_squares"] {
        let body = |s: &str| json!({"source": s, "target": iy, "k": K, "method": method});
        let c = srv.post_ok("/fmap", &body(&ix)).await;
        let cm = srv.post_ok("/fmap", &body(&ixm)).await;
        let ((r, c_, a), (_, _, b)) = (json_matrix(&c["c1"]), json_matrix(&cm["c1"]));
        check_c(&format!("/fmap {method} C1"), r, c_, &a, &b, true);
        // ... and its point map.
        let pm = |s: &str, m: &Value| json!({"source": s, "target": iy, "map": m, "direction": "source_to_target"});
        let p = srv.post_ok("/pointmap", &pm(&ix, &c["c1"])).await;
        let pmv = srv.post_ok("/pointmap", &pm(&ixm, &cm["c1"])).await;
        let (t, tm) = (u32s(&p["target_to_source"]), u32s(&pmv["target_to_source"]));
        check_maps(&format!("/fmap {method} then /pointmap"), (&t, &tm), None, perm);
    }

    // /cfm, then /pointmap from C1 and from C2.
    let body = |s: &str| json!({"source": s, "target": iy, "k": K});
    let c = srv.post_ok("/cfm", &body(&ix)).await;
    let cm = srv.post_ok("/cfm", &body(&ixm)).await;
    for (name, c1) in [("c1", true), ("c2", false)] {
        let ((r, cc, a), (_, _, b)) = (json_matrix(&c[name]), json_matrix(&cm[name]));
        check_c(&format!("/cfm {name}"), r, cc, &a, &b, c1);
    }
    let pm = |s: &str, m: &Value, dir: &str| json!({"source": s, "target": iy, "map": m, "direction": dir});
    let p1 = srv.post_ok("/pointmap", &pm(&ix, &c["c1"], "source_to_target")).await;
    let p1m = srv.post_ok("/pointmap", &pm(&ixm, &cm["c1"], "source_to_target")).await;
    let p2 = srv.post_ok("/pointmap", &pm(&ix, &c["c2"], "target_to_source")).await;
    let p2m = srv.post_ok("/pointmap", &pm(&ixm, &cm["c2"], "target_to_source")).await;
    let (t, tm) = (u32s(&p1["target_to_source"]), u32s(&p1m["target_to_source"]));
    let (s, sm) = (u32s(&p2["source_to_target"]), u32s(&p2m["source_to_target"]));
    check_maps("/cfm then /pointmap", (&t, &tm), Some((&s, &sm)), perm);

    // /match.
    let body = |s: &str| json!({"source": s, "target": iy, "options": {"k": K, "k_init": K_INIT}});
    let m = srv.post_ok("/match", &body(&ix)).await;
    let mm = srv.post_ok("/match", &body(&ixm)).await;
    let (t, tm) = (u32s(&m["target_to_source"]), u32s(&mm["target_to_source"]));
    let (s, sm) = (u32s(&m["source_to_target"]), u32s(&mm["source_to_target"]));
    check_maps("/match", (&t, &tm), Some((&s, &sm)), perm);
    for (name, c1) in [("c1", true), ("c2", false)] {
        let ((r, cc, a), (_, _, b)) = (json_matrix(&m[name]), json_matrix(&mm[name]));
        check_c(&format!("/match {name}"), r, cc, &a, &b, c1);
    }
}
