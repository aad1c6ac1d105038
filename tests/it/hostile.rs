//! The service against clients that do not play by the rules: slow and idle connections,
//! too many connections, bodies beyond the memory budget, long targets, odd request ids,
//! foreign web origins, and requests still running when the grace period ends. Each test
//! drives the real server over TCP (raw sockets for what reqwest would not send).

use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use crate::service::{slow_mesh, wait_until};
use crate::support::server::*;
use cfm::mesh::synthetic;
use cfm::service::{Refusal, ServiceConfig};
use reqwest::StatusCode;
use serde_json::{Value, json};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

/// Opens a connection and sends `head` (and no more).
async fn send_partial(addr: &str, head: &str) -> TcpStream {
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(head.as_bytes()).await.unwrap();
    s
}

/// Headers of an upload that declares `len` bytes, and `sent` of them.
fn slow_upload(len: usize, sent: usize) -> String {
    format!(
        "POST /meshes HTTP/1.1\r\nHost: x\r\nContent-Type: model/off\r\nContent-Length: {len}\r\n\r\n{}",
        "#".repeat(sent)
    )
}

/// Reads what the server sends until it closes the connection or `within` passes; returns the
/// text and whether the connection was closed.
async fn read_until_closed(s: &mut TcpStream, within: Duration) -> (String, bool) {
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    let end = Instant::now() + within;
    loop {
        let left = end.saturating_duration_since(Instant::now());
        match tokio::time::timeout(left, s.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => return (String::from_utf8_lossy(&out).into_owned(), true),
            Ok(Ok(n)) => out.extend_from_slice(&buf[..n]),
            Err(_) => return (String::from_utf8_lossy(&out).into_owned(), false),
        }
    }
}

/// The status code of a raw HTTP answer.
fn status_of(answer: &str) -> u16 {
    answer.split_whitespace().nth(1).and_then(|c| c.parse().ok()).unwrap_or(0)
}

