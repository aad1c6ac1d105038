//! Exact nearest neighbours with pruning (ball-tree leaves and the triangle inequality), for
//! large searches on data of low intrinsic dimension such as spectral embeddings: see
//! [`nearest_rows_pruned`].

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

use super::{
    PREFIX_MIN_DIM, QUERY_BLOCK, dist2, dist2_simd, filter_slack, hint_threshold, nearest_impl,
};
use crate::util::{col_slice, unit_row_stride};

/// Sizes of the partitions of [`nearest_rows_pruned`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PruneOptions {
    /// Largest number of reference rows per leaf (≥ 1); the leaves hold between half of it
    /// and all of it (when there are enough rows).
    pub leaf: usize,
    /// Largest number of query rows per block, in `1..=`[`QUERY_BLOCK`] (clamped to it).
    pub block: usize,
}

impl Default for PruneOptions {
    /// The sizes measured fastest on spectral embeddings (`benches/nn_bench.rs`).
    fn default() -> Self {
        PruneOptions { leaf: 256, block: 128 }
    }
}

/// Fewest reference rows from which [`super::nearest_rows_hinted`] prunes: on the real
/// embeddings of `benches/nn_bench.rs` (d = 100) pruning was slower at 6890 rows (0.8–1.0×)
/// and faster from 19248 on (1.5× at 19248, 3.4× at 52565).
pub const PRUNE_MIN_REFS: usize = 12288;
/// Fewest query rows from which [`super::nearest_rows_hinted`] prunes.
pub const PRUNE_MIN_QUERIES: usize = 4096;

/// Whether [`super::nearest_rows_hinted`] takes the pruned path for m queries, n references
/// and d columns.
pub(super) fn applies(m: usize, n: usize, d: usize) -> bool {
    m >= PRUNE_MIN_QUERIES && n >= PRUNE_MIN_REFS && d > 0
}

/// Largest magnitude of an entry for which the pruned path runs; beyond it (or with an entry
/// that is not finite, or when the references are all within `1/MAX_ABS` of zero) the search
/// runs by [`super::nearest_rows_blocked`], where the f32 bound is handled without
/// assumptions about range.
const MAX_ABS: f64 = 1e10;

/// As [`super::nearest_rows_hinted`] (`hint` given) or [`super::nearest_rows`] (`None`): for
/// every row `q_i` of `queries` (m×d) the index of the nearest row of `refs` (n×d), exact in
/// f64 with ties to the lowest index, the same indices bit for bit; here with pruning, so that
/// on data of low intrinsic dimension most pairs of rows are never looked at.
///
/// Algorithm: the reference rows are split recursively (at the median of their projections on
/// the direction between two far rows, an approximate farthest pair of a sample, over the
/// leading 16 columns: the smoothest eigenfunctions, so that leaves are compact patches of the
/// surface) into leaves of at most `opts.leaf` rows, stored contiguously, each with its f64
/// centre `c_L` (the mean of its rows) and, for each column group `g` (columns `[0, 4)`,
/// `[4, 8)`, `[8, 16)`, … doubling, up to d), a rigorous upper bound `ρ_Lg` on
/// `max_j ‖r_jg − c_Lg‖` over the group's columns. The queries are split the same way into
/// blocks of at most `opts.block` rows. For each block:
/// * each query starts with the exact squared distance `U_i` to its hint (or `+∞`) and the
///   hint as its best index;
/// * one f64 product of the block against all centres per column group gives, for every query
///   and leaf, a rigorous lower bound `ℓ_iL² ≤ Σ_g (‖q_ig − c_Lg‖ − ρ_Lg)₊²` on the squared
///   distance to every row of the leaf (triangle inequality in each group; the rounding of the
///   products and of the norms is bounded by `4(d+8)` f64 unit roundoffs relative to
///   `(‖q_ig‖ + ‖c_Lg‖)²`). With the high-frequency columns of a spectral embedding a leaf is
///   as wide as the whole embedding, and only the smooth columns separate the leaves;
/// * the leaves are visited in increasing `min_i ℓ_iL`; a leaf is skipped for query `i` when
///   `ℓ_iL > T_i`, with `T_i ≥ √U_i` rounded upwards by the same relative margin (so that no
///   row whose computed distance is `≤ U_i`, ties included, is ever skipped), and entirely
///   when it is skipped for every query of the block;
/// * a visited leaf is filtered by one f32 GEMM over the leading filter columns and the
///   rigorous threshold of [`super::nearest_rows_hinted`] (two thirds of the columns once d ≥
///   [`PREFIX_MIN_DIM`]); every candidate is rescored at once with the f64 distance of the
///   module, and a better one (smaller distance, or equal with a lower original index)
///   becomes the query's best and tightens `U_i`, its threshold and `T_i`.
///
/// The final best is the exact argmin: the true minimiser always passes both tests. Bad hints
/// only cost time (nothing is pruned until the first leaves tighten the bounds), so the
/// result is the same whatever the hints. Data with an entry that is not finite or above
/// 10¹⁰ in magnitude, or with every reference within 10⁻¹⁰ of zero, runs by
/// [`super::nearest_rows_blocked`] instead.
///
/// `cancel` is polled before every query block; `None` is returned only when it fired.
///
/// Memory beyond the output: the reference rows in leaf order in f64 (8·n·d bytes) and f32
/// (4·n·p bytes, p the filter columns), the queries row-major in f64 (8·m·d bytes), the leaf
/// centres (8·d bytes per leaf), and per query block the bounds against every leaf
/// (16·`block`·n/`leaf`·(1..2) bytes) and one f32 tile of `block`×`leaf`; building the leaves
/// briefly holds a second f64 copy of the references. No candidate lists: the search needs no
/// fallback pass.
///
/// # Panics
/// As [`super::nearest_rows_hinted`]: if the column counts differ, if `refs` is empty while
/// `queries` is not, if n > 2³², or if `hint` (when given) does not hold one in-range index
/// per query.
pub fn nearest_rows_pruned(
    queries: MatRef<'_, f64>,
    refs: MatRef<'_, f64>,
    hint: Option<&[u32]>,
    opts: &PruneOptions,
    cancel: Option<&dyn Fn() -> bool>,
) -> Option<Vec<u32>> {
    if let Some(h) = hint {
        super::check_hint(h, queries.nrows(), refs.nrows());
    }
    search(queries, refs, hint, opts, cancel.unwrap_or(&|| false))
}

