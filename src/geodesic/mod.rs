//! Geodesic distances on triangle meshes: the heat method (Crane, Weischedel, Wardetzky 2013)
//! with prefactored solvers, plus Dijkstra on the edge graph (docs/MATH.md §8.4).
//!
//! # Heat method, as implemented by [`HeatGeodesics`]
//! For a set of source vertices (one column of the right-hand side per query):
//! 1. **Heat flow.** Solve `(D + tS) u = δ` (δ = indicator of the sources, one backward Euler
//!    step of heat flow) with `t = t_coef · h²`, `h` the mean length of the mesh's unique edges
//!    (`t_coef = 1` by default, geometry-central's default). Units: `t` is in mesh units²,
//!    so the whole pipeline is scale-equivariant (distances scale by `s` with the mesh).
//!    On meshes with boundary ([`BoundaryCondition::Average`], the default) the Neumann
//!    solution (natural boundary conditions of `S`) and the Dirichlet solution (`u = 0` on
//!    every boundary vertex) are averaged, as recommended by Crane et al.; a source on the
//!    boundary contributes nothing to the Dirichlet part, so it gets the Neumann direction.
//! 2. **Normalised gradient.** Per face `f = [i, j, k]`, `∇u = Σ_c u_c ∇φ_c` with the hat-function
//!    gradients `∇φ_c = (N × e_c) / (2 A_f)` (N the unit face normal, e_c the CCW edge opposite
//!    corner c), and `X = −∇u / |∇u|` (unit, pointing away from the sources; `X = 0` where
//!    `∇u` vanishes, e.g. where `u` underflowed or on a degenerate face).
//! 3. **Poisson.** Solve `S φ = r` with `r_i = Σ_{f∋i} A_f ⟨∇φ_i|_f, X_f⟩ = Gᵀ A X`. This is
//!    algebraically the paper's integrated divergence with the opposite sign
//!    (`b_i = ½ Σ cot θ_1 ⟨e_1, X⟩ + cot θ_2 ⟨e_2, X⟩ = −r_i`, since
//!    `A_f ∇φ_i = −½ (cot θ_k e_ij + cot θ_j e_ik)`), i.e. `S φ = −b` as in §8.4. Writing it as
//!    the transpose of the gradient makes `Σ_i r_i = 0` on every component up to rounding.
//!    Face areas and gradients come from the vertex positions; with a mollified
//!    [`Laplacian`] (intrinsic ε added to edge lengths) `S` uses the mollified cotangents, a
//!    consistent-to-O(ε) mismatch.
//! 4. **Null space.** `S` is singular (constants on each component). **Deviation from §8.4's
//!    `1e−10·D` regularisation:** one vertex per component (its lowest index) is pinned to 0
//!    and removed from the system, which is then SPD and exact; no ε to tune against the
//!    conditioning, and no dependence on the component's area.
//! 5. **Shift.** In each component that contains sources, subtract the mean of φ over those
//!    sources, then clamp at 0 (values below zero are discretisation noise of order h near
//!    the sources) and set the sources to exactly 0. Vertices in components with no source get
//!    `f64::INFINITY`.
//!
//! All factorisations (`D + tS`, its interior block for the Dirichlet part, and the pinned
//! `S`) are computed once in [`HeatGeodesics::new`] with the crate's sparse Cholesky (AMD
//! ordering) and reused; a batch of `L` sources is one `L`-column solve per stage.
//!
//! Accuracy (tested): ≈1–3% of the diameter against exact distances on a fine flat grid and
//! on the unit sphere; always below the edge-graph Dijkstra distance up to a few %.
//! Multi-source queries ([`HeatGeodesics::distances_from`] with several sources) are less
//! accurate near the cut locus between sources (up to ≈6% of the diameter on a coarse
//! sphere), because the Poisson step smooths the kink of the true distance there; take the
//! minimum over [`HeatGeodesics::distances_from_each`] columns when that matters.

mod edge_graph;
pub use edge_graph::{EdgeGraph, dijkstra_edge_graph};

use faer::sparse::{SparseColMat, Triplet};
use faer::{Mat, Par};
use thiserror::Error;

use crate::geometry::v3::{cross, norm, sub};
use crate::mesh::TriMesh;
use crate::spectral::cholesky::{Cholesky, Workspace};
use crate::spectral::laplacian::{Laplacian, LaplacianOptions, OperatorError};

