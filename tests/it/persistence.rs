//! Uploaded meshes kept in the cache directory: a 201 survives a restart and an eviction from
//! memory; the directory's byte cap holds for bases and meshes together (bases go first, an
//! upload that does not fit is a 507); files are private to their owner; DELETE removes the
//! file; a damaged mesh file is a 404, never a crash.

use std::path::{Path, PathBuf};

use crate::support::server::*;
use cfm::mesh::synthetic::{self, RawMesh};
use cfm::service::ServiceConfig;
use reqwest::StatusCode;
use serde_json::{Value, json};

fn tempdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cfm-persist-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Bytes of the files under `dir`, subdirectories included.
fn tree_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| {
            let m = e.metadata().unwrap();
            if m.is_dir() { tree_bytes(&e.path()) } else { m.len() }
        })
        .sum()
}

/// Paths under `dir`, subdirectories included (and listed).
fn tree(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(tree(&p));
        }
        out.push(p);
    }
    out
}

/// The `i`-th of a family of distinct small meshes (an icosphere, scaled).
fn sphere(i: usize) -> RawMesh {
    let (v, f) = synthetic::icosphere(2);
    let s = 1.0 + 0.01 * i as f64;
    (v.into_iter().map(|p| p.map(|x| x * s)).collect(), f)
}

fn mesh_file(dir: &Path, id: &str) -> PathBuf {
    dir.join("meshes").join(format!("{id}.mesh"))
}

