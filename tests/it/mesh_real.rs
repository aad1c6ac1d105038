//! Real meshes from the shared development data (not stored in the repository).
//!
//! The folder is `$CFM_DATA_DIR`, by default `../shared/data` relative to the crate root.
//! When it is absent the test prints `SKIPPED …` and passes (fails under `CFM_REQUIRE_DATA=1`).
//! Parse timings: `cargo bench --bench kernels -- parse`.

use crate::support::{data_dir_or_skip, data_file_or_skip};

use cfm::mesh::{MeshOptions, read};

/// (file, vertices, faces, duplicate-position vertices) from the data README.
const FILES: &[(&str, usize, usize, usize)] = &[
    ("faust/tr_reg_000.off", 6890, 13776, 0),
    ("faust/tr_reg_012.off", 6890, 13776, 0),
    ("faust_5k_remeshed/tr_reg_001.off", 5000, 9996, 0),
    ("faust_5k_remeshed/tr_reg_021.off", 5001, 9998, 1),
    ("nonisometric_pyfm/cat-00.off", 7207, 14410, 0),
    ("nonisometric_pyfm/lion-00.off", 5000, 9996, 0),
    ("tosca/horse0.off", 19248, 38492, 0),
    ("tosca/horse7.off", 19248, 38492, 0),
    ("tosca/wolf0.off", 4344, 8684, 0),
    ("tosca/wolf1.off", 4344, 8684, 0),
];

/// Total areas from `reference/spectra_k200.json` (computed independently with scipy).
fn reference_areas(dir: &std::path::Path) -> Vec<(String, f64)> {
    let Ok(text) = std::fs::read_to_string(dir.join("reference/spectra_k200.json")) else {
        return Vec::new();
    };
    let Ok(json) = serde_json::from_str::<serde_json::Value>(&text) else {
        return Vec::new();
    };
    json["meshes"]
        .as_array()
        .map(|ms| {
            ms.iter()
                .filter_map(|m| Some((m["mesh"].as_str()?.to_string(), m["total_area"].as_f64()?)))
                .collect()
        })
        .unwrap_or_default()
}

#[test]
fn shared_meshes_are_accepted() {
    let test = "mesh_real::shared_meshes_are_accepted";
    let Some(dir) = data_dir_or_skip(test) else { return };
    let opts = MeshOptions::default();
    let areas = reference_areas(&dir);
    let mut area_checks = 0;
    for &(file, nv, nf, dup) in FILES {
        let Some(path) = data_file_or_skip(test, file) else { continue };
        let m = read(&path, None, &opts).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!((m.n_vertices(), m.n_faces()), (nv, nf), "{file}");
        let t = m.topology();
        assert_eq!(t.n_components, 1, "{file}");
        assert_eq!(t.n_boundary_edges, 0, "{file}");
        assert_eq!(t.n_nonmanifold_edges, 0, "{file}");
        // Closed surfaces: E = 3F/2.
        assert_eq!(2 * t.n_edges, 3 * nf, "{file}");
        let mut sorted: Vec<[u64; 3]> = m.vertices().iter().map(|p| p.map(f64::to_bits)).collect();
        sorted.sort_unstable();
        let dups = sorted.windows(2).filter(|w| w[0] == w[1]).count();
        assert_eq!(dups, dup, "{file}");
        assert!(m.total_area() > 0.0);
        if let Some((_, a)) = areas.iter().find(|(name, _)| name == file) {
            let rel = (m.total_area() - a).abs() / a;
            assert!(rel < 1e-10, "{file}: area {} vs reference {a}", m.total_area());
            area_checks += 1;
        }
        eprintln!("{file}: {nv} V / {nf} F, area {:.6}, id {}", m.total_area(), m.content_hash());
    }
    eprintln!("{area_checks} total areas checked against the reference file");
}
