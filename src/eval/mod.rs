//! Evaluation of point maps (docs/MATH.md §8): geodesic error against a ground truth (Princeton
//! protocol, Kim et al. 2011), cumulative curves, AUC, coverage, symmetry-aware scoring and
//! cycle consistency of the two CFM point maps (on X, and the round-trip share on Y); a parser
//! for the ground-truth files of the development data; and an edge-graph Dijkstra as a fallback
//! distance.
//!
//! Directions: a point map `π_YX` has one X vertex per Y vertex and is evaluated on X:
//! `e(y) = d_X(π_YX(y), π*_YX(y)) / scale`, with `scale = sqrt(area_X)` (Princeton) or
//! `diam_X` (the paper's variant). Ground-truth files go **from B to A**: with A = X (source)
//! and B = Y (target) a row `(b, a)` says Y vertex `b` matches X vertex `a`.
//!
//! Distances come from the caller as `dist_from(a) -> Vec<f64>`: all n_X distances from X
//! vertex `a` (heat method, precomputed rows, or [`crate::geodesic::dijkstra_edge_graph`]).
//! Functions call it once per distinct source vertex they need.

pub mod orientation;

use serde::Serialize;

use crate::geodesic::{GeodesicError, HeatGeodesics, HeatOptions};
use crate::mesh::TriMesh;

/// Errors of ground-truth parsing and evaluation. Line numbers are 1-based.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvalError {
    /// The ground-truth text holds no rows.
    #[error("ground truth is empty")]
    EmptyTruth,
    /// A token is not a non-negative integer.
    #[error("line {line}: bad token {token:?}")]
    BadToken {
        /// Line (1-based).
        line: usize,
        /// The offending token.
        token: String,
    },
    /// A line has the wrong number of tokens for the format (dense: 1, pairs: 2).
    #[error("line {line}: {count} tokens, expected {expected}")]
    TokenCount {
        /// Line (1-based).
        line: usize,
        /// Tokens found.
        count: usize,
        /// Tokens expected (the format is set by the first line).
        expected: usize,
    },
    /// An index is not below the vertex count of its shape.
    #[error("line {line}: index {index} out of range for shape {shape} ({limit} vertices)")]
    IndexOutOfRange {
        /// Line (1-based).
        line: usize,
        /// The index.
        index: usize,
        /// "A" (source, X) or "B" (target, Y).
        shape: &'static str,
        /// Vertex count of that shape.
        limit: usize,
    },
    /// A dense file does not have exactly one line per B vertex.
    #[error("dense ground truth has {lines} lines, expected {expected} (one per B vertex)")]
    DenseLength {
        /// Lines found.
        lines: usize,
        /// |V_B|.
        expected: usize,
    },
    /// A ground-truth row refers to a query vertex the point map does not have.
    #[error("ground truth row {row}: query vertex {vertex} but the map has {len} entries")]
    QueryOutOfRange {
        /// Row of the ground truth (0-based).
        row: usize,
        /// The query vertex.
        vertex: usize,
        /// Length of the point map.
        len: usize,
    },
    /// A distance row is shorter than a vertex index requires.
    #[error("distance row from vertex {source_vertex} has {len} entries, vertex {vertex} needed")]
    DistanceRowTooShort {
        /// Source vertex of the row.
        source_vertex: usize,
        /// Its length.
        len: usize,
        /// The vertex looked up.
        vertex: usize,
    },
    /// The two point maps of a cycle do not compose (an index is out of range).
    #[error("maps do not compose: {detail}")]
    Compose {
        /// Which index failed.
        detail: String,
    },
    /// The geodesic distances could not be computed.
    #[error("geodesic distances: {0}")]
    Geodesic(#[from] GeodesicError),
    /// The caller's cancel flag was set.
    #[error("cancelled")]
    Cancelled,
}

