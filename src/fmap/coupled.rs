//! Coupled Functional Maps (Eynard, Rodolà, Glashoff, Bronstein, 3DV 2016), docs/MATH.md §5.
//!
//! Energy (paper eq. 10 in our column convention, §5.1):
//! ```text
//! E(C1, C2) = ‖C1 A − B‖_{2,1,ε} + ‖A − C2 B‖_{2,1,ε}
//!           + μ1 ‖C2 C1 − I‖_F² + μ2 (‖C1 ∘ W‖_F² + ‖C2 ∘ W‖_F²)
//! ```
//! with `A` k_X×q, `B` k_Y×q, `C1` k_Y×k_X (X→Y coefficients, `C1 A ≈ B`), `C2` k_X×k_Y
//! (`C2 B ≈ A`), `I = I_{k_X}`, and the smoothed L2,1 norm `‖R‖_{2,1,ε} = Σ_p sqrt(‖r_p‖² + ε)`
//! over the groups chosen by [`L21Groups`]. `W` is the funnel weight ([`crate::fmap::funnel_weight`])
//! of shape k_Y×k_X for C1 and k_X×k_Y for C2 (it is symmetric, so for square maps both are the
//! same matrix). Minimised by nonlinear CG (Polak–Ribière+) with a strong-Wolfe line search,
//! parameter vector `x = [vec_rowmajor(C1); vec_rowmajor(C2)]` (§5.2).
//!
//! Deviation from the spec: rectangular bases (k_X ≠ k_Y) are accepted; the funnel weights are
//! then evaluated on the rectangular index grid with the same formula (the PFM slanted diagonal
//! is not used).

use super::fm::{fm_least_squares, fm_regularized};
use super::funnel::{FUNNEL_SIGMA, funnel_weight};
use super::optim::{self, OptimOptions, StopReason};
use super::{
    FmapError, check_descriptors, check_finite, check_nonneg, check_shape, coupling_residual,
};
use faer::linalg::matmul::matmul;
use faer::linalg::solvers::DenseSolveCore;
use faer::reborrow::{Reborrow, ReborrowMut};
use faer::{Accum, Mat, MatMut, MatRef, Par};

/// Grouping of the L2,1 data terms (§5.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum L21Groups {
    /// One group per descriptor: sum of the column norms of the k×q residuals (default).
    #[default]
    Descriptor,
    /// One group per basis function: sum of the row norms (the paper's definition applied
    /// literally to its transposed q×k matrices); for ablation.
    Basis,
}

/// Norm of the data terms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DataNorm {
    /// Smoothed L2,1 norm `Σ_groups sqrt(‖r_g‖² + ε)` (the paper's; default).
    #[default]
    L21,
    /// Squared Frobenius norm `‖R‖_F²` — a different method (no exact-penalty behaviour),
    /// kept only as an ablation (§5.7 pitfalls).
    Frobenius2,
}

/// Initialisation of CFM (§5.5).
#[derive(Debug, Clone, PartialEq)]
pub enum CfmInit {
    /// Min-norm least squares `C1 = B A⁺`, `C2 = A B⁺` (the paper's literal reading).
    FmLs,
    /// FM-Reg with the funnel mask `W∘W` and weight `mu` (C1 from (A, B), C2 from (B, A));
    /// the default with `mu = 1e−2`.
    FmFunnel {
        /// Mask weight μ of [`crate::fmap::fm_regularized`].
        mu: f64,
    },
    /// Identity-shaped `C1 = I` (k_Y×k_X), `C2 = I` (k_X×k_Y).
    Identity,
    /// PFM-style `(max W − W)/max W` for both maps.
    PfmFunnel,
    /// Explicit start: `c1` k_Y×k_X, `c2` k_X×k_Y.
    Given {
        /// Start for C1 (k_Y×k_X).
        c1: Mat<f64>,
        /// Start for C2 (k_X×k_Y).
        c2: Mat<f64>,
    },
}

