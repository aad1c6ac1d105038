//! Tests of the functional-map solvers on synthetic spectral data (no meshes needed).

use ::cfm::fmap::optim::{self, OptimOptions};
use ::cfm::fmap::{
    CfmInit, CfmOptimizer, CfmOptions, DataNorm, FmapError, FmnOptions, L21Groups, PyFmOptions,
    PyFmProblem, StopReason, cfm, cfm_energy, cfm_initial_maps, coupling_residual,
    fm_least_squares, fm_pyfm, fm_regularized, fmn, funnel_mask, funnel_weight, laplacian_mask,
    pyfm_energy,
};
use ::cfm::util::rng::SplitMix64;
use faer::{Mat, MatRef};

struct Rng(SplitMix64);
impl Rng {
    fn new(seed: u64) -> Self {
        Self(SplitMix64::new(seed))
    }
    fn uniform(&mut self) -> f64 {
        0.5 * (self.0.next_signed() + 1.0)
    }
    fn gauss(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
    fn mat(&mut self, r: usize, c: usize) -> Mat<f64> {
        Mat::from_fn(r, c, |_, _| self.gauss())
    }
}

fn fro(m: MatRef<'_, f64>) -> f64 {
    let mut s = 0.0;
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            s += m[(i, j)] * m[(i, j)];
        }
    }
    s.sqrt()
}

fn diff(a: &Mat<f64>, b: &Mat<f64>) -> f64 {
    fro((a - b).as_ref())
}

/// Block-diagonal orthogonal ground truth mimicking a near-isometry: C[0,0] = 1, then random
/// rotations/reflections within "eigenvalue clusters" of sizes 1, 2, 3, 1, 2, 3, ...
fn ground_truth(k: usize, rng: &mut Rng) -> Mat<f64> {
    let mut c = Mat::<f64>::zeros(k, k);
    c[(0, 0)] = 1.0;
    let mut start = 1;
    let mut size = 1;
    while start < k {
        let s = size.min(k - start);
        // Gram–Schmidt of a Gaussian block.
        let mut g = rng.mat(s, s);
        for j in 0..s {
            for p in 0..j {
                let d: f64 = (0..s).map(|i| g[(i, j)] * g[(i, p)]).sum();
                for i in 0..s {
                    g[(i, j)] -= d * g[(i, p)];
                }
            }
            let n: f64 = (0..s).map(|i| g[(i, j)] * g[(i, j)]).sum::<f64>().sqrt();
            for i in 0..s {
                g[(i, j)] /= n;
            }
        }
        for j in 0..s {
            for i in 0..s {
                c[(start + i, start + j)] = g[(i, j)];
            }
        }
        start += s;
        size = size % 3 + 1;
    }
    c
}

/// A (k×q, unit columns), B = C A + noise, with `outliers` columns of B replaced by random unit
/// vectors. Returns (C, A, B).
fn synthetic(
    k: usize,
    q: usize,
    noise: f64,
    outliers: usize,
    seed: u64,
) -> (Mat<f64>, Mat<f64>, Mat<f64>) {
    let mut rng = Rng::new(seed);
    let c = ground_truth(k, &mut rng);
    let mut a = rng.mat(k, q);
    for j in 0..q {
        let n = fro(a.col(j).as_mat());
        for i in 0..k {
            a[(i, j)] /= n;
        }
    }
    let mut b: Mat<f64> = &c * &a;
    for j in 0..q {
        for i in 0..k {
            b[(i, j)] += noise * rng.gauss() / (k as f64).sqrt();
        }
    }
    for j in 0..outliers.min(q) {
        let col = q - 1 - j * (q / outliers.max(1)).max(1);
        let v = rng.mat(k, 1);
        let n = fro(v.as_ref());
        for i in 0..k {
            b[(i, col)] = v[(i, 0)] / n;
        }
    }
    (c, a, b)
}

fn never() -> bool {
    false
}

// ---------------------------------------------------------------------------------- FM ----

