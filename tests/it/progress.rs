//! The terminal progress of `cfm match` and `cfm spectrum`: a spinner with the pipeline's
//! stages on stderr when stderr is a terminal (run under `script`, which gives the command a
//! pseudo-terminal), nothing with `--quiet` or when stderr is a file, and standard output the
//! same JSON either way.

use std::path::{Path, PathBuf};
use std::process::Command;

use cfm::mesh::synthetic;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cfm-it-progress-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn demo_files() -> (PathBuf, PathBuf) {
    let p = synthetic::demo_pair(5, 5);
    let (s, t) = (tmp("source.off"), tmp("target.off"));
    std::fs::write(&s, synthetic::off_text(&p.source)).unwrap();
    std::fs::write(&t, synthetic::off_text(&p.target)).unwrap();
    (s, t)
}

/// Runs `cfm ARGS` under `script` (stdout and stderr on a pseudo-terminal, captured in one
/// stream), or `None` when `script` is missing.
fn on_a_terminal(args: &[&str]) -> Option<String> {
    if Command::new("script").arg("--version").output().is_err() {
        println!("SKIPPED progress on a terminal: `script` (util-linux) not found");
        return None;
    }
    let mut cmd = String::from(env!("CARGO_BIN_EXE_cfm"));
    for a in args {
        cmd.push(' ');
        cmd.push_str(a);
    }
    let out = Command::new("script")
        .args(["-q", "-e", "-c", &cmd, "/dev/null"])
        .env("TERM", "xterm")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stdout));
    Some(String::from_utf8_lossy(&out.stdout).into_owned())
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn match_shows_its_stages_on_a_terminal_only() {
    let (s, t) = demo_files();
    let args = ["match", path(&s), path(&t), "--k", "40", "--k-init", "12"];
    // Not a terminal: no progress at all, the JSON on stdout.
    let plain = Command::new(env!("CARGO_BIN_EXE_cfm")).args(args).output().unwrap();
    assert!(plain.status.success());
    let stderr = String::from_utf8_lossy(&plain.stderr);
    assert!(!stderr.contains("eigenbases") && !stderr.contains('\u{1b}'), "{stderr}");
    let json: serde_json::Value = serde_json::from_slice(&plain.stdout).unwrap();
    assert_eq!(json["k"], 40);

    // On a terminal: "cfm match: STAGE (ELAPSED)" lines (the JSON, on the same terminal here,
    // has none of them).
    let Some(shown) = on_a_terminal(&args) else { return };
    let head: String = shown.chars().take(600).collect();
    for stage in ["cfm match: eigenbases", "cfm match: ZoomOut on the samples"] {
        assert!(shown.contains(stage), "no '{stage}' on the terminal: {head}");
    }
    let mut quiet = args.to_vec();
    quiet.push("--quiet");
    let silent = on_a_terminal(&quiet).unwrap();
    let head: String = silent.chars().take(600).collect();
    assert!(!silent.contains("cfm match: ") && !silent.contains("ZoomOut on"), "{head}");
    // The JSON is all that is left: the same object as without a terminal.
    let start = silent.find('{').unwrap();
    let v: serde_json::Value = serde_json::from_str(silent[start..].trim()).unwrap();
    assert_eq!(v["target_to_source"], json["target_to_source"]);
}

#[test]
fn spectrum_shows_its_stage_on_a_terminal() {
    let (s, _) = demo_files();
    let Some(shown) = on_a_terminal(&["spectrum", path(&s), "--k", "30"]) else { return };
    let head: String = shown.chars().take(600).collect();
    assert!(shown.contains("cfm spectrum: 30 eigenpairs of 10242 vertices"), "{head}");
}