impl Default for CfmInit {
    fn default() -> Self {
        CfmInit::FmFunnel { mu: 1e-2 }
    }
}

/// Which smooth optimiser CFM uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CfmOptimizer {
    /// Nonlinear conjugate gradients (§5.6; β rule from [`OptimOptions::beta`]).
    #[default]
    Ncg,
    /// L-BFGS (memory [`OptimOptions::lbfgs_memory`]); set `optim.wolfe_c2 = 0.9` for it.
    Lbfgs,
}

/// Options of [`cfm`] and [`cfm_energy`].
#[derive(Debug, Clone, PartialEq)]
pub struct CfmOptions {
    /// Coupling weight μ1 (default 10, §5.4).
    pub mu1: f64,
    /// Funnel weight μ2 (default 1e−2, §5.4).
    pub mu2: f64,
    /// Smoothing ε of the L2,1 norm (default 1e−8; relative to unit-normalised descriptors).
    pub eps: f64,
    /// L2,1 grouping (default by descriptor).
    pub groups: L21Groups,
    /// Data norm (default L2,1).
    pub data_norm: DataNorm,
    /// Funnel decay σ (default 0.03).
    pub funnel_sigma: f64,
    /// If true, both μ are multiplied by `q/50` (the §5.4 scaling heuristic; default false).
    pub scale_mu_by_q: bool,
    /// Start (default FM-Reg with the funnel mask, μ = 1e−2).
    pub init: CfmInit,
    /// Fix `C1[:,0] = e_0`, `C2[:,0] = e_0` (unit-area shapes with positive φ_0, ψ_0).
    pub freeze_constant: bool,
    /// ε continuation: these ε are solved first, in order, each warm-started, then `eps`
    /// (e.g. `[1e−4, 1e−6]`). Empty = no continuation.
    pub eps_continuation: Vec<f64>,
    /// μ1 continuation: after the main solve, for each value (> current μ1) in order, re-solve
    /// warm-started while `‖C2C1 − I‖_F/√k_X > coupling_tol`. Empty = none.
    pub mu1_continuation: Vec<f64>,
    /// Coupling tolerance of the μ1 continuation (default 1e−2).
    pub coupling_tol: f64,
    /// Optimiser.
    pub optimizer: CfmOptimizer,
    /// Optimiser settings (per stage). Default: §5.6 NCG defaults with `max_iter = 1000`.
    ///
    /// Measured budget (release, one core, synthetic k = q = 100 with 10 outlier columns): one
    /// energy+gradient evaluation costs 0.6–1.4 ms, NCG uses ≈ 2.2 evaluations per iteration,
    /// so `max_iter = 80` stays under 0.3 s; the energy is flat there and the error to the
    /// ground truth moved only from 6.16 (25 it) to 6.07 (80 it) and 5.67 (1000 it).
    pub optim: OptimOptions,
}

impl Default for CfmOptions {
    fn default() -> Self {
        Self {
            mu1: 10.0,
            mu2: 1e-2,
            eps: 1e-8,
            groups: L21Groups::Descriptor,
            data_norm: DataNorm::L21,
            funnel_sigma: FUNNEL_SIGMA,
            scale_mu_by_q: false,
            init: CfmInit::default(),
            freeze_constant: false,
            eps_continuation: Vec::new(),
            mu1_continuation: Vec::new(),
            coupling_tol: 1e-2,
            optimizer: CfmOptimizer::Ncg,
            optim: OptimOptions::default(),
        }
    }
}

