//! Point maps from functional maps and back (docs/MATH.md §7.1), and exact nearest neighbours.
//!
//! Conventions (docs/MATH.md §0): `Φ` is n_X×k_X (source X), `Ψ` is n_Y×k_Y (target Y), both
//! D-orthonormal, rows are the spectral embeddings of the vertices. `C1` is k_Y×k_X and maps
//! X-coefficients to Y-coefficients; `C2` is k_X×k_Y and maps Y-coefficients to X-coefficients.
//! A point map `π_YX` has one entry per Y vertex, an X vertex index; `π_XY` the other way.
//! The direction of a point map is opposite to that of the functional map it comes from:
//! C1 (functions X→Y) gives π_YX (points Y→X).
//!
//! Only the first `k` columns of `Φ` / `Ψ` are used, with `k` read from the shape of the map,
//! so a basis larger than the map can be passed as is.
//!
//! Nearest neighbours are exact (Euclidean, in f64): blocked matrix products in f32 select
//! candidates under a rigorous error bound, which are then rescored in f64, see
//! [`nearest_rows`]. Ties go to the lowest reference index, and the result is deterministic
//! (sequential, fixed block order). Large hinted searches prune whole leaves of a ball tree
//! by the triangle inequality ([`nearest_rows_pruned`]), with the same results.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

use crate::util::{col_slice, unit_row_stride};

mod prune;
pub use prune::{PRUNE_MIN_QUERIES, PRUNE_MIN_REFS, PruneOptions, nearest_rows_pruned};

/// Query rows per block of [`nearest_rows`].
pub const QUERY_BLOCK: usize = 256; // a multiple of 64 (one bit mask word per 64 queries)
/// Reference rows per block of [`nearest_rows`].
pub const REF_BLOCK: usize = 2048;
/// Largest candidate list kept per query by the f32 filter before the query is recomputed
/// entirely in f64.
const MAX_CANDIDATES: usize = 256;

/// For every row `q_i` of `queries` (m×d), the index of the nearest row of `refs` (n×d):
/// `argmin_j ‖q_i − r_j‖²`, exact in f64.
///
/// Algorithm: the rows are centred on the mean of `refs`, and the scores
/// `‖r_j‖² − 2 q_i·r_j` (same argmin as the distance) are computed in f32 by one GEMM per
/// [`QUERY_BLOCK`]×[`REF_BLOCK`] tile. A rigorous bound δ_i on the f32 error (conversion,
/// dot-product and score rounding, `≈ (2d+9)·2⁻²⁴·‖q_i‖·max‖r‖`) selects every j whose f32
/// score is within a few δ_i of the best; these candidates are rescored with the f64 distance
/// `Σ_c (q_ic − r_jc)²` and the smallest wins, ties to the lowest `j`. Each tile is scanned
/// twice, both times branch-free and vectorised (runtime-dispatched SIMD via `pulp`): once
/// for every query's smallest score in the tile, which fixes its threshold, and once to
/// collect the scores under it; this halved the scan's share of a FAUST-sized search
/// (`benches/nn_bench.rs`: 0.135 → 0.104 s for 6890×6890 rows at d = 100). The true minimiser is
/// always among the candidates, so the result equals a naive f64 search. A query with more
/// than 256 near-tied candidates (or non-finite scores) is settled by a direct f64 scan over
/// all n rows (exact as well, O(n·d) per such query; only degenerate data, e.g. many coincident
/// rows, gets there). Sequential, deterministic; ≈ 2·m·n·d f32 flops.
///
/// `cancel`, when given, is polled before every query block. Returns m indices in `[0, n)`,
/// or `None` when `cancel` said so (never without a poll). Rows containing NaN give an
/// unspecified (but in-range) index.
///
/// Memory beyond the output: f32 copies of `refs` (4·n·d bytes) and an f64 row-major copy
/// (8·n·d bytes), one 256×2048 f32 tile (2 MiB), one query block and ≤ 256 candidates per
/// query of a block; independent of m.
///
/// # Panics
/// If the column counts differ, if `refs` is empty while `queries` is not, or if n > 2³².
pub fn nearest_rows(
    queries: MatRef<'_, f64>,
    refs: MatRef<'_, f64>,
    cancel: Option<&dyn Fn() -> bool>,
) -> Option<Vec<u32>> {
    nearest_impl(queries, refs, None, cancel.unwrap_or(&|| false))
}

/// Width from which [`nearest_rows_hinted`] filters on the leading two thirds of the columns.
pub const PREFIX_MIN_DIM: usize = 32;

