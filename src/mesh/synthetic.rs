//! Synthetic meshes with known properties, for tests, benchmarks and demos.
//!
//! Every generator returns raw `(vertices, faces)` with CCW faces (outward normals on closed
//! surfaces); wrap them with [`crate::mesh::TriMesh::try_new`].

use crate::util::rng::SplitMix64;
use std::collections::HashMap;

/// Raw mesh data: positions and triangles.
pub type RawMesh = (Vec<[f64; 3]>, Vec<[u32; 3]>);

/// Icosphere of radius 1: an icosahedron subdivided `levels` times (each triangle into 4), with
/// the new vertices projected on the sphere. |V| = 10·4^levels + 2.
pub fn icosphere(levels: u32) -> RawMesh {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut v: Vec<[f64; 3]> = vec![
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ];
    let mut f: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for p in &mut v {
        *p = normalize(*p);
    }
    for _ in 0..levels {
        (v, f) = subdivide(&v, &f);
        for p in &mut v {
            *p = normalize(*p);
        }
    }
    (v, f)
}

fn normalize(p: [f64; 3]) -> [f64; 3] {
    let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    [p[0] / r, p[1] / r, p[2] / r]
}

/// Midpoint subdivision: every triangle becomes four, new vertices at edge midpoints.
/// |V'| = |V| + |E|, |F'| = 4|F|. Old vertices keep their indices.
pub fn subdivide(v: &[[f64; 3]], f: &[[u32; 3]]) -> RawMesh {
    let mut verts = v.to_vec();
    let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
    let mut faces = Vec::with_capacity(4 * f.len());
    for t in f {
        let mut m = [0u32; 3];
        for c in 0..3 {
            let a = t[c];
            let b = t[(c + 1) % 3];
            let key = (a.min(b), a.max(b));
            m[c] = *mid.entry(key).or_insert_with(|| {
                let pa = verts[a as usize];
                let pb = verts[b as usize];
                verts.push([(pa[0] + pb[0]) / 2.0, (pa[1] + pb[1]) / 2.0, (pa[2] + pb[2]) / 2.0]);
                (verts.len() - 1) as u32
            });
        }
        // m[0] on edge (t0,t1), m[1] on (t1,t2), m[2] on (t2,t0)
        faces.push([t[0], m[0], m[2]]);
        faces.push([t[1], m[1], m[0]]);
        faces.push([t[2], m[2], m[1]]);
        faces.push([m[0], m[1], m[2]]);
    }
    (verts, faces)
}

/// Flat rectangle `[0,a]×[0,b]` in the z = 0 plane, `nx × ny` cells, each split into two
/// triangles along alternating diagonals. |V| = (nx+1)(ny+1). Its Neumann eigenvalues are
/// `π²(m²/a² + n²/b²)`.
pub fn rectangle(a: f64, b: f64, nx: usize, ny: usize) -> RawMesh {
    let mut v = Vec::with_capacity((nx + 1) * (ny + 1));
    for j in 0..=ny {
        for i in 0..=nx {
            v.push([a * i as f64 / nx as f64, b * j as f64 / ny as f64, 0.0]);
        }
    }
    let id = |i: usize, j: usize| (j * (nx + 1) + i) as u32;
    let mut f = Vec::with_capacity(2 * nx * ny);
    for j in 0..ny {
        for i in 0..nx {
            let (p, q, r, s) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            if (i + j) % 2 == 0 {
                f.push([p, q, r]);
                f.push([p, r, s]);
            } else {
                f.push([p, q, s]);
                f.push([q, r, s]);
            }
        }
    }
    (v, f)
}