/// A `/spectrum` on a small stored mesh answers 200 within a few seconds.
async fn served_normally(srv: &Server, id: &str) {
    let t = Instant::now();
    let r = srv.post_json("/spectrum", &json!({"mesh": id, "k": 8})).await;
    let status = r.status();
    let text = r.text().await.unwrap();
    assert_eq!(status, StatusCode::OK, "{text}");
    assert!(t.elapsed() < Duration::from_secs(10), "took {:?}", t.elapsed());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slow_bodies_hold_no_compute_slot_and_get_408() {
    let cfg = ServiceConfig {
        workers: 2,
        queue: 4,
        max_inflight: 4,
        body_timeout: Duration::from_millis(1500),
        // Shorter than the body timeout: a request in progress is not idle.
        idle_timeout: Duration::from_millis(500),
        ..Default::default()
    };
    let srv = Server::start(cfg).await;
    let id = srv.upload_raw(&synthetic::icosphere(2)).await;
    let mut slow = Vec::new();
    for _ in 0..12 {
        slow.push(send_partial(&srv.addr(), &slow_upload(100_000, 10)).await);
    }
    // Three times as many slow bodies as request slots, and the others are still served.
    served_normally(&srv, &id).await;
    let m = srv
        .post_json(
            "/match",
            &json!({"source": id, "target": id, "options": {"k": 10, "k_init": 6}}),
        )
        .await;
    assert_eq!(m.status(), StatusCode::OK);
    assert_eq!(srv.get("/readyz").await.status(), StatusCode::OK);
    for s in &mut slow {
        let (answer, closed) = read_until_closed(s, Duration::from_secs(10)).await;
        assert_eq!(status_of(&answer), 408, "{answer}");
        assert!(answer.contains("application/problem+json") && answer.contains("request-timeout"));
        assert!(closed, "the connection stayed open after its 408");
    }
    assert_eq!(srv.state.metrics.refused(Refusal::BodyTimeout), 12);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn half_sent_headers_and_idle_connections_are_closed() {
    let cfg = ServiceConfig {
        header_timeout: Duration::from_millis(800),
        idle_timeout: Duration::from_millis(800),
        ..Default::default()
    };
    let srv = Server::start(cfg).await;
    let id = srv.upload_raw(&synthetic::icosphere(2)).await;
    let mut conns = Vec::new();
    for i in 0..40 {
        let head = if i % 2 == 0 { "POST /meshes HTTP/1.1\r\nHost: x\r\n" } else { "" };
        conns.push(send_partial(&srv.addr(), head).await);
    }
    served_normally(&srv, &id).await;
    let t = Instant::now();
    for s in &mut conns {
        let (_, closed) = read_until_closed(s, Duration::from_secs(5)).await;
        assert!(closed, "a connection was still open after {:?}", t.elapsed());
    }
    let st = srv.state.clone();
    wait_until("the registry to forget the closed connections", || st.open_connections() <= 1)
        .await;
    let closed =
        st.metrics.refused(Refusal::HeaderTimeout) + st.metrics.refused(Refusal::IdleTimeout);
    assert!(closed >= 40, "{closed} closures counted");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_new_connection_beyond_the_cap_closes_the_longest_idle_one() {
    let cfg = ServiceConfig { max_connections: 6, ..Default::default() };
    let srv = Server::start(cfg).await;
    let id = srv.upload_raw(&synthetic::icosphere(2)).await;
    let mut idle = Vec::new();
    for _ in 0..6 {
        idle.push(send_partial(&srv.addr(), "").await);
    }
    let st = srv.state.clone();
    wait_until("six connections", || st.open_connections() >= 6).await;
    // A fresh client (new connection) is served: an idle connection made room.
    let fresh = reqwest::Client::new();
    let r = fresh.post(srv.url("/spectrum")).json(&json!({"mesh": id, "k": 8})).send().await;
    assert_eq!(r.unwrap().status(), StatusCode::OK);
    let (_, closed) = read_until_closed(&mut idle[0], Duration::from_secs(2)).await;
    assert!(closed, "the longest-idle connection was not closed");
    assert!(st.connections_evicted() >= 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn connections_beyond_the_caps_with_none_idle_get_503_or_429() {
    for (max, per_address, status) in [(4, 100, 503), (100, 4, 429)] {
        let cfg = ServiceConfig {
            max_connections: max,
            max_connections_per_address: per_address,
            ..Default::default()
        };
        let srv = Server::start(cfg).await;
        // Four requests in progress (bodies arriving): none is idle.
        let mut busy = Vec::new();
        for _ in 0..4 {
            busy.push(send_partial(&srv.addr(), &slow_upload(1000, 10)).await);
        }
        let st = srv.state.clone();
        wait_until("four requests in progress", || st.open_connections() >= 4).await;
        tokio::time::sleep(Duration::from_millis(200)).await;
        let mut s = send_partial(&srv.addr(), "GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n").await;
        let (answer, closed) = read_until_closed(&mut s, Duration::from_secs(5)).await;
        assert_eq!(status_of(&answer), status, "{answer}");
        assert!(answer.contains("application/problem+json") && answer.contains("retry-after"));
        assert!(closed);
        let why = if status == 503 { Refusal::Connections } else { Refusal::ConnectionsPerAddress };
        assert_eq!(st.metrics.refused(why), 1);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bodies_beyond_the_budget_wait_then_get_503_before_they_are_read() {
    let cfg = ServiceConfig {
        body_limit: 1 << 20,
        body_budget: 1 << 20,
        budget_wait: Duration::from_millis(400),
        body_timeout: Duration::from_secs(30),
        ..Default::default()
    };
    let srv = Server::start(cfg).await;
    // 400 KB declared is charged 800 KB of the 1 MiB: an upload of 240 KB (charged 480 KB)
    // does not fit beside it.
    let mut holder = send_partial(&srv.addr(), &slow_upload(400_000, 10)).await;
    let st = srv.state.clone();
    wait_until("the budget to be taken", || st.body_budget_free() < 300 << 10).await;
    let ready: Value = srv.get("/readyz").await.json().await.unwrap();
    assert_eq!(ready["status"], "overloaded", "{ready}");
    assert!(ready["saturated"].to_string().contains("body budget"), "{ready}");
    let text = off_text(&synthetic::icosphere(4));
    assert!(text.len() > 200_000 && text.len() < 400_000, "{}", text.len());
    let t = Instant::now();
    let r = srv.post_raw("/meshes", &text, "model/off").await;
    assert!(r.headers().contains_key("retry-after"));
    let p = expect_problem(r, 503, None).await;
    assert!(p["detail"].as_str().unwrap().contains("budget"), "{p}");
    assert!(t.elapsed() >= Duration::from_millis(350), "refused after {:?}", t.elapsed());
    assert_eq!(st.metrics.refused(Refusal::BodyBudget), 1);
    // Once the holder is gone, the same upload goes through.
    holder.shutdown().await.unwrap();
    drop(holder);
    wait_until("the budget to be free", || st.body_budget_free() == 1 << 20).await;
    assert_eq!(srv.post_raw("/meshes", &text, "model/off").await.status(), StatusCode::CREATED);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn long_targets_odd_request_ids_and_foreign_origins() {
    let cfg = ServiceConfig {
        allowed_origins: vec!["https://viewer.example".into()],
        ..Default::default()
    };
    let srv = Server::start(cfg).await;
    let long = format!("/meshes/{}", "a".repeat(9000));
    let p = expect_problem(srv.get(&long).await, 414, None).await;
    assert!(p["detail"].as_str().unwrap().contains("8192"), "{p}");

    let with_id = |id: &str| srv.client.get(srv.url("/healthz")).header("x-request-id", id);
    let echoed = |r: reqwest::Response| r.headers()["x-request-id"].to_str().unwrap().to_owned();
    assert_eq!(echoed(with_id("job-42.a:b/c").send().await.unwrap()), "job-42.a:b/c");
    for bad in ["x".repeat(65), "a b".into(), "<script>".into(), "a\tb".into()] {
        let got = echoed(with_id(&bad).send().await.unwrap());
        assert!(got.starts_with("cfm-"), "{bad:?} came back as {got:?}");
    }

    let icosphere = off_text(&synthetic::icosphere(1));
    let upload = |origin: &str| {
        srv.client
            .post(srv.url("/meshes"))
            .header("content-type", "text/plain")
            .header("origin", origin)
            .body(icosphere.clone())
    };
    let p = expect_problem(upload("https://evil.example").send().await.unwrap(), 403, None).await;
    assert!(p["detail"].as_str().unwrap().contains("evil.example"), "{p}");
    let own = format!("http://{}", srv.addr());
    assert_eq!(upload(&own).send().await.unwrap().status(), StatusCode::CREATED);
    assert_eq!(
        upload("https://viewer.example").send().await.unwrap().status(),
        StatusCode::CREATED
    );
    assert_eq!(srv.state.metrics.refused(Refusal::Forbidden), 1);
    assert_eq!(srv.state.metrics.refused(Refusal::UriTooLong), 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn past_the_grace_period_running_requests_get_503() {
    let cfg = ServiceConfig { workers: 1, grace: Duration::from_millis(300), ..Default::default() };
    let mut srv = Server::start(cfg).await;
    let id = srv.upload_raw(&slow_mesh()).await;
    let (client, url) = (srv.client.clone(), srv.url("/spectrum"));
    let running = tokio::spawn(async move {
        let r = client.post(url).json(&json!({"mesh": id, "k": 150})).send().await.unwrap();
        (r.status(), r.headers().get("content-type").cloned(), r.text().await.unwrap())
    });
    let st = srv.state.clone();
    wait_until("the job to run", || st.pool.stats().running.load(Ordering::SeqCst) == 1).await;
    let t = Instant::now();
    let stopped = srv.stop();
    let (status, ct, body) = running.await.unwrap();
    assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE, "{body}");
    assert_eq!(ct.unwrap(), "application/problem+json");
    assert!(body.contains("stopping"), "{body}");
    stopped.await.unwrap().unwrap();
    assert!(t.elapsed() < Duration::from_secs(5), "stopped after {:?}", t.elapsed());
    assert_eq!(st.metrics.refused(Refusal::Stopping), 1);
    assert!(TcpStream::connect(srv.addr()).await.is_err(), "still accepting after the stop");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn retry_after_follows_the_queue() {
    let cfg = ServiceConfig { workers: 1, queue: 0, ..Default::default() };
    let srv = Server::start(cfg).await;
    let slow = srv.upload_raw(&slow_mesh()).await;
    let small = srv.upload_raw(&synthetic::icosphere(2)).await;
    // Two slow jobs one after the other teach the pool its job time.
    for k in [120, 130] {
        srv.post_ok("/spectrum", &json!({"mesh": slow, "k": k})).await;
    }
    let mean = srv.state.pool.expected_wait_secs();
    assert!(mean > 0.0);
    let (client, url, s) = (srv.client.clone(), srv.url("/spectrum"), slow.clone());
    let busy = tokio::spawn(async move {
        client.post(url).json(&json!({"mesh": s, "k": 140})).send().await.unwrap().status()
    });
    let st = srv.state.clone();
    wait_until("the slow job to run", || st.pool.stats().running.load(Ordering::SeqCst) == 1).await;
    let r = srv.post_json("/spectrum", &json!({"mesh": small, "k": 5})).await;
    let retry: u64 = r.headers()["retry-after"].to_str().unwrap().parse().unwrap();
    let p = expect_problem(r, 503, None).await;
    assert_eq!(p["retry_after"], retry);
    assert_eq!(retry, (mean.ceil() as u64).max(1), "mean job time {mean} s");
    assert_eq!(busy.await.unwrap(), StatusCode::OK);
}
