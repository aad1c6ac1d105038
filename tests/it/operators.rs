//! Invariants of the cotangent stiffness and the mass matrices (docs/MATH.md §1).

use cfm::mesh::synthetic::{self, RawMesh};
use cfm::mesh::{MeshOptions, TriMesh};
use cfm::spectral::laplacian::{Laplacian, LaplacianOptions, MassKind, OperatorError};

fn mesh(raw: RawMesh) -> TriMesh {
    TriMesh::try_new(raw.0, raw.1, &MeshOptions::default()).expect("valid synthetic mesh")
}

fn dense(lap: &Laplacian) -> Vec<Vec<f64>> {
    let n = lap.n();
    let mut d = vec![vec![0.0; n]; n];
    let s = lap.stiffness.as_ref();
    for j in 0..n {
        for (&i, &v) in s.row_idx_of_col_raw(j).iter().zip(s.val_of_col(j)) {
            d[i][j] += v;
        }
    }
    d
}

fn n_edges(faces: &[[u32; 3]]) -> usize {
    let mut e: Vec<(u32, u32)> = faces
        .iter()
        .flat_map(|f| (0..3).map(move |c| (f[c].min(f[(c + 1) % 3]), f[c].max(f[(c + 1) % 3]))))
        .collect();
    e.sort_unstable();
    e.dedup();
    e.len()
}

fn catalogue() -> Vec<(&'static str, RawMesh)> {
    let sphere = synthetic::icosphere(2);
    let (bent_v, bent_f) = synthetic::rectangle(3.0, 1.0, 12, 4);
    let bent = (bent_v.iter().map(|p| [p[0].cos(), p[0].sin(), p[1]]).collect(), bent_f);
    // three triangles sharing the edge (0, 1): a non-manifold edge
    let fan: RawMesh = (
        vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 1.0, 0.0], [0.5, -1.0, 0.2], [0.5, 0.3, 1.0]],
        vec![[0, 1, 2], [1, 0, 3], [0, 1, 4]],
    );
    vec![
        ("closed_icosphere", sphere.clone()),
        ("closed_torus", synthetic::torus(2.0, 0.7, 24, 12)),
        ("boundary_rectangle", synthetic::rectangle(2.0, 1.0, 10, 5)),
        ("boundary_bent_strip", bent),
        ("nonmanifold_fan", fan),
        (
            "two_components",
            synthetic::union(
                &sphere,
                &synthetic::transform(&sphere, [0.0, 0.0, 1.0], 0.3, 0.5, [3.0, 0.0, 0.0]),
            ),
        ),
    ]
}

#[test]
fn stiffness_is_symmetric_psd_with_zero_row_sums() {
    for (name, raw) in catalogue() {
        let m = mesh(raw);
        let lap = Laplacian::new(&m, &LaplacianOptions::default()).unwrap();
        let d = dense(&lap);
        let n = lap.n();
        let scale = (0..n).map(|i| d[i][i].abs()).fold(0.0, f64::max);
        for i in 0..n {
            assert!(d[i][i] >= 0.0, "{name}: negative diagonal at {i}");
            let row: f64 = d[i].iter().sum();
            assert!(row.abs() <= 1e-13 * scale, "{name}: row {i} sums to {row}");
            for j in 0..n {
                assert!(
                    (d[i][j] - d[j][i]).abs() <= 1e-15 * scale,
                    "{name}: asymmetric at ({i},{j})"
                );
            }
        }
        // PSD: xᵀSx ≥ 0 for a few deterministic vectors
        let mut rng = cfm::util::rng::SplitMix64::new(7);
        for _ in 0..5 {
            let x: Vec<f64> = (0..n).map(|_| rng.next_signed()).collect();
            let mut y = vec![0.0; n];
            lap.apply_stiffness(&x, &mut y);
            let q: f64 = x.iter().zip(&y).map(|(a, b)| a * b).sum();
            assert!(q >= -1e-12 * scale, "{name}: xᵀSx = {q}");
        }
        // structural nnz = |V| + 2|E|
        assert_eq!(lap.stiffness.compute_nnz(), n + 2 * n_edges(m.faces()), "{name}: nnz");
    }
}

#[test]
fn mass_sums_to_area_for_both_kinds() {
    for (name, raw) in catalogue() {
        let m = mesh(raw);
        let lumped = Laplacian::new(&m, &LaplacianOptions::default()).unwrap();
        let area: f64 = lumped.face_areas.iter().sum();
        assert!((lumped.total_area() - area).abs() <= 1e-12 * area, "{name}");
        let vor =
            Laplacian::new(&m, &LaplacianOptions { mass: MassKind::Voronoi, ..Default::default() })
                .unwrap();
        assert!((vor.total_area() - area).abs() <= 1e-12 * area, "{name}: voronoi sum");
        assert!(vor.mass.iter().all(|&a| a > 0.0), "{name}: voronoi mass positive");
    }
}