/// As [`nearest_rows`], with a guess `hint[i]` (an index into `refs`) for every query, e.g. the
/// previous iteration's answer in ZoomOut. The result is the same as [`nearest_rows`] (exact,
/// ties to the lowest index) whatever the hints; good hints only make it faster.
///
/// Algorithm: the exact f64 distance `U_i = ‖q_i − r_{hint_i}‖²` bounds the nearest distance
/// from above, and the distance over the leading `p` columns bounds every distance from below
/// (`‖q_i − r_j‖² ≥ Σ_{c<p} (q_ic − r_jc)²`). So one f32 GEMM over those `p` columns (two
/// thirds of them once d ≥ [`PREFIX_MIN_DIM`], else all) with the same rigorous rounding bound
/// as [`nearest_rows`] selects the candidates `j` whose partial distance is at most `U_i`,
/// which are then rescored in f64 over all d columns. There is no first pass for the
/// thresholds, since they are known up front. A query whose candidate list fills up rescores
/// it and tightens `U_i` to the best distance found so far; one whose list still overflows (a
/// far hint, or a far nearest neighbour) is searched again by [`nearest_rows`].
///
/// On a ZoomOut sample search of the FAUST pair (2000 × 2000 rows, d = 60, previous iteration's
/// map as hint) about 25 candidates per query survive at p = d/2 and 9 at p = 3d/4; p = 2d/3
/// was the fastest of d/2, 2d/3 and 3d/4, about 20 % under the plain search (4.6–5.7 ms
/// against 5.7–6.1 ms, interleaved). Smaller p keeps too many candidates: rescoring them costs
/// more than the GEMM columns it saves.
///
/// From [`PRUNE_MIN_QUERIES`] queries and [`PRUNE_MIN_REFS`] reference rows on, the search
/// runs by [`nearest_rows_pruned`] instead (ball-tree leaves skipped by the triangle
/// inequality; the same indices): on the real spectral embeddings of `benches/nn_bench.rs`
/// (d = 100, the previous ZoomOut iteration's map as hint) 1.5× faster at 19248 rows and 3.4×
/// at 52565 (10.2 → 3.0 s). [`nearest_rows_blocked`] is the search without pruning.
///
/// `cancel` as in [`nearest_rows`]: `None` is returned only when it fired.
///
/// # Panics
/// As [`nearest_rows`], and if `hint` does not hold one in-range index per query.
pub fn nearest_rows_hinted(
    queries: MatRef<'_, f64>,
    refs: MatRef<'_, f64>,
    hint: &[u32],
    cancel: Option<&dyn Fn() -> bool>,
) -> Option<Vec<u32>> {
    check_hint(hint, queries.nrows(), refs.nrows());
    let cancel = cancel.unwrap_or(&|| false);
    if prune::applies(queries.nrows(), refs.nrows(), refs.ncols()) {
        return prune::search(queries, refs, Some(hint), &PruneOptions::default(), cancel);
    }
    nearest_impl(queries, refs, Some(hint), cancel)
}

/// The blocked brute-force search of [`nearest_rows`] (`hint = None`) and
/// [`nearest_rows_hinted`] (`Some`), without the pruning that [`nearest_rows_hinted`] uses from
/// [`PRUNE_MIN_QUERIES`] queries and [`PRUNE_MIN_REFS`] reference rows on: the same indices,
/// in ≈ 2·m·n·p flops (p the filter columns) whatever the data. Memory and `cancel` as in
/// [`nearest_rows`].
///
/// # Panics
/// As [`nearest_rows_hinted`].
pub fn nearest_rows_blocked(
    queries: MatRef<'_, f64>,
    refs: MatRef<'_, f64>,
    hint: Option<&[u32]>,
    cancel: Option<&dyn Fn() -> bool>,
) -> Option<Vec<u32>> {
    if let Some(h) = hint {
        check_hint(h, queries.nrows(), refs.nrows());
    }
    nearest_impl(queries, refs, hint, cancel.unwrap_or(&|| false))
}

/// Panics unless `hint` holds one index below `n` for each of `m` queries.
fn check_hint(hint: &[u32], m: usize, n: usize) {
    assert_eq!(hint.len(), m, "nearest_rows_hinted: {} hints for {m} queries", hint.len());
    if let Some(&h) = hint.iter().find(|&&h| h as usize >= n) {
        panic!("nearest_rows_hinted: hint {h} out of range ({n} reference rows)");
    }
}

