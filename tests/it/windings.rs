//! Consistent outward windings (`cfm::mesh::orient`) and what depends on them: the orientation
//! score, SHOT's normals and the pipeline's orientation term see the same faces whatever the
//! files' windings (mixed, inverted, per component).

use cfm::descriptors::shot::{ShotOptions, shot};
use cfm::eval::orientation::{map_orientation, outward_normals};
use cfm::mesh::synthetic::{self, RawMesh};
use cfm::mesh::{TriMesh, orient_outward};
use cfm::util::rng::SplitMix64;

fn trimesh(m: &RawMesh) -> TriMesh {
    TriMesh::try_new(m.0.clone(), m.1.clone(), &Default::default()).unwrap()
}

fn rewind(t: [u32; 3]) -> [u32; 3] {
    [t[0], t[2], t[1]]
}

/// `m` with a pseudo-random half of its faces rewound: the new mesh and how many were.
fn half_rewound(m: &RawMesh, seed: u64) -> (RawMesh, usize) {
    let mut rng = SplitMix64::new(seed);
    let mut count = 0;
    let f =
        m.1.iter()
            .map(|&t| {
                if rng.next_u64() & 1 == 1 {
                    count += 1;
                    rewind(t)
                } else {
                    t
                }
            })
            .collect();
    ((m.0.clone(), f), count)
}

fn all_rewound(m: &RawMesh) -> RawMesh {
    (m.0.clone(), m.1.iter().map(|&t| rewind(t)).collect())
}

fn identity(n: usize) -> Vec<u32> {
    (0..n as u32).collect()
}

/// The faces of `m` whose three corners satisfy `keep`, with the vertices renumbered in order.
fn sub_surface(m: &RawMesh, keep: impl Fn([f64; 3]) -> bool) -> RawMesh {
    let faces: Vec<[u32; 3]> =
        m.1.iter().copied().filter(|t| t.iter().all(|&i| keep(m.0[i as usize]))).collect();
    let mut new = vec![u32::MAX; m.0.len()];
    let mut v = Vec::new();
    for t in &faces {
        for &i in t {
            if new[i as usize] == u32::MAX {
                new[i as usize] = v.len() as u32;
                v.push(m.0[i as usize]);
            }
        }
    }
    (v, faces.iter().map(|t| t.map(|i| new[i as usize])).collect())
}

/// The vertex at `[−x, y, z]` of every vertex (the shape must be symmetric under x → −x).
fn mirror_partner(v: &[[f64; 3]]) -> Vec<u32> {
    v.iter()
        .map(|&[a, b, c]| {
            let d = |p: &[f64; 3]| (p[0] + a).powi(2) + (p[1] - b).powi(2) + (p[2] - c).powi(2);
            let j = (0..v.len()).min_by(|&i, &j| d(&v[i]).total_cmp(&d(&v[j]))).unwrap();
            assert!(d(&v[j]) < 1e-18, "the shape is not symmetric under x → −x");
            j as u32
        })
        .collect()
}

fn face_normal(v: &[[f64; 3]], t: [u32; 3]) -> [f64; 3] {
    let [a, b, c] = t.map(|i| v[i as usize]);
    let (e, f) = ([b[0] - a[0], b[1] - a[1], b[2] - a[2]], [c[0] - a[0], c[1] - a[1], c[2] - a[2]]);
    [e[1] * f[2] - e[2] * f[1], e[2] * f[0] - e[0] * f[2], e[0] * f[1] - e[1] * f[0]]
}

/// Whether every face normal of `faces` points away from `centre` (a star-shaped piece).
fn all_point_away(v: &[[f64; 3]], faces: &[[u32; 3]], centre: [f64; 3]) -> bool {
    faces.iter().all(|&t| {
        let n = face_normal(v, t);
        let m = t.map(|i| v[i as usize]);
        let r = [0, 1, 2].map(|d| (m[0][d] + m[1][d] + m[2][d]) / 3.0 - centre[d]);
        n[0] * r[0] + n[1] * r[1] + n[2] * r[2] > 0.0
    })
}

