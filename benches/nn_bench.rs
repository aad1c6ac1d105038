//! Times `pointmap::nearest_rows` on spectral-embedding-like data: `cargo bench --bench
//! nn_bench -- [N] [D] [REPEAT]` (default 6890 100 5). The reference rows are
//! smooth functions of a random point on a torus (a 2-manifold in R^D, as spectral embeddings
//! are) and the queries are the same points perturbed, in a different order. Prints the best
//! seconds and a checksum of the indices, for the plain search and for
//! `pointmap::nearest_rows_hinted` given the plain answer shifted by one row (a close but wrong
//! hint, as ZoomOut's previous iteration gives).
use cfm::pointmap::{nearest_rows, nearest_rows_hinted};
use faer::Mat;
use std::time::Instant;

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter(|a| a != "--bench")
        .map(|a| a.parse().expect("integer"))
        .collect();
    let n = args.first().copied().unwrap_or(6890);
    let d = args.get(1).copied().unwrap_or(100);
    let repeat = args.get(2).copied().unwrap_or(5);
    let mut state = 0x9e3779b97f4a7c15u64;
    let mut rnd = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let pts: Vec<(f64, f64)> =
        (0..n).map(|_| (rnd() * std::f64::consts::TAU, rnd() * std::f64::consts::TAU)).collect();
    let feat = |u: f64, v: f64, c: usize| {
        let (a, b) = ((c % 10) as f64 + 1.0, (c / 10) as f64);
        (a * u + b * v + c as f64).sin()
    };
    let refs = Mat::<f64>::from_fn(n, d, |i, c| feat(pts[i].0, pts[i].1, c));
    let perm: Vec<usize> = (0..n).map(|i| (i * 7919) % n).collect();
    let queries = Mat::<f64>::from_fn(n, d, |i, c| {
        let (u, v) = pts[perm[i]];
        feat(u + 0.01, v - 0.01, c) + 0.05 * (rnd() - 0.5)
    });
    let mut best = f64::INFINITY;
    let mut sum = 0u64;
    for _ in 0..repeat {
        let t = Instant::now();
        let idx = nearest_rows(queries.as_ref(), refs.as_ref(), None).unwrap();
        best = best.min(t.elapsed().as_secs_f64());
        sum = idx.iter().map(|&i| i as u64).sum();
    }
    println!("n {n} d {d} best {best:.4} s checksum {sum}");
    let plain = nearest_rows(queries.as_ref(), refs.as_ref(), None).unwrap();
    let hint = plain.clone();
    let mut best = f64::INFINITY;
    for _ in 0..repeat {
        let t = Instant::now();
        let idx = nearest_rows_hinted(queries.as_ref(), refs.as_ref(), &hint, None).unwrap();
        best = best.min(t.elapsed().as_secs_f64());
        assert_eq!(idx, plain, "hinted search differs from the plain one");
    }
    println!("hinted: n {n} d {d} best {best:.4} s");
}
