//! Sparse Cholesky factorisation of `K = S − σD` with a reusable solve workspace.
//!
//! faer chooses between the simplicial and supernodal variants by its flop-ratio heuristic.
//! Forcing supernodal was measured and made the 4-column block solves of the Lanczos loop
//! about 1.5× slower on FAUST (6890 vertices) and the TOSCA horse (19248), so the automatic
//! choice stays. The solve workspace is allocated once and reused across blocks.
//!
//! Simplicial factors (the FAUST and TOSCA meshes get one) are solved here rather than by
//! faer: faer's simplicial kernel keeps the right-hand sides column-major, so every nonzero
//! of `L` touches one cache line per right-hand side, and it walks `L` once per 4 columns.
//! [`Cholesky::solve_in_place`] instead copies a group of up to 8 right-hand sides into a
//! row-interleaved buffer (the `b` values of one row are adjacent, the permutation applied
//! on the way) and walks `L` once per group, in gather form for both triangles. The kernel
//! runs with AVX2 + FMA when the CPU has them (`super::simd`); with the baseline SSE2 build
//! it lost to faer's (run-time dispatched) solve on 4-column groups of the TOSCA horse's
//! factor (428k nonzeros), so 4-column groups of large factors used to go to faer.
//! Kernel alone, TOSCA horse factor, best of 40 (loaded machine): 4 columns faer 1.89 ms,
//! SSE2 2.07 ms, AVX2 1.76 ms; 8 columns faer 3.20 ms, SSE2 1.94 ms, AVX2 1.53 ms.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::reborrow::{Reborrow, ReborrowMut};
use faer::sparse::SparseColMat;
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LltRef, SymbolicCholesky, SymbolicCholeskyRaw, SymmetricOrdering,
    factorize_symbolic_cholesky,
};
use faer::{Conj, MatMut, MatRef, Par, Side};

use super::SpectralError;
use super::simd::{self, Kernel, madd};

/// An LLᵀ factorisation (AMD ordering, supernodal) of a symmetric positive definite matrix.
pub(crate) struct Cholesky {
    symbolic: SymbolicCholesky<usize>,
    values: Vec<f64>,
    par: Par,
    /// Copy of a simplicial factor for the interleaved solve (`None` when supernodal).
    gather: Option<GatherFactor>,
}

/// A simplicial factor `L` (AMD-permuted) stored for gather-only triangular solves: the
/// strictly lower part by rows (for `L y = b`) and by columns (for `Lᵀ z = y`), with `u32`
/// indices (12 bytes a nonzero instead of 16), and the inverse diagonal.
struct GatherFactor {
    /// Row `j` of the strict lower part: `row_idx/row_val[row_ptr[j]..row_ptr[j + 1]]`
    /// hold the columns `< j` and their values.
    row_ptr: Vec<usize>,
    row_col: Vec<u32>,
    row_val: Vec<f64>,
    /// Column `j` of the strict lower part: rows `> j` and values.
    col_ptr: Vec<usize>,
    col_row: Vec<u32>,
    col_val: Vec<f64>,
    inv_diag: Vec<f64>,
    /// `fwd[i]`: the original index of permuted row `i` (identity when empty).
    fwd: Vec<usize>,
}