async fn metric(srv: &Server, name: &str) -> f64 {
    let text = srv.get("/metrics").await.text().await.unwrap();
    text.lines()
        .find_map(|l| l.strip_prefix(name).and_then(|r| r.strip_prefix(' ')))
        .unwrap_or_else(|| panic!("no metric {name}:\n{text}"))
        .parse()
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stored_mesh_survives_a_restart_and_an_eviction_from_memory() {
    let dir = tempdir("restart");
    let m = sphere(0);
    let (id, info) = {
        let srv = Server::start_with_cache_dir(ServiceConfig::default(), &dir).await;
        let info = srv.upload(&obj_text(&m), "model/obj").await;
        let id = info["id"].as_str().unwrap().to_owned();
        assert!(mesh_file(&dir, &id).exists());
        assert_eq!(metric(&srv, "cfm_mesh_store_persisted").await, 1.0);
        (id, info)
    };
    // A new server on the same directory knows the mesh without an upload.
    let srv = Server::start_with_cache_dir(ServiceConfig::default(), &dir).await;
    assert_eq!(srv.state.meshes.entries(), 0);
    let r = srv.get(&format!("/meshes/{id}")).await;
    assert_eq!(r.status(), StatusCode::OK);
    let got: Value = r.json().await.unwrap();
    assert_eq!(got, info, "the same summary, the upload's format included");
    assert_eq!(got["format"], "obj");
    let s = srv.post_ok("/spectrum", &json!({"mesh": id, "k": 12})).await;
    assert_eq!(s["eigenvalues"].as_array().unwrap().len(), 12);
    assert_eq!(s["cache"], "miss");
    assert_eq!(metric(&srv, "cfm_mesh_store_persisted").await, 1.0);
    drop(srv);

    // A memory store too small for any mesh: every use reads the mesh back from disk.
    let tiny = ServiceConfig { store_bytes: 1, ..ServiceConfig::default() };
    let srv = Server::start_with_cache_dir(tiny, &dir).await;
    let other = srv.upload_raw(&sphere(1)).await;
    for mid in [&id, &other] {
        let r = srv.get(&format!("/meshes/{mid}")).await;
        assert_eq!(r.status(), StatusCode::OK, "{mid}");
    }
    let s = srv.post_ok("/spectrum", &json!({"mesh": other, "k": 12})).await;
    assert_eq!(s["cache"], "miss");
    // The first mesh's basis is read from the directory, not computed: not a miss.
    let s = srv.post_ok("/spectrum", &json!({"mesh": id, "k": 12})).await;
    assert_eq!(s["cache"], "tier");
    assert_eq!(metric(&srv, "cfm_basis_cache_misses_total").await, 1.0);
    assert_eq!(metric(&srv, "cfm_basis_tier_loads_total").await, 1.0);
    drop(srv);
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_cache_dir_cap_holds_bases_go_first_and_a_full_store_is_507() {
    let dir = tempdir("cap");
    let cap: u64 = 200_000;
    let config = ServiceConfig { cache_dir_bytes: cap, ..ServiceConfig::default() };
    let srv = Server::start_with_cache_dir(config, &dir).await;
    assert_eq!(metric(&srv, "cfm_cache_dir_capacity_bytes").await, cap as f64);
    // Bases (about 40 kB each) and meshes (about 8 kB each): the bases are evicted.
    let mut ids = Vec::new();
    for i in 0..10 {
        let id = srv.upload_raw(&sphere(i)).await;
        srv.post_ok("/spectrum", &json!({"mesh": id, "k": 30})).await;
        let used = tree_bytes(&dir);
        assert!(used <= cap, "{used} bytes in the directory after mesh {i}, cap {cap}");
        ids.push(id);
    }
    assert!(metric(&srv, "cfm_cache_dir_bases").await < 10.0);
    // Meshes only: they fill the cap, then uploads are refused, and every stored mesh stays.
    let mut refused = None;
    for i in 10..60 {
        let r = srv.post_raw("/meshes", &off_text(&sphere(i)), "model/off").await;
        if r.status() == StatusCode::CREATED {
            let v: Value = r.json().await.unwrap();
            ids.push(v["id"].as_str().unwrap().to_owned());
        } else {
            let p = expect_problem(r, 507, None).await;
            assert_eq!(p["type"], "urn:cfm:problem:insufficient-storage");
            refused = Some(i);
            break;
        }
        assert!(tree_bytes(&dir) <= cap);
    }
    let refused = refused.expect("the cap must refuse an upload");
    assert!(tree_bytes(&dir) <= cap);
    assert_eq!(metric(&srv, "cfm_cache_dir_bases").await, 0.0, "bases are evicted first");
    for id in &ids {
        assert_eq!(srv.get(&format!("/meshes/{id}")).await.status(), StatusCode::OK);
    }
    // A delete makes room again.
    let r = srv.client.delete(srv.url(&format!("/meshes/{}", ids[0]))).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::NO_CONTENT);
    srv.upload_raw(&sphere(refused)).await;
    assert!(tree_bytes(&dir) <= cap);
    let used = metric(&srv, "cfm_cache_dir_bytes").await;
    assert_eq!(used, tree_bytes(&dir) as f64);
    drop(srv);
    let _ = std::fs::remove_dir_all(&dir);
}

#[cfg(unix)]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cache_files_are_private_to_their_owner() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempdir("mode");
    let srv = Server::start_with_cache_dir(ServiceConfig::default(), &dir).await;
    let id = srv.upload_raw(&sphere(0)).await;
    srv.post_ok("/spectrum", &json!({"mesh": id, "k": 8})).await;
    let paths = tree(&dir);
    assert!(paths.iter().any(|p| p.extension().is_some_and(|e| e == "basis")), "{paths:?}");
    assert!(paths.iter().any(|p| p.extension().is_some_and(|e| e == "mesh")), "{paths:?}");
    let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode(&dir), 0o700);
    for p in paths {
        let want = if p.is_dir() { 0o700 } else { 0o600 };
        assert_eq!(mode(&p), want, "{}", p.display());
    }
    drop(srv);
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn delete_removes_the_disk_copy() {
    let dir = tempdir("delete");
    let srv = Server::start_with_cache_dir(ServiceConfig::default(), &dir).await;
    let id = srv.upload_raw(&sphere(0)).await;
    let file = mesh_file(&dir, &id);
    assert!(file.exists());
    let r = srv.client.delete(srv.url(&format!("/meshes/{id}"))).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::NO_CONTENT);
    assert!(!file.exists());
    assert_eq!(metric(&srv, "cfm_mesh_store_persisted").await, 0.0);
    let r = srv.client.delete(srv.url(&format!("/meshes/{id}"))).send().await.unwrap();
    expect_problem(r, 404, Some("id")).await;
    drop(srv);
    let srv = Server::start_with_cache_dir(ServiceConfig::default(), &dir).await;
    expect_problem(srv.get(&format!("/meshes/{id}")).await, 404, Some("id")).await;
    drop(srv);
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_damaged_mesh_file_is_a_404_and_is_replaced_by_a_new_upload() {
    let dir = tempdir("corrupt");
    let (a, b) = (sphere(0), sphere(1));
    let (ida, idb) = {
        let srv = Server::start_with_cache_dir(ServiceConfig::default(), &dir).await;
        (srv.upload_raw(&a).await, srv.upload_raw(&b).await)
    };
    // One file with a flipped byte, one truncated.
    let (fa, fb) = (mesh_file(&dir, &ida), mesh_file(&dir, &idb));
    let mut bytes = std::fs::read(&fa).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x40;
    std::fs::write(&fa, &bytes).unwrap();
    let bytes = std::fs::read(&fb).unwrap();
    std::fs::write(&fb, &bytes[..bytes.len() - 10]).unwrap();

    let srv = Server::start_with_cache_dir(ServiceConfig::default(), &dir).await;
    expect_problem(srv.get(&format!("/meshes/{ida}")).await, 404, Some("id")).await;
    let r = srv.post_json("/spectrum", &json!({"mesh": idb, "k": 8})).await;
    expect_problem(r, 404, Some("mesh")).await;
    assert!(!fa.exists() && !fb.exists(), "damaged files are deleted");
    assert_eq!(srv.get("/healthz").await.status(), StatusCode::OK);
    // Uploading again stores a good copy.
    assert_eq!(srv.upload_raw(&a).await, ida);
    assert!(fa.exists());
    drop(srv);
    let srv = Server::start_with_cache_dir(ServiceConfig::default(), &dir).await;
    assert_eq!(srv.get(&format!("/meshes/{ida}")).await.status(), StatusCode::OK);
    drop(srv);
    let _ = std::fs::remove_dir_all(&dir);
}