#[test]
fn fm_ls_recovers_exact_map_and_is_min_norm() {
    let (c, a, b) = synthetic(12, 30, 0.0, 0, 1);
    let c1 = fm_least_squares(a.as_ref(), b.as_ref()).unwrap();
    assert_eq!((c1.nrows(), c1.ncols()), (12, 12));
    assert!(diff(&c1, &c) < 1e-10, "{}", diff(&c1, &c));
    // q < k: C A = B holds and the rows of C lie in the span of A (min-norm).
    let (_, a, b) = synthetic(12, 5, 0.0, 0, 2);
    let c1 = fm_least_squares(a.as_ref(), b.as_ref()).unwrap();
    let r: Mat<f64> = &c1 * &a - &b;
    assert!(fro(r.as_ref()) < 1e-10);
    let pa = fm_least_squares(a.as_ref(), a.as_ref()).unwrap(); // A A⁺ = projector on span A
    let proj: Mat<f64> = &c1 * &pa;
    assert!(diff(&proj, &c1) < 1e-10);
}

#[test]
fn fm_rectangular_shapes() {
    let mut rng = Rng::new(3);
    let a = rng.mat(7, 20);
    let b = rng.mat(9, 20);
    let c1 = fm_least_squares(a.as_ref(), b.as_ref()).unwrap();
    assert_eq!((c1.nrows(), c1.ncols()), (9, 7));
    let m = funnel_mask(9, 7, 0.03).unwrap();
    let c = fm_regularized(a.as_ref(), b.as_ref(), m.as_ref(), 0.1).unwrap();
    assert_eq!((c.nrows(), c.ncols()), (9, 7));
}

#[test]
fn fm_regularized_satisfies_optimality() {
    let (_, a, b) = synthetic(10, 6, 0.05, 0, 4);
    let lx: Vec<f64> = (0..10).map(|i| i as f64 * 0.7).collect();
    let ly: Vec<f64> = (0..10).map(|i| i as f64 * 0.75).collect();
    for mask in [laplacian_mask(&lx, &ly).unwrap(), funnel_mask(10, 10, 0.03).unwrap()] {
        let mu = 0.5;
        let c = fm_regularized(a.as_ref(), b.as_ref(), mask.as_ref(), mu).unwrap();
        // ∇ = 2(CA − B)Aᵀ + 2μ M∘C (+ the tiny ridge) must vanish.
        let r: Mat<f64> = &c * &a - &b;
        let mut g: Mat<f64> = 2.0 * (&r * a.transpose());
        for i in 0..10 {
            for j in 0..10 {
                g[(i, j)] += 2.0 * mu * mask[(i, j)] * c[(i, j)];
            }
        }
        assert!(fro(g.as_ref()) < 1e-9 * (1.0 + fro(c.as_ref())), "{}", fro(g.as_ref()));
    }
    // μ = 0 and q ≥ k: same as least squares.
    let (_, a, b) = synthetic(8, 20, 0.05, 0, 5);
    let m = funnel_mask(8, 8, 0.03).unwrap();
    let c0 = fm_regularized(a.as_ref(), b.as_ref(), m.as_ref(), 0.0).unwrap();
    let cls = fm_least_squares(a.as_ref(), b.as_ref()).unwrap();
    assert!(diff(&c0, &cls) < 1e-8);
}

#[test]
fn laplacian_mask_normalised() {
    let m = laplacian_mask(&[0.0, 1.0, 2.0], &[0.0, 1.5]).unwrap();
    assert_eq!((m.nrows(), m.ncols()), (2, 3));
    let s: f64 = (0..2).flat_map(|i| (0..3).map(move |j| (i, j))).map(|(i, j)| m[(i, j)]).sum();
    assert!((s - 1.0).abs() < 1e-14);
    assert!((m[(1, 2)] - 0.25 / (0.0 + 1.0 + 4.0 + 2.25 + 0.25 + 0.25)).abs() < 1e-14);
}

fn sym(rng: &mut Rng, k: usize) -> Mat<f64> {
    let g = rng.mat(k, k);
    Mat::from_fn(k, k, |i, j| 0.5 * (g[(i, j)] + g[(j, i)]))
}

fn skew(rng: &mut Rng, k: usize) -> Mat<f64> {
    let g = rng.mat(k, k);
    Mat::from_fn(k, k, |i, j| 0.5 * (g[(i, j)] - g[(j, i)]))
}