/// Parses a ground-truth file of the development data (the `gt_format` of its `pairs.tsv`).
///
/// * `dense`: exactly `n_b` lines, one integer each; line i holds the A vertex of B vertex i.
/// * `pairs`: lines `b a`, B vertex `b` matches A vertex `a`; blank lines are skipped.
///
/// The format is taken from the first non-blank line (1 token: dense, 2: pairs). Indices are
/// 0-based; whitespace may be spaces or tabs, trailing blank lines are allowed.
/// Returns rows `(b, a)` (B = target Y, A = source X), in file order.
pub fn parse_truth(text: &str, n_b: usize, n_a: usize) -> Result<Vec<(usize, usize)>, EvalError> {
    let mut lines: Vec<(usize, Vec<&str>)> = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.split_whitespace().collect::<Vec<_>>()))
        .collect();
    while lines.last().is_some_and(|(_, t)| t.is_empty()) {
        lines.pop();
    }
    let Some(first) = lines.iter().find(|(_, t)| !t.is_empty()) else {
        return Err(EvalError::EmptyTruth);
    };
    let expected = match first.1.len() {
        1 => 1,
        2 => 2,
        count => return Err(EvalError::TokenCount { line: first.0, count, expected: 2 }),
    };
    let num = |line: usize, tok: &str| -> Result<usize, EvalError> {
        tok.parse::<usize>().map_err(|_| EvalError::BadToken { line, token: tok.to_string() })
    };
    let check = |line: usize, index: usize, shape: &'static str, limit: usize| {
        if index < limit {
            Ok(index)
        } else {
            Err(EvalError::IndexOutOfRange { line, index, shape, limit })
        }
    };
    let mut out = Vec::with_capacity(lines.len());
    if expected == 1 {
        for (b, (line, toks)) in lines.iter().enumerate() {
            if toks.len() != 1 {
                return Err(EvalError::TokenCount { line: *line, count: toks.len(), expected: 1 });
            }
            let a = check(*line, num(*line, toks[0])?, "A", n_a)?;
            if b >= n_b {
                return Err(EvalError::DenseLength { lines: lines.len(), expected: n_b });
            }
            out.push((b, a));
        }
        if out.len() != n_b {
            return Err(EvalError::DenseLength { lines: out.len(), expected: n_b });
        }
    } else {
        for (line, toks) in &lines {
            if toks.is_empty() {
                continue;
            }
            if toks.len() != 2 {
                return Err(EvalError::TokenCount { line: *line, count: toks.len(), expected: 2 });
            }
            let b = check(*line, num(*line, toks[0])?, "B", n_b)?;
            let a = check(*line, num(*line, toks[1])?, "A", n_a)?;
            out.push((b, a));
        }
    }
    Ok(out)
}

/// About `rows` of the ground-truth rows `truth`, evenly spaced (every ⌈len/rows⌉-th, the
/// first kept); all of them when `rows` is 0 or at least their number. Each distinct true
/// vertex costs one heat solve, which is what a large mesh pays for.
pub fn thin_rows(truth: Vec<(usize, usize)>, rows: usize) -> Vec<(usize, usize)> {
    if rows == 0 || truth.len() <= rows {
        return truth;
    }
    let every = truth.len().div_ceil(rows);
    truth.into_iter().step_by(every).collect()
}

/// The dense ground truth of a full point map: rows `(y, π(y))` for every y.
pub fn truth_from_map(pi_yx: &[u32]) -> Vec<(usize, usize)> {
    pi_yx.iter().enumerate().map(|(y, &x)| (y, x as usize)).collect()
}

/// Distance from `dist_from(src)` to `v`, checked.
fn lookup(row: &[f64], src: usize, v: usize) -> Result<f64, EvalError> {
    row.get(v).copied().ok_or(EvalError::DistanceRowTooShort {
        source_vertex: src,
        len: row.len(),
        vertex: v,
    })
}

