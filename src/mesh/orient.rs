//! Consistent, outward face windings: [`orient_outward`] and [`TriMesh::outward_orientation`].
//!
//! A face `[a, b, c]` has the normal `(b − a) × (c − a)`; files do not always agree on which
//! way that points. Scans and hand-edited files may list some triangles clockwise and others
//! counter-clockwise, open surfaces (TOSCA's cats and dogs, scans with holes) have no inside,
//! and a file may hold several components. Everything that needs an outward side (the
//! orientation score of [`crate::eval::orientation`], the orientation operators of the FM
//! energy, SHOT's normals) takes the faces from here instead of from the file.
//!
//! # Method
//!
//! 1. **Components.** Two faces are neighbours when they share an edge used by exactly these
//!    two faces (a manifold edge). Boundary edges (one face) and non-manifold edges (three or
//!    more faces) do not connect faces, so a surface is cut at its non-manifold edges, and two
//!    surfaces touching at a single vertex are two components. This is finer than
//!    [`TriMesh::components`], which connects through vertices.
//! 2. **Consistent winding.** A breadth-first search from the lowest-numbered face of each
//!    component (kept as the file has it) rewinds each neighbour so that it traverses the
//!    shared edge `(u, v)` as `(v, u)`. A component where the search meets a face that would
//!    need both windings (a Möbius strip, a Klein bottle) is *non-orientable*: the first
//!    winding the search gave each face is kept, and the component is counted in
//!    [`ConsistentOrientation::non_orientable`].
//! 3. **Outward side.** Per component, with `c` the mean of the component's vertices, the
//!    signed volume `V = Σ_t (a − c)·((b − c) × (d − c))` over its faces `t = [a, b, d]`
//!    (six times the volume of the cones from `c` over the faces). `V < 0` rewinds the whole
//!    component. For a closed component `V` does not depend on `c` and is positive exactly
//!    when the normals point out of the enclosed volume. For an open one it still picks the
//!    side the surface bulges toward: the normals of a dome point away from the centre of its
//!    vertices, i.e. to its convex side. **Ties:** `V = 0` (a flat piece, or perfectly
//!    balanced saddle), or `V` not finite, keeps the winding of the component's first face;
//!    such components are counted in [`ConsistentOrientation::undecided`].
//!
//! A face is rewound by swapping its last two corners: `[a, b, c]` becomes `[a, c, b]`, so its
//! first corner stays. Faces that need no change are returned as given: for a mesh whose
//! windings are consistent and whose volume is positive the output faces equal the input
//! bit for bit. Cost: one sort of the 3|F| face edges, then O(|F|).

use super::TriMesh;

/// The answer of [`orient_outward`]: every face wound consistently within its component and,
/// per component, outward (see the module docs).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConsistentOrientation {
    /// |F| triangles, `faces[t]` the input face `t` as given or rewound to `[a, c, b]`, so that
    /// `(b − a) × (c − a)` points outward.
    pub faces: Vec<[u32; 3]>,
    /// |F| flags: `true` where face `t` was rewound.
    pub rewound: Vec<bool>,
    /// Number of rewound faces (`true` entries of [`rewound`](Self::rewound)).
    pub flipped: usize,
    /// |F| labels in `0..components`: the component of every face (faces connected through
    /// manifold edges), numbered in order of their lowest face index.
    pub component_of_face: Vec<u32>,
    /// Number of components.
    pub components: usize,
    /// Components that cannot be wound consistently (they keep the search's first choice).
    pub non_orientable: usize,
    /// Components whose signed volume is zero or not finite (they keep their first face's
    /// winding).
    pub undecided: usize,
}

impl TriMesh {
    /// The faces wound consistently per component and outward: [`orient_outward`] of this
    /// mesh.
    pub fn outward_orientation(&self) -> ConsistentOrientation {
        orient_outward(self.vertices(), self.faces())
    }
}

/// Consistent, outward windings of a triangle list (module docs): `vertices` |V| positions,
/// `faces` |F| triangles of indices into `vertices`. A face that repeats a vertex is accepted
/// (its degenerate edge connects nothing); non-manifold edges are skipped.
///
/// # Panics
/// If a face refers to a vertex out of range (a validated [`TriMesh`] never does).
pub fn orient_outward(vertices: &[[f64; 3]], faces: &[[u32; 3]]) -> ConsistentOrientation {
    let m = faces.len();
    let neighbours = manifold_neighbours(faces);

    // Breadth-first search per component: `flip[t]` relative to the file's winding.
    const UNSEEN: u32 = u32::MAX;
    let mut component_of_face = vec![UNSEEN; m];
    let mut flip = vec![false; m];
    let mut order: Vec<u32> = Vec::with_capacity(m);
    let mut starts: Vec<usize> = Vec::new();
    let mut non_orientable = 0;
    for seed in 0..m {
        if component_of_face[seed] != UNSEEN {
            continue;
        }
        let label = starts.len() as u32;
        starts.push(order.len());
        component_of_face[seed] = label;
        order.push(seed as u32);
        let mut head = order.len() - 1;
        let mut conflict = false;
        while head < order.len() {
            let t = order[head] as usize;
            head += 1;
            for &(u, opposite) in &neighbours[t] {
                if u == NONE {
                    continue;
                }
                // Same traversal direction of the shared edge: the windings differ.
                let want = flip[t] ^ !opposite;
                let u = u as usize;
                if component_of_face[u] == UNSEEN {
                    component_of_face[u] = label;
                    flip[u] = want;
                    order.push(u as u32);
                } else if flip[u] != want {
                    conflict = true;
                }
            }
        }
        if conflict {
            non_orientable += 1;
        }
    }
    starts.push(order.len());

    // Outward side per component.
    let mut undecided = 0;
    let mut stamp = vec![UNSEEN; vertices.len()];
    for (label, w) in starts.windows(2).enumerate() {
        let members = &order[w[0]..w[1]];
        let mut c = [0.0f64; 3];
        let mut count = 0usize;
        for &t in members {
            for &v in &faces[t as usize] {
                if stamp[v as usize] != label as u32 {
                    stamp[v as usize] = label as u32;
                    let p = vertices[v as usize];
                    c = [c[0] + p[0], c[1] + p[1], c[2] + p[2]];
                    count += 1;
                }
            }
        }
        let n = count.max(1) as f64;
        let c = c.map(|x| x / n);
        let mut vol = 0.0;
        for &t in members {
            let [a, b, d] = wound(faces[t as usize], flip[t as usize]);
            let r = |v: u32| {
                let p = vertices[v as usize];
                [p[0] - c[0], p[1] - c[1], p[2] - c[2]]
            };
            vol += triple(r(a), r(b), r(d));
        }
        if vol < 0.0 {
            for &t in members {
                flip[t as usize] = !flip[t as usize];
            }
        } else if !(vol > 0.0) {
            undecided += 1;
        }
    }

    let faces_out = faces.iter().zip(&flip).map(|(&f, &s)| wound(f, s)).collect();
    ConsistentOrientation {
        faces: faces_out,
        flipped: flip.iter().filter(|&&s| s).count(),
        rewound: flip,
        component_of_face,
        components: starts.len() - 1,
        non_orientable,
        undecided,
    }
}