#[test]
fn pyfm_gradient_matches_finite_differences() {
    let mut rng = Rng::new(6);
    let (kx, ky, q) = (5, 4, 7);
    let a = rng.mat(kx, q);
    let b = rng.mat(ky, q);
    let lx: Vec<f64> = (0..kx).map(|i| i as f64).collect();
    let ly: Vec<f64> = (0..ky).map(|i| 1.1 * i as f64).collect();
    let ox: Vec<Mat<f64>> = (0..3).map(|_| sym(&mut rng, kx)).collect();
    let oy: Vec<Mat<f64>> = (0..3).map(|_| sym(&mut rng, ky)).collect();
    let rx: Vec<Mat<f64>> = (0..2).map(|_| skew(&mut rng, kx)).collect();
    let ry: Vec<Mat<f64>> = (0..2).map(|_| skew(&mut rng, ky)).collect();
    let p = PyFmProblem {
        a: a.as_ref(),
        b: b.as_ref(),
        evals_x: &lx,
        evals_y: &ly,
        descr_ops_x: &ox,
        descr_ops_y: &oy,
        orient_ops_x: &rx,
        orient_ops_y: &ry,
    };
    for reversing in [false, true] {
        let opts =
            PyFmOptions { w_orient: 0.3, orientation_reversing: reversing, ..Default::default() };
        let c = rng.mat(ky, kx);
        let mut g = Mat::zeros(ky, kx);
        pyfm_energy(p, &opts, c.as_ref(), Some(g.as_mut())).unwrap();
        let h = 1e-6;
        let mut err = 0.0;
        for i in 0..ky {
            for j in 0..kx {
                let mut cp = c.clone();
                cp[(i, j)] += h;
                let mut cm = c.clone();
                cm[(i, j)] -= h;
                let fd = (pyfm_energy(p, &opts, cp.as_ref(), None).unwrap()
                    - pyfm_energy(p, &opts, cm.as_ref(), None).unwrap())
                    / (2.0 * h);
                err += (fd - g[(i, j)]).powi(2);
            }
        }
        let rel = err.sqrt() / fro(g.as_ref());
        assert!(rel < 1e-6, "relative gradient error {rel}");
    }
}

#[test]
fn pyfm_lbfgs_recovers_commuting_map() {
    // Operators O^Y = C O^X Cᵀ commute exactly with the orthogonal ground truth C.
    let k = 20;
    let (c, a, b) = synthetic(k, 8, 0.0, 0, 7);
    let mut rng = Rng::new(8);
    let ox: Vec<Mat<f64>> = (0..6).map(|_| sym(&mut rng, k)).collect();
    let oy: Vec<Mat<f64>> = ox.iter().map(|o| &c * o * c.transpose()).collect();
    let lx: Vec<f64> = (0..k).map(|i| i as f64).collect();
    let p = PyFmProblem {
        a: a.as_ref(),
        b: b.as_ref(),
        evals_x: &lx,
        evals_y: &lx,
        descr_ops_x: &ox,
        descr_ops_y: &oy,
        orient_ops_x: &[],
        orient_ops_y: &[],
    };
    let opts = PyFmOptions { w_lap: 0.0, ..Default::default() };
    let res = fm_pyfm(p, &opts, &never).unwrap();
    let e = diff(&res.c, &c) / fro(c.as_ref());
    let fm = fm_least_squares(a.as_ref(), b.as_ref()).unwrap();
    let e_fm = diff(&fm, &c) / fro(c.as_ref());
    println!(
        "pyFM k={k}: rel err {e:.2e} (FM-LS {e_fm:.2e}), {} it, {} evals, {:?}",
        res.report.iterations, res.report.evaluations, res.report.stop
    );
    assert!(res.report.stop.is_converged(), "{:?}", res.report.stop);
    assert!(e < 1e-3 && e < e_fm, "{e} vs {e_fm}");
    assert_eq!(res.c[(0, 0)], 1.0);
}

// ---------------------------------------------------------------------------------- funnel --

