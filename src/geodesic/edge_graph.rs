//! Shortest paths along mesh edges: an upper bound of the geodesic distance, for tests, the
//! geodesic farthest-point sampling of the experiments and the evaluation's fallback distance.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use super::GeodesicError;
use crate::mesh::TriMesh;

/// Edge graph of a mesh with Euclidean edge lengths, for repeated [`EdgeGraph::distances`].
#[derive(Debug, Clone)]
pub struct EdgeGraph {
    offsets: Vec<usize>,
    targets: Vec<u32>,
    lengths: Vec<f64>,
}

#[derive(PartialEq)]
struct Item(f64, u32);
impl Eq for Item {}
impl PartialOrd for Item {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Item {
    // min-heap on distance, then on vertex
    fn cmp(&self, other: &Self) -> Ordering {
        other.0.total_cmp(&self.0).then_with(|| other.1.cmp(&self.1))
    }
}

impl EdgeGraph {
    /// Builds the adjacency (CSR) of `mesh`'s edges.
    pub fn new(mesh: &TriMesh) -> Self {
        let n = mesh.n_vertices();
        let v = mesh.vertices();
        let edges = mesh.edges();
        let mut deg = vec![0usize; n + 1];
        for [a, b] in &edges {
            deg[*a as usize + 1] += 1;
            deg[*b as usize + 1] += 1;
        }
        for i in 0..n {
            deg[i + 1] += deg[i];
        }
        let offsets = deg.clone();
        let mut fill = deg;
        let mut targets = vec![0u32; offsets[n]];
        let mut lengths = vec![0.0; offsets[n]];
        for [a, b] in &edges {
            let (pa, pb) = (v[*a as usize], v[*b as usize]);
            let l = ((pa[0] - pb[0]).powi(2) + (pa[1] - pb[1]).powi(2) + (pa[2] - pb[2]).powi(2))
                .sqrt();
            for (s, t) in [(*a, *b), (*b, *a)] {
                let k = fill[s as usize];
                targets[k] = t;
                lengths[k] = l;
                fill[s as usize] += 1;
            }
        }
        Self { offsets, targets, lengths }
    }

    /// Number of vertices.
    pub fn n_vertices(&self) -> usize {
        self.offsets.len() - 1
    }

    /// Shortest-path distances along edges from `source` to every vertex (|V| entries;
    /// infinity for other components). An upper bound of the geodesic distance
    /// (metrication error of several percent).
    ///
    /// # Panics
    /// If `source` is out of range.
    pub fn distances(&self, source: usize) -> Vec<f64> {
        let n = self.n_vertices();
        assert!(source < n, "dijkstra: source {source} out of range ({n} vertices)");
        let mut dist = vec![f64::INFINITY; n];
        dist[source] = 0.0;
        let mut heap = BinaryHeap::new();
        heap.push(Item(0.0, source as u32));
        while let Some(Item(d, u)) = heap.pop() {
            let u = u as usize;
            if d > dist[u] {
                continue;
            }
            for k in self.offsets[u]..self.offsets[u + 1] {
                let (t, nd) = (self.targets[k] as usize, d + self.lengths[k]);
                if nd < dist[t] {
                    dist[t] = nd;
                    heap.push(Item(nd, t as u32));
                }
            }
        }
        dist
    }
}

/// Shortest-path distances from `source` along mesh edges (Euclidean edge lengths, mesh
/// units): |V| entries, `f64::INFINITY` for vertices in other components. Always `≥` the
/// true geodesic distance (it is the length of a path on the surface), so it is an upper
/// bound for testing; on regular grids it overestimates by several %.
pub fn dijkstra_edge_graph(mesh: &TriMesh, source: usize) -> Result<Vec<f64>, GeodesicError> {
    let n = mesh.n_vertices();
    if source >= n {
        return Err(GeodesicError::SourceOutOfRange { index: 0, vertex: source, n_vertices: n });
    }
    Ok(EdgeGraph::new(mesh).distances(source))
}
