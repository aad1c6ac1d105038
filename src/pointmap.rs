//! Point maps from functional maps and back (ALGORITHMS §7.1), and exact nearest neighbours.
//!
//! Conventions (ALGORITHMS §0): `Φ` is n_X×k_X (source X), `Ψ` is n_Y×k_Y (target Y), both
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
//! (sequential, fixed block order).

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

/// Query rows per block of [`nearest_rows`].
pub const QUERY_BLOCK: usize = 256;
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
/// (`examples/nn_bench.rs`: 0.135 → 0.104 s for 6890×6890 rows at d = 100). The true minimiser is
/// always among the candidates, so the result equals a naive f64 search. A query with more
/// than 256 near-tied candidates (or non-finite scores) is settled by a direct f64 scan over
/// all n rows (exact as well, O(n·d) per such query; only degenerate data, e.g. many coincident
/// rows, gets there). Sequential, deterministic; ≈ 2·m·n·d f32 flops.
///
/// Returns m indices in `[0, n)`. Rows containing NaN give an unspecified (but in-range) index.
///
/// Memory beyond the output: f32 copies of `refs` (4·n·d bytes) and an f64 row-major copy
/// (8·n·d bytes), one 256×2048 f32 tile (2 MiB), one query block and ≤ 256 candidates per
/// query of a block; independent of m.
///
/// # Panics
/// If the column counts differ, if `refs` is empty while `queries` is not, or if n > 2³².
pub fn nearest_rows(queries: MatRef<'_, f64>, refs: MatRef<'_, f64>) -> Vec<u32> {
    nearest_rows_cancellable(queries, refs, &|| false).unwrap_or_default()
}