/// Result of [`cfm`].
#[derive(Debug, Clone)]
pub struct CfmResult {
    /// C1, k_Y×k_X: X-coefficients → Y (`C1 A ≈ B`).
    pub c1: Mat<f64>,
    /// C2, k_X×k_Y: Y-coefficients → X (`C2 B ≈ A`).
    pub c2: Mat<f64>,
    /// Total iterations over all stages.
    pub iterations: usize,
    /// Total energy/gradient evaluations.
    pub evaluations: usize,
    /// Final energy (with the last stage's ε and μ1).
    pub objective: f64,
    /// Final gradient norm (Euclidean, over both maps).
    pub grad_norm: f64,
    /// `‖C2 C1 − I‖_F`.
    pub coupling_residual: f64,
    /// Whether the last stage stopped on a convergence test.
    pub converged: bool,
    /// Stop reason of the last stage.
    pub stop: StopReason,
    /// Number of stages solved (continuation).
    pub stages: usize,
    /// Energy after each iteration (concatenated over stages), if `optim.record_history`.
    pub history: Vec<f64>,
}

/// Energy evaluator with preallocated work matrices (no allocation per evaluation).
struct CfmEval<'a> {
    a: MatRef<'a, f64>,
    b: MatRef<'a, f64>,
    w2_1: Mat<f64>, // W∘W, k_Y×k_X
    w2_2: Mat<f64>, // W∘W, k_X×k_Y
    mu1: f64,
    mu2: f64,
    eps: f64,
    groups: L21Groups,
    norm: DataNorm,
    r1: Mat<f64>,    // k_Y×q
    r2: Mat<f64>,    // k_X×q
    delta: Mat<f64>, // k_X×k_X
}

impl<'a> CfmEval<'a> {
    fn new(a: MatRef<'a, f64>, b: MatRef<'a, f64>, o: &CfmOptions) -> Result<Self, FmapError> {
        let (kx, ky, q) = check_descriptors(a, b)?;
        check_nonneg("mu1", o.mu1)?;
        check_nonneg("mu2", o.mu2)?;
        check_nonneg("eps", o.eps)?;
        for &e in &o.eps_continuation {
            check_nonneg("eps_continuation", e)?;
        }
        for &m in &o.mu1_continuation {
            check_nonneg("mu1_continuation", m)?;
        }
        let sq = |mut w: Mat<f64>| {
            for j in 0..w.ncols() {
                for i in 0..w.nrows() {
                    w[(i, j)] *= w[(i, j)];
                }
            }
            w
        };
        let scale = if o.scale_mu_by_q { q as f64 / 50.0 } else { 1.0 };
        Ok(Self {
            a,
            b,
            w2_1: sq(funnel_weight(ky, kx, o.funnel_sigma)?),
            w2_2: sq(funnel_weight(kx, ky, o.funnel_sigma)?),
            mu1: o.mu1 * scale,
            mu2: o.mu2 * scale,
            eps: o.eps,
            groups: o.groups,
            norm: o.data_norm,
            r1: Mat::zeros(ky, q),
            r2: Mat::zeros(kx, q),
            delta: Mat::zeros(kx, kx),
        })
    }

    /// Data term of residual `r` (in place: replaced by `r Ω`, `Ω r` or `2r`, the factor that
    /// multiplies the descriptor matrix in the gradient).
    fn data_term(r: &mut Mat<f64>, groups: L21Groups, norm: DataNorm, eps: f64) -> f64 {
        let (m, n) = (r.nrows(), r.ncols());
        let mut e = 0.0;
        match (norm, groups) {
            (DataNorm::Frobenius2, _) => {
                for j in 0..n {
                    for i in 0..m {
                        e += r[(i, j)] * r[(i, j)];
                        r[(i, j)] *= 2.0;
                    }
                }
            }
            (DataNorm::L21, L21Groups::Descriptor) => {
                for j in 0..n {
                    let mut s = eps;
                    for i in 0..m {
                        s += r[(i, j)] * r[(i, j)];
                    }
                    let nrm = s.sqrt();
                    e += nrm;
                    let w = if nrm > 0.0 { 1.0 / nrm } else { 0.0 };
                    for i in 0..m {
                        r[(i, j)] *= w;
                    }
                }
            }
            (DataNorm::L21, L21Groups::Basis) => {
                for i in 0..m {
                    let mut s = eps;
                    for j in 0..n {
                        s += r[(i, j)] * r[(i, j)];
                    }
                    let nrm = s.sqrt();
                    e += nrm;
                    let w = if nrm > 0.0 { 1.0 / nrm } else { 0.0 };
                    for j in 0..n {
                        r[(i, j)] *= w;
                    }
                }
            }
        }
        e
    }