#[test]
fn a_half_rewound_sphere_is_restored_and_scores_one() {
    let s = synthetic::icosphere(3);
    let (broken, count) = half_rewound(&s, 7);
    assert!(count > s.1.len() / 3 && count < 2 * s.1.len() / 3, "{count} rewound");
    assert!(!all_point_away(&broken.0, &broken.1, [0.0; 3]));
    let o = orient_outward(&broken.0, &broken.1);
    assert_eq!(o.faces, s.1, "every face back to its outward winding");
    assert_eq!((o.flipped, o.components, o.non_orientable, o.undecided), (count, 1, 0, 0));
    assert!(all_point_away(&broken.0, &o.faces, [0.0; 3]));
    let rewound_faces: Vec<usize> = (0..s.1.len()).filter(|&t| broken.1[t] != s.1[t]).collect();
    let reported: Vec<usize> = (0..s.1.len()).filter(|&t| o.rewound[t]).collect();
    assert_eq!(reported, rewound_faces);

    let (x, xb) = (trimesh(&s), trimesh(&broken));
    assert_eq!(xb.outward_orientation(), o);
    let id = identity(s.0.len());
    for (a, b) in [(&x, &xb), (&xb, &x), (&xb, &xb)] {
        assert!((map_orientation(a, b, &id) - 1.0).abs() < 1e-12);
    }
    // Outward vertex normals: radial, the same as the intact sphere's.
    let n = outward_normals(&xb);
    assert_eq!(n, outward_normals(&x));
    assert!(n.iter().zip(&s.0).all(|(n, p)| n[0] * p[0] + n[1] * p[1] + n[2] * p[2] > 0.99));
    // The reflection x → −x as a self-map reverses every image triangle.
    let partner = mirror_partner(&s.0);
    assert!((map_orientation(&xb, &xb, &partner) + 1.0).abs() < 1e-12);
    assert!((map_orientation(&x, &xb, &partner) + 1.0).abs() < 1e-12);
}

#[test]
fn a_half_rewound_torus_is_restored() {
    let t = synthetic::bumpy_torus(30, 12, 0.0, 0);
    let (broken, count) = half_rewound(&t, 3);
    let o = orient_outward(&broken.0, &broken.1);
    assert_eq!(o.faces, t.1);
    assert_eq!((o.flipped, o.components, o.non_orientable), (count, 1, 0));
    // Inverted and mixed at once: the reversed torus with a half rewound back.
    let (inverted, _) = half_rewound(&all_rewound(&t), 4);
    assert_eq!(orient_outward(&inverted.0, &inverted.1).faces, t.1);
    let (x, y) = (trimesh(&t), trimesh(&inverted));
    assert_eq!(map_orientation(&x, &y, &identity(t.0.len())), 1.0);
}

#[test]
fn open_surfaces_with_all_faces_inverted_find_their_outward_side() {
    let s = synthetic::icosphere(3);
    // A sphere without its bottom cap, and a hemisphere (rim on z = 0).
    for (name, keep_above) in [("capped sphere", -0.6), ("hemisphere", -1e-9)] {
        let open = sub_surface(&s, |p| p[2] > keep_above);
        assert!(open.1.len() < s.1.len());
        let topo = trimesh(&open).topology();
        assert!(topo.n_boundary_edges > 0, "{name} is open");
        let inverted = all_rewound(&open);
        let o = orient_outward(&inverted.0, &inverted.1);
        assert_eq!(o.faces, open.1, "{name}");
        assert_eq!((o.flipped, o.components, o.undecided), (open.1.len(), 1, 0), "{name}");
        // Also when only half of them are inverted.
        let (mixed, _) = half_rewound(&open, 9);
        assert_eq!(orient_outward(&mixed.0, &mixed.1).faces, open.1, "{name}");

        let (x, xi, xm) = (trimesh(&open), trimesh(&inverted), trimesh(&mixed));
        let id = identity(open.0.len());
        for (a, b) in [(&x, &xi), (&xi, &xi), (&xm, &xi), (&xi, &xm)] {
            assert!((map_orientation(a, b, &id) - 1.0).abs() < 1e-12, "{name}");
        }
        let partner = mirror_partner(&open.0);
        assert!((map_orientation(&xi, &xm, &partner) + 1.0).abs() < 1e-12, "{name}");
    }
}