#[test]
fn right_triangle_closed_form() {
    // Right angle at vertex 0, legs of length 1: cot = 0 at 0, 1 at the other corners.
    let m = mesh((vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], vec![[0, 1, 2]]));
    let lap = Laplacian::new(&m, &LaplacianOptions::default()).unwrap();
    let d = dense(&lap);
    let want = [[1.0, -0.5, -0.5], [-0.5, 0.5, 0.0], [-0.5, 0.0, 0.5]];
    for i in 0..3 {
        for j in 0..3 {
            assert!((d[i][j] - want[i][j]).abs() < 1e-15, "S[{i}][{j}] = {}", d[i][j]);
        }
        assert!((lap.mass[i] - 1.0 / 6.0).abs() < 1e-15);
    }
    // Equilateral: Voronoi mass is one third of the area at each corner.
    let h = 3f64.sqrt() / 2.0;
    let eq = mesh((vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, h, 0.0]], vec![[0, 1, 2]]));
    let vor =
        Laplacian::new(&eq, &LaplacianOptions { mass: MassKind::Voronoi, ..Default::default() })
            .unwrap();
    for a in &vor.mass {
        assert!((a - h / 6.0).abs() < 1e-15);
    }
}

#[test]
fn scaling_leaves_stiffness_and_scales_mass() {
    let base = synthetic::torus(2.0, 0.7, 16, 8);
    let l0 = Laplacian::new(&mesh(base.clone()), &LaplacianOptions::default()).unwrap();
    for s in [1e-6, 1e6] {
        let scaled = synthetic::transform(&base, [1.0, 0.0, 0.0], 0.0, s, [0.0; 3]);
        let l1 = Laplacian::new(&mesh(scaled), &LaplacianOptions::default()).unwrap();
        let (a, b) = (dense(&l0), dense(&l1));
        for i in 0..l0.n() {
            for j in 0..l0.n() {
                assert!(
                    (a[i][j] - b[i][j]).abs() <= 1e-9 * a[i][i].abs(),
                    "S changed at ({i},{j}) for s={s}"
                );
            }
            assert!((l1.mass[i] / (s * s) - l0.mass[i]).abs() <= 1e-12 * l0.mass[i]);
        }
    }
}

#[test]
fn degenerate_face_is_an_error_unless_mollified() {
    // Face 1 is flat: its three vertices are collinear.
    let raw: RawMesh = (
        vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [2.0, 0.0, 0.0]],
        vec![[0, 1, 2], [0, 1, 3]],
    );
    let m = TriMesh::try_new(
        raw.0,
        raw.1,
        &MeshOptions { allow_degenerate: true, ..Default::default() },
    )
    .unwrap();
    let err = Laplacian::new(&m, &LaplacianOptions::default()).unwrap_err();
    assert!(matches!(err, OperatorError::DegenerateFace { face: 1, .. }), "{err:?}");
    let lap =
        Laplacian::new(&m, &LaplacianOptions { mollify: true, ..Default::default() }).unwrap();
    assert!(lap.mollify_epsilon > 0.0);
    let d = dense(&lap);
    assert!(d.iter().flatten().all(|v| v.is_finite()));
    for row in &d {
        assert!(row.iter().sum::<f64>().abs() < 1e-9);
    }
}

#[test]
fn basis_key_follows_content_and_options() {
    let raw = synthetic::torus(2.0, 0.7, 16, 8);
    let a = Laplacian::new(&mesh(raw.clone()), &LaplacianOptions::default()).unwrap();
    let b = Laplacian::new(&mesh(raw.clone()), &LaplacianOptions::default()).unwrap();
    assert_eq!(a.key, b.key);
    let v = Laplacian::new(
        &mesh(raw.clone()),
        &LaplacianOptions { mass: MassKind::Voronoi, ..Default::default() },
    )
    .unwrap();
    assert_ne!(a.key, v.key);
    let moved = synthetic::transform(&raw, [0.0, 0.0, 1.0], 0.0, 1.0, [1e-9, 0.0, 0.0]);
    let c = Laplacian::new(&mesh(moved), &LaplacianOptions::default()).unwrap();
    assert_ne!(a.key.mesh, c.key.mesh);
}
