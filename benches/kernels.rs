//! Timings of single kernels, moved out of the test suite (the tests keep the correctness
//! checks):
//!
//! ```text
//! cargo bench --bench kernels -- [pointmap] [zoomout] [heat] [parse] [operators]
//! ```
//! No argument runs them all.
//! * `pointmap`: `pointmap_from_c1` on random 7000×100 / 6890×100 embeddings (content does not
//!   change its cost), best of 3, against one bare f32 and f64 GEMM of the same size (its floor).
//! * `zoomout`: ZoomOut 8 → 40 on the demo pair ([`cfm::mesh::synthetic::demo_pair`], 2562
//!   vertices) from a perturbed ground-truth map: full resolution, and on 500 farthest-point or
//!   random samples, with the mean Euclidean error of each map.
//! * `heat`: heat-method geodesics on FAUST `tr_reg_000.off` of the research data folder: the
//!   factorisation, then 50 sources.
//! * `parse`: reading each mesh of the research data folder.
//! * `operators`: the descriptor-multiplication and orientation operators of the initial
//!   functional map (k = 20, 20 descriptor fields) on FAUST `tr_reg_000.off` and TOSCA
//!   `horse0.off` of the research data folder, best of 5.
//!
//! The research data folder is `$CFM_DATA_DIR`, by default `../shared/data` next to the crate;
//! `heat`, `parse` and `operators` say so and do nothing when it is absent. The CFM solve against its
//! iteration budget is `cargo bench --bench cfm_bench`, the nearest-neighbour search
//! `cargo bench --bench nn_bench`.

use std::path::PathBuf;
use std::time::Instant;

use cfm::descriptors::{multiplication_operators, orientation_operators};
use cfm::geodesic::{HeatGeodesics, HeatOptions};
use cfm::geometry::sampling::{euclidean_farthest_points, random_sample};
use cfm::mesh::{MeshOptions, TriMesh, synthetic};
use cfm::pointmap::{fmap_from_pointmap, pointmap_from_c1};
use cfm::refine::{ZoomOutOptions, zoomout, zoomout_subsampled};
use cfm::spectral::laplacian::{Laplacian, LaplacianOptions};
use cfm::spectral::{EigenOptions, eigenbasis};
use cfm::util::rng::SplitMix64;
use faer::Mat;

fn data_dir() -> Option<PathBuf> {
    let dir = match std::env::var_os("CFM_DATA_DIR") {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data"),
    };
    if dir.is_dir() {
        Some(dir)
    } else {
        println!("  research data folder {} not found (set CFM_DATA_DIR): skipped", dir.display());
        None
    }
}

fn random_mat(rng: &mut SplitMix64, r: usize, c: usize) -> Mat<f64> {
    Mat::from_fn(r, c, |_, _| rng.next_signed())
}

