//! Orientation consistency of point maps.
//!
//! Two closed, consistently oriented surfaces have a sense of rotation: seen from outside, the
//! corners of a small triangle run counter-clockwise or clockwise. A correct correspondence
//! keeps it. A mirror image (the left/right flip of a human or an animal) reverses it
//! everywhere, and a map of which only a part flips (a leg sent to the other leg, mirrored)
//! reverses it on that part. ZoomOut's objective, `Σ_y ‖Ψ_y − (Φ C1ᵀ)_{π(y)}‖²`, does not see
//! orientation at all: only the initial functional map's orientation-preserving term does
//! (docs/MATH.md §4.3). So the fraction of small triangles whose image keeps its orientation is a
//! check of a map that needs no ground truth and no parameter.
//!
//! The score below is in [−1, 1]: +1 when every non-degenerate image triangle keeps its
//! orientation, −1 for a mirror map, near 0 for a map without structure. Image triangles whose
//! corners coincide (a many-to-one map) are left out.
//!
//! Neither mesh's faces are used as the file winds them: both are first rewound consistently
//! within each connected component and then outward per component
//! ([`crate::mesh::orient`]: a breadth-first search over faces through manifold edges, then
//! the sign of each component's signed volume about its own centroid). So the scores do not
//! depend on whether a file's faces wind clockwise or counter-clockwise, all alike or mixed,
//! and a mesh of several components gets one outward decision per component. On an open
//! surface the outward side is the one the surface bulges toward.

use crate::geometry::v3::{cross, dot, norm, sub};
use crate::mesh::TriMesh;

/// The orientation score of a point map π_YX at full resolution: over the faces `(a, b, c)` of
/// Y wound outward ([`TriMesh::outward_orientation`], weighted by area), the sign of
/// `((x_π(b) − x_π(a)) × (x_π(c) − x_π(a))) · n`, with `n` the sum of X's outward vertex
/// normals ([`outward_normals`]) at the three images. See the module docs.
///
/// * `t2s`: n_Y indices into X (target → source, as [`crate::pipeline::MatchResult`] returns).
/// * Returns `f64::NAN` when every image triangle is degenerate.
///
/// # Panics
/// If `t2s` does not have one entry per vertex of `target` or an entry is out of range.
pub fn map_orientation(source: &TriMesh, target: &TriMesh, t2s: &[u32]) -> f64 {
    assert_eq!(t2s.len(), target.n_vertices(), "map_orientation: one entry per target vertex");
    let nx = outward_normals(source);
    let faces_y = target.outward_orientation().faces;
    let (px, py) = (source.vertices(), target.vertices());
    let (mut num, mut den) = (0.0, 0.0);
    for f in &faces_y {
        let [a, b, c] = f.map(|i| t2s[i as usize] as usize);
        if a == b || b == c || a == c {
            continue;
        }
        let image = cross(sub(px[b], px[a]), sub(px[c], px[a]));
        let n = add3(nx[a], nx[b], nx[c]);
        let s = dot(image, n);
        if s == 0.0 {
            continue;
        }
        let [ya, yb, yc] = f.map(|i| py[i as usize]);
        let area = 0.5 * norm(cross(sub(yb, ya), sub(yc, ya)));
        num += area * s.signum();
        den += area;
    }
    if den > 0.0 { num / den } else { f64::NAN }
}

/// Area-weighted unit vertex normals pointing out of the surface, |V| entries: the normals of
/// the faces rewound consistently and outward per component
/// ([`crate::descriptors::shot::outward_vertex_normals`]).
pub fn outward_normals(mesh: &TriMesh) -> Vec<[f64; 3]> {
    crate::descriptors::shot::outward_vertex_normals(mesh)
}

fn add3(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0] + c[0], a[1] + b[1] + c[1], a[2] + b[2] + c[2]]
}