/// Errors of the geodesic engines.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum GeodesicError {
    /// A source vertex index is not a vertex of the mesh.
    #[error("source #{index} is vertex {vertex}, but the mesh has {n_vertices} vertices")]
    SourceOutOfRange {
        /// Position of the offending entry in the source list.
        index: usize,
        /// The offending vertex index.
        vertex: usize,
        /// |V|.
        n_vertices: usize,
    },
    /// An empty source list.
    #[error("no source vertices given")]
    NoSources,
    /// The Laplacian was built for a different mesh.
    #[error("the Laplacian has {laplacian} vertices but the mesh has {mesh}")]
    SizeMismatch {
        /// |V| of the mesh.
        mesh: usize,
        /// Size of the Laplacian.
        laplacian: usize,
    },
    /// `t_coef` is not a positive finite number.
    #[error("heat time coefficient must be positive and finite, got {0}")]
    InvalidTimeCoefficient(f64),
    /// The Laplacian could not be built.
    #[error("Laplacian construction failed: {0}")]
    Operator(#[from] OperatorError),
    /// A sparse Cholesky factorisation failed.
    #[error("sparse Cholesky factorisation failed: {0}")]
    Factorization(String),
}

/// Boundary treatment of the heat-flow step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BoundaryCondition {
    /// Natural (Neumann) boundary conditions only: `u` has zero normal derivative.
    Neumann,
    /// Average of the Neumann and the Dirichlet (`u = 0` on the boundary) solutions
    /// (Crane et al. 2013, §3.2.3). Identical to `Neumann` on closed meshes.
    #[default]
    Average,
}

/// Options of [`HeatGeodesics`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeatOptions {
    /// Time step `t = t_coef · h²`, `h` the mean edge length. Default 1.
    pub t_coef: f64,
    /// Boundary treatment of the heat step. Default [`BoundaryCondition::Average`].
    pub boundary: BoundaryCondition,
}

impl Default for HeatOptions {
    fn default() -> Self {
        Self { t_coef: 1.0, boundary: BoundaryCondition::Average }
    }
}

/// An SPD system on a subset of the vertices (the others fixed to 0), factorised once.
struct Reduced {
    chol: Cholesky,
    /// Reduced index → vertex.
    keep: Vec<usize>,
}

impl Reduced {
    /// Factorises `(a·S + b·D)` restricted to the vertices with `keep_mask[v]`.
    fn new(
        s: &SparseColMat<usize, f64>,
        a: f64,
        mass: &[f64],
        b: f64,
        keep_mask: &[bool],
    ) -> Result<Self, GeodesicError> {
        let n = mass.len();
        let mut map = vec![usize::MAX; n];
        let mut keep = Vec::new();
        for v in 0..n {
            if keep_mask[v] {
                map[v] = keep.len();
                keep.push(v);
            }
        }
        let m = keep.len();
        let sr = s.as_ref();
        let mut trip = Vec::with_capacity(sr.compute_nnz() / 2 + 2 * m);
        for j in 0..n {
            let cj = map[j];
            if cj == usize::MAX {
                continue;
            }
            for (&i, &v) in sr.row_idx_of_col_raw(j).iter().zip(sr.val_of_col(j)) {
                let ci = map[i];
                // Lower triangle only (the map is increasing, so order is preserved).
                if ci != usize::MAX && ci >= cj {
                    trip.push(Triplet::new(ci, cj, a * v));
                }
            }
            trip.push(Triplet::new(cj, cj, b * mass[j]));
        }
        let k = SparseColMat::try_new_from_triplets(m, m, &trip)
            .map_err(|e| GeodesicError::Factorization(format!("{e:?}")))?;
        if m == 0 {
            return Err(GeodesicError::Factorization("empty system".into()));
        }
        let chol =
            Cholesky::new(&k, Par::Seq).map_err(|e| GeodesicError::Factorization(e.to_string()))?;
        Ok(Self { chol, keep })
    }

    /// Solves for every column of `rhs` (|V| rows); rows outside the kept set come back 0.
    fn solve(&self, rhs: &Mat<f64>, ws: &mut Workspace) -> Mat<f64> {
        let m = self.keep.len();
        let mut r = Mat::<f64>::from_fn(m, rhs.ncols(), |i, j| rhs[(self.keep[i], j)]);
        self.chol.solve_in_place(r.as_mut(), ws);
        let mut out = Mat::<f64>::zeros(rhs.nrows(), rhs.ncols());
        for j in 0..rhs.ncols() {
            for (i, &v) in self.keep.iter().enumerate() {
                out[(v, j)] = r[(i, j)];
            }
        }
        out
    }
}

/// Heat-method geodesic distances with all factorisations precomputed (module docs).
///
/// Distances are in the mesh's length units. Reuse one value for many queries; it is
/// immutable after construction (queries take `&self`).
pub struct HeatGeodesics {
    n: usize,
    faces: Vec<[u32; 3]>,
    /// Hat-function gradients `∇φ_c` of the three corners of every face.
    grads: Vec<[[f64; 3]; 3]>,
    /// Face areas from the positions.
    areas: Vec<f64>,
    components: Vec<u32>,
    n_components: usize,
    t: f64,
    mean_edge: f64,
    total_area: f64,
    has_boundary: bool,
    heat: Reduced,
    heat_dirichlet: Option<Reduced>,
    poisson: Reduced,
}

