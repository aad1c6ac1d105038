//! `cfm experiment report` end to end on a synthetic data folder (two pairs: one in the human
//! setting, one in the animal setting), and `cfm match --descriptors shot`: the report folder's
//! files exist, report.json has its schema fields, every plot parses as an SVG document.

use std::path::{Path, PathBuf};
use std::process::Command;

use cfm::mesh::synthetic::{self, RawMesh};
use cfm::pipeline::Descriptors;
use serde_json::Value;

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("cfm-report-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn write_off(path: &Path, m: &RawMesh) {
    std::fs::write(path, synthetic::off_text(m)).unwrap();
}

/// A torus with an asymmetric bump and a little jitter (no symmetry, no tied SHOT frames).
fn bumpy_torus() -> RawMesh {
    synthetic::bumpy_torus(40, 16, 0.005, 3)
}

/// A data folder: shape A, a rotated, scaled, shifted copy B (identity ground truth, which the
/// experiment permutes), and pairs.tsv with a "faust…" (human) and an animal pair.
fn data_dir() -> PathBuf {
    let dir = tmp("data");
    let a = bumpy_torus();
    let b = synthetic::transform(&a, [0.2, 1.0, -0.4], 0.7, 1.3, [0.5, -1.0, 2.0]);
    write_off(&dir.join("a.off"), &a);
    write_off(&dir.join("b.off"), &b);
    let gt: String = (0..a.0.len()).map(|i| format!("{i}\n")).collect();
    std::fs::write(dir.join("gt.txt"), gt).unwrap();
    let n = a.0.len();
    let mut t = String::from("pair_id\tshape_A\tshape_B\tgt_file\tgt_format\tnv_A\tnv_B\n");
    for id in ["faust_synth", "synth_animal"] {
        t += &format!("{id}\ta.off\tb.off\tgt.txt\tdense\t{n}\t{n}\n");
    }
    std::fs::write(dir.join("pairs.tsv"), t).unwrap();
    dir
}

fn cfm(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_cfm")).args(args).output().unwrap()
}

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

#[test]
fn report_folder_on_synthetic_pairs() {
    let data = data_dir();
    let out = tmp("out");
    let (d, o) = (data.display().to_string(), out.display().to_string());
    let res = cfm(&[
        "experiment",
        "report",
        "--data",
        &d,
        "--out",
        &o,
        "--pairs",
        "faust_synth,synth_animal",
        "--fig3-pairs",
        "synth_animal",
        "--fig3-k",
        "10,20",
        "--landmarks",
        "12",
        "--human-k",
        "15",
        "--animal-k",
        "20",
        "--pipeline-k",
        "30",
        "--cfm-max-iter",
        "40",
        "--threads",
        "1",
    ]);
    assert!(res.status.success(), "{}", String::from_utf8_lossy(&res.stderr));
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    for field in ["command", "cfm_version", "git_commit", "crates", "settings", "seconds"] {
        assert!(report.get(field).is_some(), "report.json lacks {field}");
    }
    assert_eq!(report["experiment"], "report");
    assert!(report["crates"]["plotters"].is_string());
    assert!(report["command"].as_str().unwrap().contains("experiment report"));

    // Fig. 3: 2 k × 3 methods.
    let f3 = report["fig3"].as_array().unwrap();
    assert_eq!(f3.len(), 1);
    assert_eq!(f3[0]["records"].as_array().unwrap().len(), 6);

    // Figs. 5–7: the human pair at k = 15 with q = 320, the animal pair at k = 20, q = 352.
    let shot = report["shot"].as_array().unwrap();
    assert_eq!(shot.len(), 2);
    for (rep, (setting, k, q)) in shot.iter().zip([("humans", 15, 320), ("animals", 20, 352)]) {
        assert_eq!(rep["setting"]["name"], setting);
        assert_eq!(rep["setting"]["k"], k);
        assert_eq!(rep["q"], q);
        let recs = rep["records"].as_array().unwrap();
        let methods: Vec<&str> = recs.iter().map(|r| r["method"].as_str().unwrap()).collect();
        assert_eq!(methods, ["fm", "fmn", "cfm"]);
        let refs = rep["references"].as_array().unwrap();
        assert_eq!(refs.len(), 2);
        for r in recs.iter().chain(refs) {
            let auc = num(&r["auc"]);
            assert!((0.0..=1.0).contains(&auc), "{r}");
            assert_eq!(r["curve"].as_array().unwrap().len(), 101);
            let cov = num(&r["coverage_yx"]);
            assert!(cov > 0.0 && cov <= 1.0 + 1e-12, "{r}");
        }
        // A rigid copy: the pipeline with SHOT must find it almost everywhere.
        let shot_ref = refs.iter().find(|r| r["method"] == "pipeline-shot").unwrap();
        assert!(num(&shot_ref["auc"]) > 0.9, "{shot_ref}");
    }
    assert_eq!(report["must_reach"].as_array().unwrap().len(), 2);

    // Plots: listed, written, valid SVG documents, linked from index.md.
    let index = std::fs::read_to_string(out.join("index.md")).unwrap();
    assert!(index.contains("experiment report"));
    let plots = report["plots"].as_array().unwrap();
    assert_eq!(plots.len(), 1 + 2 + 1, "{plots:?}");
    for p in plots {
        let name = p.as_str().unwrap();
        let text = std::fs::read_to_string(out.join(name)).unwrap();
        let doc = roxmltree::Document::parse(&text).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(doc.root_element().tag_name().name(), "svg", "{name}");
        assert!(doc.descendants().count() > 20, "{name} is nearly empty");
        assert!(index.contains(&format!("]({name})")), "index.md does not link {name}");
    }
}