/// [`nearest_rows_pruned`] after the hint checks.
pub(super) fn search(
    queries: MatRef<'_, f64>,
    refs: MatRef<'_, f64>,
    hint: Option<&[u32]>,
    opts: &PruneOptions,
    cancel: &dyn Fn() -> bool,
) -> Option<Vec<u32>> {
    let (m, n, d) = (queries.nrows(), refs.nrows(), refs.ncols());
    super::check_shapes(queries, refs);
    if m == 0 {
        return Some(Vec::new());
    }
    if d == 0 || !in_range(queries, None) || !in_range(refs, Some(1.0 / MAX_ABS)) {
        return nearest_impl(queries, refs, hint, cancel);
    }
    let index = RefIndex::new(refs, opts.leaf.max(1));
    let q_rows = row_major(queries);
    let (q_order, q_bounds) = ball_partition(&q_rows, d, opts.block.clamp(1, QUERY_BLOCK));
    let mut ws = Workspace::new(&index, opts.block.clamp(1, QUERY_BLOCK).min(m));
    let mut out = vec![0u32; m];
    for b in q_bounds.windows(2) {
        if cancel() {
            return None;
        }
        let ids = &q_order[b[0]..b[1]];
        index.search_block(&q_rows, ids, hint, &mut ws);
        for (t, &i) in ids.iter().enumerate() {
            out[i as usize] = ws.best[t].1;
        }
    }
    debug_assert!(n > 0);
    Some(out)
}

/// Whether every entry is finite and at most [`MAX_ABS`] in magnitude, and (with `min_max`)
/// some entry at least `min_max`.
fn in_range(a: MatRef<'_, f64>, min_max: Option<f64>) -> bool {
    let mut big = 0.0f64;
    for c in 0..a.ncols() {
        for &v in a.col(c).iter() {
            if !(v.abs() <= MAX_ABS) {
                return false;
            }
            big = big.max(v.abs());
        }
    }
    min_max.is_none_or(|t| big >= t)
}

/// The rows of `a` as one row-major vector (row i at `[i·d, (i+1)·d)`), transposed eight rows
/// at a time.
fn row_major(a: MatRef<'_, f64>) -> Vec<f64> {
    let (n, d) = (a.nrows(), a.ncols());
    let mut out = vec![0.0f64; n * d];
    let mut own = None;
    let a = unit_row_stride(a, &mut own);
    for j0 in (0..n).step_by(8) {
        let j1 = (j0 + 8).min(n);
        for c in 0..d {
            let col = &col_slice(a, c)[j0..j1];
            for (j, &v) in (j0..j1).zip(col) {
                out[j * d + c] = v;
            }
        }
    }
    out
}

