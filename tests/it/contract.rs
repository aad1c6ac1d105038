//! The exact contract: the server refuses what the OpenAPI document refuses and accepts what
//! it accepts (strict JSON, stated limits, multipart parts once each), and no problem detail
//! shows Rust types or debug output.

use crate::support::server::*;
use cfm::mesh::synthetic;
use cfm::service::ServiceConfig;
use reqwest::StatusCode;
use reqwest::multipart::{Form, Part};
use serde_json::{Value, json};

fn spec() -> Value {
    serde_json::from_str(&cfm::service::openapi_json()).unwrap()
}

fn schema<'a>(spec: &'a Value, name: &str) -> &'a Value {
    &spec["components"]["schemas"][name]
}

/// Whether `detail` shows code internals: Rust type names, `Option` debug output, paths,
/// struct debug output (`{ field:`).
fn shows_internals(detail: &str) -> Option<String> {
    let words = ["usize", "u32", "u64", "f64", "i64", "isize", "u8"];
    for w in detail.split(|c: char| !(c.is_alphanumeric() || c == '_')) {
        if words.contains(&w) || w == "None" {
            return Some(w.to_owned());
        }
    }
    for s in ["Some(", "struct ", "::", "LineCol", "ParseError"] {
        if detail.contains(s) {
            return Some(s.to_owned());
        }
    }
    // `{ name:` as debug output writes a struct.
    for (i, _) in detail.match_indices("{ ") {
        let rest = &detail[i + 2..];
        let end = rest.find(|c: char| !(c.is_ascii_lowercase() || c == '_')).unwrap_or(rest.len());
        if end > 0 && rest[end..].starts_with(':') {
            return Some(rest[..end + 1].to_owned());
        }
    }
    None
}

#[test]
fn the_internals_pattern_catches_what_it_should() {
    assert!(shows_internals("expected usize").is_some());
    assert!(shows_internals("line Some(13)").is_some());
    assert!(shows_internals("ParseError { location: LineCol { line: 1 } }").is_some());
    assert!(shows_internals("expected struct MatchOptionsSpec").is_some());
    assert!(shows_internals("k: 0 is less than the minimum of 1").is_none());
    assert!(shows_internals("options: null is not of type \"object\"").is_none());
}

#[test]
fn the_document_states_the_limits() {
    let spec = spec();
    // The descriptors of /fmap and /cfm need an eigenvalue above zero: k = 2 at least.
    for (s, min) in [("SpectrumRequest", 1), ("FmapRequest", 2), ("CfmRequest", 2)] {
        let k = &schema(&spec, s)["properties"]["k"];
        assert_eq!(k["minimum"], min, "{s}.k: {k}");
        assert_eq!(k["maximum"], 1000, "{s}.k: {k}");
    }
    assert_eq!(schema(&spec, "CfmRequest")["properties"]["iterations"]["minimum"], 1);
    assert_eq!(schema(&spec, "DescriptorSpec")["properties"]["count"]["minimum"], 1);
    assert_eq!(schema(&spec, "MatchOptionsSpec")["properties"]["k_init"]["minimum"], 2);
    for s in ["DescriptorSpec", "MatchOptionsSpec"] {
        let pair = &schema(&spec, s)["properties"]["landmarks"]["items"];
        assert_eq!((&pair["minItems"], &pair["maxItems"]), (&json!(2), &json!(2)), "{s}: {pair}");
    }
    let mp = schema(&spec, "MatchMultipart");
    for part in ["source", "target"] {
        let p = &mp["properties"][part];
        assert_eq!((&p["type"], &p["format"]), (&json!("string"), &json!("binary")), "{p}");
    }
    assert_eq!(mp["properties"]["options"]["$ref"], "#/components/schemas/MatchOptionsSpec");
    let upload = &spec["paths"]["/meshes"]["post"];
    assert_eq!(upload["requestBody"]["required"], true);
    let format = &upload["parameters"][0];
    assert_eq!(format["name"], "format");
    let enum_of = |v: &Value| -> Value {
        match v["schema"]["$ref"].as_str() {
            Some(r) => schema(&spec, r.rsplit('/').next().unwrap())["enum"].clone(),
            None => v["schema"]["enum"].clone(),
        }
    };
    let names = format["schema"]["oneOf"]
        .as_array()
        .and_then(|a| a.iter().find(|s| s.get("$ref").is_some()))
        .map(|s| enum_of(&json!({"schema": s})))
        .unwrap_or_else(|| enum_of(format));
    assert_eq!(names, json!(["off", "ply", "obj"]), "{format}");
    assert_eq!(spec["components"]["securitySchemes"]["bearer"]["scheme"], "bearer");
    for (path, ops) in spec["paths"].as_object().unwrap() {
        let open = path == "/healthz" || path == "/readyz";
        for (method, op) in ops.as_object().unwrap() {
            let r = &op["responses"];
            assert!(r.get("405").is_some(), "{method} {path}: no 405");
            if open {
                assert!(op.get("security").is_none(), "{method} {path} is open");
                continue;
            }
            assert_eq!(op["security"], json!([{"bearer": []}, {}]), "{method} {path}");
            for status in ["401", "403", "414", "429", "503"] {
                assert!(r.get(status).is_some(), "{method} {path}: no {status}");
            }
            assert_eq!(r.get("408").is_some(), method == "post", "{method} {path}: 408");
        }
    }
}