#[test]
fn funnel_properties() {
    let w = funnel_weight(50, 50, 0.03).unwrap();
    for i in 0..50 {
        assert_eq!(w[(i, i)], 0.0);
        for j in 0..50 {
            assert!((w[(i, j)] - w[(j, i)]).abs() < 1e-15);
        }
    }
    let expect = (-0.03f64 * (1.0f64 + 16.0).sqrt()).exp() * 3.0 / 2f64.sqrt();
    assert!((w[(0, 3)] - expect).abs() < 1e-15);
    let wr = funnel_weight(3, 5, 0.03).unwrap();
    assert_eq!((wr.nrows(), wr.ncols()), (3, 5));
    assert!(funnel_weight(3, 3, f64::NAN).is_err());
    assert!(funnel_weight(3, 3, -1.0).is_err());
}

// ---------------------------------------------------------------------------------- CFM ----

fn cfm_fd_check(groups: L21Groups, norm: DataNorm, kx: usize, ky: usize, seed: u64) {
    let mut rng = Rng::new(seed);
    let q = 7;
    let a = rng.mat(kx, q);
    let b = rng.mat(ky, q);
    let c1 = rng.mat(ky, kx);
    let c2 = rng.mat(kx, ky);
    let opts = CfmOptions { groups, data_norm: norm, mu2: 0.3, ..Default::default() };
    let (mut g1, mut g2) = (Mat::zeros(ky, kx), Mat::zeros(kx, ky));
    cfm_energy(
        a.as_ref(),
        b.as_ref(),
        c1.as_ref(),
        c2.as_ref(),
        &opts,
        Some((g1.as_mut(), g2.as_mut())),
    )
    .unwrap();
    let e = |c1: &Mat<f64>, c2: &Mat<f64>| {
        cfm_energy(a.as_ref(), b.as_ref(), c1.as_ref(), c2.as_ref(), &opts, None).unwrap()
    };
    let h = 1e-6;
    let (mut err, mut nrm) = (0.0, 0.0);
    for which in 0..2 {
        let (r, c) = if which == 0 { (ky, kx) } else { (kx, ky) };
        for i in 0..r {
            for j in 0..c {
                let (mut p1, mut p2, mut m1, mut m2) =
                    (c1.clone(), c2.clone(), c1.clone(), c2.clone());
                if which == 0 {
                    p1[(i, j)] += h;
                    m1[(i, j)] -= h;
                } else {
                    p2[(i, j)] += h;
                    m2[(i, j)] -= h;
                }
                let fd = (e(&p1, &p2) - e(&m1, &m2)) / (2.0 * h);
                let g = if which == 0 { g1[(i, j)] } else { g2[(i, j)] };
                err += (fd - g).powi(2);
                nrm += g * g;
            }
        }
    }
    let rel = (err / nrm).sqrt();
    assert!(rel < 1e-6, "{groups:?} {norm:?}: relative gradient error {rel}");
}

#[test]
fn cfm_gradient_matches_finite_differences() {
    for seed in 0..3 {
        cfm_fd_check(L21Groups::Descriptor, DataNorm::L21, 5, 5, 10 + seed);
        cfm_fd_check(L21Groups::Basis, DataNorm::L21, 5, 5, 20 + seed);
    }
    cfm_fd_check(L21Groups::Descriptor, DataNorm::Frobenius2, 5, 5, 30);
    cfm_fd_check(L21Groups::Descriptor, DataNorm::L21, 4, 6, 31);
    cfm_fd_check(L21Groups::Basis, DataNorm::L21, 6, 4, 32);
}

#[test]
fn cfm_objective_decreases_monotonically() {
    let (_, a, b) = synthetic(20, 30, 0.02, 3, 40);
    for groups in [L21Groups::Descriptor, L21Groups::Basis] {
        let mut opts = CfmOptions { groups, ..Default::default() };
        opts.optim.record_history = true;
        opts.optim.max_iter = 300;
        let r = cfm(a.as_ref(), b.as_ref(), &opts, &never).unwrap();
        assert!(r.history.len() > 10);
        for w in r.history.windows(2) {
            assert!(w[1] <= w[0] + 1e-12 * w[0].abs(), "{} -> {}", w[0], w[1]);
        }
        assert!(r.objective <= r.history[0]);
    }
}

