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
/// at `first`.
///
/// The points are grouped into boxes of at most [`FPS_BOX`] by median splits along the
/// longest side. A new sample `c` can only lower the running minimum distance of the points of
/// a box if the box comes closer to `c` than the box's largest running minimum, so the other
/// boxes are skipped; once the samples cover the surface most boxes are. The distances, the
/// minima and the choice (the untaken vertex of largest minimum distance, lowest index on
/// ties) are those of the plain O(count · |points|) scan, which non-finite coordinates fall
/// back to.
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
    if points.iter().any(|p| p.iter().any(|x| !x.is_finite())) {
        return fps_scan(points, count, first);
    }
    let mut boxes = FpsBoxes::new(points);
    let mut chosen = Vec::with_capacity(count);
    chosen.push(first as u32);
    let mut taken = vec![false; n];
    taken[first] = true;
    let mut last = first;
    while chosen.len() < count {
        let best = boxes.add_sample(points[last], &taken);
        taken[best] = true;
        chosen.push(best as u32);
        last = best;
    }
    chosen
}

/// Points per box of [`euclidean_farthest_points`] (at most).
pub const FPS_BOX: usize = 64;

/// The boxes of [`euclidean_farthest_points`]: the points in box order, each box's range, its
/// bounding box, the largest running minimum of its points and its best untaken point.
struct FpsBoxes {
    /// Vertex indices in box order.
    order: Vec<u32>,
    /// Coordinates in box order.
    xyz: Vec<[f64; 3]>,
    /// Running minimum squared distance to the samples, in box order.
    mind: Vec<f64>,
    boxes: Vec<FpsBox>,
}

struct FpsBox {
    range: std::ops::Range<usize>,
    lo: [f64; 3],
    hi: [f64; 3],
    /// Largest `mind` in the box (taken points included).
    max: f64,
    /// The untaken point of largest `mind` (lowest vertex index on ties) and its `mind`;
    /// `None` when every point is taken.
    best: Option<(u32, f64)>,
}

impl FpsBoxes {
    fn new(points: &[[f64; 3]]) -> Self {
        let mut order: Vec<u32> = (0..points.len() as u32).collect();
        let mut ranges = Vec::new();
        split_boxes(points, &mut order, 0, &mut ranges);
        let xyz: Vec<[f64; 3]> = order.iter().map(|&v| points[v as usize]).collect();
        let boxes = ranges
            .into_iter()
            .map(|range| {
                let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
                for p in &xyz[range.clone()] {
                    for d in 0..3 {
                        lo[d] = lo[d].min(p[d]);
                        hi[d] = hi[d].max(p[d]);
                    }
                }
                FpsBox { range, lo, hi, max: f64::INFINITY, best: None }
            })
            .collect();
        let mind = vec![f64::INFINITY; points.len()];
        Self { order, xyz, mind, boxes }
    }

    /// Lowers the running minima by the sample at `c` and returns the next sample: the untaken
    /// vertex of largest minimum (lowest index on ties).
    fn add_sample(&mut self, c: [f64; 3], taken: &[bool]) -> usize {
        for b in &mut self.boxes {
            // The squared distance from c to the box, a lower bound of the distance to any of
            // its points, less a margin for the rounding of both (relative 1e-12): no point of
            // a box that passes the test can get a smaller minimum.
            let mut gap = 0.0;
            for d in 0..3 {
                let g = (b.lo[d] - c[d]).max(c[d] - b.hi[d]).max(0.0);
                gap += g * g;
            }
            if gap * (1.0 - 1e-12) >= b.max {
                continue;
            }
            let (mut max, mut best) = (f64::NEG_INFINITY, None::<(u32, f64)>);
            for i in b.range.clone() {
                let p = self.xyz[i];
                let dist = (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2);
                let m = &mut self.mind[i];
                if dist < *m {
                    *m = dist;
                }
                max = max.max(*m);
                let v = self.order[i];
                if !taken[v as usize] && better(*m, v, best) {
                    best = Some((v, *m));
                }
            }
            b.max = max;
            b.best = best;
        }
        let mut best = None::<(u32, f64)>;
        for b in &mut self.boxes {
            // A box skipped since its best point was taken (only possible when its largest
            // minimum is 0, i.e. coincident points) finds its best untaken point again.
            if b.best.is_some_and(|(v, _)| taken[v as usize]) {
                b.best = None;
                for i in b.range.clone() {
                    let v = self.order[i];
                    if !taken[v as usize] && better(self.mind[i], v, b.best) {
                        b.best = Some((v, self.mind[i]));
                    }
                }
            }
            if let Some((v, m)) = b.best
                && better(m, v, best)
            {
                best = Some((v, m));
            }
        }
        best.map(|(v, _)| v as usize).expect("count <= n leaves an untaken vertex")
    }
}

