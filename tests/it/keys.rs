//! API keys: every role against every route (401 without or with an unknown key, 403 for a
//! role too low, the answer otherwise), deletion by the owner or an admin only, the limit of
//! meshes per key, and the open probes.

use std::sync::Arc;

use crate::support::server::*;
use cfm::mesh::synthetic;
use cfm::service::auth::KeyRing;
use cfm::service::{Refusal, ServiceConfig};
use reqwest::multipart::{Form, Part};
use reqwest::{Method, StatusCode};
use serde_json::{Value, json};

const READ: &str = "read-key-0123456789";
const WRITE: &str = "write-key-0123456789";
const WRITE2: &str = "other-writer-0123456789";
const ADMIN: &str = "admin-key-0123456789";

fn keyed(max_meshes_per_key: usize) -> ServiceConfig {
    let text = format!("read {READ}\nwrite {WRITE}\nwrite {WRITE2}\nadmin {ADMIN}\n");
    ServiceConfig {
        keys: Some(Arc::new(KeyRing::parse(&text).unwrap())),
        max_meshes_per_key,
        ..Default::default()
    }
}

/// Who sends a request.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Who {
    Nobody,
    Stranger,
    Reader,
    Writer,
    Admin,
}

impl Who {
    fn key(self) -> Option<&'static str> {
        match self {
            Who::Nobody => None,
            Who::Stranger => Some("not-a-known-key-0000"),
            Who::Reader => Some(READ),
            Who::Writer => Some(WRITE),
            Who::Admin => Some(ADMIN),
        }
    }
}

fn send(srv: &Server, who: Who, method: Method, path: &str) -> reqwest::RequestBuilder {
    let r = srv.client.request(method, srv.url(path));
    match who.key() {
        Some(k) => r.bearer_auth(k),
        None => r,
    }
}

