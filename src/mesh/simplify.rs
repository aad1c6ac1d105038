//! Coarse proxies of large meshes: quadric edge-collapse simplification (meshoptimizer's
//! simplifier, with its option for regular triangles) whose vertices are a subset of the
//! original ones, and the lift of a point given on the proxy back to the original mesh.
//!
//! A proxy keeps the original vertex positions (an edge collapse moves no vertex, it removes
//! one), so every proxy vertex *is* an original vertex, [`Proxy::original`] says which. What
//! the proxy loses is resolution: its mean edge is about √(n / n_proxy) times the original's.

use super::{MeshError, MeshOptions, TriMesh};

/// A coarse copy of a mesh whose vertices are some of the original's.
#[derive(Debug, Clone, PartialEq)]
pub struct Proxy {
    /// The coarse mesh, validated.
    pub mesh: TriMesh,
    /// `original[i]` is the vertex of the original mesh at proxy vertex `i` (same position);
    /// strictly increasing, so proxy vertices keep the original order.
    pub original: Vec<u32>,
}

/// Errors of [`simplify`].
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum SimplifyError {
    /// The target is below what a mesh needs (4 vertices).
    #[error("a proxy needs at least 4 vertices, {0} were asked for")]
    TooFew(usize),
    /// The simplified faces do not form a valid mesh (never seen; reported, not hidden).
    #[error("the simplified mesh is invalid: {0}")]
    Invalid(MeshError),
}

/// A proxy of `mesh` with about `target_vertices` vertices (at most `mesh.n_vertices()`):
/// meshoptimizer's quadric edge collapses (`meshopt_simplify` with its `Regularize` option,
/// which favours evenly sized, well-shaped triangles, what a cotangent Laplacian needs),
/// asked for `n_faces · target / n_vertices` faces with no error bound (1, relative to the
/// mesh's extent), then compacted to the
/// vertices the remaining faces use. The simplifier keeps each component's topology, so it
/// can stop above the target on meshes with many small components or handles; it never goes
/// below a valid mesh. A mesh at or under the target is returned as it is (every vertex its
/// own original). Deterministic for a given mesh. O(F log F) time, O(V + F) memory.
///
/// # Errors
/// [`SimplifyError::TooFew`] for a target below 4, [`SimplifyError::Invalid`] if the
/// simplifier's faces do not validate.
pub fn simplify(mesh: &TriMesh, target_vertices: usize) -> Result<Proxy, SimplifyError> {
    if target_vertices < 4 {
        return Err(SimplifyError::TooFew(target_vertices));
    }
    let n = mesh.n_vertices();
    if n <= target_vertices {
        return Ok(Proxy { mesh: mesh.clone(), original: (0..n as u32).collect() });
    }
    let positions: Vec<[f32; 3]> =
        mesh.vertices().iter().map(|p| [p[0] as f32, p[1] as f32, p[2] as f32]).collect();
    let indices: Vec<u32> = mesh.faces().iter().flatten().copied().collect();
    let bytes: &[u8] = bytemuck::cast_slice(&positions);
    let adapter = meshopt::VertexDataAdapter::new(bytes, 12, 0)
        .expect("tightly packed f32 positions are a valid vertex stream");
    let target_faces = (mesh.n_faces() as u128 * target_vertices as u128 / n as u128) as usize;
    let kept = meshopt::simplify(
        &indices,
        &adapter,
        3 * target_faces.max(4),
        1.0,
        meshopt::SimplifyOptions::Regularize,
        None,
    );
    compact(mesh, &kept)
}

/// The proxy made of the faces `kept` (triangles as index triples into `mesh`'s vertices)
/// that are not degenerate by the import's rule ([`MeshOptions::area_rel`]; collapses can
/// leave a triangle of three collinear vertices, e.g. on a midpoint-subdivided mesh, which
/// covers no area) and not a repeat of an earlier face's vertex set (a collapsed fold leaves
/// two triangles on the same three vertices; the first is kept): the vertices they use, in
/// the original order, and the faces renumbered.
fn compact(mesh: &TriMesh, kept: &[u32]) -> Result<Proxy, SimplifyError> {
    let n = mesh.n_vertices();
    let area_rel = MeshOptions::default().area_rel;
    let p = mesh.vertices();
    let mut seen = std::collections::HashSet::new();
    let kept: Vec<u32> = kept
        .chunks_exact(3)
        .filter(|t| {
            let mut key = [t[0], t[1], t[2]];
            key.sort_unstable();
            seen.insert(key)
        })
        // The area from the cross product, not the import's Heron formula: the two differ on
        // near-collinear triples, and with the Heron area the proxy of the horse ×16
        // (bench/MATCH.md) kept a sliver whose basis failed the residual check.
        .filter(|t| {
            let [a, b, c] = [0, 1, 2].map(|i| p[t[i] as usize]);
            let (u, v, w) = (sub(b, a), sub(c, a), sub(c, b));
            let x =
                [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]];
            let area = 0.5 * dot(x, x).sqrt();
            let l2 = dot(u, u).max(dot(v, v)).max(dot(w, w));
            area > area_rel * l2
        })
        .flatten()
        .copied()
        .collect();
    let mut new_index = vec![u32::MAX; n];
    for &v in &kept {
        new_index[v as usize] = 0;
    }
    let mut original = Vec::new();
    for (v, slot) in new_index.iter_mut().enumerate() {
        if *slot == 0 {
            *slot = original.len() as u32;
            original.push(v as u32);
        }
    }
    let vertices = original.iter().map(|&v| mesh.vertices()[v as usize]).collect();
    let faces = kept
        .chunks_exact(3)
        .map(|t| [new_index[t[0] as usize], new_index[t[1] as usize], new_index[t[2] as usize]])
        .collect();
    let opts =
        MeshOptions { max_vertices: usize::MAX, max_faces: usize::MAX, ..Default::default() };
    let mesh = TriMesh::try_new(vertices, faces, &opts).map_err(SimplifyError::Invalid)?;
    Ok(Proxy { mesh, original })
}