/// Torus with radii `big > small`, `nu × nv` quads split into triangles.
pub fn torus(big: f64, small: f64, nu: usize, nv: usize) -> RawMesh {
    let mut v = Vec::with_capacity(nu * nv);
    for i in 0..nu {
        let u = 2.0 * std::f64::consts::PI * i as f64 / nu as f64;
        for j in 0..nv {
            let w = 2.0 * std::f64::consts::PI * j as f64 / nv as f64;
            let r = big + small * w.cos();
            v.push([r * u.cos(), r * u.sin(), small * w.sin()]);
        }
    }
    let id = |i: usize, j: usize| ((i % nu) * nv + (j % nv)) as u32;
    let mut f = Vec::with_capacity(2 * nu * nv);
    for i in 0..nu {
        for j in 0..nv {
            f.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            f.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    (v, f)
}

/// A [`torus`] (radii 2 and 0.8, `nu × nv`) with an asymmetric bump and a radial ripple, so it
/// has no intrinsic or extrinsic symmetry, and each coordinate jittered by up to `±jitter`
/// (seeded by `seed`). The jitter matters for SHOT: on a perfectly regular grid many
/// neighbourhoods are exactly symmetric and the local frame's sign test ties.
pub fn bumpy_torus(nu: usize, nv: usize, jitter: f64, seed: u64) -> RawMesh {
    let (v, f) = torus(2.0, 0.8, nu, nv);
    let mut rng = SplitMix64::new(seed);
    let v = v
        .iter()
        .map(|p| {
            let s = 1.0
                + 0.25 * (-((p[0] - 2.0).powi(2) + p[1].powi(2))).exp()
                + 0.1 * (0.9 * p[1]).sin();
            let j = [0, 1, 2].map(|_| jitter * rng.next_signed());
            [p[0] * s + j[0], p[1] * s + j[1], p[2] * s + j[2]]
        })
        .collect();
    (v, f)
}

/// The mesh as OFF text (`{:e}` coordinates, which read back bit for bit).
pub fn off_text(m: &RawMesh) -> String {
    let mut s = format!("OFF\n{} {} 0\n", m.0.len(), m.1.len());
    for p in &m.0 {
        s += &format!("{:e} {:e} {:e}\n", p[0], p[1], p[2]);
    }
    for t in &m.1 {
        s += &format!("3 {} {} {}\n", t[0], t[1], t[2]);
    }
    s
}

/// Disjoint union of two meshes (the second's indices are offset).
pub fn union(a: &RawMesh, b: &RawMesh) -> RawMesh {
    let mut v = a.0.clone();
    let off = v.len() as u32;
    v.extend_from_slice(&b.0);
    let mut f = a.1.clone();
    f.extend(b.1.iter().map(|t| t.map(|i| i + off)));
    (v, f)
}

/// Applies `x ↦ s·R x + t` to every vertex, with `R` the rotation by `angle` about `axis`.
pub fn transform(m: &RawMesh, axis: [f64; 3], angle: f64, s: f64, t: [f64; 3]) -> RawMesh {
    let [x, y, z] = normalize(axis);
    let (sn, cs) = angle.sin_cos();
    let c1 = 1.0 - cs;
    let r = [
        [cs + x * x * c1, x * y * c1 - z * sn, x * z * c1 + y * sn],
        [y * x * c1 + z * sn, cs + y * y * c1, y * z * c1 - x * sn],
        [z * x * c1 - y * sn, z * y * c1 + x * sn, cs + z * z * c1],
    ];
    let v =
        m.0.iter()
            .map(|p| {
                let mut q = [0.0; 3];
                for (i, qi) in q.iter_mut().enumerate() {
                    *qi = s * (r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2]) + t[i];
                }
                q
            })
            .collect();
    (v, m.1.clone())
}

/// Renumbers the vertices by a pseudo-random permutation drawn from `seed`. Returns the new
/// mesh and `perm` with `new_vertex[perm[old]] = old_vertex`, i.e. `perm[old] = new`.
pub fn permute(m: &RawMesh, seed: u64) -> (RawMesh, Vec<u32>) {
    let n = m.0.len();
    let mut order: Vec<u32> = (0..n as u32).collect();
    let mut rng = SplitMix64::new(seed);
    for i in (1..n).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        order.swap(i, j);
    }
    // order[new] = old
    let mut perm = vec![0u32; n];
    for (new, &old) in order.iter().enumerate() {
        perm[old as usize] = new as u32;
    }
    let v = order.iter().map(|&old| m.0[old as usize]).collect();
    let f = m.1.iter().map(|t| t.map(|i| perm[i as usize])).collect();
    ((v, f), perm)
}

/// A pair of shapes with a known dense correspondence: [`demo_pair`].
#[derive(Debug, Clone)]
pub struct DemoPair {
    /// The source shape X.
    pub source: RawMesh,
    /// The target shape Y: the same shape on another triangulation, with one limb bent, and
    /// its vertices in random order.
    pub target: RawMesh,
    /// For each target vertex `y`, the source vertex `truth[y]` nearest to it on the undeformed
    /// shape (the `cfm eval` ground truth `y truth[y]`).
    pub truth: Vec<u32>,
    /// The target's vertices before the bend (same order as `target`): points of the smooth
    /// undeformed shape, i.e. the exact continuous correspondence of each target vertex on X.
    pub target_rest: Vec<[f64; 3]>,
}

/// Centre direction, height and angular width (radians) of the bumps of [`demo_shape_point`]:
/// four protrusions of different sizes, the first a limb. The centres are in general position
/// (no three on a great circle, all pairwise angles different), so the shape has no intrinsic
/// symmetry and its Laplacian no repeated eigenvalues.
const DEMO_BUMPS: [([f64; 3], f64, f64); 4] = [
    ([1.0, 0.15, 0.1], 1.1, 0.32),
    ([-0.3, 1.0, 0.35], 0.7, 0.3),
    ([-0.45, -0.5, 1.0], 0.5, 0.42),
    ([-0.2, -0.7, -1.0], 0.3, 0.28),
];

/// The point of the undeformed demo shape in the unit direction `d`: a star-shaped surface
/// `r(d)·d` over an ellipsoid of semi-axes 1.25, 1, 0.8 with the Gaussian bumps of
/// [`DEMO_BUMPS`] (height relative to the body, angular width).
fn demo_shape_point(d: [f64; 3]) -> [f64; 3] {
    let body = 1.0 / ((d[0] / 1.25).powi(2) + d[1].powi(2) + (d[2] / 0.8).powi(2)).sqrt();
    let mut r = 1.0;
    for (c, h, w) in DEMO_BUMPS {
        let c = normalize(c);
        let cos = (d[0] * c[0] + d[1] * c[1] + d[2] * c[2]).clamp(-1.0, 1.0);
        let theta = cos.acos();
        r += h * (-0.5 * (theta / w).powi(2)).exp();
    }
    let s = body * r;
    [s * d[0], s * d[1], s * d[2]]
}

