//! Discrete Laplace–Beltrami operators: cotangent stiffness `S` and diagonal mass `D`.
//!
//! # Conventions
//! * `S` is |V|×|V|, symmetric **positive semi-definite** (the finite-element stiffness
//!   matrix ∫∇u·∇v, the "weak" Laplacian). For an edge (i, j):
//!   `S[i,j] = −(cot α + cot β)/2` (α, β the angles opposite the edge; one term on a boundary
//!   edge, more on a non-manifold edge), and `S[i,i] = −Σ_{j≠i} S[i,j]`, so `S·1 = 0`.
//!   Opposite sign to libigl's `cotmatrix`; same sign as geometry-central and pyFM.
//!   Boundary edges get the natural (Neumann) condition: nothing special is done.
//! * `D = diag(a)` is |V|×|V| diagonal positive: by default the barycentric lumped mass
//!   `a_i = (1/3) Σ_{f∋i} A_f` (paper eq. 13), optionally the mixed Voronoi mass of
//!   Meyer et al. 2003. In both cases `Σ a_i` = total area.
//! * The eigenproblem is `S φ = λ D φ` (see [`crate::spectral`]); the strong Laplacian is `D⁻¹S`.
//! * Scale: multiplying all coordinates by `s` leaves `S` unchanged and multiplies `D` by `s²`.

use faer::sparse::{SparseColMat, Triplet};
use thiserror::Error;

use crate::geometry::{corner_cotangents, face_edge_lengths, mollify_epsilon, triangle_area};
use crate::mesh::{MeshId, TriMesh};

/// Which diagonal mass matrix to build.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub enum MassKind {
    /// Barycentric lumped mass: one third of the one-ring area (paper eq. 13, pyFM).
    #[default]
    Lumped,
    /// Mixed Voronoi mass (Meyer et al. 2003; libigl's default).
    Voronoi,
}

/// Options of the Laplacian construction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaplacianOptions {
    /// Mass matrix kind.
    pub mass: MassKind,
    /// Apply intrinsic mollification (Sharp & Crane 2020) so that degenerate faces get finite
    /// cotangents. Without it a degenerate face is an error.
    pub mollify: bool,
    /// Mollification target `δ = mollify_rel · mean edge length`.
    pub mollify_rel: f64,
    /// A face is degenerate when `area <= area_rel · l_max²`.
    pub area_rel: f64,
}

impl Default for LaplacianOptions {
    fn default() -> Self {
        Self { mass: MassKind::Lumped, mollify: false, mollify_rel: 1e-5, area_rel: 1e-12 }
    }
}

/// Errors of operator construction.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum OperatorError {
    /// A face has (near) zero area and mollification is off.
    #[error("face {face} is degenerate (area {area:e}); enable mollification to accept it")]
    DegenerateFace {
        /// Face index (0-based, in the triangulated mesh).
        face: usize,
        /// Its area.
        area: f64,
    },
    /// A vertex ended up with zero or non-finite mass.
    #[error("vertex {vertex} has mass {mass:e}")]
    BadMass {
        /// Vertex index.
        vertex: usize,
        /// Its mass.
        mass: f64,
    },
    /// faer failed to assemble the sparse matrix (out of memory).
    #[error("sparse assembly failed: {0}")]
    Assembly(String),
}

/// What identifies an eigenbasis for caching: the mesh content and the discretisation.
/// Two requests with equal keys get the same `S`, `D` and hence the same eigenpairs (a basis
/// with more pairs serves a request for fewer: its prefix).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct BasisKey {
    /// Content hash of the validated mesh.
    pub mesh: MeshId,
    /// Mass matrix kind.
    pub mass: MassKind,
    /// Whether intrinsic mollification was requested.
    pub mollify: bool,
}

/// The pair (S, D) of a mesh, plus what was done to build it.
#[derive(Debug, Clone)]
pub struct Laplacian {
    /// Cache key of this discretisation (mesh hash + options).
    pub key: BasisKey,
    /// Cotangent stiffness `S`, |V|×|V|, symmetric PSD, `S·1 = 0` (see module docs).
    pub stiffness: SparseColMat<usize, f64>,
    /// Diagonal of the mass matrix `D`, |V| entries, all positive; sums to the total area.
    pub mass: Vec<f64>,
    /// Face areas used (after mollification), |F| entries.
    pub face_areas: Vec<f64>,
    /// The mollification `ε` added to every edge length (0 when off or not needed).
    pub mollify_epsilon: f64,
    /// Number of connected components of the mesh.
    pub n_components: usize,
    /// Component label of every vertex (|V| entries, see [`TriMesh::components`]).
    pub components: Vec<u32>,
    /// The options used.
    pub options: LaplacianOptions,
}

