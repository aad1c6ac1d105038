//! Block thick-restart Lanczos (block Krylov–Schur for a symmetric operator).
//!
//! Works in the "y-space" `y = D^{1/2} φ` where the shift-inverted operator
//! `Â = D^{1/2} (S − σD)^{-1} D^{1/2}` is symmetric in the Euclidean inner product, so all
//! orthogonalisation is plain matrix products. A set of known orthonormal vectors `Z`
//! (the null space: one indicator per connected component) is deflated: every Krylov block is
//! kept orthogonal to it, so the operator is effectively restricted to `Zᵗ`.
//!
//! One restart cycle: expand the basis `V` (n×m, orthonormal) block by block,
//! `Â V = V H + Q_res R_res E_lastᵀ`, take the Ritz pairs of `T = sym(H)`, test the residual
//! norm `‖R_res · Y[last block, i]‖` of each wanted pair, then keep the `p` best Ritz vectors
//! plus `Q_res` (thick restart, Wu & Simon 2000 / Stewart 2001), which turns `H` into an
//! arrowhead matrix, and expand again.
#![allow(non_snake_case)]

use faer::linalg::matmul::matmul;
use faer::reborrow::{Reborrow, ReborrowMut};
use faer::{Accum, Mat, MatMut, MatRef, Par, Side};

use super::SpectralError;
use crate::util::col_slice;
use crate::util::rng::SplitMix64;

/// Parallelism of the tall-and-thin products of the expansion loop. They stream the basis
/// from memory, and faer's rayon split of them was measured 1.5–2× slower than sequential on
/// the 2-core machines this was developed on, so they stay sequential whatever `par` says;
/// `par` is used for the compute-bound restart products and the dense eigensolver.
const THIN: Par = Par::Seq;

/// What the Lanczos iteration returns.
pub(crate) struct LanczosOutput {
    /// `Â x_i` for the Ritz vectors `x_i` of the nev largest Ritz values (descending), n×nev,
    /// in y-space: orthogonal to rounding, column norms θ_i (not normalised).
    pub vectors: Mat<f64>,
    /// Restart cycles used.
    pub restarts: usize,
    /// Operator applications (columns solved).
    pub n_apply: usize,
}

/// Parameters of one Lanczos run.
pub(crate) struct LanczosParams {
    pub nev: usize,
    pub block: usize,
    pub m: usize,
    pub tol: f64,
    pub max_restarts: usize,
    pub seed: u64,
    pub par: Par,
}

