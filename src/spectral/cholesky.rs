//! Sparse Cholesky factorisation of `K = S − σD` with a reusable solve workspace.
//!
//! faer chooses between the simplicial and supernodal variants by its flop-ratio heuristic.
//! Forcing supernodal was measured and made the 4-column block solves of the Lanczos loop
//! about 1.5× slower on FAUST (6890 vertices) and the TOSCA horse (19248), so the automatic
//! choice stays. The solve workspace is allocated once and reused across blocks.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::SparseColMat;
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LltRef, SymbolicCholesky, SymmetricOrdering,
    factorize_symbolic_cholesky,
};
use faer::{Conj, MatMut, Par, Side};

use super::SpectralError;

/// An LLᵀ factorisation (AMD ordering, supernodal) of a symmetric positive definite matrix.
pub(crate) struct Cholesky {
    symbolic: SymbolicCholesky<usize>,
    values: Vec<f64>,
    par: Par,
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
        .map_err(|e| err(format!("{e:?}")))?;
        let mut values = vec![0.0; symbolic.len_val()];
        let mut mem = MemBuffer::try_new(
            symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default()),
        )
        .map_err(|e| err(format!("{e:?}")))?;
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
            .map_err(|e| err(format!("{e:?}")))?;
        Ok(Self { symbolic, values, par })
    }

    /// Number of stored values of the factor.
    pub fn factor_nnz(&self) -> usize {
        self.values.len()
    }

    /// Solves `K X = B` in place for a block of right-hand sides. Blocks of at most 16
    /// columns are solved sequentially whatever the parallelism: splitting so little work
    /// across threads was measured slower.
    pub fn solve_in_place(&self, rhs: MatMut<'_, f64>, mem: &mut Workspace) {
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
}
