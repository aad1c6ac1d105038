//! The eigenbasis against scipy's reference spectra (`reference/spectra_k200.json` in the
//! shared data folder, not stored in the repository). Skips with a printed reason when the
//! folder is absent. Tolerances are those of the foundation issue:
//! eigenvalues 1..199 within 1e-8 relative, |λ0| ≤ 1e-10·λ199, largest relative residual
//! ≤ 1e-9, ‖ΦᵀDΦ − I‖max ≤ 1e-10.

use crate::support::data_file_or_skip;

use cfm::mesh::{MeshOptions, read};
use cfm::spectral::laplacian::{Laplacian, LaplacianOptions};
use cfm::spectral::{EigenOptions, eigenbasis};

#[test]
fn spectra_match_scipy_reference_at_k200() {
    let test = "spectral_reference::spectra_match_scipy_reference_at_k200";
    let Some(path) = data_file_or_skip(test, "reference/spectra_k200.json") else {
        return;
    };
    let dir = path.parent().and_then(|p| p.parent()).unwrap().to_path_buf();
    let text = std::fs::read_to_string(&path).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).expect("reference JSON parses");
    let meshes = json["meshes"].as_array().expect("meshes array");
    assert!(meshes.len() >= 9, "reference lists {} meshes", meshes.len());
    for entry in meshes {
        let name = entry["mesh"].as_str().expect("mesh name");
        let want: Vec<f64> =
            entry["eigenvalues"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        let k = want.len();
        let mesh = read(&dir.join(name), None, &MeshOptions::default()).expect(name);
        assert_eq!(mesh.n_vertices() as u64, entry["n_vertices"].as_u64().unwrap(), "{name}");
        let lap = Laplacian::new(&mesh, &LaplacianOptions::default()).unwrap();
        let area = entry["total_area"].as_f64().unwrap();
        assert!((lap.total_area() - area).abs() <= 1e-10 * area, "{name}: area");
        let b = eigenbasis(&lap, &EigenOptions { k, ..Default::default() }, None).expect(name);
        let mut worst = 0.0f64;
        for i in 1..k {
            worst = worst.max((b.eigenvalues[i] - want[i]).abs() / want[i]);
        }
        println!(
            "{name}: n={} k={k} max rel eigenvalue diff {worst:.2e}, residual {:.2e}, orthonormality {:.2e}, {} restarts, {:.3}s",
            mesh.n_vertices(),
            b.report.max_relative_residual,
            b.report.orthonormality_error,
            b.report.restarts,
            b.report.seconds.factorization
                + b.report.seconds.iteration
                + b.report.seconds.postprocess
        );
        assert!(worst <= 1e-8, "{name}: eigenvalue mismatch {worst:e}");
        assert!(
            b.eigenvalues[0].abs() <= 1e-10 * b.eigenvalues[k - 1],
            "{name}: λ0 = {}",
            b.eigenvalues[0]
        );
        assert!(
            b.report.max_relative_residual <= 1e-9,
            "{name}: residual {}",
            b.report.max_relative_residual
        );
        assert!(
            b.report.orthonormality_error <= 1e-10,
            "{name}: orthonormality {}",
            b.report.orthonormality_error
        );
    }
}
