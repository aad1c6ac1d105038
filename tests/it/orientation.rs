//! The orientation score of point maps (`cfm::eval::orientation`): +1 for orientation-preserving
//! maps, −1 for mirror maps, whatever the meshes' winding, numbering, pose and scale.

use cfm::eval::orientation::map_orientation;
use cfm::mesh::TriMesh;
use cfm::mesh::synthetic::{self, RawMesh};

fn trimesh(m: &RawMesh) -> TriMesh {
    TriMesh::try_new(m.0.clone(), m.1.clone(), &Default::default()).unwrap()
}

fn reversed_winding(m: &RawMesh) -> RawMesh {
    (m.0.clone(), m.1.iter().map(|&[a, b, c]| [a, c, b]).collect())
}

fn mirrored(m: &RawMesh) -> RawMesh {
    (m.0.iter().map(|&[x, y, z]| [-x, y, z]).collect(), m.1.clone())
}

#[test]
fn identity_and_moved_copies_score_one() {
    let src = synthetic::bumpy_torus(30, 12, 0.0, 0);
    let x = trimesh(&src);
    let id: Vec<u32> = (0..src.0.len() as u32).collect();
    assert_eq!(map_orientation(&x, &x, &id), 1.0);
    // A rotated, scaled, translated and renumbered copy under its true map.
    let moved = synthetic::transform(&src, [1.0, -2.0, 0.5], 2.1, 0.3, [5.0, 1.0, -2.0]);
    let (tgt, perm) = synthetic::permute(&moved, 3);
    let mut t2s = vec![0u32; src.0.len()];
    for (old, &new) in perm.iter().enumerate() {
        t2s[new as usize] = old as u32;
    }
    let y = trimesh(&tgt);
    assert_eq!(map_orientation(&x, &y, &t2s), 1.0);
    // Reversing either mesh's winding changes nothing: the outward side comes from the
    // enclosed volume's sign.
    let yr = trimesh(&reversed_winding(&tgt));
    let xr = trimesh(&reversed_winding(&src));
    assert_eq!(map_orientation(&x, &yr, &t2s), 1.0);
    assert_eq!(map_orientation(&xr, &y, &t2s), 1.0);
    assert_eq!(map_orientation(&xr, &yr, &t2s), 1.0);
}

#[test]
fn mirror_maps_score_minus_one() {
    // The mirror image of a shape, matched vertex to vertex, reverses orientation everywhere,
    // with the mirrored faces as they come (inward) or re-wound (outward).
    let src = synthetic::bumpy_torus(30, 12, 0.0, 0);
    let x = trimesh(&src);
    let id: Vec<u32> = (0..src.0.len() as u32).collect();
    let m = mirrored(&src);
    assert_eq!(map_orientation(&x, &trimesh(&m), &id), -1.0);
    assert_eq!(map_orientation(&x, &trimesh(&reversed_winding(&m)), &id), -1.0);
    // On a sphere, the reflection x → −x as a self-map of the same mesh: find each vertex's
    // mirror partner (the icosphere is symmetric under it).
    let s = synthetic::icosphere(3);
    let sm = trimesh(&s);
    let partner: Vec<u32> =
        s.0.iter()
            .map(|&[a, b, c]| {
                let q = [-a, b, c];
                let d = |p: &[f64; 3]| {
                    (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)
                };
                (0..s.0.len()).min_by(|&i, &j| d(&s.0[i]).total_cmp(&d(&s.0[j]))).unwrap() as u32
            })
            .collect();
    assert!(partner.iter().enumerate().all(|(i, &p)| {
        let [a, b, c] = s.0[i];
        let q = s.0[p as usize];
        (q[0] + a).abs() < 1e-9 && (q[1] - b).abs() < 1e-9 && (q[2] - c).abs() < 1e-9
    }));
    assert_eq!(map_orientation(&sm, &sm, &partner), -1.0);
}

#[test]
fn partial_flips_and_collapsed_maps() {
    let src = synthetic::icosphere(3);
    let x = trimesh(&src);
    let n = src.0.len();
    // Reflect only the half z > 0.3 (x → −x there): the faces inside that cap reverse,
    // the rest keep their orientation, so the score lies strictly between −1 and 1.
    let partner = |i: usize| -> usize {
        let [a, b, c] = src.0[i];
        if c <= 0.3 {
            return i;
        }
        let q = [-a, b, c];
        let d =
            |p: &[f64; 3]| (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
        (0..n).min_by(|&i, &j| d(&src.0[i]).total_cmp(&d(&src.0[j]))).unwrap()
    };
    let t2s: Vec<u32> = (0..n).map(|i| partner(i) as u32).collect();
    let s = map_orientation(&x, &x, &t2s);
    assert!(s > -0.9 && s < 0.9, "partial flip scores {s}");
    // Every image triangle degenerate: no score.
    assert!(map_orientation(&x, &x, &vec![7u32; n]).is_nan());
}

#[test]
#[should_panic(expected = "one entry per target vertex")]
fn wrong_length_panics() {
    let s = synthetic::icosphere(2);
    let x = trimesh(&s);
    map_orientation(&x, &x, &[0, 1, 2]);
}

#[test]
fn pipeline_reports_orientation_and_descriptor_eigenpairs() {
    use cfm::pipeline::{DescriptorOptions, MatchOptions, match_shapes};
    let src = synthetic::bumpy_torus(40, 16, 0.0, 0);
    let moved = synthetic::transform(&src, [0.3, -1.0, 2.0], 1.1, 0.4, [1.0, 0.0, -2.0]);
    let (tgt, perm) = synthetic::permute(&moved, 11);
    let (x, y) = (trimesh(&src), trimesh(&tgt));
    let o = MatchOptions { k: 30, k_init: 12, ..Default::default() };
    let r = match_shapes(&x, &y, &o, None).unwrap();
    let s = r.diagnostics.orientation;
    assert_eq!(s, map_orientation(&x, &y, &r.target_to_source));
    assert!(s > 0.9, "a near-exact map keeps orientation: {s}");
    // Descriptors from fewer eigenpairs still give a valid (and here still good) map; asking
    // for at least k eigenpairs is the default.
    let o_half = MatchOptions {
        descriptors: DescriptorOptions { band: Some(15), ..Default::default() },
        ..o.clone()
    };
    let rh = match_shapes(&x, &y, &o_half, None).unwrap();
    let n = src.0.len();
    let correct = (0..n).filter(|&v| rh.target_to_source[perm[v] as usize] as usize == v).count();
    assert!(correct as f64 > 0.5 * n as f64, "{correct} of {n} exact with descr_k = 15");
    let o_all = MatchOptions {
        descriptors: DescriptorOptions { band: Some(30), ..Default::default() },
        ..o.clone()
    };
    let ra = match_shapes(&x, &y, &o_all, None).unwrap();
    assert_eq!(ra.target_to_source, r.target_to_source);
    assert_eq!(ra.source_to_target, r.source_to_target);
}
