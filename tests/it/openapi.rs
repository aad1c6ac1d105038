//! The OpenAPI contract: openapi/openapi.yaml is the document generated from the handlers
//! (regenerate with `CFM_BLESS=1 cargo test --test it -- openapi::`), every documented route answers
//! with a documented status, and every answer validates against its documented schema.

use std::collections::BTreeSet;

use crate::support::server::*;
use cfm::mesh::synthetic;
use cfm::service::ServiceConfig;
use reqwest::multipart::{Form, Part};
use serde_json::{Value, json};

fn generated() -> Value {
    serde_json::from_str(&cfm::service::openapi_json()).unwrap()
}

#[test]
fn committed_yaml_is_the_generated_document() {
    let spec = generated();
    let yaml = yaml_serde::to_string(&spec).unwrap();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("openapi/openapi.yaml");
    if std::env::var_os("CFM_BLESS").is_some() {
        std::fs::write(&path, &yaml).unwrap();
    }
    let committed = std::fs::read_to_string(&path).unwrap();
    let parsed: Value = yaml_serde::from_str(&committed).unwrap();
    assert!(
        parsed == spec,
        "openapi/openapi.yaml is stale: run CFM_BLESS=1 cargo test --test it -- openapi::"
    );
    assert!(committed == yaml, "openapi/openapi.yaml is not formatted as generated");
    assert!(committed == cfm::service::OPENAPI_YAML, "the served copy is not the committed file");
    assert!(spec["openapi"].as_str().unwrap().starts_with("3.1"));
}

/// One observed answer.
struct Seen {
    path: &'static str,
    method: &'static str,
    status: u16,
    content_type: String,
    body: String,
}

async fn record(
    seen: &mut Vec<Seen>,
    path: &'static str,
    method: &'static str,
    r: reqwest::RequestBuilder,
) -> Value {
    let resp = r.send().await.unwrap();
    let status = resp.status().as_u16();
    let content_type = resp
        .headers()
        .get("content-type")
        .map(|v| v.to_str().unwrap().to_owned())
        .unwrap_or_default();
    let body = resp.text().await.unwrap();
    let v = serde_json::from_str(&body).unwrap_or(Value::Null);
    seen.push(Seen { path, method, status, content_type, body });
    v
}

/// The schema of a documented answer, made standalone (components attached at the root).
fn response_schema(spec: &Value, s: &Seen) -> Option<Value> {
    let op = &spec["paths"][s.path][s.method];
    assert!(op.is_object(), "{} {} is not documented", s.method, s.path);
    let resp = &op["responses"][s.status.to_string()];
    assert!(
        resp.is_object(),
        "{} {} answered {} which is not documented: {}",
        s.method,
        s.path,
        s.status,
        s.body
    );
    let content = resp.get("content")?;
    let essence = s.content_type.split(';').next().unwrap().trim();
    let media = content
        .as_object()
        .unwrap()
        .iter()
        .find(|(k, _)| k.split(';').next().unwrap().trim() == essence);
    let (_, media) = media.unwrap_or_else(|| {
        panic!(
            "{} {} {}: content type {essence} not documented ({content})",
            s.method, s.path, s.status
        )
    });
    let mut schema = media["schema"].clone();
    if let Some(obj) = schema.as_object_mut() {
        obj.insert("components".into(), spec["components"].clone());
    }
    Some(schema)
}

/// Whether `body` is valid against the documented `media` request body of `method path`.
fn request_valid(spec: &Value, path: &str, method: &str, media: &str, body: &Value) -> bool {
    let content = &spec["paths"][path][method]["requestBody"]["content"][media];
    assert!(content.is_object(), "{method} {path} documents no {media} body");
    let mut schema = content["schema"].clone();
    schema.as_object_mut().unwrap().insert("components".into(), spec["components"].clone());
    jsonschema::validator_for(&schema).unwrap().is_valid(body)
}

