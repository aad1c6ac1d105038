//! End-to-end tests of `cfm spectrum` through the real binary.

use std::path::PathBuf;
use std::process::Command;

use cfm::mesh::synthetic;

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("cfm-cli-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn write_off(path: &PathBuf, v: &[[f64; 3]], f: &[[u32; 3]]) {
    let mut s = format!("OFF\n{} {} 0\n", v.len(), f.len());
    for p in v {
        s += &format!("{} {} {}\n", p[0], p[1], p[2]);
    }
    for t in f {
        s += &format!("3 {} {} {}\n", t[0], t[1], t[2]);
    }
    std::fs::write(path, s).unwrap();
}

#[test]
fn spectrum_prints_json_and_writes_npy() {
    let (v, f) = synthetic::torus(2.0, 0.7, 40, 16);
    let mesh = tmp("torus.off");
    write_off(&mesh, &v, &f);
    let npy = tmp("phi.npy");
    let out = Command::new(env!("CARGO_BIN_EXE_cfm"))
        .args(["spectrum", mesh.to_str().unwrap(), "--k", "12", "--threads", "1", "--eigenvectors"])
        .arg(&npy)
        .output()
        .unwrap();
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(json["n_vertices"], 640);
    assert_eq!(json["n_faces"], 1280);
    assert_eq!(json["components"], 1);
    assert_eq!(json["k"], 12);
    let ev = json["eigenvalues"].as_array().unwrap();
    assert_eq!(ev.len(), 12);
    assert_eq!(ev[0].as_f64(), Some(0.0));
    assert!(json["max_relative_residual"].as_f64().unwrap() <= 1e-9);
    assert!(json["orthonormality_error"].as_f64().unwrap() <= 1e-10);
    for stage in ["read", "laplacian", "eigensolve", "total"] {
        assert!(json["seconds"][stage].as_f64().unwrap() >= 0.0, "seconds.{stage}");
    }
    assert_eq!(json["mesh_id"].as_str().unwrap().len(), 64);
    // .npy: magic, version 1.0, little-endian float64, C order, shape (640, 12)
    let bytes = std::fs::read(&npy).unwrap();
    assert_eq!(&bytes[..6], b"\x93NUMPY");
    let header_len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let header = std::str::from_utf8(&bytes[10..10 + header_len]).unwrap();
    assert!(header.contains("'descr': '<f8'"), "{header}");
    assert!(header.contains("'fortran_order': False"), "{header}");
    assert!(header.replace(" ", "").contains("(640,12,)"), "{header}");
    assert_eq!(bytes.len(), 10 + header_len + 8 * 640 * 12);
    // first eigenvector column is the constant 1/sqrt(area)
    let area = json["total_area"].as_f64().unwrap();
    let first = f64::from_le_bytes(bytes[10 + header_len..18 + header_len].try_into().unwrap());
    assert!((first - 1.0 / area.sqrt()).abs() < 1e-12);
}

#[test]
fn spectrum_reports_bad_input_and_fails() {
    let mesh = tmp("bad.off");
    std::fs::write(&mesh, "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_cfm"))
        .args(["spectrum", mesh.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("face 0") && err.contains('7'), "{err}");
    // k too large for the mesh
    let (v, f) = synthetic::icosphere(1);
    let small = tmp("small.off");
    write_off(&small, &v, &f);
    let out = Command::new(env!("CARGO_BIN_EXE_cfm"))
        .args(["spectrum", small.to_str().unwrap(), "--k", "500"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("k = 500"), "{err}");
    // limits set by the caller
    let out = Command::new(env!("CARGO_BIN_EXE_cfm"))
        .args(["spectrum", small.to_str().unwrap(), "--max-vertices", "10"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("10"));
}
