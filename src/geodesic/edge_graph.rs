//! Shortest paths along mesh edges: an upper bound of the geodesic distance, for tests, the
//! geodesic farthest-point sampling of the experiments and the evaluation's fallback distance.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use super::GeodesicError;
use crate::mesh::TriMesh;

/// Edge graph of a mesh with Euclidean edge lengths, for repeated [`EdgeGraph::distances`]
/// and [`EdgeGraph::distances_within`].
#[derive(Debug, Clone)]
pub struct EdgeGraph {
    offsets: Vec<usize>,
    targets: Vec<u32>,
    lengths: Vec<f64>,
}

#[derive(Debug, PartialEq)]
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

/// Buffers of the truncated searches of [`EdgeGraph::distances_within`], reused from one
/// pair to the next so that each search costs only the vertices it reaches.
#[derive(Debug, Default)]
struct Scratch {
    /// Tentative distances; every entry is infinity between searches.
    dist: Vec<f64>,
    /// Vertices whose `dist` the current search set.
    touched: Vec<u32>,
    heap: BinaryHeap<Item>,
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

    /// For every pair `(source, goal)` of `pairs`, the shortest-path distance along edges from
    /// `source` to `goal` when it is at most `radius` (mesh units), else `None` (also for a
    /// NaN or negative `radius` and for a `goal` in another component). One entry per pair, in
    /// order.
    ///
    /// Each pair is a Dijkstra from `source` truncated at `radius`: vertices farther than
    /// `radius` are never queued, and the search stops as soon as `goal` is settled. A pair
    /// costs the edge-graph ball of radius `radius` around its `source` (or less, nothing when
    /// `source == goal`), not the whole mesh; the buffers are allocated once for all pairs.
    ///
    /// # Panics
    /// If a vertex of a pair is out of range.
    pub fn distances_within(&self, pairs: &[(usize, usize)], radius: f64) -> Vec<Option<f64>> {
        let mut scratch = Scratch::default();
        pairs.iter().map(|&(s, g)| self.within(s, g, radius, &mut scratch)).collect()
    }

    /// One search of [`Self::distances_within`].
    fn within(
        &self,
        source: usize,
        goal: usize,
        radius: f64,
        scratch: &mut Scratch,
    ) -> Option<f64> {
        let n = self.n_vertices();
        assert!(
            source < n && goal < n,
            "distances_within: source {source} or goal {goal} out of range ({n} vertices)"
        );
        if source == goal {
            return (0.0 <= radius).then_some(0.0);
        }
        let Scratch { dist, touched, heap } = scratch;
        if dist.len() != n {
            dist.clear();
            dist.resize(n, f64::INFINITY);
        }
        dist[source] = 0.0;
        touched.push(source as u32);
        heap.push(Item(0.0, source as u32));
        let mut found = None;
        while let Some(Item(d, u)) = heap.pop() {
            let u = u as usize;
            if d > dist[u] {
                continue;
            }
            if u == goal {
                found = Some(d);
                break;
            }
            for k in self.offsets[u]..self.offsets[u + 1] {
                let (t, nd) = (self.targets[k] as usize, d + self.lengths[k]);
                if nd <= radius && nd < dist[t] {
                    if dist[t] == f64::INFINITY {
                        touched.push(t as u32);
                    }
                    dist[t] = nd;
                    heap.push(Item(nd, t as u32));
                }
            }
        }
        for &v in touched.iter() {
            dist[v as usize] = f64::INFINITY;
        }
        touched.clear();
        heap.clear();
        found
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