async fn upload_as(srv: &Server, key: &str, m: &synthetic::RawMesh) -> reqwest::Response {
    srv.client
        .post(srv.url("/meshes"))
        .bearer_auth(key)
        .header("content-type", "model/off")
        .body(off_text(m))
        .send()
        .await
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_role_against_every_route() {
    let srv = Server::start(keyed(1000)).await;
    let src = synthetic::icosphere(2);
    let (tgt, _) = synthetic::permute(&src, 4);
    let r = upload_as(&srv, WRITE, &src).await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let a = r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_owned();
    let b = upload_as(&srv, WRITE, &tgt).await.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let cf: Value = send(&srv, Who::Writer, Method::POST, "/cfm")
        .json(&json!({"source": a, "target": b, "k": 8, "iterations": 5}))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();

    // (route, the least role that may use it, the success status)
    type Case = (&'static str, Method, &'static str, Option<Value>, Option<&'static str>);
    let json_cases: Vec<(Case, Who, u16)> = vec![
        (("get mesh", Method::GET, "/meshes/A", None, None), Who::Reader, 200),
        (
            ("spectrum", Method::POST, "/spectrum", Some(json!({"mesh": a, "k": 6})), None),
            Who::Reader,
            200,
        ),
        (
            ("fmap", Method::POST, "/fmap", Some(json!({"source": a, "target": b, "k": 8})), None),
            Who::Reader,
            200,
        ),
        (
            (
                "cfm",
                Method::POST,
                "/cfm",
                Some(json!({"source": a, "target": b, "k": 8, "iterations": 5})),
                None,
            ),
            Who::Reader,
            200,
        ),
        (
            (
                "pointmap",
                Method::POST,
                "/pointmap",
                Some(
                    json!({"source": a, "target": b, "map": cf["c1"], "direction": "source_to_target"}),
                ),
                None,
            ),
            Who::Reader,
            200,
        ),
        (
            (
                "match ids",
                Method::POST,
                "/match",
                Some(json!({"source": a, "target": b, "options": {"k": 8, "k_init": 6}})),
                None,
            ),
            Who::Reader,
            200,
        ),
        (("metrics", Method::GET, "/metrics", None, None), Who::Reader, 200),
        (("openapi", Method::GET, "/openapi.json", None, None), Who::Reader, 200),
        (("upload", Method::POST, "/meshes", None, Some("upload")), Who::Writer, 201),
        (("match upload", Method::POST, "/match", None, Some("multipart")), Who::Writer, 200),
    ];
    let rank = |w: Who| match w {
        Who::Nobody | Who::Stranger => 0,
        Who::Reader => 1,
        Who::Writer => 2,
        Who::Admin => 3,
    };
    for ((name, method, path, body, special), least, ok) in json_cases {
        for who in [Who::Nobody, Who::Stranger, Who::Reader, Who::Writer, Who::Admin] {
            let path = path.replace("/A", &format!("/{a}"));
            let mut req = send(&srv, who, method.clone(), &path);
            if let Some(b) = &body {
                req = req.json(b);
            }
            match special {
                Some("upload") => {
                    req = req.header("content-type", "model/off").body(off_text(&src));
                }
                Some("multipart") => {
                    let form = Form::new()
                        .part("source", Part::text(off_text(&src)).file_name("a.off"))
                        .part("target", Part::text(off_text(&tgt)).file_name("b.off"))
                        .part("options", Part::text(json!({"k": 8, "k_init": 6}).to_string()));
                    req = req.multipart(form);
                }
                _ => {}
            }
            let r = req.send().await.unwrap();
            let want = if rank(who) == 0 {
                401
            } else if rank(who) < rank(least) {
                403
            } else {
                ok
            };
            let got = r.status().as_u16();
            if want == 401 {
                assert_eq!(r.headers()["www-authenticate"], "Bearer realm=\"cfm\"", "{name}");
            }
            if want == 401 || want == 403 {
                let p = expect_problem(r, want, None).await;
                let detail = p["detail"].as_str().unwrap();
                for k in [READ, WRITE, ADMIN, "not-a-known-key"] {
                    assert!(!detail.contains(k), "{name}: the detail shows a key: {detail}");
                }
            } else {
                let text = r.text().await.unwrap();
                assert_eq!(got, want, "{name} as {who:?}: {text}");
            }
        }
    }
    // The probes stay open.
    for p in ["/healthz", "/readyz"] {
        assert_eq!(srv.get(p).await.status(), StatusCode::OK, "{p}");
    }
    assert!(srv.state.metrics.refused(Refusal::Unauthorized) >= 20);
    assert!(srv.state.metrics.refused(Refusal::Forbidden) >= 2);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_the_uploader_or_an_admin_deletes() {
    let srv = Server::start(keyed(1000)).await;
    let mesh = synthetic::icosphere(1);
    let id = upload_as(&srv, WRITE, &mesh).await.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let path = format!("/meshes/{id}");
    let delete = |key: &str| srv.client.delete(srv.url(&path)).bearer_auth(key.to_owned()).send();
    // A reader may not delete; another writer does not own it.
    expect_problem(delete(READ).await.unwrap(), 403, None).await;
    expect_problem(delete(WRITE2).await.unwrap(), 403, None).await;
    // The other writer uploads the same content: it now holds a claim of its own, and its
    // delete drops only that claim.
    assert_eq!(upload_as(&srv, WRITE2, &mesh).await.status(), StatusCode::CREATED);
    assert_eq!(delete(WRITE2).await.unwrap().status(), StatusCode::NO_CONTENT);
    let got = srv.client.get(srv.url(&path)).bearer_auth(READ).send().await.unwrap();
    assert_eq!(got.status(), StatusCode::OK);
    expect_problem(delete(WRITE2).await.unwrap(), 403, None).await;
    // The uploader deletes it for good.
    assert_eq!(delete(WRITE).await.unwrap().status(), StatusCode::NO_CONTENT);
    let got = srv.client.get(srv.url(&path)).bearer_auth(READ).send().await.unwrap();
    expect_problem(got, 404, None).await;
    // An admin deletes anyone's mesh.
    assert_eq!(upload_as(&srv, WRITE, &mesh).await.status(), StatusCode::CREATED);
    assert_eq!(upload_as(&srv, WRITE2, &mesh).await.status(), StatusCode::CREATED);
    assert_eq!(delete(ADMIN).await.unwrap().status(), StatusCode::NO_CONTENT);
    let got = srv.client.get(srv.url(&path)).bearer_auth(READ).send().await.unwrap();
    expect_problem(got, 404, None).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_key_holds_at_most_its_limit_of_meshes() {
    let srv = Server::start(keyed(2)).await;
    let meshes: Vec<_> =
        (0..3).map(|s| synthetic::permute(&synthetic::icosphere(1), s).0).collect();
    for m in &meshes[..2] {
        assert_eq!(upload_as(&srv, WRITE, m).await.status(), StatusCode::CREATED);
    }
    let r = upload_as(&srv, WRITE, &meshes[2]).await;
    assert!(r.headers().contains_key("retry-after"));
    let p = expect_problem(r, 429, None).await;
    assert!(p["detail"].as_str().unwrap().contains("2 meshes"), "{p}");
    assert_eq!(srv.state.metrics.refused(Refusal::MeshQuota), 1);
    // Uploading one it already holds is fine, and so is another key's upload.
    assert_eq!(upload_as(&srv, WRITE, &meshes[0]).await.status(), StatusCode::CREATED);
    assert_eq!(upload_as(&srv, WRITE2, &meshes[2]).await.status(), StatusCode::CREATED);
    // After a delete there is room again.
    let id = upload_as(&srv, WRITE, &meshes[1]).await.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let r = srv.client.delete(srv.url(&format!("/meshes/{id}"))).bearer_auth(WRITE).send();
    assert_eq!(r.await.unwrap().status(), StatusCode::NO_CONTENT);
    assert_eq!(upload_as(&srv, WRITE, &meshes[2]).await.status(), StatusCode::CREATED);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_a_key_file_everything_stays_open() {
    let srv = Server::start(ServiceConfig::default()).await;
    let id = srv.upload_raw(&synthetic::icosphere(1)).await;
    assert_eq!(srv.get("/metrics").await.status(), StatusCode::OK);
    let r = srv.client.delete(srv.url(&format!("/meshes/{id}"))).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::NO_CONTENT);
}

/// `--metrics-addr`: `/metrics` without a key on the private address, with one on the main.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_on_a_private_address_need_no_key() {
    let srv = Server::start(keyed(1000)).await;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let private = format!("http://{}", listener.local_addr().unwrap());
    let app = cfm::service::metrics_router(srv.state.clone());
    tokio::spawn(cfm::service::serve_router(
        listener,
        srv.state.clone(),
        app,
        std::future::pending(),
    ));
    expect_problem(srv.get("/metrics").await, 401, None).await;
    let r = srv.client.get(format!("{private}/metrics")).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    assert!(r.text().await.unwrap().contains("cfm_refused_total{reason=\"unauthorized\"} 1"));
    let r = srv.client.get(format!("{private}/spectrum")).send().await.unwrap();
    expect_problem(r, 404, None).await;
}
