//! Bijective ZoomOut on vertex subsamples (the discrete optimisation of Ren et al. 2021 with
//! its "bijective ZoomOut" energy, docs/MATH.md §7.4): both directions' point and functional
//! maps refined together, so that the coupling C2·C1 ≈ I of the paper is enforced during the
//! refinement. Conventions as in the parent module.
//!
//! With π_YX (each Y sample → an X sample), π_XY (each X sample → a Y sample) and the sample
//! rows Φ_S, Ψ_S, one iteration at size k is:
//!
//! 1. the two functional maps, each by linear least squares over both point maps,
//!    `C1 = argmin ‖Ψ_S C − Φ_S[π_YX]‖² + w ‖Ψ_S[π_XY] C − Φ_S‖²` (pull Φ back along π_YX, and
//!    push Ψ along π_XY, then C1 must give Φ back: the bijectivity term) and symmetrically
//!    `C2 = argmin ‖Φ_S C − Ψ_S[π_XY]‖² + w ‖Φ_S[π_YX] C − Ψ_S‖²`, by the normal equations;
//! 2. the two point maps, each by one exact nearest-neighbour search in stacked embeddings that
//!    sum three energies: ZoomOut's `‖Ψ_y − (Φ C1ᵀ)_x‖²`, the adjoint `‖(Ψ C1)_y − Φ_x‖²` and
//!    the bijectivity `‖Ψ_y − (Φ C2)_x‖²` for π_YX, i.e. the query row `[Ψ_y, (ΨC1)_y, Ψ_y]`
//!    against the reference row `[(ΦC1ᵀ)_x, Φ_x, (ΦC2)_x]`, and the same with the shapes
//!    swapped for π_XY.

use faer::linalg::matmul::matmul;
use faer::prelude::Solve;
use faer::{Accum, Mat, MatRef, Par, Side};

use super::{RefineError, check_cols};
use crate::pointmap::nearest_rows_two_threads;

/// Options of [`bijective_zoomout_subsampled`].
#[derive(Debug, Clone, PartialEq)]
pub struct BijectiveOptions {
    /// First size (k_start×k_start maps); at least 1.
    pub k_start: usize,
    /// Final size; the output maps are k_final×k_final (both bases need that many columns).
    pub k_final: usize,
    /// Size increase per iteration (0 counts as 1).
    pub step: usize,
    /// Further iterations at k_final after the size has reached it.
    pub final_iters: usize,
    /// Weight `w` of the bijectivity term against the ZoomOut term (Ren et al.: 1).
    pub w_bij: f64,
}

/// What [`bijective_zoomout_subsampled`] returns.
#[derive(Debug, Clone)]
pub struct SampleBijective {
    /// C1, k_final×k_final (X-coefficients → Y-coefficients), fitted to the last maps.
    pub c1: Mat<f64>,
    /// C2, k_final×k_final (Y-coefficients → X-coefficients).
    pub c2: Mat<f64>,
    /// π_YX on the samples: for each entry of `sample_y`, an index into `sample_x`.
    pub map_yx: Vec<u32>,
    /// π_XY on the samples: for each entry of `sample_x`, an index into `sample_y`.
    pub map_xy: Vec<u32>,
    /// Iterations run.
    pub iterations: usize,
}

