//! `cfm spectrum MESH [--k K] [--threads N] [--eigenvectors OUT.npy]`.

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use cfm::mesh::{self, Format, MeshOptions};
use cfm::spectral::laplacian::{Laplacian, LaplacianOptions, MassKind};
use cfm::spectral::{self, EigenOptions, SolverKind};
use serde_json::json;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Mesh file (OFF, PLY or OBJ; the format comes from --format, the extension, or the content).
    mesh: PathBuf,
    /// Number of eigenpairs, including the null space (one zero eigenvalue per component).
    #[arg(long, default_value_t = 100)]
    k: usize,
    /// Threads offered to faer's parallel kernels (0 = all cores). The tall-and-thin products
    /// and small block solves of the Lanczos loop stay sequential (splitting them measured
    /// slower; bench/SPECTRUM.md).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Write the eigenvectors as an |V|×k float64 .npy file (row v = vertex v).
    #[arg(long, value_name = "OUT.npy")]
    eigenvectors: Option<PathBuf>,
    /// Input format, overriding the extension and content sniffing.
    #[arg(long, value_parser = parse_format)]
    format: Option<Format>,
    /// Mass matrix.
    #[arg(long, value_enum, default_value = "lumped")]
    mass: MassArg,
    /// Accept degenerate faces and apply intrinsic mollification.
    #[arg(long)]
    mollify: bool,
    /// Eigensolver.
    #[arg(long, value_enum, default_value = "auto")]
    solver: SolverArg,
    /// Lanczos block size (0 = chosen by the solver from k; for experiments).
    #[arg(long, default_value_t = 0)]
    block: usize,
    /// Largest accepted vertex count.
    #[arg(long, default_value_t = MeshOptions::default().max_vertices)]
    max_vertices: usize,
    /// Largest accepted face count (after triangulation).
    #[arg(long, default_value_t = MeshOptions::default().max_faces)]
    max_faces: usize,
    /// Largest accepted file size in bytes.
    #[arg(long, default_value_t = MeshOptions::default().max_bytes)]
    max_bytes: usize,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum MassArg {
    Lumped,
    Voronoi,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum SolverArg {
    Auto,
    Lanczos,
    Dense,
}

fn parse_format(s: &str) -> Result<Format, String> {
    s.parse::<Format>().map_err(|e| e.to_string())
}

pub fn run(a: Args, progress: &super::progress::Spinner) -> Result<(), String> {
    let t_start = Instant::now();
    let par = super::parallelism(a.threads);
    let mopts = MeshOptions {
        allow_degenerate: a.mollify,
        max_vertices: a.max_vertices,
        max_faces: a.max_faces,
        max_bytes: a.max_bytes,
        ..Default::default()
    };
    let t = Instant::now();
    progress.stage("reading the mesh");
    let mesh =
        mesh::read(&a.mesh, a.format, &mopts).map_err(|e| format!("{}: {e}", a.mesh.display()))?;
    let t_read = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let lopts = LaplacianOptions {
        mass: match a.mass {
            MassArg::Lumped => MassKind::Lumped,
            MassArg::Voronoi => MassKind::Voronoi,
        },
        mollify: a.mollify,
        ..Default::default()
    };
    progress.stage("Laplacian");
    let lap = Laplacian::new(&mesh, &lopts).map_err(|e| e.to_string())?;
    let t_lap = t.elapsed().as_secs_f64();

    let eopts = EigenOptions {
        k: a.k,
        solver: match a.solver {
            SolverArg::Auto => SolverKind::Auto,
            SolverArg::Lanczos => SolverKind::Lanczos,
            SolverArg::Dense => SolverKind::Dense,
        },
        par,
        block: a.block,
        ..Default::default()
    };
    let t = Instant::now();
    progress.stage(&format!("{} eigenpairs of {} vertices", a.k, mesh.n_vertices()));
    let basis = spectral::eigenbasis(&lap, &eopts, None).map_err(|e| e.to_string())?;
    let t_eig = t.elapsed().as_secs_f64();

    let mut t_write = 0.0;
    if let Some(out) = &a.eigenvectors {
        let t = Instant::now();
        write_npy(out, &basis.eigenvectors).map_err(|e| format!("{}: {e}", out.display()))?;
        t_write = t.elapsed().as_secs_f64();
    }
    let topo = mesh.topology();
    let r = &basis.report;
    let out = json!({
        "mesh": a.mesh.display().to_string(),
        "mesh_id": mesh.content_hash().to_hex(),
        "n_vertices": mesh.n_vertices(),
        "n_faces": mesh.n_faces(),
        "total_area": lap.total_area(),
        "components": topo.n_components,
        "boundary_edges": topo.n_boundary_edges,
        "k": basis.k(),
        "eigenvalues": basis.eigenvalues,
        "max_relative_residual": r.max_relative_residual,
        "orthonormality_error": r.orthonormality_error,
        "solver": {
            "kind": r.solver,
            "sigma": r.sigma,
            "restarts": r.restarts,
            "operator_applications": r.operator_applications,
            "factor_nnz": r.factor_nnz,
            "mollify_epsilon": lap.mollify_epsilon,
        },
        "threads": a.threads,
        "seconds": {
            "read": t_read,
            "laplacian": t_lap,
            "factorization": r.seconds.factorization,
            "iteration": r.seconds.iteration,
            "postprocess": r.seconds.postprocess,
            "eigensolve": t_eig,
            "write": t_write,
            "total": t_start.elapsed().as_secs_f64(),
        },
    });
    let mut stdout = std::io::stdout().lock();
    serde_json::to_writer(&mut stdout, &out).map_err(|e| e.to_string())?;
    writeln!(stdout).map_err(|e| e.to_string())?;
    Ok(())
}

/// Writes an n×k matrix as a C-order float64 .npy file.
fn write_npy(path: &std::path::Path, m: &faer::Mat<f64>) -> std::io::Result<()> {
    let file = std::io::BufWriter::new(std::fs::File::create(path)?);
    use npyz::WriterBuilder;
    let mut w = npyz::WriteOptions::<f64>::new()
        .default_dtype()
        .shape(&[m.nrows() as u64, m.ncols() as u64])
        .writer(file)
        .begin_nd()?;
    for v in 0..m.nrows() {
        for j in 0..m.ncols() {
            w.push(&m[(v, j)])?;
        }
    }
    w.finish()
}
