//! Functional-map baselines (docs/MATH.md §4): least squares (FM-LS), the row-decoupled
//! regularised closed form (FM-Reg) and the pyFM-style energy minimised by L-BFGS (FM-pyFM).
//!
//! All maps returned here are `C1`-shaped: k_Y×k_X, mapping X-coefficient columns to Y
//! (`C1 A ≈ B`). The inverse direction is obtained by swapping the arguments.

use super::optim::{self, OptimOptions, OptimReport};
use super::{
    FmapError, check_descriptors, check_finite, check_finite_slice, check_nonneg, check_shape,
};
use faer::linalg::matmul::matmul;
use faer::prelude::*;
use faer::{Accum, Mat, MatMut, MatRef, Par, Side};

/// FM-LS (§4.1): `C1 = B A⁺` (k_Y×k_X) minimising `‖C1 A − B‖_F²`.
///
/// `A` is k_X×q, `B` is k_Y×q. The pseudo-inverse uses a thin SVD of `A` with singular values
/// below `1e−10·s_max` treated as zero, so for `q < k_X` (or rank-deficient `A`) this is the
/// **minimum-norm** solution. The inverse map is `fm_least_squares(B, A)` (k_X×k_Y).
pub fn fm_least_squares(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Result<Mat<f64>, FmapError> {
    let (kx, ky, _q) = check_descriptors(a, b)?;
    let svd = a.thin_svd().map_err(|e| {
        FmapError::Decomposition(format!("SVD of A: {}", crate::util::solver_failure(&e)))
    })?;
    let (u, s, v) = (svd.U(), svd.S().column_vector(), svd.V());
    let r = s.nrows();
    let smax = if r > 0 { s[0] } else { 0.0 };
    let cut = 1e-10 * smax;
    // BV (k_Y×r), columns scaled by 1/s (0 below the cut), then · Uᵀ.
    let mut bv = Mat::<f64>::zeros(ky, r);
    matmul(bv.as_mut(), Accum::Replace, b, v, 1.0, Par::Seq);
    for j in 0..r {
        let inv = if s[j] > cut && s[j] > 0.0 { 1.0 / s[j] } else { 0.0 };
        for i in 0..ky {
            bv[(i, j)] *= inv;
        }
    }
    let mut c = Mat::<f64>::zeros(ky, kx);
    matmul(c.as_mut(), Accum::Replace, bv.as_ref(), u.transpose(), 1.0, Par::Seq);
    Ok(c)
}

/// FM-Reg (§4.2): `argmin_C ‖C A − B‖_F² + μ Σ_ij M_ij C_ij²`, C k_Y×k_X.
///
/// `A` k_X×q, `B` k_Y×q, `mask` k_Y×k_X with `M ≥ 0` (e.g. [`crate::fmap::laplacian_mask`] or
/// [`crate::fmap::funnel_mask`]), `mu ≥ 0`. Row i of C solves
/// `(A Aᵀ + μ diag(M[i,:]) + τ I) c_i = A B[i,:]ᵀ` by Cholesky, with the safety ridge
/// `τ = 1e−12·tr(AAᵀ)/k_X` always added (§4.2). Cost O(k_Y·k_X³).
pub fn fm_regularized(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    mask: MatRef<'_, f64>,
    mu: f64,
) -> Result<Mat<f64>, FmapError> {
    let (kx, ky, _q) = check_descriptors(a, b)?;
    check_shape("mask (k_Y×k_X)", mask, (ky, kx))?;
    check_finite("mask", mask)?;
    check_nonneg("mu", mu)?;
    for j in 0..kx {
        for i in 0..ky {
            if mask[(i, j)] < 0.0 {
                return Err(FmapError::InvalidParameter {
                    what: "mask entry",
                    value: mask[(i, j)],
                });
            }
        }
    }
    let aat: Mat<f64> = a * a.transpose();
    let bat: Mat<f64> = b * a.transpose(); // row i of B Aᵀ = (A B[i,:]ᵀ)ᵀ
    let tr: f64 = (0..kx).map(|i| aat[(i, i)]).sum();
    let tau = (1e-12 * tr / kx as f64).max(f64::MIN_POSITIVE);
    let mut sys = Mat::<f64>::zeros(kx, kx);
    let mut rhs = Mat::<f64>::zeros(kx, 1);
    let mut c = Mat::<f64>::zeros(ky, kx);
    for i in 0..ky {
        sys.copy_from(&aat);
        for j in 0..kx {
            sys[(j, j)] += mu * mask[(i, j)] + tau;
            rhs[(j, 0)] = bat[(i, j)];
        }
        let llt = sys.llt(Side::Lower).map_err(|e| {
            FmapError::Decomposition(format!(
                "Cholesky of row system {i}: {}",
                crate::util::solver_failure(&e)
            ))
        })?;
        llt.solve_in_place(rhs.as_mut());
        for j in 0..kx {
            c[(i, j)] = rhs[(j, 0)];
        }
    }
    Ok(c)
}

/// Inputs of the pyFM-style energy (§4.3). Shapes: `a` k_X×q, `b` k_Y×q, `evals_x` k_X,
/// `evals_y` k_Y; every `descr_ops_x[p]` / `orient_ops_x[p]` is k_X×k_X and every
/// `descr_ops_y[p]` / `orient_ops_y[p]` is k_Y×k_Y (multiplication operators
/// `Φᵀ D diag(f_p) Φ` and orientation operators `Φᵀ D O_p Φ`), the two lists of a pair being of
/// equal length (either may be empty).
#[derive(Debug, Clone, Copy)]
pub struct PyFmProblem<'a> {
    /// Descriptor coefficients on X, k_X×q.
    pub a: MatRef<'a, f64>,
    /// Descriptor coefficients on Y, k_Y×q.
    pub b: MatRef<'a, f64>,
    /// Laplace–Beltrami eigenvalues of X (length k_X).
    pub evals_x: &'a [f64],
    /// Laplace–Beltrami eigenvalues of Y (length k_Y).
    pub evals_y: &'a [f64],
    /// Descriptor multiplication operators on X (each k_X×k_X).
    pub descr_ops_x: &'a [Mat<f64>],
    /// Descriptor multiplication operators on Y (each k_Y×k_Y).
    pub descr_ops_y: &'a [Mat<f64>],
    /// Orientation operators on X (each k_X×k_X).
    pub orient_ops_x: &'a [Mat<f64>],
    /// Orientation operators on Y (each k_Y×k_Y).
    pub orient_ops_y: &'a [Mat<f64>],
}