/// Best of `n` wall times of `f`, in seconds.
fn best_of(n: usize, mut f: impl FnMut()) -> f64 {
    (0..n)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn bench_pointmap() {
    let mut rng = SplitMix64::new(11);
    let (nx, ny, k) = (6890, 7000, 100);
    let phi = random_mat(&mut rng, nx, k);
    let psi = random_mat(&mut rng, ny, k);
    let c1 = random_mat(&mut rng, k, k);
    let best = best_of(3, || {
        std::hint::black_box(
            pointmap_from_c1(phi.as_ref(), psi.as_ref(), c1.as_ref(), None).unwrap(),
        );
    });
    let a = Mat::<f32>::from_fn(ny, k, |i, j| psi[(i, j)] as f32);
    let b = Mat::<f32>::from_fn(nx, k, |i, j| phi[(i, j)] as f32);
    let gemm = best_of(3, || {
        std::hint::black_box(&a * b.transpose());
    });
    let gemm64 = best_of(3, || {
        std::hint::black_box(psi.as_ref() * phi.transpose());
    });
    println!(
        "  pointmap_from_c1 {ny}×{nx} at k={k}: best of 3 = {:.1} ms (bare GEMM {ny}×{k}×{nx}: \
         f32 {:.1} ms, f64 {:.1} ms)",
        best * 1e3,
        gemm * 1e3,
        gemm64 * 1e3
    );
}

fn bench_zoomout() {
    let (k0, kf) = (8, 40);
    let pair = synthetic::demo_pair(4, 1);
    let opts = MeshOptions::default();
    let mx = TriMesh::try_new(pair.source.0.clone(), pair.source.1.clone(), &opts).unwrap();
    let my = TriMesh::try_new(pair.target.0.clone(), pair.target.1.clone(), &opts).unwrap();
    let basis = |m: &TriMesh| {
        let lap = Laplacian::new(m, &LaplacianOptions::default()).unwrap();
        eigenbasis(&lap, &EigenOptions { k: kf, ..Default::default() }, None).unwrap()
    };
    let (bx, by) = (basis(&mx), basis(&my));
    let (phi, psi) = (bx.eigenvectors.as_ref(), by.eigenvectors.as_ref());
    let mut c0 = fmap_from_pointmap(phi.subcols(0, k0), psi.subcols(0, k0), &by.mass, &pair.truth);
    let mut rng = SplitMix64::new(1234);
    for j in 0..k0 {
        for i in 0..k0 {
            c0[(i, j)] += 0.1 * rng.next_signed();
        }
    }
    let error = |pi: &[u32]| {
        let d = |a: [f64; 3], b: [f64; 3]| {
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        };
        let v = mx.vertices();
        pi.iter().zip(&pair.truth).map(|(&a, &b)| d(v[a as usize], v[b as usize])).sum::<f64>()
            / pi.len() as f64
    };
    let zo = ZoomOutOptions { k_final: kf, ..Default::default() };
    let never = || false;
    let n = mx.n_vertices();
    println!("  demo pair, n = {n}, ZoomOut {k0} → {kf}; mean Euclidean error of the map:");
    println!(
        "    initial map: {:.4}",
        error(&pointmap_from_c1(phi, psi, c0.as_ref(), None).unwrap())
    );
    let t = Instant::now();
    let full = zoomout(phi, psi, &by.mass, c0.as_ref(), &zo, &never).unwrap();
    println!(
        "    full resolution: {:.4}, {:.1} ms",
        error(&full.pi_yx),
        t.elapsed().as_secs_f64() * 1e3
    );
    for (name, sx, sy) in [
        (
            "500 farthest points",
            euclidean_farthest_points(mx.vertices(), 500, 0),
            euclidean_farthest_points(my.vertices(), 500, 0),
        ),
        ("500 random samples", random_sample(n, 500, 1), random_sample(my.n_vertices(), 500, 2)),
    ] {
        let t = Instant::now();
        let s = zoomout_subsampled(phi, psi, c0.as_ref(), &sx, &sy, &zo, &never).unwrap();
        let pi = cfm::pointmap::pointmap_from_c1(phi, psi, s.c1.as_ref(), None).unwrap();
        println!("    {name}: {:.4}, {:.1} ms", error(&pi), t.elapsed().as_secs_f64() * 1e3);
    }
}

fn bench_heat() {
    let Some(dir) = data_dir() else { return };
    let path = dir.join("faust/tr_reg_000.off");
    let m = cfm::mesh::read(&path, None, &MeshOptions::default())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let t = Instant::now();
    let geo = HeatGeodesics::from_mesh(&m, &HeatOptions::default()).unwrap();
    let t_build = t.elapsed().as_secs_f64();
    let sources: Vec<usize> = (0..50).map(|i| i * 137).collect();
    let t = Instant::now();
    std::hint::black_box(geo.distances_from_each(&sources).unwrap());
    let t_query = t.elapsed().as_secs_f64();
    println!(
        "  FAUST tr_reg_000 ({} vertices): build {t_build:.3} s, 50 sources {t_query:.3} s",
        m.n_vertices()
    );
}

fn bench_parse() {
    let Some(dir) = data_dir() else { return };
    for file in [
        "faust/tr_reg_000.off",
        "faust_5k_remeshed/tr_reg_001.off",
        "nonisometric_pyfm/cat-00.off",
        "tosca/horse0.off",
        "tosca/wolf0.off",
    ] {
        let path = dir.join(file);
        if !path.is_file() {
            println!("  {file}: not found");
            continue;
        }
        let mut nv = 0;
        let best = best_of(3, || {
            nv = cfm::mesh::read(&path, None, &MeshOptions::default()).unwrap().n_vertices();
        });
        println!("  {file}: {nv} vertices, parsed in {:.2} ms (best of 3)", best * 1e3);
    }
}

fn bench_operators() {
    let Some(dir) = data_dir() else { return };
    let (k, q) = (20, 20);
    for file in ["faust/tr_reg_000.off", "tosca/horse0.off"] {
        let path = dir.join(file);
        if !path.is_file() {
            println!("  {file}: not found");
            continue;
        }
        let m = cfm::mesh::read(&path, None, &MeshOptions::default()).unwrap();
        let lap = Laplacian::new(&m, &LaplacianOptions::default()).unwrap();
        let b = eigenbasis(&lap, &EigenOptions { k: k + q, ..Default::default() }, None).unwrap();
        let phi = b.eigenvectors.as_ref().subcols(0, k);
        // Smooth positive fields, as descriptors are: squares of the next eigenfunctions.
        let f = Mat::<f64>::from_fn(m.n_vertices(), q, |i, p| b.eigenvectors[(i, k + p)].powi(2));
        let faces = m.outward_orientation().faces;
        let t_mult = best_of(5, || {
            std::hint::black_box(multiplication_operators(phi, &b.mass, f.as_ref()).unwrap());
        });
        let t_orient = best_of(5, || {
            let ops = orientation_operators(m.vertices(), &faces, phi, f.as_ref(), 1.0);
            std::hint::black_box(ops.unwrap());
        });
        println!(
            "  {file} ({} vertices, k = {k}, {q} fields): multiplication {:.1} ms, \
             orientation {:.1} ms (best of 5)",
            m.n_vertices(),
            t_mult * 1e3,
            t_orient * 1e3
        );
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with("--")).collect();
    let benches: [(&str, fn()); 5] = [
        ("pointmap", bench_pointmap),
        ("zoomout", bench_zoomout),
        ("heat", bench_heat),
        ("parse", bench_parse),
        ("operators", bench_operators),
    ];
    if let Some(bad) = args.iter().find(|a| !benches.iter().any(|(n, _)| n == a)) {
        eprintln!("unknown bench '{bad}'; known: pointmap zoomout heat parse operators");
        std::process::exit(2);
    }
    for (name, f) in benches {
        if args.is_empty() || args.iter().any(|a| a == name) {
            println!("{name}:");
            f();
        }
    }
}
