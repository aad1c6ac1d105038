//! The choice between the two sample schedules of the sampled ZoomOut
//! ([`SampleSchedule::Both`]): both run from the same initial map to
//! [`super::schedule_decision_size`], and [`SampleSchedule::Growing`]'s run goes on only
//! when its map there is better than [`SampleSchedule::All`]'s on each of four measures that
//! need no ground truth ([`ScheduleScores`], [`dominates`]), all taken on the samples.

use faer::{Mat, MatRef};

use super::options::{MatchError, SampleSchedule};
use super::refinement::{inverse_hint, seed_from_samples};
use crate::eval::orientation::map_orientation;
use crate::mesh::TriMesh;
use crate::pointmap::nearest_rows_two_threads;

/// The scores of one schedule's map where the two are compared (C1 of the size
/// [`super::schedule_decision_size`], k_s×k_s; on the sample sets S_X, S_Y of both shapes).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ScheduleScores {
    /// The schedule.
    pub schedule: SampleSchedule,
    /// Orientation score ([`map_orientation`]) of π_YX = R1(C1) on the samples, each target
    /// vertex taking the match of its nearest target sample. Higher is better.
    pub orientation: f64,
    /// The share of the source samples that π_YX hits. Higher is better.
    pub coverage: f64,
    /// The share of the target samples `y` whose round trip `π_XY(π_YX(y))` is `y`, with
    /// `π_XY(x) = argmin_y ‖(Φ C1ᵀ)[x] − Ψ[y]‖` on the samples. Higher is better.
    pub round_trip: f64,
    /// `‖C2 C1 − I‖_F`, with C2 (k_s×k_s) the least-squares fit `Φ_S C2 ≈ Ψ_S[π_XY]` on the
    /// source samples. Lower is better.
    pub coupling_residual: f64,
    /// Whether its map is the returned one.
    pub selected: bool,
}

/// Whether `b` is better than `a` on all four measures (strictly; NaN is never better).
pub fn dominates(b: &ScheduleScores, a: &ScheduleScores) -> bool {
    b.orientation > a.orientation
        && b.coverage > a.coverage
        && b.round_trip > a.round_trip
        && b.coupling_residual < a.coupling_residual
}