#[test]
fn cfm_beats_fm_ls_with_outlier_descriptors() {
    let (k, q) = (20, 40);
    let mut wins = 0;
    for seed in 0..4 {
        let (c, a, b) = synthetic(k, q, 0.01, 6, 50 + seed);
        let fm = fm_least_squares(a.as_ref(), b.as_ref()).unwrap();
        let e_fm = diff(&fm, &c);
        let opts = CfmOptions::default();
        let r = cfm(a.as_ref(), b.as_ref(), &opts, &never).unwrap();
        let e_cfm = diff(&r.c1, &c);
        let ci = c.transpose().to_owned();
        let e_cfm2 = diff(&r.c2, &ci);
        println!(
            "outliers seed {seed}: ‖C−C*‖ FM-LS {e_fm:.3e}  CFM C1 {e_cfm:.3e} C2 {e_cfm2:.3e}  \
             coupling {:.2e}  {} it {:?}",
            r.coupling_residual, r.iterations, r.stop
        );
        let mut lb = CfmOptions { optimizer: CfmOptimizer::Lbfgs, ..Default::default() };
        lb.optim.wolfe_c2 = 0.9;
        lb.optim.max_iter = 5000;
        let rl = cfm(a.as_ref(), b.as_ref(), &lb, &never).unwrap();
        println!(
            "    L-BFGS (5000 it budget): C1 {:.3e}, E {:.6e} vs NCG E {:.6e} vs E(C*) {:.6e}, {} it {:?}",
            diff(&rl.c1, &c),
            rl.objective,
            r.objective,
            cfm_energy(a.as_ref(), b.as_ref(), c.as_ref(), ci.as_ref(), &opts, None).unwrap(),
            rl.iterations,
            rl.stop
        );
        if e_cfm < 0.5 * e_fm {
            wins += 1;
        }
        assert!(e_cfm < e_fm);
        assert!(r.coupling_residual / (k as f64).sqrt() < 0.05, "{}", r.coupling_residual);
    }
    assert!(wins >= 2, "CFM halved the FM-LS error on only {wins} of 4 seeds");
}

#[test]
fn cfm_coupling_small_and_options_run() {
    let (c, a, b) = synthetic(15, 25, 0.01, 2, 60);
    let inits = [
        CfmInit::FmLs,
        CfmInit::FmFunnel { mu: 1e-2 },
        CfmInit::Identity,
        CfmInit::PfmFunnel,
        CfmInit::Given { c1: c.clone(), c2: c.transpose().to_owned() },
    ];
    for init in inits {
        let opts = CfmOptions { init: init.clone(), ..Default::default() };
        let r = cfm(a.as_ref(), b.as_ref(), &opts, &never).unwrap();
        assert!(r.coupling_residual < 0.1, "{init:?}: {}", r.coupling_residual);
        assert!(r.objective.is_finite());
    }
    // Continuation, L-BFGS, frozen constant column, rectangular basis.
    let opts = CfmOptions {
        eps_continuation: vec![1e-4, 1e-6],
        mu1_continuation: vec![100.0],
        coupling_tol: 0.0,
        ..Default::default()
    };
    let r = cfm(a.as_ref(), b.as_ref(), &opts, &never).unwrap();
    assert_eq!(r.stages, 4);
    let mut opts =
        CfmOptions { optimizer: CfmOptimizer::Lbfgs, freeze_constant: true, ..Default::default() };
    opts.optim.wolfe_c2 = 0.9;
    let r = cfm(a.as_ref(), b.as_ref(), &opts, &never).unwrap();
    assert_eq!(r.c1[(0, 0)], 1.0);
    assert_eq!(r.c2[(3, 0)], 0.0);
    assert!(diff(&r.c1, &c) < diff(&fm_least_squares(a.as_ref(), b.as_ref()).unwrap(), &c) * 2.0);
    let mut rng = Rng::new(61);
    let (a2, b2) = (rng.mat(6, 20), rng.mat(8, 20));
    let r = cfm(a2.as_ref(), b2.as_ref(), &CfmOptions::default(), &never).unwrap();
    assert_eq!((r.c1.nrows(), r.c1.ncols(), r.c2.nrows(), r.c2.ncols()), (8, 6, 6, 8));
}

