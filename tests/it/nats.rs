//! Several `cfm serve --nats` replicas against a real NATS server with JetStream
//! (support/cluster.rs): shared meshes and bases, durable jobs, a replica killed mid-job, a
//! replica stopped with SIGTERM, NATS itself stopped and restarted.

use std::collections::BTreeSet;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use cfm::mesh::synthetic;
use reqwest::StatusCode;
use serde_json::{Value, json};

use crate::support::cluster::{Nats, Replica};
use crate::support::server::{Server, expect_problem};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cfm-it-nats-files-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// The demo pair at `levels` subdivisions as OFF texts, written to files too.
fn demo(levels: u32, tag: &str) -> (String, String, PathBuf, PathBuf) {
    let p = synthetic::demo_pair(levels, 3);
    let (s, t) = (synthetic::off_text(&p.source), synthetic::off_text(&p.target));
    let (sp, tp) = (tmp(&format!("{tag}-source.off")), tmp(&format!("{tag}-target.off")));
    std::fs::write(&sp, &s).unwrap();
    std::fs::write(&tp, &t).unwrap();
    (s, t, sp, tp)
}

/// `cfm match` on the files with `--k K --k-init KI --threads 1` (the service's thread count).
fn cli_match(src: &std::path::Path, tgt: &std::path::Path, k: usize, k_init: usize) -> Value {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_cfm"))
        .args(["match", src.to_str().unwrap(), tgt.to_str().unwrap()])
        .args(["--k", &k.to_string(), "--k-init", &k_init.to_string(), "--threads", "1"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Asserts that two match objects carry the same point maps (exactly) and the same functional
/// maps to 1e-8: the service may take a basis from its cache that was solved with more
/// eigenpairs, whose first k pairs agree with a fresh solve only to rounding.
fn same_maps(a: &Value, b: &Value, what: &str) {
    for key in ["target_to_source", "source_to_target"] {
        assert!(a[key] == b[key], "{what}: {key} differs");
    }
    for key in ["c1", "c2"] {
        assert_eq!((&a[key]["rows"], &a[key]["cols"]), (&b[key]["rows"], &b[key]["cols"]));
        let (x, y) = (a[key]["data"].as_array().unwrap(), b[key]["data"].as_array().unwrap());
        let worst = x
            .iter()
            .zip(y)
            .map(|(p, q)| (p.as_f64().unwrap() - q.as_f64().unwrap()).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-8, "{what}: {key} differs by {worst:e}");
    }
}

fn match_job(source: &str, target: &str, k: usize, k_init: usize) -> Value {
    json!({"kind": "match", "source": source, "target": target,
           "options": {"k": k, "k_init": k_init}})
}

fn metric(text: &str, name: &str) -> Option<f64> {
    text.lines()
        .find(|l| l.starts_with(name) && l[name.len()..].starts_with(' '))
        .and_then(|l| l.rsplit(' ').next().and_then(|v| v.parse().ok()))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replicas_share_meshes_bases_and_jobs() {
    let Some(nats) = Nats::start("replicas_share_meshes_bases_and_jobs") else { return };
    let rs: Vec<Replica> = ["a", "b", "c"].iter().map(|n| Replica::start(&nats, n, &[])).collect();
    for r in &rs {
        r.ready().await;
    }
    let (s_off, t_off, sp, tp) = demo(4, "share");
    let source = rs[0].upload(&s_off).await;
    let target = rs[1].upload(&t_off).await;
    // A mesh uploaded to one replica is served by the others.
    let info_a: Value = rs[0].get(&format!("/meshes/{source}")).await.json().await.unwrap();
    for r in &rs[1..] {
        let got = r.get(&format!("/meshes/{source}")).await;
        assert_eq!(got.status(), StatusCode::OK, "{} does not serve the mesh", r.name);
        assert_eq!(got.json::<Value>().await.unwrap(), info_a);
    }
    // A basis computed by one replica is a second-tier hit on another, with the same values.
    let spec = json!({"mesh": source, "k": 30});
    let first: Value = rs[0].post("/spectrum", &spec).await.json().await.unwrap();
    assert_eq!(first["cache"], "miss");
    let second: Value = rs[1].post("/spectrum", &spec).await.json().await.unwrap();
    assert_eq!(second["cache"], "tier", "{second}");
    assert_eq!(first["eigenvalues"], second["eigenvalues"]);

    // 20 jobs across the replicas: every one ends with the maps of `cfm match`.
    let mut jobs = Vec::new();
    for i in 0..20 {
        let (k, k_init) = (20 + 2 * (i % 10), 8 + (i % 4));
        let (s, t) = if i < 10 { (&source, &target) } else { (&target, &source) };
        let id = rs[i % 3].submit(&match_job(s, t, k, k_init)).await;
        jobs.push((id, i, k, k_init));
    }
    let ids: BTreeSet<&String> = jobs.iter().map(|j| &j.0).collect();
    assert_eq!(ids.len(), 20, "distinct requests must be distinct jobs");
    let mut ran_on = BTreeSet::new();
    for (id, i, k, k_init) in &jobs {
        let v = rs[(i + 1) % 3].wait_job(id, 240).await;
        assert_eq!(v["state"], "done", "{v}");
        ran_on.insert(v["replica"].as_str().unwrap().to_owned());
        let result =
            if v["result"].is_object() { v["result"].clone() } else { rs[i % 3].result(id).await };
        let (a, b) = if *i < 10 { (&sp, &tp) } else { (&tp, &sp) };
        same_maps(&result, &cli_match(a, b, *k, *k_init), &format!("job {i}"));
    }
    assert!(ran_on.len() >= 2, "all 20 jobs ran on one replica: {ran_on:?}");

    // The same request again is the same job, already done, not run again.
    let (id, ..) = &jobs[0];
    let again = rs[2].post("/jobs", &match_job(&source, &target, 20, 8)).await;
    assert_eq!(again.status(), StatusCode::ACCEPTED);
    let again: Value = again.json().await.unwrap();
    assert_eq!(&again["id"], id);
    assert_eq!(again["state"], "done");
    assert_eq!(again["attempts"], 1);
    // Defaults written out or left out name the same job.
    let explicit = json!({"kind": "match", "source": source, "target": target,
        "options": {"k": 20, "k_init": 8, "method": "fm", "descriptors": "wks",
                    "refine": "zoomout", "retry_below": 0.5}});
    assert_eq!(&rs[0].submit(&explicit).await, id);

    let text = rs[0].get("/metrics").await.text().await.unwrap();
    for name in
        ["cfm_jobs_queued", "cfm_jobs_held", "cfm_jobs_oldest_queued_seconds", "cfm_backend_up"]
    {
        assert!(metric(&text, name).is_some(), "no {name} in /metrics");
    }
    assert!(text.contains("cfm_jobs_done_total"), "{text}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn batches_cancellation_and_bad_jobs() {
    let Some(nats) = Nats::start("batches_cancellation_and_bad_jobs") else { return };
    let a = Replica::start(&nats, "a", &[]);
    a.ready().await;
    let (s_off, t_off, _, _) = demo(3, "batch");
    // Twelve vertices: too few for k = 20, so its pairs fail for their inputs.
    let tiny = synthetic::off_text(&synthetic::icosphere(0));
    let (s, t, u) = (a.upload(&s_off).await, a.upload(&t_off).await, a.upload(&tiny).await);

    // One template against a collection: a sub-result per pair, each the pair's own job.
    let batch = a
        .submit(&json!({"kind": "match", "source": s, "targets": [t, s],
                        "options": {"k": 20, "k_init": 8}}))
        .await;
    let v = a.wait_job(&batch, 120).await;
    assert_eq!(v["state"], "done", "{v}");
    assert_eq!(v["pairs"], json!({"total": 2, "done": 2, "failed": 0}));
    let r = &v["result"];
    assert_eq!(r["done"], 2);
    let first = &r["pairs"][0];
    assert_eq!((&first["source"], &first["target"]), (&json!(s), &json!(t)));
    let single = a.submit(&match_job(&s, &t, 20, 8)).await;
    assert_eq!(first["id"], json!(single), "a batch pair shares the single job's id");
    let sub = a.result(first["id"].as_str().unwrap()).await;
    let direct: Value = a
        .post("/match", &json!({"source": s, "target": t, "options": {"k": 20, "k_init": 8}}))
        .await
        .json()
        .await
        .unwrap();
    same_maps(&sub, &direct, "batch pair against /match");

    // All pairs of a list; a pair that fails for its inputs fails alone.
    let all = a
        .submit(&json!({"kind": "match", "meshes": [s, t, u], "options": {"k": 20, "k_init": 8}}))
        .await;
    let v = a.wait_job(&all, 120).await;
    assert_eq!(v["state"], "done", "{v}");
    assert_eq!(v["pairs"], json!({"total": 3, "done": 1, "failed": 2}));
    let pairs = v["result"]["pairs"].as_array().unwrap();
    assert_eq!(pairs.len(), 3);
    assert_eq!((&pairs[2]["source"], &pairs[2]["target"]), (&json!(t), &json!(u)));
    assert_eq!(pairs[0]["result_url"], json!(format!("/results/{single}")));
    assert_eq!(pairs[1]["error"]["status"], 422, "{}", pairs[1]);
    assert_eq!(pairs[1]["error"]["field"], "options.k");

    // Bad jobs are refused before they are queued, naming the field.
    let unknown = "ab".repeat(32);
    let p = a.post("/jobs", &json!({"kind": "match", "source": s, "targets": [t, unknown]})).await;
    expect_problem(p, 404, Some("targets[1]")).await;
    let many = vec![t.clone(); 4001];
    let p = a.post("/jobs", &json!({"kind": "match", "source": s, "targets": many})).await;
    expect_problem(p, 422, Some("targets")).await;
    let p = a.post("/jobs", &match_job(&s, &t, 5000, 8)).await;
    expect_problem(p, 422, Some("options.k")).await;
    let p = a.post("/jobs", &json!({"kind": "spectrum", "mesh": s, "k": 30, "target": t})).await;
    expect_problem(p, 422, Some("target")).await;
    let p = a.post("/jobs", &json!({"kind": "match", "source": s})).await;
    expect_problem(p, 422, None).await;
    expect_problem(a.get(&format!("/jobs/{unknown}")).await, 404, Some("id")).await;
    expect_problem(a.get("/jobs/nope").await, 404, Some("id")).await;
    expect_problem(a.get(&format!("/results/{unknown}")).await, 404, Some("id")).await;

    // A spectrum job answers what /spectrum answers.
    let sj = a.submit(&json!({"kind": "spectrum", "mesh": u, "k": 8})).await;
    let v = a.wait_job(&sj, 60).await;
    let direct: Value =
        a.post("/spectrum", &json!({"mesh": u, "k": 8})).await.json().await.unwrap();
    assert_eq!(v["result"]["eigenvalues"], direct["eigenvalues"]);

    // Cancellation: a queued job behind a running one is cancelled and never runs; a second
    // submission queues it again and it finishes. An ended job cannot be cancelled.
    let (big_s, big_t, _, _) = demo(5, "cancel");
    let (bs, bt) = (a.upload(&big_s).await, a.upload(&big_t).await);
    let long = a.submit(&match_job(&bs, &bt, 60, 20)).await;
    let queued = a.submit(&match_job(&bt, &bs, 60, 20)).await;
    let c = a.client.delete(a.url(&format!("/jobs/{queued}"))).send().await.unwrap();
    assert_eq!(c.status(), StatusCode::OK);
    assert_eq!(c.json::<Value>().await.unwrap()["state"], "cancelled");
    let v = a.wait_job(&long, 240).await;
    assert_eq!(v["state"], "done");
    let v = a.job(&queued).await;
    assert_eq!((v["state"].as_str(), v["attempts"].as_u64()), (Some("cancelled"), Some(0)), "{v}");
    let again = a.post("/jobs", &match_job(&bt, &bs, 60, 20)).await;
    assert_eq!(again.json::<Value>().await.unwrap()["state"], "queued");
    assert_eq!(a.wait_job(&queued, 240).await["state"], "done");
    let c = a.client.delete(a.url(&format!("/jobs/{queued}"))).send().await.unwrap();
    expect_problem(c, 409, None).await;
}

/// The replica running `id`, once it runs.
async fn running_on(r: &Replica, id: &str, secs: u64) -> String {
    let until = Instant::now() + Duration::from_secs(secs);
    loop {
        let v = r.job(id).await;
        if v["state"] == "running" {
            return v["replica"].as_str().unwrap().to_owned();
        }
        assert!(Instant::now() < until, "job {id} never ran: {v}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_replica_loses_no_job() {
    let Some(nats) = Nats::start("a_killed_replica_loses_no_job") else { return };
    let ack = ["--job-ack-wait", "2"];
    let mut rs: Vec<Replica> =
        ["a", "b", "c"].iter().map(|n| Replica::start(&nats, n, &ack)).collect();
    for r in &rs {
        r.ready().await;
    }
    let (s_off, t_off, _, _) = demo(5, "kill");
    let (s, t) = (rs[0].upload(&s_off).await, rs[0].upload(&t_off).await);
    let jobs: Vec<String> = {
        let mut v = Vec::new();
        for (i, k) in [40, 44, 48, 52, 56, 60].iter().enumerate() {
            v.push(rs[i % 3].submit(&match_job(&s, &t, *k, 16)).await);
        }
        v
    };
    // Kill (SIGKILL) the replica that runs the first job, mid-job.
    let victim = running_on(&rs[0], &jobs[0], 120).await;
    let vi = rs.iter().position(|r| r.name == victim).unwrap();
    rs[vi].signal("-KILL");
    rs[vi].wait_exit(10);
    let killed_at = Instant::now();
    let alive = &rs[(vi + 1) % 3];
    let mut maps = Vec::new();
    for id in &jobs {
        let v = alive.wait_job(id, 300).await;
        assert_eq!(v["state"], "done", "{v}");
        assert_ne!(v["replica"], json!(victim));
        maps.push(alive.result(id).await);
    }
    let v = alive.job(&jobs[0]).await;
    assert!(v["attempts"].as_u64().unwrap() >= 2, "the killed job was not taken over: {v}");
    println!(
        "jobs of the killed replica finished {:.1} s after the kill",
        killed_at.elapsed().as_secs_f64()
    );
    // One result per job, the one a synchronous /match gives.
    let direct: Value = alive
        .post("/match", &json!({"source": s, "target": t, "options": {"k": 40, "k_init": 16}}))
        .await
        .json()
        .await
        .unwrap();
    same_maps(&maps[0], &direct, "the taken-over job");
    let mut redelivered = 0.0;
    for (i, r) in rs.iter().enumerate() {
        if i != vi {
            let text = r.get("/metrics").await.text().await.unwrap();
            redelivered += metric(&text, "cfm_jobs_redelivered_total").unwrap_or(0.0);
        }
    }
    assert!(redelivered >= 1.0, "no redelivery counted");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_hands_jobs_back_within_the_grace_period() {
    let Some(nats) = Nats::start("sigterm_hands_jobs_back") else { return };
    let mut a = Replica::start(&nats, "a", &["--grace", "0.5"]);
    a.ready().await;
    let (s_off, t_off, _, _) = demo(5, "term");
    let (s, t) = (a.upload(&s_off).await, a.upload(&t_off).await);
    let id = a.submit(&match_job(&s, &t, 80, 20)).await;
    assert_eq!(running_on(&a, &id, 60).await, "a");
    let b = Replica::start(&nats, "b", &[]);
    b.ready().await;
    let t0 = Instant::now();
    a.signal("-TERM");
    let status = a.wait_exit(20);
    assert!(status.success(), "exit status {status}");
    let stopped = t0.elapsed();
    assert!(stopped < Duration::from_secs(8), "stopping took {stopped:?}");
    let v = b.wait_job(&id, 240).await;
    assert_eq!(v["state"], "done", "{v}");
    assert_eq!(v["replica"], "b");
    assert_eq!(v["attempts"], 2, "{v}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn nats_restarted_mid_run_every_job_still_ends() {
    let Some(mut nats) = Nats::start("nats_restarted_mid_run") else { return };
    let ack = ["--job-ack-wait", "2"];
    let rs: Vec<Replica> = ["a", "b"].iter().map(|n| Replica::start(&nats, n, &ack)).collect();
    for r in &rs {
        r.ready().await;
    }
    let (s_off, t_off, _, _) = demo(4, "restart");
    let (s, t) = (rs[0].upload(&s_off).await, rs[0].upload(&t_off).await);
    let mut jobs = Vec::new();
    for (i, k) in [30, 34, 38, 42, 46, 50].iter().enumerate() {
        jobs.push(rs[i % 2].submit(&match_job(&s, &t, *k, 12)).await);
    }
    nats.kill();
    // Without NATS: not ready (with the reason), alive, memory still answers, jobs refused.
    for r in &rs {
        let until = Instant::now() + Duration::from_secs(15);
        loop {
            let resp = r.get("/readyz").await;
            if resp.status() == StatusCode::SERVICE_UNAVAILABLE {
                let h: Value = resp.json().await.unwrap();
                assert_eq!(h["status"], "backend-unavailable");
                assert!(h["backend"].as_str().unwrap().contains("NATS"), "{h}");
                break;
            }
            assert!(Instant::now() < until, "{} stayed ready without NATS", r.name);
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        assert_eq!(r.get("/healthz").await.status(), StatusCode::OK);
    }
    assert_eq!(rs[0].get(&format!("/meshes/{s}")).await.status(), StatusCode::OK);
    let p = rs[0].post("/jobs", &match_job(&s, &t, 24, 12)).await;
    let p = expect_problem(p, 503, None).await;
    assert_eq!(p["type"], "urn:cfm:problem:backend-unavailable");
    tokio::time::sleep(Duration::from_secs(1)).await;
    nats.restart();
    for r in &rs {
        r.ready().await;
    }
    for id in &jobs {
        let v = rs[1].wait_job(id, 300).await;
        assert_eq!(v["state"], "done", "{v}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_replica_started_before_nats_becomes_ready_when_it_comes() {
    let Some(mut nats) = Nats::later("a_replica_started_before_nats") else { return };
    let a = Replica::start(&nats, "a", &[]);
    let r = a.get("/readyz").await;
    assert_eq!(r.status(), StatusCode::SERVICE_UNAVAILABLE);
    let h: Value = r.json().await.unwrap();
    assert_eq!(h["status"], "backend-unavailable", "{h}");
    assert_eq!(a.get("/healthz").await.status(), StatusCode::OK);
    // Uploads need the shared store: refused with the reason, not lost.
    let off = synthetic::off_text(&synthetic::icosphere(2));
    let up = a.client.post(a.url("/meshes?format=off")).body(off.clone()).send().await.unwrap();
    let p = expect_problem(up, 503, None).await;
    assert_eq!(p["type"], "urn:cfm:problem:backend-unavailable");
    nats.restart();
    a.ready().await;
    let id = a.upload(&off).await;
    let b = Replica::start(&nats, "b", &[]);
    b.ready().await;
    assert_eq!(b.get(&format!("/meshes/{id}")).await.status(), StatusCode::OK);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn owners_delete_through_any_replica() {
    use std::os::unix::fs::PermissionsExt;
    let Some(nats) = Nats::start("owners_delete_through_any_replica") else { return };
    let keys = tmp("keys");
    let (k1, k2) = ("write-key-one-0123456789", "write-key-two-0123456789");
    std::fs::write(&keys, format!("write {k1}\nwrite {k2}\n")).unwrap();
    std::fs::set_permissions(&keys, std::fs::Permissions::from_mode(0o600)).unwrap();
    let flags = ["--api-keys", keys.to_str().unwrap()];
    let (a, b) = (Replica::start(&nats, "a", &flags), Replica::start(&nats, "b", &flags));
    a.ready().await;
    b.ready().await;
    let off = synthetic::off_text(&synthetic::icosphere(2));
    let up = a.client.post(a.url("/meshes?format=off")).bearer_auth(k1).body(off);
    let id: Value = up.send().await.unwrap().json().await.unwrap();
    let id = id["id"].as_str().unwrap().to_owned();
    let path = format!("/meshes/{id}");
    let get = |r: &Replica| r.client.get(r.url(&path)).bearer_auth(k2).send();
    assert_eq!(get(&b).await.unwrap().status(), StatusCode::OK);
    // Another key may not delete it, through any replica; its owner may, through any replica.
    let del = |r: &Replica, k: &str| r.client.delete(r.url(&path)).bearer_auth(k.to_owned()).send();
    expect_problem(del(&b, k2).await.unwrap(), 403, Some("id")).await;
    assert_eq!(del(&b, k1).await.unwrap().status(), StatusCode::NO_CONTENT);
    // Gone for every replica (a's copy in memory too, once it hears of the deletion).
    let until = Instant::now() + Duration::from_secs(5);
    while get(&a).await.unwrap().status() != StatusCode::NOT_FOUND {
        assert!(Instant::now() < until, "replica a still serves the deleted mesh");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    expect_problem(get(&b).await.unwrap(), 404, Some("id")).await;
}

#[tokio::test]
async fn without_nats_the_job_routes_say_so() {
    let s = Server::start(cfm::service::ServiceConfig::default()).await;
    let p = s.post_json("/jobs", &json!({"kind": "spectrum", "mesh": "ab".repeat(32)})).await;
    let p = expect_problem(p, 501, None).await;
    assert!(p["detail"].as_str().unwrap().contains("--nats"), "{p}");
    expect_problem(s.get(&format!("/jobs/{}", "ab".repeat(32))).await, 501, None).await;
    let h: Value = s.get("/readyz").await.json().await.unwrap();
    assert!(h.get("backend").is_none(), "{h}");
}