/// Weights and solver settings of [`fm_pyfm`] (pyFM defaults).
#[derive(Debug, Clone, PartialEq)]
pub struct PyFmOptions {
    /// Descriptor weight `w_d` (0.1).
    pub w_descr: f64,
    /// Laplacian-commutativity weight `w_l` (1e−3).
    pub w_lap: f64,
    /// Descriptor-commutativity weight `w_c` (1).
    pub w_dcomm: f64,
    /// Orientation weight `w_o` (0 = off).
    pub w_orient: f64,
    /// Use `−R^Y_p` (orientation-reversing maps).
    pub orientation_reversing: bool,
    /// Rescale `w_o` by `E_rest(I)/E_orient(I)` at the identity-shaped C (pyFM).
    pub rescale_orient: bool,
    /// `C[0,0]` of the default start (`s·sqrt(area_Y/area_X)`; 1 for unit-area shapes).
    pub c00: f64,
    /// Start (k_Y×k_X); `None` = zeros with `C[0,0] = c00`.
    pub init: Option<Mat<f64>>,
    /// Keep column 0 at its start value (its gradient is zeroed), as pyFM does.
    pub freeze_first_column: bool,
    /// L-BFGS settings ([`OptimOptions::lbfgs_default`]).
    pub optim: OptimOptions,
    /// Laplacian-commutativity mask (default: squared eigenvalue differences over their sum).
    pub lap_mask: LapMask,
    /// pyFM 1.3.1 weighting: the four weights are divided by their sum and each by its
    /// "canonical" scale, the expected value of its term for a random orthogonal C (see
    /// [`canonical_taus`]); `rescale_orient` is then ignored. Default false (legacy weights).
    pub canonical_weights: bool,
}