#[test]
fn flat_pieces_keep_the_first_faces_winding() {
    // A flat rectangle has zero signed volume: the tie keeps face 0 as given.
    let r = synthetic::rectangle(2.0, 1.0, 8, 4);
    let (mixed, _) = half_rewound(&r, 1);
    let o = orient_outward(&mixed.0, &mixed.1);
    assert_eq!(o.undecided, 1);
    let expected = if mixed.1[0] == r.1[0] { r.1.clone() } else { all_rewound(&r).1 };
    assert_eq!(o.faces, expected);
}

#[test]
fn two_components_wound_oppositely_are_both_fixed() {
    let sphere = synthetic::icosphere(2);
    let torus = synthetic::transform(
        &synthetic::torus(2.0, 0.7, 24, 10),
        [1.0, 1.0, 0.0],
        0.7,
        1.5,
        [8.0, -3.0, 1.0],
    );
    let both = synthetic::union(&sphere, &torus);
    let ns = sphere.1.len();
    // The sphere as generated (outward), the torus inverted; then the other way round, mixed.
    let a = synthetic::union(&sphere, &all_rewound(&torus));
    let b = synthetic::union(&half_rewound(&all_rewound(&sphere), 2).0, &half_rewound(&torus, 5).0);
    for (name, m) in [("torus inverted", &a), ("sphere inverted, both mixed", &b)] {
        let o = orient_outward(&m.0, &m.1);
        assert_eq!(o.faces, both.1, "{name}");
        assert_eq!(o.components, 2, "{name}");
        assert!(o.component_of_face[..ns].iter().all(|&c| c == 0), "{name}");
        assert!(o.component_of_face[ns..].iter().all(|&c| c == 1), "{name}");
        let (x, y) = (trimesh(&both), trimesh(m));
        let id = identity(both.0.len());
        assert!((map_orientation(&x, &y, &id) - 1.0).abs() < 1e-12, "{name}");
        assert!((map_orientation(&y, &y, &id) - 1.0).abs() < 1e-12, "{name}");
    }
}

#[test]
fn non_manifold_edges_are_skipped_without_panicking() {
    // A sphere with a fin: one more triangle on an existing edge, which now has three faces.
    let s = synthetic::icosphere(2);
    let [p, q, _] = s.1[0];
    let mid = |i: u32| s.0[i as usize];
    let (a, b) = (mid(p), mid(q));
    let tip = [(a[0] + b[0]) * 1.5, (a[1] + b[1]) * 1.5, (a[2] + b[2]) * 1.5];
    let mut fin = s.clone();
    fin.0.push(tip);
    fin.1.push([p, q, (fin.0.len() - 1) as u32]);
    let fin_mesh = trimesh(&fin);
    assert_eq!(fin_mesh.topology().n_nonmanifold_edges, 1);
    let (broken, _) = half_rewound(&fin, 11);
    let o = orient_outward(&broken.0, &broken.1);
    assert_eq!(o.components, 2, "the fin is cut off at the non-manifold edge");
    assert_eq!(o.faces[..s.1.len()], s.1[..], "the sphere is still restored");
    // Only the fin (its own component, flat) may come out either way.
    assert!(map_orientation(&trimesh(&broken), &fin_mesh, &identity(fin.0.len())) > 0.8);

    // Three triangles on one edge (an open book): three components, no propagation.
    let v = vec![
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 1.0],
        [1.0, 0.0, 0.5],
        [-0.5, 0.8, 0.5],
        [-0.5, -0.8, 0.5],
    ];
    let f = vec![[0, 1, 2], [1, 0, 3], [0, 1, 4]];
    let book = trimesh(&(v, f));
    let o = book.outward_orientation();
    assert_eq!(o.components, 3);
    assert_eq!(o.component_of_face, vec![0, 1, 2]);
    assert_eq!(o.faces.len(), 3);
    assert!(map_orientation(&book, &book, &identity(5)).abs() <= 1.0);
}