impl GatherFactor {
    /// From faer's simplicial layout (column `j` holds `row_idx/values[col_ptr[j]..]`,
    /// diagonal first). `None` when an index does not fit in `u32`.
    fn new(col_ptr: &[usize], row_idx: &[usize], values: &[f64], fwd: Vec<usize>) -> Option<Self> {
        let n = col_ptr.len() - 1;
        if n >= u32::MAX as usize {
            return None;
        }
        let off = values.len() - n;
        let mut inv_diag = Vec::with_capacity(n);
        let mut cp = Vec::with_capacity(n + 1);
        let mut col_row = Vec::with_capacity(off);
        let mut col_val = Vec::with_capacity(off);
        let mut count = vec![0usize; n + 1];
        cp.push(0);
        for j in 0..n {
            let (s, e) = (col_ptr[j], col_ptr[j + 1]);
            if row_idx[s] != j {
                return None;
            }
            inv_diag.push(1.0 / values[s]);
            for p in s + 1..e {
                col_row.push(row_idx[p] as u32);
                col_val.push(values[p]);
                count[row_idx[p] + 1] += 1;
            }
            cp.push(col_row.len());
        }
        for i in 0..n {
            count[i + 1] += count[i];
        }
        let row_ptr = count.clone();
        let mut next = count;
        let mut row_col = vec![0u32; off];
        let mut row_val = vec![0.0; off];
        for j in 0..n {
            for p in cp[j]..cp[j + 1] {
                let i = col_row[p] as usize;
                row_col[next[i]] = j as u32;
                row_val[next[i]] = col_val[p];
                next[i] += 1;
            }
        }
        Some(Self { row_ptr, row_col, row_val, col_ptr: cp, col_row, col_val, inv_diag, fwd })
    }

    /// Solves `L Lᵀ z = y` in place for `B` row-interleaved right-hand sides (`x[i·B + c]`
    /// is row i of column c, in the permuted order). Both triangular solves are gathers
    /// (each row of the result is a dot product with already solved rows).
    #[inline(always)]
    fn solve<const B: usize, const F: bool>(&self, x: &mut [f64]) {
        let n = self.inv_diag.len();
        for j in 0..n {
            let (s, e) = (self.row_ptr[j], self.row_ptr[j + 1]);
            gather_row::<B, F>(x, j, &self.row_col[s..e], &self.row_val[s..e], self.inv_diag[j]);
        }
        for j in (0..n).rev() {
            let (s, e) = (self.col_ptr[j], self.col_ptr[j + 1]);
            gather_row::<B, F>(x, j, &self.col_row[s..e], &self.col_val[s..e], self.inv_diag[j]);
        }
    }
}

/// [`GatherFactor::solve`] as a dispatchable kernel.
struct SolveKernel<'a, const B: usize> {
    f: &'a GatherFactor,
    x: &'a mut [f64],
}

impl<const B: usize> Kernel for SolveKernel<'_, B> {
    type Output = ();
    #[inline(always)]
    fn run<const F: bool>(self) {
        self.f.solve::<B, F>(self.x)
    }
}

/// `x_j ← (x_j − Σ_p val[p] · x_{idx[p]}) · inv` on rows of `B` interleaved values. Four
/// partial sums keep the additions independent (one accumulator would serialise every
/// nonzero on the add latency).
#[inline(always)]
fn gather_row<const B: usize, const F: bool>(
    x: &mut [f64],
    j: usize,
    idx: &[u32],
    val: &[f64],
    inv: f64,
) {
    let row = |x: &[f64], i: u32| -> [f64; B] {
        let i = i as usize;
        x[i * B..(i + 1) * B].try_into().expect("B values")
    };
    let mut acc = [[0.0f64; B]; 4];
    let mut ic = idx.chunks_exact(4);
    let mut vc = val.chunks_exact(4);
    for (i4, v4) in (&mut ic).zip(&mut vc) {
        for u in 0..4 {
            let xi = row(x, i4[u]);
            for c in 0..B {
                acc[u][c] = madd::<F>(v4[u], xi[c], acc[u][c]);
            }
        }
    }
    for (&i, &v) in ic.remainder().iter().zip(vc.remainder()) {
        let xi = row(x, i);
        for c in 0..B {
            acc[0][c] = madd::<F>(v, xi[c], acc[0][c]);
        }
    }
    let xj: &mut [f64; B] = (&mut x[j * B..(j + 1) * B]).try_into().expect("B values");
    for c in 0..B {
        xj[c] = (xj[c] - ((acc[0][c] + acc[1][c]) + (acc[2][c] + acc[3][c]))) * inv;
    }
}

