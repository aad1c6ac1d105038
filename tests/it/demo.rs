//! `cfm demo` and its generator [`synthetic::demo_pair`].

use std::process::Command;

use cfm::eval::parse_truth;
use cfm::mesh::synthetic::{self, RawMesh};
use cfm::mesh::{MeshOptions, TriMesh};

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Every edge once per incident face, as (i, j).
fn edges(m: &RawMesh) -> impl Iterator<Item = (usize, usize)> + '_ {
    m.1.iter().flat_map(|f| (0..3).map(move |c| (f[c] as usize, f[(c + 1) % 3] as usize)))
}

#[test]
fn demo_pair_truth_is_within_one_edge_of_the_exact_correspondence() {
    let p = synthetic::demo_pair(4, 1);
    let n = 2562;
    assert_eq!(
        (p.source.0.len(), p.target.0.len(), p.truth.len(), p.target_rest.len()),
        (n, n, n, n)
    );
    for m in [&p.source, &p.target] {
        let t = TriMesh::try_new(m.0.clone(), m.1.clone(), &MeshOptions::default()).unwrap();
        let top = t.topology();
        assert_eq!((top.n_components, top.n_boundary_edges, top.n_nonmanifold_edges), (1, 0, 0));
    }
    // target_rest[y] is the exact point of target vertex y on the undeformed shape; the truth
    // picks a source vertex within one (the longest) source edge of it.
    let h = edges(&p.source).map(|(i, j)| dist(p.source.0[i], p.source.0[j])).fold(0.0, f64::max);
    for (y, &x) in p.truth.iter().enumerate() {
        let d = dist(p.source.0[x as usize], p.target_rest[y]);
        assert!(d <= h, "target vertex {y}: truth {x} is {d} from the exact point (edge {h})");
    }
    // Near-bijective: the truth reaches most source vertices, and it is not the identity.
    let mut hit = vec![false; n];
    for &x in &p.truth {
        hit[x as usize] = true;
    }
    let coverage = hit.iter().filter(|&&b| b).count() as f64 / n as f64;
    assert!(coverage > 0.85, "the truth reaches {coverage} of the source vertices");
    let fixed = p.truth.iter().enumerate().filter(|&(y, &x)| y == x as usize).count();
    assert!(fixed < n / 100, "{fixed} target vertices map to the source vertex of their index");
    // The bend is nearly isometric: edge lengths change by about 1 % on average.
    let rest: RawMesh = (p.target_rest.clone(), p.target.1.clone());
    let (mut sum, mut count) = (0.0, 0);
    for (i, j) in edges(&rest) {
        sum += (dist(p.target.0[i], p.target.0[j]) / dist(rest.0[i], rest.0[j]) - 1.0).abs();
        count += 1;
    }
    let strain = sum / count as f64;
    assert!(strain < 0.02, "mean relative edge-length change {strain}");
    assert!(strain > 0.002, "the target is not deformed (mean strain {strain})");
    // Deterministic in the seed; another seed gives another triangulation of the same shape.
    assert_eq!(synthetic::demo_pair(4, 1).target, p.target);
    assert_ne!(synthetic::demo_pair(4, 2).source, p.source);
}

/// Upper bound on the demo's mean geodesic error / √area asserted below (measured 0.016 with
/// the default seed; the truth's own discretisation contributes about half an edge, 0.01).
const DEMO_MEAN_ERROR_BOUND: f64 = 0.04;

#[test]
fn cfm_demo_writes_the_pair_and_matches_it() {
    let dir = std::env::temp_dir().join(format!("cfm-demo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out =
        Command::new(env!("CARGO_BIN_EXE_cfm")).args(["demo", "--out"]).arg(&dir).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let opts = MeshOptions::default();
    let src = cfm::mesh::read(&dir.join("source.off"), None, &opts).unwrap();
    let tgt = cfm::mesh::read(&dir.join("target.off"), None, &opts).unwrap();
    assert_eq!((src.n_vertices(), tgt.n_vertices()), (2562, 2562));
    let text = std::fs::read_to_string(dir.join("truth.txt")).unwrap();
    let truth = parse_truth(&text, tgt.n_vertices(), src.n_vertices()).unwrap();
    let expect = synthetic::demo_pair(4, 1).truth;
    assert_eq!(truth, expect.iter().enumerate().map(|(y, &x)| (y, x as usize)).collect::<Vec<_>>());
    let value = |label: &str| -> f64 {
        let line = stdout.lines().find(|l| l.contains(label)).unwrap_or_else(|| {
            panic!("no '{label}' line in the output:\n{stdout}");
        });
        line.rsplit(':').next().unwrap().trim().trim_end_matches('%').trim().parse().unwrap()
    };
    let mean = value("mean geodesic error / sqrt(area)");
    let within = value("target vertices within 0.05");
    println!("cfm demo: mean error {mean}, {within} % within 0.05");
    assert!(mean < DEMO_MEAN_ERROR_BOUND, "mean error {mean}\n{stdout}");
    assert!(within > 90.0, "{within} % within 0.05\n{stdout}");
    std::fs::remove_dir_all(&dir).unwrap();
}