/// Per-row geodesic errors of a point map: for every ground-truth row `(y, a)`,
/// `e = d_X(π_YX(y), a) / scale`.
///
/// * `pi_yx`: n_Y indices into X; `truth`: rows `(y, a)` (Y vertex, true X vertex), e.g. from
///   [`parse_truth`]; `dist_from(a)`: n_X distances on X from vertex `a` (called once per
///   distinct `a`); `scale`: `sqrt(area_X)` for the Princeton protocol.
/// * Returns one error per truth row, in truth order.
pub fn geodesic_errors(
    pi_yx: &[u32],
    truth: &[(usize, usize)],
    dist_from: &dyn Fn(usize) -> Vec<f64>,
    scale: f64,
) -> Result<Vec<f64>, EvalError> {
    for (row, &(y, _)) in truth.iter().enumerate() {
        if y >= pi_yx.len() {
            return Err(EvalError::QueryOutOfRange { row, vertex: y, len: pi_yx.len() });
        }
    }
    let mut order: Vec<usize> = (0..truth.len()).collect();
    order.sort_by_key(|&r| truth[r].1);
    let mut out = vec![0.0; truth.len()];
    let mut i = 0;
    while i < order.len() {
        let a = truth[order[i]].1;
        let row = dist_from(a);
        while i < order.len() && truth[order[i]].1 == a {
            let r = order[i];
            out[r] = lookup(&row, a, pi_yx[truth[r].0] as usize)? / scale;
            i += 1;
        }
    }
    Ok(out)
}

/// Whole-map symmetry-aware scoring (Kim et al. 2011, §8.3): given the errors against the
/// ground truth and against its symmetric image `s_X ∘ π*`, keeps the set with the lower mean
/// (never a per-point minimum). Returns `(flipped, errors)`, `flipped` true when the symmetric
/// ground truth was chosen.
pub fn best_of_symmetric(direct: Vec<f64>, symmetric: Vec<f64>) -> (bool, Vec<f64>) {
    if mean(&symmetric) < mean(&direct) { (true, symmetric) } else { (false, direct) }
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() { 0.0 } else { v.iter().sum::<f64>() / v.len() as f64 }
}

/// Thresholds of the cumulative error curve: `steps` equally spaced values in `[0, t_max]`.
#[derive(Debug, Clone, PartialEq)]
pub struct CurveOptions {
    /// Largest threshold (default 0.25, in units of the normalisation).
    pub t_max: f64,
    /// Number of thresholds, including 0 and `t_max` (default 101; ≥ 2).
    pub steps: usize,
}

impl Default for CurveOptions {
    fn default() -> Self {
        Self { t_max: 0.25, steps: 101 }
    }
}

/// Summary of a set of errors.
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorSummary {
    /// Number of errors.
    pub n: usize,
    /// Mean error (NaN if an error is NaN; 0 when empty).
    pub mean: f64,
    /// Thresholds `r_i = t_max · i / (steps − 1)`.
    pub thresholds: Vec<f64>,
    /// `P(r_i)`: fraction of errors `≤ r_i` (NaN errors never count).
    pub curve: Vec<f64>,
    /// Area under the curve normalised to [0, 1]: the mean of `curve` over the thresholds
    /// (docs/MATH.md §8.1). 1 for a perfect map.
    pub auc: f64,
}

/// Cumulative curve, mean and AUC of `errors` (docs/MATH.md §8.1).
pub fn summarize(errors: &[f64], opts: &CurveOptions) -> ErrorSummary {
    let steps = opts.steps.max(2);
    let mut sorted: Vec<f64> = errors.iter().copied().filter(|e| !e.is_nan()).collect();
    sorted.sort_by(f64::total_cmp);
    let n = errors.len();
    let thresholds: Vec<f64> =
        (0..steps).map(|i| opts.t_max * i as f64 / (steps - 1) as f64).collect();
    let curve: Vec<f64> = thresholds
        .iter()
        .map(|&r| if n == 0 { 0.0 } else { sorted.partition_point(|&e| e <= r) as f64 / n as f64 })
        .collect();
    let auc = curve.iter().sum::<f64>() / steps as f64;
    ErrorSummary { n, mean: mean(errors), thresholds, curve, auc }
}