impl Cholesky {
    /// Factorises `k` (only its lower triangle is read).
    pub fn new(k: &SparseColMat<usize, f64>, par: Par) -> Result<Self, SpectralError> {
        let err = |e: String| SpectralError::Factorization(e);
        let symbolic = factorize_symbolic_cholesky(
            k.symbolic(),
            Side::Lower,
            SymmetricOrdering::Amd,
            CholeskySymbolicParams {
                supernodal_flop_ratio_threshold: SupernodalThreshold::AUTO,
                ..Default::default()
            },
        )
        .map_err(|e| err(crate::util::solver_failure(&e).to_owned()))?;
        let mut values = vec![0.0; symbolic.len_val()];
        let mut mem = MemBuffer::try_new(
            symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default()),
        )
        .map_err(|e| err(crate::util::solver_failure(&e).to_owned()))?;
        symbolic
            .factorize_numeric_llt(
                &mut values,
                k.as_ref(),
                Side::Lower,
                Default::default(),
                par,
                MemStack::new(&mut mem),
                Default::default(),
            )
            .map_err(|e| err(crate::util::solver_failure(&e).to_owned()))?;
        let gather = match symbolic.raw() {
            SymbolicCholeskyRaw::Simplicial(sym) => {
                let fwd = symbolic.perm().map(|p| p.arrays().0.to_vec()).unwrap_or_default();
                GatherFactor::new(sym.col_ptr(), sym.row_idx(), &values, fwd)
            }
            SymbolicCholeskyRaw::Supernodal(_) => None,
        };
        Ok(Self { symbolic, values, par, gather })
    }

    /// Number of stored values of the factor.
    pub fn factor_nnz(&self) -> usize {
        self.values.len()
    }

    /// Solves `K X = B` in place for a block of right-hand sides. Blocks of at most 16
    /// columns are solved sequentially whatever the parallelism: splitting so little work
    /// across threads was measured slower.
    pub fn solve_in_place(&self, mut rhs: MatMut<'_, f64>, mem: &mut Workspace) {
        if let Some(f) = &self.gather {
            let n = f.inv_diag.len();
            let fwd = (!f.fwd.is_empty()).then_some(&f.fwd[..]);
            let mut c0 = 0;
            while c0 < rhs.ncols() {
                let left = rhs.ncols() - c0;
                let g = if left >= 8 {
                    8
                } else if left >= 4 {
                    4
                } else {
                    1
                };
                mem.inter.resize(n * g, 0.0);
                let x = &mut mem.inter[..n * g];
                let mut block = rhs.rb_mut().subcols_mut(c0, g);
                gather(block.rb(), fwd, x);
                match g {
                    8 => simd::dispatch(SolveKernel::<8> { f, x }),
                    4 => simd::dispatch(SolveKernel::<4> { f, x }),
                    _ => simd::dispatch(SolveKernel::<1> { f, x }),
                }
                scatter(x, fwd, block.rb_mut());
                c0 += g;
            }
            return;
        }
        self.solve_in_place_faer(rhs, mem);
    }

    /// faer's own solve (supernodal factors; also the reference in the tests).
    fn solve_in_place_faer(&self, rhs: MatMut<'_, f64>, mem: &mut Workspace) {
        let par = if rhs.ncols() <= 16 { Par::Seq } else { self.par };
        let need = self.symbolic.solve_in_place_scratch::<f64>(rhs.ncols(), par);
        let seq = matches!(par, Par::Seq);
        if mem.cols < rhs.ncols() || mem.seq != seq || mem.buf.is_none() {
            mem.buf = Some(MemBuffer::new(need));
            mem.cols = rhs.ncols();
            mem.seq = seq;
        }
        let buf = mem.buf.as_mut().expect("workspace allocated above");
        LltRef::<'_, usize, f64>::new(&self.symbolic, &self.values).solve_in_place_with_conj(
            Conj::No,
            rhs,
            par,
            MemStack::new(buf),
        );
    }
}

