//! End-to-end tests of `cfm match` and `cfm eval` through the real binary, on a synthetic
//! asymmetric shape and its permuted, rotated and scaled copy.

use std::path::PathBuf;
use std::process::Command;

use cfm::mesh::synthetic::{self, RawMesh};

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("cfm-cli-match-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn write_off(path: &PathBuf, m: &RawMesh) {
    std::fs::write(path, synthetic::off_text(m)).unwrap();
}

/// A torus with an asymmetric bump (no intrinsic symmetry to confuse the matcher).
fn bumpy_torus() -> RawMesh {
    synthetic::bumpy_torus(40, 16, 0.0, 0)
}

fn cfm(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_cfm")).args(args).output().unwrap()
}

#[test]
fn match_then_eval_on_a_permuted_rotated_scaled_copy() {
    let src = bumpy_torus();
    let moved = synthetic::transform(&src, [1.0, 2.0, 0.5], 0.8, 2.5, [3.0, -1.0, 0.5]);
    let (tgt, perm) = synthetic::permute(&moved, 5);
    let (sp, tp, truth) = (tmp("src.off"), tmp("tgt.off"), tmp("truth.txt"));
    write_off(&sp, &src);
    write_off(&tp, &tgt);
    // truth lines: target_vertex source_vertex (perm[old] = new)
    let mut t = String::new();
    for (old, &new) in perm.iter().enumerate() {
        t += &format!("{new} {old}\n");
    }
    std::fs::write(&truth, t).unwrap();

    let out = cfm(&[
        "match",
        sp.to_str().unwrap(),
        tp.to_str().unwrap(),
        "--k",
        "30",
        "--k-init",
        "12",
        "--threads",
        "1",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let n = src.0.len();
    let t2s = json["target_to_source"].as_array().unwrap();
    let s2t = json["source_to_target"].as_array().unwrap();
    assert_eq!((t2s.len(), s2t.len()), (n, n));
    assert!(t2s.iter().chain(s2t).all(|v| (v.as_u64().unwrap() as usize) < n));
    assert_eq!(json["c1"]["rows"], 30);
    assert_eq!(json["c1"]["data"].as_array().unwrap().len(), 900);
    assert!(json["diagnostics"]["coupling_residual"].as_f64().unwrap().is_finite());
    let map = tmp("map.json");
    std::fs::write(&map, &out.stdout).unwrap();

    let ev = cfm(&["eval", sp.to_str().unwrap(), truth.to_str().unwrap(), map.to_str().unwrap()]);
    assert!(ev.status.success(), "{}", String::from_utf8_lossy(&ev.stderr));
    let e: serde_json::Value = serde_json::from_slice(&ev.stdout).unwrap();
    assert_eq!(e["n_truth_rows"], n);
    let mean = e["mean_error"].as_f64().unwrap();
    let auc = e["auc"].as_f64().unwrap();
    println!("bumpy torus: mean error {mean:.4}, AUC {auc:.3}, coverage {}", e["coverage"]);
    // A random map has mean error ≈ 0.3 on this shape; the baseline must do far better.
    assert!(mean < 0.1, "mean geodesic error {mean}");
    assert!(auc > 0.6, "AUC {auc}");
    // Without --target the output has exactly the fields it always had.
    let keys: Vec<&str> = e.as_object().unwrap().keys().map(String::as_str).collect();
    let mut old = [
        "n_truth_rows",
        "mean_error",
        "auc",
        "t_max",
        "thresholds",
        "curve",
        "coverage",
        "distance",
    ];
    old.sort_unstable();
    assert_eq!(keys, old);

    let ev = cfm(&[
        "eval",
        sp.to_str().unwrap(),
        truth.to_str().unwrap(),
        map.to_str().unwrap(),
        "--target",
        tp.to_str().unwrap(),
    ]);
    assert!(ev.status.success(), "{}", String::from_utf8_lossy(&ev.stderr));
    let f: serde_json::Value = serde_json::from_slice(&ev.stdout).unwrap();
    assert_eq!(f["mean_error"], e["mean_error"]);
    let field = |k: &str| f[k].as_f64().unwrap_or_else(|| panic!("{k}: {}", f[k]));
    let (orient, cov, rt, cr) = (
        field("orientation"),
        field("coverage_area"),
        field("round_trip_within_0_01"),
        field("coupling_residual"),
    );
    println!("with --target: orientation {orient:.3}, area coverage {cov:.3}, round trip {rt:.3}");
    // A rotated (not mirrored) copy matched well: oriented, most of the area hit, most round
    // trips back within 1% of √area; the residual is the one `cfm match` reports.
    assert!(orient > 0.9 && orient <= 1.0, "orientation {orient}");
    assert!(cov > 0.5 && cov <= 1.0, "area coverage {cov}");
    assert!(rt > 0.5 && rt <= 1.0, "round trip {rt}");
    let reported = json["diagnostics"]["coupling_residual"].as_f64().unwrap();
    assert!((cr - reported).abs() <= 1e-9 * (1.0 + reported), "{cr} vs {reported}");
    assert!(f["coupling_residual_norm"].as_str().unwrap().contains("Frobenius"));
}

/// `cfm eval --target` on maps written by hand, with known answers; maps without
/// `source_to_target` or `c1`/`c2` (other tools') still evaluate, with those fields null.
#[test]
fn eval_target_reports_known_values_of_hand_written_maps() {
    let raw = bumpy_torus();
    let (sp, truth) = (tmp("same.off"), tmp("same_truth.txt"));
    write_off(&sp, &raw);
    let n = raw.0.len();
    let id: Vec<usize> = (0..n).collect();
    std::fs::write(&truth, id.iter().map(|v| format!("{v}\n")).collect::<String>()).unwrap();
    let s = sp.to_str().unwrap();
    let eval_map = |name: &str, map: serde_json::Value| {
        let path = tmp(name);
        std::fs::write(&path, map.to_string()).unwrap();
        cfm(&["eval", s, truth.to_str().unwrap(), path.to_str().unwrap(), "--target", s])
    };
    let ok = |out: std::process::Output| -> serde_json::Value {
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let eye = |k: usize| {
        let data: Vec<f64> = (0..k * k).map(|i| if i % (k + 1) == 0 { 1.0 } else { 0.0 }).collect();
        serde_json::json!({"rows": k, "cols": k, "data": data})
    };

    // Identity maps and identity C1, C2 on the same mesh.
    let e = ok(eval_map(
        "identity.json",
        serde_json::json!({
            "target_to_source": id, "source_to_target": id, "c1": eye(4), "c2": eye(4),
        }),
    ));
    assert_eq!(e["mean_error"].as_f64(), Some(0.0));
    assert_eq!(e["orientation"].as_f64(), Some(1.0));
    assert!((e["coverage_area"].as_f64().unwrap() - 1.0).abs() < 1e-12, "{e}");
    assert_eq!(e["round_trip_within_0_01"].as_f64(), Some(1.0));
    assert_eq!(e["coupling_residual"].as_f64(), Some(0.0));

    // C2·C1 − I = diag(1, 0): residual 1. Every source vertex goes to target vertex 0, so the
    // round trip comes back within 0.01·√area (≈ 0.08, below every edge) only for y = 0.
    let c1 = serde_json::json!({"rows": 2, "cols": 2, "data": [2.0, 0.0, 0.0, 1.0]});
    let e = ok(eval_map(
        "collapse.json",
        serde_json::json!({
            "target_to_source": id, "source_to_target": vec![0; n], "c1": c1, "c2": eye(2),
        }),
    ));
    assert_eq!(e["coupling_residual"].as_f64(), Some(1.0));
    let rt = e["round_trip_within_0_01"].as_f64().unwrap();
    assert!((rt - 1.0 / n as f64).abs() < 1e-15, "{rt}");

    // A pyFM-style file with only `target_to_source`, everything sent to source vertex 0: no
    // image triangle (orientation null), the area coverage is vertex 0's share of the area,
    // and the fields without input are null.
    let e = ok(eval_map("pyfm.json", serde_json::json!({"target_to_source": vec![0; n]})));
    let m = cfm::spectral::laplacian::Laplacian::new(&trimesh(&raw), &Default::default()).unwrap();
    let share = m.mass[0] / m.mass.iter().sum::<f64>();
    assert!((e["coverage_area"].as_f64().unwrap() - share).abs() < 1e-12, "{e}");
    for k in ["orientation", "round_trip_within_0_01", "coupling_residual"] {
        assert!(e[k].is_null(), "{k}: {}", e[k]);
    }

    // Inputs that do not fit are errors, not nulls.
    let bad = |name: &str, map: serde_json::Value, what: &str| {
        let out = eval_map(name, map);
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(what), "{name}: {err}");
    };
    bad(
        "bad_s2t.json",
        serde_json::json!({"target_to_source": id, "source_to_target": vec![0; n - 1]}),
        "source_to_target has",
    );
    bad(
        "bad_c.json",
        serde_json::json!({"target_to_source": id, "c1": eye(2), "c2": eye(3)}),
        "c1 is 2×2 and c2 3×3",
    );
    let other = tmp("other.off");
    write_off(&other, &synthetic::bumpy_torus(20, 10, 0.0, 0));
    let path = tmp("identity.json");
    let out = cfm(&[
        "eval",
        s,
        truth.to_str().unwrap(),
        path.to_str().unwrap(),
        "--target",
        other.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("the target has 200 vertices"));
}

#[test]
fn match_rejects_bad_landmarks_and_k() {
    let src = bumpy_torus();
    let sp = tmp("src2.off");
    write_off(&sp, &src);
    let s = sp.to_str().unwrap();
    let empty = tmp("empty.txt");
    std::fs::write(&empty, "# nothing\n\n").unwrap();
    let out = cfm(&["match", s, s, "--landmarks", empty.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no landmarks"));
    let bad = tmp("bad.txt");
    std::fs::write(&bad, "0 1\n5 99999\n").unwrap();
    let out =
        cfm(&["match", s, s, "--landmarks", bad.to_str().unwrap(), "--k", "20", "--k-init", "10"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("landmark 1") && err.contains("99999"), "{err}");
    let out = cfm(&["match", s, s, "--k", "5000"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("k = 5000"));
    let out = cfm(&["match", s, s, "--retry-below", "nan"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--retry-below"));
    for bad in ["20,5,0", "20,5,0,x", "on"] {
        let out = cfm(&["match", s, s, "--bijective", bad]);
        assert!(!out.status.success(), "--bijective {bad}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("--bijective") && err.contains(bad), "{err}");
    }
}

fn trimesh(m: &RawMesh) -> cfm::mesh::TriMesh {
    cfm::mesh::TriMesh::try_new(m.0.clone(), m.1.clone(), &Default::default()).unwrap()
}

#[test]
fn pipeline_rejects_bad_user_descriptors() {
    use cfm::pipeline::{DescriptorOptions, MatchError, MatchOptions, match_shapes};
    use faer::Mat;
    let m = trimesh(&bumpy_torus());
    let n = m.n_vertices();
    let base = MatchOptions { k: 20, k_init: 10, ..Default::default() };
    let run = |f: Mat<f64>, g: Mat<f64>| {
        let d = DescriptorOptions { user_fields: Some((f, g)), ..Default::default() };
        let o = MatchOptions { descriptors: d, ..base.clone() };
        match_shapes(&m, &m, &o, None).map(|_| ()).unwrap_err()
    };
    // Mismatched column counts.
    let e = run(Mat::zeros(n, 3), Mat::zeros(n, 4));
    assert!(matches!(e, MatchError::UserDescriptors { .. }), "{e}");
    assert!(e.to_string().contains('3') && e.to_string().contains('4'), "{e}");
    // Wrong row count on the target.
    let e = run(Mat::zeros(n, 3), Mat::zeros(n - 1, 3));
    assert!(e.to_string().contains("target"), "{e}");
    // NaN in the source field, named by vertex and column.
    let mut f = Mat::from_fn(n, 2, |i, j| (i + j) as f64);
    f[(7, 1)] = f64::NAN;
    let e = run(f, Mat::from_fn(n, 2, |i, j| (i * j) as f64));
    let s = e.to_string();
    assert!(s.contains("source") && s.contains('7'), "{s}");
    // Landmark descriptors without landmarks.
    let d =
        DescriptorOptions { family: cfm::pipeline::Descriptors::Landmarks, ..Default::default() };
    let o = MatchOptions { descriptors: d, ..base.clone() };
    assert!(matches!(match_shapes(&m, &m, &o, None), Err(MatchError::NoLandmarks)));
    // k_init larger than k, and k beyond the mesh.
    let o = MatchOptions { k: 10, k_init: 20, ..base.clone() };
    assert!(matches!(match_shapes(&m, &m, &o, None), Err(MatchError::InvalidK { .. })));
    let o = MatchOptions { k: n + 5, ..base };
    assert!(matches!(match_shapes(&m, &m, &o, None), Err(MatchError::InvalidK { .. })));
}

#[test]
fn match_cli_options_and_landmark_errors() {
    let src = bumpy_torus();
    let sp = tmp("src3.off");
    write_off(&sp, &src);
    let s = sp.to_str().unwrap();
    let out = cfm(&["match", s, s, "--descriptors", "landmarks"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--landmarks"));
    let lm = tmp("lm.txt");
    std::fs::write(&lm, "0 0\n100 100\n").unwrap();
    let badfmt = tmp("lm_bad.txt");
    std::fs::write(&badfmt, "0 zero\n").unwrap();
    let out = cfm(&["match", s, s, "--landmarks", badfmt.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a vertex index"));
    for args in [
        vec!["--method", "fm", "--refine", "icp", "--descriptors", "hks"],
        vec!["--method", "cfm", "--refine", "none"],
        vec!["--method", "fmn", "--refine", "zoomout", "--zoomout-samples", "0"],
        vec!["--descriptors", "landmarks", "--landmarks", lm.to_str().unwrap()],
    ] {
        let mut all = vec!["match", s, s, "--k", "20", "--k-init", "10", "--threads", "1"];
        all.extend(args.iter().copied());
        let out = cfm(&all);
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
        let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let n = src.0.len();
        assert_eq!(json["target_to_source"].as_array().unwrap().len(), n, "{args:?}");
        assert_eq!(json["source_to_target"].as_array().unwrap().len(), n, "{args:?}");
        assert!(json["seconds"]["total"].as_f64().unwrap() > 0.0);
    }
}

/// The spectral energy is small for the (almost) exact map of a permuted copy and grows for a
/// wrong one.
#[test]
fn spectral_energy_measures_the_map() {
    use cfm::pipeline::{MatchOptions, match_shapes};
    let src = bumpy_torus();
    let moved = synthetic::transform(&src, [0.3, -1.0, 2.0], 1.1, 0.4, [1.0, 0.0, -2.0]);
    let (tgt, perm) = synthetic::permute(&moved, 11);
    let (x, y) = (trimesh(&src), trimesh(&tgt));
    let o1 = MatchOptions { k: 30, k_init: 12, ..Default::default() };
    let r1 = match_shapes(&x, &y, &o1, None).unwrap();
    let n = src.0.len();
    let correct = (0..n).filter(|&v| r1.target_to_source[perm[v] as usize] as usize == v).count();
    assert!(correct as f64 > 0.9 * n as f64, "{correct} of {n} exact");
    let d = &r1.diagnostics;
    assert!(d.spectral_energy.is_finite() && d.spectral_energy >= 0.0);
    // Energy of the identity-numbered (wrong) map under the same C1 is much larger: the
    // energy measures the map, not only C1.
    let wrong: Vec<u32> = (0..n as u32).collect();
    let bx = cfm::pipeline::basis(&x, 30, "source", None).unwrap();
    let by = cfm::pipeline::basis(&y, 30, "target", None).unwrap();
    let e_right = cfm::pipeline::spectral_energy_of(&bx, &by, r1.c1.as_ref(), &r1.target_to_source);
    assert!((e_right - r1.diagnostics.spectral_energy).abs() <= 1e-9 * (1.0 + e_right));
    let e_wrong = cfm::pipeline::spectral_energy_of(&bx, &by, r1.c1.as_ref(), &wrong);
    assert!(
        e_wrong > 10.0 * r1.diagnostics.spectral_energy.max(1e-12),
        "wrong {e_wrong} vs {}",
        r1.diagnostics.spectral_energy
    );
}
