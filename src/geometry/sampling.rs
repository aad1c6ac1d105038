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
    let count = count.min(points.len());
    let far = farthest_points(points.len(), count, first, |v| {
        let c = points[v];
        Ok::<_, std::convert::Infallible>(
            points
                .iter()
                .map(|p| (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2))
                .collect(),
        )
    });
    match far {
        Ok(s) => s.into_iter().map(|v| v as u32).collect(),
        Err(never) => match never {},
    }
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