/// Runs block thick-restart Lanczos for the `nev` largest eigenvalues of the symmetric
/// operator `apply` (acting on n×b blocks in place) restricted to the complement of `Z`.
pub(crate) fn block_lanczos(
    n: usize,
    Z: MatRef<'_, f64>,
    mut apply: impl FnMut(MatMut<'_, f64>),
    prm: &LanczosParams,
    cancel: &dyn Fn() -> bool,
) -> Result<LanczosOutput, SpectralError> {
    let b = prm.block;
    let m = prm.m;
    let nev = prm.nev;
    debug_assert!(m.is_multiple_of(b) && m > nev && nev > 0);
    // Each restart keeps `p` Ritz vectors: the wanted ones plus 40% of the rest (60% of the
    // spare room is refilled per cycle). Measured against 50% on FAUST and the TOSCA horse:
    // same or fewer operator applications.
    let t_new = ((m - nev) * 3 / 5 / b).max(1);
    let p = m - t_new * b;
    let mut rng = SplitMix64::new(prm.seed);

    let mut V = Mat::<f64>::zeros(n, m);
    // Single-precision shadow of V, used only to apply the full re-orthogonalisation's
    // correction, whose coefficients are rounding-level (see below).
    let mut V32 = Mat::<f32>::zeros(n, m);
    let mut tmp32 = Mat::<f32>::zeros(n, b);
    let mut ht32 = Mat::<f32>::zeros(b, m);
    let mut H = Mat::<f64>::zeros(m, m);
    let mut Qres = Mat::<f64>::zeros(n, b);
    let mut Rres = Mat::<f64>::zeros(b, b);
    let mut W = Mat::<f64>::zeros(n, b);
    let mut htbuf = Mat::<f64>::zeros(b, m);
    let mut zbuf = Mat::<f64>::zeros(Z.ncols(), b);

    // Start block: random, orthogonal to Z.
    fill_random(W.as_mut(), &mut rng);
    let mut r0 = Mat::<f64>::zeros(b, b);
    orth_against(W.as_mut(), Z, zbuf.as_mut(), THIN);
    orth_against(W.as_mut(), Z, zbuf.as_mut(), THIN);
    let ref0 = col_norms(&W);
    orthonormalize_block(
        &mut W,
        r0.as_mut(),
        &ref0,
        Z,
        V.as_ref().subcols(0, 0),
        &mut rng,
        prm.par,
    );
    V.as_mut().subcols_mut(0, b).copy_from(&W);
    set_shadow(&mut V32, &V, 0, b);

    let trace = std::env::var_os("CFM_LANCZOS_TRACE").is_some();

    let mut start = 0usize;
    let mut n_apply = 0usize;
    let mut restarts = 0usize;
    loop {
        // Expand from column `start` to m.
        let mut j = start;
        while j < m {
            if cancel() {
                return Err(SpectralError::Cancelled);
            }
            W.as_mut().copy_from(V.as_ref().subcols(j, b));
            apply(W.as_mut());
            n_apply += b;
            let ref_norm = col_norms(&W);
            let cur = j + b;
            let Vc = V.as_ref().subcols(0, cur);
            // Pass 1, local: in exact arithmetic Â V_j only couples to the previous block and
            // itself, except for the first block after a restart, which couples to every kept
            // Ritz vector (arrowhead). These are the recurrence coefficients.
            let lo = if j == start { 0 } else { j - b };
            {
                let Vl = V.as_ref().subcols(lo, cur - lo);
                let mut ht = htbuf.as_mut().subcols_mut(0, cur - lo);
                gram_t(ht.rb_mut(), W.as_ref(), Vl, THIN);
                matmul(W.as_mut(), Accum::Add, Vl, ht.rb().transpose(), -1.0, THIN);
                let mut Hcol = H.as_mut().submatrix_mut(lo, j, cur - lo, b);
                Hcol.copy_from(ht.rb().transpose());
            }
            // Full re-orthogonalisation against Z and all of V, repeated once when it removed a
            // large part of the block (DGKS criterion). Semi-orthogonality with skipped passes
            // was tried and lost accuracy on real meshes; it is not worth the risk.
            for pass in 0..2 {
                let before = frob(&W);
                orth_against(W.as_mut(), Z, zbuf.as_mut(), THIN);
                let mut ht = htbuf.as_mut().subcols_mut(0, cur);
                gram_t(ht.rb_mut(), W.as_ref(), Vc, THIN);
                // The correction W −= V·hᵀ: when every coefficient is below 1e-6·‖W‖ (the usual
                // case: only rounding-level components are left after the local pass), it is
                // applied with the f32 shadow of V, which streams half the bytes; its error,
                // ≈ 1e-7·‖h‖ ≤ 1e-13·‖W‖, is far below what the next full pass removes anyway.
                let hmax = (0..cur)
                    .flat_map(|r| (0..b).map(move |c| (r, c)))
                    .fold(0.0f64, |acc, (r, c)| acc.max(ht[(c, r)].abs()));
                if hmax <= 1e-6 * before {
                    for r in 0..cur {
                        for c in 0..b {
                            ht32[(c, r)] = ht[(c, r)] as f32;
                        }
                    }
                    matmul(
                        tmp32.as_mut(),
                        Accum::Replace,
                        V32.as_ref().subcols(0, cur),
                        ht32.as_ref().subcols(0, cur).transpose(),
                        1.0f32,
                        THIN,
                    );
                    for c in 0..b {
                        let w = W.col_as_slice_mut(c);
                        for (wi, ti) in w.iter_mut().zip(tmp32.col_as_slice(c)) {
                            *wi -= *ti as f64;
                        }
                    }
                } else {
                    matmul(W.as_mut(), Accum::Add, Vc, ht.rb().transpose(), -1.0, THIN);
                }
                let mut Hcol = H.as_mut().submatrix_mut(0, j, cur, b);
                for c in 0..b {
                    for r in 0..cur {
                        Hcol[(r, c)] += ht[(c, r)];
                    }
                }
                if pass == 0 && frob(&W) > 0.7 * before {
                    break;
                }
            }
            let mut R = Mat::<f64>::zeros(b, b);
            orthonormalize_block(&mut W, R.as_mut(), &ref_norm, Z, Vc, &mut rng, THIN);
            if cur < m {
                V.as_mut().subcols_mut(cur, b).copy_from(&W);
                set_shadow(&mut V32, &V, cur, b);
                H.as_mut().submatrix_mut(cur, j, b, b).copy_from(&R);
            } else {
                Qres.copy_from(&W);
                Rres.copy_from(&R);
            }
            j += b;
        }

        // Ritz pairs of the projected matrix.
        let T = Mat::<f64>::from_fn(m, m, |r, c| 0.5 * (H[(r, c)] + H[(c, r)]));
        let evd = T
            .self_adjoint_eigen(Side::Lower)
            .map_err(|e| SpectralError::Dense(crate::util::solver_failure(&e).to_owned()))?;
        let s = evd.S().column_vector();
        let U = evd.U();
        // descending order
        let theta: Vec<f64> = (0..m).rev().map(|i| s[i]).collect();
        let Y = Mat::<f64>::from_fn(m, m, |r, c| U[(r, m - 1 - c)]);
        // residual norms ‖R_res · Y[m-b..m, i]‖
        let mut RY = Mat::<f64>::zeros(b, m);
        matmul(
            RY.as_mut(),
            Accum::Replace,
            Rres.as_ref(),
            Y.as_ref().subrows(m - b, b),
            1.0,
            prm.par,
        );
        let res: Vec<f64> =
            (0..m).map(|i| (0..b).map(|r| RY[(r, i)] * RY[(r, i)]).sum::<f64>().sqrt()).collect();
        let rel: Vec<f64> =
            (0..nev).map(|i| res[i] / theta[i].abs().max(f64::MIN_POSITIVE)).collect();
        let max_rel = rel.iter().cloned().fold(0.0, f64::max);
        let converged = rel.iter().all(|&r| r <= prm.tol);
        if trace {
            let nconv = rel.iter().take_while(|&&r| r <= prm.tol).count();
            eprintln!(
                "lanczos restart {restarts}: n_apply {n_apply}, leading converged {nconv}/{nev}, max rel {max_rel:.2e}"
            );
        }
        if converged || restarts >= prm.max_restarts {
            if !converged {
                let got = rel.iter().filter(|&&r| r <= prm.tol).count();
                return Err(SpectralError::NotConverged {
                    wanted: nev,
                    got,
                    restarts,
                    worst: max_rel,
                });
            }
            // Return Â x_i rather than the Ritz vectors x_i = V y_i: by the Krylov relation
            // Â V = V H + Q_res R_res E_lastᵀ it is V (H y_i) + Q_res (R_res y_i[last block]),
            // one step of inverse iteration without a solve. It cancels the high-frequency
            // part of the Lanczos residual, which the θ-space test under-weights and which
            // dominates the residual in S for the upper half of the wanted pairs (measured on
            // FAUST at k = 100: worst residual of the Ritz vectors 1.9e-9, of these images
            // 5.7e-11). It cannot remove the rounding noise of the basis itself, which limits
            // the lowest pairs; see `eigenbasis`.
            let Yw = Y.as_ref().subcols(0, nev);
            let mut HY = Mat::<f64>::zeros(m, nev);
            matmul(HY.as_mut(), Accum::Replace, H.as_ref(), Yw, 1.0, prm.par);
            let mut X = Mat::<f64>::zeros(n, nev);
            matmul(X.as_mut(), Accum::Replace, V.as_ref(), HY.as_ref(), 1.0, prm.par);
            matmul(
                X.as_mut(),
                Accum::Add,
                Qres.as_ref(),
                RY.as_ref().subcols(0, nev),
                1.0,
                prm.par,
            );
            return Ok(LanczosOutput { vectors: X, restarts, n_apply });
        }

        // Thick restart: keep p Ritz vectors and the residual block.
        // V[:, ..p] ← V · Y[:, ..p], in place by row panels (each panel only reads its rows).
        let panel = 512.min(n);
        let mut tmp = Mat::<f64>::zeros(panel, p);
        let Yp = Y.as_ref().subcols(0, p);
        let mut r0 = 0;
        while r0 < n {
            let rows = panel.min(n - r0);
            let mut t = tmp.as_mut().subrows_mut(0, rows);
            matmul(t.rb_mut(), Accum::Replace, V.as_ref().subrows(r0, rows), Yp, 1.0, prm.par);
            V.as_mut().submatrix_mut(r0, 0, rows, p).copy_from(t.rb());
            r0 += rows;
        }
        V.as_mut().subcols_mut(p, b).copy_from(&Qres);
        set_shadow(&mut V32, &V, 0, p + b);
        H.fill(0.0);
        for i in 0..p {
            H[(i, i)] = theta[i];
            for r in 0..b {
                H[(p + r, i)] = RY[(r, i)];
            }
        }
        start = p;
        restarts += 1;
    }
}

/// `hᵀ = Wᵀ V` (b×c), i.e. the transpose of the Gram block `Vᵀ W`. For b = 4 (the horse,
/// FAUST at k = 100) by [`GramKernel`], which streams `V` once with three columns at a time;
/// faer's kernel for this shape fills only half of its 8-row AVX-512 tile (measured on the
/// horse, 19248 × 200 against 4 columns, best of 40: faer 1.36 ms, this kernel 1.17 ms).
/// Otherwise by faer, in this orientation because its kernel for a short-and-wide result
/// streams the tall `V` about 2.5× faster than the `Vᵀ W` orientation (measured: n = 6890,
/// 300 columns, b = 8; for b = 8 the hand kernel was slower than faer, 2.9 vs 1.33 ms).
fn gram_t(mut ht: MatMut<'_, f64>, W: MatRef<'_, f64>, V: MatRef<'_, f64>, par: Par) {
    if W.ncols() == 4 {
        let cur = V.ncols();
        let mut out = vec![0.0; cur * 4];
        pulp::Arch::new().dispatch(GramKernel::<4, 3> { out: &mut out, W, V });
        for c in 0..cur {
            for r in 0..4 {
                ht[(r, c)] = out[c * 4 + r];
            }
        }
        return;
    }
    matmul(ht, Accum::Replace, W.transpose(), V, 1.0, par);
}

/// `out[c·B + r] = W[:, r] · V[:, c]` for an n×B block `W` (which stays in L2), taking `NC`
/// columns of `V` at a time with B·NC vector accumulators (12 of the 16 AVX2 registers for
/// B = 4, NC = 3).
struct GramKernel<'a, const B: usize, const NC: usize> {
    out: &'a mut [f64],
    W: MatRef<'a, f64>,
    V: MatRef<'a, f64>,
}