#[test]
fn cfm_cancel_is_polled() {
    let (_, a, b) = synthetic(10, 15, 0.01, 0, 70);
    let r = cfm(a.as_ref(), b.as_ref(), &CfmOptions::default(), &|| true).unwrap();
    assert_eq!(r.stop, StopReason::Cancelled);
    assert_eq!(r.iterations, 0);
    let count = std::cell::Cell::new(0);
    let cancel = || {
        count.set(count.get() + 1);
        count.get() > 5
    };
    let r = cfm(a.as_ref(), b.as_ref(), &CfmOptions::default(), &cancel).unwrap();
    assert_eq!(r.stop, StopReason::Cancelled);
    assert_eq!(r.iterations, 5);
}

#[test]
fn cfm_k100_q100_beats_fm_ls() {
    // The size of the pipeline's final basis, at the default budget; its time against the
    // budget is `cargo bench --bench cfm_bench`.
    let (k, q) = (100, 100);
    let (c, a, b) = synthetic(k, q, 0.01, 10, 80);
    let fm = fm_least_squares(a.as_ref(), b.as_ref()).unwrap();
    let (i1, _) = cfm_initial_maps(a.as_ref(), b.as_ref(), &CfmInit::default(), 0.03).unwrap();
    let mut opts = CfmOptions::default();
    opts.optim.max_iter = 80;
    let r = cfm(a.as_ref(), b.as_ref(), &opts, &never).unwrap();
    println!(
        "k={k} q={q}: ‖C−C*‖ FM-LS {:.3e}, funnel FM-Reg start {:.3e}, CFM (NCG, 80 it) {:.3e}",
        diff(&fm, &c),
        diff(&i1, &c),
        diff(&r.c1, &c)
    );
    assert!(r.objective.is_finite() && r.iterations <= 80);
    assert!(diff(&r.c1, &c) < diff(&fm, &c));
}

// ---------------------------------------------------------------------------------- FMN ----

#[test]
fn fmn_recovers_map_and_converges() {
    let (k, q) = (15, 30);
    let (c, a, b) = synthetic(k, q, 0.01, 0, 90);
    let opts = FmnOptions { lambda: 0.1, ..Default::default() };
    let r = fmn(a.as_ref(), b.as_ref(), &opts).unwrap();
    let fm = fm_least_squares(a.as_ref(), b.as_ref()).unwrap();
    println!(
        "FMN k={k}: {} it, conv {}, r {:.1e} s {:.1e} ρ {}, ‖C1−C*‖ {:.3e} (FM-LS {:.3e}), coupling {:.2e}",
        r.iterations,
        r.converged,
        r.primal_residual,
        r.dual_residual,
        r.rho,
        diff(&r.c1, &c),
        diff(&fm, &c),
        r.coupling_residual
    );
    assert!(r.converged);
    assert!(diff(&r.c1, &c) / fro(c.as_ref()) < 0.05);
    assert!(diff(&r.c2, &c.transpose().to_owned()) / fro(c.as_ref()) < 0.05);
    assert!(r.objective.is_finite());
    // The objective at the ADMM solution is not above the FM-LS start's.
    let z_obj = |c1: &Mat<f64>, c2: &Mat<f64>| {
        let n = 2 * k;
        let z = Mat::from_fn(n, n, |i, j| match (i < k, j < k) {
            (true, true) | (false, false) => f64::from(i == j),
            (true, false) => c2[(i, j - k)],
            (false, true) => c1[(i - k, j)],
        });
        let s: f64 = z.singular_values().unwrap().iter().sum();
        opts.lambda * s
            + fro((c1 * &a - &b).as_ref()).powi(2)
            + fro((&a - c2 * &b).as_ref()).powi(2)
    };
    let fm2 = fm_least_squares(b.as_ref(), a.as_ref()).unwrap();
    assert!(r.objective <= z_obj(&fm, &fm2) + 1e-6);
    assert!((r.objective - z_obj(&r.c1, &r.c2)).abs() < 1e-9 * r.objective.max(1.0));
}

