//! Descriptor fields on a mesh and their spectral coefficients (docs/MATH.md §3).
//!
//! # Conventions
//! * A descriptor field is a dense `n×q` matrix (`n` = |V|): **column `p` is the `p`-th
//!   function**, row `x` its value at vertex `x` (§0: `F` on X, `G` on Y).
//! * Coefficients `A = ΦᵀDF` are `k×q` ([`project`]); column `p` of `A` is the coefficient
//!   vector of function `p` (paper: `A_paper = Aᵀ`).
//! * **Scale.** Everything scale-dependent is computed on the unit-area copy of the shape
//!   ([`UnitAreaBasis`]): scaling a mesh by `s = 1/sqrt(A)` multiplies `D` by `1/A`, the eigenvalues
//!   by `A` and the D-orthonormal eigenvectors by `sqrt(A)`. HKS/WKS/landmark kernels and
//!   Gaussian blobs are therefore identical for a mesh and any scaled copy of it; heat times
//!   `t`, log-energies `e`, σ_W and σ_b are in unit-area units. The zero-column threshold of
//!   [`drop_zero_columns`] and [`normalize_columns`] is also applied to unit-area norms.
//! * **The recipe.** [`coefficients`] turns the fields of two shapes into the coefficients
//!   A, B of a functional-map problem: D-normalised in the unit-area mass, zero columns dropped
//!   on both shapes, projected on the first k unit-area eigenvectors. Every caller (pipeline,
//!   service, experiments) goes through it.
//! * Spectral descriptors depend on the eigenvectors only through sign- and
//!   rotation-invariant combinations (`φ_i(x)²`, `φ_i(l)φ_i(x)`, summed with weights depending
//!   on λ_i only), so they are well defined for repeated eigenvalues **provided the basis
//!   does not cut an eigenspace in two** (choose `k` accordingly on symmetric shapes).
//!
//! # Defaults (pyFM)
//! HKS: 100 log-spaced times, scaled. WKS: 100 energies, σ factor 7, scaled. Landmark
//! kernels: **(choice)** [`LANDMARK_NUM_SCALES`] = 10 scales per landmark (pyFM computes 100
//! per landmark and then subsamples columns; 10 keeps `q = 10·L` comparable to the
//! 100-column full descriptors for ~10 landmarks). Gaussian blobs: σ_b = 0.05
//! ([`DEFAULT_BLOB_SIGMA`]).

#![allow(non_snake_case)]

mod coefficients;
pub mod shot;

pub use coefficients::{Coefficients, coefficients};

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par};
use thiserror::Error;

use crate::geodesic::{GeodesicError, HeatGeodesics};
use crate::geometry::v3::{cross, dot};
use crate::spectral::{SpectralBasis, UnitAreaBasis};
use crate::util::{col_slice, unit_row_stride};

/// Eigenvalues at or below this (on the unit-area spectrum) count as zero (pyFM's WKS
/// threshold, used here for the HKS time range too).
pub const ZERO_EIGENVALUE: f64 = 1e-5;

/// A column whose unit-area D-norm `‖f‖_D / sqrt(Σ D)` is below this is a zero column (§3).
pub const ZERO_COLUMN_TOL: f64 = 1e-12;

/// Default number of time/energy scales per landmark for [`landmark_hks`] / [`landmark_wks`].
pub const LANDMARK_NUM_SCALES: usize = 10;

/// Default Gaussian blob width σ_b on unit-area shapes (§3.4).
pub const DEFAULT_BLOB_SIGMA: f64 = 0.05;

/// Errors of descriptor construction and validation.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum DescriptorError {
    /// A field or vector has the wrong number of rows (must be |V|).
    #[error("descriptor field has {got} rows, expected {expected} (one per vertex)")]
    WrongRows {
        /// |V| of the shape.
        expected: usize,
        /// Rows given.
        got: usize,
    },
    /// A NaN or infinite entry (the first one in column-major order).
    #[error("descriptor value at row {row}, column {col} is not finite")]
    NonFinite {
        /// Vertex (row) index.
        row: usize,
        /// Function (column) index.
        col: usize,
    },
    /// A landmark is not a vertex of the shape.
    #[error("landmark #{index} is vertex {landmark}, but the shape has {n_vertices} vertices")]
    LandmarkOutOfRange {
        /// Position in the landmark list.
        index: usize,
        /// The offending vertex index.
        landmark: usize,
        /// |V|.
        n_vertices: usize,
    },
    /// No columns (or no landmarks, or no scales).
    #[error("empty descriptor: no columns, landmarks or scales")]
    Empty,
    /// The two shapes' fields have different numbers of columns.
    #[error("descriptor column counts differ: {x} on X, {y} on Y")]
    ColumnMismatch {
        /// Columns of F.
        x: usize,
        /// Columns of G.
        y: usize,
    },
    /// A parameter is out of its domain.
    #[error("parameter {name} = {value} is out of range")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// The basis has too few non-zero eigenvalues to build the scale grid.
    #[error("need at least {needed} eigenvalue above 1e-5 (unit area), got {got}: use a larger k")]
    TooFewEigenvalues {
        /// Required count.
        needed: usize,
        /// Available.
        got: usize,
    },
    /// More samples requested than vertices.
    #[error("requested {requested} samples from a shape with {n_vertices} vertices")]
    TooManySamples {
        /// Requested sample count.
        requested: usize,
        /// |V|.
        n_vertices: usize,
    },
    /// The geodesic engine failed.
    #[error(transparent)]
    Geodesic(#[from] GeodesicError),
}