/// The Laplacian-commutativity mask `M` of the pyFM energy (k_Y×k_X).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LapMask {
    /// `M_ij = (λY_i − λX_j)² / Σ (λY − λX)²` (§4.3).
    SquaredDifference,
    /// The bounded resolvent mask of Ren et al. 2019 (pyFM 1.3.1's default): with both
    /// spectra divided by the largest |λ| of the two and raised to `gamma`,
    /// `M_ij = (re(λY_i) − re(λX_j))² + (im(λY_i) − im(λX_j))²`, `re(l) = l/(l²+1)`,
    /// `im(l) = 1/(l²+1)`.
    Resolvent {
        /// Exponent γ ∈ (0, 1] (pyFM 0.5).
        gamma: f64,
    },
}

/// The resolvent mask of [`LapMask::Resolvent`], k_Y×k_X.
pub fn resolvent_mask(evals_x: &[f64], evals_y: &[f64], gamma: f64) -> Mat<f64> {
    let scale =
        evals_x.iter().chain(evals_y).fold(0.0f64, |m, l| m.max(l.abs())).max(f64::MIN_POSITIVE);
    let ri = |l: f64| {
        let g = (l.abs() / scale).powf(gamma);
        (g / (g * g + 1.0), 1.0 / (g * g + 1.0))
    };
    let rx: Vec<(f64, f64)> = evals_x.iter().map(|&l| ri(l)).collect();
    let ry: Vec<(f64, f64)> = evals_y.iter().map(|&l| ri(l)).collect();
    Mat::from_fn(ry.len(), rx.len(), |i, j| {
        (ry[i].0 - rx[j].0).powi(2) + (ry[i].1 - rx[j].1).powi(2)
    })
}

/// pyFM 1.3.1's canonical scales `(τ_descr, τ_lap, τ_dcomm, τ_orient)` of the four terms,
/// with `m = min(k_X, k_Y)` and `p_eff = (tr G)²/‖G‖²_F` (`G = A[1:]ᵀA[1:]`, averaged over the
/// two shapes; the constant mode ignored): `τ_descr = m‖A[1:]‖²/(k_X p_eff)`,
/// `τ_lap = m ΣM/(k_X k_Y)`, `τ_dcomm = m Σ_p (k_Y‖O^X_p‖² + k_X‖O^Y_p‖² − 2 tr O^X_p tr O^Y_p)
/// /(k_X k_Y p_eff)` and `τ_orient` the same without the trace term. A degenerate scale is 1.
pub fn canonical_taus(p: &PyFmProblem<'_>, lap_mask: MatRef<'_, f64>) -> [f64; 4] {
    let (kx, ky) = (p.a.nrows(), p.b.nrows());
    let m = kx.min(ky) as f64;
    let peff_of = |f: MatRef<'_, f64>| {
        if f.nrows() < 2 {
            return 1.0;
        }
        let r = f.subrows(1, f.nrows() - 1);
        let gram: Mat<f64> = r.transpose() * r;
        let tr: f64 = (0..gram.nrows()).map(|i| gram[(i, i)]).sum();
        let den = super::fro(gram.as_ref()).powi(2);
        if den > 0.0 { tr * tr / den } else { 1.0 }
    };
    let peff = (0.5 * (peff_of(p.a) + peff_of(p.b))).max(1e-12);
    let guard = |v: f64| if v > 0.0 && v.is_finite() { v } else { 1.0 };
    let a1 = if kx > 1 { super::fro(p.a.subrows(1, kx - 1)).powi(2) } else { 0.0 };
    let tau_d = guard(m * a1 / kx as f64 / peff);
    let msum: f64 = (0..lap_mask.ncols())
        .map(|j| (0..lap_mask.nrows()).map(|i| lap_mask[(i, j)]).sum::<f64>())
        .sum();
    let tau_l = guard(m * msum / (kx * ky) as f64);
    let oplist = |lx: &[Mat<f64>], ly: &[Mat<f64>], skew: bool| {
        let (mut total, mut positive) = (0.0, 0.0);
        for (ox, oy) in lx.iter().zip(ly) {
            let pos = ky as f64 * super::fro(ox.as_ref()).powi(2)
                + kx as f64 * super::fro(oy.as_ref()).powi(2);
            positive += pos;
            total += pos;
            if !skew {
                let tx: f64 = (0..kx).map(|i| ox[(i, i)]).sum();
                let ty: f64 = (0..ky).map(|i| oy[(i, i)]).sum();
                total -= 2.0 * tx * ty;
            }
        }
        let total = f64::max(total, 0.0);
        if total <= 1e-12 * positive || positive == 0.0 {
            1.0
        } else {
            total * m / (kx * ky) as f64 / peff
        }
    };
    let tau_c = oplist(p.descr_ops_x, p.descr_ops_y, false);
    let tau_o = oplist(p.orient_ops_x, p.orient_ops_y, true);
    [tau_d, tau_l, tau_c, tau_o]
}

