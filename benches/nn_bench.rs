//! Times `pointmap::nearest_rows` on spectral-embedding-like data: `cargo bench --bench
//! nn_bench -- [N] [D] [REPEAT]` (default 6890 100 5). The reference rows are
//! smooth functions of a random point on a torus (a 2-manifold in R^D, as spectral embeddings
//! are) and the queries are the same points perturbed, in a different order. Prints the best
//! seconds and a checksum of the indices, for the plain search and for
//! `pointmap::nearest_rows_hinted` given the plain answer as hint; then, with that hint and
//! with the hint shifted by one row (a close but wrong hint), the blocked brute-force hinted
//! search (`nearest_rows_blocked`) against the pruned one (`nearest_rows_pruned`).
//!
//! `cargo bench --bench nn_bench -- real SOURCE TARGET MATCH.json [REPEAT]` times the searches
//! of the pipeline's last full-resolution ZoomOut iteration on real spectral embeddings: the
//! unit-area bases (k = 100) of the two meshes, C1 (k×k) from the `c1` of a `cfm match` output
//! of that pair, π_a = R1(C1) (hinted by the output's `target_to_source`), C1' induced by π_a,
//! and then R1(C1') hinted by π_a (queries Ψ, references Φ C1'ᵀ), the converse search (queries
//! Φ C1'ᵀ, references Ψ) hinted by the output's `source_to_target`, and both without hints;
//! each by the blocked search and by the pruned one.
//!
//! The environment variables `NN_LEAF` and `NN_BLOCK` override the pruned search's leaf and
//! block sizes (`PruneOptions`).
use cfm::pointmap::{
    PruneOptions, fmap_from_pointmap, nearest_rows, nearest_rows_blocked, nearest_rows_hinted,
    nearest_rows_pruned,
};
use faer::{Mat, MatRef};
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    if args.first().map(String::as_str) == Some("real") {
        return real(&args[1..]);
    }
    let args: Vec<usize> = args.iter().map(|a| a.parse().expect("integer")).collect();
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
    let shifted: Vec<u32> = plain.iter().map(|&j| (j + 1) % n as u32).collect();
    let (q, r) = (queries.as_ref(), refs.as_ref());
    compare("synthetic exact hint", q, r, Some(&plain), &plain, repeat);
    compare("synthetic shifted hint", q, r, Some(&shifted), &plain, repeat);
}

/// The pruned search's sizes, from `NN_LEAF` / `NN_BLOCK` when set.
fn prune_options() -> PruneOptions {
    let var = |name: &str| std::env::var(name).ok().map(|v| v.parse().expect("integer"));
    let def = PruneOptions::default();
    PruneOptions {
        leaf: var("NN_LEAF").unwrap_or(def.leaf),
        block: var("NN_BLOCK").unwrap_or(def.block),
    }
}

/// Best of `repeat` runs of `f`, in seconds, and its last result.
fn time<T>(repeat: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut best = f64::INFINITY;
    let mut out = None;
    for _ in 0..repeat.max(1) {
        let t = Instant::now();
        let v = f();
        best = best.min(t.elapsed().as_secs_f64());
        out = Some(v);
    }
    (best, out.expect("one run"))
}

/// Times the blocked and the pruned search (interleaved, best of `repeat` each) and checks
/// both against `want`.
fn compare(
    label: &str,
    q: MatRef<'_, f64>,
    r: MatRef<'_, f64>,
    hint: Option<&[u32]>,
    want: &[u32],
    repeat: usize,
) {
    let opts = prune_options();
    let (mut t_old, mut t_new) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..repeat.max(1) {
        let (t, got) = time(1, || nearest_rows_blocked(q, r, hint, None).unwrap());
        assert_eq!(got, want, "{label}: blocked search differs");
        t_old = t_old.min(t);
        let (t, got) = time(1, || nearest_rows_pruned(q, r, hint, &opts, None).unwrap());
        assert_eq!(got, want, "{label}: pruned search differs");
        t_new = t_new.min(t);
    }
    let agree = hint.map_or(0.0, |h| {
        h.iter().zip(want).filter(|(a, b)| a == b).count() as f64 / want.len() as f64
    });
    println!(
        "{label}: m {} n {} d {} hint agreement {:.3}: blocked {t_old:.4} s, pruned {t_new:.4} s \
         (leaf {} block {}), speedup {:.2}",
        q.nrows(),
        r.nrows(),
        q.ncols(),
        agree,
        opts.leaf,
        opts.block,
        t_old / t_new
    );
}

/// The `real` mode (module docs).
fn real(args: &[String]) {
    use cfm::mesh::{MeshOptions, read};
    use cfm::spectral::UnitAreaBasis;
    let [src, tgt, json] = [0, 1, 2].map(|i| args.get(i).expect("real SOURCE TARGET MATCH.json"));
    let repeat: usize = args.get(3).map_or(3, |a| a.parse().expect("integer"));
    let k = 100;
    let unit = |path: &str| {
        let mesh = read(std::path::Path::new(path), None, &MeshOptions::default()).expect("mesh");
        UnitAreaBasis::new(&cfm::pipeline::basis(&mesh, k, "mesh", None).expect("basis"))
    };
    let (ux, uy) = (unit(src), unit(tgt));
    let out: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(json).expect("match output")).expect("JSON");
    let c1 = &out["c1"];
    let (rows, cols) =
        (c1["rows"].as_u64().unwrap() as usize, c1["cols"].as_u64().unwrap() as usize);
    assert_eq!((rows, cols), (k, k), "C1 must be {k}×{k}");
    let data: Vec<f64> =
        c1["data"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let c1 = Mat::<f64>::from_fn(k, k, |i, j| data[i * k + j]);
    let indices = |key: &str| -> Vec<u32> {
        out[key].as_array().unwrap().iter().map(|v| v.as_u64().unwrap() as u32).collect()
    };
    let (t2s, s2t) = (indices("target_to_source"), indices("source_to_target"));
    let (phi, psi) = (ux.eigenvectors.as_ref(), uy.eigenvectors.as_ref());
    let emb: Mat<f64> = phi * c1.transpose();
    let pi_a = nearest_rows_blocked(psi, emb.as_ref(), Some(&t2s), None).unwrap();
    let c1b = fmap_from_pointmap(phi, psi, &uy.mass, &pi_a);
    let emb_b: Mat<f64> = phi * c1b.transpose();
    let (e, p) = (emb_b.as_ref(), psi);
    let want_t2s = nearest_rows_blocked(p, e, Some(&pi_a), None).unwrap();
    let want_s2t = nearest_rows_blocked(e, p, Some(&s2t), None).unwrap();
    compare("real t2s, previous map as hint", p, e, Some(&pi_a), &want_t2s, repeat);
    compare("real s2t, match output as hint", e, p, Some(&s2t), &want_s2t, repeat);
    compare("real t2s, no hint", p, e, None, &want_t2s, repeat.min(2));
}
