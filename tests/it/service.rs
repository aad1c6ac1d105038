//! Integration tests of `cfm serve`: the real server on 127.0.0.1:0, driven with reqwest, on
//! synthetic meshes (no data folder needed).

use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use crate::support::server::*;
use cfm::mesh::synthetic;
use cfm::service::ServiceConfig;
use reqwest::StatusCode;
use reqwest::multipart::{Form, Part};
use serde_json::{Value, json};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn full_flow_upload_match_and_cache() {
    let srv = Server::start(ServiceConfig::default()).await;
    let src = bumpy_torus();
    let moved = synthetic::transform(&src, [1.0, 2.0, 0.5], 0.8, 2.5, [3.0, -1.0, 0.5]);
    let (tgt, perm) = synthetic::permute(&moved, 5);
    let (so, to) = (off_text(&src), off_text(&tgt));

    let a = srv.upload(&so, "model/off").await;
    assert_eq!(a["n_vertices"], src.0.len());
    assert_eq!(a["n_faces"], src.1.len());
    assert_eq!(a["components"], 1);
    assert_eq!(a["boundary_edges"], 0);
    assert!(a["area"].as_f64().unwrap() > 0.0);
    // The same content (even in another format, sniffed) gives the same id; the answer
    // reports this upload's format, the stored record stays the first upload's.
    let mut again = srv.upload(&obj_text(&src), "application/octet-stream").await;
    assert_eq!(again["format"], "obj");
    again["format"] = json!("off");
    assert_eq!(again, a);
    let b = srv.upload(&to, "text/plain").await;
    let (ida, idb) = (a["id"].as_str().unwrap(), b["id"].as_str().unwrap());
    assert_ne!(ida, idb);
    let got = srv.get(&format!("/meshes/{ida}")).await;
    assert_eq!(got.status(), StatusCode::OK);
    assert_eq!(got.json::<Value>().await.unwrap(), a);

    let opts = json!({"k": 30, "k_init": 12});
    let r = srv.post_json("/match", &json!({"source": ida, "target": idb, "options": opts})).await;
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(r.headers()["x-cfm-basis-cache"], "source=miss, target=miss");
    let m: Value = r.json().await.unwrap();
    check_match_object(&m, src.0.len(), src.0.len(), 30);
    // Accuracy: most target vertices map near their true source vertex (3D distance on the
    // source, which has diameter ≈ 6).
    let t2s = m["target_to_source"].as_array().unwrap();
    let mut close = 0;
    for (old, &new) in perm.iter().enumerate() {
        let s = t2s[new as usize].as_u64().unwrap() as usize;
        let (p, q) = (src.0[s], src.0[old]);
        let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
        close += usize::from(d < 0.6);
    }
    assert!(
        close * 10 > src.0.len() * 8,
        "only {close} of {} target vertices map close",
        src.0.len()
    );

    // The same pair by upload (multipart): the bases now come from the cache and the answer
    // is the same map.
    let form = Form::new()
        .part("source", Part::text(so.clone()).file_name("src.off"))
        .part("target", Part::text(to.clone()).file_name("tgt.off"))
        .part("options", Part::text(opts.to_string()).mime_str("application/json").unwrap());
    let r = srv.client.post(srv.url("/match")).multipart(form).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(r.headers()["x-cfm-basis-cache"], "source=hit, target=hit");
    let m2: Value = r.json().await.unwrap();
    assert_eq!(m2["source"], "src.off");
    assert_eq!(m2["target_to_source"], m["target_to_source"]);
    assert_eq!(m2["source_to_target"], m["source_to_target"]);
    assert_eq!(srv.state.bases.stats().computed.load(Ordering::Relaxed), 2);

    // /fmap, /cfm and /pointmap on the stored pair.
    let r = srv.post_json("/fmap", &json!({"source": ida, "target": idb, "k": 12})).await;
    assert_eq!(r.status(), StatusCode::OK);
    let f: Value = r.json().await.unwrap();
    assert_eq!(f["shape"], json!([12, 12]));
    assert_eq!(f["direction"], "source_to_target");
    assert_eq!(f["cache"], json!({"source": "hit", "target": "hit"}));
    // SHOT descriptors: 32 volumes × 11 bins with the defaults, projected like the others.
    let r = srv
        .post_json(
            "/fmap",
            &json!({"source": ida, "target": idb, "k": 12, "descriptors": {"kind": "shot"}}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::OK);
    let fs: Value = r.json().await.unwrap();
    assert_eq!(fs["shape"], json!([12, 12]));
    // Columns that are zero on either shape are dropped (empty bins on a small mesh).
    let q = fs["descriptors"].as_u64().unwrap();
    assert!((1..=352).contains(&q) && q != f["descriptors"].as_u64().unwrap(), "{q}");
    assert!(fs["c1"]["data"].as_array().unwrap().iter().all(|x| x.as_f64().unwrap().is_finite()));
    let r = srv
        .post_json(
            "/match",
            &json!({"source": ida, "target": idb,
                    "options": {"k": 20, "k_init": 10, "descriptors": "shot"}}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::OK);
    let ms: Value = r.json().await.unwrap();
    assert_eq!(
        ms["target_to_source"].as_array().unwrap().len(),
        m["target_to_source"].as_array().unwrap().len()
    );
    // The orientation retry: not run on this good map by default, forced by a threshold above
    // every score (two candidates, one selected), and a wrong type is a named 4xx.
    assert_eq!(m["diagnostics"]["orientation_retry"], json!([]));
    let r = srv
        .post_json(
            "/match",
            &json!({"source": ida, "target": idb,
                    "options": {"k": 30, "k_init": 12, "retry_below": 2.0}}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::OK);
    let mr: Value = r.json().await.unwrap();
    let cands = mr["diagnostics"]["orientation_retry"].as_array().unwrap();
    assert_eq!(cands.len(), 2, "{cands:?}");
    assert_eq!(cands[0]["start"], "descriptors");
    assert_eq!(cands[1]["start"], "half-band");
    assert_eq!(cands.iter().filter(|c| c["selected"] == true).count(), 1);
    let r = srv
        .post_json(
            "/match",
            &json!({"source": ida, "target": idb, "options": {"retry_below": "high"}}),
        )
        .await;
    assert!(r.status().is_client_error(), "{}", r.status());
    let body = r.text().await.unwrap();
    assert!(body.contains("retry_below"), "{body}");
    let r = srv
        .post_json(
            "/match",
            &json!({"source": ida, "target": idb, "options": {"descriptors": "sift"}}),
        )
        .await;
    assert!(r.status().is_client_error(), "{}", r.status());
    let r = srv
        .post_json("/cfm", &json!({"source": ida, "target": idb, "k": 12, "iterations": 50}))
        .await;
    assert_eq!(r.status(), StatusCode::OK);
    let c: Value = r.json().await.unwrap();
    assert_eq!(c["c1"]["rows"], 12);
    assert_eq!(c["c2"]["cols"], 12);
    assert!(c["diagnostics"]["iterations"].as_u64().unwrap() >= 1);
    let r = srv
        .post_json(
            "/pointmap",
            &json!({"source": ida, "target": idb, "map": c["c1"], "direction": "source_to_target"}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::OK);
    let p: Value = r.json().await.unwrap();
    let t2s = p["target_to_source"].as_array().unwrap();
    assert_eq!(t2s.len(), src.0.len());
    assert!(p.get("source_to_target").is_none());
    let r = srv
        .post_json(
            "/pointmap",
            &json!({"source": ida, "target": idb, "map": c["c2"], "direction": "target_to_source"}),
        )
        .await;
    let p: Value = r.json().await.unwrap();
    assert_eq!(p["source_to_target"].as_array().unwrap().len(), src.0.len());

    // DELETE, then 404.
    let r = srv.client.delete(srv.url(&format!("/meshes/{idb}"))).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::NO_CONTENT);
    let r = srv.get(&format!("/meshes/{idb}")).await;
    expect_problem(r, 404, Some("id")).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn second_spectrum_is_a_cache_hit_and_prefixes_are_reused() {
    let srv = Server::start(ServiceConfig::default()).await;
    let id = srv.upload_raw(&synthetic::icosphere(3)).await;
    let t = Instant::now();
    let r1: Value = srv.post_ok("/spectrum", &json!({"mesh": id, "k": 20})).await;
    let t1 = t.elapsed();
    let t = Instant::now();
    let r2: Value = srv.post_ok("/spectrum", &json!({"mesh": id, "k": 20})).await;
    let t2 = t.elapsed();
    println!("spectrum k=20 on 642 vertices: first {t1:?}, second {t2:?}");
    assert_eq!(r1["cache"], "miss");
    assert_eq!(r2["cache"], "hit");
    assert_eq!(r1["eigenvalues"], r2["eigenvalues"]);
    let ev = r1["eigenvalues"].as_array().unwrap();
    assert_eq!(ev.len(), 20);
    assert_eq!(ev[0].as_f64().unwrap(), 0.0);
    assert!((ev[1].as_f64().unwrap() - 2.0).abs() < 0.05, "λ1 = {}", ev[1]);
    // A smaller k is served from the cached prefix, with eigenvectors on demand.
    let r3: Value =
        srv.post_ok("/spectrum", &json!({"mesh": id, "k": 8, "eigenvectors": true})).await;
    assert_eq!(r3["cache"], "hit");
    assert_eq!(r3["eigenvalues"].as_array().unwrap()[..], ev[..8]);
    assert_eq!(r3["eigenvectors"]["rows"], 642);
    assert_eq!(r3["eigenvectors"]["cols"], 8);
    // A larger k computes again and replaces the entry.
    let r4: Value = srv.post_ok("/spectrum", &json!({"mesh": id, "k": 30})).await;
    assert_eq!(r4["cache"], "miss");
    let r5: Value = srv.post_ok("/spectrum", &json!({"mesh": id, "k": 25})).await;
    assert_eq!(r5["cache"], "hit");
    assert_eq!(srv.state.bases.entries(), 1);
    let metrics = srv.get("/metrics").await.text().await.unwrap();
    assert!(metrics.contains("cfm_basis_cache_hits_total 3"), "{metrics}");
    assert!(metrics.contains("cfm_basis_cache_misses_total 2"), "{metrics}");
    assert!(
        metrics
            .contains(r#"cfm_http_requests_total{method="POST",route="/spectrum",status="200"} 5"#),
        "{metrics}"
    );
    assert!(metrics.contains("cfm_http_request_duration_seconds_bucket{method=\"POST\",route=\"/spectrum\",status=\"200\",le=\"+Inf\"} 5"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn parallel_identical_requests_compute_once() {
    let srv = Server::start(ServiceConfig { workers: 2, queue: 8, ..Default::default() }).await;
    let id = srv.upload_raw(&synthetic::icosphere(4)).await;
    let n = 8;
    let mut tasks = Vec::new();
    for _ in 0..n {
        let (client, url, id) = (srv.client.clone(), srv.url("/spectrum"), id.clone());
        tasks.push(tokio::spawn(async move {
            let r = client.post(url).json(&json!({"mesh": id, "k": 40})).send().await.unwrap();
            assert_eq!(r.status(), StatusCode::OK);
            r.json::<Value>().await.unwrap()
        }));
    }
    let mut statuses = Vec::new();
    let mut first: Option<Value> = None;
    for t in tasks {
        let v = t.await.unwrap();
        statuses.push(v["cache"].as_str().unwrap().to_owned());
        match &first {
            None => first = Some(v["eigenvalues"].clone()),
            Some(e) => assert_eq!(&v["eigenvalues"], e),
        }
    }
    assert_eq!(statuses.iter().filter(|s| *s == "miss").count(), 1, "{statuses:?}");
    assert_eq!(srv.state.bases.stats().computed.load(Ordering::Relaxed), 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_error_class_is_a_problem() {
    let cfg = ServiceConfig { body_limit: 256 << 10, max_k: 50, ..Default::default() };
    let srv = Server::start(cfg).await;
    let id = srv.upload_raw(&synthetic::icosphere(2)).await;
    // 400: malformed JSON, malformed multipart, malformed query.
    let r = srv.post_raw("/spectrum", "{\"mesh\": ", "application/json").await;
    expect_problem(r, 400, None).await;
    let r = srv.post_raw("/match", "--x\r\nbroken", "multipart/form-data; boundary=x").await;
    expect_problem(r, 400, None).await;
    let r = srv.post_raw("/meshes?format=off&bogus=1", "OFF\n", "model/off").await;
    expect_problem(r, 400, Some("query")).await;
    // 404: unknown id, malformed id, unknown route.
    let r = srv.post_json("/spectrum", &json!({"mesh": "ab".repeat(32), "k": 5})).await;
    expect_problem(r, 404, Some("mesh")).await;
    let r = srv.get("/meshes/not-an-id").await;
    expect_problem(r, 404, Some("id")).await;
    expect_problem(srv.get("/nowhere").await, 404, None).await;
    // 405.
    let r = srv.client.put(srv.url("/spectrum")).send().await.unwrap();
    expect_problem(r, 405, None).await;
    // 413: a body above the limit.
    let big = off_text(&synthetic::icosphere(5));
    assert!(big.len() > 256 << 10);
    let r = srv.post_raw("/meshes", &big, "model/off").await;
    expect_problem(r, 413, None).await;
    // 415: unknown format (sniffing fails), a non-mesh media type, a bad format name,
    // and JSON endpoints without JSON.
    let r = srv.post_raw("/meshes", "hello world", "application/octet-stream").await;
    expect_problem(r, 415, Some("body")).await;
    let r = srv.post_raw("/meshes", &off_text(&synthetic::icosphere(1)), "image/png").await;
    expect_problem(r, 415, Some("body")).await;
    let r = srv.post_raw("/meshes?format=stl", "solid x", "application/octet-stream").await;
    expect_problem(r, 415, Some("format")).await;
    let r = srv.post_raw("/spectrum", "mesh=1", "application/x-www-form-urlencoded").await;
    expect_problem(r, 415, None).await;
    // 422: invalid meshes name the face / index / line.
    let r =
        srv.post_raw("/meshes", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", "model/off").await;
    let p = expect_problem(r, 422, Some("body")).await;
    assert!(p["detail"].as_str().unwrap().contains("face 0 refers to vertex 7"), "{p}");
    let r =
        srv.post_raw("/meshes", "OFF\n3 1 0\n0 0 0\n1 0 x\n0 1 0\n3 0 1 2\n", "model/off").await;
    let p = expect_problem(r, 422, Some("body")).await;
    assert!(p["detail"].as_str().unwrap().contains("line 4"), "{p}");
    // 422: invalid parameters name the field.
    let r = srv.post_json("/spectrum", &json!({"mesh": id, "k": 0})).await;
    expect_problem(r, 422, Some("k")).await;
    let r = srv.post_json("/spectrum", &json!({"mesh": id, "k": 51})).await;
    expect_problem(r, 422, Some("k")).await;
    let r = srv.post_json("/spectrum", &json!({"mesh": id, "k": "ten"})).await;
    expect_problem(r, 422, Some("k")).await;
    let r = srv.post_json("/spectrum", &json!({"k": 3})).await;
    expect_problem(r, 422, Some("mesh")).await;
    let r = srv.post_json("/spectrum", &json!({"mesh": id, "kk": 3})).await;
    expect_problem(r, 422, Some("kk")).await;
    let r = srv.post_json("/cfm", &json!({"source": id, "target": id, "k": 10, "mu1": -1.0})).await;
    expect_problem(r, 422, Some("mu1")).await;
    let r = srv
        .post_json(
            "/fmap",
            &json!({"source": id, "target": id, "k": 10, "descriptors": {"landmarks": [[0, 5], [3, 100000]]}}),
        )
        .await;
    expect_problem(r, 422, Some("descriptors.landmarks[1][1]")).await;
    let bad_map = json!({"rows": 2, "cols": 2, "data": [1.0, 0.0, 0.0]});
    let r = srv
        .post_json(
            "/pointmap",
            &json!({"source": id, "target": id, "map": bad_map, "direction": "source_to_target"}),
        )
        .await;
    expect_problem(r, 422, Some("map.data")).await;
    let r = srv
        .post_json(
            "/match",
            &json!({"source": id, "target": id, "options": {"k": 10, "k_init": 20}}),
        )
        .await;
    expect_problem(r, 422, Some("options.k_init")).await;
    let form = Form::new().part("source", Part::text("OFF\n"));
    let r = srv.client.post(srv.url("/match")).multipart(form).send().await.unwrap();
    expect_problem(r, 422, Some("target")).await;
    let form = Form::new()
        .part("source", Part::text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 1\n"))
        .part("target", Part::text(off_text(&synthetic::icosphere(1))));
    let r = srv.client.post(srv.url("/match")).multipart(form).send().await.unwrap();
    let p = expect_problem(r, 422, Some("source")).await;
    assert!(p["detail"].as_str().unwrap().contains("face 0 uses vertex 1 more than once"), "{p}");
    let form = Form::new()
        .part("source", Part::text(off_text(&synthetic::icosphere(1))))
        .part("extra", Part::text("x"));
    let r = srv.client.post(srv.url("/match")).multipart(form).send().await.unwrap();
    expect_problem(r, 422, Some("extra")).await;
    // The process is still fine.
    assert_eq!(srv.get("/healthz").await.status(), StatusCode::OK);
}

/// A mesh whose eigenbasis at `k` takes a while (for overload and deadline tests).
pub(crate) fn slow_mesh() -> synthetic::RawMesh {
    synthetic::icosphere(5)
}

pub(crate) async fn wait_until(what: &str, mut f: impl FnMut() -> bool) {
    let t = Instant::now();
    while !f() {
        assert!(t.elapsed() < Duration::from_secs(60), "timed out waiting for {what}");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn full_queue_answers_503_at_once() {
    let cfg = ServiceConfig { workers: 1, queue: 0, ..Default::default() };
    let srv = Server::start(cfg).await;
    let slow = srv.upload_raw(&slow_mesh()).await;
    let small = srv.upload_raw(&synthetic::icosphere(2)).await;
    let (client, url, s) = (srv.client.clone(), srv.url("/spectrum"), slow.clone());
    let busy = tokio::spawn(async move {
        client.post(url).json(&json!({"mesh": s, "k": 120})).send().await.unwrap().status()
    });
    let stats = srv.state.clone();
    wait_until("the slow job to run", || stats.pool.stats().running.load(Ordering::SeqCst) == 1)
        .await;
    let t = Instant::now();
    let r = srv.post_json("/spectrum", &json!({"mesh": small, "k": 5})).await;
    let waited = t.elapsed();
    assert_eq!(r.headers()["retry-after"], "1");
    expect_problem(r, 503, None).await;
    assert!(waited < Duration::from_secs(2), "503 took {waited:?}");
    assert_eq!(srv.get("/readyz").await.status(), StatusCode::SERVICE_UNAVAILABLE);
    assert_eq!(busy.await.unwrap(), StatusCode::OK);
    assert_eq!(srv.get("/readyz").await.status(), StatusCode::OK);
    let r: Value = srv.post_ok("/spectrum", &json!({"mesh": small, "k": 5})).await;
    assert_eq!(r["cache"], "miss");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn deadline_gives_504_and_cancels_the_job() {
    let cfg =
        ServiceConfig { workers: 1, deadline: Duration::from_millis(300), ..Default::default() };
    let srv = Server::start(cfg).await;
    let id = srv.upload_raw(&slow_mesh()).await;
    let t = Instant::now();
    let r = srv.post_json("/spectrum", &json!({"mesh": id, "k": 150})).await;
    let waited = t.elapsed();
    expect_problem(r, 504, None).await;
    assert!(waited < Duration::from_secs(3), "504 after {waited:?}");
    let st = srv.state.clone();
    wait_until("the job to be cancelled", || {
        st.pool.stats().cancelled.load(Ordering::Relaxed) == 1
            && st.pool.stats().running.load(Ordering::SeqCst) == 0
    })
    .await;
    assert_eq!(st.bases.entries(), 0);
    assert_eq!(st.bases.in_flight(), 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn client_disconnect_cancels_its_job() {
    let cfg = ServiceConfig { workers: 1, ..Default::default() };
    let srv = Server::start(cfg).await;
    let id = srv.upload_raw(&slow_mesh()).await;
    let impatient = reqwest::Client::builder().timeout(Duration::from_millis(300)).build().unwrap();
    let r = impatient.post(srv.url("/spectrum")).json(&json!({"mesh": id, "k": 150})).send().await;
    assert!(r.is_err(), "the request should have timed out on the client side");
    let st = srv.state.clone();
    wait_until("the job to be cancelled", || {
        st.pool.stats().cancelled.load(Ordering::Relaxed) == 1
            && st.pool.stats().running.load(Ordering::SeqCst) == 0
    })
    .await;
    assert_eq!(st.bases.entries(), 0);
}

/// Error bodies speak the request's language: no Rust type names, paths or debug output,
/// whatever the shape of the wrong input.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn problem_details_show_no_code_internals() {
    let srv = Server::start(ServiceConfig::default()).await;
    let id = srv.upload_raw(&synthetic::icosphere(2)).await;
    let bad = [
        ("/match", json!({"source": id, "target": id, "options": 5})),
        ("/match", json!({"source": id, "target": id, "options": {"method": {"x": 1}}})),
        ("/match", json!([1, 2])),
        ("/fmap", json!({"source": id, "target": id, "descriptors": "wks"})),
        ("/fmap", json!({"source": id, "target": id, "method": 3})),
        ("/cfm", json!({"source": id, "target": id, "descriptors": {"kind": "sift"}})),
        ("/pointmap", json!({"source": id, "target": id, "map": [1.0], "direction": "x"})),
        ("/spectrum", json!("mesh")),
    ];
    let internals =
        ["struct ", "enum ", "Request", "Spec", "Matrix", "Kind", "Method", "Error", "::", "{ "];
    for (path, body) in bad {
        let r = srv.post_json(path, &body).await;
        let status = r.status().as_u16();
        let p = expect_problem(r, status, None).await;
        assert!(status == 400 || status == 422, "{path} {body}: {status} {p}");
        let detail = p["detail"].as_str().unwrap();
        for w in internals {
            assert!(!detail.contains(w), "{path} {body}: detail shows '{w}': {detail}");
        }
    }
}
