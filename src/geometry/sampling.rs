//! Vertex samples: farthest-point sampling under any distance (Euclidean in 3D for the
//! ZoomOut samples, geodesic for the experiments' landmarks), an order-independent start for
//! it, and seeded uniform subsets.

use crate::util::rng::SplitMix64;

/// Farthest-point sampling under any distance: starts at `first`, then repeatedly adds the
/// vertex whose distance to the chosen set is largest (lowest index on ties). `dist(v)` returns
/// the distances from vertex `v` to all `n` vertices (any monotone function of a distance
/// gives the same samples, e.g. the squared Euclidean distance). Vertices at infinite distance
/// (other components) are taken before any component gets a second sample. Returns `q`
/// distinct vertices in the order chosen; an error of `dist` is passed on.
///
/// # Panics
/// If `q > n`, if `first ≥ n` while `q > 0`, or if `dist` returns a vector whose length is not
/// `n`.
pub fn farthest_points<E>(
    n: usize,
    q: usize,
    first: usize,
    mut dist: impl FnMut(usize) -> Result<Vec<f64>, E>,
) -> Result<Vec<usize>, E> {
    assert!(q <= n, "farthest_points: {q} samples of {n} vertices");
    if q == 0 {
        return Ok(Vec::new());
    }
    assert!(first < n, "farthest_points: first = {first} out of range ({n} vertices)");
    let mut chosen = Vec::with_capacity(q);
    chosen.push(first);
    let mut taken = vec![false; n];
    taken[first] = true;
    let mut mind = vec![f64::INFINITY; n];
    while chosen.len() < q {
        let d = dist(chosen[chosen.len() - 1])?;
        assert_eq!(d.len(), n, "farthest_points: distance row of the wrong length");
        for (m, &x) in mind.iter_mut().zip(&d) {
            if x < *m {
                *m = x;
            }
        }
        let mut best = usize::MAX;
        for v in 0..n {
            if !taken[v] && (best == usize::MAX || mind[v] > mind[best]) {
                best = v;
            }
        }
        taken[best] = true;
        chosen.push(best);
    }
    Ok(chosen)
}

/// Euclidean farthest-point sampling of `points` ([`farthest_points`] under the squared
/// distance in 3D): `min(count, points.len())` distinct indices in the order chosen, starting
/// at `first`. O(count · |points|).
///
/// # Panics
/// If `first` is out of range while `count > 0`.
pub fn euclidean_farthest_points(points: &[[f64; 3]], count: usize, first: usize) -> Vec<u32> {
    let n = points.len();
    let count = count.min(n);
    if count == 0 {
        return Vec::new();
    }
    assert!(first < n, "farthest_points: first = {first} out of range ({n} vertices)");
    // [`farthest_points`] with the distance row, the running minimum and the arg-max fused
    // into one pass per sample (the same samples: the same squared distances, the first
    // untaken vertex of largest minimum distance).
    let mut chosen = Vec::with_capacity(count);
    chosen.push(first as u32);
    let mut taken = vec![false; n];
    taken[first] = true;
    let mut mind = vec![f64::INFINITY; n];
    let mut last = first;
    while chosen.len() < count {
        let c = points[last];
        let (mut best, mut best_d) = (usize::MAX, f64::NEG_INFINITY);
        for (v, (p, m)) in points.iter().zip(mind.iter_mut()).enumerate() {
            let d = (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2);
            if d < *m {
                *m = d;
            }
            if *m > best_d && !taken[v] {
                best = v;
                best_d = *m;
            }
        }
        if best == usize::MAX {
            // Every untaken vertex is at distance NaN (not finite input): the first of them.
            best = taken.iter().position(|&t| !t).expect("count <= n leaves a vertex");
        }
        taken[best] = true;
        chosen.push(best as u32);
        last = best;
    }
    chosen
}

/// The vertex farthest from the vertices' centroid (ties → lowest index; 0 for an empty
/// list): a start for [`euclidean_farthest_points`] that does not depend on the vertex order, a
/// rigid motion or a uniform scale (up to exact ties and rounding).
pub fn farthest_from_centroid(points: &[[f64; 3]]) -> usize {
    let n = points.len().max(1) as f64;
    let mut c = [0.0; 3];
    for p in points {
        for d in 0..3 {
            c[d] += p[d] / n;
        }
    }
    let mut best = (f64::NEG_INFINITY, 0usize);
    for (i, p) in points.iter().enumerate() {
        let e = (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2);
        if e > best.0 {
            best = (e, i);
        }
    }
    best.1
}

/// A uniform random subset of `min(count, n)` distinct indices in `[0, n)`, drawn with a
/// seeded SplitMix64 (partial Fisher–Yates), in draw order. Deterministic for a given seed.
pub fn random_sample(n: usize, count: usize, seed: u64) -> Vec<u32> {
    let count = count.min(n);
    let mut idx: Vec<u32> = (0..n as u32).collect();
    let mut rng = SplitMix64::new(seed);
    for i in 0..count {
        let j = i + (rng.next_u64() % (n - i) as u64) as usize;
        idx.swap(i, j);
    }
    idx.truncate(count);
    idx
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fused Euclidean sampler picks what the generic one picks under the squared
    /// distance, ties (duplicated points, a regular grid) included.
    #[test]
    fn fused_euclidean_sampling_equals_the_generic_one() {
        let mut rng = SplitMix64::new(5);
        let mut pts: Vec<[f64; 3]> =
            (0..500).map(|_| [rng.next_signed(), rng.next_signed(), rng.next_signed()]).collect();
        pts.extend_from_within(100..200);
        pts.extend((0..125).map(|i| [(i % 5) as f64, (i / 5 % 5) as f64, (i / 25) as f64]));
        for first in [0, 17, 650] {
            let fused = euclidean_farthest_points(&pts, 400, first);
            let generic = farthest_points(pts.len(), 400, first, |v| {
                let c = pts[v];
                Ok::<_, ()>(
                    pts.iter()
                        .map(|p| {
                            (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)
                        })
                        .collect(),
                )
            })
            .unwrap();
            let generic: Vec<u32> = generic.into_iter().map(|v| v as u32).collect();
            assert_eq!(fused, generic, "first = {first}");
        }
        // All points: every vertex once.
        let all = euclidean_farthest_points(&pts, pts.len() + 5, 3);
        let mut sorted = all.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..pts.len() as u32).collect::<Vec<_>>());
    }
}