/// Geodesic errors of several point maps at once (docs/MATH.md §8.1): for every map and every
/// ground-truth row `(y, x)`, `d_X(map[y], x) / √area_X`, with heat-method distances from the
/// ground-truth vertices, computed `chunk` sources at a time (memory `n_X × chunk`); `cancel`
/// is polled between chunks. Returns one error vector per map, in truth order.
pub fn heat_geodesic_errors(
    geo_x: &HeatGeodesics,
    maps: &[&[u32]],
    truth: &[(usize, usize)],
    chunk: usize,
    cancel: &dyn Fn() -> bool,
) -> Result<Vec<Vec<f64>>, EvalError> {
    let n_x = geo_x.n_vertices();
    for m in maps {
        for (row, &(y, _)) in truth.iter().enumerate() {
            if y >= m.len() {
                return Err(EvalError::QueryOutOfRange { row, vertex: y, len: m.len() });
            }
            if m[y] as usize >= n_x {
                return Err(EvalError::Compose {
                    detail: format!("map entry {} for query {y} is not a vertex of X", m[y]),
                });
            }
        }
    }
    let scale = 1.0 / geo_x.total_area().sqrt();
    let mut sources: Vec<usize> = truth.iter().map(|r| r.1).collect();
    sources.sort_unstable();
    sources.dedup();
    let mut by_source: Vec<Vec<usize>> = vec![Vec::new(); n_x];
    for (r, &(_, x)) in truth.iter().enumerate() {
        by_source[x].push(r);
    }
    let mut out = vec![vec![f64::NAN; truth.len()]; maps.len()];
    for block in sources.chunks(chunk.max(1)) {
        if cancel() {
            return Err(EvalError::Cancelled);
        }
        let d = geo_x.distances_from_each(block)?;
        for (c, &x) in block.iter().enumerate() {
            for &r in &by_source[x] {
                let y = truth[r].0;
                for (mi, m) in maps.iter().enumerate() {
                    out[mi][r] = d[(m[y] as usize, c)] * scale;
                }
            }
        }
    }
    Ok(out)
}

/// A point map scored against a ground truth: what `POST /evaluate` answers and the viewer
/// draws. Non-finite values (a vertex in a component the true vertex is not in) are `null`.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema))]
pub struct Evaluation {
    /// The target vertex of each ground-truth row, in the truth's order.
    pub rows: Vec<usize>,
    /// Geodesic error of each row, `d_X(π_YX(y), x*) / √area_X`.
    pub errors: Vec<Option<f64>>,
    /// Mean of `errors`.
    pub mean: Option<f64>,
    /// Area under the curve, normalised to [0, 1] (1 for a perfect map).
    pub auc: f64,
    /// Largest threshold of the curve, in units of √area_X.
    pub t_max: f64,
    /// Thresholds of the curve, `t_max · i / (steps − 1)`.
    pub thresholds: Vec<f64>,
    /// The Princeton curve: the share of rows with error at most each threshold.
    pub curve: Vec<f64>,
}