/// Options of [`hks`] and [`landmark_hks`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HksOptions {
    /// Number of time samples (default 100; [`HksOptions::landmarks`] uses 10).
    pub num_t: usize,
    /// Number of eigenpairs used (`None` = all of the basis).
    pub k: Option<usize>,
    /// Divide each time's column by `Σ_i exp(−tλ_i)` (pyFM `scaled=True`, default).
    pub scaled: bool,
}

impl Default for HksOptions {
    fn default() -> Self {
        Self { num_t: 100, k: None, scaled: true }
    }
}

impl HksOptions {
    /// The landmark default: [`LANDMARK_NUM_SCALES`] times, all eigenpairs, scaled.
    pub fn landmarks() -> Self {
        Self { num_t: LANDMARK_NUM_SCALES, ..Self::default() }
    }
}

/// Options of [`wks`] and [`landmark_wks`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WksOptions {
    /// Number of energies (default 100; [`WksOptions::landmarks`] uses 10).
    pub num_e: usize,
    /// Number of eigenpairs used (`None` = all of the basis).
    pub k: Option<usize>,
    /// Divide each energy's column by the sum of its weights (pyFM `scaled=True`, default).
    pub scaled: bool,
    /// `σ_W = sigma_factor · (e_max − e_min) / num_e` (default 7).
    pub sigma_factor: f64,
}

impl Default for WksOptions {
    fn default() -> Self {
        Self { num_e: 100, k: None, scaled: true, sigma_factor: 7.0 }
    }
}

impl WksOptions {
    /// The landmark default: [`LANDMARK_NUM_SCALES`] energies, otherwise as `default()`.
    pub fn landmarks() -> Self {
        Self { num_e: LANDMARK_NUM_SCALES, ..Self::default() }
    }
}

/// WKS log-energy grid and bandwidth (unit-area units).
#[derive(Debug, Clone, PartialEq)]
pub struct WksGrid {
    /// Log-energies `e_s`, `num_e` entries, ascending.
    pub energies: Vec<f64>,
    /// Gaussian bandwidth σ_W in log-eigenvalue units.
    pub sigma: f64,
}

fn used_k(u: &UnitAreaBasis, k: Option<usize>) -> Result<usize, DescriptorError> {
    match k {
        None => Ok(u.k()),
        Some(0) => Err(DescriptorError::Empty),
        Some(k) if k > u.k() => {
            Err(DescriptorError::InvalidParameter { name: "k", value: k as f64 })
        }
        Some(k) => Ok(k),
    }
}

/// (first eigenvalue above [`ZERO_EIGENVALUE`], largest used eigenvalue) of the unit-area
/// spectrum truncated to `k`; errors unless one exists. When they are equal (one
/// eigenvalue, or one eigenspace, as the first pairs of a sphere or a torus), the range is
/// that value widened by a factor `e^{±1/2}` (one unit of `ln λ` wide).
fn positive_range(u: &UnitAreaBasis, k: usize) -> Result<(f64, f64), DescriptorError> {
    let pos: Vec<f64> =
        u.eigenvalues[..k].iter().copied().filter(|&l| l > ZERO_EIGENVALUE).collect();
    match (pos.first(), pos.last()) {
        (Some(&lo), Some(&hi)) if hi > lo * (1.0 + 1e-9) => Ok((lo, hi)),
        (Some(&lo), Some(_)) => Ok((lo * (-0.5f64).exp(), lo * 0.5f64.exp())),
        _ => Err(DescriptorError::TooFewEigenvalues { needed: 1, got: 0 }),
    }
}

fn geomspace(a: f64, b: f64, n: usize) -> Vec<f64> {
    linspace(a.ln(), b.ln(), n).into_iter().map(f64::exp).collect()
}

fn linspace(a: f64, b: f64, n: usize) -> Vec<f64> {
    match n {
        0 => vec![],
        1 => vec![a],
        _ => (0..n).map(|i| a + (b - a) * i as f64 / (n - 1) as f64).collect(),
    }
}

/// The HKS times (unit-area units): `num_t` values log-spaced from `4 ln10 / λ_{k−1}` to
/// `4 ln10 / λ_1` (λ_1 = first eigenvalue above [`ZERO_EIGENVALUE`]), ascending.
pub fn hks_times(basis: &SpectralBasis, opts: &HksOptions) -> Result<Vec<f64>, DescriptorError> {
    let u = UnitAreaBasis::new(basis);
    times_of(&u, opts)
}