/// Panics unless `queries` and `refs` have the same columns, `refs` has rows when `queries`
/// has, and at most 2³² of them.
fn check_shapes(queries: MatRef<'_, f64>, refs: MatRef<'_, f64>) {
    let (m, n, d) = (queries.nrows(), refs.nrows(), refs.ncols());
    assert_eq!(
        queries.ncols(),
        d,
        "nearest_rows: queries have {} columns, refs {d}",
        queries.ncols()
    );
    assert!(n > 0 || m == 0, "nearest_rows: no reference rows");
    assert!(n <= u32::MAX as usize, "nearest_rows: more than 2^32 reference rows");
}

/// As [`nearest_rows`] (no hints) or [`nearest_rows_hinted`], with
/// the queries split into two halves searched on two threads (the same result: each query's
/// search is independent of the others), stopped together when `cancel` fires or one half
/// gives up. Below 512 queries it runs on this thread only.
///
/// # Panics
/// As the single-threaded searches.
pub fn nearest_rows_two_threads(
    queries: MatRef<'_, f64>,
    refs: MatRef<'_, f64>,
    hint: Option<&[u32]>,
    cancel: &dyn Fn() -> bool,
) -> Option<Vec<u32>> {
    let m = queries.nrows();
    let search = |q: MatRef<'_, f64>, h: Option<&[u32]>, c: &dyn Fn() -> bool| match h {
        Some(h) => nearest_rows_hinted(q, refs, h, Some(c)),
        None => nearest_rows(q, refs, Some(c)),
    };
    if m < 512 {
        return search(queries, hint, cancel);
    }
    let half = m / 2;
    let (h_lo, h_hi) = match hint {
        Some(h) => {
            let (a, b) = h.split_at(half);
            (Some(a), Some(b))
        }
        None => (None, None),
    };
    let (lo, hi) = crate::util::join::join_cancellable(
        cancel,
        |c| search(queries.subrows(0, half), h_lo, c),
        |c| search(queries.subrows(half, m - half), h_hi, c),
        Option::is_none,
    );
    let hi = hi.flatten();
    let mut out = lo?;
    out.extend(hi?);
    Some(out)
}