/// The near-isometric deformation of the demo target: the limb (first bump) turns by 40°
/// about an axis across its base, through a joint of width 0.35 (rigid beyond it), as an arm
/// bends at the shoulder.
fn demo_bend(p: [f64; 3]) -> [f64; 3] {
    let c = normalize(DEMO_BUMPS[0].0);
    let axis = normalize(cross(c, [0.0, 0.0, 1.0]));
    let (s0, width, angle) = (1.4, 1.0, 40f64.to_radians());
    let s = p[0] * c[0] + p[1] * c[1] + p[2] * c[2];
    let t = ((s - s0) / width).clamp(0.0, 1.0);
    let a = angle * t * t * (3.0 - 2.0 * t);
    if a == 0.0 {
        return p;
    }
    // Rotation by `a` about `axis` through the pivot s0·c (Rodrigues).
    let q = [p[0] - s0 * c[0], p[1] - s0 * c[1], p[2] - s0 * c[2]];
    let (sn, cs) = a.sin_cos();
    let kxq = cross(axis, q);
    let kq = axis[0] * q[0] + axis[1] * q[1] + axis[2] * q[2];
    std::array::from_fn(|i| s0 * c[i] + q[i] * cs + kxq[i] * sn + axis[i] * kq * (1.0 - cs))
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// A uniformly random rotation matrix (from a uniformly random unit quaternion, Shoemake).
fn random_rotation(rng: &mut SplitMix64) -> [[f64; 3]; 3] {
    let u = [0, 1, 2].map(|_| 0.5 * (rng.next_signed() + 1.0));
    let tau = std::f64::consts::TAU;
    let (a, b) = ((1.0 - u[0]).sqrt(), u[0].sqrt());
    let (w, x, y, z) = (
        a * (tau * u[1]).sin(),
        a * (tau * u[1]).cos(),
        b * (tau * u[2]).sin(),
        b * (tau * u[2]).cos(),
    );
    [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ]
}

fn rotate(r: &[[f64; 3]; 3], p: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2])
}

/// Two shapes with a known correspondence that is not the identity, for demos and end-to-end
/// tests (`cfm demo`).
///
/// Both are the same asymmetric star-shaped surface (an ellipsoid with four Gaussian bumps of
/// different sizes, one of them a limb) sampled on an [`icosphere`] of `levels` subdivisions
/// (level 4: 2562 vertices): the source on the icosphere under one random rotation, the target
/// under another, so the two triangulations are unrelated. The target's limb is then bent by
/// 40° at its base (nearly isometric: the surface only stretches in the joint) and its vertices
/// are renumbered by [`permute`]. `seed` draws the two rotations and the permutation; the shape
/// does not depend on it.
///
/// The truth maps each target vertex to the source vertex whose direction on the undeformed
/// shape is nearest to its own, i.e. within about one edge length of the exact correspondence
/// ([`DemoPair::target_rest`]).
pub fn demo_pair(levels: u32, seed: u64) -> DemoPair {
    let (sphere, faces) = icosphere(levels);
    let mut rng = SplitMix64::new(seed);
    let (rx, ry) = (random_rotation(&mut rng), random_rotation(&mut rng));
    let dir_x: Vec<[f64; 3]> = sphere.iter().map(|&p| rotate(&rx, p)).collect();
    let dir_y: Vec<[f64; 3]> = sphere.iter().map(|&p| rotate(&ry, p)).collect();
    // A rotation preserves the orientation of the faces, so they stay outward.
    let source: RawMesh = (dir_x.iter().map(|&d| demo_shape_point(d)).collect(), faces.clone());
    let rest: Vec<[f64; 3]> = dir_y.iter().map(|&d| demo_shape_point(d)).collect();
    let bent: RawMesh = (rest.iter().map(|&p| demo_bend(p)).collect(), faces);
    // Nearest direction = largest dot product (a plain scan: the mesh layer has no k-d tree).
    let truth_unpermuted: Vec<u32> = dir_y
        .iter()
        .map(|d| {
            let dot = |i: usize| dir_x[i][0] * d[0] + dir_x[i][1] * d[1] + dir_x[i][2] * d[2];
            (0..dir_x.len()).max_by(|&a, &b| dot(a).total_cmp(&dot(b))).unwrap_or(0) as u32
        })
        .collect();
    let (target, perm) = permute(&bent, rng.next_u64());
    let n = perm.len();
    let (mut truth, mut target_rest) = (vec![0u32; n], vec![[0.0; 3]; n]);
    for (old, &new) in perm.iter().enumerate() {
        truth[new as usize] = truth_unpermuted[old];
        target_rest[new as usize] = rest[old];
    }
    DemoPair { source, target, truth, target_rest }
}