impl Default for PyFmOptions {
    fn default() -> Self {
        Self {
            w_descr: 0.1,
            w_lap: 1e-3,
            w_dcomm: 1.0,
            w_orient: 0.0,
            orientation_reversing: false,
            rescale_orient: true,
            c00: 1.0,
            init: None,
            freeze_first_column: true,
            optim: OptimOptions::lbfgs_default(),
            lap_mask: LapMask::SquaredDifference,
            canonical_weights: false,
        }
    }
}

/// Result of [`fm_pyfm`].
#[derive(Debug, Clone)]
pub struct PyFmResult {
    /// The map C1, k_Y×k_X (X-coefficients → Y).
    pub c: Mat<f64>,
    /// The orientation weight actually used (after rescaling).
    pub w_orient_used: f64,
    /// Optimiser report (iterations, evaluations, objective, stop reason).
    pub report: OptimReport,
}

/// Evaluator of the pyFM energy with preallocated work matrices.
struct PyFmEval<'a> {
    p: PyFmProblem<'a>,
    lap: Mat<f64>, // (λY_i − λX_j)² / Z
    r: Mat<f64>,   // k_Y×q
    t: Mat<f64>,   // k_Y×k_X
}

#[derive(Clone, Copy)]
struct Weights {
    d: f64,
    l: f64,
    c: f64,
    o: f64,
    orient_sign: f64,
}

impl<'a> PyFmEval<'a> {
    fn new(p: PyFmProblem<'a>, mask: LapMask) -> Result<Self, FmapError> {
        let (kx, ky, q) = check_descriptors(p.a, p.b)?;
        super::check_len("evals_x (k_X)", p.evals_x.len(), kx)?;
        super::check_len("evals_y (k_Y)", p.evals_y.len(), ky)?;
        check_finite_slice("evals_x", p.evals_x)?;
        check_finite_slice("evals_y", p.evals_y)?;
        for (lx, ly, wx, wy) in [
            (p.descr_ops_x, p.descr_ops_y, "descr_ops_x[p] (k_X×k_X)", "descr_ops_y[p] (k_Y×k_Y)"),
            (
                p.orient_ops_x,
                p.orient_ops_y,
                "orient_ops_x[p] (k_X×k_X)",
                "orient_ops_y[p] (k_Y×k_Y)",
            ),
        ] {
            if lx.len() != ly.len() {
                return Err(FmapError::ShapeMismatch {
                    what: "operator list lengths (X vs Y)",
                    expected: (lx.len(), 1),
                    got: (ly.len(), 1),
                });
            }
            for (ox, oy) in lx.iter().zip(ly) {
                check_shape(wx, ox.as_ref(), (kx, kx))?;
                check_shape(wy, oy.as_ref(), (ky, ky))?;
                check_finite(wx, ox.as_ref())?;
                check_finite(wy, oy.as_ref())?;
            }
        }
        let lap = match mask {
            LapMask::SquaredDifference => super::funnel::laplacian_mask(p.evals_x, p.evals_y)?,
            LapMask::Resolvent { gamma } => {
                if !(gamma > 0.0 && gamma <= 1.0) {
                    return Err(FmapError::InvalidParameter {
                        what: "resolvent gamma",
                        value: gamma,
                    });
                }
                resolvent_mask(p.evals_x, p.evals_y, gamma)
            }
        };
        Ok(Self { p, lap, r: Mat::zeros(ky, q), t: Mat::zeros(ky, kx) })
    }

