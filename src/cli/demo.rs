//! `cfm demo [--out DIR]`: a first run without any data. Generates two shapes with a known
//! correspondence ([`cfm::mesh::synthetic::demo_pair`]), writes them with the truth, matches
//! them with the default pipeline and prints the error against the truth.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use cfm::eval::{self, CurveOptions};
use cfm::mesh::{self, MeshOptions, synthetic};
use cfm::pipeline::{self, MatchOptions};

/// Icosphere subdivisions of the demo shapes: 2562 vertices each.
const LEVELS: u32 = 4;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder for `source.off`, `target.off` and `truth.txt` (created if needed).
    #[arg(long, default_value = "cfm-demo")]
    out: PathBuf,
    /// Seed of the two triangulations' rotations and of the target's vertex order (the shape
    /// itself is fixed).
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

fn write(path: &Path, text: &str) -> Result<(), String> {
    std::fs::write(path, text).map_err(|e| format!("{}: {e}", path.display()))
}

pub fn run(a: Args) -> Result<(), String> {
    // One kernel thread, as `cfm match` by default.
    super::parallelism(1);
    let t = Instant::now();
    let pair = synthetic::demo_pair(LEVELS, a.seed);
    let t_generate = t.elapsed().as_secs_f64();

    std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    let (source_path, target_path, truth_path) =
        (a.out.join("source.off"), a.out.join("target.off"), a.out.join("truth.txt"));
    write(&source_path, &synthetic::off_text(&pair.source))?;
    write(&target_path, &synthetic::off_text(&pair.target))?;
    let mut truth_text = String::with_capacity(12 * pair.truth.len());
    for (y, x) in pair.truth.iter().enumerate() {
        let _ = writeln!(truth_text, "{y} {x}");
    }
    write(&truth_path, &truth_text)?;

    // Read back as `cfm match` reads them, so its result on the files is this one.
    let opts = MeshOptions::default();
    let read = |p: &Path| mesh::read(p, None, &opts).map_err(|e| format!("{}: {e}", p.display()));
    let (src, tgt) = (read(&source_path)?, read(&target_path)?);

    let t = Instant::now();
    let r = pipeline::match_shapes(&src, &tgt, &MatchOptions::default(), None)
        .map_err(|e| e.to_string())?;
    let t_match = t.elapsed().as_secs_f64();

    // The error as `cfm eval` computes it: heat-method geodesics on the source / √area.
    let t = Instant::now();
    let truth: Vec<(usize, usize)> =
        pair.truth.iter().enumerate().map(|(y, &x)| (y, x as usize)).collect();
    let curve = CurveOptions { t_max: 0.25, steps: 101 };
    let ev = eval::evaluate_map(&src, &r.target_to_source, &truth, &curve, &|| false)
        .map_err(|e| e.to_string())?;
    let mean = ev.mean.unwrap_or(f64::NAN);
    let within = ev.errors.iter().filter(|e| e.is_some_and(|e| e <= 0.05)).count() as f64
        / truth.len() as f64;
    let t_eval = t.elapsed().as_secs_f64();

    let dir = a.out.display();
    println!("cfm demo: two shapes with a known correspondence, written to {dir}/");
    println!(
        "  source.off  {} vertices, {} faces: an asymmetric blob with a limb",
        src.n_vertices(),
        src.n_faces()
    );
    println!(
        "  target.off  {} vertices: the same shape on another triangulation, limb bent by 40°, \
         vertices shuffled",
        tgt.n_vertices()
    );
    println!("  truth.txt   one line 'target_vertex source_vertex' per target vertex");
    println!("matched with the default pipeline (as `cfm match`):");
    println!("  mean geodesic error / sqrt(area): {mean:.4}");
    println!("  target vertices within 0.05:      {:.1} %", 100.0 * within);
    println!("  AUC of the error curve on [0, 0.25]: {:.3}", ev.auc);
    println!("  orientation score:                {:.3}", r.diagnostics.orientation);
    let stages: Vec<String> = r.seconds.iter().map(|(s, t)| format!("{s} {t:.2}")).collect();
    println!(
        "seconds: generate {t_generate:.2}, match {t_match:.2} ({}), evaluate {t_eval:.2}",
        stages.join(", ")
    );
    println!("next:");
    println!("  cfm match {dir}/source.off {dir}/target.off > {dir}/map.json");
    println!("  cfm eval {dir}/source.off {dir}/truth.txt {dir}/map.json");
    println!("  cfm serve   # then, in another shell:");
    println!("  curl -F source=@{dir}/source.off -F target=@{dir}/target.off localhost:8080/match");
    Ok(())
}