impl<const B: usize, const NC: usize> pulp::WithSimd for GramKernel<'_, B, NC> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) {
        let n = self.W.nrows();
        let cur = self.V.ncols();
        let out = self.out;
        let w: [&[f64]; B] = std::array::from_fn(|k| col_slice(self.W, k));
        let wh: [&[S::f64s]; B] = std::array::from_fn(|k| S::as_simd_f64s(w[k]).0);
        let nh = wh[0].len();
        let th = nh * S::F64_LANES;
        let mut c = 0;
        while c < cur {
            let cols = NC.min(cur - c);
            // A partial group repeats its last column; the extra sums are discarded.
            let v: [&[f64]; NC] = std::array::from_fn(|t| col_slice(self.V, c + t.min(cols - 1)));
            let vh: [&[S::f64s]; NC] = std::array::from_fn(|t| S::as_simd_f64s(v[t]).0);
            let mut acc = [[simd.splat_f64s(0.0); B]; NC];
            for i in 0..nh {
                for t in 0..NC {
                    let x = vh[t][i];
                    for k in 0..B {
                        acc[t][k] = simd.mul_add_e_f64s(wh[k][i], x, acc[t][k]);
                    }
                }
            }
            for t in 0..cols {
                for k in 0..B {
                    let mut sum = simd.reduce_sum_f64s(acc[t][k]);
                    for r in th..n {
                        sum += w[k][r] * v[t][r];
                    }
                    out[(c + t) * B + k] = sum;
                }
            }
            c += cols;
        }
    }
}