    /// Energy at C (k_Y×k_X); gradient written into `g` (same shape).
    fn eval(&mut self, c: MatRef<'_, f64>, mut g: MatMut<'_, f64>, w: Weights) -> f64 {
        let p = self.p;
        let (ky, kx) = (c.nrows(), c.ncols());
        let mut e = 0.0;
        g.fill(0.0);
        if w.d != 0.0 {
            matmul(self.r.as_mut(), Accum::Replace, c, p.a, 1.0, Par::Seq);
            let mut s = 0.0;
            for j in 0..self.r.ncols() {
                for i in 0..ky {
                    let v = self.r[(i, j)] - p.b[(i, j)];
                    self.r[(i, j)] = v;
                    s += v * v;
                }
            }
            e += 0.5 * w.d * s;
            matmul(g.rb_mut(), Accum::Add, self.r.as_ref(), p.a.transpose(), w.d, Par::Seq);
        }
        if w.l != 0.0 {
            for j in 0..kx {
                for i in 0..ky {
                    let m = self.lap[(i, j)];
                    e += 0.5 * w.l * m * c[(i, j)] * c[(i, j)];
                    g[(i, j)] += w.l * m * c[(i, j)];
                }
            }
        }
        let pairs = [
            (w.c, 1.0, p.descr_ops_x, p.descr_ops_y),
            (w.o, w.orient_sign, p.orient_ops_x, p.orient_ops_y),
        ];
        for (wt, sign, lx, ly) in pairs {
            if wt == 0.0 {
                continue;
            }
            for (ox, oy) in lx.iter().zip(ly) {
                // T = C P − s Q C; E += ½w‖T‖²; ∇ += w (T Pᵀ − s Qᵀ T).
                matmul(self.t.as_mut(), Accum::Replace, c, ox.as_ref(), 1.0, Par::Seq);
                matmul(self.t.as_mut(), Accum::Add, oy.as_ref(), c, -sign, Par::Seq);
                e += 0.5 * wt * super::fro(self.t.as_ref()).powi(2);
                matmul(g.rb_mut(), Accum::Add, self.t.as_ref(), ox.transpose(), wt, Par::Seq);
                matmul(
                    g.rb_mut(),
                    Accum::Add,
                    oy.transpose(),
                    self.t.as_ref(),
                    -sign * wt,
                    Par::Seq,
                );
            }
        }
        e
    }
}

/// Resolves the orientation weight (pyFM rescaling) for the given options.
fn pyfm_weights(ev: &mut PyFmEval<'_>, opts: &PyFmOptions) -> Result<Weights, FmapError> {
    for (what, v) in [
        ("w_descr", opts.w_descr),
        ("w_lap", opts.w_lap),
        ("w_dcomm", opts.w_dcomm),
        ("w_orient", opts.w_orient),
    ] {
        check_nonneg(what, v)?;
    }
    let sign = if opts.orientation_reversing { -1.0 } else { 1.0 };
    let mut w = Weights {
        d: opts.w_descr,
        l: opts.w_lap,
        c: opts.w_dcomm,
        o: opts.w_orient,
        orient_sign: sign,
    };
    if opts.canonical_weights {
        let total = w.d + w.l + w.c + w.o;
        if total.is_nan() || total <= 0.0 {
            return Err(FmapError::InvalidParameter { what: "sum of the weights", value: total });
        }
        let [td, tl, tc, to] = canonical_taus(&ev.p, ev.lap.as_ref());
        w.d /= total * td;
        w.l /= total * tl;
        w.c /= total * tc;
        w.o /= total * to;
        return Ok(w);
    }
    if w.o > 0.0 && opts.rescale_orient && !ev.p.orient_ops_x.is_empty() {
        let (ky, kx) = (ev.p.b.nrows(), ev.p.a.nrows());
        let eye = Mat::<f64>::from_fn(ky, kx, |i, j| if i == j { 1.0 } else { 0.0 });
        let mut g = Mat::<f64>::zeros(ky, kx);
        let rest = ev.eval(eye.as_ref(), g.as_mut(), Weights { o: 0.0, ..w });
        let orient = ev.eval(
            eye.as_ref(),
            g.as_mut(),
            Weights { d: 0.0, l: 0.0, c: 0.0, o: 1.0, orient_sign: sign },
        );
        if orient > 0.0 && rest.is_finite() {
            w.o *= rest / orient;
        }
    }
    Ok(w)
}