/// Vertices on an edge used by exactly one face.
fn boundary_vertices(mesh: &TriMesh) -> Vec<bool> {
    let mut half: Vec<[u32; 2]> = Vec::with_capacity(3 * mesh.n_faces());
    for &[a, b, c] in mesh.faces() {
        for (u, v) in [(a, b), (b, c), (c, a)] {
            half.push([u.min(v), u.max(v)]);
        }
    }
    half.sort_unstable();
    let mut on = vec![false; mesh.n_vertices()];
    for run in half.chunk_by(|x, y| x == y) {
        if run.len() == 1 {
            on[run[0][0] as usize] = true;
            on[run[0][1] as usize] = true;
        }
    }
    on
}

impl HeatGeodesics {
    /// Builds the solver for `mesh` with its cotangent Laplacian `lap` (same vertex count;
    /// `lap.stiffness` = S, `lap.mass` = D). Cost: two or three sparse Cholesky factorisations.
    ///
    /// Errors: [`GeodesicError::SizeMismatch`], [`GeodesicError::InvalidTimeCoefficient`],
    /// [`GeodesicError::Factorization`].
    pub fn new(mesh: &TriMesh, lap: &Laplacian, opts: &HeatOptions) -> Result<Self, GeodesicError> {
        let n = mesh.n_vertices();
        if lap.n() != n {
            return Err(GeodesicError::SizeMismatch { mesh: n, laplacian: lap.n() });
        }
        if !(opts.t_coef > 0.0 && opts.t_coef.is_finite()) {
            return Err(GeodesicError::InvalidTimeCoefficient(opts.t_coef));
        }
        let pos = mesh.vertices();
        let edges = mesh.edges();
        let mean_edge =
            edges.iter().map(|&[a, b]| norm(sub(pos[a as usize], pos[b as usize]))).sum::<f64>()
                / edges.len().max(1) as f64;
        let t = opts.t_coef * mean_edge * mean_edge;

        let mut grads = Vec::with_capacity(mesh.n_faces());
        let mut areas = Vec::with_capacity(mesh.n_faces());
        for f in mesh.faces() {
            let p = f.map(|i| pos[i as usize]);
            let nrm = cross(sub(p[1], p[0]), sub(p[2], p[0]));
            let two_a = norm(nrm);
            let mut g = [[0.0; 3]; 3];
            if two_a > 0.0 && two_a.is_finite() {
                let nh = nrm.map(|x| x / two_a);
                for c in 0..3 {
                    let e = sub(p[(c + 2) % 3], p[(c + 1) % 3]);
                    g[c] = cross(nh, e).map(|x| x / two_a);
                }
                areas.push(0.5 * two_a);
            } else {
                areas.push(0.0);
            }
            grads.push(g);
        }

        let s = &lap.stiffness;
        let mass = &lap.mass;
        let all = vec![true; n];
        let heat = Reduced::new(s, t, mass, 1.0, &all)?;
        let on_boundary = boundary_vertices(mesh);
        let has_boundary = on_boundary.iter().any(|&b| b);
        let heat_dirichlet = if has_boundary && opts.boundary == BoundaryCondition::Average {
            let interior: Vec<bool> = on_boundary.iter().map(|&b| !b).collect();
            if interior.iter().any(|&b| b) {
                Some(Reduced::new(s, t, mass, 1.0, &interior)?)
            } else {
                None
            }
        } else {
            None
        };
        // Pin the lowest vertex of every component (labels are ordered by lowest vertex).
        let mut pinned = vec![false; lap.n_components];
        let mut free = vec![true; n];
        for v in 0..n {
            let c = lap.components[v] as usize;
            if !pinned[c] {
                pinned[c] = true;
                free[v] = false;
            }
        }
        let poisson = Reduced::new(s, 1.0, mass, 0.0, &free)?;
        Ok(Self {
            n,
            faces: mesh.faces().to_vec(),
            grads,
            areas,
            components: lap.components.clone(),
            n_components: lap.n_components,
            t,
            mean_edge,
            total_area: mass.iter().sum(),
            has_boundary,
            heat,
            heat_dirichlet,
            poisson,
        })
    }

    /// Builds the default cotangent Laplacian of `mesh` and then the solver (see [`Self::new`]).
    pub fn from_mesh(mesh: &TriMesh, opts: &HeatOptions) -> Result<Self, GeodesicError> {
        let lap = Laplacian::new(mesh, &LaplacianOptions::default())?;
        Self::new(mesh, &lap, opts)
    }