/// Bijective ZoomOut on vertex subsamples (see the module docs), started from the sample point
/// maps `map_yx` (one index into `sample_x` per entry of `sample_y`) and `map_xy` (one index
/// into `sample_y` per entry of `sample_x`), e.g. the last maps of
/// [`super::zoomout_subsampled`] and their converse. Sizes k_start, k_start + step, …,
/// k_final, then `final_iters` more at k_final.
///
/// * `phi`: n_X×(≥k_final), `psi`: n_Y×(≥k_final); `sample_x` / `sample_y` at least k_final
///   in-range vertices each.
/// * Cost per iteration: two exact searches of |S|×|S| rows in 3k dimensions and two k×k
///   Cholesky solves.
pub fn bijective_zoomout_subsampled(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    (sample_x, sample_y): (&[u32], &[u32]),
    (map_yx, map_xy): (Vec<u32>, Vec<u32>),
    opts: &BijectiveOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<SampleBijective, RefineError> {
    let kf = opts.k_final.max(opts.k_start.max(1));
    check_cols("phi", phi, kf)?;
    check_cols("psi", psi, kf)?;
    super::zoomout::check_sample("x", sample_x, phi.nrows(), kf)?;
    super::zoomout::check_sample("y", sample_y, psi.nrows(), kf)?;
    check_map("map_yx", &map_yx, sample_y.len(), sample_x.len())?;
    check_map("map_xy", &map_xy, sample_x.len(), sample_y.len())?;
    let phi_s = super::zoomout::gather_rows(phi, sample_x, kf);
    let psi_s = super::zoomout::gather_rows(psi, sample_y, kf);
    let mut sizes = Vec::new();
    let mut k = opts.k_start.clamp(1, kf);
    loop {
        sizes.push(k);
        if k == kf {
            break;
        }
        k = (k + opts.step.max(1)).min(kf);
    }
    sizes.extend(std::iter::repeat_n(kf, opts.final_iters));
    let (mut yx, mut xy) = (map_yx, map_xy);
    let (mut c1, mut c2) = (Mat::zeros(0, 0), Mat::zeros(0, 0));
    for &k in &sizes {
        if cancel() {
            return Err(RefineError::Cancelled);
        }
        let (f, g) = (phi_s.as_ref().subcols(0, k), psi_s.as_ref().subcols(0, k));
        c1 = bijective_fit(g, f, (&yx, &xy), None, opts.w_bij)?;
        c2 = bijective_fit(f, g, (&xy, &yx), None, opts.w_bij)?;
        let (q, r) = stacked(g, f, c1.as_ref(), c2.as_ref());
        let new_yx = nearest_rows_two_threads(q.as_ref(), r.as_ref(), Some(&yx), cancel)
            .ok_or(RefineError::Cancelled)?;
        let (q, r) = stacked(f, g, c2.as_ref(), c1.as_ref());
        xy = nearest_rows_two_threads(q.as_ref(), r.as_ref(), Some(&xy), cancel)
            .ok_or(RefineError::Cancelled)?;
        yx = new_yx;
    }
    Ok(SampleBijective { c1, c2, map_yx: yx, map_xy: xy, iterations: sizes.len() })
}

/// The map `C` (k×k) from the rows `a` of the shape it maps to and `b` of the shape it maps
/// from (n_a×k, n_b×k), with `ab[i]` the `b` row matched to `a` row i and `ba[j]` the `a`
/// row matched to `b` row j: the minimiser of `‖a C − b[ab]‖²_Wa + w ‖a[ba] C − b‖²_Wb`, by
/// the normal equations `(aᵀ Wa a + w a[ba]ᵀ Wb a[ba]) C = aᵀ Wa b[ab] + w a[ba]ᵀ Wb b`
/// (Cholesky). `masses` = (Wa, Wb) as diagonals (n_a and n_b entries), `None` for identities.
pub(crate) fn bijective_fit(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    (ab, ba): (&[u32], &[u32]),
    masses: Option<(&[f64], &[f64])>,
    w: f64,
) -> Result<Mat<f64>, RefineError> {
    let k = a.ncols();
    let (wa, wb) = match masses {
        Some((wa, wb)) => (Some(wa), Some(wb)),
        None => (None, None),
    };
    let weight = |m: Option<&[f64]>, i: usize| m.map_or(1.0, |m| m[i]);
    let b_ab = Mat::<f64>::from_fn(a.nrows(), k, |i, j| b[(ab[i] as usize, j)]);
    let a_ba = Mat::<f64>::from_fn(b.nrows(), k, |i, j| a[(ba[i] as usize, j)]);
    let wa_a = Mat::<f64>::from_fn(a.nrows(), k, |i, j| weight(wa, i) * a[(i, j)]);
    let wb_a_ba = Mat::<f64>::from_fn(b.nrows(), k, |i, j| weight(wb, i) * a_ba[(i, j)]);
    let mut sys = Mat::<f64>::zeros(k, k);
    let mut rhs = Mat::<f64>::zeros(k, k);
    matmul(sys.as_mut(), Accum::Replace, wa_a.transpose(), a, 1.0, Par::Seq);
    matmul(sys.as_mut(), Accum::Add, wb_a_ba.transpose(), a_ba.as_ref(), w, Par::Seq);
    matmul(rhs.as_mut(), Accum::Replace, wa_a.transpose(), b_ab.as_ref(), 1.0, Par::Seq);
    matmul(rhs.as_mut(), Accum::Add, wb_a_ba.transpose(), b, w, Par::Seq);
    let llt = sys.llt(Side::Lower).map_err(|_| RefineError::Singular)?;
    llt.solve_in_place(rhs.as_mut());
    Ok(rhs)
}

/// The stacked embeddings of the search for the map from the shape of rows `a` to the shape
/// of rows `b` (|S_a|×k, |S_b|×k), with `c_ab` the functional map b → a (k×k) and `c_ba` the
/// map a → b: queries `[a, a c_ab, a]` (|S_a|×3k) and references `[b c_abᵀ, b, b c_ba]`
/// (|S_b|×3k).
pub(crate) fn stacked(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    c_ab: MatRef<'_, f64>,
    c_ba: MatRef<'_, f64>,
) -> (Mat<f64>, Mat<f64>) {
    let k = a.ncols();
    let mut q = Mat::<f64>::zeros(a.nrows(), 3 * k);
    let mut r = Mat::<f64>::zeros(b.nrows(), 3 * k);
    q.as_mut().subcols_mut(0, k).copy_from(a);
    q.as_mut().subcols_mut(2 * k, k).copy_from(a);
    matmul(q.as_mut().subcols_mut(k, k), Accum::Replace, a, c_ab, 1.0, Par::Seq);
    matmul(r.as_mut().subcols_mut(0, k), Accum::Replace, b, c_ab.transpose(), 1.0, Par::Seq);
    r.as_mut().subcols_mut(k, k).copy_from(b);
    matmul(r.as_mut().subcols_mut(2 * k, k), Accum::Replace, b, c_ba, 1.0, Par::Seq);
    (q, r)
}

/// [`RefineError::BadSubsample`] unless `map` has `len` entries, each below `range`.
fn check_map(
    which: &'static str,
    map: &[u32],
    len: usize,
    range: usize,
) -> Result<(), RefineError> {
    if map.len() != len {
        return Err(RefineError::BadSubsample {
            which,
            reason: format!("{} entries, {len} expected", map.len()),
        });
    }
    if let Some(&v) = map.iter().find(|&&v| v as usize >= range) {
        return Err(RefineError::BadSubsample {
            which,
            reason: format!("entry {v} out of range ({range} samples)"),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::rng::SplitMix64;

    /// n×k rows of uniform noise in [−1, 1): distinct rows, so nearest neighbours are unique.
    fn random_rows(n: usize, k: usize, seed: u64) -> Mat<f64> {
        let mut rng = SplitMix64::new(seed);
        Mat::from_fn(n, k, |_, _| rng.next_signed())
    }

    fn max_dev_from_identity(c: MatRef<'_, f64>) -> f64 {
        let mut m = 0.0f64;
        for i in 0..c.nrows() {
            for j in 0..c.ncols() {
                let e = if i == j { 1.0 } else { 0.0 };
                m = m.max((c[(i, j)] - e).abs());
            }
        }
        m
    }

    #[test]
    fn fit_of_a_permuted_copy_with_consistent_maps_is_the_identity() {
        // Y's rows are X's rows permuted: y = perm[x]. With π_YX = perm⁻¹ and π_XY = perm
        // both terms vanish at C = I, which is therefore the unique minimiser.
        let (n, k) = (60, 8);
        let b = random_rows(n, k, 1);
        let perm: Vec<u32> = (0..n as u32).map(|i| (i * 7 + 3) % n as u32).collect(); // x ↦ y
        let mut inv = vec![0u32; n];
        for (x, &y) in perm.iter().enumerate() {
            inv[y as usize] = x as u32;
        }
        let a = Mat::<f64>::from_fn(n, k, |y, j| b[(inv[y] as usize, j)]);
        let w_a: Vec<f64> = (0..n).map(|i| 0.5 + (i % 3) as f64).collect();
        let w_b: Vec<f64> = (0..n).map(|i| 1.0 + (i % 5) as f64).collect();
        for masses in [None, Some((&w_a[..], &w_b[..]))] {
            let c = bijective_fit(a.as_ref(), b.as_ref(), (&inv, &perm), masses, 1.0).unwrap();
            assert!(max_dev_from_identity(c.as_ref()) < 1e-12, "{c:?}");
        }
    }

    #[test]
    fn fit_weights_the_bijectivity_term() {
        // a C ≈ b[ab] alone (w = 0) is ordinary least squares: with ab the identity it gives
        // C = (aᵀa)⁻¹ aᵀ b; the w → ∞ limit fits a[ba] C ≈ b instead.
        let (n, k) = (40, 5);
        let a = random_rows(n, k, 2);
        let b = random_rows(n, k, 3);
        let id: Vec<u32> = (0..n as u32).collect();
        let rev: Vec<u32> = (0..n as u32).rev().collect();
        let c0 = bijective_fit(a.as_ref(), b.as_ref(), (&id, &rev), None, 0.0).unwrap();
        let normal: Mat<f64> = a.transpose() * &a;
        let expected = normal.llt(Side::Lower).unwrap().solve(a.transpose() * &b);
        assert!((&c0 - &expected).norm_max() < 1e-10);
        let c_inf = bijective_fit(a.as_ref(), b.as_ref(), (&id, &rev), None, 1e9).unwrap();
        let a_rev = Mat::<f64>::from_fn(n, k, |i, j| a[(n - 1 - i, j)]);
        let normal: Mat<f64> = a_rev.transpose() * &a_rev;
        let expected = normal.llt(Side::Lower).unwrap().solve(a_rev.transpose() * &b);
        assert!((&c_inf - &expected).norm_max() < 1e-6);
    }

    #[test]
    fn stacked_distances_sum_the_three_energies() {
        let (k, na, nb) = (4, 5, 6);
        let a = random_rows(na, k, 4);
        let b = random_rows(nb, k, 5);
        let c_ab = random_rows(k, k, 6);
        let c_ba = random_rows(k, k, 7);
        let (q, r) = stacked(a.as_ref(), b.as_ref(), c_ab.as_ref(), c_ba.as_ref());
        let bct: Mat<f64> = &b * c_ab.transpose();
        let ac: Mat<f64> = &a * &c_ab;
        let bc: Mat<f64> = &b * &c_ba;
        for i in 0..na {
            for j in 0..nb {
                let d2 = |u: &Mat<f64>, v: &Mat<f64>| {
                    (0..k).map(|c| (u[(i, c)] - v[(j, c)]).powi(2)).sum::<f64>()
                };
                let want = d2(&a, &bct) + d2(&ac, &b) + d2(&a, &bc);
                let got: f64 = (0..3 * k).map(|c| (q[(i, c)] - r[(j, c)]).powi(2)).sum();
                assert!((got - want).abs() < 1e-12 * want.max(1.0));
            }
        }
    }

    #[test]
    fn repairs_a_corrupted_self_map_of_the_samples() {
        // Identical shapes: the identity maps are the fixed point; starting from maps with a
        // tenth of the entries wrong, the refinement returns to them and to C1 = C2 = I.
        let (n, k) = (400, 12);
        let phi = random_rows(n, k, 8);
        let samples: Vec<u32> = (0..n as u32).collect();
        let corrupt = |seed: u64| -> Vec<u32> {
            let mut rng = SplitMix64::new(seed);
            (0..n as u32)
                .map(|i| if i % 10 == 3 { (rng.next_u64() % n as u64) as u32 } else { i })
                .collect()
        };
        let opts = BijectiveOptions { k_start: 6, k_final: k, step: 2, final_iters: 2, w_bij: 1.0 };
        let r = bijective_zoomout_subsampled(
            phi.as_ref(),
            phi.as_ref(),
            (&samples, &samples),
            (corrupt(9), corrupt(10)),
            &opts,
            &|| false,
        )
        .unwrap();
        assert_eq!(r.map_yx, samples);
        assert_eq!(r.map_xy, samples);
        assert_eq!(r.iterations, 4 + 2); // sizes 6, 8, 10, 12, then two more at 12
        assert!(max_dev_from_identity(r.c1.as_ref()) < 1e-10);
        assert!(max_dev_from_identity(r.c2.as_ref()) < 1e-10);
    }

    #[test]
    fn rejects_bad_maps_and_honours_cancel() {
        let phi = random_rows(50, 4, 11);
        let s: Vec<u32> = (0..50).collect();
        let opts = BijectiveOptions { k_start: 4, k_final: 4, step: 1, final_iters: 0, w_bij: 1.0 };
        let run = |yx: Vec<u32>, xy: Vec<u32>, cancel: &dyn Fn() -> bool| {
            bijective_zoomout_subsampled(
                phi.as_ref(),
                phi.as_ref(),
                (&s, &s),
                (yx, xy),
                &opts,
                cancel,
            )
        };
        assert!(matches!(
            run(vec![0; 49], s.clone(), &|| false),
            Err(RefineError::BadSubsample { which: "map_yx", .. })
        ));
        assert!(matches!(
            run(s.clone(), vec![50; 50], &|| false),
            Err(RefineError::BadSubsample { which: "map_xy", .. })
        ));
        assert!(matches!(run(s.clone(), s.clone(), &|| true), Err(RefineError::Cancelled)));
    }
}