fn times_of(u: &UnitAreaBasis, opts: &HksOptions) -> Result<Vec<f64>, DescriptorError> {
    if opts.num_t == 0 {
        return Err(DescriptorError::Empty);
    }
    let k = used_k(u, opts.k)?;
    let (lo, hi) = positive_range(u, k)?;
    let c = 4.0 * std::f64::consts::LN_10;
    Ok(geomspace(c / hi, c / lo, opts.num_t))
}

/// The WKS energy grid of §3.2: `e_min = ln λ_1`, `e_max = ln λ_{k−1}` (unit area, only
/// `λ > 1e−5`), `σ = sigma_factor (e_max − e_min)/num_e`, then `e_min += 2σ`, `e_max −= 2σ`,
/// `num_e` energies by linspace.
pub fn wks_grid(basis: &SpectralBasis, opts: &WksOptions) -> Result<WksGrid, DescriptorError> {
    grid_of(&UnitAreaBasis::new(basis), opts)
}

fn grid_of(u: &UnitAreaBasis, opts: &WksOptions) -> Result<WksGrid, DescriptorError> {
    if opts.num_e == 0 {
        return Err(DescriptorError::Empty);
    }
    if !(opts.sigma_factor > 0.0 && opts.sigma_factor.is_finite()) {
        return Err(DescriptorError::InvalidParameter {
            name: "sigma_factor",
            value: opts.sigma_factor,
        });
    }
    let k = used_k(u, opts.k)?;
    let (lo, hi) = positive_range(u, k)?;
    let (mut e_min, mut e_max) = (lo.ln(), hi.ln());
    let sigma = opts.sigma_factor * (e_max - e_min) / opts.num_e as f64;
    e_min += 2.0 * sigma;
    e_max -= 2.0 * sigma;
    Ok(WksGrid { energies: linspace(e_min, e_max, opts.num_e), sigma })
}

/// Scale weights `W[s][i]` (already divided by the scaling when `scaled`), q×k.
fn heat_weights(u: &UnitAreaBasis, k: usize, times: &[f64], scaled: bool) -> Vec<Vec<f64>> {
    times
        .iter()
        .map(|&t| {
            let w: Vec<f64> = u.eigenvalues[..k].iter().map(|&l| (-t * l).exp()).collect();
            let s = if scaled { w.iter().sum::<f64>() } else { 1.0 };
            w.into_iter().map(|x| x / s).collect()
        })
        .collect()
}

fn wave_weights(u: &UnitAreaBasis, k: usize, grid: &WksGrid, scaled: bool) -> Vec<Vec<f64>> {
    let s2 = 2.0 * grid.sigma * grid.sigma;
    grid.energies
        .iter()
        .map(|&e| {
            let w: Vec<f64> = u.eigenvalues[..k]
                .iter()
                .map(
                    |&l| if l > ZERO_EIGENVALUE { (-(e - l.ln()).powi(2) / s2).exp() } else { 0.0 },
                )
                .collect();
            let s = if scaled { w.iter().sum::<f64>() } else { 1.0 };
            w.into_iter().map(|x| if s > 0.0 { x / s } else { 0.0 }).collect()
        })
        .collect()
}

/// `out[x, s] = Σ_i W[s][i] φ_i(x)²` (n×q).
fn diagonal_kernel(u: &UnitAreaBasis, k: usize, w: &[Vec<f64>]) -> Mat<f64> {
    let n = u.n();
    let mut sq = Mat::<f64>::zeros(n, k);
    for i in 0..k {
        let src = u.eigenvectors.col(i);
        for (d, &x) in sq.col_as_slice_mut(i).iter_mut().zip(src.iter()) {
            *d = x * x;
        }
    }
    let wt = Mat::<f64>::from_fn(k, w.len(), |i, s| w[s][i]);
    let mut out = Mat::<f64>::zeros(n, w.len());
    matmul(out.as_mut(), Accum::Replace, sq.as_ref(), wt.as_ref(), 1.0, Par::Seq);
    out
}

/// `out[x, l·q + s] = Σ_i W[s][i] φ_i(l) φ_i(x)` (n×(L·q)).
fn landmark_kernel(u: &UnitAreaBasis, k: usize, w: &[Vec<f64>], lms: &[usize]) -> Mat<f64> {
    let phi = u.eigenvectors.as_ref().subcols(0, k);
    let q = w.len();
    let m = Mat::<f64>::from_fn(k, lms.len() * q, |i, c| {
        let (l, s) = (c / q, c % q);
        w[s][i] * phi[(lms[l], i)]
    });
    let mut out = Mat::<f64>::zeros(u.n(), lms.len() * q);
    matmul(out.as_mut(), Accum::Replace, phi, m.as_ref(), 1.0, Par::Seq);
    out
}