/// No neighbour across this edge.
const NONE: u32 = u32::MAX;

/// Per face, across each of its three edges `(f[i], f[i+1])`: the face on the other side of a
/// manifold edge (or [`NONE`]) and whether it traverses the edge the opposite way.
fn manifold_neighbours(faces: &[[u32; 3]]) -> Vec<[(u32, bool); 3]> {
    // (min, max, face, corner, forward = traversed min → max), sorted by the edge.
    let mut half: Vec<(u32, u32, u32, u8, bool)> = Vec::with_capacity(3 * faces.len());
    for (t, f) in faces.iter().enumerate() {
        for i in 0..3 {
            let (u, v) = (f[i], f[(i + 1) % 3]);
            if u != v {
                half.push((u.min(v), u.max(v), t as u32, i as u8, u < v));
            }
        }
    }
    half.sort_unstable_by_key(|h| (h.0, h.1));
    let mut out = vec![[(NONE, false); 3]; faces.len()];
    for run in half.chunk_by(|x, y| (x.0, x.1) == (y.0, y.1)) {
        if let [p, q] = run {
            if p.2 == q.2 {
                continue;
            }
            let opposite = p.4 != q.4;
            out[p.2 as usize][p.3 as usize] = (q.2, opposite);
            out[q.2 as usize][q.3 as usize] = (p.2, opposite);
        }
    }
    out
}

fn wound(f: [u32; 3], flip: bool) -> [u32; 3] {
    if flip { [f[0], f[2], f[1]] } else { f }
}

/// `a · (b × c)`.
fn triple(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> f64 {
    let x = [b[1] * c[2] - b[2] * c[1], b[2] * c[0] - b[0] * c[2], b[0] * c[1] - b[1] * c[0]];
    a[0] * x[0] + a[1] * x[1] + a[2] * x[2]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tetrahedron() -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
        let v = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        // Outward: the normal of [0, 2, 1] is −z, of [0, 1, 3] −y, of [0, 3, 2] −x.
        let f = vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]];
        (v, f)
    }

    #[test]
    fn outward_tetrahedron_is_unchanged() {
        let (v, f) = tetrahedron();
        let o = orient_outward(&v, &f);
        assert_eq!(o.faces, f);
        assert_eq!((o.flipped, o.components, o.non_orientable, o.undecided), (0, 1, 0, 0));
        assert_eq!(o.rewound, vec![false; 4]);
    }

    #[test]
    fn mixed_and_inward_tetrahedra_are_rewound() {
        let (v, f) = tetrahedron();
        let mixed: Vec<[u32; 3]> = f
            .iter()
            .enumerate()
            .map(|(i, &t)| if i % 2 == 1 { wound(t, true) } else { t })
            .collect();
        let o = orient_outward(&v, &mixed);
        assert_eq!(o.faces, f);
        assert_eq!(o.flipped, 2);
        assert_eq!(o.rewound, vec![false, true, false, true]);
        let inward: Vec<[u32; 3]> = f.iter().map(|&t| wound(t, true)).collect();
        let o = orient_outward(&v, &inward);
        assert_eq!(o.faces, f);
        assert_eq!(o.flipped, 4);
    }

    #[test]
    fn flat_pieces_keep_the_first_face() {
        // Two triangles of the z = 0 plane, the second wound against the first.
        let v = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]];
        let o = orient_outward(&v, &[[0, 2, 1], [0, 2, 3]]);
        assert_eq!(o.faces, vec![[0, 2, 1], [0, 3, 2]]);
        assert_eq!((o.flipped, o.components, o.undecided), (1, 1, 1));
    }

    #[test]
    fn degenerate_index_triples_do_not_panic() {
        let v = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let o = orient_outward(&v, &[[0, 0, 1], [0, 1, 2], [1, 0, 2]]);
        assert_eq!(o.faces.len(), 3);
        // Edge {0, 1} is used four times (twice by the first face): non-manifold. The other
        // faces still meet along {1, 2} and {0, 2}, traversed oppositely: one component, as
        // given.
        assert_eq!(o.component_of_face, vec![0, 1, 1]);
        assert_eq!(o.faces[1..], [[0, 1, 2], [1, 0, 2]]);
    }
}
