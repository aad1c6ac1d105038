//! `cfm view SOURCE TARGET MAP.json --out FILE.html [--truth FILE]`: the correspondence viewer
//! as one self-contained HTML file (three.js, the meshes, the map and its evaluation inside),
//! which opens from disk with no server and no network.

use std::path::PathBuf;

use cfm::eval::{self, CurveOptions};
use cfm::mesh::{self, MeshOptions};
use cfm::viewer::{self, ViewData, ViewShape};
use serde_json::{Value, json};

use super::matching::{check_point_map, index_array};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Source mesh X, as given to `cfm match`.
    source: PathBuf,
    /// Target mesh Y, as given to `cfm match`.
    target: PathBuf,
    /// Output of `cfm match`, or any JSON object with a `target_to_source` array;
    /// `source_to_target`, `diagnostics` and `seconds` are shown when present.
    map: PathBuf,
    /// The HTML file to write.
    #[arg(long)]
    out: PathBuf,
    /// Ground truth, as for `cfm eval`: adds the geodesic-error heat map and the Princeton
    /// curve of `target_to_source`.
    #[arg(long)]
    truth: Option<PathBuf>,
    /// Largest threshold of the curve, in units of sqrt(source area).
    #[arg(long, default_value_t = 0.25)]
    t_max: f64,
    /// Score about this many truth rows, evenly spaced (0 = all), as `cfm eval --rows`.
    #[arg(long, default_value_t = 0)]
    rows: usize,
}

fn label(path: &std::path::Path) -> String {
    path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into())
}

pub fn run(a: Args) -> Result<(), String> {
    let opts = MeshOptions::default();
    let read = |p: &std::path::Path| {
        mesh::read(p, None, &opts).map_err(|e| format!("{}: {e}", p.display()))
    };
    let (src, tgt) = (read(&a.source)?, read(&a.target)?);
    let (nx, ny) = (src.n_vertices(), tgt.n_vertices());
    let text = std::fs::read_to_string(&a.map).map_err(|e| format!("{}: {e}", a.map.display()))?;
    let mut report: Value =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", a.map.display()))?;
    let t2s = index_array(&report, "target_to_source", &a.map)?
        .ok_or_else(|| format!("{}: no 'target_to_source' array", a.map.display()))?;
    check_point_map(&a.map, "target_to_source", &t2s, ("target", Some(ny)), ("source", nx))?;
    if let Some(s2t) = index_array(&report, "source_to_target", &a.map)? {
        check_point_map(&a.map, "source_to_target", &s2t, ("source", Some(nx)), ("target", ny))?;
    }
    report["n_source"] = json!(nx);
    report["n_target"] = json!(ny);
    if !report["diagnostics"].is_object() {
        // A map from elsewhere: its orientation score, as `cfm match` would report it.
        let o = eval::orientation::map_orientation(&src, &tgt, &t2s);
        report["diagnostics"] = json!({ "orientation": o.is_finite().then_some(o) });
    }
    let evaluation = match &a.truth {
        Some(path) => {
            let text =
                std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
            let mut truth =
                eval::parse_truth(&text, ny, nx).map_err(|e| format!("{}: {e}", path.display()))?;
            if a.rows > 0 && truth.len() > a.rows {
                let every = truth.len().div_ceil(a.rows);
                truth = truth.into_iter().step_by(every).collect();
            }
            let curve = CurveOptions { t_max: a.t_max, steps: 101 };
            Some(
                eval::evaluate_map(&src, &t2s, &truth, &curve, &|| false)
                    .map_err(|e| e.to_string())?,
            )
        }
        None => None,
    };
    let data = ViewData {
        source: ViewShape::new(&label(&a.source), &src),
        target: ViewShape::new(&label(&a.target), &tgt),
        report,
        evaluation,
    };
    let page = viewer::standalone_page(&data).map_err(|e| e.to_string())?;
    std::fs::write(&a.out, &page).map_err(|e| format!("{}: {e}", a.out.display()))?;
    println!("wrote {} ({:.1} MB): open it in a browser", a.out.display(), page.len() as f64 / 1e6);
    Ok(())
}