/// Heat kernel signature (§3.1) on the unit-area copy: n×num_t, column `s` is
/// `Σ_{i<k} exp(−t_s λ_i) φ_i(x)²` at the times of [`hks_times`] (ascending), divided by
/// `Σ_i exp(−t_s λ_i)` when `scaled`.
pub fn hks(basis: &SpectralBasis, opts: &HksOptions) -> Result<Mat<f64>, DescriptorError> {
    hks_every(basis, opts, 1)
}

/// Every `step`-th column of [`hks`] (times 0, step, 2·step, … of the same grid; pyFM's
/// `subsample_step`), computed alone: n×⌈num_t/step⌉. `step = 0` is taken as 1.
pub fn hks_every(
    basis: &SpectralBasis,
    opts: &HksOptions,
    step: usize,
) -> Result<Mat<f64>, DescriptorError> {
    let u = UnitAreaBasis::new(basis);
    let times: Vec<f64> = times_of(&u, opts)?.into_iter().step_by(step.max(1)).collect();
    hks_at(&u, &times, opts)
}

/// HKS at caller-chosen times (unit-area units; `opts.num_t` is ignored): n×times.len().
pub fn hks_with_times(
    basis: &SpectralBasis,
    times: &[f64],
    opts: &HksOptions,
) -> Result<Mat<f64>, DescriptorError> {
    hks_at(&UnitAreaBasis::new(basis), times, opts)
}

fn check_times(times: &[f64]) -> Result<(), DescriptorError> {
    if times.is_empty() {
        return Err(DescriptorError::Empty);
    }
    for &t in times {
        if !(t > 0.0 && t.is_finite()) {
            return Err(DescriptorError::InvalidParameter { name: "t", value: t });
        }
    }
    Ok(())
}

fn hks_at(
    u: &UnitAreaBasis,
    times: &[f64],
    opts: &HksOptions,
) -> Result<Mat<f64>, DescriptorError> {
    check_times(times)?;
    let k = used_k(u, opts.k)?;
    Ok(diagonal_kernel(u, k, &heat_weights(u, k, times, opts.scaled)))
}

/// Wave kernel signature (§3.2) on the unit-area copy: n×num_e, column `s` is
/// `Σ_{i<k, λ_i>1e−5} exp(−(e_s − ln λ_i)²/(2σ²)) φ_i(x)²` on the grid of [`wks_grid`],
/// divided by the sum of the weights when `scaled`.
pub fn wks(basis: &SpectralBasis, opts: &WksOptions) -> Result<Mat<f64>, DescriptorError> {
    wks_every(basis, opts, 1)
}

/// Every `step`-th column of [`wks`] (columns 0, step, 2·step, … of the same grid; pyFM's
/// `subsample_step`), computed alone: n×⌈num_e/step⌉. `step = 0` is taken as 1.
pub fn wks_every(
    basis: &SpectralBasis,
    opts: &WksOptions,
    step: usize,
) -> Result<Mat<f64>, DescriptorError> {
    let u = UnitAreaBasis::new(basis);
    let mut grid = grid_of(&u, opts)?;
    grid.energies = grid.energies.into_iter().step_by(step.max(1)).collect();
    let k = used_k(&u, opts.k)?;
    Ok(diagonal_kernel(&u, k, &wave_weights(&u, k, &grid, opts.scaled)))
}

/// Checks that every landmark is a vertex index below `n_vertices` and that there is one.
pub fn validate_landmarks(landmarks: &[usize], n_vertices: usize) -> Result<(), DescriptorError> {
    if landmarks.is_empty() {
        return Err(DescriptorError::Empty);
    }
    for (index, &l) in landmarks.iter().enumerate() {
        if l >= n_vertices {
            return Err(DescriptorError::LandmarkOutOfRange { index, landmark: l, n_vertices });
        }
    }
    Ok(())
}

/// Landmark heat kernels (§3.3, pyFM `lm_HKS`) on the unit-area copy: n×(L·num_t) with
/// column `l·num_t + s` = `Σ_i exp(−t_s λ_i) φ_i(landmarks[l]) φ_i(x)` (landmark-major, times
/// of [`hks_times`] with `opts`), divided by `Σ_i exp(−t_s λ_i)` when `scaled`. Use
/// [`HksOptions::landmarks`] for the 10-scale default.
pub fn landmark_hks(
    basis: &SpectralBasis,
    landmarks: &[usize],
    opts: &HksOptions,
) -> Result<Mat<f64>, DescriptorError> {
    let u = UnitAreaBasis::new(basis);
    validate_landmarks(landmarks, u.n())?;
    let times = times_of(&u, opts)?;
    let k = used_k(&u, opts.k)?;
    Ok(landmark_kernel(&u, k, &heat_weights(&u, k, &times, opts.scaled), landmarks))
}