/// The [`ScheduleScores`] of `c1` (k_Y×k_X) with the unit-area eigenvectors `phi`, `psi`
/// (at least k_X and k_Y columns) on the samples `sx`, `sy` (vertex indices of X and Y);
/// `hint` (an index into `sx` per entry of `sy`, e.g. the last iteration's sample map) hints
/// the π_YX search. `selected` is false.
pub(crate) fn score(
    (source, target): (&TriMesh, &TriMesh),
    (phi, psi): (MatRef<'_, f64>, MatRef<'_, f64>),
    (sx, sy): (&[u32], &[u32]),
    (schedule, c1, hint): (SampleSchedule, MatRef<'_, f64>, &[u32]),
    cancel: &dyn Fn() -> bool,
) -> Result<ScheduleScores, MatchError> {
    let (ky, kx) = (c1.nrows(), c1.ncols());
    let phi_s = Mat::<f64>::from_fn(sx.len(), kx, |i, j| phi[(sx[i] as usize, j)]);
    let psi_s = Mat::<f64>::from_fn(sy.len(), ky, |i, j| psi[(sy[i] as usize, j)]);
    let emb = &phi_s * c1.transpose();
    let hint = Some(hint).filter(|h| h.len() == sy.len());
    let t2s = nearest_rows_two_threads(psi_s.as_ref(), emb.as_ref(), hint, cancel)
        .ok_or(MatchError::Cancelled)?;
    // π_XY, hinted by the inverse of π_YX (the same map as without).
    let points_x: Vec<[f64; 3]> = sx.iter().map(|&v| source.vertices()[v as usize]).collect();
    let hint = inverse_hint(&points_x, &t2s);
    let s2t = nearest_rows_two_threads(emb.as_ref(), psi_s.as_ref(), Some(&hint), cancel)
        .ok_or(MatchError::Cancelled)?;
    let spread = seed_from_samples(target.vertices(), sx, sy, &t2s);
    let orientation = map_orientation(source, target, &spread);
    let mut hit = vec![false; sx.len()];
    for &x in &t2s {
        hit[x as usize] = true;
    }
    let coverage = hit.iter().filter(|&&h| h).count() as f64 / sx.len() as f64;
    let back = t2s.iter().enumerate().filter(|&(y, &x)| s2t[x as usize] as usize == y).count();
    let round_trip = back as f64 / sy.len() as f64;
    let rhs = Mat::<f64>::from_fn(sx.len(), ky, |i, j| psi_s[(s2t[i] as usize, j)]);
    let qr = phi_s.qr();
    let (q, r) = (qr.compute_thin_Q(), qr.thin_R().to_owned());
    let c2 = crate::refine::qr_solve(q.as_ref(), r.as_ref(), rhs.as_ref(), kx);
    let coupling_residual = crate::fmap::coupling_residual(c1, c2.as_ref());
    Ok(ScheduleScores {
        schedule,
        orientation,
        coverage,
        round_trip,
        coupling_residual,
        selected: false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::synthetic;
    use crate::spectral::UnitAreaBasis;

    /// The identity map of a shape to itself scores perfectly on every measure, and the map
    /// of the mirror image x → −x (C1 the reflection of the linear eigenfunctions) reverses the
    /// orientation and is as consistent.
    #[test]
    fn identity_and_mirror_scores_are_the_closed_forms() {
        let (v, f) = synthetic::icosphere(2);
        let m = TriMesh::try_new(v, f, &Default::default()).unwrap();
        let k = 4;
        let u = UnitAreaBasis::new(&super::super::basis(&m, k, "source", None).unwrap());
        let phi = u.eigenvectors.as_ref();
        // Every vertex a sample, so that the mirror image of each sample is one.
        let s: Vec<u32> = (0..m.n_vertices() as u32).collect();
        let hint = s.clone();
        let id = Mat::<f64>::identity(k, k);
        let c = (SampleSchedule::All, id.as_ref(), &hint[..]);
        let r = score((&m, &m), (phi, phi), (&s, &s), c, &|| false).unwrap();
        assert!((r.orientation - 1.0).abs() < 1e-12, "{r:?}");
        assert_eq!((r.coverage, r.round_trip), (1.0, 1.0));
        assert!(r.coupling_residual < 1e-10, "{r:?}");
        // Eigenfunctions 1..4 span the coordinate functions (l = 1): the reflection x → −x acts
        // on their coefficients as the Householder matrix of the x direction in that span.
        let xs: Vec<f64> = m.vertices().iter().map(|p| p[0]).collect();
        let mut a = [0.0; 3];
        for (j, aj) in a.iter_mut().enumerate() {
            *aj = (0..xs.len()).map(|i| u.mass[i] * xs[i] * phi[(i, j + 1)]).sum();
        }
        let n2: f64 = a.iter().map(|t| t * t).sum();
        let refl = Mat::<f64>::from_fn(k, k, |i, j| match (i, j) {
            (0, 0) => 1.0,
            (0, _) | (_, 0) => 0.0,
            _ => f64::from(u8::from(i == j)) - 2.0 * a[i - 1] * a[j - 1] / n2,
        });
        let c = (SampleSchedule::All, refl.as_ref(), &hint[..]);
        let r = score((&m, &m), (phi, phi), (&s, &s), c, &|| false).unwrap();
        assert!(r.orientation < -0.99, "{r:?}");
        assert_eq!((r.coverage, r.round_trip), (1.0, 1.0));
        assert!(r.coupling_residual < 1e-8, "{r:?}");
    }
}
