//! Smooth unconstrained optimisers shared by [`crate::fmap::fm`] and [`crate::fmap::coupled`]:
//! nonlinear conjugate gradients (Polak–Ribière+ or Hestenes–Stiefel+, docs/MATH.md §5.6),
//! L-BFGS (two-loop recursion), and a strong-Wolfe line search (bracketing + zoom with
//! safeguarded cubic interpolation, Nocedal–Wright Alg. 3.5/3.6).
//!
//! The objective is a closure `f(x, g) -> E(x)` that writes `∇E(x)` into `g` (same length as
//! `x`). All work buffers are allocated once per solve; the iteration loop allocates nothing
//! (except the optional history).

/// β rule of nonlinear conjugate gradients.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BetaRule {
    /// Polak–Ribière+: `β = max(0, g⁺ᵀ(g⁺ − g)/gᵀg)` (default, §5.6).
    #[default]
    PolakRibierePlus,
    /// Hestenes–Stiefel+: `β = max(0, g⁺ᵀ(g⁺ − g)/dᵀ(g⁺ − g))` (Manopt's default).
    HestenesStiefelPlus,
}

/// Which norm of the gradient the stopping test uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GradNorm {
    /// Euclidean norm (Manopt, §5.6).
    #[default]
    L2,
    /// Max-abs norm (scipy L-BFGS-B `pgtol`, §4.3).
    Inf,
}

/// Why an optimiser stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// `‖g‖ ≤ grad_tol` or `‖g‖ ≤ grad_tol_rel·‖g0‖`.
    GradientTolerance,
    /// `|E_t − E_{t+1}| ≤ rel_decrease_tol·max(1, |E_t|)` for `stall_iters` iterations in a row.
    RelativeDecrease,
    /// Step `‖α d‖` fell below `min_step`.
    StepTooSmall,
    /// `max_iter` reached.
    MaxIterations,
    /// The line search failed twice (also after a steepest-descent restart).
    LineSearchFailed,
    /// The `cancel` callback returned true.
    Cancelled,
    /// The objective or gradient became non-finite at the start point.
    NonFinite,
}

impl StopReason {
    /// True for the reasons that count as convergence (gradient tolerance, relative decrease).
    pub fn is_converged(self) -> bool {
        matches!(self, StopReason::GradientTolerance | StopReason::RelativeDecrease)
    }
}

/// Options shared by [`ncg`] and [`lbfgs`].
#[derive(Debug, Clone, PartialEq)]
pub struct OptimOptions {
    /// Maximum number of iterations (line searches).
    pub max_iter: usize,
    /// Absolute gradient tolerance (norm chosen by `grad_norm`).
    pub grad_tol: f64,
    /// Relative gradient tolerance, against the initial gradient norm.
    pub grad_tol_rel: f64,
    /// Norm used for the gradient tests.
    pub grad_norm: GradNorm,
    /// Relative decrease tolerance (see [`StopReason::RelativeDecrease`]).
    pub rel_decrease_tol: f64,
    /// Consecutive small decreases needed to stop.
    pub stall_iters: usize,
    /// Minimum step length `‖α d‖₂`.
    pub min_step: f64,
    /// Sufficient-decrease constant of the Wolfe conditions.
    pub wolfe_c1: f64,
    /// Curvature constant of the strong Wolfe conditions (0.1 for NCG, 0.9 for L-BFGS).
    pub wolfe_c2: f64,
    /// Maximum objective evaluations per line search.
    pub max_ls_evals: usize,
    /// β rule (NCG only).
    pub beta: BetaRule,
    /// Memory (L-BFGS only).
    pub lbfgs_memory: usize,
    /// Record the objective after every iteration in [`OptimReport::history`].
    pub record_history: bool,
}

impl Default for OptimOptions {
    /// NCG defaults of docs/MATH.md §5.6.
    fn default() -> Self {
        Self {
            max_iter: 1000,
            grad_tol: 1e-6,
            grad_tol_rel: 1e-8,
            grad_norm: GradNorm::L2,
            rel_decrease_tol: 1e-12,
            stall_iters: 3,
            min_step: 1e-10,
            wolfe_c1: 1e-4,
            wolfe_c2: 0.1,
            max_ls_evals: 20,
            beta: BetaRule::PolakRibierePlus,
            lbfgs_memory: 10,
            record_history: false,
        }
    }
}