/// Whether a point (minimum `m`, vertex `v`) beats `best`: a larger minimum, or the same one
/// at a lower vertex index.
fn better(m: f64, v: u32, best: Option<(u32, f64)>) -> bool {
    match best {
        None => true,
        Some((bv, bm)) => m > bm || (m == bm && v < bv),
    }
}

/// Splits `order[..]` (indices into `points`, starting at `offset` in the whole order) at the
/// median of the longest side until every part has at most [`FPS_BOX`] points, and appends
/// the parts' ranges.
fn split_boxes(
    points: &[[f64; 3]],
    order: &mut [u32],
    offset: usize,
    ranges: &mut Vec<std::ops::Range<usize>>,
) {
    if order.len() <= FPS_BOX {
        ranges.push(offset..offset + order.len());
        return;
    }
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for &v in order.iter() {
        let p = points[v as usize];
        for d in 0..3 {
            lo[d] = lo[d].min(p[d]);
            hi[d] = hi[d].max(p[d]);
        }
    }
    let axis = (0..3).max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b]))).unwrap_or(0);
    let mid = order.len() / 2;
    order.select_nth_unstable_by(mid, |&a, &b| {
        points[a as usize][axis].total_cmp(&points[b as usize][axis]).then(a.cmp(&b))
    });
    let (left, right) = order.split_at_mut(mid);
    split_boxes(points, left, offset, ranges);
    split_boxes(points, right, offset + mid, ranges);
}

/// The plain scan of [`euclidean_farthest_points`]: the distance row, the running minimum and
/// the arg-max fused into one pass per sample.
fn fps_scan(points: &[[f64; 3]], count: usize, first: usize) -> Vec<u32> {
    let n = points.len();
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
        // The boxed sampler against the plain scan, on a surface (a bumpy sphere of 6000
        // points, 2000 samples as the pipeline draws them) and on integer points full of ties
        // and coincident copies; non-finite coordinates take the scan.
        let sphere: Vec<[f64; 3]> = (0..6000)
            .map(|_| {
                let v = [rng.next_signed(), rng.next_signed(), rng.next_signed()];
                let r = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-9);
                let bump = 1.0 + 0.2 * (5.0 * v[0] / r).sin();
                [bump * v[0] / r, bump * v[1] / r, 0.5 * bump * v[2] / r]
            })
            .collect();
        let mut ties: Vec<[f64; 3]> =
            (0..1000).map(|i| [(i % 10) as f64, (i / 10 % 10) as f64, (i / 100) as f64]).collect();
        ties.extend_from_within(0..500);
        for (name, p, q) in [("sphere", &sphere, 2000), ("ties", &ties, 1500), ("mixed", &pts, 725)]
        {
            for first in [0, 1, p.len() / 3] {
                assert_eq!(
                    euclidean_farthest_points(p, q, first),
                    fps_scan(p, q, first),
                    "{name}, first = {first}"
                );
            }
        }
        let mut odd = sphere[..300].to_vec();
        odd[7] = [f64::NAN, 0.0, 0.0];
        assert_eq!(euclidean_farthest_points(&odd, 100, 0), fps_scan(&odd, 100, 0));
        // All points: every vertex once.
        let all = euclidean_farthest_points(&pts, pts.len() + 5, 3);
        let mut sorted = all.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..pts.len() as u32).collect::<Vec<_>>());
    }
}
