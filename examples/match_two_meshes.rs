//! Matches two meshes with the default pipeline (what `cfm match` runs) and prints a few
//! results.
//!
//! ```text
//! cargo run --release --example match_two_meshes -- SOURCE TARGET   # OFF, PLY or OBJ
//! cargo run --release --example match_two_meshes                    # the `cfm demo` pair
//! ```

use cfm::mesh::{self, MeshOptions, TriMesh, synthetic};
use cfm::pipeline::{self, MatchOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let opts = MeshOptions::default();
    let (source, target, truth) = match args.as_slice() {
        [s, t] => {
            (mesh::read(s.as_ref(), None, &opts)?, mesh::read(t.as_ref(), None, &opts)?, None)
        }
        _ => {
            let p = synthetic::demo_pair(4, 1);
            let (x, y) = (p.source, p.target);
            (TriMesh::try_new(x.0, x.1, &opts)?, TriMesh::try_new(y.0, y.1, &opts)?, Some(p.truth))
        }
    };
    let result = pipeline::match_shapes(&source, &target, &MatchOptions::default(), None)?;
    let map = &result.target_to_source; // one source vertex per target vertex
    println!("{} → {} vertices; first matches {:?}", source.n_vertices(), map.len(), &map[..5]);
    println!("orientation score {:.3} (+1: no part mirrored)", result.diagnostics.orientation);
    println!("C1 is {}×{}; seconds {:?}", result.c1.nrows(), result.c1.ncols(), result.seconds);
    if let Some(truth) = truth {
        let v = source.vertices();
        let d = |a: u32, b: u32| (0..3).map(move |i| (v[a as usize][i] - v[b as usize][i]).powi(2));
        let mean = map.iter().zip(&truth).map(|(&a, &b)| d(a, b).sum::<f64>().sqrt()).sum::<f64>()
            / (map.len() as f64 * source.total_area().sqrt());
        println!("mean distance to the true source vertex / √area: {mean:.4}");
    }
    Ok(())
}