impl Laplacian {
    /// Builds `S` and `D` for `mesh`.
    ///
    /// Errors: [`OperatorError::DegenerateFace`] when a face has `area <= area_rel · l_max²`
    /// and `mollify` is off.
    pub fn new(mesh: &TriMesh, options: &LaplacianOptions) -> Result<Self, OperatorError> {
        let faces = mesh.faces();
        let n = mesh.n_vertices();
        let mut lengths = face_edge_lengths(mesh.vertices(), faces);
        let eps =
            if options.mollify { mollify_epsilon(&lengths, options.mollify_rel) } else { 0.0 };
        if eps > 0.0 {
            for l in &mut lengths {
                *l = l.map(|x| x + eps);
            }
        }
        let mut areas = Vec::with_capacity(faces.len());
        for (f, l) in lengths.iter().enumerate() {
            let a = triangle_area(*l);
            let lmax = l[0].max(l[1]).max(l[2]);
            if !(a > options.area_rel * lmax * lmax) || !a.is_finite() {
                return Err(OperatorError::DegenerateFace { face: f, area: a });
            }
            areas.push(a);
        }

        let mut triplets = Vec::with_capacity(12 * faces.len());
        let mut mass = vec![0.0; n];
        for ((f, l), &area) in faces.iter().zip(&lengths).zip(&areas) {
            let cot = corner_cotangents(*l, area);
            for c in 0..3 {
                let j = f[(c + 1) % 3] as usize;
                let k = f[(c + 2) % 3] as usize;
                let w = 0.5 * cot[c];
                triplets.push(Triplet::new(j, k, -w));
                triplets.push(Triplet::new(k, j, -w));
                triplets.push(Triplet::new(j, j, w));
                triplets.push(Triplet::new(k, k, w));
            }
            match options.mass {
                MassKind::Lumped => {
                    for &v in f {
                        mass[v as usize] += area / 3.0;
                    }
                }
                MassKind::Voronoi => {
                    let share = voronoi_shares(*l, cot, area);
                    for (c, &v) in f.iter().enumerate() {
                        mass[v as usize] += share[c];
                    }
                }
            }
        }
        for (v, &m) in mass.iter().enumerate() {
            if !(m > 0.0 && m.is_finite()) {
                return Err(OperatorError::BadMass { vertex: v, mass: m });
            }
        }
        let stiffness = SparseColMat::try_new_from_triplets(n, n, &triplets)
            .map_err(|e| OperatorError::Assembly(crate::util::solver_failure(&e).to_owned()))?;
        let (n_components, components) = mesh.components();
        let key =
            BasisKey { mesh: mesh.content_hash(), mass: options.mass, mollify: options.mollify };
        Ok(Self {
            key,
            stiffness,
            mass,
            face_areas: areas,
            mollify_epsilon: eps,
            n_components,
            components,
            options: *options,
        })
    }

    /// |V|.
    pub fn n(&self) -> usize {
        self.mass.len()
    }

    /// Total area `Σ a_i`.
    pub fn total_area(&self) -> f64 {
        self.mass.iter().sum()
    }

    /// `y = S x` for a single vector.
    pub fn apply_stiffness(&self, x: &[f64], y: &mut [f64]) {
        let s = self.stiffness.as_ref();
        y.iter_mut().for_each(|v| *v = 0.0);
        let cp = s.col_ptr();
        let ri = s.row_idx();
        let val = s.val();
        for j in 0..s.ncols() {
            let xj = x[j];
            for p in cp[j]..cp[j + 1] {
                y[ri[p]] += val[p] * xj;
            }
        }
    }
}

/// Mixed Voronoi area shares of the three corners (Meyer et al. 2003).
fn voronoi_shares(l: [f64; 3], cot: [f64; 3], area: f64) -> [f64; 3] {
    // Corner c is obtuse when cot θ_c < 0.
    if let Some(obtuse) = (0..3).find(|&c| cot[c] < 0.0) {
        let mut s = [area / 4.0; 3];
        s[obtuse] = area / 2.0;
        return s;
    }
    let sq = l.map(|x| x * x);
    // Corner c touches the edges opposite corners c+1 and c+2; the Voronoi part of the edge
    // opposite corner d is |e_d|² cot θ_d / 8.
    let mut s = [0.0; 3];
    for c in 0..3 {
        let a = (c + 1) % 3;
        let b = (c + 2) % 3;
        s[c] = (sq[a] * cot[a] + sq[b] * cot[b]) / 8.0;
    }
    s
}