/// Scratch memory for [`Cholesky::solve_in_place`], grown on demand and reused.
#[derive(Default)]
pub(crate) struct Workspace {
    buf: Option<MemBuffer>,
    cols: usize,
    seq: bool,
    /// Row-interleaved right-hand sides of the simplicial solve.
    inter: Vec<f64>,
}

/// `x[i·B + c] = rhs[fwd[i], c]` (B = rhs.ncols(); no permutation when `fwd` is `None`).
fn gather(rhs: MatRef<'_, f64>, fwd: Option<&[usize]>, x: &mut [f64]) {
    let g = rhs.ncols();
    for c in 0..g {
        let col = rhs.col(c).try_as_col_major().expect("contiguous column").as_slice();
        match fwd {
            Some(fwd) => {
                for (row, &f) in x.chunks_exact_mut(g).zip(fwd) {
                    row[c] = col[f];
                }
            }
            None => {
                for (row, &v) in x.chunks_exact_mut(g).zip(col) {
                    row[c] = v;
                }
            }
        }
    }
}

/// The inverse of [`gather`].
fn scatter(x: &[f64], fwd: Option<&[usize]>, mut rhs: MatMut<'_, f64>) {
    let g = rhs.ncols();
    for c in 0..g {
        let col = rhs.rb_mut().col_mut(c).try_as_col_major_mut().expect("contiguous column");
        let col = col.as_slice_mut();
        match fwd {
            Some(fwd) => {
                for (row, &f) in x.chunks_exact(g).zip(fwd) {
                    col[f] = row[c];
                }
            }
            None => {
                for (row, v) in x.chunks_exact(g).zip(col.iter_mut()) {
                    *v = row[c];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;
    use faer::sparse::Triplet;

    /// A grid Laplacian plus a small diagonal, scrambled by a vertex permutation, solved by
    /// the interleaved kernel and by faer for 1..=13 right-hand sides.
    #[test]
    fn interleaved_simplicial_solve_matches_faer() {
        let (w, h) = (23, 17);
        let n = w * h;
        let scramble = |v: usize| (v * 37 + 11) % n;
        let mut trip = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let v = scramble(y * w + x);
                let mut deg = 0.01 * (1 + v % 7) as f64;
                for (dx, dy) in [(1usize, 0usize), (0, 1)] {
                    if x + dx < w && y + dy < h {
                        let u = scramble((y + dy) * w + x + dx);
                        trip.push(Triplet::new(u, v, -1.0));
                        trip.push(Triplet::new(v, u, -1.0));
                        trip.push(Triplet::new(u, u, 1.0));
                        deg += 1.0;
                    }
                }
                trip.push(Triplet::new(v, v, deg));
            }
        }
        let k = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &trip).unwrap();
        let llt = Cholesky::new(&k, Par::Seq).unwrap();
        assert!(llt.gather.is_some());
        for cols in 1..=13 {
            let b = Mat::<f64>::from_fn(n, cols, |r, c| ((r * 7 + c * 13) % 11) as f64 - 5.0);
            let mut x1 = b.clone();
            let mut x2 = b.clone();
            llt.solve_in_place(x1.as_mut(), &mut Workspace::default());
            llt.solve_in_place_faer(x2.as_mut(), &mut Workspace::default());
            let scale = x2.norm_max();
            assert!((&x1 - &x2).norm_max() <= 1e-12 * scale, "{cols} columns");
            // and it really solves K x = b
            let mut kx = Mat::<f64>::zeros(n, cols);
            faer::sparse::linalg::matmul::sparse_dense_matmul(
                kx.as_mut(),
                faer::Accum::Replace,
                k.as_ref(),
                x1.as_ref(),
                1.0,
                Par::Seq,
            );
            assert!((&kx - &b).norm_max() <= 1e-10 * b.norm_max(), "{cols} columns: residual");
        }
    }
}
