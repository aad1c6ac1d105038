//! `cfm bench shot MESH`: SHOT timing on a mesh (optionally midpoint-subdivided), best of N.

use std::path::PathBuf;
use std::time::Instant;

use cfm::descriptors::shot::{self, ShotOptions};
use cfm::mesh::{self, MeshOptions, TriMesh};
use serde_json::json;

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    which: Which,
}

#[derive(Debug, clap::Subcommand)]
enum Which {
    /// SHOT descriptors of every vertex: prints one JSON object with the timings.
    Shot(ShotArgs),
}

#[derive(Debug, clap::Args)]
pub struct ShotArgs {
    /// Mesh (OFF, PLY or OBJ).
    mesh: PathBuf,
    /// Midpoint subdivisions (each ≈ 4× the vertices) before timing.
    #[arg(long, default_value_t = 0)]
    subdivide: u32,
    /// Cosine bins nb (32·(nb + 1) columns).
    #[arg(long, default_value_t = 10)]
    bins: usize,
    /// Support radius relative to √area.
    #[arg(long, default_value_t = 0.05)]
    radius: f64,
    /// Timed repetitions (the best is reported).
    #[arg(long, default_value_t = 5)]
    repeat: usize,
    /// Threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
}

pub fn run(a: BenchArgs) -> Result<(), String> {
    match a.which {
        Which::Shot(s) => run_shot(s),
    }
}

fn run_shot(a: ShotArgs) -> Result<(), String> {
    let mopts = MeshOptions::default();
    let mut m =
        mesh::read(&a.mesh, None, &mopts).map_err(|e| format!("{}: {e}", a.mesh.display()))?;
    for _ in 0..a.subdivide {
        let (v, f) = cfm::mesh::synthetic::subdivide(m.vertices(), m.faces());
        m = TriMesh::try_new(v, f, &mopts).map_err(|e| format!("subdivided mesh: {e}"))?;
    }
    let opts = ShotOptions {
        bins: a.bins,
        radius_rel: a.radius,
        threads: a.threads,
        ..Default::default()
    };
    let mut times = Vec::new();
    for _ in 0..a.repeat.max(1) {
        let t = Instant::now();
        let d = shot::shot(&m, &opts).map_err(|e| e.to_string())?;
        times.push(t.elapsed().as_secs_f64());
        std::hint::black_box(&d);
    }
    let best = times.iter().copied().fold(f64::INFINITY, f64::min);
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let out = json!({
        "mesh": a.mesh.display().to_string(),
        "subdivide": a.subdivide,
        "n_vertices": m.n_vertices(),
        "n_faces": m.n_faces(),
        "bins": a.bins,
        "q": opts.len(),
        "radius_rel": a.radius,
        "threads": a.threads,
        "seconds": times,
        "seconds_best": best,
        "loadavg": load.trim(),
    });
    println!("{out}");
    Ok(())
}
