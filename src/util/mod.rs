//! Foundations shared by every layer: a seeded random generator, two-thread joins, the
//! default of an optional cancel poll and the progress facade.

pub(crate) mod join;
pub mod progress;
pub mod rng;

/// Column `c` of a matrix with unit row stride (contiguous columns, as `Mat` has), as a slice.
///
/// # Panics
/// If the matrix's row stride is not 1.
pub(crate) fn col_slice(m: faer::MatRef<'_, f64>, c: usize) -> &[f64] {
    m.col(c).try_as_col_major().expect("unit row stride").as_slice()
}

/// `m` itself when its columns are contiguous (unit row stride), else a contiguous copy of it
/// kept in `own`.
pub(crate) fn unit_row_stride<'a>(
    m: faer::MatRef<'a, f64>,
    own: &'a mut Option<faer::Mat<f64>>,
) -> faer::MatRef<'a, f64> {
    if m.row_stride() == 1 {
        return m;
    }
    own.insert(m.to_owned()).as_ref()
}

/// The poll that never cancels: the default of an optional `cancel: Option<&dyn Fn() -> bool>`.
fn never() -> bool {
    false
}

/// `cancel`, or a poll that never says so when there is none.
pub(crate) fn cancel_or_never(cancel: Option<&dyn Fn() -> bool>) -> &dyn Fn() -> bool {
    cancel.unwrap_or(&never)
}

/// A linear-algebra failure (an error of `faer`) in plain words, for error messages that
/// reach users: never the error's debug text.
pub(crate) fn solver_failure(e: &impl std::fmt::Debug) -> &'static str {
    let d = format!("{e:?}");
    if d.contains("NoConvergence") {
        "did not converge"
    } else if d.contains("NonPositivePivot") {
        "the matrix is not positive definite"
    } else if d.contains("OutOfMemory") {
        "out of memory"
    } else if d.contains("IndexOverflow") {
        "the matrix is too large"
    } else if d.contains("OutOfBounds") {
        "an index is out of bounds"
    } else {
        "the factorization failed"
    }
}