/// Copies columns `start..start+len` of `V` into the f32 shadow.
fn set_shadow(V32: &mut Mat<f32>, V: &Mat<f64>, start: usize, len: usize) {
    for c in start..start + len {
        let src = V.col_as_slice(c);
        for (d, s) in V32.col_as_slice_mut(c).iter_mut().zip(src) {
            *d = *s as f32;
        }
    }
}

/// `W ← W − Q (Qᵀ W)` using `buf` (Q.ncols × W.ncols) as scratch.
fn orth_against(mut W: MatMut<'_, f64>, Q: MatRef<'_, f64>, mut buf: MatMut<'_, f64>, par: Par) {
    if Q.ncols() == 0 {
        return;
    }
    matmul(buf.rb_mut(), Accum::Replace, Q.transpose(), W.rb(), 1.0, par);
    matmul(W.rb_mut(), Accum::Add, Q, buf.rb(), -1.0, par);
}

fn fill_random(mut W: MatMut<'_, f64>, rng: &mut SplitMix64) {
    for c in 0..W.ncols() {
        for r in 0..W.nrows() {
            W[(r, c)] = rng.next_signed();
        }
    }
}

/// Orthonormalises the columns of `W` (already orthogonal to `Z` and `V`) by modified
/// Gram–Schmidt, twice, so that `W_in = W_out · R`. A column whose norm falls below
/// `1e-12 · ref_norm[c]` (it is numerically dependent on `Z`, `V` and the columns before it:
/// an invariant subspace was found) is replaced by a random direction orthogonal to all of
/// them, with a zero diagonal entry in `R`; this keeps the Krylov relation exact up to the
/// dropped tiny remainder.
fn orthonormalize_block(
    W: &mut Mat<f64>,
    mut R: MatMut<'_, f64>,
    ref_norm: &[f64],
    Z: MatRef<'_, f64>,
    V: MatRef<'_, f64>,
    rng: &mut SplitMix64,
    par: Par,
) {
    let b = W.ncols();
    let n = W.nrows();
    R.fill(0.0);
    let mut tmp = vec![0.0; n];
    for c in 0..b {
        tmp.copy_from_slice(W.col_as_slice(c));
        for _pass in 0..2 {
            for d in 0..c {
                let wd = W.col_as_slice(d);
                let dot = dot(wd, &tmp);
                R[(d, c)] += dot;
                axpy(-dot, wd, &mut tmp);
            }
        }
        let norm = dot(&tmp, &tmp).sqrt();
        if norm > 1e-12 * ref_norm[c] && norm > 0.0 {
            R[(c, c)] = norm;
            let inv = 1.0 / norm;
            tmp.iter_mut().for_each(|x| *x *= inv);
        } else {
            // Replace with a fresh random direction orthogonal to everything so far.
            for _attempt in 0..4 {
                tmp.iter_mut().for_each(|x| *x = rng.next_signed());
                for _pass in 0..2 {
                    let mut w = MatMut::from_column_major_slice_mut(&mut tmp, n, 1);
                    let mut zb = Mat::<f64>::zeros(Z.ncols(), 1);
                    orth_against(w.rb_mut(), Z, zb.as_mut(), par);
                    let mut vb = Mat::<f64>::zeros(V.ncols(), 1);
                    orth_against(w.rb_mut(), V, vb.as_mut(), par);
                    for d in 0..c {
                        let wd = W.col_as_slice(d);
                        let dd = dot(wd, &tmp);
                        axpy(-dd, wd, &mut tmp);
                    }
                }
                let nn = dot(&tmp, &tmp).sqrt();
                if nn > 1e-8 {
                    tmp.iter_mut().for_each(|x| *x /= nn);
                    break;
                }
            }
            R[(c, c)] = 0.0;
        }
        W.col_as_slice_mut(c).copy_from_slice(&tmp);
    }
}

pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut s = [0.0; 4];
    let mut ca = a.chunks_exact(4);
    let mut cb = b.chunks_exact(4);
    for (x, y) in (&mut ca).zip(&mut cb) {
        for i in 0..4 {
            s[i] += x[i] * y[i];
        }
    }
    let tail: f64 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    (s[0] + s[1]) + (s[2] + s[3]) + tail
}

fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += alpha * xi;
    }
}

/// Euclidean norms of the columns of `W`.
fn col_norms(W: &Mat<f64>) -> Vec<f64> {
    (0..W.ncols()).map(|c| dot(W.col_as_slice(c), W.col_as_slice(c)).sqrt()).collect()
}

fn frob(W: &Mat<f64>) -> f64 {
    (0..W.ncols()).map(|c| dot(W.col_as_slice(c), W.col_as_slice(c))).sum::<f64>().sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The hand Gram kernel against faer, for row counts and column counts that leave
    /// remainders (vector tail, partial column group).
    #[test]
    fn gram_kernel_matches_faer() {
        for (n, cur) in [(1usize, 1usize), (7, 2), (37, 5), (1030, 13), (64, 3)] {
            let W = Mat::<f64>::from_fn(n, 4, |r, c| ((r * 7 + c * 13) % 11) as f64 - 5.0);
            let V = Mat::<f64>::from_fn(n, cur, |r, c| ((r * 5 + c * 3) % 17) as f64 * 0.25 - 2.0);
            let mut h1 = Mat::<f64>::zeros(4, cur);
            gram_t(h1.as_mut(), W.as_ref(), V.as_ref(), Par::Seq);
            let mut h2 = Mat::<f64>::zeros(4, cur);
            matmul(h2.as_mut(), Accum::Replace, W.transpose(), V.as_ref(), 1.0, Par::Seq);
            let scale = 1.0 + h2.norm_max();
            assert!((&h1 - &h2).norm_max() <= 1e-13 * scale, "n = {n}, cur = {cur}");
        }
    }
}
