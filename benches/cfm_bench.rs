//! Time and accuracy of the CFM solve ([`cfm::fmap::coupled::cfm`]) against its iteration
//! budget, on a synthetic problem with a known map (the figures behind `MatchOptions`'s
//! `cfm.optim.max_iter`; recorded in bench/MATCH.md).
//!
//! ```text
//! cargo bench --bench cfm_bench -- [K] [Q] [OUTLIERS] [REPEATS] [BUDGETS]
//! ```
//! Defaults: K = 100, Q = 100, OUTLIERS = 10, REPEATS = 3, BUDGETS = 10,25,40,80,160,320,1000.
//!
//! Problem: C* is k×k orthogonal and block diagonal (blocks of sizes 1, 1, 2, 3, 4, …, each a
//! random rotation, the structure of an isometry's map between eigenbases with growing
//! eigenvalue multiplicity/mixing); A is k×q with unit columns; B = C* A + Gaussian noise
//! (σ = 0.05/√k per entry), and OUTLIERS columns of B replaced by random unit vectors.
//! For each budget (NCG `max_iter`, one stage, default CFM options otherwise) it prints the
//! best-of-REPEATS wall time of `cfm()` (one thread), the iterations and evaluations used, the
//! energy, `‖C1 − C*‖_F / ‖C*‖_F`, `‖C2 − C*ᵀ‖_F / ‖C*‖_F`, and the coupling residual.

use std::time::Instant;

use cfm::fmap::coupled::{CfmOptions, cfm};
use cfm::util::rng::SplitMix64;
use faer::Mat;

fn gauss(rng: &mut SplitMix64) -> f64 {
    let u1 = (0.5 * (rng.next_signed() + 1.0)).max(1e-300);
    let u2 = 0.5 * (rng.next_signed() + 1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A random s×s orthogonal matrix (Gram–Schmidt of a Gaussian matrix).
fn rotation(s: usize, rng: &mut SplitMix64) -> Mat<f64> {
    let mut g = Mat::from_fn(s, s, |_, _| gauss(rng));
    for j in 0..s {
        for p in 0..j {
            let d: f64 = (0..s).map(|i| g[(i, j)] * g[(i, p)]).sum();
            for i in 0..s {
                g[(i, j)] -= d * g[(i, p)];
            }
        }
        let n = (0..s).map(|i| g[(i, j)].powi(2)).sum::<f64>().sqrt();
        for i in 0..s {
            g[(i, j)] /= n;
        }
    }
    g
}

fn fro(m: &Mat<f64>) -> f64 {
    let mut s = 0.0;
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            s += m[(i, j)] * m[(i, j)];
        }
    }
    s.sqrt()
}

fn arg<T: std::str::FromStr>(args: &[String], i: usize, default: T) -> T {
    args.get(i).and_then(|s| s.parse().ok()).unwrap_or(default)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    let k: usize = arg(&args, 0, 100);
    let q: usize = arg(&args, 1, 100);
    let outliers: usize = arg(&args, 2, 10);
    let repeats: usize = arg(&args, 3, 3).max(1);
    let budgets: Vec<usize> = args
        .get(4)
        .map(|s| s.split(',').filter_map(|t| t.parse().ok()).collect())
        .unwrap_or_else(|| vec![10, 25, 40, 80, 160, 320, 1000]);
    faer::set_global_parallelism(faer::Par::Seq);

    let mut rng = SplitMix64::new(2016);
    let mut c_star = Mat::<f64>::zeros(k, k);
    let (mut start, mut size) = (0usize, 1usize);
    while start < k {
        let s = size.min(k - start);
        let r = rotation(s, &mut rng);
        for j in 0..s {
            for i in 0..s {
                c_star[(start + i, start + j)] = r[(i, j)];
            }
        }
        start += s;
        if start > 1 {
            size += 1;
        }
    }
    let mut a = Mat::from_fn(k, q, |_, _| gauss(&mut rng));
    for j in 0..q {
        let n = (0..k).map(|i| a[(i, j)].powi(2)).sum::<f64>().sqrt();
        for i in 0..k {
            a[(i, j)] /= n;
        }
    }
    let mut b: Mat<f64> = &c_star * &a;
    let sigma = 0.05 / (k as f64).sqrt();
    for j in 0..q {
        for i in 0..k {
            b[(i, j)] += sigma * gauss(&mut rng);
        }
    }
    for t in 0..outliers.min(q) {
        let col = q - 1 - t * (q / outliers.max(1)).max(1);
        let v: Vec<f64> = (0..k).map(|_| gauss(&mut rng)).collect();
        let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        for i in 0..k {
            b[(i, col)] = v[i] / n;
        }
    }
    let norm = fro(&c_star);
    println!("CFM solve, k = {k}, q = {q}, {outliers} outlier columns, best of {repeats}");
    println!(
        "{:>8} {:>9} {:>6} {:>6} {:>12} {:>10} {:>10} {:>10}",
        "max_iter", "seconds", "iters", "evals", "energy", "err C1", "err C2", "‖C2C1−I‖"
    );
    for &budget in &budgets {
        let mut opts = CfmOptions::default();
        opts.optim.max_iter = budget;
        let mut best = f64::INFINITY;
        let mut last = None;
        for _ in 0..repeats {
            let t = Instant::now();
            let r = match cfm(a.as_ref(), b.as_ref(), &opts, &|| false) {
                Ok(r) => r,
                Err(e) => {
                    eprintln!("cfm failed: {e}");
                    std::process::exit(1);
                }
            };
            best = best.min(t.elapsed().as_secs_f64());
            last = Some(r);
        }
        let Some(r) = last else { continue };
        let e1 = fro(&(&r.c1 - &c_star)) / norm;
        let e2 = fro(&(&r.c2 - c_star.transpose())) / norm;
        println!(
            "{budget:>8} {best:>9.4} {:>6} {:>6} {:>12.6} {e1:>10.4} {e2:>10.4} {:>10.4}",
            r.iterations, r.evaluations, r.objective, r.coupling_residual
        );
    }
}