/// The pyFM energy (§4.3) at `c` (k_Y×k_X), with the weights of `opts` (orientation weight
/// rescaled as in [`fm_pyfm`]); if `grad` is given (k_Y×k_X) it receives the exact gradient
/// (column 0 is **not** zeroed here).
///
/// `E(C) = w_d·½‖CA − B‖² + w_l·½ Σ C_ij²(λY_i − λX_j)²/Z + w_c·½ Σ_p ‖C O^X_p − O^Y_p C‖²
///        + w_o·½ Σ_p ‖C R^X_p ∓ R^Y_p C‖²`.
pub fn pyfm_energy(
    problem: PyFmProblem<'_>,
    opts: &PyFmOptions,
    c: MatRef<'_, f64>,
    grad: Option<MatMut<'_, f64>>,
) -> Result<f64, FmapError> {
    let mut ev = PyFmEval::new(problem, opts.lap_mask)?;
    let (ky, kx) = (problem.b.nrows(), problem.a.nrows());
    check_shape("C (k_Y×k_X)", c, (ky, kx))?;
    check_finite("C", c)?;
    let w = pyfm_weights(&mut ev, opts)?;
    match grad {
        Some(g) => {
            check_shape("grad (k_Y×k_X)", g.rb(), (ky, kx))?;
            Ok(ev.eval(c, g, w))
        }
        None => {
            let mut g = Mat::zeros(ky, kx);
            Ok(ev.eval(c, g.as_mut(), w))
        }
    }
}

/// FM-pyFM (§4.3): minimises [`pyfm_energy`] over C (k_Y×k_X) by L-BFGS ([`optim::lbfgs`]).
///
/// Start: `opts.init` or zeros with `C[0,0] = c00`; with `freeze_first_column` the gradient of
/// column 0 is zeroed so that column never moves. `cancel` is polled once per iteration.
/// The parameter vector is `vec_rowmajor(C)`.
pub fn fm_pyfm(
    problem: PyFmProblem<'_>,
    opts: &PyFmOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<PyFmResult, FmapError> {
    let mut ev = PyFmEval::new(problem, opts.lap_mask)?;
    let (ky, kx) = (problem.b.nrows(), problem.a.nrows());
    let w = pyfm_weights(&mut ev, opts)?;
    if !opts.c00.is_finite() {
        return Err(FmapError::InvalidParameter { what: "c00", value: opts.c00 });
    }
    let mut x = vec![0.0; ky * kx];
    match &opts.init {
        Some(c0) => {
            check_shape("init C (k_Y×k_X)", c0.as_ref(), (ky, kx))?;
            check_finite("init C", c0.as_ref())?;
            for i in 0..ky {
                for j in 0..kx {
                    x[i * kx + j] = c0[(i, j)];
                }
            }
        }
        None => x[0] = opts.c00,
    }
    let freeze = opts.freeze_first_column;
    let report = optim::lbfgs(
        |xv, gv| {
            let c = MatRef::from_row_major_slice(xv, ky, kx);
            let g = MatMut::from_row_major_slice_mut(gv, ky, kx);
            let e = ev.eval(c, g, w);
            if freeze {
                for i in 0..ky {
                    gv[i * kx] = 0.0;
                }
            }
            e
        },
        &mut x,
        &opts.optim,
        cancel,
    );
    let c = Mat::from_fn(ky, kx, |i, j| x[i * kx + j]);
    Ok(PyFmResult { c, w_orient_used: w.o, report })
}