fn nearest_impl(
    queries: MatRef<'_, f64>,
    refs: MatRef<'_, f64>,
    hint: Option<&[u32]>,
    cancel: &dyn Fn() -> bool,
) -> Option<Vec<u32>> {
    let (m, n, d) = (queries.nrows(), refs.nrows(), refs.ncols());
    check_shapes(queries, refs);
    let mut out = vec![0u32; m];
    if m == 0 {
        return Some(out);
    }
    // Unit row stride (contiguous columns), copying the rare strided view.
    let (mut q_own, mut r_own) = (None, None);
    let queries = unit_row_stride(queries, &mut q_own);
    let refs = unit_row_stride(refs, &mut r_own);
    // Columns of the f32 filter: all of them, or with hints a leading half (a lower bound).
    let p = match hint {
        Some(_) if d >= PREFIX_MIN_DIM => (2 * d).div_ceil(3),
        _ => d,
    };
    let u = f32::EPSILON as f64 / 2.0; // unit roundoff of f32
    let mean: Vec<f64> = (0..p).map(|c| refs.col(c).iter().sum::<f64>() / n as f64).collect();
    let r32 = Mat::<f32>::from_fn(n, p, |j, c| (refs[(j, c)] - mean[c]) as f32);
    let mut norms = vec![0.0f64; n];
    for c in 0..p {
        let col = r32.col_as_slice(c);
        for (nj, &v) in norms.iter_mut().zip(col) {
            *nj += v as f64 * v as f64;
        }
    }
    let r_max = norms.iter().fold(0.0f64, |a, &b| a.max(b)).sqrt() * (1.0 + 4.0 * u);
    let norms32: Vec<f32> = norms.iter().map(|&v| v as f32).collect();
    // Row-major f64 copy of the original rows (all d columns), for rescoring; transposed eight
    // rows at a time, so that the strided writes stay in a few cache lines.
    let mut r_rows = vec![0.0f64; n * d];
    for j0 in (0..n).step_by(8) {
        let j1 = (j0 + 8).min(n);
        for c in 0..d {
            let col = &col_slice(refs, c)[j0..j1];
            for (j, &v) in (j0..j1).zip(col) {
                r_rows[j * d + c] = v;
            }
        }
    }
    let bq = QUERY_BLOCK.min(m);
    let br = REF_BLOCK.min(n);
    let mut tile = Mat::<f32>::zeros(bq, br);
    let mut q32 = Mat::<f32>::zeros(bq, p);
    let mut q_rows = vec![0.0f64; bq * d];
    let mut best = vec![f32::INFINITY; bq];
    let mut thr = vec![f32::INFINITY; bq];
    let mut slack = vec![0.0f32; bq];
    let mut tile_min = vec![f32::INFINITY; bq];
    let arch = pulp::Arch::new();
    let mut qn2_buf = vec![0.0f64; bq];
    // With hints: the best exact distance known per query, and its slack in f64.
    let mut upper = vec![f64::INFINITY; bq];
    let mut slack64 = vec![0.0f64; bq];
    let mut cands: Vec<Vec<(u32, f32)>> = vec![Vec::with_capacity(MAX_CANDIDATES); bq];
    let mut overflow = vec![false; bq];
    let mut fallback: Vec<usize> = Vec::new();
    let hint_thr = hint_threshold;
    for q0 in (0..m).step_by(bq) {
        if cancel() {
            return None;
        }
        let qb = bq.min(m - q0);
        for i0 in (0..qb).step_by(8) {
            let i1 = (i0 + 8).min(qb);
            for c in 0..d {
                let col = &col_slice(queries, c)[q0 + i0..q0 + i1];
                for (i, &v) in (i0..i1).zip(col) {
                    q_rows[i * d + c] = v;
                }
            }
        }
        for c in 0..p {
            let col = &col_slice(queries, c)[q0..q0 + qb];
            let dst = &mut q32.col_as_slice_mut(c)[..qb];
            for (t, &v) in dst.iter_mut().zip(col) {
                *t = (v - mean[c]) as f32;
            }
        }
        let qn2 = &mut qn2_buf[..qb];
        qn2.fill(0.0);
        for c in 0..p {
            for (acc, &v) in qn2.iter_mut().zip(&q32.col_as_slice(c)[..qb]) {
                *acc += v as f64 * v as f64;
            }
        }
        for i in 0..qb {
            slack64[i] = filter_slack(r_max, qn2[i], p);
            slack[i] = slack64[i] as f32;
            best[i] = f32::INFINITY;
            thr[i] = f32::INFINITY;
            cands[i].clear();
            overflow[i] = !slack[i].is_finite();
        }
        if let Some(h) = hint {
            arch.dispatch(HintBounds {
                d,
                q_rows: &q_rows[..qb * d],
                r_rows: &r_rows,
                hint: &h[q0..q0 + qb],
                upper: &mut upper[..qb],
            });
            for i in 0..qb {
                thr[i] = hint_thr(upper[i], qn2[i], slack64[i]);
                overflow[i] |= !thr[i].is_finite();
            }
        }
        for r0 in (0..n).step_by(br) {
            let rb = br.min(n - r0);
            // tile = −2 Q̃_b R̃_bᵀ (f32, over the p filter columns)
            matmul(
                tile.as_mut().submatrix_mut(0, 0, qb, rb),
                Accum::Replace,
                q32.as_ref().subrows(0, qb),
                r32.as_ref().subrows(r0, rb).transpose(),
                -2.0f32,
                Par::Seq,
            );
            if hint.is_none() {
                // Pass 1: the tile's smallest score of every query, branch-free so that it
                // vectorises; then the thresholds are final for this tile.
                let tmin = &mut tile_min[..qb];
                tmin.fill(f32::INFINITY);
                let tile_ref = &tile;
                arch.dispatch(|| {
                    for jj in 0..rb {
                        let nj = norms32[r0 + jj];
                        let col = &tile_ref.col_as_slice(jj)[..qb];
                        for (m, &c) in tmin.iter_mut().zip(col) {
                            let s = nj + c;
                            *m = if s < *m { s } else { *m };
                        }
                    }
                });
                let mut any = false;
                for i in 0..qb {
                    if !overflow[i] && tmin[i] < best[i] {
                        best[i] = tmin[i];
                        thr[i] = tmin[i] + slack[i];
                    }
                    any |= tmin[i] <= thr[i];
                }
                if !any {
                    continue;
                }
            }
            // Pass 2: collect the tile's candidates, `s ≤ thr` (the best and its near-ties).
            // Without hints `thr` stays fixed during the pass: a query whose list overflows is
            // only flagged here, and its threshold set to −∞ afterwards. With hints a full
            // list is rescored, which can only lower the threshold. (The hit count is
            // dispatched per column: a closure around the whole pass was not inlined into
            // pulp's AVX2 context and ran as baseline code, twice as slow.)
            let words = qb.div_ceil(64);
            for jj in 0..rb {
                let j = r0 + jj;
                let nj = norms32[j];
                let col = &tile.col_as_slice(jj)[..qb];
                let thr_b = &thr[..qb];
                // One bit per query of the block: `s ≤ thr`, built branch-free in the SIMD
                // context, so that the scalar work below is proportional to the hits.
                let mut masks = [0u64; QUERY_BLOCK / 64];
                arch.dispatch(|| {
                    for (w, mask) in masks[..words].iter_mut().enumerate() {
                        let lo = w * 64;
                        let hi = (lo + 64).min(qb);
                        let mut bits = 0u64;
                        for (b, (&c, &t)) in col[lo..hi].iter().zip(&thr_b[lo..hi]).enumerate() {
                            bits |= u64::from(nj + c <= t) << b;
                        }
                        *mask = bits;
                    }
                });
                for (w, &mask) in masks[..words].iter().enumerate() {
                    let mut bits = mask;
                    while bits != 0 {
                        let i = w * 64 + bits.trailing_zeros() as usize;
                        bits &= bits - 1;
                        let s = nj + col[i];
                        if overflow[i] || !(s <= thr[i]) {
                            continue;
                        }
                        let list = &mut cands[i];
                        if list.len() == MAX_CANDIDATES {
                            if hint.is_some() {
                                let q = &q_rows[i * d..(i + 1) * d];
                                for &(jc, _) in list.iter() {
                                    let jc = jc as usize;
                                    upper[i] =
                                        upper[i].min(dist2(q, &r_rows[jc * d..(jc + 1) * d]));
                                }
                                thr[i] = hint_thr(upper[i], qn2[i], slack64[i]);
                            }
                            let t = thr[i];
                            list.retain(|&(_, sc)| sc <= t);
                        }
                        if list.len() == MAX_CANDIDATES {
                            overflow[i] = true;
                        } else if s <= thr[i] {
                            list.push((j as u32, s));
                        }
                    }
                }
            }
            if hint.is_none() {
                for (t, &o) in thr[..qb].iter_mut().zip(&overflow[..qb]) {
                    if o {
                        *t = f32::NEG_INFINITY;
                    }
                }
            }
        }
        let mut win = [u32::MAX; QUERY_BLOCK];
        arch.dispatch(Rescore {
            d,
            q_rows: &q_rows[..qb * d],
            r_rows: &r_rows,
            cands: &cands[..qb],
            thr: &thr[..qb],
            skip: &overflow[..qb],
            win: &mut win[..qb],
        });
        for i in 0..qb {
            if win[i] == u32::MAX {
                fallback.push(q0 + i);
            } else {
                out[q0 + i] = win[i];
            }
        }
    }
    // With hints, a query whose filter kept too many candidates (a far hint, or a far nearest
    // neighbour, so that the partial-distance bound is weak) is searched again without hint,
    // over all d columns: the blocked search on that subset of queries.
    if hint.is_some() && !fallback.is_empty() {
        let sub = Mat::<f64>::from_fn(fallback.len(), d, |i, c| queries[(fallback[i], c)]);
        let found = nearest_impl(sub.as_ref(), refs, None, cancel)?;
        for (&i, &j) in fallback.iter().zip(&found) {
            out[i] = j;
        }
        return Some(out);
    }
    // Degenerate queries (more than MAX_CANDIDATES near-ties, non-finite scores): direct f64
    // distances to every reference row, ties to the lowest index.
    let mut q = vec![0.0f64; d];
    for (t, &i) in fallback.iter().enumerate() {
        if t % 64 == 63 && cancel() {
            return None;
        }
        for (c, qc) in q.iter_mut().enumerate() {
            *qc = queries[(i, c)];
        }
        let mut win = (f64::INFINITY, 0u32);
        for j in 0..n {
            let r = &r_rows[j * d..(j + 1) * d];
            let dist = dist2(&q, r);
            if dist < win.0 {
                win = (dist, j as u32);
            }
        }
        out[i] = win.1;
    }
    Some(out)
}