#[test]
fn match_with_shot_descriptors() {
    assert_eq!(Descriptors::parse("shot"), Some(Descriptors::Shot));
    assert_eq!(serde_json::from_str::<Descriptors>("\"shot\"").unwrap(), Descriptors::Shot);
    assert_eq!(serde_json::to_string(&Descriptors::Shot).unwrap(), "\"shot\"");
    for d in Descriptors::ALL {
        assert_eq!(Descriptors::parse(d.name()), Some(d));
    }
    let dir = tmp("match");
    let src = bumpy_torus();
    let moved = synthetic::transform(&src, [0.2, 1.0, -0.4], 0.7, 1.3, [0.5, -1.0, 2.0]);
    let (tgt, perm) = synthetic::permute(&moved, 9);
    write_off(&dir.join("a.off"), &src);
    write_off(&dir.join("b.off"), &tgt);
    // Target vertex perm[i] is source vertex i.
    let mut gt = vec![0usize; perm.len()];
    for (i, &p) in perm.iter().enumerate() {
        gt[p as usize] = i;
    }
    let gt: String = gt.iter().map(|x| format!("{x}\n")).collect();
    std::fs::write(dir.join("gt.txt"), gt).unwrap();
    let a = dir.join("a.off").display().to_string();
    let b = dir.join("b.off").display().to_string();
    let res = cfm(&["match", &a, &b, "--descriptors", "shot", "--k", "30", "--threads", "1"]);
    assert!(res.status.success(), "{}", String::from_utf8_lossy(&res.stderr));
    let map = dir.join("map.json");
    std::fs::write(&map, &res.stdout).unwrap();
    let gt = dir.join("gt.txt").display().to_string();
    let ev = cfm(&["eval", &a, &gt, &map.display().to_string()]);
    assert!(ev.status.success(), "{}", String::from_utf8_lossy(&ev.stderr));
    let v: Value = serde_json::from_slice(&ev.stdout).unwrap();
    assert!(num(&v["mean_error"]) < 0.02, "{v}");
    let bad = cfm(&["match", &a, &b, "--descriptors", "shot", "--shot-radius", "0"]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("radius_rel"));
}
