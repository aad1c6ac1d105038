//! Helpers of the service tests: a server on 127.0.0.1:0 and request shorthands.
#![allow(dead_code)]

use std::sync::Arc;

use cfm::mesh::synthetic::{self, RawMesh};
use cfm::service::{self, AppState, ServiceConfig};
use reqwest::{Response, StatusCode};
use serde_json::Value;

/// A running server (stopped when dropped).
pub struct Server {
    pub base: String,
    pub client: reqwest::Client,
    pub state: Arc<AppState>,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<std::io::Result<()>>>,
}

impl Drop for Server {
    fn drop(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
    }
}

impl Server {
    pub async fn start(config: ServiceConfig) -> Server {
        Self::start_state(AppState::new(config)).await
    }

    /// A server on `state` (for instance one made by `AppState::with_cache_dir`).
    pub async fn start_state(state: Arc<AppState>) -> Server {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let st = state.clone();
        let task = tokio::spawn(async move {
            service::serve(listener, st, async {
                let _ = rx.await;
            })
            .await
        });
        Server {
            base: format!("http://{addr}"),
            client: reqwest::Client::new(),
            state,
            stop: Some(tx),
            task: Some(task),
        }
    }

    /// A server that keeps its bases and meshes in the cache directory `dir`.
    pub async fn start_with_cache_dir(config: ServiceConfig, dir: &std::path::Path) -> Server {
        Self::start_state(AppState::with_cache_dir(config, dir).unwrap()).await
    }

    /// The address served on (`127.0.0.1:PORT`).
    pub fn addr(&self) -> String {
        self.base.trim_start_matches("http://").to_owned()
    }

    /// Sends the stop signal and returns the task that serves until the stop is complete.
    pub fn stop(&mut self) -> tokio::task::JoinHandle<std::io::Result<()>> {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        self.task.take().expect("the server was stopped already")
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    pub async fn get(&self, path: &str) -> Response {
        self.client.get(self.url(path)).send().await.unwrap()
    }

    pub async fn post_json(&self, path: &str, body: &Value) -> Response {
        self.client.post(self.url(path)).json(body).send().await.unwrap()
    }

    pub async fn post_ok(&self, path: &str, body: &Value) -> Value {
        let r = self.post_json(path, body).await;
        let status = r.status();
        let v: Value = r.json().await.unwrap();
        assert_eq!(status, StatusCode::OK, "{v}");
        v
    }

    pub async fn post_raw(&self, path: &str, body: &str, content_type: &str) -> Response {
        self.client
            .post(self.url(path))
            .header("content-type", content_type)
            .body(body.to_owned())
            .send()
            .await
            .unwrap()
    }

    /// Uploads a mesh file; returns the 201 body.
    pub async fn upload(&self, text: &str, content_type: &str) -> Value {
        let r = self.post_raw("/meshes", text, content_type).await;
        let status = r.status();
        let loc = r.headers().get("location").map(|v| v.to_str().unwrap().to_owned());
        let v: Value = r.json().await.unwrap();
        assert_eq!(status, StatusCode::CREATED, "{v}");
        assert_eq!(loc.unwrap(), format!("/meshes/{}", v["id"].as_str().unwrap()));
        v
    }

    /// Uploads a raw mesh as OFF; returns its id.
    pub async fn upload_raw(&self, m: &RawMesh) -> String {
        self.upload(&off_text(m), "model/off").await["id"].as_str().unwrap().to_owned()
    }
}

/// Checks that `r` is a problem+json answer with `status` (and `field`); returns its body.
pub async fn expect_problem(r: Response, status: u16, field: Option<&str>) -> Value {
    let got = r.status().as_u16();
    let ct = r.headers().get("content-type").map(|v| v.to_str().unwrap().to_owned());
    let text = r.text().await.unwrap();
    assert_eq!(got, status, "{text}");
    assert_eq!(ct.as_deref(), Some("application/problem+json"), "{text}");
    let v: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["status"], status);
    assert!(v["type"].as_str().unwrap().starts_with("urn:cfm:problem:"), "{v}");
    assert!(!v["title"].as_str().unwrap().is_empty());
    assert!(!v["detail"].as_str().unwrap().is_empty());
    if let Some(f) = field {
        assert_eq!(v["field"], f, "{v}");
    }
    v
}

/// The keys and shapes of the object `cfm match` prints.
pub fn check_match_object(m: &Value, n_source: usize, n_target: usize, k: usize) {
    let mut keys: Vec<&str> = m.as_object().unwrap().keys().map(String::as_str).collect();
    keys.sort_unstable();
    assert_eq!(
        keys,
        [
            "c1",
            "c2",
            "diagnostics",
            "k",
            "k_init",
            "method",
            "n_source",
            "n_target",
            "refine",
            "seconds",
            "source",
            "source_to_target",
            "target",
            "target_to_source"
        ]
    );
    assert_eq!(m["n_source"], n_source);
    assert_eq!(m["n_target"], n_target);
    assert_eq!(m["k"], k);
    assert_eq!(m["target_to_source"].as_array().unwrap().len(), n_target);
    assert_eq!(m["source_to_target"].as_array().unwrap().len(), n_source);
    assert!(
        m["target_to_source"]
            .as_array()
            .unwrap()
            .iter()
            .all(|v| (v.as_u64().unwrap() as usize) < n_source)
    );
    assert_eq!(m["c1"]["rows"], k);
    assert_eq!(m["c1"]["data"].as_array().unwrap().len(), k * k);
    assert!(m["seconds"]["total"].as_f64().unwrap() > 0.0);
}

/// A torus with an asymmetric bump (as in tests/cli_match.rs).
pub fn bumpy_torus() -> RawMesh {
    synthetic::bumpy_torus(40, 16, 0.0, 0)
}

pub fn off_text(m: &RawMesh) -> String {
    synthetic::off_text(m)
}

pub fn obj_text(m: &RawMesh) -> String {
    let mut s = String::from("# test\n");
    for p in &m.0 {
        s += &format!("v {:e} {:e} {:e}\n", p[0], p[1], p[2]);
    }
    for t in &m.1 {
        s += &format!("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    s
}