// ---------------------------------------------------------------------------------- errors --

#[test]
fn typed_errors_no_panics() {
    let mut rng = Rng::new(100);
    let a = rng.mat(5, 7);
    let b6 = rng.mat(5, 6);
    let e = fm_least_squares(a.as_ref(), b6.as_ref()).unwrap_err();
    assert!(matches!(e, FmapError::ShapeMismatch { expected: (5, 7), got: (5, 6), .. }), "{e:?}");
    let mut bn = rng.mat(5, 7);
    bn[(2, 3)] = f64::NAN;
    let e = cfm(a.as_ref(), bn.as_ref(), &CfmOptions::default(), &never).unwrap_err();
    assert_eq!(e, FmapError::NonFinite { what: "B", row: 2, col: 3 });
    let empty = Mat::<f64>::zeros(5, 0);
    assert_eq!(
        fm_least_squares(empty.as_ref(), empty.as_ref()).unwrap_err(),
        FmapError::EmptyDescriptors
    );
    let e0 = Mat::<f64>::zeros(0, 3);
    assert!(matches!(
        fmn(e0.as_ref(), e0.as_ref(), &FmnOptions::default()),
        Err(FmapError::EmptyBasis { .. })
    ));
    let bad = CfmOptions { mu1: -1.0, ..Default::default() };
    assert!(matches!(
        cfm(a.as_ref(), a.as_ref(), &bad, &never),
        Err(FmapError::InvalidParameter { what: "mu1", .. })
    ));
    let m = Mat::<f64>::zeros(4, 5);
    assert!(matches!(
        fm_regularized(a.as_ref(), a.as_ref(), m.as_ref(), 1.0),
        Err(FmapError::ShapeMismatch { .. })
    ));
    let c1 = Mat::<f64>::zeros(5, 4);
    assert!(
        cfm_energy(a.as_ref(), a.as_ref(), c1.as_ref(), c1.as_ref(), &CfmOptions::default(), None)
            .is_err()
    );
    let wrong = CfmInit::Given { c1: Mat::zeros(3, 3), c2: Mat::zeros(5, 5) };
    assert!(
        cfm(a.as_ref(), a.as_ref(), &CfmOptions { init: wrong, ..Default::default() }, &never)
            .is_err()
    );
    let lx = [0.0, 1.0];
    let p = PyFmProblem {
        a: a.as_ref(),
        b: a.as_ref(),
        evals_x: &lx,
        evals_y: &lx,
        descr_ops_x: &[],
        descr_ops_y: &[],
        orient_ops_x: &[],
        orient_ops_y: &[],
    };
    assert!(matches!(
        fm_pyfm(p, &PyFmOptions::default(), &never),
        Err(FmapError::ShapeMismatch { .. })
    ));
    assert!(laplacian_mask(&[f64::INFINITY], &[0.0]).is_err());
    assert!(coupling_residual(c1.as_ref(), c1.as_ref()).is_nan());
}

// ---------------------------------------------------------------------------------- optim --

#[test]
fn optimisers_minimise_rosenbrock() {
    let rosen = |x: &[f64], g: &mut [f64]| {
        let (a, b) = (x[0], x[1]);
        g[0] = -2.0 * (1.0 - a) - 400.0 * a * (b - a * a);
        g[1] = 200.0 * (b - a * a);
        (1.0 - a).powi(2) + 100.0 * (b - a * a).powi(2)
    };
    let mut x = vec![-1.2, 1.0];
    let opts = OptimOptions { max_iter: 5000, grad_tol: 1e-8, ..Default::default() };
    let r = optim::ncg(rosen, &mut x, &opts, &never);
    assert!((x[0] - 1.0).abs() < 1e-5 && (x[1] - 1.0).abs() < 1e-5, "{x:?} {r:?}");
    let mut x = vec![-1.2, 1.0];
    let opts = OptimOptions { grad_tol: 1e-8, ..OptimOptions::lbfgs_default() };
    let r = optim::lbfgs(rosen, &mut x, &opts, &never);
    assert!((x[0] - 1.0).abs() < 1e-5 && (x[1] - 1.0).abs() < 1e-5, "{x:?} {r:?}");
}
