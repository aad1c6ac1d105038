//! Times the stages of a warm start from the persistent basis store.
//!
//! `cargo bench --bench store_bench -- FILE.basis [REPEATS]` reads one entry written
//! by `cfm serve --cache-dir` (its name carries the key) and reports, best of REPEATS: the
//! file read, the whole `decode` (checksum + parse + copy) and `BasisStore::get`.

use std::time::Instant;

use cfm::mesh::MeshId;
use cfm::spectral::laplacian::{BasisKey, MassKind};
use cfm::spectral::store::{BasisStore, decode};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    let Some(path) = args.first().map(std::path::PathBuf::from) else {
        // A bare `cargo bench` runs every bench: without a store entry there is nothing to time.
        eprintln!("usage: store_bench FILE.basis [REPEATS]");
        std::process::exit(0);
    };
    let reps: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(20);
    let name = path.file_name().and_then(|s| s.to_str()).unwrap_or_default().to_string();
    let mut parts = name.trim_end_matches(".basis").split('-');
    let mesh: MeshId = parts.next().unwrap_or_default().parse().expect("mesh id in file name");
    let mass = match parts.next() {
        Some("voronoi") => MassKind::Voronoi,
        _ => MassKind::Lumped,
    };
    let mollify = parts.next() == Some("1");
    let key = BasisKey { mesh, mass, mollify };
    let store = BasisStore::open(path.parent().expect("file in a directory")).expect("store");
    let (mut read, mut dec, mut get) = (f64::MAX, f64::MAX, f64::MAX);
    let mut k = 0;
    for _ in 0..reps {
        let t = Instant::now();
        let bytes = std::fs::read(&path).expect("read");
        read = read.min(t.elapsed().as_secs_f64());
        let t = Instant::now();
        let b = decode(&bytes, &key).expect("decode");
        dec = dec.min(t.elapsed().as_secs_f64());
        drop(b);
        let t = Instant::now();
        let b = store.get(&key, 100).expect("get");
        get = get.min(t.elapsed().as_secs_f64());
        k = b.k();
    }
    let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    println!(
        "{name}: {size} bytes, k = {k}; best of {reps}: read {:.2} ms, decode {:.2} ms, get {:.2} ms",
        read * 1e3,
        dec * 1e3,
        get * 1e3
    );
}