async fn raw(srv: &Server, path: &str, body: &str) -> reqwest::Response {
    srv.post_raw(path, body, "application/json").await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn strict_json_and_exact_limits() {
    let srv = Server::start(ServiceConfig::default()).await;
    let id = srv.upload_raw(&synthetic::icosphere(3)).await;
    // A JSON array where an object is expected: at the top and deeper.
    let r = srv.post_json("/spectrum", &json!([id, 5])).await;
    expect_problem(r, 422, Some("body")).await;
    let body = json!({"source": id, "target": id, "descriptors": [1]});
    expect_problem(srv.post_json("/fmap", &body).await, 422, Some("descriptors")).await;
    let body = json!({"source": id, "target": id, "options": [["k", 20]]});
    expect_problem(srv.post_json("/match", &body).await, 422, Some("options")).await;
    // Data after the value.
    let r = raw(&srv, "/spectrum", &format!(r#"{{"mesh": "{id}", "k": 5}} x"#)).await;
    let p = expect_problem(r, 400, None).await;
    assert!(p["detail"].as_str().unwrap().contains("trailing"), "{p}");
    let r = raw(&srv, "/spectrum", &format!(r#"{{"mesh": "{id}", "k": 5}}{{}}"#)).await;
    expect_problem(r, 400, None).await;
    // A key twice, at the top and deeper.
    let r = raw(&srv, "/spectrum", &format!(r#"{{"mesh": "{id}", "k": 5, "k": 6}}"#)).await;
    let p = expect_problem(r, 422, Some("k")).await;
    assert!(p["detail"].as_str().unwrap().contains("more than once"), "{p}");
    let body = format!(
        r#"{{"source": "{id}", "target": "{id}", "descriptors": {{"count": 5, "count": 6}}}}"#
    );
    expect_problem(raw(&srv, "/fmap", &body).await, 422, Some("descriptors.count")).await;
    // Unknown fields, named, at any depth.
    let body = json!({"source": id, "target": id, "descriptors": {"kinds": "wks"}});
    expect_problem(srv.post_json("/fmap", &body).await, 422, Some("descriptors.kinds")).await;
    // JSON Schema's integers: 114.0 is one, 114.5 is not.
    let r = raw(&srv, "/spectrum", &format!(r#"{{"mesh": "{id}", "k": 114.0}}"#)).await;
    assert_eq!(r.status(), StatusCode::OK);
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["k"], 114);
    let r = raw(&srv, "/spectrum", &format!(r#"{{"mesh": "{id}", "k": 114.5}}"#)).await;
    expect_problem(r, 422, Some("k")).await;
    let r = raw(&srv, "/spectrum", &format!(r#"{{"mesh": "{id}", "k": 1e300}}"#)).await;
    expect_problem(r, 422, Some("k")).await;
    // The stated minimums are the enforced ones.
    expect_problem(srv.post_json("/spectrum", &json!({"mesh": id, "k": 0})).await, 422, Some("k"))
        .await;
    let body = json!({"source": id, "target": id, "k": 10, "iterations": 0});
    expect_problem(srv.post_json("/cfm", &body).await, 422, Some("iterations")).await;
    let body = json!({"source": id, "target": id, "k": 10, "descriptors": {"count": 0}});
    expect_problem(srv.post_json("/fmap", &body).await, 422, Some("descriptors.count")).await;
    let body = json!({"source": id, "target": id, "k": 10, "iterations": 1});
    assert_eq!(srv.post_json("/cfm", &body).await.status(), StatusCode::OK);
    // Landmark pairs have exactly two vertices.
    let body =
        json!({"source": id, "target": id, "k": 10, "descriptors": {"landmarks": [[0, 1, 2]]}});
    expect_problem(srv.post_json("/fmap", &body).await, 422, Some("descriptors.landmarks[0]"))
        .await;
    let body = json!({"source": id, "target": id, "options": {"landmarks": [[3]]}});
    expect_problem(srv.post_json("/match", &body).await, 422, Some("options.landmarks[0]")).await;
    // A malformed id in a body is refused by its pattern.
    expect_problem(srv.post_json("/spectrum", &json!({"mesh": "zz"})).await, 422, Some("mesh"))
        .await;
    // Only the documented format names.
    let off = off_text(&synthetic::icosphere(1));
    let r = srv.post_raw("/meshes?format=OFF", &off, "application/octet-stream").await;
    expect_problem(r, 415, Some("format")).await;
    let r = srv.post_raw("/meshes?format=off", &off, "application/octet-stream").await;
    assert_eq!(r.status(), StatusCode::CREATED);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn multipart_parts_count_once() {
    let srv = Server::start(ServiceConfig::default()).await;
    let m = off_text(&synthetic::icosphere(2));
    let send = |form: Form| srv.client.post(srv.url("/match")).multipart(form).send();
    let form = Form::new()
        .part("source", Part::text(m.clone()))
        .part("source", Part::text(m.clone()))
        .part("target", Part::text(m.clone()));
    let p = expect_problem(send(form).await.unwrap(), 422, Some("source")).await;
    assert!(p["detail"].as_str().unwrap().contains("more than once"), "{p}");
    let form = Form::new()
        .part("source", Part::text(m.clone()))
        .part("target", Part::text(m.clone()))
        .part("target", Part::text(m.clone()));
    expect_problem(send(form).await.unwrap(), 422, Some("target")).await;
    let opts = json!({"k": 20, "k_init": 10}).to_string();
    let form = Form::new()
        .part("options", Part::text(opts.clone()))
        .part("source", Part::text(m.clone()))
        .part("target", Part::text(m.clone()))
        .part("options", Part::text(opts.clone()));
    expect_problem(send(form).await.unwrap(), 422, Some("options")).await;
    // `options` is an object: not null, not empty, strict like the JSON bodies.
    for (bad, status, field) in [
        ("null", 422, "options"),
        ("", 400, "options"),
        ("{\"k\": 20, \"k\": 30}", 422, "options.k"),
        ("{\"k\": 20} []", 400, "options"),
        ("{\"k\": 0}", 422, "options.k"),
    ] {
        let form = Form::new()
            .part("source", Part::text(m.clone()))
            .part("target", Part::text(m.clone()))
            .part("options", Part::text(bad.to_owned()));
        let p = expect_problem(send(form).await.unwrap(), status, Some(field)).await;
        assert!(shows_internals(p["detail"].as_str().unwrap()).is_none(), "{p}");
    }
    let form = Form::new()
        .part("source", Part::text(m.clone()))
        .part("target", Part::text(m.clone()))
        .part("options", Part::text(opts));
    assert_eq!(send(form).await.unwrap().status(), StatusCode::OK);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_upload_reports_its_own_format() {
    let srv = Server::start(ServiceConfig::default()).await;
    let m = synthetic::icosphere(1);
    let first = srv.upload(&obj_text(&m), "model/obj").await;
    assert_eq!(first["format"], "obj");
    let again = srv.upload(&off_text(&m), "model/off").await;
    assert_eq!(again["id"], first["id"]);
    assert_eq!(again["format"], "off");
    let got: Value =
        srv.get(&format!("/meshes/{}", first["id"].as_str().unwrap())).await.json().await.unwrap();
    assert_eq!(got["format"], "obj");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn no_detail_shows_code_internals() {
    let srv = Server::start(ServiceConfig::default()).await;
    let id = srv.upload_raw(&synthetic::icosphere(2)).await;
    let bodies = [
        ("/spectrum", json!({"mesh": id, "k": -1})),
        ("/spectrum", json!({"mesh": id, "k": 1.5})),
        ("/spectrum", json!({"mesh": id, "k": "ten"})),
        ("/spectrum", json!({"mesh": id, "k": null})),
        ("/spectrum", json!({"mesh": id, "eigenvectors": 1})),
        ("/spectrum", json!({"mesh": 5})),
        ("/spectrum", json!([id, 5])),
        ("/spectrum", json!(null)),
        ("/fmap", json!({"source": id, "target": id, "mu": "x"})),
        ("/fmap", json!({"source": id, "target": id, "mu": -1})),
        ("/fmap", json!({"source": id, "target": id, "descriptors": {"landmarks": [[0, -1]]}})),
        ("/fmap", json!({"source": id, "target": id, "descriptors": {"landmarks": [0, 1]}})),
        ("/fmap", json!({"source": id, "target": id, "method": {"fm": 1}})),
        ("/cfm", json!({"source": id, "target": id, "iterations": 1e9})),
        ("/cfm", json!({"source": id, "target": id, "descriptors": {"kind": ["wks"]}})),
        (
            "/pointmap",
            json!({"source": id, "target": id, "map": {"rows": 1, "cols": 1, "data": ["x"]}, "direction": "source_to_target"}),
        ),
        (
            "/pointmap",
            json!({"source": id, "target": id, "map": {"rows": 1, "cols": 1, "data": [1], "order": "col-major"}, "direction": "source_to_target"}),
        ),
        ("/pointmap", json!({"source": id, "target": id, "map": [1.0], "direction": "x"})),
        ("/match", json!({"source": id, "target": id, "options": 5})),
        ("/match", json!({"source": id, "target": id, "options": {"k": 1e20}})),
        ("/match", json!({"source": id, "target": id, "options": {"method": {"x": 1}}})),
        ("/match", json!({"source": id, "target": id, "options": {"retry_below": "high"}})),
        ("/match", json!({"source": id, "target": id, "options": {"landmarks": [[0, 1.5]]}})),
    ];
    for (path, body) in bodies {
        let r = srv.post_json(path, &body).await;
        let status = r.status().as_u16();
        let p = expect_problem(r, status, None).await;
        assert!(status == 400 || status == 422, "{path} {body}: {status} {p}");
        assert!(p["field"].is_string(), "{path} {body}: no field in {p}");
        let detail = p["detail"].as_str().unwrap();
        assert!(shows_internals(detail).is_none(), "{path} {body}: {detail}");
    }
    let raws = [
        ("/spectrum", "{\"mesh\": "),
        ("/spectrum", "{\"mesh\": \"a\",}"),
        ("/spectrum", "{\"k\": 1e400}"),
        ("/spectrum", ""),
    ];
    for (path, body) in raws {
        let r = srv.post_raw(path, body, "application/json").await;
        let p = expect_problem(r, 400, None).await;
        let detail = p["detail"].as_str().unwrap();
        assert!(shows_internals(detail).is_none(), "{path} {body}: {detail}");
    }
    // Mesh readers: the PLY reader's own messages carry its parse state; ours name the line.
    let ply_head = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";
    let meshes = [
        format!("{ply_head}0 0 0\n1 x 0\n0 1 0\n3 0 1 2\n"),
        format!("{ply_head}0 0 0\n1 0\n0 1 0\n3 0 1 2\n"),
        "ply\nformat ascii 1.0\nelement vertex three\nend_header\n".to_owned(),
        "ply\nproperty float x\nend_header\n".to_owned(),
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty list uchar float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n".to_owned(),
        "OFF\n3 1 0\n0 0 0\n1 0 x\n0 1 0\n3 0 1 2\n".to_owned(),
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n".to_owned(),
    ];
    for (i, text) in meshes.iter().enumerate() {
        let ct = if i < 5 {
            "model/ply"
        } else if i == 5 {
            "model/off"
        } else {
            "model/obj"
        };
        let r = srv.post_raw("/meshes", text, ct).await;
        let status = r.status().as_u16();
        let p = expect_problem(r, status, Some("body")).await;
        assert!(status == 415 || status == 422, "{text}: {status} {p}");
        let detail = p["detail"].as_str().unwrap();
        assert!(shows_internals(detail).is_none(), "{text}: {detail}");
        if i < 2 {
            assert!(detail.contains("line "), "{detail}");
        }
    }
}