impl OptimOptions {
    /// L-BFGS defaults close to scipy `fmin_l_bfgs_b` (§4.3): memory 10, `‖g‖_∞ ≤ 1e−5`,
    /// relative decrease `≤ 1e7·ε_mach` (once), max 15000 iterations, `c2 = 0.9`.
    pub fn lbfgs_default() -> Self {
        Self {
            max_iter: 15000,
            grad_tol: 1e-5,
            grad_tol_rel: 0.0,
            grad_norm: GradNorm::Inf,
            rel_decrease_tol: 1e7 * f64::EPSILON,
            stall_iters: 1,
            min_step: 1e-14,
            wolfe_c2: 0.9,
            ..Self::default()
        }
    }
}

/// Outcome of [`ncg`] / [`lbfgs`]. The minimiser itself is left in the `x` passed in.
#[derive(Debug, Clone, PartialEq)]
pub struct OptimReport {
    /// Completed iterations.
    pub iterations: usize,
    /// Objective/gradient evaluations.
    pub evaluations: usize,
    /// Final objective.
    pub objective: f64,
    /// Final gradient norm (Euclidean).
    pub grad_norm: f64,
    /// Why it stopped.
    pub stop: StopReason,
    /// Objective after each iteration (index 0 = start), if requested.
    pub history: Vec<f64>,
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn norm(a: &[f64], which: GradNorm) -> f64 {
    match which {
        GradNorm::L2 => dot(a, a).sqrt(),
        GradNorm::Inf => a.iter().fold(0.0f64, |m, x| m.max(x.abs())),
    }
}

/// Scratch of the line search: trial point and its gradient.
struct Trial {
    x: Vec<f64>,
    g: Vec<f64>,
}

/// Minimiser of the cubic interpolating (a, fa, da), (b, fb, db), safeguarded to the inner
/// 80% of the interval; bisection when the cubic is degenerate.
fn cubic_step(a: f64, fa: f64, da: f64, b: f64, fb: f64, db: f64) -> f64 {
    let (lo, hi) = if a < b { (a, b) } else { (b, a) };
    let width = hi - lo;
    let d1 = da + db - 3.0 * (fa - fb) / (a - b);
    let disc = d1 * d1 - da * db;
    let mut t = f64::NAN;
    if disc >= 0.0 {
        let d2 = (b - a).signum() * disc.sqrt();
        let den = db - da + 2.0 * d2;
        if den != 0.0 {
            t = b - (b - a) * (db + d2 - d1) / den;
        }
    }
    if !t.is_finite() || t < lo + 0.1 * width || t > hi - 0.1 * width {
        t = 0.5 * (lo + hi);
    }
    t
}

/// Strong-Wolfe line search along `d` from `x` (Nocedal–Wright Alg. 3.5 + 3.6).
///
/// On success returns `(α, E(x+αd))` with `trial.x = x + αd`, `trial.g = ∇E(trial.x)`. If the
/// evaluation budget runs out but a point with sufficient decrease was seen, that point is
/// re-evaluated and returned (Armijo-only step, keeps descent monotone). `None` otherwise.
#[allow(clippy::too_many_arguments)]
fn strong_wolfe<F: FnMut(&[f64], &mut [f64]) -> f64>(
    f: &mut F,
    x: &[f64],
    f0: f64,
    dphi0: f64,
    d: &[f64],
    alpha_init: f64,
    opts: &OptimOptions,
    trial: &mut Trial,
    evals: &mut usize,
) -> Option<(f64, f64)> {
    let (c1, c2) = (opts.wolfe_c1, opts.wolfe_c2);
    let budget = opts.max_ls_evals.max(2);
    let mut used = 0usize;
    let mut phi = |alpha: f64, trial: &mut Trial, used: &mut usize, evals: &mut usize| {
        for i in 0..x.len() {
            trial.x[i] = x[i] + alpha * d[i];
        }
        *used += 1;
        *evals += 1;
        let v = f(&trial.x, &mut trial.g);
        let dv = dot(&trial.g, d);
        if v.is_finite() && dv.is_finite() { (v, dv) } else { (f64::INFINITY, f64::NAN) }
    };
    let armijo = |alpha: f64, v: f64| v <= f0 + c1 * alpha * dphi0;
    let (mut a_prev, mut f_prev, mut d_prev) = (0.0, f0, dphi0);
    let mut alpha = alpha_init;
    // Bracketing phase.
    let (mut lo, mut flo, mut dlo, mut hi, mut fhi, mut dhi);
    loop {
        let (v, dv) = phi(alpha, trial, &mut used, evals);
        if !armijo(alpha, v) || (a_prev > 0.0 && v >= f_prev) {
            (lo, flo, dlo, hi, fhi, dhi) = (a_prev, f_prev, d_prev, alpha, v, dv);
            break;
        }
        if dv.abs() <= -c2 * dphi0 {
            return Some((alpha, v));
        }
        if dv >= 0.0 {
            (lo, flo, dlo, hi, fhi, dhi) = (alpha, v, dv, a_prev, f_prev, d_prev);
            break;
        }
        if used >= budget {
            return Some((alpha, v)); // sufficient decrease holds at the current trial
        }
        (a_prev, f_prev, d_prev) = (alpha, v, dv);
        alpha *= 4.0;
    }
    // Zoom phase: lo always satisfies sufficient decrease and has the lowest value so far.
    loop {
        if used >= budget || (hi - lo).abs() <= 1e-16 * lo.abs().max(1e-300) {
            break;
        }
        let a = if fhi.is_finite() && dhi.is_finite() {
            cubic_step(lo, flo, dlo, hi, fhi, dhi)
        } else {
            0.5 * (lo + hi)
        };
        let (v, dv) = phi(a, trial, &mut used, evals);
        if !armijo(a, v) || v >= flo {
            (hi, fhi, dhi) = (a, v, dv);
        } else {
            if dv.abs() <= -c2 * dphi0 {
                return Some((a, v));
            }
            if dv * (hi - lo) >= 0.0 {
                (hi, fhi, dhi) = (lo, flo, dlo);
            }
            (lo, flo, dlo) = (a, v, dv);
        }
    }
    if lo > 0.0 && flo < f0 {
        let (v, _) = phi(lo, trial, &mut used, evals);
        if v.is_finite() && v <= flo.max(f0) {
            return Some((lo, v));
        }
    }
    None
}

struct Common {
    f: f64,
    g: Vec<f64>,
    trial: Trial,
    evals: usize,
    history: Vec<f64>,
    stall: usize,
}

impl Common {
    fn report(&self, iterations: usize, stop: StopReason) -> OptimReport {
        OptimReport {
            iterations,
            evaluations: self.evals,
            objective: self.f,
            grad_norm: norm(&self.g, GradNorm::L2),
            stop,
            history: self.history.clone(),
        }
    }
    /// Accepts the trial point; returns a stop reason if the decrease tests fire.
    fn accept(
        &mut self,
        x: &mut [f64],
        f_new: f64,
        step_norm: f64,
        opts: &OptimOptions,
    ) -> Option<StopReason> {
        let f_old = self.f;
        x.copy_from_slice(&self.trial.x);
        std::mem::swap(&mut self.g, &mut self.trial.g);
        self.f = f_new;
        if opts.record_history {
            self.history.push(f_new);
        }
        if (f_old - f_new).abs() <= opts.rel_decrease_tol * f_old.abs().max(1.0) {
            self.stall += 1;
            if self.stall >= opts.stall_iters.max(1) {
                return Some(StopReason::RelativeDecrease);
            }
        } else {
            self.stall = 0;
        }
        if step_norm <= opts.min_step {
            return Some(StopReason::StepTooSmall);
        }
        None
    }
}

/// The first evaluation of `f` at `x`: the state both solvers start from, or (`Err`) the
/// report of a start with a non-finite value or gradient.
fn start<F: FnMut(&[f64], &mut [f64]) -> f64>(
    f: &mut F,
    x: &[f64],
    opts: &OptimOptions,
) -> Result<Common, OptimReport> {
    let n = x.len();
    let mut g = vec![0.0; n];
    let fx = f(x, &mut g);
    let mut history = Vec::new();
    if opts.record_history {
        history.push(fx);
    }
    let c = Common {
        f: fx,
        g,
        trial: Trial { x: vec![0.0; n], g: vec![0.0; n] },
        evals: 1,
        history,
        stall: 0,
    };
    if !c.f.is_finite() || c.g.iter().any(|v| !v.is_finite()) {
        return Err(c.report(0, StopReason::NonFinite));
    }
    Ok(c)
}

/// Nonlinear conjugate gradients (docs/MATH.md §5.6) minimising `f` from `x` (overwritten with
/// the last iterate). `f(x, g)` returns `E(x)` and writes `∇E(x)` into `g`. `cancel` is polled
/// once per iteration.
///
/// Iteration: restart with `d = −g` when `gᵀd ≥ 0`; initial step `1/‖g‖` at t = 0, else
/// `α_prev·(g_{t−1}ᵀd_{t−1})/(gᵀd)` (N–W eq. 3.59); strong Wolfe; β by [`BetaRule`]; Powell
/// restart when `|g⁺ᵀg| ≥ 0.1‖g⁺‖²`; on line-search failure one steepest-descent retry.
pub fn ncg<F: FnMut(&[f64], &mut [f64]) -> f64>(
    mut f: F,
    x: &mut [f64],
    opts: &OptimOptions,
    cancel: &dyn Fn() -> bool,
) -> OptimReport {
    let n = x.len();
    let mut c = match start(&mut f, x, opts) {
        Ok(c) => c,
        Err(report) => return report,
    };
    let g0 = norm(&c.g, opts.grad_norm);
    let mut d: Vec<f64> = c.g.iter().map(|v| -v).collect();
    let mut gd_prev = 0.0f64;
    let mut alpha_prev = 0.0f64;
    for t in 0..opts.max_iter {
        let gn = norm(&c.g, opts.grad_norm);
        if gn <= opts.grad_tol || gn <= opts.grad_tol_rel * g0 {
            return c.report(t, StopReason::GradientTolerance);
        }
        if cancel() {
            return c.report(t, StopReason::Cancelled);
        }
        let mut gd = dot(&c.g, &d);
        let mut restarted = false;
        if !(gd < 0.0) {
            d.iter_mut().zip(&c.g).for_each(|(di, gi)| *di = -gi);
            gd = -dot(&c.g, &c.g);
            restarted = true;
        }
        let g2 = norm(&c.g, GradNorm::L2);
        let mut alpha0 = if t == 0 || restarted || alpha_prev == 0.0 {
            if t == 0 { 1.0 / g2 } else { alpha_prev.max(1e-300) }
        } else {
            alpha_prev * gd_prev / gd
        };
        if !(alpha0 > 0.0) || !alpha0.is_finite() {
            alpha0 = 1.0 / g2;
        }
        let mut ls = strong_wolfe(&mut f, x, c.f, gd, &d, alpha0, opts, &mut c.trial, &mut c.evals);
        if ls.is_none() && !restarted {
            d.iter_mut().zip(&c.g).for_each(|(di, gi)| *di = -gi);
            gd = -dot(&c.g, &c.g);
            ls = strong_wolfe(&mut f, x, c.f, gd, &d, 1.0 / g2, opts, &mut c.trial, &mut c.evals);
        }
        let Some((alpha, f_new)) = ls else {
            return c.report(t, StopReason::LineSearchFailed);
        };
        alpha_prev = alpha;
        gd_prev = gd;
        // β from g (c.g) and g⁺ (c.trial.g), before accepting.
        let (mut num, mut gg, mut dy, mut gpg, mut gp2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for i in 0..n {
            let (gi, gpi) = (c.g[i], c.trial.g[i]);
            num += gpi * (gpi - gi);
            gg += gi * gi;
            dy += d[i] * (gpi - gi);
            gpg += gpi * gi;
            gp2 += gpi * gpi;
        }
        let mut beta = match opts.beta {
            BetaRule::PolakRibierePlus => num / gg,
            BetaRule::HestenesStiefelPlus => num / dy,
        };
        if !beta.is_finite() || beta < 0.0 || gpg.abs() >= 0.1 * gp2 {
            beta = 0.0;
        }
        let step_norm = alpha * dot(&d, &d).sqrt();
        let stop = c.accept(x, f_new, step_norm, opts);
        for i in 0..n {
            d[i] = -c.g[i] + beta * d[i];
        }
        if let Some(reason) = stop {
            return c.report(t + 1, reason);
        }
    }
    let gn = norm(&c.g, opts.grad_norm);
    let reason = if gn <= opts.grad_tol || gn <= opts.grad_tol_rel * g0 {
        StopReason::GradientTolerance
    } else {
        StopReason::MaxIterations
    };
    c.report(opts.max_iter, reason)
}

/// L-BFGS (two-loop recursion, memory `opts.lbfgs_memory`) minimising `f` from `x`
/// (overwritten). Same callback contract as [`ncg`]. First step `1/‖g‖`, then unit steps with
/// the `sᵀy/yᵀy` initial Hessian scaling; pairs with `sᵀy ≤ 1e−10‖s‖‖y‖` are skipped.
pub fn lbfgs<F: FnMut(&[f64], &mut [f64]) -> f64>(
    mut f: F,
    x: &mut [f64],
    opts: &OptimOptions,
    cancel: &dyn Fn() -> bool,
) -> OptimReport {
    let n = x.len();
    let m = opts.lbfgs_memory.max(1);
    let mut c = match start(&mut f, x, opts) {
        Ok(c) => c,
        Err(report) => return report,
    };
    let g0 = norm(&c.g, opts.grad_norm);
    let mut s_hist = vec![vec![0.0; n]; m];
    let mut y_hist = vec![vec![0.0; n]; m];
    let mut rho = vec![0.0; m];
    let mut alph = vec![0.0; m];
    let (mut len, mut head) = (0usize, 0usize); // ring buffer: newest at head-1
    let mut d = vec![0.0; n];
    for t in 0..opts.max_iter {
        let gn = norm(&c.g, opts.grad_norm);
        if gn <= opts.grad_tol || gn <= opts.grad_tol_rel * g0 {
            return c.report(t, StopReason::GradientTolerance);
        }
        if cancel() {
            return c.report(t, StopReason::Cancelled);
        }
        // Two-loop recursion: d = −H g.
        d.iter_mut().zip(&c.g).for_each(|(di, gi)| *di = -gi);
        for j in 0..len {
            let idx = (head + m - 1 - j) % m;
            alph[idx] = rho[idx] * dot(&s_hist[idx], &d);
            let a = alph[idx];
            d.iter_mut().zip(&y_hist[idx]).for_each(|(di, yi)| *di -= a * yi);
        }
        if len > 0 {
            let idx = (head + m - 1) % m;
            let gamma = dot(&s_hist[idx], &y_hist[idx]) / dot(&y_hist[idx], &y_hist[idx]);
            d.iter_mut().for_each(|di| *di *= gamma);
        }
        for j in (0..len).rev() {
            let idx = (head + m - 1 - j) % m;
            let b = rho[idx] * dot(&y_hist[idx], &d);
            let a = alph[idx] - b;
            d.iter_mut().zip(&s_hist[idx]).for_each(|(di, si)| *di += a * si);
        }
        let mut gd = dot(&c.g, &d);
        let g2 = norm(&c.g, GradNorm::L2);
        let mut alpha0 = if len == 0 { 1.0 / g2 } else { 1.0 };
        if !(gd < 0.0) {
            d.iter_mut().zip(&c.g).for_each(|(di, gi)| *di = -gi);
            gd = -g2 * g2;
            alpha0 = 1.0 / g2;
            len = 0;
        }
        let mut ls = strong_wolfe(&mut f, x, c.f, gd, &d, alpha0, opts, &mut c.trial, &mut c.evals);
        if ls.is_none() && len > 0 {
            len = 0;
            d.iter_mut().zip(&c.g).for_each(|(di, gi)| *di = -gi);
            gd = -g2 * g2;
            ls = strong_wolfe(&mut f, x, c.f, gd, &d, 1.0 / g2, opts, &mut c.trial, &mut c.evals);
        }
        let Some((alpha, f_new)) = ls else {
            return c.report(t, StopReason::LineSearchFailed);
        };
        // New pair s = x⁺ − x, y = g⁺ − g.
        let (s, y) = (&mut s_hist[head], &mut y_hist[head]);
        for i in 0..n {
            s[i] = c.trial.x[i] - x[i];
            y[i] = c.trial.g[i] - c.g[i];
        }
        let sy = dot(s, y);
        if sy > 1e-10 * dot(s, s).sqrt() * dot(y, y).sqrt() {
            rho[head] = 1.0 / sy;
            head = (head + 1) % m;
            len = (len + 1).min(m);
        }
        let step_norm = alpha * dot(&d, &d).sqrt();
        if let Some(reason) = c.accept(x, f_new, step_norm, opts) {
            return c.report(t + 1, reason);
        }
    }
    c.report(opts.max_iter, StopReason::MaxIterations)
}
