//! The correspondence viewer: its routes over HTTP (`GET /`, the scripts, the geometry of a
//! stored mesh, `POST /evaluate`), `cfm view`, and the page itself in Debian's Chromium, driven
//! by playwright-core (`viewer/test/drive.mjs`) against a server this test starts.
//!
//! The browser test needs `chromium` (`CFM_CHROMIUM`, default `/usr/bin/chromium`), `node`
//! and `viewer/node_modules` (`npm ci` in `viewer/`); without them it skips, unless
//! `CFM_REQUIRE_BROWSER=1` (set by `.ci/run`), when it fails. Its screenshots stay in
//! `target/tmp/viewer/`.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use cfm::mesh::synthetic::{self, DemoPair};
use cfm::service::ServiceConfig;
use serde_json::{Value, json};

use crate::support::server::{Server, expect_problem, off_text};

/// The demo pair (2562 vertices each) and its truth file's text.
fn demo() -> (DemoPair, String) {
    let pair = synthetic::demo_pair(4, 1);
    let truth: String = pair.truth.iter().enumerate().map(|(y, x)| format!("{y} {x}\n")).collect();
    (pair, truth)
}

fn cfm(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_cfm")).args(args).output().unwrap()
}

#[tokio::test]
async fn the_page_and_its_scripts_are_served_without_a_key() {
    let ring = cfm::service::auth::KeyRing::parse("read rrrrrrrrrrrrrrrr\n").unwrap();
    let config = ServiceConfig { keys: Some(std::sync::Arc::new(ring)), ..Default::default() };
    let s = Server::start(config).await;
    let r = s.get("/").await;
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["content-type"], "text/html; charset=utf-8");
    let policy = r.headers()["content-security-policy"].to_str().unwrap().to_owned();
    assert!(policy.contains("connect-src 'self'"), "{policy}");
    let page = r.text().await.unwrap();
    assert!(page.contains(r#"{"imports":{"three":"/viewer/three.js"}}"#), "{page}");
    assert!(page.contains(r#"<script type="module" src="/viewer/viewer.js">"#));
    for (path, body) in
        [("/viewer/three.js", cfm::viewer::THREE_JS), ("/viewer/viewer.js", cfm::viewer::VIEWER_JS)]
    {
        let r = s.get(path).await;
        assert_eq!(r.status(), 200, "{path}");
        assert_eq!(r.headers()["content-type"], "text/javascript; charset=utf-8");
        assert_eq!(r.text().await.unwrap(), body);
    }
    // What the page calls still needs the key.
    expect_problem(s.get("/meshes/00").await, 401, None).await;
}

#[tokio::test]
async fn geometry_returns_the_stored_mesh_exactly() {
    let s = Server::start(ServiceConfig::default()).await;
    let (pair, _) = demo();
    let id = s.upload_raw(&pair.target).await;
    let r = s.get(&format!("/meshes/{id}/geometry")).await;
    assert_eq!(r.status(), 200);
    let g: Value = r.json().await.unwrap();
    assert_eq!(g["id"], id.as_str());
    let v: Vec<f64> = serde_json::from_value(g["vertices"].clone()).unwrap();
    let f: Vec<u32> = serde_json::from_value(g["faces"].clone()).unwrap();
    // The OFF text carries each coordinate to the last bit (Rust's shortest round-trip form).
    let want_v: Vec<f64> = pair.target.0.iter().flatten().copied().collect();
    let want_f: Vec<u32> = pair.target.1.iter().flatten().copied().collect();
    assert_eq!(v, want_v);
    assert_eq!(f, want_f);
    let missing = "0".repeat(64);
    expect_problem(s.get(&format!("/meshes/{missing}/geometry")).await, 404, Some("id")).await;
    expect_problem(s.get("/meshes/xyz/geometry").await, 404, Some("id")).await;
}

#[tokio::test]
async fn evaluate_scores_maps_as_cfm_eval_and_names_bad_input() {
    let s = Server::start(ServiceConfig::default()).await;
    let (pair, truth) = demo();
    let src = s.upload_raw(&pair.source).await;
    let ny = pair.target.0.len();
    // The true map itself: every error 0, the curve 1 everywhere.
    let ev = s
        .post_ok(
            "/evaluate",
            &json!({"source": src, "target_to_source": pair.truth, "truth": truth}),
        )
        .await;
    assert_eq!(ev["rows"].as_array().unwrap().len(), ny);
    assert!(ev["errors"].as_array().unwrap().iter().all(|e| e == 0.0));
    assert_eq!(ev["mean"], 0.0);
    assert!(ev["curve"].as_array().unwrap().iter().all(|c| c == 1.0));
    assert_eq!(ev["auc"], 1.0);

    // A matched map: the same numbers as `cfm eval` on the same files.
    let dir = tempdir("evaluate");
    let (sp, tp, gp) = write_demo(&dir, &pair, &truth);
    let m = cfm(&["match", sp.to_str().unwrap(), tp.to_str().unwrap(), "--quiet"]);
    assert!(m.status.success(), "{}", String::from_utf8_lossy(&m.stderr));
    let map: Value = serde_json::from_slice(&m.stdout).unwrap();
    let mp = dir.join("map.json");
    std::fs::write(&mp, &m.stdout).unwrap();
    let e = cfm(&["eval", sp.to_str().unwrap(), gp.to_str().unwrap(), mp.to_str().unwrap()]);
    assert!(e.status.success(), "{}", String::from_utf8_lossy(&e.stderr));
    let cli: Value = serde_json::from_slice(&e.stdout).unwrap();
    let body = json!({"source": src, "target_to_source": map["target_to_source"], "truth": truth});
    let ev = s.post_ok("/evaluate", &body).await;
    let (a, b) = (ev["mean"].as_f64().unwrap(), cli["mean_error"].as_f64().unwrap());
    assert!(a > 0.0 && (a - b).abs() <= 1e-12 * b, "{a} vs {b}");
    assert_eq!(ev["curve"], cli["curve"]);
    // Every 100th row only.
    let mut some = body.clone();
    some["rows"] = json!(ny / 100);
    let ev = s.post_ok("/evaluate", &some).await;
    let rows = ev["rows"].as_array().unwrap();
    assert!(rows.len() <= ny / 100 + 1 && rows.len() >= ny / 100 - 1, "{}", rows.len());

    let mut bad = body.clone();
    bad["target_to_source"][7] = json!(pair.source.0.len());
    let p =
        expect_problem(s.post_json("/evaluate", &bad).await, 422, Some("target_to_source")).await;
    assert!(p["detail"].as_str().unwrap().contains("target_to_source[7]"), "{p}");
    let mut bad = body.clone();
    bad["truth"] = json!("0 1\n1 x\n");
    let p = expect_problem(s.post_json("/evaluate", &bad).await, 422, Some("truth")).await;
    assert!(p["detail"].as_str().unwrap().contains("line 2"), "{p}");
    let mut bad = body.clone();
    bad["truth"] = json!(format!("{ny} 0\n"));
    expect_problem(s.post_json("/evaluate", &bad).await, 422, Some("truth")).await;
    let mut bad = body;
    bad["source"] = json!("0".repeat(64));
    expect_problem(s.post_json("/evaluate", &bad).await, 404, Some("source")).await;
}

#[test]
fn cfm_view_writes_one_file_and_refuses_maps_that_do_not_fit() {
    let (pair, truth) = demo();
    let dir = tempdir("cfm-view");
    let (sp, tp, gp) = write_demo(&dir, &pair, &truth);
    let (s, t, g) = (sp.to_str().unwrap(), tp.to_str().unwrap(), gp.to_str().unwrap());
    // The true map, with nothing but its two arrays.
    let inverse: Vec<u32> = (0..pair.source.0.len() as u32).map(|x| x % 7).collect();
    let map = json!({"target_to_source": pair.truth, "source_to_target": inverse});
    let mp = dir.join("map.json");
    std::fs::write(&mp, map.to_string()).unwrap();
    let out = dir.join("view.html");
    let o =
        cfm(&["view", s, t, mp.to_str().unwrap(), "--truth", g, "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let page = std::fs::read_to_string(&out).unwrap();
    let data = embedded(&page);
    assert_eq!(data["source"]["vertices"].as_array().unwrap().len(), 3 * pair.source.0.len());
    assert_eq!(data["report"]["n_target"], pair.target.0.len());
    // Its own orientation score, for a map without diagnostics: the true map keeps it.
    assert!(data["report"]["diagnostics"]["orientation"].as_f64().unwrap() > 0.9, "{data}");
    assert_eq!(data["evaluation"]["mean"], 0.0);
    assert!(!page.contains("/viewer/three.js"), "the file must not need the server");

    let short = json!({"target_to_source": pair.truth[..10]});
    std::fs::write(&mp, short.to_string()).unwrap();
    let o = cfm(&["view", s, t, mp.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("target_to_source has 10 entries, but the target has 2562"), "{err}");
    let wrong = json!({"target_to_source": pair.truth, "source_to_target": [pair.target.0.len()]});
    std::fs::write(&mp, wrong.to_string()).unwrap();
    let o = cfm(&["view", s, t, mp.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("source_to_target has 1 entries"));
}

/// The JSON the page embeds.
fn embedded(page: &str) -> Value {
    let start = page.find(r#"id="cfm-data">"#).unwrap() + r#"id="cfm-data">"#.len();
    let end = start + page[start..].find("</script>").unwrap();
    serde_json::from_str(&page[start..end]).unwrap()
}

fn tempdir(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn write_demo(dir: &Path, pair: &DemoPair, truth: &str) -> (PathBuf, PathBuf, PathBuf) {
    let (s, t, g) = (dir.join("source.off"), dir.join("target.off"), dir.join("truth.txt"));
    std::fs::write(&s, off_text(&pair.source)).unwrap();
    std::fs::write(&t, off_text(&pair.target)).unwrap();
    std::fs::write(&g, truth).unwrap();
    (s, t, g)
}

/// `node` and Chromium, or `None` after printing why the browser test is skipped (a panic
/// under `CFM_REQUIRE_BROWSER=1`).
fn browser_or_skip(test: &str) -> Option<PathBuf> {
    let chromium =
        std::env::var_os("CFM_CHROMIUM").map_or("/usr/bin/chromium".into(), PathBuf::from);
    let modules = Path::new(env!("CARGO_MANIFEST_DIR")).join("viewer/node_modules/playwright-core");
    let node = Command::new("node").arg("--version").output().is_ok_and(|o| o.status.success());
    let why = if !chromium.is_file() {
        format!("no Chromium at {} (set CFM_CHROMIUM)", chromium.display())
    } else if !node {
        "no node on the PATH".into()
    } else if !modules.is_dir() {
        "viewer/node_modules is missing (run npm ci in viewer/)".into()
    } else {
        return Some(chromium);
    };
    if std::env::var("CFM_REQUIRE_BROWSER").is_ok_and(|v| v == "1") {
        panic!("{test}: {why}, and CFM_REQUIRE_BROWSER=1 requires it");
    }
    println!("SKIPPED {test}: {why}");
    None
}

/// A decoded screenshot (RGB, 8 bits).
struct Shot {
    width: usize,
    height: usize,
    rgb: Vec<u8>,
}

impl Shot {
    fn load(path: &str) -> Shot {
        let decoder =
            png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        let channels = info.color_type.samples();
        assert_eq!(info.bit_depth, png::BitDepth::Eight);
        let rgb =
            buf[..info.buffer_size()].chunks(channels).flat_map(|p| [p[0], p[1], p[2]]).collect();
        Shot { width: info.width as usize, height: info.height as usize, rgb }
    }

    fn at(&self, x: usize, y: usize) -> [u8; 3] {
        let i = 3 * (y.min(self.height - 1) * self.width + x.min(self.width - 1));
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    /// The chromaticity of the pixel at page position (x, y), averaged over its 3×3
    /// neighbourhood in linear light: Lambert shading scales linear RGB, so this is the
    /// vertex colour's, whatever the light.
    fn chroma(&self, x: f64, y: f64) -> [f64; 3] {
        let lin = |c: u8| {
            let c = c as f64 / 255.0;
            if c <= 0.04045 { c / 12.92 } else { ((c + 0.055) / 1.055).powf(2.4) }
        };
        let mut sum = [0.0; 3];
        for dy in -1..=1 {
            for dx in -1..=1 {
                let p = self.at((x + dx as f64) as usize, (y + dy as f64) as usize);
                for c in 0..3 {
                    sum[c] += lin(p[c]);
                }
            }
        }
        let total: f64 = sum.iter().sum();
        sum.map(|s| s / total.max(1e-9))
    }
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    a.iter().zip(&b).map(|(p, q)| (p - q).powi(2)).sum::<f64>().sqrt()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The drawn (non-white) pixels of each half of the canvas.
fn drawn(shot: &Shot, canvas: &Value) -> [Vec<[u8; 3]>; 2] {
    let (x0, y0) = (canvas["x"].as_f64().unwrap(), canvas["y"].as_f64().unwrap());
    let (w, h) = (canvas["width"].as_f64().unwrap(), canvas["height"].as_f64().unwrap());
    let mut out = [Vec::new(), Vec::new()];
    for y in (y0 as usize + 2)..((y0 + h) as usize - 2) {
        for x in (x0 as usize + 2)..((x0 + w) as usize - 2) {
            let p = shot.at(x, y);
            if p.iter().any(|&c| c < 245) {
                out[usize::from(x as f64 >= x0 + w / 2.0)].push(p);
            }
        }
    }
    out
}

/// Checks a screenshot of a drawn result: both shapes cover part of their half of the canvas
/// in varied colours, and the pixels where a true pair's source and target vertices are drawn
/// carry the same colour, much closer than the pixels of unrelated vertices.
fn check_drawing(name: &str, run: &Value) {
    assert_eq!(run["state"], "ready", "{name}: {run}");
    let shot = Shot::load(run["screenshot"].as_str().unwrap());
    let canvas = &run["canvas"];
    let half_area = canvas["width"].as_f64().unwrap() / 2.0 * canvas["height"].as_f64().unwrap();
    for (side, pixels) in drawn(&shot, canvas).iter().enumerate() {
        let share = pixels.len() as f64 / half_area;
        assert!(share > 0.04, "{name}: side {side} covers {share:.3} of its half");
    }
    let p = &run["projections"];
    let (src, tgt) = (p["source"].as_array().unwrap(), p["target"].as_array().unwrap());
    let seen = |v: &Value| v["visible"] == true && v["facing"].as_f64().unwrap() > 0.5;
    let pairs: Vec<([f64; 3], [f64; 3])> = src
        .iter()
        .zip(tgt)
        .filter(|(s, t)| seen(s) && seen(t))
        .map(|(s, t)| {
            let at = |v: &Value| shot.chroma(v["x"].as_f64().unwrap(), v["y"].as_f64().unwrap());
            (at(s), at(t))
        })
        .collect();
    assert!(pairs.len() >= 20, "{name}: only {} pairs visible on both sides", pairs.len());
    let n = pairs.len();
    let same = median(pairs.iter().map(|(a, b)| distance(*a, *b)).collect());
    let other = median((0..n).map(|i| distance(pairs[i].0, pairs[(i + n / 2) % n].1)).collect());
    println!(
        "{name}: {n} visible pairs, chromaticity distance {same:.4} (true pairs) against {other:.4} (unrelated)"
    );
    assert!(other > 0.05, "{name}: the colours hardly vary ({other:.4})");
    assert!(same < 0.03 && same < 0.25 * other, "{name}: {same:.4} against {other:.4}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_viewer_in_chromium_draws_corresponding_colours_and_shows_problems() {
    let test = "viewer::the_viewer_in_chromium_draws_corresponding_colours_and_shows_problems";
    let Some(chromium) = browser_or_skip(test) else { return };
    let s = Server::start(ServiceConfig { workers: 2, ..Default::default() }).await;
    let dir = tempdir("viewer");
    let (pair, truth) = demo();
    let (sp, tp, gp) = write_demo(&dir, &pair, &truth);
    let broken = dir.join("broken.off");
    std::fs::write(&broken, "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n").unwrap();
    // What the server says of those bytes, uploaded as the page uploads them.
    let r = s
        .client
        .post(s.url("/meshes?format=off"))
        .header("content-type", "application/octet-stream")
        .body(std::fs::read(&broken).unwrap())
        .send()
        .await
        .unwrap();
    let said = expect_problem(r, 422, None).await;
    // The target is stored beforehand: the page names it by its id.
    let target_id = s.upload_raw(&pair.target).await;

    // The self-contained file of the same pair, from `cfm match` and `cfm view`.
    let m = cfm(&["match", sp.to_str().unwrap(), tp.to_str().unwrap(), "--quiet"]);
    assert!(m.status.success());
    let mp = dir.join("map.json");
    std::fs::write(&mp, &m.stdout).unwrap();
    let html = dir.join("standalone.html");
    let v = cfm(&[
        "view",
        sp.to_str().unwrap(),
        tp.to_str().unwrap(),
        mp.to_str().unwrap(),
        "--truth",
        gp.to_str().unwrap(),
        "--out",
        html.to_str().unwrap(),
    ]);
    assert!(v.status.success(), "{}", String::from_utf8_lossy(&v.stderr));

    // The source and its mirror image, matched vertex to vertex: a mirrored map.
    let (mut verts, faces) = pair.source.clone();
    for v in &mut verts {
        v[0] = -v[0];
    }
    let mirror = dir.join("mirror.off");
    std::fs::write(&mirror, off_text(&(verts, faces))).unwrap();
    let identity: Vec<u32> = (0..pair.source.0.len() as u32).collect();
    let ip = dir.join("identity.json");
    let map = json!({"target_to_source": identity, "source_to_target": identity});
    std::fs::write(&ip, map.to_string()).unwrap();
    let mirrored = dir.join("mirrored.html");
    let v = cfm(&[
        "view",
        sp.to_str().unwrap(),
        mirror.to_str().unwrap(),
        ip.to_str().unwrap(),
        "--out",
        mirrored.to_str().unwrap(),
    ]);
    assert!(v.status.success(), "{}", String::from_utf8_lossy(&v.stderr));

    // Every 8th target vertex with its true source vertex.
    let pairs: Vec<[u32; 2]> =
        (0..pair.truth.len()).step_by(8).map(|y| [pair.truth[y], y as u32]).collect();
    let config = json!({
        "url": s.url("/"),
        "source": sp, "target": tp, "target_id": target_id, "truth": gp, "broken": broken,
        "standalone": format!("file://{}", html.display()),
        "mirrored": format!("file://{}", mirrored.display()),
        "out": dir,
        "pairs": pairs,
    });
    let config_path = dir.join("config.json");
    std::fs::write(&config_path, config.to_string()).unwrap();
    let driver = Path::new(env!("CARGO_MANIFEST_DIR")).join("viewer/test/drive.mjs");
    let run = tokio::task::spawn_blocking(move || {
        let mut child = Command::new("node")
            .arg(&driver)
            .arg(&config_path)
            .env("CFM_CHROMIUM", &chromium)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let t = Instant::now();
        let status = loop {
            if let Some(status) = child.try_wait().unwrap() {
                break status;
            }
            if t.elapsed() > Duration::from_secs(400) {
                let _ = child.kill();
                panic!("the browser run took over 400 s");
            }
            std::thread::sleep(Duration::from_millis(100));
        };
        let mut err = String::new();
        if let Some(mut e) = child.stderr.take() {
            use std::io::Read;
            let _ = e.read_to_string(&mut err);
        }
        (status, err, t.elapsed())
    });
    let (status, err, took) = run.await.unwrap();
    assert!(status.success(), "the driver failed after {took:?}: {err}");
    let result: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("result.json")).unwrap()).unwrap();
    for run in ["served", "heat", "broken", "standalone", "mirrored"] {
        println!("screenshot {run}: {}", result[run]["screenshot"].as_str().unwrap_or("none"));
    }
    // No page reports an error, but the browser's own line on the broken upload's 422.
    for e in result["pageErrors"].as_array().unwrap() {
        let text = e["text"].as_str().unwrap();
        let expected = e["stage"] == "broken" && text.contains("status of 422");
        assert!(expected, "the page reported: {e}");
    }

    check_drawing("served", &result["served"]);
    check_drawing("standalone", &result["standalone"]);
    let served = &result["served"]["text"];
    assert!(served["facts"].as_str().unwrap().contains("orientation score"), "{served}");
    assert!(served["curve"].as_str().unwrap().starts_with("mean error 0.0"), "{served}");
    // The demo pair is not mirrored: no warning.
    assert_eq!(served["warning"], Value::Null, "{served}");

    // The heat map: the source grey, the target in the colour map's colours.
    let heat = &result["heat"];
    let shot = Shot::load(heat["screenshot"].as_str().unwrap());
    let [source, target] = drawn(&shot, &heat["canvas"]);
    let grey = source.iter().filter(|p| p[0].abs_diff(p[1]) < 4 && p[1].abs_diff(p[2]) < 4).count();
    assert!(grey as f64 > 0.95 * source.len() as f64, "{grey} of {}", source.len());
    // Viridis has more blue than red below 0.7 of its range (the demo's errors are small).
    let low = target.iter().filter(|p| p[2] > p[0]).count();
    assert!(low as f64 > 0.8 * target.len() as f64, "{low} of {}", target.len());

    // The mirrored map is drawn, with the warning.
    let warning = result["mirrored"]["text"]["warning"].as_str().unwrap_or_default();
    assert!(warning.contains("is -1.00: the map is probably mirrored"), "{}", result["mirrored"]);

    // The broken upload: the server's own words on the page.
    let parts = &result["broken"]["problemParts"];
    assert_eq!(result["broken"]["state"], "error");
    assert_eq!(parts["title"], said["title"], "{parts}");
    assert_eq!(parts["detail"], said["detail"], "{parts}");
    assert!(parts["meta"].as_str().unwrap().contains("HTTP 422"), "{parts}");
}