/// The slack of the f32 filter for a query with f32 partial norm² `qn2` (over the `p` filter
/// columns, centred) against references of largest norm `r_max`: `|s̃ − s| ≤ δ = u·(5 R² +
/// (2p + 9) ‖q‖ R)` (u the f32 unit roundoff, [`nearest_rows`]); a threshold test allows 2δ plus
/// the rounding of the threshold itself, so this is 3δ, with margin.
fn filter_slack(r_max: f64, qn2: f64, p: usize) -> f64 {
    let u = f32::EPSILON as f64 / 2.0;
    let delta = 1.25 * u * (5.0 * r_max * r_max + (2.0 * p as f64 + 9.0) * qn2.sqrt() * r_max);
    3.0 * delta
}

/// Score threshold of the f32 filter for a query with exact upper bound `ub` on its nearest
/// distance, f32 partial norm² `qn2` and slack `sl` ([`filter_slack`]): the partial distance is
/// `s + ‖q̃_p‖²`, so `s ≤ ub − ‖q̃_p‖²`, widened by the f32 bound and by the rounding of ‖q̃_p‖²
/// (from f32 values), of ub and of the threshold itself. `+∞` when `ub` is.
fn hint_threshold(ub: f64, qn2: f64, sl: f64) -> f32 {
    let u = f32::EPSILON as f64 / 2.0;
    (ub - qn2 + sl + 8.0 * u * (ub.abs() + qn2)) as f32
}