    /// |V|.
    pub fn n_vertices(&self) -> usize {
        self.n
    }
    /// Time step `t` of the heat flow, mesh units².
    pub fn time_step(&self) -> f64 {
        self.t
    }
    /// Mean length of the unique edges, mesh units.
    pub fn mean_edge_length(&self) -> f64 {
        self.mean_edge
    }
    /// Total area `Σ D_ii` of the Laplacian the solver was built from, mesh units².
    pub fn total_area(&self) -> f64 {
        self.total_area
    }
    /// Whether the mesh has boundary edges.
    pub fn has_boundary(&self) -> bool {
        self.has_boundary
    }
    /// Number of connected components.
    pub fn n_components(&self) -> usize {
        self.n_components
    }

    fn check(&self, sources: &[usize]) -> Result<(), GeodesicError> {
        if sources.is_empty() {
            return Err(GeodesicError::NoSources);
        }
        for (index, &s) in sources.iter().enumerate() {
            if s >= self.n {
                return Err(GeodesicError::SourceOutOfRange {
                    index,
                    vertex: s,
                    n_vertices: self.n,
                });
            }
        }
        Ok(())
    }

    /// Distance of every vertex to the nearest vertex of `sources` (a multi-source query:
    /// one heat solve with all sources in the same right-hand side). |V| entries, mesh
    /// units, `≥ 0`, exactly 0 at the sources, `f64::INFINITY` in components without a source.
    pub fn distances_from(&self, sources: &[usize]) -> Result<Vec<f64>, GeodesicError> {
        self.check(sources)?;
        let d = self.solve(&[sources]);
        Ok((0..self.n).map(|i| d[(i, 0)]).collect())
    }

    /// One distance field per source: |V|×L, column `l` = distances from `sources[l]` (mesh
    /// units, conventions of [`Self::distances_from`]). One L-column solve per stage.
    pub fn distances_from_each(&self, sources: &[usize]) -> Result<Mat<f64>, GeodesicError> {
        self.check(sources)?;
        let sets: Vec<&[usize]> = sources.iter().map(std::slice::from_ref).collect();
        Ok(self.solve(&sets))
    }

    fn solve(&self, sets: &[&[usize]]) -> Mat<f64> {
        let n = self.n;
        let l = sets.len();
        let mut ws = Workspace::default();
        let mut delta = Mat::<f64>::zeros(n, l);
        for (j, set) in sets.iter().enumerate() {
            for &s in set.iter() {
                delta[(s, j)] = 1.0;
            }
        }
        let mut u = self.heat.solve(&delta, &mut ws);
        if let Some(dir) = &self.heat_dirichlet {
            let ud = dir.solve(&delta, &mut ws);
            for j in 0..l {
                for i in 0..n {
                    u[(i, j)] = 0.5 * (u[(i, j)] + ud[(i, j)]);
                }
            }
        }
        // r = Gᵀ A X, X = −∇u/|∇u| per face.
        let mut r = Mat::<f64>::zeros(n, l);
        for j in 0..l {
            let uc = u.col(j);
            let mut rc = r.col_mut(j);
            for ((f, g), &a) in self.faces.iter().zip(&self.grads).zip(&self.areas) {
                if a == 0.0 {
                    continue;
                }
                let vals = f.map(|v| uc[v as usize]);
                let mut gu = [0.0; 3];
                for c in 0..3 {
                    for d in 0..3 {
                        gu[d] += vals[c] * g[c][d];
                    }
                }
                let len = norm(gu);
                if !(len > 0.0 && len.is_finite()) {
                    continue;
                }
                let x = gu.map(|v| -v / len);
                for c in 0..3 {
                    rc[f[c] as usize] += a * (g[c][0] * x[0] + g[c][1] * x[1] + g[c][2] * x[2]);
                }
            }
        }
        let mut phi = self.poisson.solve(&r, &mut ws);
        // Shift per component, clamp, and mark unreachable components.
        for (j, set) in sets.iter().enumerate() {
            let mut sum = vec![0.0; self.n_components];
            let mut cnt = vec![0usize; self.n_components];
            for &s in set.iter() {
                let c = self.components[s] as usize;
                sum[c] += phi[(s, j)];
                cnt[c] += 1;
            }
            for i in 0..n {
                let c = self.components[i] as usize;
                phi[(i, j)] = if cnt[c] == 0 {
                    f64::INFINITY
                } else {
                    (phi[(i, j)] - sum[c] / cnt[c] as f64).max(0.0)
                };
            }
            for &s in set.iter() {
                phi[(s, j)] = 0.0;
            }
        }
        phi
    }
}