/// Recursive median splits of the rows of `rows` (row-major, `d` columns): returns `order`, a
/// permutation of the row indices, and `bounds`, increasing from 0 to the row count, such that
/// every leaf `order[bounds[l]..bounds[l+1]]` holds at most `max_leaf` rows (and more than
/// half of it when the split was needed). A node is split at the median of the projections of
/// its rows on `r_b − r_a`, where `a` is the farthest row from the node's first row and `b` the
/// farthest from `a`, both among a regular sample of at most 64 rows; ties go by row index,
/// so the partition is deterministic.
fn ball_partition(rows: &[f64], d: usize, max_leaf: usize) -> (Vec<u32>, Vec<usize>) {
    let n = rows.len().checked_div(d).unwrap_or(0);
    let w = d.min(TREE_COLS);
    let mut order: Vec<u32> = (0..n as u32).collect();
    let mut bounds = vec![0usize];
    let mut keys: Vec<(f64, u32)> = Vec::with_capacity(n);
    // Explicit stack of (start, end), left node first, so leaves come out in order.
    let mut stack = vec![(0usize, n)];
    let row = |j: u32| &rows[j as usize * d..j as usize * d + w];
    while let Some((s, e)) = stack.pop() {
        let len = e - s;
        if len <= max_leaf {
            if len > 0 {
                bounds.push(e);
            }
            continue;
        }
        let idx = &mut order[s..e];
        let step = len.div_ceil(64);
        let far = |from: &[f64]| {
            let mut best = (-1.0f64, idx[0]);
            for &j in idx.iter().step_by(step) {
                let t = dist2(from, row(j));
                if t > best.0 {
                    best = (t, j);
                }
            }
            best.1
        };
        let a = far(row(idx[0]));
        let b = far(row(a));
        let (ra, rb) = (row(a), row(b));
        let dir: Vec<f64> = ra.iter().zip(rb).map(|(x, y)| y - x).collect();
        keys.clear();
        keys.extend(idx.iter().map(|&j| {
            let t: f64 = row(j).iter().zip(&dir).map(|(x, v)| x * v).sum();
            (t, j)
        }));
        let half = len / 2;
        keys.select_nth_unstable_by(half, |x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
        for (o, k) in idx.iter_mut().zip(&keys) {
            *o = k.1;
        }
        stack.push((s + half, e));
        stack.push((s, s + half));
    }
    (order, bounds)
}

/// Leading columns the partitions split on: the smoothest functions of a spectral embedding,
/// so that leaves are compact patches of the surface.
const TREE_COLS: usize = 16;

/// Column groups of the leaf bounds: `[g[k], g[k+1])`, doubling from 4 columns.
fn column_groups(d: usize) -> Vec<usize> {
    let mut g = vec![0];
    let mut c = 4;
    while c < d {
        g.push(c);
        c *= 2;
    }
    g.push(d);
    g
}

/// `4(d+8)` f64 unit roundoffs: a relative bound, with margin, on the rounding of a sum of d
/// squares or products and of the few operations around it.
fn rel_margin(d: usize) -> f64 {
    4.0 * (d as f64 + 8.0) * (f64::EPSILON / 2.0)
}

/// An absolute bound, with margin, on the underflow of d squares or products.
fn abs_margin(d: usize) -> f64 {
    8.0 * (d as f64 + 8.0) * f64::MIN_POSITIVE
}

/// The reference side of [`nearest_rows_pruned`]: the rows in leaf order, in f64 and as the f32
/// filter copy, and each leaf's centre and radius.
struct RefIndex {
    d: usize,
    /// Filter columns.
    p: usize,
    /// `ids[pos]`: the original index of the row at position `pos` (leaf order).
    ids: Vec<u32>,
    /// `pos_of[j]`: the position of original row `j`.
    pos_of: Vec<u32>,
    /// Leaf `l` is positions `bounds[l]..bounds[l+1]`.
    bounds: Vec<usize>,
    /// Row-major f64 rows in leaf order.
    rows: Vec<f64>,
    /// f32 copies of the first `p` columns minus `mean`, in leaf order (n×p).
    r32: Mat<f32>,
    /// `‖r̃_pos‖²` of the f32 copies (rounded to f32), in leaf order.
    norms32: Vec<f32>,
    mean: Vec<f64>,
    /// Upper bound on `max ‖r̃‖` (f32 copies), as in [`super::nearest_rows`].
    r_max: f64,
    /// Leaf centres (one row per leaf, d columns).
    centres: Mat<f64>,
    /// [`column_groups`] of d.
    groups: Vec<usize>,
    /// Per column group `g` and leaf `l` (at `g·leaves + l`): the computed `‖c_L‖²` and a
    /// rigorous upper bound on `‖c_L‖` over the group's columns.
    centre_n2: Vec<f64>,
    centre_norm: Vec<f64>,
    /// Per group and leaf: a rigorous upper bound on `max_{j ∈ L} ‖r_j − c_L‖` over the
    /// group's columns.
    radius: Vec<f64>,
}

impl RefIndex {
    fn new(refs: MatRef<'_, f64>, leaf: usize) -> RefIndex {
        let (n, d) = (refs.nrows(), refs.ncols());
        let p = if d >= PREFIX_MIN_DIM { (2 * d).div_ceil(3) } else { d };
        let orig = row_major(refs);
        let (ids, bounds) = ball_partition(&orig, d, leaf);
        let mut rows = vec![0.0f64; n * d];
        let mut pos_of = vec![0u32; n];
        for (pos, &j) in ids.iter().enumerate() {
            let j = j as usize;
            rows[pos * d..(pos + 1) * d].copy_from_slice(&orig[j * d..(j + 1) * d]);
            pos_of[j] = pos as u32;
        }
        drop(orig);
        let u = f32::EPSILON as f64 / 2.0;
        let mean: Vec<f64> = (0..p).map(|c| refs.col(c).iter().sum::<f64>() / n as f64).collect();
        let r32 = Mat::<f32>::from_fn(n, p, |pos, c| (rows[pos * d + c] - mean[c]) as f32);
        let mut norms = vec![0.0f64; n];
        for c in 0..p {
            for (nj, &v) in norms.iter_mut().zip(r32.col_as_slice(c)) {
                *nj += v as f64 * v as f64;
            }
        }
        let r_max = norms.iter().fold(0.0f64, |a, &b| a.max(b)).sqrt() * (1.0 + 4.0 * u);
        let norms32 = norms.iter().map(|&v| v as f32).collect();
        let nl = bounds.len() - 1;
        let (eps, tiny) = (rel_margin(d), abs_margin(d));
        let mut centres = Mat::<f64>::zeros(nl, d);
        let groups = column_groups(d);
        let ng = groups.len() - 1;
        let mut centre_n2 = vec![0.0f64; ng * nl];
        let mut centre_norm = vec![0.0f64; ng * nl];
        let mut radius = vec![0.0f64; ng * nl];
        let mut c_row = vec![0.0f64; d];
        for l in 0..nl {
            let (s, e) = (bounds[l], bounds[l + 1]);
            c_row.fill(0.0);
            for pos in s..e {
                for (a, &v) in c_row.iter_mut().zip(&rows[pos * d..(pos + 1) * d]) {
                    *a += v;
                }
            }
            let inv = 1.0 / (e - s) as f64;
            for (c, a) in c_row.iter_mut().enumerate() {
                *a *= inv;
                centres[(l, c)] = *a;
            }
            for g in 0..ng {
                let (a, b) = (groups[g], groups[g + 1]);
                let cg = &c_row[a..b];
                let rho2 = (s..e)
                    .map(|pos| dist2(cg, &rows[pos * d + a..pos * d + b]))
                    .fold(0.0, f64::max);
                radius[g * nl + l] = (rho2 * (1.0 + eps) + tiny).sqrt() * (1.0 + eps);
                let cn2: f64 = cg.iter().map(|v| v * v).sum();
                centre_n2[g * nl + l] = cn2;
                centre_norm[g * nl + l] = (cn2 * (1.0 + eps) + tiny).sqrt() * (1.0 + eps);
            }
        }
        RefIndex {
            d,
            p,
            ids,
            pos_of,
            bounds,
            rows,
            r32,
            norms32,
            mean,
            r_max,
            centres,
            groups,
            centre_n2,
            centre_norm,
            radius,
        }
    }

    fn leaves(&self) -> usize {
        self.bounds.len() - 1
    }

    /// Searches the queries `qids` (indices into the row-major `q_all`), leaving each one's
    /// `(distance, original index)` in `ws.best`.
    fn search_block(&self, q_all: &[f64], qids: &[u32], hint: Option<&[u32]>, ws: &mut Workspace) {
        let (d, p, qb, nl) = (self.d, self.p, qids.len(), self.leaves());
        let (groups, bq) = (&self.groups, ws.qn2.len());
        let ng = groups.len() - 1;
        let (eps, tiny) = (rel_margin(d), abs_margin(d));
        let arch = pulp::Arch::new();
        // The block's rows: row-major f64, column-major f64 (for the bounds) and f32.
        for (t, &i) in qids.iter().enumerate() {
            let i = i as usize;
            ws.q_rows[t * d..(t + 1) * d].copy_from_slice(&q_all[i * d..(i + 1) * d]);
        }
        let q_rows = &ws.q_rows[..qb * d];
        for c in 0..d {
            let col = &mut ws.q64.col_as_slice_mut(c)[..qb];
            for (t, v) in col.iter_mut().enumerate() {
                *v = q_rows[t * d + c];
            }
        }
        for c in 0..p {
            let col = &mut ws.q32.col_as_slice_mut(c)[..qb];
            for (t, v) in col.iter_mut().enumerate() {
                *v = (q_rows[t * d + c] - self.mean[c]) as f32;
            }
        }
        for t in 0..qb {
            let qn2: f64 = (0..p).map(|c| ws.q32[(t, c)] as f64 * ws.q32[(t, c)] as f64).sum();
            ws.qn2[t] = qn2;
            ws.slack64[t] = filter_slack(self.r_max, qn2, p);
            let q = &q_rows[t * d..(t + 1) * d];
            for g in 0..ng {
                let n2: f64 = q[groups[g]..groups[g + 1]].iter().map(|v| v * v).sum();
                ws.q_full2[g * bq + t] = n2;
                ws.q_norm[g * bq + t] = (n2 * (1.0 + eps) + tiny).sqrt() * (1.0 + eps);
            }
            ws.best[t] = match hint {
                Some(h) => {
                    let j = h[qids[t] as usize];
                    let pos = self.pos_of[j as usize] as usize;
                    (dist2(q, &self.rows[pos * d..(pos + 1) * d]), j)
                }
                None => (f64::INFINITY, u32::MAX),
            };
            ws.reach[t] = reach(ws.best[t].0, eps, tiny);
        }
        // Lower bounds on the distance of every query to every leaf: over each column group g
        // the distance to any row of the leaf is at least `(‖q_g − c_g‖ − ρ_g)₊`, and the
        // squared distance is the sum over the groups.
        for l in 0..nl {
            ws.lb.col_as_slice_mut(l)[..qb].fill(0.0);
        }
        for g in 0..ng {
            let (a, b) = (groups[g], groups[g + 1]);
            matmul(
                ws.prod.as_mut().submatrix_mut(0, 0, qb, nl),
                Accum::Replace,
                ws.q64.as_ref().subrows(0, qb).subcols(a, b - a),
                self.centres.as_ref().subcols(a, b - a).transpose(),
                -2.0f64,
                Par::Seq,
            );
            for l in 0..nl {
                let k = g * nl + l;
                let (cn2, cn, rho) = (self.centre_n2[k], self.centre_norm[k], self.radius[k]);
                let prod = &ws.prod.col_as_slice(l)[..qb];
                let acc = &mut ws.lb.col_as_slice_mut(l)[..qb];
                for (t, (v, &pr)) in acc.iter_mut().zip(prod).enumerate() {
                    // ‖q_g − c_g‖² computed as ‖q_g‖² + ‖c_g‖² − 2 q_g·c_g, within `err`.
                    let s = (ws.q_full2[g * bq + t] + cn2) + pr;
                    let norm_sum = ws.q_norm[g * bq + t] + cn;
                    let err = 2.0 * eps * norm_sum * norm_sum + tiny;
                    let lo = (s - err).max(0.0).sqrt() * (1.0 - eps);
                    let term = (lo - rho).max(0.0) * (1.0 - eps);
                    *v += term * term;
                }
            }
        }
        ws.order.clear();
        let reach_max = ws.reach[..qb].iter().fold(0.0f64, |a, &b| a.max(b));
        for l in 0..nl {
            let col = &mut ws.lb.col_as_slice_mut(l)[..qb];
            let mut key = f64::INFINITY;
            for v in col.iter_mut() {
                *v = v.sqrt() * (1.0 - eps);
                key = key.min(*v);
            }
            if !(key > reach_max) {
                ws.order.push((key, l as u32));
            }
        }
        ws.order.sort_unstable_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
        for k in 0..ws.order.len() {
            let l = ws.order[k].1 as usize;
            let lbc = &ws.lb.col_as_slice(l)[..qb];
            let mut any = false;
            for t in 0..qb {
                // A skipped query must hold `lb > reach` (also rejecting NaN bounds).
                let active = !(lbc[t] > ws.reach[t]);
                ws.thr[t] = if active {
                    hint_threshold(ws.best[t].0, ws.qn2[t], ws.slack64[t])
                } else {
                    f32::NEG_INFINITY
                };
                any |= active;
            }
            if !any {
                continue;
            }
            let (s, e) = (self.bounds[l], self.bounds[l + 1]);
            let lb_len = e - s;
            // tile = −2 Q̃ R̃_Lᵀ (f32, over the p filter columns)
            matmul(
                ws.tile.as_mut().submatrix_mut(0, 0, qb, lb_len),
                Accum::Replace,
                ws.q32.as_ref().subrows(0, qb),
                self.r32.as_ref().subrows(s, lb_len).transpose(),
                -2.0f32,
                Par::Seq,
            );
            arch.dispatch(TileScan {
                d,
                qb,
                tile: &ws.tile,
                norms32: &self.norms32[s..e],
                ids: &self.ids[s..e],
                rows: &self.rows[s * d..e * d],
                q_rows,
                qn2: &ws.qn2[..qb],
                slack64: &ws.slack64[..qb],
                thr: &mut ws.thr[..qb],
                best: &mut ws.best[..qb],
            });
            for t in 0..qb {
                ws.reach[t] = reach(ws.best[t].0, eps, tiny);
            }
        }
    }
}

/// A rigorous upper bound on `‖q − r‖` over every row `r` whose computed squared distance
/// ([`dist2`]) is at most `u2`: the distance a leaf must be within to matter.
fn reach(u2: f64, eps: f64, tiny: f64) -> f64 {
    (u2 * (1.0 + eps) + tiny).sqrt() * (1.0 + eps)
}

/// Buffers of one query block of [`nearest_rows_pruned`].
struct Workspace {
    q_rows: Vec<f64>,
    q64: Mat<f64>,
    q32: Mat<f32>,
    qn2: Vec<f64>,
    slack64: Vec<f64>,
    q_full2: Vec<f64>,
    q_norm: Vec<f64>,
    /// `(computed squared distance, original index)` of each query's best row so far.
    best: Vec<(f64, u32)>,
    /// [`reach`] of each query's best distance.
    reach: Vec<f64>,
    thr: Vec<f32>,
    /// Lower bounds, block × leaves (first their squares), and the products of one group.
    lb: Mat<f64>,
    prod: Mat<f64>,
    order: Vec<(f64, u32)>,
    tile: Mat<f32>,
}

impl Workspace {
    fn new(index: &RefIndex, bq: usize) -> Workspace {
        let (d, p, nl) = (index.d, index.p, index.leaves());
        let ng = index.groups.len() - 1;
        let leaf_max = index.bounds.windows(2).map(|b| b[1] - b[0]).max().unwrap_or(0);
        Workspace {
            q_rows: vec![0.0; bq * d],
            q64: Mat::zeros(bq, d),
            q32: Mat::zeros(bq, p),
            qn2: vec![0.0; bq],
            slack64: vec![0.0; bq],
            q_full2: vec![0.0; ng * bq],
            q_norm: vec![0.0; ng * bq],
            best: vec![(f64::INFINITY, u32::MAX); bq],
            reach: vec![f64::INFINITY; bq],
            thr: vec![f32::INFINITY; bq],
            lb: Mat::zeros(bq, nl),
            prod: Mat::zeros(bq, nl),
            order: Vec::with_capacity(nl),
            tile: Mat::zeros(bq, leaf_max),
        }
    }
}

/// The scan of one (query block, leaf) tile in pulp's SIMD context: for every column (leaf
/// row) a bit mask of the queries whose f32 score is under their threshold, then the exact
/// f64 distance of each hit, which replaces the query's best when smaller (or equal with a
/// lower original index) and then tightens its threshold.
struct TileScan<'a> {
    d: usize,
    qb: usize,
    tile: &'a Mat<f32>,
    norms32: &'a [f32],
    ids: &'a [u32],
    rows: &'a [f64],
    q_rows: &'a [f64],
    qn2: &'a [f64],
    slack64: &'a [f64],
    thr: &'a mut [f32],
    best: &'a mut [(f64, u32)],
}

