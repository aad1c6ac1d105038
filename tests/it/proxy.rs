//! Large meshes through proxies: the simplifier (`mesh::simplify`), the lift of a proxy map
//! to the full meshes (`pipeline::proxy::lift_pointmap`), and the proxied pipeline through
//! the library, the binary and the service, on the synthetic demo pair (10 242 vertices per
//! shape at level 5, a bent limb, unrelated triangulations).

use std::collections::HashSet;
use std::process::Command;

use cfm::mesh::simplify::{self, Proxy};
use cfm::mesh::synthetic::{self, DemoPair};
use cfm::mesh::{MeshOptions, TriMesh};
use cfm::pipeline::proxy::lift_pointmap;
use cfm::pipeline::{self, MatchOptions, ProxyPlan};

fn trimesh(m: &synthetic::RawMesh) -> TriMesh {
    TriMesh::try_new(m.0.clone(), m.1.clone(), &MeshOptions::default()).unwrap()
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Mean edge length (each face's three edges).
fn mean_edge(m: &TriMesh) -> f64 {
    let v = m.vertices();
    let s: f64 = m
        .faces()
        .iter()
        .map(|f| (0..3).map(|i| dist(v[f[i] as usize], v[f[(i + 1) % 3] as usize])).sum::<f64>())
        .sum();
    s / (3 * m.n_faces()) as f64
}

/// V − E + F.
fn euler(m: &TriMesh) -> i64 {
    let mut edges = HashSet::new();
    for f in m.faces() {
        for i in 0..3 {
            let (a, b) = (f[i], f[(i + 1) % 3]);
            edges.insert((a.min(b), a.max(b)));
        }
    }
    m.n_vertices() as i64 - edges.len() as i64 + m.n_faces() as i64
}

#[test]
fn a_proxy_keeps_original_vertices_and_the_topology() {
    let pair = synthetic::demo_pair(5, 3);
    let m = trimesh(&pair.source);
    assert_eq!(m.n_vertices(), 10242);
    let p = simplify::simplify(&m, 2000).unwrap();
    let n = p.mesh.n_vertices();
    assert!((1900..=2200).contains(&n), "{n} proxy vertices for a target of 2000");
    assert_eq!(p.original.len(), n);
    assert!(p.original.windows(2).all(|w| w[0] < w[1]), "originals strictly increasing");
    for (i, &o) in p.original.iter().enumerate() {
        assert_eq!(p.mesh.vertices()[i], m.vertices()[o as usize], "proxy vertex {i}");
    }
    // A closed genus-0 surface stays one: V − E + F = 2.
    assert_eq!(euler(&m), 2);
    assert_eq!(euler(&p.mesh), 2);
    // Coarser by about √(n / n_proxy) in edge length (regular triangles).
    let ratio = mean_edge(&p.mesh) / mean_edge(&m);
    assert!((1.8..3.0).contains(&ratio), "edge ratio {ratio}");
    // Deterministic.
    assert_eq!(simplify::simplify(&m, 2000).unwrap(), p);
}

#[test]
fn a_small_mesh_is_its_own_proxy_and_tiny_targets_are_refused() {
    let m = trimesh(&synthetic::icosphere(2));
    let p = simplify::simplify(&m, m.n_vertices()).unwrap();
    assert_eq!(p.mesh, m);
    assert_eq!(p.original, (0..m.n_vertices() as u32).collect::<Vec<_>>());
    let e = simplify::simplify(&m, 3).unwrap_err();
    assert!(e.to_string().contains("at least 4 vertices"), "{e}");
}

#[test]
fn lifting_the_identity_of_a_proxy_stays_within_a_proxy_edge() {
    let m = trimesh(&synthetic::demo_pair(5, 3).source);
    let p = simplify::simplify(&m, 2000).unwrap();
    let id: Vec<u32> = (0..p.mesh.n_vertices() as u32).collect();
    let lifted = lift_pointmap((&m, &p), (&m, &p), &id);
    assert_eq!(lifted.len(), m.n_vertices());
    // Proxy vertices map to themselves exactly.
    for &o in &p.original {
        assert_eq!(lifted[o as usize], o);
    }
    let h = mean_edge(&m);
    let d: Vec<f64> = (0..m.n_vertices())
        .map(|v| dist(m.vertices()[v], m.vertices()[lifted[v] as usize]))
        .collect();
    let mean = d.iter().sum::<f64>() / d.len() as f64;
    let same = lifted.iter().enumerate().filter(|&(v, &x)| v as u32 == x).count();
    // The blend lands on the proxy surface next to v: most vertices come back to themselves,
    // the others to a neighbour, never farther than a proxy edge.
    assert!(same as f64 > 0.6 * m.n_vertices() as f64, "{same} fixed points");
    assert!(mean < 0.25 * h, "mean displacement {mean} against edge {h}");
    let worst = d.iter().copied().fold(0.0, f64::max);
    assert!(worst < mean_edge(&p.mesh), "worst displacement {worst}");
}

/// Mean distance (on the undeformed target shape, so in the source's units) between the
/// source vertex a target vertex is mapped to and its true partner, over the target.
fn mean_error(pair: &DemoPair, t2s: &[u32]) -> f64 {
    let src = &pair.source.0;
    t2s.iter().zip(&pair.truth).map(|(&x, &t)| dist(src[x as usize], src[t as usize])).sum::<f64>()
        / t2s.len() as f64
}

fn opts(plan: ProxyPlan) -> MatchOptions {
    MatchOptions { k: 40, k_init: 12, proxy: plan, ..Default::default() }
}

#[test]
fn a_proxied_match_is_close_to_the_full_resolution_one() {
    let pair = synthetic::demo_pair(5, 7);
    let (x, y) = (trimesh(&pair.source), trimesh(&pair.target));
    let full = pipeline::match_shapes(&x, &y, &opts(ProxyPlan::default()), None).unwrap();
    assert_eq!(full.diagnostics.proxy, None, "10 242 vertices are below the default threshold");
    let plan = ProxyPlan { above: 5000, vertices: 3000 };
    let r = pipeline::match_shapes(&x, &y, &opts(plan), None).unwrap();
    let (px, py) = r.diagnostics.proxy.expect("both meshes are above the threshold");
    assert!((2800..=3300).contains(&px) && (2800..=3300).contains(&py), "{px}, {py}");
    assert_eq!((r.target_to_source.len(), r.source_to_target.len()), (10242, 10242));
    assert!(r.target_to_source.iter().chain(&r.source_to_target).all(|&v| v < 10242));
    let stages: Vec<&str> = r.seconds.iter().map(|s| s.0).collect();
    assert!(stages.contains(&"proxy") && stages.contains(&"lift"), "{stages:?}");
    let (e_full, e_proxy) =
        (mean_error(&pair, &full.target_to_source), mean_error(&pair, &r.target_to_source));
    let h = mean_edge(&x);
    // The full-resolution map is good to about two edges (measured 2.05, the truth itself is
    // good to about one); the proxied one (measured 1.95) may lose half an edge on top.
    assert!(e_full < 2.5 * h, "full-resolution error {e_full} against edge {h}");
    assert!(e_proxy < e_full + 0.5 * h, "proxied error {e_proxy}, full {e_full}, edge {h}");
    assert!(r.diagnostics.orientation > 0.8, "orientation {}", r.diagnostics.orientation);
    // Only the large mesh gets a proxy when the other is below the threshold.
    let small = trimesh(&synthetic::demo_pair(4, 7).target);
    let r = pipeline::match_shapes(&x, &small, &opts(plan), None).unwrap();
    let (px, py) = r.diagnostics.proxy.unwrap();
    assert!(px < 3300 && py == small.n_vertices(), "{px}, {py}");
    assert_eq!(r.target_to_source.len(), small.n_vertices());
    assert_eq!(r.source_to_target.len(), 10242);
}

#[test]
fn landmarks_and_user_fields_follow_the_proxy() {
    let pair = synthetic::demo_pair(5, 7);
    let (x, y) = (trimesh(&pair.source), trimesh(&pair.target));
    let plan = ProxyPlan { above: 5000, vertices: 3000 };
    let proxies = pipeline::Proxies::new(&x, &y, &plan).unwrap();
    let (px, py) = (proxies.source.as_ref().unwrap(), proxies.target.as_ref().unwrap());
    // Landmark t on the target: its truth partner on the source.
    let lm: Vec<(usize, usize)> =
        [17usize, 4000, 9000].iter().map(|&t| (pair.truth[t] as usize, t)).collect();
    let mut o = opts(plan);
    o.landmarks = lm.clone();
    let f = faer::Mat::<f64>::from_fn(10242, 2, |i, j| (i * (j + 1)) as f64);
    o.descriptors.user_fields = Some((f.clone(), f.clone()));
    let w = proxies.working_options(&x, &y, &o);
    for (&(s, t), &(ps, pt)) in lm.iter().zip(&w.landmarks) {
        let near = |p: &Proxy, m: &TriMesh, v: usize, q: usize| {
            dist(m.vertices()[v], p.mesh.vertices()[q]) < mean_edge(&p.mesh)
        };
        assert!(near(px, &x, s, ps) && near(py, &y, t, pt), "landmark {s} -> {ps}, {t} -> {pt}");
    }
    let (fx, fy) = w.descriptors.user_fields.as_ref().unwrap();
    assert_eq!((fx.nrows(), fy.nrows()), (px.original.len(), py.original.len()));
    for (i, &v) in px.original.iter().enumerate() {
        assert_eq!(fx[(i, 1)], f[(v as usize, 1)]);
    }
    let r = pipeline::match_shapes(&x, &y, &o, None).unwrap();
    assert_eq!(r.target_to_source.len(), 10242);
}

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("cfm-proxy-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn cfm_match_takes_the_proxy_flags() {
    let pair = synthetic::demo_pair(5, 7);
    let (sp, tp) = (tmp("src.off"), tmp("tgt.off"));
    std::fs::write(&sp, synthetic::off_text(&pair.source)).unwrap();
    std::fs::write(&tp, synthetic::off_text(&pair.target)).unwrap();
    let run = |extra: &[&str]| {
        let mut args = vec!["match", sp.to_str().unwrap(), tp.to_str().unwrap(), "--k", "40"];
        args.extend_from_slice(&["--k-init", "12"]);
        args.extend_from_slice(extra);
        Command::new(env!("CARGO_BIN_EXE_cfm")).args(&args).output().unwrap()
    };
    let out = run(&["--proxy-above", "5000", "--proxy-vertices", "3000"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(json["target_to_source"].as_array().unwrap().len(), 10242);
    assert_eq!(json["n_source"], 10242);
    let proxy = &json["diagnostics"]["proxy"];
    assert!(proxy["source_vertices"].as_u64().unwrap() < 3300, "{proxy}");
    assert!(json["seconds"]["lift"].as_f64().unwrap() >= 0.0);
    // The same pair without proxies (0 = never) has no proxy field.
    let out = run(&["--proxy-above", "0", "--zoomout-samples", "500"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(json["diagnostics"].get("proxy").is_none(), "{}", json["diagnostics"]);
    let out = run(&["--proxy-above", "5000", "--proxy-vertices", "3"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--proxy-vertices needs at least 4"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_service_matches_large_meshes_through_proxies() {
    use crate::support::server::Server;
    use cfm::service::ServiceConfig;
    let plan = ProxyPlan { above: 5000, vertices: 3000 };
    let srv = Server::start(ServiceConfig { proxy: plan, ..Default::default() }).await;
    let pair = synthetic::demo_pair(5, 7);
    let ids = (srv.upload_raw(&pair.source).await, srv.upload_raw(&pair.target).await);
    let body =
        serde_json::json!({"source": ids.0, "target": ids.1, "options": {"k": 40, "k_init": 12}});
    let m = srv.post_ok("/match", &body).await;
    crate::support::server::check_match_object(&m, 10242, 10242, 40);
    assert!(m["diagnostics"]["proxy"]["target_vertices"].as_u64().unwrap() < 3300);
    assert!(m["seconds"]["proxy"].as_f64().is_some() && m["seconds"]["lift"].as_f64().is_some());
    // The same as the library's proxied match.
    let (x, y) = (trimesh(&pair.source), trimesh(&pair.target));
    let r = pipeline::match_shapes(&x, &y, &opts(plan), None).unwrap();
    let t2s: Vec<u32> = serde_json::from_value(m["target_to_source"].clone()).unwrap();
    assert_eq!(t2s, r.target_to_source);
    // The second request finds the proxies' bases in the cache.
    let r = srv.post_json("/match", &body).await;
    assert_eq!(r.headers()["x-cfm-basis-cache"], "source=hit, target=hit");
}