/// `Σ_c (q_c − r_c)²` in f64 with eight interleaved partial sums, the one distance every exact
/// comparison of this module uses. Plain multiplies and adds in a fixed order, so that the
/// value is the same bit for bit whether it runs as scalar code or in a SIMD context (where
/// the eight sums vectorise), on every CPU.
#[inline(always)]
fn dist2(q: &[f64], r: &[f64]) -> f64 {
    let mut acc = [0.0f64; 8];
    let qc = q.chunks_exact(8);
    let rc = r.chunks_exact(8);
    let (qt, rt) = (qc.remainder(), rc.remainder());
    for (a, b) in qc.zip(rc) {
        for l in 0..8 {
            let t = a[l] - b[l];
            acc[l] += t * t;
        }
    }
    let mut tail = 0.0;
    for (a, b) in qt.iter().zip(rt) {
        tail += (a - b) * (a - b);
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail
}

/// [`dist2`] with explicit SIMD vectors of 8 or 4 lanes (the same eight partial sums, in the
/// same order, so the same value bit for bit); other widths fall back to [`dist2`].
#[inline(always)]
fn dist2_simd<S: pulp::Simd>(simd: S, q: &[f64], r: &[f64]) -> f64 {
    let lanes = S::F64_LANES;
    if lanes != 8 && lanes != 4 {
        return dist2(q, r);
    }
    let n8 = q.len() / 8 * 8;
    let (qh, _) = S::as_simd_f64s(&q[..n8]);
    let (rh, _) = S::as_simd_f64s(&r[..n8]);
    let zero = simd.splat_f64s(0.0);
    let (mut acc0, mut acc1) = (zero, zero);
    if lanes == 8 {
        for (&a, &b) in qh.iter().zip(rh) {
            let t = simd.sub_f64s(a, b);
            acc0 = simd.add_f64s(acc0, simd.mul_f64s(t, t));
        }
    } else {
        for (a, b) in qh.chunks_exact(2).zip(rh.chunks_exact(2)) {
            let t0 = simd.sub_f64s(a[0], b[0]);
            let t1 = simd.sub_f64s(a[1], b[1]);
            acc0 = simd.add_f64s(acc0, simd.mul_f64s(t0, t0));
            acc1 = simd.add_f64s(acc1, simd.mul_f64s(t1, t1));
        }
    }
    let mut acc = [0.0f64; 8];
    {
        let (dst, _) = S::as_mut_simd_f64s(&mut acc);
        dst[0] = acc0;
        if lanes == 4 {
            dst[1] = acc1;
        }
    }
    let mut tail = 0.0;
    for (a, b) in q[n8..].iter().zip(&r[n8..]) {
        tail += (a - b) * (a - b);
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail
}

/// The exact distances of a query block to its hints (`upper[i] = ‖q_i − r_{hint[i]}‖²`), in
/// pulp's SIMD context.
struct HintBounds<'a> {
    d: usize,
    q_rows: &'a [f64],
    r_rows: &'a [f64],
    hint: &'a [u32],
    upper: &'a mut [f64],
}

impl pulp::WithSimd for HintBounds<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) {
        let d = self.d;
        for (i, ub) in self.upper.iter_mut().enumerate() {
            let j = self.hint[i] as usize;
            *ub = dist2_simd(
                simd,
                &self.q_rows[i * d..(i + 1) * d],
                &self.r_rows[j * d..(j + 1) * d],
            );
        }
    }
}

