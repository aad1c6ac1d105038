//! The unit-area copy of an eigenbasis (docs/MATH.md §1.1): the one basis type in which
//! descriptors, functional maps and point maps are computed, so that nothing depends on the
//! units of the meshes.
//!
//! Scaling a mesh by `s = 1/sqrt(A)` (A its total area, `Σ D_ii`) multiplies the mass `D` by
//! `1/A`, the eigenvalues by `A` and the D-orthonormal eigenvectors by `sqrt(A)`. The copy is
//! computed from the basis of the mesh as given, without touching the mesh.

use faer::{Mat, MatRef};

use crate::spectral::SpectralBasis;

/// The eigenbasis of the unit-area copy of a shape: `λ·A`, `Φ·sqrt(A)`, `D/A` with
/// `A = Σ D_ii` (the sum of the basis's mass).
///
/// The eigenvectors are orthonormal in the unit-area mass (`(Φ√A)ᵀ (D/A) (Φ√A) = I`), the
/// mass sums to 1, and all four fields are identical (to rounding) for a mesh and any
/// uniformly scaled copy of it.
#[derive(Debug, Clone)]
pub struct UnitAreaBasis {
    /// Total area `A = Σ D_ii` of the original shape (mesh units²).
    pub area: f64,
    /// `λ_i · A`, ascending, k entries (unit-area units).
    pub eigenvalues: Vec<f64>,
    /// `Φ · sqrt(A)`, n×k (column j is the unit-area φ_j), orthonormal in [`Self::mass`].
    pub eigenvectors: Mat<f64>,
    /// `D / A`, n entries, summing to 1.
    pub mass: Vec<f64>,
}

impl UnitAreaBasis {
    /// The unit-area copy of `basis`: `A = Σ mass`, then `λ·A`, `Φ·sqrt(A)` and `D/A`
    /// entry by entry (every pair of `basis` is kept).
    pub fn new(basis: &SpectralBasis) -> Self {
        let area: f64 = basis.mass.iter().sum();
        let r = area.sqrt();
        UnitAreaBasis {
            area,
            eigenvalues: basis.eigenvalues.iter().map(|l| l * area).collect(),
            eigenvectors: Mat::from_fn(
                basis.eigenvectors.nrows(),
                basis.eigenvectors.ncols(),
                |i, j| basis.eigenvectors[(i, j)] * r,
            ),
            mass: basis.mass.iter().map(|m| m / area).collect(),
        }
    }

    /// Number of eigenpairs.
    pub fn k(&self) -> usize {
        self.eigenvalues.len()
    }

    /// |V| (rows of the eigenvectors).
    pub fn n(&self) -> usize {
        self.eigenvectors.nrows()
    }

    /// The first `k` unit-area eigenvectors, n×k.
    ///
    /// # Panics
    /// If `k > self.k()`.
    pub fn phi(&self, k: usize) -> MatRef<'_, f64> {
        self.eigenvectors.as_ref().subcols(0, k)
    }
}