/// As [`nearest_rows`], polling `cancel` before every query block; `None` when cancelled.
pub fn nearest_rows_cancellable(
    queries: MatRef<'_, f64>,
    refs: MatRef<'_, f64>,
    cancel: &dyn Fn() -> bool,
) -> Option<Vec<u32>> {
    let (m, n, d) = (queries.nrows(), refs.nrows(), refs.ncols());
    assert_eq!(
        queries.ncols(),
        d,
        "nearest_rows: queries have {} columns, refs {d}",
        queries.ncols()
    );
    assert!(n > 0 || m == 0, "nearest_rows: no reference rows");
    assert!(n <= u32::MAX as usize, "nearest_rows: more than 2^32 reference rows");
    let mut out = vec![0u32; m];
    if m == 0 {
        return Some(out);
    }
    let u = f32::EPSILON as f64 / 2.0; // unit roundoff of f32
    let mean: Vec<f64> = (0..d).map(|c| refs.col(c).iter().sum::<f64>() / n as f64).collect();
    let r32 = Mat::<f32>::from_fn(n, d, |j, c| (refs[(j, c)] - mean[c]) as f32);
    let mut norms = vec![0.0f64; n];
    for c in 0..d {
        let col = r32.col_as_slice(c);
        for (nj, &v) in norms.iter_mut().zip(col) {
            *nj += v as f64 * v as f64;
        }
    }
    let r_max = norms.iter().fold(0.0f64, |a, &b| a.max(b)).sqrt() * (1.0 + 4.0 * u);
    let norms32: Vec<f32> = norms.iter().map(|&v| v as f32).collect();
    // Row-major f64 copy of the original rows, for rescoring.
    let mut r_rows = vec![0.0f64; n * d];
    for c in 0..d {
        let col = refs.col(c);
        for j in 0..n {
            r_rows[j * d + c] = col[j];
        }
    }
    let bq = QUERY_BLOCK.min(m);
    let br = REF_BLOCK.min(n);
    let mut tile = Mat::<f32>::zeros(bq, br);
    let mut q32 = Mat::<f32>::zeros(bq, d);
    let mut q_rows = vec![0.0f64; bq * d];
    let mut best = vec![f32::INFINITY; bq];
    let mut thr = vec![f32::INFINITY; bq];
    let mut slack = vec![0.0f32; bq];
    let mut tile_min = vec![f32::INFINITY; bq];
    let arch = pulp::Arch::new();
    let mut qn2_buf = vec![0.0f64; bq];
    let mut cands: Vec<Vec<(u32, f32)>> = vec![Vec::with_capacity(MAX_CANDIDATES); bq];
    let mut overflow = vec![false; bq];
    let mut fallback: Vec<usize> = Vec::new();
    for q0 in (0..m).step_by(bq) {
        if cancel() {
            return None;
        }
        let qb = bq.min(m - q0);
        for c in 0..d {
            let col = queries.col(c);
            let dst = q32.col_as_slice_mut(c);
            for i in 0..qb {
                let v = col[q0 + i];
                q_rows[i * d + c] = v;
                dst[i] = (v - mean[c]) as f32;
            }
        }
        let qn2 = &mut qn2_buf[..qb];
        qn2.fill(0.0);
        for c in 0..d {
            for (acc, &v) in qn2.iter_mut().zip(&q32.col_as_slice(c)[..qb]) {
                *acc += v as f64 * v as f64;
            }
        }
        for i in 0..qb {
            let qn = qn2[i].sqrt();
            // |s̃ − s| ≤ δ = u·(5 R² + (2d + 9) ‖q‖ R) (module docs); the threshold test
            // allows 2δ plus the rounding of the threshold itself, so use 3δ, with margin.
            let delta = 1.25 * u * (5.0 * r_max * r_max + (2.0 * d as f64 + 9.0) * qn * r_max);
            slack[i] = (3.0 * delta) as f32;
            best[i] = f32::INFINITY;
            thr[i] = f32::INFINITY;
            cands[i].clear();
            overflow[i] = !slack[i].is_finite();
        }
        for r0 in (0..n).step_by(br) {
            let rb = br.min(n - r0);
            // tile = −2 Q̃_b R̃_bᵀ (f32)
            matmul(
                tile.as_mut().submatrix_mut(0, 0, qb, rb),
                Accum::Replace,
                q32.as_ref().subrows(0, qb),
                r32.as_ref().subrows(r0, rb).transpose(),
                -2.0f32,
                Par::Seq,
            );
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
            // Pass 2: collect the tile's candidates, `s ≤ thr` (the best and its near-ties).
            // `thr` stays fixed during the pass: a query whose list overflows is only flagged
            // here, and its threshold set to −∞ afterwards. (The hit count is dispatched per
            // column: a closure around the whole pass was not inlined into pulp's AVX2 context
            // and ran as baseline code, twice as slow.)
            let thr_b = &thr[..qb];
            for jj in 0..rb {
                let j = r0 + jj;
                let nj = norms32[j];
                let col = &tile.col_as_slice(jj)[..qb];
                let hits: u32 = arch.dispatch(|| {
                    col.iter().zip(thr_b).map(|(&c, &t)| u32::from(nj + c <= t)).sum()
                });
                if hits == 0 {
                    continue;
                }
                for i in 0..qb {
                    let s = nj + col[i];
                    if overflow[i] || !(s <= thr_b[i]) {
                        continue;
                    }
                    let list = &mut cands[i];
                    if list.len() == MAX_CANDIDATES {
                        let t = thr_b[i];
                        list.retain(|&(_, sc)| sc <= t);
                    }
                    if list.len() == MAX_CANDIDATES {
                        overflow[i] = true;
                    } else {
                        list.push((j as u32, s));
                    }
                }
            }
            for (t, &o) in thr[..qb].iter_mut().zip(&overflow[..qb]) {
                if o {
                    *t = f32::NEG_INFINITY;
                }
            }
        }
        for i in 0..qb {
            if overflow[i] || cands[i].is_empty() || !thr[i].is_finite() {
                fallback.push(q0 + i);
                continue;
            }
            let q = &q_rows[i * d..(i + 1) * d];
            let mut win = (f64::INFINITY, u32::MAX);
            for &(j, s) in &cands[i] {
                if s > thr[i] {
                    continue;
                }
                let r = &r_rows[j as usize * d..(j as usize + 1) * d];
                let dist = dist2(q, r);
                if dist < win.0 || (dist == win.0 && j < win.1) {
                    win = (dist, j);
                }
            }
            if win.1 == u32::MAX {
                fallback.push(q0 + i);
            } else {
                out[q0 + i] = win.1;
            }
        }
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

/// `Σ_c (q_c − r_c)²` in f64, with eight interleaved partial sums (so that it vectorises);
/// the one distance every exact comparison of this module uses.
#[inline]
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
/// * Returns n_Y indices into X.
///
/// # Panics
/// If a basis has fewer columns than the map needs.
pub fn pointmap_from_c1(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c1: MatRef<'_, f64>,
) -> Vec<u32> {
    pointmap_from_c1_cancellable(phi, psi, c1, &|| false).unwrap_or_default()
}

/// As [`pointmap_from_c1`], polling `cancel`; `None` when cancelled.
pub fn pointmap_from_c1_cancellable(
    phi: MatRef<'_, f64>,
    psi: MatRef<'_, f64>,
    c1: MatRef<'_, f64>,
    cancel: &dyn Fn() -> bool,
) -> Option<Vec<u32>> {
    let (ky, kx) = (c1.nrows(), c1.ncols());
    let phi = first_cols(phi, kx, "phi");
    let psi = first_cols(psi, ky, "psi");
    let emb_x = mul(phi, c1.transpose()); // n_X×k_Y
    nearest_rows_cancellable(psi, emb_x.as_ref(), cancel)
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
    nearest_rows(emb_y.as_ref(), phi)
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
    pointmap_from_c1(psi, phi, c2)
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