/// A strip of `n` quads around the z axis, two triangles each; with `twist` a Möbius strip
/// (the strip comes back upside down across the seam), else a cylindrical band (outward).
fn strip(n: usize, twist: bool) -> RawMesh {
    let vertex = |i: usize, j: usize| -> [f64; 3] {
        let u = 2.0 * std::f64::consts::PI * i as f64 / n as f64;
        let w = (j as f64 - 0.5) * 0.6;
        if twist {
            let r = 1.0 + w * (u / 2.0).cos();
            [r * u.cos(), r * u.sin(), w * (u / 2.0).sin()]
        } else {
            [u.cos(), u.sin(), w]
        }
    };
    let v: Vec<[f64; 3]> = (0..n).flat_map(|i| [vertex(i, 0), vertex(i, 1)]).collect();
    let id = |i: usize, j: usize| (2 * i + j) as u32;
    let mut f = Vec::new();
    for i in 0..n {
        let (k, s) = if i + 1 == n { (0, usize::from(twist)) } else { (i + 1, 0) };
        let (p, q, r, t) = (id(i, 0), id(k, s), id(k, 1 - s), id(i, 1));
        f.push([p, q, r]);
        f.push([p, r, t]);
    }
    (v, f)
}

#[test]
fn a_moebius_strip_is_reported_non_orientable() {
    let n = 24;
    let mobius = strip(n, true);
    let m = trimesh(&mobius);
    assert_eq!(m.topology().n_boundary_edges, 2 * n);
    let o = m.outward_orientation();
    assert_eq!((o.components, o.non_orientable), (1, 1));
    assert_eq!(o.faces.len(), mobius.1.len());
    let s = map_orientation(&m, &m, &identity(mobius.0.len()));
    assert!(s.is_finite() && s.abs() <= 1.0);
    // The band without the half twist is orientable, open, and found outward from any winding.
    let band = strip(n, false);
    let (mixed, _) = half_rewound(&all_rewound(&band), 8);
    let o = orient_outward(&mixed.0, &mixed.1);
    assert_eq!((o.components, o.non_orientable, o.undecided), (1, 0, 0));
    assert_eq!(o.faces, band.1);
    assert!(all_point_away(&band.0, &o.faces, [0.0, 0.0, 0.0]));
}

#[test]
fn shot_does_not_depend_on_the_windings() {
    let t = synthetic::bumpy_torus(40, 16, 0.01, 5);
    let opts = ShotOptions { radius_rel: 0.15, threads: 1, ..Default::default() };
    let d = shot(&trimesh(&t), &opts).unwrap();
    let (mixed, _) = half_rewound(&t, 6);
    assert_eq!(shot(&trimesh(&mixed), &opts).unwrap(), d);
    assert_eq!(shot(&trimesh(&all_rewound(&t)), &opts).unwrap(), d);
}

#[test]
fn the_pipeline_matches_a_target_with_mixed_windings() {
    use cfm::pipeline::{MatchOptions, match_shapes};
    let src = synthetic::bumpy_torus(40, 16, 0.0, 0);
    let moved = synthetic::transform(&src, [0.3, -1.0, 2.0], 1.1, 0.4, [1.0, 0.0, -2.0]);
    let (tgt, perm) = synthetic::permute(&moved, 11);
    let (mixed, _) = half_rewound(&tgt, 12);
    let (x, y) = (trimesh(&src), trimesh(&mixed));
    let o = MatchOptions { k: 30, k_init: 12, retry_below: None, ..Default::default() };
    let r = match_shapes(&x, &y, &o, None).unwrap();
    let s = r.diagnostics.orientation;
    assert_eq!(s, map_orientation(&x, &trimesh(&tgt), &r.target_to_source));
    assert!(s > 0.9, "a near-exact map keeps orientation: {s}");
    let n = src.0.len();
    let correct = (0..n).filter(|&v| r.target_to_source[perm[v] as usize] as usize == v).count();
    assert!(correct as f64 > 0.5 * n as f64, "{correct} of {n} exact");
}
