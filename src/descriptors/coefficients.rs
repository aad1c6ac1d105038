//! The one recipe from descriptor fields to spectral coefficients (docs/MATH.md §3), shared by
//! the matching pipeline, the reflective self-map, the service and the paper experiments.

use faer::Mat;

use super::{DescriptorError, drop_zero_columns, normalize_columns, project};
use crate::spectral::UnitAreaBasis;

/// What [`coefficients`] returns: the coefficients of the kept descriptor columns on both
/// shapes and the normalised fields they come from.
#[derive(Debug, Clone)]
pub struct Coefficients {
    /// `A = Φ_kᵀ D_X F'` (k×q'): column p is the coefficient vector of kept function p on X,
    /// in the unit-area basis (`Φ_k` the first k unit-area eigenvectors, `D_X` the unit-area
    /// mass).
    pub a: Mat<f64>,
    /// `B = Ψ_kᵀ D_Y G'` (k×q'), the same on Y.
    pub b: Mat<f64>,
    /// `F'` (n_X×q'): the kept columns of F, each of unit D-norm in the unit-area mass of X
    /// (the fields of the FM's multiplication and orientation operators).
    pub f: Mat<f64>,
    /// `G'` (n_Y×q'): the same on Y.
    pub g: Mat<f64>,
    /// Indices (into the q columns given, ascending) of the q' kept columns.
    pub kept: Vec<usize>,
}

impl Coefficients {
    /// Number q' of kept descriptor columns.
    pub fn q(&self) -> usize {
        self.kept.len()
    }
}

/// Descriptor coefficients in the unit-area bases: every column of `f` (n_X×q, on X) is
/// D-normalised in the unit-area mass of X (`ux.mass`) and every column of `g` (n_Y×q, on Y)
/// in that of Y ([`normalize_columns`]); every column that is a zero column on either shape is
/// dropped on both ([`drop_zero_columns`]); the rest is projected on the first `k` unit-area
/// eigenvectors of each shape ([`project`]): `A = Φ_kᵀ D_X F'`, `B = Ψ_kᵀ D_Y G'`, both k×q'.
///
/// Because everything is in unit-area units, the result is the same for a mesh and any
/// uniformly scaled copy of it (to rounding), and A, B have the same scale on both shapes
/// whatever their units.
///
/// # Errors
/// [`DescriptorError::ColumnMismatch`] when F and G have different column counts,
/// [`DescriptorError::WrongRows`] when a field does not have one row per vertex of its basis,
/// [`DescriptorError::InvalidParameter`] (`k`) when `k` is 0 or exceeds a basis, and
/// [`DescriptorError::Empty`] when no column is left.
pub fn coefficients(
    ux: &UnitAreaBasis,
    uy: &UnitAreaBasis,
    mut f: Mat<f64>,
    mut g: Mat<f64>,
    k: usize,
) -> Result<Coefficients, DescriptorError> {
    if k == 0 || k > ux.k() || k > uy.k() {
        return Err(DescriptorError::InvalidParameter { name: "k", value: k as f64 });
    }
    if f.ncols() != g.ncols() {
        return Err(DescriptorError::ColumnMismatch { x: f.ncols(), y: g.ncols() });
    }
    for (field, u) in [(&f, ux), (&g, uy)] {
        if field.nrows() != u.n() {
            return Err(DescriptorError::WrongRows { expected: u.n(), got: field.nrows() });
        }
    }
    normalize_columns(f.as_mut(), &ux.mass)?;
    normalize_columns(g.as_mut(), &uy.mass)?;
    let kept = drop_zero_columns(f.as_ref(), &ux.mass, g.as_ref(), &uy.mass)?;
    if kept.kept.is_empty() {
        return Err(DescriptorError::Empty);
    }
    let a = project(ux.phi(k), &ux.mass, kept.f.as_ref())?;
    let b = project(uy.phi(k), &uy.mass, kept.g.as_ref())?;
    Ok(Coefficients { a, b, f: kept.f, g: kept.g, kept: kept.kept })
}