    /// E(C1, C2); gradients written into g1 (k_Y×k_X) and g2 (k_X×k_Y).
    fn eval(
        &mut self,
        c1: MatRef<'_, f64>,
        c2: MatRef<'_, f64>,
        mut g1: MatMut<'_, f64>,
        mut g2: MatMut<'_, f64>,
    ) -> f64 {
        let (ky, kx) = (c1.nrows(), c1.ncols());
        let q = self.a.ncols();
        // R1 = C1 A − B; ∂/∂C1 = R1 Ω1 Aᵀ.
        matmul(self.r1.as_mut(), Accum::Replace, c1, self.a, 1.0, Par::Seq);
        for j in 0..q {
            for i in 0..ky {
                self.r1[(i, j)] -= self.b[(i, j)];
            }
        }
        let mut e = Self::data_term(&mut self.r1, self.groups, self.norm, self.eps);
        matmul(g1.rb_mut(), Accum::Replace, self.r1.as_ref(), self.a.transpose(), 1.0, Par::Seq);
        // R2 = A − C2 B; ∂/∂C2 = −R2 Ω2 Bᵀ.
        matmul(self.r2.as_mut(), Accum::Replace, c2, self.b, -1.0, Par::Seq);
        for j in 0..q {
            for i in 0..kx {
                self.r2[(i, j)] += self.a[(i, j)];
            }
        }
        e += Self::data_term(&mut self.r2, self.groups, self.norm, self.eps);
        matmul(g2.rb_mut(), Accum::Replace, self.r2.as_ref(), self.b.transpose(), -1.0, Par::Seq);
        // Δ = C2 C1 − I; μ1‖Δ‖²; ∂/∂C1 = 2μ1 C2ᵀΔ, ∂/∂C2 = 2μ1 Δ C1ᵀ.
        if self.mu1 != 0.0 {
            matmul(self.delta.as_mut(), Accum::Replace, c2, c1, 1.0, Par::Seq);
            let mut s = 0.0;
            for j in 0..kx {
                self.delta[(j, j)] -= 1.0;
                for i in 0..kx {
                    s += self.delta[(i, j)] * self.delta[(i, j)];
                }
            }
            e += self.mu1 * s;
            let t = 2.0 * self.mu1;
            matmul(g1.rb_mut(), Accum::Add, c2.transpose(), self.delta.as_ref(), t, Par::Seq);
            matmul(g2.rb_mut(), Accum::Add, self.delta.as_ref(), c1.transpose(), t, Par::Seq);
        }
        // μ2 (‖C1∘W‖² + ‖C2∘W‖²).
        if self.mu2 != 0.0 {
            let t = 2.0 * self.mu2;
            let mut s = 0.0;
            for i in 0..ky {
                for j in 0..kx {
                    let (w, c) = (self.w2_1[(i, j)], c1[(i, j)]);
                    s += w * c * c;
                    g1[(i, j)] += t * w * c;
                }
            }
            for i in 0..kx {
                for j in 0..ky {
                    let (w, c) = (self.w2_2[(i, j)], c2[(i, j)]);
                    s += w * c * c;
                    g2[(i, j)] += t * w * c;
                }
            }
            e += self.mu2 * s;
        }
        e
    }
}