/// Landmark wave kernels (§3.3, pyFM `lm_WKS`): n×(L·num_e), column `l·num_e + s` =
/// `Σ_{λ_i>1e−5} w_s(λ_i) φ_i(landmarks[l]) φ_i(x)` with the weights and grid of [`wks`].
/// Use [`WksOptions::landmarks`] for the 10-scale default.
pub fn landmark_wks(
    basis: &SpectralBasis,
    landmarks: &[usize],
    opts: &WksOptions,
) -> Result<Mat<f64>, DescriptorError> {
    let u = UnitAreaBasis::new(basis);
    validate_landmarks(landmarks, u.n())?;
    let grid = grid_of(&u, opts)?;
    let k = used_k(&u, opts.k)?;
    Ok(landmark_kernel(&u, k, &wave_weights(&u, k, &grid, opts.scaled), landmarks))
}

/// Gaussian blobs (§3.4): `out[x, l] = exp(−d[x, l]² / (2σ_b²))` for an n×L matrix of
/// distances `d` (column l = distances from landmark l, **unit-area units**). Infinite
/// distances (other components) give 0; NaN or negative entries are rejected.
pub fn gaussian_blobs(dist: MatRef<'_, f64>, sigma_b: f64) -> Result<Mat<f64>, DescriptorError> {
    if !(sigma_b > 0.0 && sigma_b.is_finite()) {
        return Err(DescriptorError::InvalidParameter { name: "sigma_b", value: sigma_b });
    }
    if dist.ncols() == 0 {
        return Err(DescriptorError::Empty);
    }
    for col in 0..dist.ncols() {
        for row in 0..dist.nrows() {
            if !(dist[(row, col)] >= 0.0) {
                return Err(DescriptorError::NonFinite { row, col });
            }
        }
    }
    let s2 = 2.0 * sigma_b * sigma_b;
    Ok(Mat::from_fn(dist.nrows(), dist.ncols(), |r, c| (-dist[(r, c)].powi(2) / s2).exp()))
}

/// Geodesic Gaussian blobs centred at `landmarks`: heat-method distances from `geo`
/// (one batched solve), converted to unit-area units by `1/sqrt(geo.total_area())`, then
/// [`gaussian_blobs`]. n×L, column l = blob of `landmarks[l]`, equal to 1 at that vertex.
pub fn geodesic_blobs(
    geo: &HeatGeodesics,
    landmarks: &[usize],
    sigma_b: f64,
) -> Result<Mat<f64>, DescriptorError> {
    validate_landmarks(landmarks, geo.n_vertices())?;
    let mut d = geo.distances_from_each(landmarks)?;
    let s = 1.0 / geo.total_area().sqrt();
    for c in 0..d.ncols() {
        for r in 0..d.nrows() {
            d[(r, c)] *= s;
        }
    }
    gaussian_blobs(d.as_ref(), sigma_b)
}

/// Validates a user-supplied descriptor field for a shape with `n_vertices` vertices:
/// [`DescriptorError::WrongRows`] unless it has one row per vertex, [`DescriptorError::Empty`]
/// without columns, [`DescriptorError::NonFinite`] naming the first NaN/∞ in column-major order.
pub fn validate_field(field: MatRef<'_, f64>, n_vertices: usize) -> Result<(), DescriptorError> {
    if field.nrows() != n_vertices {
        return Err(DescriptorError::WrongRows { expected: n_vertices, got: field.nrows() });
    }
    if field.ncols() == 0 {
        return Err(DescriptorError::Empty);
    }
    for col in 0..field.ncols() {
        for row in 0..field.nrows() {
            if !field[(row, col)].is_finite() {
                return Err(DescriptorError::NonFinite { row, col });
            }
        }
    }
    Ok(())
}

fn check_mass(rows: usize, mass: &[f64]) -> Result<(), DescriptorError> {
    if mass.len() != rows {
        return Err(DescriptorError::WrongRows { expected: mass.len(), got: rows });
    }
    Ok(())
}

/// D-norms `sqrt(f_pᵀ D f_p)` of the columns of `f` (n×q, `mass` = diagonal of D, n).
pub fn column_norms(f: MatRef<'_, f64>, mass: &[f64]) -> Result<Vec<f64>, DescriptorError> {
    check_mass(f.nrows(), mass)?;
    Ok((0..f.ncols())
        .map(|c| (0..f.nrows()).map(|r| mass[r] * f[(r, c)] * f[(r, c)]).sum::<f64>().sqrt())
        .collect())
}

fn is_zero_column(norm: f64, area: f64) -> bool {
    !(norm / area.sqrt() >= ZERO_COLUMN_TOL)
}