/// The closest point of triangle `(a, b, c)` to `p`, as barycentric weights `(wa, wb, wc)`
/// (non-negative, summing to 1) and the squared distance. Exact region analysis (Ericson,
/// Real-Time Collision Detection §5.1.5); a degenerate triangle gets its closest vertex or
/// edge point.
pub fn closest_on_triangle(p: [f64; 3], [a, b, c]: [[f64; 3]; 3]) -> ([f64; 3], f64) {
    let (ab, ac, ap) = (sub(b, a), sub(c, a), sub(p, a));
    let (d1, d2) = (dot(ab, ap), dot(ac, ap));
    let w = if d1 <= 0.0 && d2 <= 0.0 {
        [1.0, 0.0, 0.0]
    } else {
        let bp = sub(p, b);
        let (d3, d4) = (dot(ab, bp), dot(ac, bp));
        let cp = sub(p, c);
        let (d5, d6) = (dot(ab, cp), dot(ac, cp));
        let (vc, vb, va) = (d1 * d4 - d3 * d2, d5 * d2 - d1 * d6, d3 * d6 - d5 * d4);
        if d3 >= 0.0 && d4 <= d3 {
            [0.0, 1.0, 0.0]
        } else if d6 >= 0.0 && d5 <= d6 {
            [0.0, 0.0, 1.0]
        } else if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
            let t = d1 / (d1 - d3);
            [1.0 - t, t, 0.0]
        } else if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
            let t = d2 / (d2 - d6);
            [1.0 - t, 0.0, t]
        } else if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
            let t = (d4 - d3) / ((d4 - d3) + (d5 - d6));
            [0.0, 1.0 - t, t]
        } else {
            let s = va + vb + vc;
            if s > 0.0 && s.is_finite() { [va / s, vb / s, vc / s] } else { [1.0, 0.0, 0.0] }
        }
    };
    let q = [0, 1, 2].map(|i| w[0] * a[i] + w[1] * b[i] + w[2] * c[i]);
    let d = sub(p, q);
    (w, dot(d, d))
}

fn sub(u: [f64; 3], v: [f64; 3]) -> [f64; 3] {
    [u[0] - v[0], u[1] - v[1], u[2] - v[2]]
}

fn dot(u: [f64; 3], v: [f64; 3]) -> f64 {
    u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closest_point_regions() {
        let t = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        // Inside: the projection, at height 2.
        let (w, d) = closest_on_triangle([0.25, 0.25, 2.0], t);
        assert!((w[0] - 0.5).abs() < 1e-15 && (w[1] - 0.25).abs() < 1e-15);
        assert!((d - 4.0).abs() < 1e-12);
        // Beyond vertex b, beyond edge ab, beyond the hypotenuse.
        assert_eq!(closest_on_triangle([2.0, -1.0, 0.0], t).0, [0.0, 1.0, 0.0]);
        let (w, d) = closest_on_triangle([0.5, -1.0, 0.0], t);
        assert_eq!(w, [0.5, 0.5, 0.0]);
        assert!((d - 1.0).abs() < 1e-15);
        let (w, d) = closest_on_triangle([1.0, 1.0, 0.0], t);
        assert!((w[1] - 0.5).abs() < 1e-15 && (w[2] - 0.5).abs() < 1e-15);
        assert!((d - 0.5).abs() < 1e-15);
        // A degenerate triangle (all corners equal).
        let p = [[1.0, 1.0, 1.0]; 3];
        let (w, d) = closest_on_triangle([1.0, 1.0, 2.0], p);
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-15 && (d - 1.0).abs() < 1e-15);
    }
}