/// Scores the target→source point map `pi_yx` (n_Y indices into X) against `truth` (rows
/// `(y, x*)`, e.g. from [`parse_truth`]) with heat-method geodesics on `source` (default
/// [`HeatOptions`]), normalised by √area of the source; `cancel` is polled between solves.
pub fn evaluate_map(
    source: &TriMesh,
    pi_yx: &[u32],
    truth: &[(usize, usize)],
    curve: &CurveOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<Evaluation, EvalError> {
    let geo = HeatGeodesics::from_mesh(source, &HeatOptions::default())?;
    let errors = heat_geodesic_errors(&geo, &[pi_yx], truth, 64, cancel)?.remove(0);
    let s = summarize(&errors, curve);
    let finite = |x: f64| x.is_finite().then_some(x);
    Ok(Evaluation {
        rows: truth.iter().map(|r| r.0).collect(),
        errors: errors.iter().map(|&e| finite(e)).collect(),
        mean: finite(s.mean),
        auc: s.auc,
        t_max: curve.t_max,
        thresholds: s.thresholds,
        curve: s.curve,
    })
}

/// Fraction of X vertices hit by `pi_yx` (entries ≥ n_x are ignored).
pub fn coverage_vertices(pi_yx: &[u32], n_x: usize) -> f64 {
    if n_x == 0 {
        return 0.0;
    }
    let mut hit = vec![false; n_x];
    for &x in pi_yx {
        if let Some(h) = hit.get_mut(x as usize) {
            *h = true;
        }
    }
    hit.iter().filter(|&&h| h).count() as f64 / n_x as f64
}

/// Area coverage (docs/MATH.md §8.3, pyFM `coverage`): `Σ_{x ∈ image(π_YX)} a_x / Σ_x a_x`, with
/// `mass_x` the n_X lumped masses of X (entries of `pi_yx` ≥ n_X are ignored).
pub fn coverage_area(pi_yx: &[u32], mass_x: &[f64]) -> f64 {
    let total: f64 = mass_x.iter().sum();
    if total <= 0.0 {
        return 0.0;
    }
    let mut hit = vec![false; mass_x.len()];
    for &x in pi_yx {
        if let Some(h) = hit.get_mut(x as usize) {
            *h = true;
        }
    }
    hit.iter().zip(mass_x).filter(|(h, _)| **h).map(|(_, a)| a).sum::<f64>() / total
}

/// The round trip `x ↦ π_YX(π_XY(x))` for every X vertex (n_X entries), checked.
fn round_trip(pi_xy: &[u32], pi_yx: &[u32]) -> Result<Vec<usize>, EvalError> {
    pi_xy
        .iter()
        .enumerate()
        .map(|(x, &y)| {
            pi_yx.get(y as usize).map(|&b| b as usize).ok_or_else(|| EvalError::Compose {
                detail: format!("pi_xy[{x}] = {y}, pi_yx has {} entries", pi_yx.len()),
            })
        })
        .collect()
}

/// Cycle consistency of the two CFM point maps: fraction of X vertices with
/// `π_YX(π_XY(x)) = x`. `pi_xy`: n_X indices into Y; `pi_yx`: n_Y indices into X.
pub fn cycle_exact_fraction(pi_xy: &[u32], pi_yx: &[u32]) -> Result<f64, EvalError> {
    let rt = round_trip(pi_xy, pi_yx)?;
    if rt.is_empty() {
        return Ok(1.0);
    }
    Ok(rt.iter().enumerate().filter(|(x, b)| x == *b).count() as f64 / rt.len() as f64)
}

/// Fraction of X vertices whose round trip `π_YX(π_XY(x))` is `x` or one of its mesh
/// neighbours (the "within one ring" diagnostic of docs/MATH.md §7.1). `mesh_x` is X.
pub fn cycle_one_ring_fraction(
    pi_xy: &[u32],
    pi_yx: &[u32],
    mesh_x: &TriMesh,
) -> Result<f64, EvalError> {
    let rt = round_trip(pi_xy, pi_yx)?;
    if rt.is_empty() {
        return Ok(1.0);
    }
    let mut edges: Vec<(usize, usize)> = Vec::new();
    for [a, b] in mesh_x.edges() {
        edges.push((a as usize, b as usize));
        edges.push((b as usize, a as usize));
    }
    edges.sort_unstable();
    let ok = rt
        .iter()
        .enumerate()
        .filter(|&(x, &b)| x == b || edges.binary_search(&(x, b)).is_ok())
        .count();
    Ok(ok as f64 / rt.len() as f64)
}

/// Geodesic error of the round trip, per X vertex: `d_X(x, π_YX(π_XY(x))) / scale`.
/// Calls `dist_from(x)` for every x whose round trip is not exact (n_X calls at worst).
pub fn cycle_errors(
    pi_xy: &[u32],
    pi_yx: &[u32],
    dist_from: &dyn Fn(usize) -> Vec<f64>,
    scale: f64,
) -> Result<Vec<f64>, EvalError> {
    let rt = round_trip(pi_xy, pi_yx)?;
    rt.iter()
        .enumerate()
        .map(|(x, &b)| if x == b { Ok(0.0) } else { Ok(lookup(&dist_from(x), x, b)? / scale) })
        .collect()
}

/// Round-trip share on the target: the fraction of Y vertices `y` whose round trip
/// `y' = π_XY(π_YX(y))` lies within `radius` of `y` along the edge graph of Y.
///
/// * `target`: the mesh Y; `t2s` (π_YX): n_Y indices into X; `s2t` (π_XY): n_X indices into
///   Y; `radius`: in Y's units (for instance `0.01 · sqrt(area_Y)`).
/// * Edge-graph distances are at least the geodesic ones, so the share is a lower bound of
///   the share within `radius` geodesically. Each `y` costs a Dijkstra truncated at `radius`
///   ([`EdgeGraph::distances_within`]), not a distance field; `y' = y` costs nothing.
/// * A NaN or negative `radius` counts no vertex. An empty Y gives 1.
/// * Errors ([`EvalError::Compose`]): `t2s` does not have n_Y entries, an entry of `t2s` is
///   not below `s2t.len()`, or an entry of `s2t` it reaches is not below n_Y.
///
/// [`EdgeGraph::distances_within`]: crate::geodesic::EdgeGraph::distances_within
pub fn round_trip_share(
    target: &TriMesh,
    t2s: &[u32],
    s2t: &[u32],
    radius: f64,
) -> Result<f64, EvalError> {
    let n_y = target.n_vertices();
    if t2s.len() != n_y {
        return Err(EvalError::Compose {
            detail: format!("t2s has {} entries, the target has {n_y} vertices", t2s.len()),
        });
    }
    let pairs: Vec<(usize, usize)> = t2s
        .iter()
        .enumerate()
        .map(|(y, &x)| {
            let back = *s2t.get(x as usize).ok_or_else(|| EvalError::Compose {
                detail: format!("t2s[{y}] = {x}, s2t has {} entries", s2t.len()),
            })? as usize;
            if back >= n_y {
                return Err(EvalError::Compose {
                    detail: format!("s2t[{x}] = {back}, the target has {n_y} vertices"),
                });
            }
            Ok((y, back))
        })
        .collect::<Result<_, _>>()?;
    if n_y == 0 {
        return Ok(1.0);
    }
    let within = crate::geodesic::EdgeGraph::new(target).distances_within(&pairs, radius);
    Ok(within.iter().filter(|d| d.is_some()).count() as f64 / n_y as f64)
}

/// Geodesic diameter by double sweep (docs/MATH.md §8.2): from vertex 0 find the farthest a,
/// from a the farthest b, then from b once more; returns the largest distance seen (a lower
/// bound, exact on most shapes). `n` is the vertex count; 0 when n = 0.
pub fn diameter_double_sweep(n: usize, dist_from: &dyn Fn(usize) -> Vec<f64>) -> f64 {
    if n == 0 {
        return 0.0;
    }
    let mut src = 0;
    let mut best = 0.0f64;
    for _ in 0..3 {
        let row = dist_from(src);
        let (far, d) = row
            .iter()
            .enumerate()
            .filter(|(_, d)| d.is_finite())
            .fold((src, 0.0f64), |acc, (i, &d)| if d > acc.1 { (i, d) } else { acc });
        best = best.max(d);
        src = far;
    }
    best
}