/// Whether `options` is valid as the `options` part of the multipart `/match`.
fn options_part_valid(spec: &Value, options: &Value) -> bool {
    let mp = &spec["paths"]["/match"]["post"]["requestBody"]["content"]["multipart/form-data"];
    let name = mp["schema"]["$ref"].as_str().unwrap().rsplit('/').next().unwrap();
    let mut schema = spec["components"]["schemas"][name]["properties"]["options"].clone();
    schema.as_object_mut().unwrap().insert("components".into(), spec["components"].clone());
    jsonschema::validator_for(&schema).unwrap().is_valid(options)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn server_and_spec_agree() {
    let spec = generated();
    let srv = Server::start(ServiceConfig { body_limit: 1 << 20, ..Default::default() }).await;
    let c = &srv.client;
    let u = |p: &str| srv.url(p);
    let mut seen = Vec::new();
    let src = bumpy_torus();
    let (tgt, _) = synthetic::permute(&src, 3);

    let a = record(
        &mut seen,
        "/meshes",
        "post",
        c.post(u("/meshes")).header("content-type", "model/off").body(off_text(&src)),
    )
    .await;
    let b =
        record(&mut seen, "/meshes", "post", c.post(u("/meshes?format=obj")).body(obj_text(&tgt)))
            .await;
    let (ida, idb) = (a["id"].as_str().unwrap().to_owned(), b["id"].as_str().unwrap().to_owned());
    record(&mut seen, "/meshes", "post", c.post(u("/meshes")).body("nonsense")).await;
    record(&mut seen, "/meshes", "post", c.post(u("/meshes")).body("OFF\n1 1 0\n0 0 0\n3 0 0 0\n"))
        .await;
    record(&mut seen, "/meshes", "post", c.post(u("/meshes?x=1")).body("OFF\n")).await;
    record(&mut seen, "/meshes", "post", c.post(u("/meshes")).body(vec![b'#'; 2 << 20])).await;
    record(&mut seen, "/meshes/{id}", "get", c.get(u(&format!("/meshes/{ida}")))).await;
    record(&mut seen, "/meshes/{id}", "get", c.get(u("/meshes/zz"))).await;
    let tmp = record(
        &mut seen,
        "/meshes",
        "post",
        c.post(u("/meshes")).body(off_text(&synthetic::icosphere(1))),
    )
    .await;
    let tmp = tmp["id"].as_str().unwrap().to_owned();
    record(&mut seen, "/meshes/{id}", "delete", c.delete(u(&format!("/meshes/{tmp}")))).await;
    record(&mut seen, "/meshes/{id}", "delete", c.delete(u(&format!("/meshes/{tmp}")))).await;

    // Every JSON body sent below is checked against the documented request schema first:
    // `post` sends schema-valid bodies, `post_bad` bodies the schema refuses.
    let post = |p: &str, v: Value| {
        assert!(request_valid(&spec, p, "post", "application/json", &v), "{p}: {v} is not valid");
        c.post(u(p)).json(&v)
    };
    let post_bad = |p: &str, v: Value| {
        assert!(!request_valid(&spec, p, "post", "application/json", &v), "{p}: {v} is valid");
        c.post(u(p)).json(&v)
    };
    record(
        &mut seen,
        "/spectrum",
        "post",
        post("/spectrum", json!({"mesh": ida, "k": 12, "eigenvectors": true})),
    )
    .await;
    record(&mut seen, "/spectrum", "post", post("/spectrum", json!({"mesh": ida, "k": 10}))).await;
    record(&mut seen, "/spectrum", "post", post_bad("/spectrum", json!({"mesh": ida, "k": -1})))
        .await;
    record(&mut seen, "/spectrum", "post", post("/spectrum", json!({"mesh": tmp, "k": 3}))).await;
    record(
        &mut seen,
        "/spectrum",
        "post",
        c.post(u("/spectrum")).header("content-type", "application/json").body("{"),
    )
    .await;
    record(&mut seen, "/spectrum", "post", c.post(u("/spectrum")).body("{}")).await;
    record(
        &mut seen,
        "/fmap",
        "post",
        post("/fmap", json!({"source": ida, "target": idb, "k": 10})),
    )
    .await;
    record(&mut seen, "/fmap", "post", post("/fmap", json!({"source": ida, "target": idb, "k": 10, "method": "least_squares", "descriptors": {"kind": "hks", "count": 20, "landmarks": [[0, 0]]}}))).await;
    record(
        &mut seen,
        "/fmap",
        "post",
        post_bad("/fmap", json!({"source": ida, "target": idb, "method": "magic"})),
    )
    .await;
    let cf = record(
        &mut seen,
        "/cfm",
        "post",
        post("/cfm", json!({"source": ida, "target": idb, "k": 10, "iterations": 20})),
    )
    .await;
    record(&mut seen, "/cfm", "post", post("/cfm", json!({"source": ida, "target": tmp}))).await;
    record(
        &mut seen,
        "/pointmap",
        "post",
        post(
            "/pointmap",
            json!({"source": ida, "target": idb, "map": cf["c1"], "direction": "source_to_target"}),
        ),
    )
    .await;
    record(&mut seen, "/pointmap", "post", post("/pointmap", json!({"source": ida, "target": idb, "map": cf["c2"], "direction": "target_to_source", "adjoint": true}))).await;
    record(&mut seen, "/pointmap", "post", post_bad("/pointmap", json!({"source": ida, "target": idb, "map": {"rows": 1, "cols": 1, "data": [1.0], "order": "col-major"}, "direction": "source_to_target"}))).await;
    let opts = json!({"k": 20, "k_init": 10, "method": "fm", "refine": "icp"});
    record(
        &mut seen,
        "/match",
        "post",
        post("/match", json!({"source": ida, "target": idb, "options": opts})),
    )
    .await;
    let options = json!({"k": 20, "k_init": 10});
    assert!(options_part_valid(&spec, &options));
    assert!(!options_part_valid(&spec, &Value::Null));
    let form = Form::new()
        .part("source", Part::text(off_text(&src)).file_name("a.off"))
        .part("target", Part::text(obj_text(&tgt)).file_name("b.obj"))
        .part("options", Part::text(options.to_string()));
    record(&mut seen, "/match", "post", c.post(u("/match")).multipart(form)).await;
    let form =
        Form::new().part("source", Part::text("garbage")).part("target", Part::text("garbage"));
    record(&mut seen, "/match", "post", c.post(u("/match")).multipart(form)).await;
    record(
        &mut seen,
        "/match",
        "post",
        c.post(u("/match")).header("content-type", "image/png").body("x"),
    )
    .await;
    // The inputs the contract refuses: the schema refuses them, and so does the server (with
    // a 422 naming the field); the integral float is an integer to both.
    let refused = [
        ("/spectrum", json!([ida, 5]), "body"),
        ("/spectrum", json!({"mesh": ida, "k": 0}), "k"),
        ("/spectrum", json!({"mesh": ida, "k": 114.5}), "k"),
        ("/spectrum", json!({"mesh": ida, "k": 12, "kk": 1}), "kk"),
        ("/spectrum", json!({"mesh": "not-an-id", "k": 12}), "mesh"),
        ("/cfm", json!({"source": ida, "target": idb, "iterations": 0}), "iterations"),
        (
            "/fmap",
            json!({"source": ida, "target": idb, "descriptors": {"count": 0}}),
            "descriptors.count",
        ),
        (
            "/fmap",
            json!({"source": ida, "target": idb, "descriptors": {"landmarks": [[0, 1, 2]]}}),
            "descriptors.landmarks[0]",
        ),
        ("/fmap", json!({"source": ida, "target": idb, "descriptors": [1]}), "descriptors"),
        (
            "/match",
            json!({"source": ida, "target": idb, "options": {"k_init": 1}}),
            "options.k_init",
        ),
        ("/match", json!({"source": ida, "target": idb, "options": null}), "options"),
        (
            "/evaluate",
            json!({"source": ida, "target_to_source": [], "truth": "0 0"}),
            "target_to_source",
        ),
        (
            "/evaluate",
            json!({"source": ida, "target_to_source": [0], "truth": "0 0", "t_max": 0}),
            "t_max",
        ),
    ];
    for (path, body, field) in refused {
        let p: &'static str = Box::leak(path.to_owned().into_boxed_str());
        let v = record(&mut seen, p, "post", post_bad(path, body.clone())).await;
        assert_eq!(
            (v["status"].as_u64(), v["field"].as_str()),
            (Some(422), Some(field)),
            "{path} {body}: {v}"
        );
    }
    let v =
        record(&mut seen, "/spectrum", "post", post("/spectrum", json!({"mesh": ida, "k": 12.0})))
            .await;
    assert_eq!(v["k"], 12, "{v}");
    let g = c.get(u(&format!("/meshes/{ida}/geometry")));
    record(&mut seen, "/meshes/{id}/geometry", "get", g).await;
    let ev = json!({"source": ida, "target_to_source": [0, 1, 2], "truth": "0 0\n1 1\n2 5\n"});
    let v = record(&mut seen, "/evaluate", "post", post("/evaluate", ev)).await;
    assert_eq!((v["rows"].clone(), v["errors"][0].clone()), (json!([0, 1, 2]), json!(0.0)), "{v}");
    // Without --nats the job routes answer 501 (job_routes_agree_with_the_spec runs them on
    // the NATS backend).
    let job = json!({"kind": "spectrum", "mesh": ida, "k": 10});
    record(&mut seen, "/jobs", "post", post("/jobs", job)).await;
    let jid = "ab".repeat(32);
    record(&mut seen, "/jobs/{id}", "get", c.get(u(&format!("/jobs/{jid}")))).await;
    record(&mut seen, "/jobs/{id}", "delete", c.delete(u(&format!("/jobs/{jid}")))).await;
    record(&mut seen, "/results/{id}", "get", c.get(u(&format!("/results/{jid}")))).await;
    // Methods a path does not have: 405, documented on the path's operations.
    record(&mut seen, "/spectrum", "post", c.put(u("/spectrum"))).await;
    for p in ["/healthz", "/readyz", "/metrics", "/openapi.json", "/openapi.yaml"] {
        let path: &'static str = Box::leak(p.to_owned().into_boxed_str());
        record(&mut seen, path, "get", c.get(u(p))).await;
    }

    // Every documented operation was exercised, and answered with a documented status and
    // a body that validates against the documented schema.
    let mut documented = BTreeSet::new();
    for (path, ops) in spec["paths"].as_object().unwrap() {
        for method in ops.as_object().unwrap().keys() {
            documented.insert((path.clone(), method.clone()));
        }
    }
    let exercised: BTreeSet<(String, String)> =
        seen.iter().map(|s| (s.path.to_owned(), s.method.to_owned())).collect();
    assert_eq!(documented, exercised);
    let statuses = check_answers(&spec, &seen);
    for code in [200, 201, 204, 400, 404, 413, 415, 422, 501] {
        assert!(statuses.contains(&code), "status {code} not exercised: {statuses:?}");
    }
    // The YAML route serves the committed document, the JSON route the generated one.
    let json_doc: Value = c.get(u("/openapi.json")).send().await.unwrap().json().await.unwrap();
    assert_eq!(json_doc, spec);
}

/// Checks that every answer in `seen` has a documented status and validates against its
/// documented schema; the statuses seen.
fn check_answers(spec: &Value, seen: &[Seen]) -> BTreeSet<u16> {
    let mut statuses = BTreeSet::new();
    for s in seen {
        statuses.insert(s.status);
        let Some(schema) = response_schema(spec, s) else { continue };
        let instance: Value = if s.content_type.contains("json") {
            serde_json::from_str(&s.body).unwrap()
        } else if s.content_type.contains("yaml") {
            yaml_serde::from_str(&s.body).unwrap()
        } else {
            Value::String(s.body.clone())
        };
        let v = jsonschema::validator_for(&schema).unwrap();
        let errors: Vec<String> = v.iter_errors(&instance).map(|e| e.to_string()).collect();
        assert!(
            errors.is_empty(),
            "{} {} {}: {errors:?}\n{}",
            s.method,
            s.path,
            s.status,
            s.body.chars().take(400).collect::<String>()
        );
    }
    statuses
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn job_routes_agree_with_the_spec() {
    use crate::support::cluster::Nats;
    let Some(nats) = Nats::start("job_routes_agree_with_the_spec") else { return };
    let spec = generated();
    let mut n = cfm::service::NatsConfig::new(nats.url());
    (n.mesh_bytes, n.basis_bytes, n.result_bytes) = (64 << 20, 64 << 20, 64 << 20);
    let backend = cfm::service::Backend::start(n).await.unwrap();
    let state =
        cfm::service::AppState::build(ServiceConfig::default(), None, Some(backend)).unwrap();
    cfm::service::start_worker(&state);
    let srv = Server::start_state(state).await;
    let (c, u) = (&srv.client, |p: &str| srv.url(p));
    let until = std::time::Instant::now() + std::time::Duration::from_secs(20);
    while srv.get("/readyz").await.status() != 200 {
        assert!(std::time::Instant::now() < until, "never ready");
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    let src = bumpy_torus();
    let (tgt, _) = synthetic::permute(&src, 3);
    let (ida, idb) = (srv.upload_raw(&src).await, srv.upload_raw(&tgt).await);
    let mut seen = Vec::new();
    let post = |p: &str, v: Value| {
        assert!(request_valid(&spec, p, "post", "application/json", &v), "{p}: {v} is not valid");
        c.post(u(p)).json(&v)
    };
    let one =
        json!({"kind": "match", "source": ida, "target": idb, "options": {"k": 20, "k_init": 8}});
    let job = record(&mut seen, "/jobs", "post", post("/jobs", one)).await;
    let id = job["id"].as_str().unwrap().to_owned();
    let batch =
        json!({"kind": "match", "source": ida, "targets": [idb, ida], "options": {"k": 16}});
    let b = record(&mut seen, "/jobs", "post", post("/jobs", batch)).await;
    let spectrum = json!({"kind": "spectrum", "mesh": ida, "k": 12, "eigenvectors": true});
    let sj = record(&mut seen, "/jobs", "post", post("/jobs", spectrum)).await;
    let unknown = "cd".repeat(32);
    record(&mut seen, "/jobs", "post", post("/jobs", json!({"kind": "spectrum", "mesh": unknown})))
        .await;
    record(
        &mut seen,
        "/jobs",
        "post",
        post("/jobs", json!({"kind": "spectrum", "mesh": ida, "k": 900})),
    )
    .await;
    record(
        &mut seen,
        "/jobs",
        "post",
        c.post(u("/jobs")).header("content-type", "application/json").body("{"),
    )
    .await;
    record(
        &mut seen,
        "/jobs",
        "post",
        c.post(u("/jobs")).header("content-type", "text/csv").body("a"),
    )
    .await;
    for j in [&id, b["id"].as_str().unwrap(), sj["id"].as_str().unwrap()] {
        loop {
            let v: Value = srv.get(&format!("/jobs/{j}")).await.json().await.unwrap();
            if v["state"] == "done" {
                break;
            }
            assert!(std::time::Instant::now() < until + std::time::Duration::from_secs(60), "{v}");
            tokio::time::sleep(std::time::Duration::from_millis(100)).await;
        }
        record(&mut seen, "/jobs/{id}", "get", c.get(u(&format!("/jobs/{j}")))).await;
        record(&mut seen, "/results/{id}", "get", c.get(u(&format!("/results/{j}")))).await;
    }
    record(&mut seen, "/jobs/{id}", "get", c.get(u(&format!("/jobs/{unknown}")))).await;
    record(&mut seen, "/results/{id}", "get", c.get(u(&format!("/results/{unknown}")))).await;
    record(&mut seen, "/jobs/{id}", "delete", c.delete(u(&format!("/jobs/{id}")))).await;
    record(&mut seen, "/jobs/{id}", "delete", c.delete(u(&format!("/jobs/{unknown}")))).await;
    let statuses = check_answers(&spec, &seen);
    for code in [200, 202, 400, 404, 409, 415, 422] {
        assert!(statuses.contains(&code), "status {code} not exercised: {statuses:?}");
    }
}
