//! # cfm — dense correspondences between deformable shapes
//!
//! The numerical core of the `cfm` service and command-line tool: mesh import and validation,
//! the cotangent Laplacian, its eigenbasis, and (in later modules) functional maps, coupled
//! functional maps (Eynard, Rodolà, Glashoff, Bronstein, 3DV 2016), point maps and evaluation.
//! Nothing here depends on HTTP; the service and the CLI are thin shells over these modules.
//!
//! ## Conventions
//! * Indices are 0-based. Faces are triangles `[i, j, k]` (CCW for outward normals); polygons
//!   are fan-triangulated on import. Vertex numbering is never changed behind the caller's back:
//!   meshes with unreferenced vertices are rejected instead of compacted.
//! * `S` ([`spectral::laplacian::Laplacian::stiffness`]) is the cotangent stiffness matrix,
//!   |V|×|V|, symmetric **positive** semi-definite, `S[i,j] = −(cot α + cot β)/2`, `S·1 = 0`
//!   (opposite sign to libigl's `cotmatrix`). `D` ([`spectral::laplacian::Laplacian::mass`]) is
//!   diagonal: one third of the one-ring area by default.
//! * The eigenproblem is `S φ = λ D φ`; eigenvalues ascending in the mesh's own units (they
//!   scale as `1/s²` under scaling by `s`), eigenvectors D-orthonormal (`ΦᵀDΦ = I`), one exact
//!   zero eigenvalue per connected component. See [`spectral`].
//! * Coefficient vectors are columns: a functional map `C1` from shape X to shape Y is
//!   `k_Y×k_X` and maps X-coefficients to Y-coefficients (`C1 A ≈ B`).
//!
//! ## Example
//! ```
//! use cfm::mesh::{MeshOptions, TriMesh};
//! use cfm::spectral::laplacian::{Laplacian, LaplacianOptions};
//! use cfm::spectral::{eigenbasis, EigenOptions};
//!
//! // A unit icosphere: its Laplace–Beltrami eigenvalues approach l(l+1).
//! let (v, f) = cfm::mesh::synthetic::icosphere(3);
//! let mesh = TriMesh::try_new(v, f, &MeshOptions::default())?;
//! let lap = Laplacian::new(&mesh, &LaplacianOptions::default())?;
//! let basis = eigenbasis(&lap, &EigenOptions { k: 4, ..Default::default() }, None)?;
//! assert_eq!(basis.eigenvalues[0], 0.0);
//! assert!((basis.eigenvalues[1] - 2.0).abs() < 0.05);
//! assert!(basis.report.max_relative_residual < 1e-9);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![warn(missing_docs)]

pub mod descriptors;
pub mod eval;
pub mod experiments;
pub mod fmap;
pub mod geodesic;
pub mod geometry;
pub mod mesh;
pub mod pipeline;
pub mod pointmap;
pub mod refine;
#[cfg(feature = "service")]
pub mod service;
pub mod spectral;
pub mod util;