/// Normalises every column of `f` (n×q) in place to unit D-norm, `f_p ← f_p/sqrt(f_pᵀDf_p)`,
/// with this shape's own `mass` (§3). Zero columns (unit-area norm below
/// [`ZERO_COLUMN_TOL`]) are left unchanged; drop them with [`drop_zero_columns`] first.
/// Returns the norms before normalisation (mesh units).
pub fn normalize_columns(
    mut f: MatMut<'_, f64>,
    mass: &[f64],
) -> Result<Vec<f64>, DescriptorError> {
    let norms = column_norms(f.as_ref(), mass)?;
    let area: f64 = mass.iter().sum();
    for (c, &nrm) in norms.iter().enumerate() {
        if !is_zero_column(nrm, area) {
            for r in 0..f.nrows() {
                f[(r, c)] /= nrm;
            }
        }
    }
    Ok(norms)
}

/// Result of [`drop_zero_columns`].
#[derive(Debug, Clone)]
pub struct KeptColumns {
    /// F restricted to the kept columns, n_X×q'.
    pub f: Mat<f64>,
    /// G restricted to the kept columns, n_Y×q'.
    pub g: Mat<f64>,
    /// Indices (into the original q columns, ascending) of the q' kept columns.
    pub kept: Vec<usize>,
}

/// Drops, on **both** shapes, every column that is a zero column (unit-area D-norm below
/// [`ZERO_COLUMN_TOL`]) on either shape (§3). `f` is n_X×q with `mass_x`, `g` is n_Y×q with
/// `mass_y`. Returns the reduced F, G and the kept column indices.
pub fn drop_zero_columns(
    f: MatRef<'_, f64>,
    mass_x: &[f64],
    g: MatRef<'_, f64>,
    mass_y: &[f64],
) -> Result<KeptColumns, DescriptorError> {
    if f.ncols() != g.ncols() {
        return Err(DescriptorError::ColumnMismatch { x: f.ncols(), y: g.ncols() });
    }
    let nf = column_norms(f, mass_x)?;
    let ng = column_norms(g, mass_y)?;
    let (ax, ay): (f64, f64) = (mass_x.iter().sum(), mass_y.iter().sum());
    let kept: Vec<usize> = (0..f.ncols())
        .filter(|&c| !is_zero_column(nf[c], ax) && !is_zero_column(ng[c], ay))
        .collect();
    let pick = |m: MatRef<'_, f64>| Mat::from_fn(m.nrows(), kept.len(), |r, c| m[(r, kept[c])]);
    Ok(KeptColumns { f: pick(f), g: pick(g), kept })
}

/// Spectral coefficients `A = Φᵀ D F` (k×q) of the fields `f` (n×q) in the basis `phi`
/// (n×k, D-orthonormal), `mass` the diagonal of D (n). Column p of A is the coefficient
/// vector of function p. Use the same D as the one `phi` is orthonormal in (mesh units and
/// unit-area units give the same A for D-normalised `f`).
pub fn project(
    phi: MatRef<'_, f64>,
    mass: &[f64],
    f: MatRef<'_, f64>,
) -> Result<Mat<f64>, DescriptorError> {
    check_mass(phi.nrows(), mass)?;
    if f.nrows() != phi.nrows() {
        return Err(DescriptorError::WrongRows { expected: phi.nrows(), got: f.nrows() });
    }
    let df = Mat::<f64>::from_fn(f.nrows(), f.ncols(), |r, c| mass[r] * f[(r, c)]);
    let mut a = Mat::<f64>::zeros(phi.ncols(), f.ncols());
    matmul(a.as_mut(), Accum::Replace, phi.transpose(), df.as_ref(), 1.0, Par::Seq);
    Ok(a)
}

/// Geodesic farthest point sampling (§3.4) with the heat method: `q` vertices, the first is
/// `seed_vertex` (the spec's default is 0), one single-source heat query per sample.
pub fn farthest_point_sampling(
    geo: &HeatGeodesics,
    q: usize,
    seed_vertex: usize,
) -> Result<Vec<usize>, DescriptorError> {
    let n = geo.n_vertices();
    if q > n {
        return Err(DescriptorError::TooManySamples { requested: q, n_vertices: n });
    }
    validate_landmarks(&[seed_vertex], n)?;
    crate::geometry::sampling::farthest_points(n, q, seed_vertex, |v| Ok(geo.distances_from(&[v])?))
}

