//! Edges, connected components and areas of a [`TriMesh`].

use super::TriMesh;

/// Combinatorial summary of a mesh, from [`TriMesh::topology`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topology {
    /// Number of distinct undirected edges.
    pub n_edges: usize,
    /// Edges used by exactly one face.
    pub n_boundary_edges: usize,
    /// Edges used by more than two faces.
    pub n_nonmanifold_edges: usize,
    /// Number of connected components (vertices connected through faces).
    pub n_components: usize,
    /// Component label of every vertex, |V| entries in `0..n_components`; components are
    /// numbered in order of their lowest vertex index (vertex 0 is in component 0).
    pub component_of_vertex: Vec<u32>,
}

/// Area of triangle `tri` (Kahan's stable Heron formula, [`crate::geometry::triangle_area`])
/// and its longest edge length: `(area, l_max)`. Out-of-range indices give NaN.
pub(crate) fn triangle_area(vertices: &[[f64; 3]], tri: &[u32; 3]) -> (f64, f64) {
    let p = |i: u32| vertices.get(i as usize).copied().unwrap_or([f64::NAN; 3]);
    let [a, b, c] = [p(tri[0]), p(tri[1]), p(tri[2])];
    let d = |u: [f64; 3], v: [f64; 3]| {
        let (x, y, z) = (u[0] - v[0], u[1] - v[1], u[2] - v[2]);
        (x * x + y * y + z * z).sqrt()
    };
    let l = [d(b, c), d(a, c), d(a, b)];
    let lmax = l[0].max(l[1]).max(l[2]);
    if l.iter().any(|x| x.is_nan()) {
        return (f64::NAN, lmax);
    }
    (crate::geometry::triangle_area(l), lmax)
}

impl TriMesh {
    /// Unique undirected edges `[i, j]` with `i < j`, sorted lexicographically.
    pub fn edges(&self) -> Vec<[u32; 2]> {
        let mut e = self.half_edges();
        e.dedup();
        e
    }

    /// All face edges as `[min, max]`, sorted (an edge appears once per incident face).
    fn half_edges(&self) -> Vec<[u32; 2]> {
        let mut e: Vec<[u32; 2]> = Vec::with_capacity(3 * self.n_faces());
        for &[a, b, c] in self.faces() {
            for (u, v) in [(a, b), (b, c), (c, a)] {
                e.push([u.min(v), u.max(v)]);
            }
        }
        e.sort_unstable();
        e
    }

    /// Edge counts and connected components.
    pub fn topology(&self) -> Topology {
        let half = self.half_edges();
        let (mut n_edges, mut n_boundary_edges, mut n_nonmanifold_edges) = (0, 0, 0);
        for run in half.chunk_by(|x, y| x == y) {
            n_edges += 1;
            match run.len() {
                1 => n_boundary_edges += 1,
                2 => {}
                _ => n_nonmanifold_edges += 1,
            }
        }
        let (n_components, component_of_vertex) = self.components();
        Topology {
            n_edges,
            n_boundary_edges,
            n_nonmanifold_edges,
            n_components,
            component_of_vertex,
        }
    }

    /// Connected components through faces: `(count, label of every vertex)`, labels in
    /// `0..count` ordered by each component's lowest vertex index.
    pub fn components(&self) -> (usize, Vec<u32>) {
        let n = self.n_vertices();
        let mut parent: Vec<u32> = (0..n as u32).collect();
        fn find(parent: &mut [u32], mut x: u32) -> u32 {
            while let Some(&p) = parent.get(x as usize) {
                if p == x {
                    break;
                }
                // Path halving.
                let gp = parent.get(p as usize).copied().unwrap_or(p);
                if let Some(slot) = parent.get_mut(x as usize) {
                    *slot = gp;
                }
                x = gp;
            }
            x
        }
        for &[a, b, c] in self.faces() {
            for (u, v) in [(a, b), (a, c)] {
                let (ru, rv) = (find(&mut parent, u), find(&mut parent, v));
                if ru != rv {
                    // Attach the larger root below the smaller one.
                    let (lo, hi) = (ru.min(rv), ru.max(rv));
                    if let Some(slot) = parent.get_mut(hi as usize) {
                        *slot = lo;
                    }
                }
            }
        }
        let mut label = vec![u32::MAX; n];
        let mut component_of_vertex = vec![0u32; n];
        let mut n_components = 0u32;
        for v in 0..n as u32 {
            let r = find(&mut parent, v) as usize;
            let l = match label.get_mut(r) {
                Some(slot) if *slot == u32::MAX => {
                    *slot = n_components;
                    n_components += 1;
                    *slot
                }
                Some(slot) => *slot,
                None => 0,
            };
            if let Some(c) = component_of_vertex.get_mut(v as usize) {
                *c = l;
            }
        }
        (n_components as usize, component_of_vertex)
    }

    /// Area of every face (Kahan's stable Heron formula), |F| entries.
    pub fn face_areas(&self) -> Vec<f64> {
        self.faces().iter().map(|t| triangle_area(self.vertices(), t).0).collect()
    }

    /// Total surface area (sum of [`face_areas`](Self::face_areas)).
    pub fn total_area(&self) -> f64 {
        self.faces().iter().map(|t| triangle_area(self.vertices(), t).0).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn right_triangle_area() {
        let v = [[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 4.0, 0.0]];
        let (a, l) = triangle_area(&v, &[0, 1, 2]);
        assert!((a - 6.0).abs() < 1e-12);
        assert_eq!(l, 5.0);
        let flat = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]];
        assert_eq!(triangle_area(&flat, &[0, 1, 2]).0, 0.0);
    }
}
