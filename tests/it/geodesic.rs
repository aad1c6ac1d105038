//! Heat-method geodesics (docs/MATH.md §8.4) against closed forms, Dijkstra and invariances.

use cfm::geodesic::{
    BoundaryCondition, GeodesicError, HeatGeodesics, HeatOptions, dijkstra_edge_graph,
};
use cfm::mesh::synthetic::{self, RawMesh};
use cfm::mesh::{MeshOptions, TriMesh, read};

fn mesh(raw: &RawMesh) -> TriMesh {
    TriMesh::try_new(raw.0.clone(), raw.1.clone(), &MeshOptions::default()).unwrap()
}

fn solver(m: &TriMesh) -> HeatGeodesics {
    HeatGeodesics::from_mesh(m, &HeatOptions::default()).unwrap()
}

fn dist3(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn max_abs_err(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    sab / (saa * sbb).sqrt()
}

#[test]
fn flat_rectangle_matches_euclidean() {
    let (nx, ny) = (80, 60);
    let m = mesh(&synthetic::rectangle(2.0, 1.5, nx, ny));
    let diameter = (2.0f64 * 2.0 + 1.5 * 1.5).sqrt();
    let id = |i: usize, j: usize| j * (nx + 1) + i;
    for bc in [BoundaryCondition::Average, BoundaryCondition::Neumann] {
        let geo = HeatGeodesics::from_mesh(&m, &HeatOptions { boundary: bc, ..Default::default() })
            .unwrap();
        assert!(geo.has_boundary());
        for src in [id(30, 20), id(0, 0), id(nx, ny / 2)] {
            let d = geo.distances_from(&[src]).unwrap();
            let exact: Vec<f64> =
                m.vertices().iter().map(|&p| dist3(p, m.vertices()[src])).collect();
            let err = max_abs_err(&d, &exact) / diameter;
            let mean =
                d.iter().zip(&exact).map(|(x, y)| (x - y).abs()).sum::<f64>() / d.len() as f64;
            eprintln!("{bc:?} source {src}: max err {err:.4} of diameter, mean {mean:.2e}");
            assert!(err < 0.03, "{bc:?} source {src}: max error {err} of the diameter");
            assert_eq!(d[src], 0.0);
            assert!(d.iter().all(|&x| x >= 0.0 && x.is_finite()));
        }
    }
}

#[test]
fn unit_sphere_matches_great_circle() {
    let m = mesh(&synthetic::icosphere(4));
    let geo = solver(&m);
    assert!(!geo.has_boundary());
    let srcs = [0, 17, 1000];
    let d = geo.distances_from_each(&srcs).unwrap();
    assert_eq!((d.nrows(), d.ncols()), (m.n_vertices(), 3));
    for (l, &s) in srcs.iter().enumerate() {
        let ps = m.vertices()[s];
        let mut worst = 0.0f64;
        for (v, p) in m.vertices().iter().enumerate() {
            let dot = (p[0] * ps[0] + p[1] * ps[1] + p[2] * ps[2]).clamp(-1.0, 1.0);
            worst = worst.max((d[(v, l)] - dot.acos()).abs());
        }
        eprintln!("sphere source {s}: max err {:.4} of π", worst / std::f64::consts::PI);
        assert!(worst / std::f64::consts::PI < 0.03, "source {s}: max error {worst}");
    }
}

#[test]
fn below_dijkstra_and_correlated() {
    let torus = synthetic::torus(1.0, 0.35, 60, 24);
    // a bumpy sphere: radial noise makes the triangulation irregular
    let (mut v, f) = synthetic::icosphere(3);
    let mut rng = cfm::util::rng::SplitMix64::new(7);
    for p in &mut v {
        let r = 1.0 + 0.05 * rng.next_signed();
        *p = p.map(|x| x * r);
    }
    for raw in [torus, (v, f)] {
        let m = mesh(&raw);
        let geo = solver(&m);
        for src in [0, m.n_vertices() / 3] {
            let h = geo.distances_from(&[src]).unwrap();
            let dj = dijkstra_edge_graph(&m, src).unwrap();
            let diam = dj.iter().cloned().fold(0.0, f64::max);
            for v in 0..m.n_vertices() {
                assert!(
                    h[v] <= 1.02 * dj[v] + 0.01 * diam,
                    "vertex {v}: heat {} above Dijkstra {}",
                    h[v],
                    dj[v]
                );
            }
            let c = correlation(&h, &dj);
            assert!(c > 0.99, "correlation {c}");
        }
    }
}

#[test]
fn scale_rotation_and_permutation_invariance() {
    let raw = synthetic::torus(1.0, 0.4, 40, 16);
    let m = mesh(&raw);
    let srcs = [3, 200, 555];
    let d = solver(&m).distances_from_each(&srcs).unwrap();

    let s = 37.5;
    let scaled = mesh(&synthetic::transform(&raw, [1.0, 2.0, 3.0], 0.7, s, [5.0, -1.0, 2.0]));
    let ds = solver(&scaled).distances_from_each(&srcs).unwrap();
    for l in 0..srcs.len() {
        for v in 0..m.n_vertices() {
            assert!((ds[(v, l)] - s * d[(v, l)]).abs() <= 1e-8 * s, "scaled, vertex {v}");
        }
    }

    let (praw, perm) = synthetic::permute(&raw, 11);
    let pm = mesh(&praw);
    let psrcs: Vec<usize> = srcs.iter().map(|&s| perm[s] as usize).collect();
    let dp = solver(&pm).distances_from_each(&psrcs).unwrap();
    for l in 0..srcs.len() {
        for v in 0..m.n_vertices() {
            let got = dp[(perm[v] as usize, l)];
            assert!((got - d[(v, l)]).abs() <= 1e-9, "permuted, vertex {v}");
        }
    }
}

#[test]
fn batched_equals_single_and_multi_source_is_min_like() {
    let m = mesh(&synthetic::icosphere(3));
    let geo = solver(&m);
    let srcs = [5, 80, 300, 641];
    let all = geo.distances_from_each(&srcs).unwrap();
    for (l, &s) in srcs.iter().enumerate() {
        let one = geo.distances_from(&[s]).unwrap();
        for v in 0..m.n_vertices() {
            assert!((one[v] - all[(v, l)]).abs() <= 1e-12);
        }
    }
    // Multi-source field ≈ minimum of the single-source fields. The heat method is less
    // accurate near the cut locus between sources (the Poisson step smooths the kink), so
    // the bound on the worst vertex is loose and the mean is checked separately.
    let multi = geo.distances_from(&srcs).unwrap();
    let pi = std::f64::consts::PI;
    let (mut worst, mut mean) = (0.0f64, 0.0);
    for v in 0..m.n_vertices() {
        let mn = (0..srcs.len()).map(|l| all[(v, l)]).fold(f64::INFINITY, f64::min);
        worst = worst.max((multi[v] - mn).abs());
        mean += (multi[v] - mn).abs() / m.n_vertices() as f64;
    }
    eprintln!("multi-source vs min of singles: max {:.4}, mean {:.4} of π", worst / pi, mean / pi);
    // Against the exact great-circle distance to the nearest source (the mesh is a unit
    // icosphere up to the chordal flattening of its faces).
    let (mut em, mut es) = (0.0f64, 0.0f64);
    for (v, p) in m.vertices().iter().enumerate() {
        let exact = srcs
            .iter()
            .map(|&s| {
                let q = m.vertices()[s];
                (p[0] * q[0] + p[1] * q[1] + p[2] * q[2]).clamp(-1.0, 1.0).acos()
            })
            .fold(f64::INFINITY, f64::min);
        let mn = (0..srcs.len()).map(|l| all[(v, l)]).fold(f64::INFINITY, f64::min);
        em = em.max((multi[v] - exact).abs());
        es = es.max((mn - exact).abs());
    }
    eprintln!(
        "vs exact: multi-source max {:.4} of π, min of singles max {:.4} of π",
        em / pi,
        es / pi
    );
    assert!(es < 0.03 * pi, "min of singles: max error {es}");
    assert!(worst < 0.08 * pi && mean < 0.04 * pi, "max {worst}, mean {mean}");
    for &s in &srcs {
        assert_eq!(multi[s], 0.0);
    }
}

#[test]
fn components_are_unreachable() {
    let a = synthetic::icosphere(2);
    let b = synthetic::transform(&a, [0.0, 0.0, 1.0], 0.0, 1.0, [5.0, 0.0, 0.0]);
    let m = mesh(&synthetic::union(&a, &b));
    let na = a.0.len();
    let geo = solver(&m);
    assert_eq!(geo.n_components(), 2);
    let d = geo.distances_from_each(&[0, na + 3]).unwrap();
    for v in 0..m.n_vertices() {
        let (same, other) = if v < na { (0, 1) } else { (1, 0) };
        assert!(d[(v, same)].is_finite());
        assert_eq!(d[(v, other)], f64::INFINITY);
    }
    // Component a alone gives the same distances.
    let alone = solver(&mesh(&a)).distances_from(&[0]).unwrap();
    for v in 0..na {
        assert!((alone[v] - d[(v, 0)]).abs() < 1e-10);
    }
    // One source per component: finite everywhere.
    let both = geo.distances_from(&[0, na + 3]).unwrap();
    assert!(both.iter().all(|x| x.is_finite()));
    let dj = dijkstra_edge_graph(&m, 0).unwrap();
    assert!(dj[na..].iter().all(|x| x.is_infinite()));
}

#[test]
fn errors() {
    let m = mesh(&synthetic::icosphere(1));
    let geo = solver(&m);
    let n = m.n_vertices();
    assert_eq!(geo.distances_from(&[]), Err(GeodesicError::NoSources));
    assert_eq!(
        geo.distances_from_each(&[0, n]).unwrap_err(),
        GeodesicError::SourceOutOfRange { index: 1, vertex: n, n_vertices: n }
    );
    assert!(matches!(dijkstra_edge_graph(&m, n), Err(GeodesicError::SourceOutOfRange { .. })));
    assert!(matches!(
        HeatGeodesics::from_mesh(&m, &HeatOptions { t_coef: 0.0, ..Default::default() }),
        Err(GeodesicError::InvalidTimeCoefficient(_))
    ));
}

#[test]
fn faust_fifty_sources_agree_with_dijkstra() {
    // Timings: `cargo bench --bench kernels -- heat`.
    let test = "geodesic::faust_fifty_sources_agree_with_dijkstra";
    let Some(path) = crate::support::data_file_or_skip(test, "faust/tr_reg_000.off") else {
        return;
    };
    let m = read(&path, None, &MeshOptions::default()).unwrap();
    let geo = solver(&m);
    let srcs: Vec<usize> = (0..50).map(|i| i * 137).collect();
    let d = geo.distances_from_each(&srcs).unwrap();
    assert!(d.col(0).iter().all(|x| x.is_finite() && *x >= 0.0));
    let dj = dijkstra_edge_graph(&m, srcs[7]).unwrap();
    let h: Vec<f64> = d.col(7).iter().copied().collect();
    assert!(correlation(&h, &dj) > 0.99);
}

/// The truncated Dijkstra returns exactly the full Dijkstra's distance when it is within the
/// radius and nothing otherwise, over many pairs sharing one set of buffers.
#[test]
fn truncated_dijkstra_agrees_with_the_full_one() {
    use cfm::geodesic::EdgeGraph;
    let m = mesh(&synthetic::bumpy_torus(30, 12, 0.05, 3));
    let g = EdgeGraph::new(&m);
    let n = m.n_vertices();
    let mut rng = cfm::util::rng::SplitMix64::new(11);
    let mut pairs: Vec<(usize, usize)> = (0..200)
        .map(|_| ((rng.next_u64() % n as u64) as usize, (rng.next_u64() % n as u64) as usize))
        .collect();
    // Near pairs (vertex (u, v) of the 30×12 grid is 12 u + v: the next v, and two u and one v
    // further) and a pair from a vertex to itself.
    pairs.extend((0..100).map(|i| (i, (i + 1) % n)));
    pairs.extend((0..100).map(|i| (i, (i + 2 * 12 + 1) % n)));
    pairs.push((5, 5));
    let full: Vec<f64> = pairs.iter().map(|&(s, t)| g.distances(s)[t]).collect();
    let diam = (0..n).map(|t| g.distances(0)[t]).fold(0.0, f64::max);
    let mut hits = Vec::new();
    for radius in [0.0, 0.05 * diam, 0.2 * diam, 2.0 * diam] {
        let within = g.distances_within(&pairs, radius);
        assert_eq!(within.len(), pairs.len());
        for ((w, &d), p) in within.iter().zip(&full).zip(&pairs) {
            match w {
                Some(x) => assert!(d <= radius && (x - d).abs() <= 1e-12 * (1.0 + d), "{p:?}"),
                None => assert!(d > radius, "{p:?}: {d} within {radius}"),
            }
        }
        hits.push(within.iter().filter(|w| w.is_some()).count());
    }
    // Radius 0 keeps only the pair (5, 5); twice the diameter keeps all; between, some.
    assert_eq!(hits[0], 1);
    assert_eq!(hits[3], pairs.len());
    assert!(hits[1] > 1 && hits[1] < hits[2] && hits[2] < pairs.len(), "{hits:?}");
    assert_eq!(g.distances_within(&[(5, 5), (0, 1)], f64::NAN), vec![None, None]);
    assert_eq!(g.distances_within(&[(5, 5)], -1.0), vec![None]);
}
