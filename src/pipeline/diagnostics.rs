//! What the pipeline returns ([`MatchResult`]) and the figures it reports without ground
//! truth ([`Diagnostics`]): solver figures, the spectral energy and the orientation score.

use faer::{Mat, MatRef};
use serde::Serialize;

use crate::spectral::{SpectralBasis, UnitAreaBasis};

/// Solver diagnostics of a match.
#[derive(Debug, Clone, Serialize)]
pub struct Diagnostics {
    /// Iterations of the method's solver (0 for the closed-form FM).
    pub iterations: usize,
    /// Final objective (CFM) or NaN.
    pub objective: f64,
    /// `‖C2·C1 − I‖_F` of the initial maps.
    pub coupling_residual_initial: f64,
    /// `‖C2·C1 − I‖_F` of the final maps.
    pub coupling_residual: f64,
    /// Number of descriptor columns used.
    pub descriptors: usize,
    /// The ZoomOut energy of the final maps on the unit-area shapes,
    /// `Σ_y m_y ‖Ψ[y, :k_Y] − (Φ[:, :k_X] C1ᵀ)[π_YX(y)]‖²` (m_y the unit-area lumped mass of
    /// Y): how far `target_to_source` is from being the point map of a k-band functional map.
    /// Needs no ground truth; lower is more consistent.
    pub spectral_energy: f64,
    /// Orientation score of `target_to_source` ([`crate::eval::orientation::map_orientation`]): +1
    /// when every image triangle keeps its orientation, −1 for a mirror (left/right flipped)
    /// map. Needs no ground truth. NaN when every image triangle is degenerate.
    pub orientation: f64,
    /// The candidates of the orientation retry ([`super::MatchOptions::retry_below`]), the
    /// first run first; empty when the orientation score of the first run at the decision
    /// size ([`super::decision_size`]) was not below the threshold.
    pub orientation_retry: Vec<RetryCandidate>,
    /// With [`super::SampleSchedule::Both`], when the first run is kept: the scores of the two
    /// schedules' maps at [`super::schedule_decision_size`], `all` first, and which one went
    /// on ([`super::dominates`]); otherwise empty.
    pub schedules: Vec<super::ScheduleScores>,
    /// The vertex counts (source, target) of the meshes the pipeline ran on when the pair was
    /// matched through proxies ([`super::ProxyPlan`]; a mesh below the threshold counts its
    /// own vertices); `None` at full resolution.
    pub proxy: Option<(usize, usize)>,
}

/// Where a candidate of the orientation retry started from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RetryStart {
    /// The first run: the initial map from the descriptors as configured.
    Descriptors,
    /// The initial map from descriptors on half as many eigenpairs (smoother signatures).
    HalfBand,
    /// The first run's map composed with the source's orientation-reversing self-map (the
    /// mirror repair, only when the first run's score is negative).
    Mirrored,
}

/// One candidate of the orientation retry.
#[derive(Debug, Clone, Serialize)]
pub struct RetryCandidate {
    /// Where it started.
    pub start: RetryStart,
    /// Eigenpairs its descriptors were computed from.
    pub descr_k: usize,
    /// The samples its ZoomOut used ([`super::SampleSchedule::All`] or
    /// [`super::SampleSchedule::Growing`]).
    pub schedule: super::SampleSchedule,
    /// The orientation score of its map at the decision size ([`super::decision_size`]): the
    /// sample map of its ZoomOut there, each target vertex taking the match of its nearest
    /// target sample (the selection criterion: highest wins; the returned map's own score is
    /// in [`Diagnostics::orientation`]).
    pub orientation: f64,
    /// The spectral energy of that map under the functional map of that size (reported, not
    /// used).
    pub spectral_energy: f64,
    /// Whether it is the returned map.
    pub selected: bool,
}

/// What [`super::match_shapes`] returns.
#[derive(Debug, Clone)]
pub struct MatchResult {
    /// For each target vertex, a source vertex (length n_target).
    pub target_to_source: Vec<u32>,
    /// For each source vertex, a target vertex (length n_source).
    pub source_to_target: Vec<u32>,
    /// Final `C1` (k_Y×k_X, source → target coefficients).
    pub c1: Mat<f64>,
    /// Final `C2` (k_X×k_Y, target → source coefficients).
    pub c2: Mat<f64>,
    /// Diagnostics.
    pub diagnostics: Diagnostics,
    /// Seconds per stage: (name, seconds).
    pub seconds: Vec<(&'static str, f64)>,
}

/// The spectral energy ([`Diagnostics::spectral_energy`]) of a point map `pi_yx` (one X
/// vertex per Y vertex) under `c1` (k_Y×k_X, at most the bases' sizes), from the eigenbases of
/// X and Y as [`super::basis`] computes them; the unit-area scaling is applied here.
///
/// # Panics
/// If `pi_yx` does not have one in-range entry per row of `by`, or `c1` is larger than the
/// bases.
pub fn spectral_energy_of(
    bx: &SpectralBasis,
    by: &SpectralBasis,
    c1: MatRef<'_, f64>,
    pi_yx: &[u32],
) -> f64 {
    let (ux, uy) = (UnitAreaBasis::new(bx), UnitAreaBasis::new(by));
    spectral_energy(ux.eigenvectors.as_ref(), uy.eigenvectors.as_ref(), &uy.mass, c1, pi_yx)
}

/// `Σ_y m_y ‖Ψ[y, :k_Y] − (Φ[:, :k_X] C1ᵀ)[π(y)]‖²` for `c1` k_Y×k_X (see
/// [`Diagnostics::spectral_energy`]), `phi` and `psi` the unit-area eigenvectors and `mass_y`
/// the unit-area mass of Y.
pub(crate) fn spectral_energy(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    mass_y: &[f64],
    c1: MatRef<'_, f64>,
    pi_yx: &[u32],
) -> f64 {
    let (ky, kx) = (c1.nrows(), c1.ncols());
    let rows = Mat::<f64>::from_fn(pi_yx.len(), kx, |y, j| phi[(pi_yx[y] as usize, j)]);
    let mut emb = Mat::<f64>::zeros(pi_yx.len(), ky);
    faer::linalg::matmul::matmul(
        emb.as_mut(),
        faer::Accum::Replace,
        rows.as_ref(),
        c1.transpose(),
        1.0,
        faer::Par::Seq,
    );
    let mut e = 0.0;
    for j in 0..ky {
        for (y, &m) in mass_y.iter().enumerate() {
            let t = psi[(y, j)] - emb[(y, j)];
            e += m * t * t;
        }
    }
    e
}
