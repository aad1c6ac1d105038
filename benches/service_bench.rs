//! Load generator for `cfm serve` (see bench/SERVICE.md for the recorded figures).
//!
//! ```text
//! cargo bench --bench service_bench -- URL MODE SOURCE TARGET [N] [CONCURRENCY]
//! ```
//! * `spectrum`: uploads SOURCE, times a cold and a warm `POST /spectrum` (k = 100).
//! * `cfm-pointmap`: uploads both, warms the k = 50 bases, then sends N pairs of
//!   `POST /cfm` (k = 50) + `POST /pointmap` (its C1) with CONCURRENCY clients; prints
//!   p50/p99 latency of the pair and pairs per second.
//! * `match`: sends N `POST /match` multipart uploads of the pair at once (CONCURRENCY = N)
//!   and counts the statuses; then one more, timed.
//! * `match-one`: uploads both and times one cold `POST /match` by id (k = 100 defaults).

use std::time::{Duration, Instant};

use serde_json::{Value, json};

fn pct(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

async fn upload(c: &reqwest::Client, url: &str, path: &str) -> String {
    let body = std::fs::read(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let r = c.post(format!("{url}/meshes")).body(body).send().await.unwrap();
    let v: Value = r.json().await.unwrap();
    v["id"].as_str().unwrap_or_else(|| panic!("upload failed: {v}")).to_owned()
}

#[tokio::main]
async fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    if args.len() < 4 {
        eprintln!("usage: service_bench URL MODE SOURCE TARGET [N] [CONCURRENCY]");
        // A bare `cargo bench` runs every bench: without a server there is nothing to time.
        std::process::exit(if args.is_empty() { 0 } else { 2 });
    }
    let (url, mode, sp, tp) = (args[0].clone(), args[1].as_str(), &args[2], &args[3]);
    let n: usize = args.get(4).and_then(|s| s.parse().ok()).unwrap_or(50);
    let conc: usize = args.get(5).and_then(|s| s.parse().ok()).unwrap_or(1).max(1);
    let c = reqwest::Client::builder().timeout(Duration::from_secs(600)).build().unwrap();
    match mode {
        "spectrum" => {
            let id = upload(&c, &url, sp).await;
            let mut times = Vec::new();
            for _ in 0..2 {
                let t = Instant::now();
                let r = c
                    .post(format!("{url}/spectrum"))
                    .json(&json!({"mesh": id, "k": 100}))
                    .send()
                    .await
                    .unwrap();
                let v: Value = r.json().await.unwrap();
                times.push((t.elapsed().as_secs_f64(), v["cache"].clone()));
            }
            println!(
                "spectrum k=100: first {:.4} s ({}), second {:.6} s ({}), ratio {:.0}x",
                times[0].0,
                times[0].1,
                times[1].0,
                times[1].1,
                times[0].0 / times[1].0
            );
        }
        "cfm-pointmap" => {
            let ida = upload(&c, &url, sp).await;
            let idb = upload(&c, &url, tp).await;
            for id in [&ida, &idb] {
                let r = c.post(format!("{url}/spectrum")).json(&json!({"mesh": id, "k": 50}));
                assert!(r.send().await.unwrap().status().is_success());
            }
            let t_all = Instant::now();
            let per = n.div_ceil(conc);
            let mut tasks = Vec::new();
            for _ in 0..conc {
                let (c, url, ida, idb) = (c.clone(), url.clone(), ida.clone(), idb.clone());
                tasks.push(tokio::spawn(async move {
                    let mut lat = Vec::new();
                    let mut bad = 0;
                    for _ in 0..per {
                        let t = Instant::now();
                        let r = c
                            .post(format!("{url}/cfm"))
                            .json(&json!({"source": ida, "target": idb, "k": 50}))
                            .send()
                            .await
                            .unwrap();
                        if !r.status().is_success() {
                            bad += 1;
                            continue;
                        }
                        let v: Value = r.json().await.unwrap();
                        let r = c
                            .post(format!("{url}/pointmap"))
                            .json(&json!({"source": ida, "target": idb, "map": v["c1"], "direction": "source_to_target"}))
                            .send()
                            .await
                            .unwrap();
                        if !r.status().is_success() {
                            bad += 1;
                            continue;
                        }
                        let _: Value = r.json().await.unwrap();
                        lat.push(t.elapsed().as_secs_f64());
                    }
                    (lat, bad)
                }));
            }
            let mut lat = Vec::new();
            let mut bad = 0;
            for t in tasks {
                let (l, b) = t.await.unwrap();
                lat.extend(l);
                bad += b;
            }
            let wall = t_all.elapsed().as_secs_f64();
            lat.sort_by(f64::total_cmp);
            println!(
                "cfm+pointmap k=50: {} pairs ({} failed), concurrency {conc}: p50 {:.3} s, p99 {:.3} s, {:.2} pairs/s",
                lat.len(),
                bad,
                pct(&lat, 0.5),
                pct(&lat, 0.99),
                lat.len() as f64 / wall
            );
        }
        "match" => {
            let (s, t) = (std::fs::read(sp).unwrap(), std::fs::read(tp).unwrap());
            let t_all = Instant::now();
            let mut tasks = Vec::new();
            for _ in 0..n {
                let (c, url, s, t) = (c.clone(), url.clone(), s.clone(), t.clone());
                tasks.push(tokio::spawn(async move {
                    let form = reqwest::multipart::Form::new()
                        .part("source", reqwest::multipart::Part::bytes(s).file_name("source.off"))
                        .part("target", reqwest::multipart::Part::bytes(t).file_name("target.off"));
                    let t0 = Instant::now();
                    match c.post(format!("{url}/match")).multipart(form).send().await {
                        Ok(r) => {
                            let st = r.status().as_u16();
                            let _ = r.bytes().await;
                            (st, t0.elapsed().as_secs_f64())
                        }
                        Err(_) => (0, t0.elapsed().as_secs_f64()),
                    }
                }));
            }
            let mut counts = std::collections::BTreeMap::new();
            let mut slowest = 0f64;
            for t in tasks {
                let (st, s) = t.await.unwrap();
                *counts.entry(st).or_insert(0) += 1;
                slowest = slowest.max(s);
            }
            println!(
                "{n} concurrent /match: statuses {counts:?} (0 = transport error), slowest {slowest:.2} s, wall {:.2} s",
                t_all.elapsed().as_secs_f64()
            );
        }
        "match-one" => {
            let ida = upload(&c, &url, sp).await;
            let idb = upload(&c, &url, tp).await;
            let t = Instant::now();
            let r = c
                .post(format!("{url}/match"))
                .json(&json!({"source": ida, "target": idb}))
                .send()
                .await
                .unwrap();
            let st = r.status();
            let v: Value = r.json().await.unwrap();
            println!(
                "one /match by id: status {st}, {:.3} s wall, server stages {}",
                t.elapsed().as_secs_f64(),
                v["seconds"]
            );
        }
        other => {
            eprintln!("unknown mode {other}");
            std::process::exit(2);
        }
    }
}
