//! JSON reports shared by the command-line tool and the service, so that `cfm match` and
//! `POST /match` print the same object.
//!
//! Matrices are written as `{rows, cols, order: "row-major", direction, data}`; non-finite
//! numbers (e.g. the objective of a closed-form method, NaN) become `null`.

use faer::Mat;
use serde_json::{Map, Value, json};

use crate::pipeline::{MatchOptions, MatchResult};

/// Direction text of `C1` in reports.
pub const C1_DIRECTION: &str =
    "source -> target: maps source coefficients to target coefficients (C1 A = B)";
/// Direction text of `C2` in reports.
pub const C2_DIRECTION: &str =
    "target -> source: maps target coefficients to source coefficients (C2 B = A)";

/// A dense matrix as `{rows, cols, order: "row-major", direction, data}`.
pub fn matrix_json(m: &Mat<f64>, direction: &str) -> Value {
    let data: Vec<f64> = (0..m.nrows())
        .flat_map(|i| (0..m.ncols()).map(move |j| (i, j)))
        .map(|(i, j)| m[(i, j)])
        .collect();
    json!({ "rows": m.nrows(), "cols": m.ncols(), "order": "row-major", "direction": direction, "data": data })
}

/// The object printed by `cfm match` and returned by `POST /match`.
///
/// `source` and `target` label the inputs (a path, an upload's name or a mesh id);
/// `seconds` holds the caller's timings (for instance `read` and `total`) and the pipeline's
/// stages are added to it in order: the caller's entries come first, then
/// `r.seconds`, and a `total` entry of the caller is moved to the end.
pub fn match_json(
    source: &str,
    target: &str,
    n_source: usize,
    n_target: usize,
    opts: &MatchOptions,
    r: &MatchResult,
    mut seconds: Map<String, Value>,
) -> Value {
    let total = seconds.remove("total");
    for (name, s) in &r.seconds {
        seconds.insert((*name).into(), json!(s));
    }
    if let Some(t) = total {
        seconds.insert("total".into(), t);
    }
    json!({
        "source": source,
        "target": target,
        "n_source": n_source,
        "n_target": n_target,
        "method": opts.method,
        "refine": opts.refine,
        "k": opts.k,
        "k_init": opts.k_init,
        "target_to_source": r.target_to_source,
        "source_to_target": r.source_to_target,
        "c1": matrix_json(&r.c1, C1_DIRECTION),
        "c2": matrix_json(&r.c2, C2_DIRECTION),
        "diagnostics": r.diagnostics,
        "seconds": seconds,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matrix_is_row_major() {
        let m = Mat::from_fn(2, 3, |i, j| (10 * i + j) as f64);
        let v = matrix_json(&m, "d");
        assert_eq!(v["rows"], 2);
        assert_eq!(v["cols"], 3);
        assert_eq!(v["data"], json!([0.0, 1.0, 2.0, 10.0, 11.0, 12.0]));
    }
}