/// Descriptor multiplication operators (§4.3): for every column `f_p` of `f` (n×q), the k×k
/// matrix `Φᵀ D diag(f_p) Φ`, with `phi` n×k (D-orthonormal in `mass`). Exactly symmetric.
///
/// All q at once: entry (a, b ≥ a) of operator p is `Σ_v w_vp φ_va φ_vb` with `w = D f`, so
/// the operators are the rows of one product `Wᵀ P`, `P` (n × k(k+1)/2) holding the products
/// `φ_va φ_vb` of every vertex. It runs over blocks of 1024 vertices, so that each
/// block of `P` is built and used while in cache: `q·n·k(k+1)` flops in one GEMM per block,
/// about half those of q separate `Φᵀ (w_p ∘ Φ)` products.
pub fn multiplication_operators(
    phi: MatRef<'_, f64>,
    mass: &[f64],
    f: MatRef<'_, f64>,
) -> Result<Vec<Mat<f64>>, DescriptorError> {
    check_mass(phi.nrows(), mass)?;
    if f.nrows() != phi.nrows() {
        return Err(DescriptorError::WrongRows { expected: phi.nrows(), got: f.nrows() });
    }
    let (n, k, q) = (phi.nrows(), phi.ncols(), f.ncols());
    let (mut phi_own, mut f_own) = (None, None);
    let phi = unit_row_stride(phi, &mut phi_own);
    let f = unit_row_stride(f, &mut f_own);
    let pairs = k * (k + 1) / 2;
    let mut w = Mat::<f64>::zeros(ROW_BLOCK.min(n), q);
    let mut prod = Mat::<f64>::zeros(ROW_BLOCK.min(n), pairs);
    let mut acc = Mat::<f64>::zeros(q, pairs);
    for v0 in (0..n).step_by(ROW_BLOCK) {
        let nb = ROW_BLOCK.min(n - v0);
        let m = &mass[v0..v0 + nb];
        for p in 0..q {
            let src = &col_slice(f, p)[v0..v0 + nb];
            for ((d, &mv), &fv) in w.col_as_slice_mut(p)[..nb].iter_mut().zip(m).zip(src) {
                *d = mv * fv;
            }
        }
        let mut col = 0;
        for a in 0..k {
            let pa = &col_slice(phi, a)[v0..v0 + nb];
            for b in a..k {
                let pb = &col_slice(phi, b)[v0..v0 + nb];
                let dst = &mut prod.col_as_slice_mut(col)[..nb];
                for ((d, &x), &y) in dst.iter_mut().zip(pa).zip(pb) {
                    *d = x * y;
                }
                col += 1;
            }
        }
        let accum = if v0 == 0 { Accum::Replace } else { Accum::Add };
        let (wb, pb) = (w.as_ref().subrows(0, nb), prod.as_ref().subrows(0, nb));
        matmul(acc.as_mut(), accum, wb.transpose(), pb, 1.0, Par::Seq);
    }
    Ok((0..q)
        .map(|p| {
            let mut op = Mat::<f64>::zeros(k, k);
            let mut col = 0;
            for a in 0..k {
                for b in a..k {
                    op[(a, b)] = acc[(p, col)];
                    op[(b, a)] = acc[(p, col)];
                    col += 1;
                }
            }
            op
        })
        .collect())
}

/// Vertices per block of [`multiplication_operators`].
const ROW_BLOCK: usize = 1024;

