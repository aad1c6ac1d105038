//! The correspondence viewer (the repository's `viewer/` folder, docs in its README): the page
//! `cfm serve` answers at `/`, and the self-contained file `cfm view` writes, which opens from
//! disk with no server and no network.
//!
//! Both are one HTML template with three slots: the import map that names where three.js is
//! (the bundle of `viewer/assets/three.js`, built from the npm lock file and embedded here at
//! compile time), the embedded result (file only) and the viewer's script.

use base64::Engine as _;
use serde::Serialize;

use crate::eval::Evaluation;
use crate::mesh::TriMesh;

/// three.js as one ES module (the parts the viewer uses, with OrbitControls), minified.
pub const THREE_JS: &str = include_str!("../viewer/assets/three.js");
/// The viewer's own ES module; it imports `three`.
pub const VIEWER_JS: &str = include_str!("../viewer/src/viewer.js");
/// The page template.
const PAGE: &str = include_str!("../viewer/src/index.html");

/// Where the served page finds three.js.
pub const THREE_PATH: &str = "/viewer/three.js";
/// Where the served page finds the viewer's script.
pub const VIEWER_PATH: &str = "/viewer/viewer.js";

/// A shape as the viewer draws it: positions as `f32` triples, triangles as index triples,
/// both flattened.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ViewShape {
    /// What the page calls the shape (a file name).
    pub name: String,
    /// `3·n` coordinates, vertex after vertex.
    pub vertices: Vec<f32>,
    /// `3·m` vertex indices, triangle after triangle.
    pub faces: Vec<u32>,
}

impl ViewShape {
    /// The shape of `mesh`, called `name`.
    pub fn new(name: &str, mesh: &TriMesh) -> Self {
        ViewShape {
            name: name.to_owned(),
            vertices: mesh.vertices().iter().flatten().map(|&x| x as f32).collect(),
            faces: mesh.faces().iter().flatten().copied().collect(),
        }
    }
}

/// Everything a self-contained page shows.
#[derive(Debug, Clone, Serialize)]
pub struct ViewData {
    /// The source X.
    pub source: ViewShape,
    /// The target Y.
    pub target: ViewShape,
    /// A `cfm match` report (at least `target_to_source`; `source_to_target`, `diagnostics`,
    /// `seconds`, `method`, `refine`, `k`, `k_init` are shown when present).
    pub report: serde_json::Value,
    /// The map scored against a ground truth, if one was given.
    pub evaluation: Option<Evaluation>,
}

fn import_map(three_url: &str) -> String {
    let map = serde_json::json!({ "imports": { "three": three_url } });
    format!("<script type=\"importmap\">{}</script>", json_for_script(&map.to_string()))
}

/// JSON text safe inside a `<script>` element: `<` only occurs in JSON strings, where
/// `\u003c` means the same.
fn json_for_script(json: &str) -> String {
    json.replace('<', "\\u003c")
}

fn fill(importmap: &str, data: &str, script: &str) -> String {
    PAGE.replace("<!--CFM-IMPORTMAP-->", importmap)
        .replace("<!--CFM-DATA-->", data)
        .replace("<!--CFM-SCRIPT-->", script)
}

/// The page `cfm serve` answers at `/`: a form that uploads two meshes and runs the match on
/// the server, three.js and the script from [`THREE_PATH`] and [`VIEWER_PATH`].
pub fn served_page() -> String {
    fill(
        &import_map(THREE_PATH),
        "",
        &format!("<script type=\"module\" src=\"{VIEWER_PATH}\"></script>"),
    )
}

/// A page that shows `data` with no server: three.js inlined as a `data:` URL of the import
/// map, the data as JSON and the script inline.
pub fn standalone_page(data: &ViewData) -> Result<String, serde_json::Error> {
    let three = base64::engine::general_purpose::STANDARD.encode(THREE_JS);
    let json = json_for_script(&serde_json::to_string(data)?);
    Ok(fill(
        &import_map(&format!("data:text/javascript;base64,{three}")),
        &format!("<script type=\"application/json\" id=\"cfm-data\">{json}</script>"),
        &format!("<script type=\"module\">\n{VIEWER_JS}</script>"),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::synthetic;

    #[test]
    fn pages_fill_every_slot_and_keep_scripts_closed() {
        // The inline script must not end its own element.
        assert!(!VIEWER_JS.to_ascii_lowercase().contains("</script"));
        let served = served_page();
        assert!(!served.contains("<!--CFM-"));
        assert!(served.contains(THREE_PATH) && served.contains(VIEWER_PATH));
        assert!(!served.contains("id=\"cfm-data\""));

        let (v, f) = synthetic::icosphere(1);
        let mesh = TriMesh::try_new(v, f, &Default::default()).unwrap();
        let mut shape = ViewShape::new("a</script><b>.off", &mesh);
        assert_eq!(shape.vertices.len(), 3 * mesh.n_vertices());
        assert_eq!(shape.faces.len(), 3 * mesh.n_faces());
        assert_eq!(shape.vertices[3..6], mesh.vertices()[1].map(|x| x as f32));
        shape.name = "a</script><b>.off".into();
        let data = ViewData {
            source: shape.clone(),
            target: shape,
            report: serde_json::json!({ "target_to_source": [0, 1] }),
            evaluation: None,
        };
        let page = standalone_page(&data).unwrap();
        assert!(!page.contains("<!--CFM-"));
        // One script element per slot: the name's "</script>" is escaped.
        assert_eq!(page.matches("</script>").count(), 3);
        let start = page.find("id=\"cfm-data\">").unwrap() + "id=\"cfm-data\">".len();
        let end = start + page[start..].find("</script>").unwrap();
        let back: serde_json::Value = serde_json::from_str(&page[start..end]).unwrap();
        assert_eq!(back["source"]["name"], "a</script><b>.off");
        assert_eq!(back["report"]["target_to_source"][1], 1);
        // three.js round-trips through its data: URL.
        let b64 = page.split("data:text/javascript;base64,").nth(1).unwrap();
        let b64 = &b64[..b64.find('"').unwrap()];
        let three = base64::engine::general_purpose::STANDARD.decode(b64).unwrap();
        assert_eq!(three, THREE_JS.as_bytes());
    }
}