/// f64 rescoring of one query block's candidates, run in pulp's SIMD context (so that
/// [`dist2`] vectorises): for each query `i` that is not `skip`ped, the candidate of smallest
/// distance among those with score `≤ thr[i]`, ties to the lowest index; `u32::MAX` when
/// there is none or the query is skipped.
struct Rescore<'a> {
    d: usize,
    q_rows: &'a [f64],
    r_rows: &'a [f64],
    cands: &'a [Vec<(u32, f32)>],
    thr: &'a [f32],
    skip: &'a [bool],
    win: &'a mut [u32],
}

impl pulp::WithSimd for Rescore<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) {
        let d = self.d;
        for (i, w) in self.win.iter_mut().enumerate() {
            *w = u32::MAX;
            if self.skip[i] || !self.thr[i].is_finite() {
                continue;
            }
            let q = &self.q_rows[i * d..(i + 1) * d];
            let mut best = (f64::INFINITY, u32::MAX);
            for &(j, s) in &self.cands[i] {
                if s > self.thr[i] {
                    continue;
                }
                let r = &self.r_rows[j as usize * d..(j as usize + 1) * d];
                let dist = dist2_simd(simd, q, r);
                if dist < best.0 || (dist == best.0 && j < best.1) {
                    best = (dist, j);
                }
            }
            *w = best.1;
        }
    }
}

/// `a · b` for a (r×p) and b (p×c), sequential.
fn mul(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    let mut out = Mat::<f64>::zeros(a.nrows(), b.ncols());
    matmul(out.as_mut(), Accum::Replace, a, b, 1.0, Par::Seq);
    out
}

/// Checks that the basis has at least `k` columns and returns its first `k`.
fn first_cols<'a>(basis: MatRef<'a, f64>, k: usize, name: &str) -> MatRef<'a, f64> {
    assert!(basis.ncols() >= k, "{name} has {} columns, the map needs {k}", basis.ncols());
    basis.subcols(0, k)
}

/// π_YX from C1 by the standard relation R1 (Ovsjanikov 2012, pyFM default):
/// `π_YX(y) = argmin_x ‖Ψ[y] − (Φ C1ᵀ)[x]‖`.
///
/// * `phi`: n_X×(≥k_X), `psi`: n_Y×(≥k_Y), `c1`: k_Y×k_X (X-coefficients → Y-coefficients).
/// * `cancel`: polled as in [`nearest_rows`].
/// * Returns n_Y indices into X, or `None` when `cancel` fired.
///
/// # Panics
/// If a basis has fewer columns than the map needs.
pub fn pointmap_from_c1(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c1: MatRef<'_, f64>,
    cancel: Option<&dyn Fn() -> bool>,
) -> Option<Vec<u32>> {
    let (ky, kx) = (c1.nrows(), c1.ncols());
    let phi = first_cols(phi, kx, "phi");
    let psi = first_cols(psi, ky, "psi");
    let emb_x = mul(phi, c1.transpose()); // n_X×k_Y
    nearest_rows(psi, emb_x.as_ref(), cancel)
}

/// π_YX from C1 by the adjoint relation R1' (pyFM `use_adj=True`):
/// `π_YX(y) = argmin_x ‖(Ψ C1)[y] − Φ[x]‖`. Follows from `Π_YX Φ ≈ Ψ C1` without assuming C1
/// orthogonal.
///
/// * `phi`: n_X×(≥k_X), `psi`: n_Y×(≥k_Y), `c1`: k_Y×k_X. Returns n_Y indices into X.
///
/// # Panics
/// If a basis has fewer columns than the map needs.
pub fn pointmap_from_c1_adjoint(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c1: MatRef<'_, f64>,
) -> Vec<u32> {
    let (ky, kx) = (c1.nrows(), c1.ncols());
    let phi = first_cols(phi, kx, "phi");
    let psi = first_cols(psi, ky, "psi");
    let emb_y = mul(psi, c1); // n_Y×k_X
    uncancelled(nearest_rows(emb_y.as_ref(), phi, None))
}

/// π_XY from C2 by the standard relation R2: `π_XY(x) = argmin_y ‖Φ[x] − (Ψ C2ᵀ)[y]‖`.
///
/// * `phi`: n_X×(≥k_X), `psi`: n_Y×(≥k_Y), `c2`: k_X×k_Y (Y-coefficients → X-coefficients).
/// * Returns n_X indices into Y.
///
/// # Panics
/// If a basis has fewer columns than the map needs.
pub fn pointmap_from_c2(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c2: MatRef<'_, f64>,
) -> Vec<u32> {
    uncancelled(pointmap_from_c1(psi, phi, c2, None))
}

/// The result of a search without a cancel poll (which always finishes).
fn uncancelled(map: Option<Vec<u32>>) -> Vec<u32> {
    map.expect("a search without a cancel poll always finishes")
}

