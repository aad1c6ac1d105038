//! # cfm — dense correspondences between deformable shapes
//!
//! The numerical library behind the `cfm` command-line tool and REST service: functional maps
//! and coupled functional maps (Eynard, Rodolà, Glashoff, Bronstein, 3DV 2016) between
//! triangle meshes, from mesh import to evaluated point maps. Nothing but the `service` module
//! depends on HTTP; with `default-features = false` the crate builds without the service and
//! plot dependencies (features `service`, `plots`, `cli`).
//!
//! ## Layers
//! Each module uses only the ones above it in this list.
//! * [`util`]: a seeded random generator, two-thread joins.
//! * [`mesh`]: import (OFF, PLY, OBJ), validation, topology, content hash; generated shapes
//!   ([`mesh::synthetic`], e.g. the demo pair).
//! * [`geometry`]: per-face quantities from edge lengths; vertex samples
//!   ([`geometry::sampling`]).
//! * [`spectral`]: the cotangent Laplacian ([`spectral::laplacian`], paper eq. 13), its
//!   eigenbasis, the unit-area basis ([`spectral::UnitAreaBasis`]), the basis file format.
//! * [`descriptors`] (HKS, WKS, landmark kernels, blobs, SHOT, and the one recipe from fields
//!   to coefficients, [`descriptors::coefficients`]) and [`geodesic`] (heat method, edge graph).
//! * [`fmap`]: the functional-map solvers: FM baselines (eq. 4), CFM (eq. 10), FMN (eq. 11),
//!   the funnel weight (eq. 14), the optimisers.
//! * [`pointmap`] (functional ↔ point maps, exact nearest neighbours) and [`refine`] (ZoomOut,
//!   ICP).
//! * [`eval`]: geodesic error curves, coverage, orientation of a point map.
//! * [`pipeline`]: the default matching path behind `cfm match` and `POST /match`.
//! * [`experiments`]: the paper's Figs. 3 and 5–7.
//! * `service` (feature `service`): the REST shell over all of it, and `viewer` (the same
//!   feature): the browser page that shows a match.
//!
//! `§x.y` in these docs refers to the sections of `docs/MATH.md` in the repository, the
//! statement of the mathematics and conventions; `docs/ARCHITECTURE.md` maps the layers to
//! files and follows one request through them.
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
//! * A point map `target_to_source` has one source vertex per target vertex.
//!
//! ## Example: match two shapes
//! ```
//! use cfm::mesh::{MeshOptions, TriMesh, synthetic};
//! use cfm::pipeline::{self, MatchOptions};
//!
//! // Two shapes with a known correspondence (the `cfm demo` pair, small).
//! let pair = synthetic::demo_pair(3, 1);
//! let opts = MeshOptions::default();
//! let x = TriMesh::try_new(pair.source.0, pair.source.1, &opts)?;
//! let y = TriMesh::try_new(pair.target.0, pair.target.1, &opts)?;
//! let m = MatchOptions { k: 40, k_init: 15, ..Default::default() };
//! let r = pipeline::match_shapes(&x, &y, &m, None)?;
//! assert_eq!(r.target_to_source.len(), y.n_vertices());
//! assert_eq!((r.c1.nrows(), r.c1.ncols()), (40, 40));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! ## Example: an eigenbasis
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
#[cfg(feature = "service")]
pub mod viewer;