/// Sign of the enclosed volume `Σ_t p_i·(p_j × p_k)/6` (about the centroid) of a triangle
/// list: +1 when the faces are wound with outward normals (or the volume is zero), −1 when
/// inward. One sign for the whole list: it assumes the faces already wind consistently, and
/// an open surface or several components may get the wrong one. The orientation score and
/// the orientation operators of the pipeline do not use it any more: they take the faces
/// rewound consistently and outward per component ([`crate::mesh::orient`]).
pub fn winding_sign(vertices: &[[f64; 3]], faces: &[[u32; 3]]) -> f64 {
    let n = vertices.len().max(1) as f64;
    let mut c = [0.0; 3];
    for p in vertices {
        for (cd, pd) in c.iter_mut().zip(p) {
            *cd += pd / n;
        }
    }
    let sub = |p: [f64; 3]| [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
    let mut vol = 0.0;
    for t in faces {
        let (a, b, d) = (
            sub(vertices[t[0] as usize]),
            sub(vertices[t[1] as usize]),
            sub(vertices[t[2] as usize]),
        );
        vol += dot(a, cross(b, d));
    }
    if vol < 0.0 { -1.0 } else { 1.0 }
}

/// Orientation operators (§4.3, pyFM's construction; Ren et al. 2018): for every column
/// `f_p` of `f` (n×q), the k×k matrix `R_p = Φᵀ D O_p Φ`, where
/// `(O_p g)(v) = (1/D_v) Σ_{t∋v} (A_t/3) ⟨n_t × ∇f_p, ∇g⟩_t` with per-face gradients and
/// per-face unit normals `n_t` from the winding of `faces`. `phi` is n×k (D-orthonormal),
/// `vertices` / `faces` the mesh. The result is multiplied by `sign`. For normals that point
/// outwards whatever the file's windings, pass the faces of
/// [`crate::mesh::TriMesh::outward_orientation`] (rewound consistently and outward per
/// component) and `sign = 1`, as the pipeline does. Face gradients are invariant to
/// scaling the mesh, and `A_t ⟨·,·⟩` too, so `R_p` depends on the basis and `f` only.
/// Degenerate faces (zero area) contribute nothing. Cost O(q·m·k) for the scatter over the
/// m faces plus O(q·n·k²) for the products with the basis (n vertices).
pub fn orientation_operators(
    vertices: &[[f64; 3]],
    faces: &[[u32; 3]],
    phi: MatRef<'_, f64>,
    f: MatRef<'_, f64>,
    sign: f64,
) -> Result<Vec<Mat<f64>>, DescriptorError> {
    let n = vertices.len();
    if phi.nrows() != n {
        return Err(DescriptorError::WrongRows { expected: n, got: phi.nrows() });
    }
    if f.nrows() != n {
        return Err(DescriptorError::WrongRows { expected: n, got: f.nrows() });
    }
    let (m, k) = (faces.len(), phi.ncols());
    // Per face: rotated edge vectors n×e_i / (2A) (the gradient of the hat function of corner
    // i) and the area.
    validate_field(f, n)?;
    let mut hat = Vec::with_capacity(m);
    let mut area = Vec::with_capacity(m);
    let mut normal = Vec::with_capacity(m);
    for t in faces {
        let p = [vertices[t[0] as usize], vertices[t[1] as usize], vertices[t[2] as usize]];
        let d = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
        let e = [d(p[2], p[1]), d(p[0], p[2]), d(p[1], p[0])];
        let nn = cross(e[2], d(p[2], p[0]));
        let len = dot(nn, nn).sqrt();
        if !(len.is_finite() && len > 0.0) {
            hat.push([[0.0; 3]; 3]);
            area.push(0.0);
            normal.push([0.0; 3]);
            continue;
        }
        let nu = [nn[0] / len, nn[1] / len, nn[2] / len];
        let s = 1.0 / len; // 1/(2A)
        let g = |e: [f64; 3]| {
            let c = cross(nu, e);
            [c[0] * s, c[1] * s, c[2] * s]
        };
        hat.push([g(e[0]), g(e[1]), g(e[2])]);
        area.push(0.5 * len);
        normal.push(nu);
    }
    // R_p[a, b] = Σ_t s_ta Σ_i c_pti φ_{t_i} b, with s_t = (A_t/3) Σ_{v∈t} Φ[v, :] and
    // c_pti = ⟨n_t × ∇f_p, hat_ti⟩ (so that ⟨n_t × ∇f_p, ∇g⟩_t = Σ_i c_pti g(t_i)). Gathered by
    // vertex, R_p = G_pᵀ Φ with G_p[v, :] = Σ_{(t, i): t_i = v} c_pti s_t (n×k): a scatter over
    // the faces, then one product per batch of descriptors.
    let (mut phi_own, mut f_own) = (None, None);
    let phi = unit_row_stride(phi, &mut phi_own);
    let f = unit_row_stride(f, &mut f_own);
    let mut s_rows = vec![0.0f64; m * k];
    for j in 0..k {
        let col = col_slice(phi, j);
        for (ti, t) in faces.iter().enumerate() {
            s_rows[ti * k + j] =
                area[ti] / 3.0 * (col[t[0] as usize] + col[t[1] as usize] + col[t[2] as usize]);
        }
    }
    let q = f.ncols();
    // Descriptors per batch: G of a batch (n × batch·k, row-major) within GATHER_BYTES.
    let batch = (GATHER_BYTES / (8 * k * n).max(1)).clamp(1, q.max(1));
    let mut g = vec![0.0f64; n * batch * k];
    let mut out = Vec::with_capacity(q);
    for p0 in (0..q).step_by(batch) {
        let nbat = batch.min(q - p0);
        let width = nbat * k;
        let g = &mut g[..n * width];
        g.fill(0.0);
        let fcols: Vec<&[f64]> = (p0..p0 + nbat).map(|p| col_slice(f, p)).collect();
        for (ti, t) in faces.iter().enumerate() {
            let hh = &hat[ti];
            let st = &s_rows[ti * k..(ti + 1) * k];
            for (b, fp) in fcols.iter().enumerate() {
                let mut grad = [0.0; 3];
                for (i, &v) in t.iter().enumerate() {
                    let fv = fp[v as usize];
                    for (gd, hd) in grad.iter_mut().zip(&hh[i]) {
                        *gd += fv * hd;
                    }
                }
                let x = cross(normal[ti], grad);
                for (i, &v) in t.iter().enumerate() {
                    let c = dot(x, hh[i]);
                    let row = &mut g[v as usize * width + b * k..v as usize * width + (b + 1) * k];
                    for (r, &sv) in row.iter_mut().zip(st) {
                        *r += c * sv;
                    }
                }
            }
        }
        // (G_p ᵀ Φ) for the batch at once: rows b·k .. (b+1)·k are R_p, p = p0 + b.
        let gm = MatRef::from_row_major_slice(g, n, width);
        let mut r = Mat::<f64>::zeros(width, k);
        matmul(r.as_mut(), Accum::Replace, gm.transpose(), phi, sign, Par::Seq);
        for b in 0..nbat {
            out.push(r.as_ref().subrows(b * k, k).to_owned());
        }
    }
    Ok(out)
}

/// Largest scatter buffer of [`orientation_operators`]: a batch of descriptors shares one
/// product with the basis.
const GATHER_BYTES: usize = 4 << 20;