/// π_XY from C2 by the adjoint relation R2': `π_XY(x) = argmin_y ‖(Φ C2)[x] − Ψ[y]‖`.
///
/// * `phi`: n_X×(≥k_X), `psi`: n_Y×(≥k_Y), `c2`: k_X×k_Y. Returns n_X indices into Y.
///
/// # Panics
/// If a basis has fewer columns than the map needs.
pub fn pointmap_from_c2_adjoint(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c2: MatRef<'_, f64>,
) -> Vec<u32> {
    pointmap_from_c1_adjoint(psi, phi, c2)
}

/// The functional map C1 induced by a point map π_YX: `C1 = Ψᵀ D_Y Φ[π_YX, :]`.
///
/// * `phi`: n_X×k_X, `psi`: n_Y×k_Y (all columns are used), `mass_y`: n_Y lumped masses of Y,
///   `pi_yx`: n_Y indices into X.
/// * Returns C1, k_Y×k_X (X-coefficients → Y-coefficients).
///
/// # Panics
/// If `mass_y` or `pi_yx` is not of length n_Y, or an index of `pi_yx` is ≥ n_X.
pub fn fmap_from_pointmap(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    mass_y: &[f64],
    pi_yx: &[u32],
) -> Mat<f64> {
    let (ny, nx) = (psi.nrows(), phi.nrows());
    assert_eq!(mass_y.len(), ny, "mass_y has {} entries, Y has {ny} vertices", mass_y.len());
    assert_eq!(pi_yx.len(), ny, "pi_yx has {} entries, Y has {ny} vertices", pi_yx.len());
    // D_Y Φ[π, :] (n_Y×k_X), gathered column by column.
    let mut pulled = Mat::<f64>::zeros(ny, phi.ncols());
    for c in 0..phi.ncols() {
        let src = phi.col(c);
        let dst = pulled.col_as_slice_mut(c);
        for (y, (d, &x)) in dst.iter_mut().zip(pi_yx).enumerate() {
            let x = x as usize;
            assert!(x < nx, "pi_yx[{y}] = {x} is out of range (X has {nx} vertices)");
            *d = mass_y[y] * src[x];
        }
    }
    mul(psi.transpose(), pulled.as_ref())
}

/// The functional map C2 induced by a point map π_XY: `C2 = Φᵀ D_X Ψ[π_XY, :]`
/// (the mirror of [`fmap_from_pointmap`]).
///
/// * `phi`: n_X×k_X, `psi`: n_Y×k_Y (all columns are used), `mass_x`: n_X lumped masses of X,
///   `pi_xy`: n_X indices into Y.
/// * Returns C2, k_X×k_Y (Y-coefficients → X-coefficients).
///
/// # Panics
/// If `mass_x` or `pi_xy` is not of length n_X, or an index of `pi_xy` is ≥ n_Y.
pub fn fmap_c2_from_pointmap(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    mass_x: &[f64],
    pi_xy: &[u32],
) -> Mat<f64> {
    fmap_from_pointmap(psi, phi, mass_x, pi_xy)
}

/// Exact nearest neighbours in 3D with a k-d tree (kiddo): for every query, the index of the
/// nearest of `points` (squared Euclidean distance).
///
/// Returns `queries.len()` indices into `points`. Exact; among points at exactly the same
/// distance the tree may return any of them (deterministically for a given input).
///
/// # Panics
/// If `points` is empty while `queries` is not, if there are more than 2³² points, or if a
/// coordinate is not finite.
pub fn nearest_3d(points: &[[f64; 3]], queries: &[[f64; 3]]) -> Vec<u32> {
    use kiddo::{ImmutableKdTree, SquaredEuclidean};
    if queries.is_empty() {
        return Vec::new();
    }
    assert!(!points.is_empty(), "nearest_3d: no points");
    assert!(points.len() <= u32::MAX as usize, "nearest_3d: more than 2^32 points");
    assert!(
        points.iter().chain(queries).all(|p| p.iter().all(|c| c.is_finite())),
        "nearest_3d: non-finite coordinate"
    );
    let tree: ImmutableKdTree<f64, 3> = match ImmutableKdTree::new_from_slice(points) {
        Ok(t) => t,
        Err(e) => panic!("nearest_3d: k-d tree construction failed: {e:?}"),
    };
    queries
        .iter()
        .map(|q| tree.query(q).nearest_one::<SquaredEuclidean<f64>>().execute().item)
        .collect()
}