impl pulp::WithSimd for TileScan<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) {
        let (d, qb) = (self.d, self.qb);
        let words = qb.div_ceil(64);
        for (jj, (&nj, &id)) in self.norms32.iter().zip(self.ids).enumerate() {
            let col = &self.tile.col_as_slice(jj)[..qb];
            let mut masks = [0u64; QUERY_BLOCK / 64];
            for (w, mask) in masks[..words].iter_mut().enumerate() {
                let lo = w * 64;
                let hi = (lo + 64).min(qb);
                let mut bits = 0u64;
                for (b, (&c, &t)) in col[lo..hi].iter().zip(&self.thr[lo..hi]).enumerate() {
                    bits |= u64::from(nj + c <= t) << b;
                }
                *mask = bits;
            }
            let r = &self.rows[jj * d..(jj + 1) * d];
            for (w, &mask) in masks[..words].iter().enumerate() {
                let mut bits = mask;
                while bits != 0 {
                    let i = w * 64 + bits.trailing_zeros() as usize;
                    bits &= bits - 1;
                    let dist = dist2_simd(simd, &self.q_rows[i * d..(i + 1) * d], r);
                    let b = &mut self.best[i];
                    if dist < b.0 || (dist == b.0 && id < b.1) {
                        *b = (dist, id);
                        self.thr[i] = hint_threshold(dist, self.qn2[i], self.slack64[i]);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::rng::SplitMix64;

    fn unit(rng: &mut SplitMix64) -> f64 {
        0.5 * (rng.next_signed() + 1.0)
    }

    /// argmin_j Σ_c (q_ic − r_jc)² with the module's f64 distance, ties to the lowest j.
    fn naive(q: &Mat<f64>, r: &Mat<f64>) -> Vec<u32> {
        let rr = row_major(r.as_ref());
        let qr = row_major(q.as_ref());
        let d = q.ncols();
        (0..q.nrows())
            .map(|i| {
                let mut best = (f64::INFINITY, 0u32);
                for j in 0..r.nrows() {
                    let t = dist2(&qr[i * d..(i + 1) * d], &rr[j * d..(j + 1) * d]);
                    if t < best.0 {
                        best = (t, j as u32);
                    }
                }
                best.1
            })
            .collect()
    }

    /// Smooth functions of a random point on a torus (a 2-manifold in R^d, like spectral
    /// embeddings), as `benches/nn_bench.rs` makes.
    fn torus(rng: &mut SplitMix64, n: usize, d: usize, noise: f64) -> Mat<f64> {
        let pts: Vec<(f64, f64)> = (0..n)
            .map(|_| (unit(rng) * std::f64::consts::TAU, unit(rng) * std::f64::consts::TAU))
            .collect();
        Mat::from_fn(n, d, |i, c| {
            let (a, b) = ((c % 10) as f64 + 1.0, (c / 10) as f64);
            (a * pts[i].0 + b * pts[i].1 + c as f64).sin() + noise * rng.next_signed()
        })
    }

    const SMALL: PruneOptions = PruneOptions { leaf: 16, block: 24 };

    fn check(q: &Mat<f64>, r: &Mat<f64>, opts: &PruneOptions) {
        let want = naive(q, r);
        let got = nearest_rows_pruned(q.as_ref(), r.as_ref(), None, opts, None).unwrap();
        assert_eq!(got, want, "unhinted");
        let zeros = vec![0u32; q.nrows()];
        let got = nearest_rows_pruned(q.as_ref(), r.as_ref(), Some(&zeros), opts, None).unwrap();
        assert_eq!(got, want, "hints all 0");
        let got = nearest_rows_pruned(q.as_ref(), r.as_ref(), Some(&want), opts, None).unwrap();
        assert_eq!(got, want, "exact hints");
        let n = r.nrows() as u32;
        let near: Vec<u32> = want.iter().map(|&j| (j + 1) % n).collect();
        let got = nearest_rows_pruned(q.as_ref(), r.as_ref(), Some(&near), opts, None).unwrap();
        assert_eq!(got, want, "shifted hints");
        // The public entry points agree too.
        let got = crate::pointmap::nearest_rows_hinted(q.as_ref(), r.as_ref(), &near, None);
        assert_eq!(got.unwrap(), want, "nearest_rows_hinted");
    }

    #[test]
    fn pruned_matches_naive_on_manifold_data() {
        let mut rng = SplitMix64::new(1);
        for &(m, n, d) in &[(300, 500, 1), (257, 400, 3), (500, 300, 20), (400, 700, 100)] {
            let r = torus(&mut rng, n, d, 0.0);
            let q = torus(&mut rng, m, d, 0.02);
            check(&q, &r, &SMALL);
            check(&q, &r, &PruneOptions { leaf: 1, block: 1 });
            check(&q, &r, &PruneOptions { leaf: 256, block: 256 });
        }
    }

    #[test]
    fn pruned_matches_naive_on_clustered_data() {
        let mut rng = SplitMix64::new(2);
        for &(m, n, d, k) in &[(300, 600, 3, 5), (200, 900, 20, 12), (333, 555, 100, 3)] {
            let centres: Vec<Vec<f64>> =
                (0..k).map(|_| (0..d).map(|_| 10.0 * rng.next_signed()).collect()).collect();
            let mut blob = |rows: usize| {
                let pick: Vec<usize> =
                    (0..rows).map(|_| (unit(&mut rng) * k as f64) as usize % k).collect();
                let mut a = Mat::<f64>::zeros(rows, d);
                for i in 0..rows {
                    for c in 0..d {
                        a[(i, c)] = centres[pick[i]][c] + 0.1 * rng.next_signed();
                    }
                }
                a
            };
            let r = blob(n);
            let q = blob(m);
            check(&q, &r, &SMALL);
        }
    }

    #[test]
    fn pruned_matches_naive_with_duplicates_and_ties() {
        let mut rng = SplitMix64::new(3);
        for &d in &[1usize, 3, 20, 100] {
            // Few distinct rows on a coarse grid, each repeated many times: exact duplicates
            // and exact ties of distinct rows (integer coordinates).
            let distinct = 7;
            let base: Vec<Vec<f64>> = (0..distinct)
                .map(|_| (0..d).map(|_| (unit(&mut rng) * 3.0).floor()).collect())
                .collect();
            let n = 700;
            let r = Mat::from_fn(n, d, |j, c| base[(j * 31 + j / 5) % distinct][c]);
            let q = Mat::from_fn(450, d, |i, c| {
                if i % 3 == 0 {
                    base[i % distinct][c]
                } else {
                    (unit(&mut rng) * 4.0).floor() - 0.5 * (i % 2) as f64
                }
            });
            check(&q, &r, &SMALL);
            check(&q, &r, &PruneOptions { leaf: 64, block: 100 });
            // Every row the same.
            let r1 = Mat::from_fn(300, d, |_, _| 1.0);
            check(&q, &r1, &SMALL);
        }
    }

    #[test]
    fn pruned_matches_naive_on_random_data() {
        let mut rng = SplitMix64::new(4);
        for &(m, n, d) in &[(1, 1, 1), (7, 3, 5), (64, 2100, 12), (513, 97, 3), (50, 10, 40)] {
            let q = Mat::from_fn(m, d, |_, _| rng.next_signed());
            let r = Mat::from_fn(n, d, |_, _| rng.next_signed());
            check(&q, &r, &SMALL);
        }
    }

    #[test]
    fn pruned_handles_odd_input() {
        // Non-finite and huge entries take the blocked path: still in range and deterministic.
        let mut q = Mat::from_fn(40, 3, |i, c| (i * 3 + c) as f64);
        let r = Mat::from_fn(50, 3, |j, c| (j + c) as f64 * 0.9);
        q[(5, 1)] = f64::NAN;
        let got = nearest_rows_pruned(q.as_ref(), r.as_ref(), None, &SMALL, None).unwrap();
        assert!(got.iter().all(|&j| j < 50));
        let big = Mat::from_fn(50, 3, |j, c| (j + c) as f64 * 1e12);
        let qb = Mat::from_fn(40, 3, |i, c| (i * 3 + c) as f64 * 1e12);
        assert_eq!(
            nearest_rows_pruned(qb.as_ref(), big.as_ref(), None, &SMALL, None).unwrap(),
            naive(&qb, &big)
        );
        // No queries; no columns.
        let e = Mat::<f64>::zeros(0, 3);
        assert_eq!(nearest_rows_pruned(e.as_ref(), r.as_ref(), None, &SMALL, None), Some(vec![]));
        let z = Mat::<f64>::zeros(5, 0);
        let zr = Mat::<f64>::zeros(4, 0);
        assert_eq!(
            nearest_rows_pruned(z.as_ref(), zr.as_ref(), None, &SMALL, None),
            Some(vec![0; 5])
        );
    }

    #[test]
    fn pruned_cancel_returns_none_only_when_fired() {
        let mut rng = SplitMix64::new(5);
        let r = torus(&mut rng, 300, 10, 0.0);
        let q = torus(&mut rng, 200, 10, 0.01);
        let polls = std::cell::Cell::new(0usize);
        let count = || {
            polls.set(polls.get() + 1);
            false
        };
        let got = nearest_rows_pruned(q.as_ref(), r.as_ref(), None, &SMALL, Some(&count));
        assert_eq!(got.unwrap(), naive(&q, &r));
        // At least one poll per query block (200 queries, blocks of at most 24).
        assert!(polls.get() >= 200usize.div_ceil(24), "{} polls", polls.get());
        let after = std::cell::Cell::new(0usize);
        let late = || {
            after.set(after.get() + 1);
            after.get() > 3
        };
        assert!(nearest_rows_pruned(q.as_ref(), r.as_ref(), None, &SMALL, Some(&late)).is_none());
    }

    #[test]
    fn hinted_search_above_the_threshold_is_pruned_and_exact() {
        let mut rng = SplitMix64::new(7);
        let (m, n) = (PRUNE_MIN_QUERIES, PRUNE_MIN_REFS);
        for d in [5, 100] {
            assert!(applies(m, n, d));
            let r = torus(&mut rng, n, d, 0.0);
            let q = torus(&mut rng, m, d, 0.01);
            let want = naive(&q, &r);
            let near: Vec<u32> = want.iter().map(|&j| (j + 7) % n as u32).collect();
            let (qr, rr) = (q.as_ref(), r.as_ref());
            let got = crate::pointmap::nearest_rows_hinted(qr, rr, &near, None).unwrap();
            assert_eq!(got, want, "d = {d}");
            let got = crate::pointmap::nearest_rows_blocked(qr, rr, Some(&near), None).unwrap();
            assert_eq!(got, want, "blocked, d = {d}");
        }
    }

    #[test]
    fn partition_is_a_permutation_with_bounded_leaves() {
        let mut rng = SplitMix64::new(6);
        let a = torus(&mut rng, 1000, 7, 0.0);
        let rows = row_major(a.as_ref());
        for leaf in [1, 2, 5, 64, 999, 1000, 5000] {
            let (order, bounds) = ball_partition(&rows, 7, leaf);
            let mut seen = order.clone();
            seen.sort_unstable();
            assert_eq!(seen, (0..1000).collect::<Vec<u32>>());
            assert_eq!((bounds[0], *bounds.last().unwrap()), (0, 1000));
            assert!(bounds.windows(2).all(|b| b[1] > b[0] && b[1] - b[0] <= leaf));
        }
    }
}