/// The CFM energy (§5.1) at (C1 k_Y×k_X, C2 k_X×k_Y) with the μ, ε, grouping and σ of `opts`.
/// If `grad` is given, `(∂E/∂C1, ∂E/∂C2)` (k_Y×k_X, k_X×k_Y) are written into it (§5.2).
pub fn cfm_energy(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    c1: MatRef<'_, f64>,
    c2: MatRef<'_, f64>,
    opts: &CfmOptions,
    grad: Option<(MatMut<'_, f64>, MatMut<'_, f64>)>,
) -> Result<f64, FmapError> {
    let mut ev = CfmEval::new(a, b, opts)?;
    let (kx, ky) = (a.nrows(), b.nrows());
    check_shape("C1 (k_Y×k_X)", c1, (ky, kx))?;
    check_shape("C2 (k_X×k_Y)", c2, (kx, ky))?;
    check_finite("C1", c1)?;
    check_finite("C2", c2)?;
    Ok(match grad {
        Some((g1, g2)) => {
            check_shape("dE/dC1 (k_Y×k_X)", g1.rb(), (ky, kx))?;
            check_shape("dE/dC2 (k_X×k_Y)", g2.rb(), (kx, ky))?;
            ev.eval(c1, c2, g1, g2)
        }
        None => {
            let (mut g1, mut g2) = (Mat::zeros(ky, kx), Mat::zeros(kx, ky));
            ev.eval(c1, c2, g1.as_mut(), g2.as_mut())
        }
    })
}

/// The start (C1, C2) of `init` (§5.5).
pub fn cfm_initial_maps(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    init: &CfmInit,
    funnel_sigma: f64,
) -> Result<(Mat<f64>, Mat<f64>), FmapError> {
    let (kx, ky, _) = check_descriptors(a, b)?;
    Ok(match init {
        CfmInit::FmLs => (fm_least_squares(a, b)?, fm_least_squares(b, a)?),
        CfmInit::FmFunnel { mu } => {
            let m1 = super::funnel::funnel_mask(ky, kx, funnel_sigma)?;
            let m2 = super::funnel::funnel_mask(kx, ky, funnel_sigma)?;
            (fm_regularized(a, b, m1.as_ref(), *mu)?, fm_regularized(b, a, m2.as_ref(), *mu)?)
        }
        CfmInit::Identity => (
            Mat::from_fn(ky, kx, |i, j| if i == j { 1.0 } else { 0.0 }),
            Mat::from_fn(kx, ky, |i, j| if i == j { 1.0 } else { 0.0 }),
        ),
        CfmInit::PfmFunnel => {
            let pfm = |r: usize, c: usize| -> Result<Mat<f64>, FmapError> {
                let w = funnel_weight(r, c, funnel_sigma)?;
                let mut mx = 0.0f64;
                for j in 0..c {
                    for i in 0..r {
                        mx = mx.max(w[(i, j)]);
                    }
                }
                let mx = if mx > 0.0 { mx } else { 1.0 };
                Ok(Mat::from_fn(r, c, |i, j| (mx - w[(i, j)]) / mx))
            };
            (pfm(ky, kx)?, pfm(kx, ky)?)
        }
        CfmInit::Given { c1, c2 } => {
            check_shape("init C1 (k_Y×k_X)", c1.as_ref(), (ky, kx))?;
            check_shape("init C2 (k_X×k_Y)", c2.as_ref(), (kx, ky))?;
            check_finite("init C1", c1.as_ref())?;
            check_finite("init C2", c2.as_ref())?;
            (c1.clone(), c2.clone())
        }
    })
}

