//! SHOT descriptors: shape, normalisation, invariance to rigid motion, scale and vertex order,
//! sensitivity to reflection, and agreement with a hand-computed frame on a plane.

use cfm::descriptors::shot::{ShotError, ShotOptions, shot, vertex_normals};
use cfm::mesh::synthetic::{self, RawMesh};
use cfm::mesh::{MeshOptions, TriMesh};

fn mesh(m: &RawMesh) -> TriMesh {
    TriMesh::try_new(m.0.clone(), m.1.clone(), &MeshOptions::default()).unwrap()
}

/// A torus with an asymmetric bump and jittered vertices, fine enough for SHOT
/// neighbourhoods. The jitter matters: on a perfectly regular grid many neighbourhoods are
/// exactly symmetric, the frame's sign test ties (exactly half the neighbours on each side) and
/// rounding decides the sign, as it would for any SHOT implementation.
fn bumpy() -> RawMesh {
    synthetic::bumpy_torus(60, 24, 0.01, 5)
}

fn max_row_diff(a: &faer::Mat<f64>, ra: usize, b: &faer::Mat<f64>, rb: usize) -> f64 {
    (0..a.ncols()).map(|j| (a[(ra, j)] - b[(rb, j)]).abs()).fold(0.0, f64::max)
}

#[test]
fn lengths_and_unit_norm() {
    let m = mesh(&bumpy());
    for (bins, len) in [(9, 320), (10, 352)] {
        let opts = ShotOptions { bins, radius_rel: 0.1, ..Default::default() };
        assert_eq!(opts.len(), len);
        let d = shot(&m, &opts).unwrap();
        assert_eq!(d.shape(), (m.n_vertices(), len));
        for i in 0..d.nrows() {
            let n2: f64 = (0..len).map(|j| d[(i, j)] * d[(i, j)]).sum();
            assert!((n2 - 1.0).abs() < 1e-12, "row {i} norm² {n2}");
            assert!((0..len).all(|j| d[(i, j)] >= 0.0));
        }
    }
}

#[test]
fn invariant_to_rigid_motion_scale_and_vertex_order() {
    let raw = bumpy();
    let opts = ShotOptions { radius_rel: 0.1, ..Default::default() };
    let d0 = shot(&mesh(&raw), &opts).unwrap();
    let moved = synthetic::transform(&raw, [0.3, -1.0, 0.5], 1.1, 7.5, [3.0, -2.0, 10.0]);
    let (perm_mesh, perm) = synthetic::permute(&moved, 11);
    let d1 = shot(&mesh(&perm_mesh), &opts).unwrap();
    let mut worst = 0.0f64;
    let mut bad = 0;
    for old in 0..raw.0.len() {
        let d = max_row_diff(&d0, old, &d1, perm[old] as usize);
        bad += usize::from(d > 1e-6);
        worst = worst.max(d);
    }
    println!("{bad} rows differ by more than 1e-6");
    // Only rounding differs; a neighbour exactly on a bin border may move by one bin, which
    // the interpolation makes a continuous (tiny) change.
    assert!(worst < 1e-6, "largest entry difference {worst}");
}

#[test]
fn a_mirror_image_has_different_descriptors() {
    let raw = bumpy();
    let opts = ShotOptions { radius_rel: 0.1, ..Default::default() };
    let d0 = shot(&mesh(&raw), &opts).unwrap();
    // Reflect x → −x and reverse the winding to keep outward normals.
    let v: Vec<[f64; 3]> = raw.0.iter().map(|p| [-p[0], p[1], p[2]]).collect();
    let f: Vec<[u32; 3]> = raw.1.iter().map(|t| [t[0], t[2], t[1]]).collect();
    let d1 = shot(&mesh(&(v, f)), &opts).unwrap();
    let mean: f64 =
        (0..raw.0.len()).map(|i| max_row_diff(&d0, i, &d1, i)).sum::<f64>() / raw.0.len() as f64;
    assert!(mean > 1e-2, "mirror changed descriptors by only {mean}");
}

#[test]
fn flat_grid_votes_in_the_top_cosine_bin_only() {
    // On a plane every normal is ±z_p: every neighbour's cosine is ±1, i.e. bin 0 or nb.
    let (v, f) = synthetic::rectangle(1.0, 1.0, 30, 30);
    let m = mesh(&(v, f));
    let normals = vertex_normals(&m);
    assert!(normals.iter().all(|n| (n[2].abs() - 1.0).abs() < 1e-12));
    let opts = ShotOptions { radius_rel: 0.15, ..Default::default() };
    let d = shot(&m, &opts).unwrap();
    let bins = opts.bins + 1;
    // An interior vertex (full disc of neighbours).
    let centre = 15 * 31 + 15;
    for vol in 0..32 {
        for b in 1..opts.bins {
            // Interior cosine bins only get the wrap-around neighbour vote of bins 0/nb,
            // which is zero when cos = ±1 exactly (offset 0).
            assert!(d[(centre, vol * bins + b)].abs() < 1e-12, "volume {vol} bin {b}");
        }
    }
}

#[test]
fn bad_options_are_errors() {
    let m = mesh(&bumpy());
    let e = shot(&m, &ShotOptions { radius_rel: 0.0, ..Default::default() }).unwrap_err();
    assert!(matches!(e, ShotError::InvalidOption { field: "radius_rel", .. }));
    let e = shot(&m, &ShotOptions { radius_rel: f64::NAN, ..Default::default() }).unwrap_err();
    assert!(matches!(e, ShotError::InvalidOption { field: "radius_rel", .. }));
    let e = shot(&m, &ShotOptions { bins: 0, ..Default::default() }).unwrap_err();
    assert!(matches!(e, ShotError::InvalidOption { field: "bins", .. }));
}

#[test]
fn tiny_radius_gives_zero_rows_not_nan() {
    let m = mesh(&bumpy());
    let d = shot(&m, &ShotOptions { radius_rel: 1e-6, ..Default::default() }).unwrap();
    for i in 0..d.nrows() {
        for j in 0..d.ncols() {
            assert_eq!(d[(i, j)], 0.0);
        }
    }
}