/// Coupled Functional Maps (§5): minimises [`cfm_energy`] from the start of `opts.init` by
/// NCG (or L-BFGS) with strong-Wolfe line search, with optional ε and μ1 continuation.
///
/// `A` is k_X×q, `B` is k_Y×q. Returns C1 (k_Y×k_X, `C1 A ≈ B`) and C2 (k_X×k_Y, `C2 B ≈ A`).
/// Stops per stage on `‖∇E‖ ≤ grad_tol` (or relative), stalled decrease, tiny step, line-search
/// failure, `max_iter`, or when `cancel()` returns true (polled once per iteration; the current
/// iterate is returned with [`StopReason::Cancelled`]).
pub fn cfm(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    opts: &CfmOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<CfmResult, FmapError> {
    let mut ev = CfmEval::new(a, b, opts)?;
    let (kx, ky) = (a.nrows(), b.nrows());
    let (c1, c2) = cfm_initial_maps(a, b, &opts.init, opts.funnel_sigma)?;
    let n1 = ky * kx;
    let mut x = vec![0.0; 2 * n1];
    for i in 0..ky {
        for j in 0..kx {
            x[i * kx + j] = c1[(i, j)];
        }
    }
    for i in 0..kx {
        for j in 0..ky {
            x[n1 + i * ky + j] = c2[(i, j)];
        }
    }
    if opts.freeze_constant {
        for i in 0..ky {
            x[i * kx] = if i == 0 { 1.0 } else { 0.0 };
        }
        for i in 0..kx {
            x[n1 + i * ky] = if i == 0 { 1.0 } else { 0.0 };
        }
    }
    let mut stages: Vec<(f64, f64)> = opts.eps_continuation.iter().map(|&e| (ev.mu1, e)).collect();
    if stages.last().map(|s| s.1) != Some(opts.eps) || stages.is_empty() {
        stages.push((ev.mu1, opts.eps));
    }
    let q_scale = ev.mu1 / opts.mu1.max(f64::MIN_POSITIVE);
    let freeze = opts.freeze_constant;
    let mut total_iter = 0;
    let mut total_evals = 0;
    let mut history = Vec::new();
    let mut last = None;
    let mut n_stages = 0;
    let mut extra = opts.mu1_continuation.iter().copied();
    let mut si = 0;
    loop {
        let (mu1, eps) = if si < stages.len() {
            stages[si]
        } else {
            // μ1 continuation while the coupling residual is too large.
            let c1v = MatRef::from_row_major_slice(&x[..n1], ky, kx);
            let c2v = MatRef::from_row_major_slice(&x[n1..], kx, ky);
            if coupling_residual(c1v, c2v) / (kx as f64).sqrt() <= opts.coupling_tol {
                break;
            }
            match extra
                .by_ref()
                .map(|m| m * if opts.scale_mu_by_q { q_scale } else { 1.0 })
                .find(|&m| m > ev.mu1)
            {
                Some(m) => (m, opts.eps),
                None => break,
            }
        };
        si += 1;
        ev.mu1 = mu1;
        ev.eps = eps;
        let fun = |xv: &[f64], gv: &mut [f64]| {
            let (x1, x2) = xv.split_at(n1);
            let (g1s, g2s) = gv.split_at_mut(n1);
            let e = ev.eval(
                MatRef::from_row_major_slice(x1, ky, kx),
                MatRef::from_row_major_slice(x2, kx, ky),
                MatMut::from_row_major_slice_mut(g1s, ky, kx),
                MatMut::from_row_major_slice_mut(g2s, kx, ky),
            );
            if freeze {
                for i in 0..ky {
                    g1s[i * kx] = 0.0;
                }
                for i in 0..kx {
                    g2s[i * ky] = 0.0;
                }
            }
            e
        };
        let rep = match opts.optimizer {
            CfmOptimizer::Ncg => optim::ncg(fun, &mut x, &opts.optim, cancel),
            CfmOptimizer::Lbfgs => optim::lbfgs(fun, &mut x, &opts.optim, cancel),
        };
        n_stages += 1;
        total_iter += rep.iterations;
        total_evals += rep.evaluations;
        history.extend_from_slice(&rep.history);
        let stop = rep.stop;
        last = Some(rep);
        if matches!(stop, StopReason::Cancelled | StopReason::NonFinite) {
            break;
        }
    }
    let rep = last.expect("at least one stage is always solved");
    let c1 = Mat::from_fn(ky, kx, |i, j| x[i * kx + j]);
    let c2 = Mat::from_fn(kx, ky, |i, j| x[n1 + i * ky + j]);
    Ok(CfmResult {
        coupling_residual: coupling_residual(c1.as_ref(), c2.as_ref()),
        c1,
        c2,
        iterations: total_iter,
        evaluations: total_evals,
        objective: rep.objective,
        grad_norm: rep.grad_norm,
        converged: rep.stop.is_converged(),
        stop: rep.stop,
        stages: n_stages,
        history,
    })
}

/// Largest accepted `‖C1‖_F·‖C1⁻¹‖_F / k` (a cheap condition-number bound) in [`cfm_exact`].
pub const EXACT_MAX_COND: f64 = 1e8;

/// CFM with **exact** coupling (docs/MATH.md §5.7, the paper's "biorthogonal manifold"):
/// minimises over invertible `C1` (square, k×k) with `C2 := C1⁻¹`
/// ```text
/// Ẽ(C1) = ‖C1 A − B‖_{2,1,ε} + ‖A − C1⁻¹ B‖_{2,1,ε} + μ2 (‖C1∘W‖² + ‖C1⁻¹∘W‖²)
/// ```
/// with gradient `∇Ẽ = G1 − C1⁻ᵀ G2 C1⁻ᵀ`, where `G1`, `G2` are the partial gradients of
/// [`cfm_energy`] (μ1 = 0) at `(C1, C1⁻¹)`. `C1⁻¹` comes from a partially pivoted LU at every
/// evaluation; a trial point with `‖C1‖_F·‖C1⁻¹‖_F / k > EXACT_MAX_COND` (or a non-finite
/// inverse) gets the value +∞, so the line search backs off from singular maps.
///
/// `start` is the initial C1 (k×k, e.g. the penalised [`cfm`] solution). `opts.mu1` and the
/// continuations are ignored; ε, μ2, grouping, data norm, σ, optimiser settings are used.
/// The result's `c2` is `C1⁻¹` and its `coupling_residual` is at rounding level.
///
/// Errors: non-square bases ([`FmapError::ShapeMismatch`]), a start that is singular or too
/// ill-conditioned ([`FmapError::InvalidParameter`] named "cond(C1 start)").
pub fn cfm_exact(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    start: MatRef<'_, f64>,
    opts: &CfmOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<CfmResult, FmapError> {
    let (kx, ky, _q) = check_descriptors(a, b)?;
    if kx != ky {
        return Err(FmapError::ShapeMismatch {
            what: "B (exact coupling needs k_Y = k_X)",
            expected: (kx, b.ncols()),
            got: (ky, b.ncols()),
        });
    }
    check_shape("C1 start (k×k)", start, (kx, kx))?;
    check_finite("C1 start", start)?;
    let k = kx;
    let mut o = opts.clone();
    o.mu1 = 0.0;
    let mut ev = CfmEval::new(a, b, &o)?;
    ev.eps = opts.eps;
    if exact_inverse(start).is_none() {
        return Err(FmapError::InvalidParameter {
            what: "cond(C1 start)",
            value: super::fro(start) * super::fro(start.partial_piv_lu().inverse().as_ref())
                / k as f64,
        });
    }
    let mut x = vec![0.0; k * k];
    for i in 0..k {
        for j in 0..k {
            x[i * k + j] = start[(i, j)];
        }
    }
    let mut work = ExactWork::new(k);
    let fun = |xv: &[f64], gv: &mut [f64]| -> f64 {
        let c1 = MatRef::from_row_major_slice(xv, k, k);
        exact_eval(&mut ev, &mut work, c1, MatMut::from_row_major_slice_mut(gv, k, k))
    };
    let rep = match opts.optimizer {
        CfmOptimizer::Ncg => optim::ncg(fun, &mut x, &opts.optim, cancel),
        CfmOptimizer::Lbfgs => optim::lbfgs(fun, &mut x, &opts.optim, cancel),
    };
    let c1 = Mat::from_fn(k, k, |i, j| x[i * k + j]);
    let c2 = match exact_inverse(c1.as_ref()) {
        Some(inv) => inv,
        None => c1.partial_piv_lu().inverse(),
    };
    Ok(CfmResult {
        coupling_residual: coupling_residual(c1.as_ref(), c2.as_ref()),
        c1,
        c2,
        iterations: rep.iterations,
        evaluations: rep.evaluations,
        objective: rep.objective,
        grad_norm: rep.grad_norm,
        converged: rep.stop.is_converged(),
        stop: rep.stop,
        stages: 1,
        history: rep.history,
    })
}

/// `C1⁻¹` by partially pivoted LU, or `None` when `‖C1‖_F·‖C1⁻¹‖_F / k > EXACT_MAX_COND` or
/// the inverse is not finite.
fn exact_inverse(c1: MatRef<'_, f64>) -> Option<Mat<f64>> {
    let k = c1.nrows().max(1);
    let inv = c1.partial_piv_lu().inverse();
    let cond = super::fro(c1) * super::fro(inv.as_ref()) / k as f64;
    if !cond.is_finite() || cond > EXACT_MAX_COND {
        return None;
    }
    Some(inv)
}

struct ExactWork {
    g1: Mat<f64>,
    g2: Mat<f64>,
    tmp: Mat<f64>,
}

impl ExactWork {
    fn new(k: usize) -> Self {
        Self { g1: Mat::zeros(k, k), g2: Mat::zeros(k, k), tmp: Mat::zeros(k, k) }
    }
}

/// Ẽ(C1) and its gradient `G1 − C2ᵀ G2 C2ᵀ` (C2 = C1⁻¹); +∞ (zero gradient) when C1 is too
/// ill-conditioned.
fn exact_eval(
    ev: &mut CfmEval<'_>,
    w: &mut ExactWork,
    c1: MatRef<'_, f64>,
    mut grad: MatMut<'_, f64>,
) -> f64 {
    let Some(c2) = exact_inverse(c1) else {
        grad.fill(0.0);
        return f64::INFINITY;
    };
    let e = ev.eval(c1, c2.as_ref(), w.g1.as_mut(), w.g2.as_mut());
    matmul(w.tmp.as_mut(), Accum::Replace, c2.transpose(), w.g2.as_ref(), 1.0, Par::Seq);
    grad.copy_from(&w.g1);
    matmul(grad.rb_mut(), Accum::Add, w.tmp.as_ref(), c2.transpose(), -1.0, Par::Seq);
    e
}

/// The exact-coupling energy Ẽ(C1) of [`cfm_exact`] (μ1 ignored) for a square C1 (k×k); if
/// `grad` is given, `∇Ẽ` (k×k) is written into it. +∞ when C1 is singular or
/// `‖C1‖_F‖C1⁻¹‖_F/k > EXACT_MAX_COND`.
pub fn cfm_exact_energy(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    c1: MatRef<'_, f64>,
    opts: &CfmOptions,
    grad: Option<MatMut<'_, f64>>,
) -> Result<f64, FmapError> {
    let (kx, ky, _q) = check_descriptors(a, b)?;
    check_shape("C1 (k×k)", c1, (ky, kx))?;
    if kx != ky {
        return Err(FmapError::ShapeMismatch {
            what: "B (exact coupling needs k_Y = k_X)",
            expected: (kx, b.ncols()),
            got: (ky, b.ncols()),
        });
    }
    check_finite("C1", c1)?;
    let mut o = opts.clone();
    o.mu1 = 0.0;
    let mut ev = CfmEval::new(a, b, &o)?;
    let mut w = ExactWork::new(kx);
    Ok(match grad {
        Some(g) => {
            check_shape("gradient (k×k)", g.rb(), (kx, kx))?;
            exact_eval(&mut ev, &mut w, c1, g)
        }
        None => {
            let mut g = Mat::zeros(kx, kx);
            exact_eval(&mut ev, &mut w, c1, g.as_mut())
        }
    })
}
