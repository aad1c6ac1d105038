//! Deployment behaviour of the real `cfm serve` process: SIGTERM lets a running job finish and
//! exits 0; a restart with `--cache-dir` serves the basis from disk without recomputing; a
//! damaged cache file is never served. (Unix only: signals are sent with `kill`.)
#![cfg(unix)]

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::support::server::off_text;
use serde_json::{Value, json};

/// A `cfm serve` child process on a free port.
struct Proc {
    child: Child,
    base: String,
    client: reqwest::Client,
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start(extra: &[&str]) -> Proc {
    let mut child = Command::new(env!("CARGO_BIN_EXE_cfm"))
        .args(["serve", "--addr", "127.0.0.1:0", "--log-format", "text"])
        .args(extra)
        .env_remove("CFM_CACHE_DIR")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut sent = false;
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if !sent && let Some(url) = line.strip_prefix("cfm serve: listening on ") {
                let _ = tx.send(url.to_string());
                sent = true;
            }
        }
    });
    let base = rx.recv_timeout(Duration::from_secs(60)).expect("server did not start");
    Proc { child, base, client: reqwest::Client::new() }
}

impl Proc {
    async fn upload(&self, m: &cfm::mesh::synthetic::RawMesh) -> String {
        let r = self
            .client
            .post(format!("{}/meshes", self.base))
            .header("content-type", "model/off")
            .body(off_text(m))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 201);
        r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_owned()
    }
    async fn spectrum(&self, id: &str, k: usize) -> Value {
        let r = self
            .client
            .post(format!("{}/spectrum", self.base))
            .json(&json!({"mesh": id, "k": k}))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
        r.json().await.unwrap()
    }
    fn terminate(&self) {
        let ok = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status()
            .unwrap()
            .success();
        assert!(ok);
    }
    /// Waits for the exit and returns the code.
    fn wait_exit(&mut self, limit: Duration) -> Option<i32> {
        let t = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                return s.code();
            }
            assert!(t.elapsed() < limit, "process still running after {limit:?}");
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    async fn running_jobs(&self) -> f64 {
        self.metric("cfm_jobs_running").await
    }
    /// The value of an unlabelled metric (0 when absent).
    async fn metric(&self, name: &str) -> f64 {
        let text = self
            .client
            .get(format!("{}/metrics", self.base))
            .send()
            .await
            .unwrap()
            .text()
            .await
            .unwrap();
        text.lines()
            .find_map(|l| l.strip_prefix(name).and_then(|r| r.strip_prefix(' ')))
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or(0.0)
    }
}

fn key_of(hex: &str) -> cfm::spectral::laplacian::BasisKey {
    cfm::spectral::laplacian::BasisKey {
        mesh: hex.parse().unwrap(),
        mass: cfm::spectral::laplacian::MassKind::Lumped,
        mollify: false,
    }
}

fn tempdir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("cfm-deploy-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_during_a_job_lets_it_finish_and_exits_zero() {
    let mut p = start(&["--workers", "1", "--threads", "1", "--grace", "60"]);
    // A job of about a second or more: 10242 vertices, k = 150.
    let (v, f) = cfm::mesh::synthetic::icosphere(5);
    let id = p.upload(&(v, f)).await;
    let base = p.base.clone();
    let client = p.client.clone();
    let job = tokio::spawn(async move {
        client.post(format!("{base}/spectrum")).json(&json!({"mesh": id, "k": 150})).send().await
    });
    // Signal only once the job is really running on a worker.
    let t = Instant::now();
    while p.running_jobs().await < 1.0 {
        assert!(t.elapsed() < Duration::from_secs(30), "job never started");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    p.terminate();
    let r = job.await.unwrap().expect("the running request must get its answer");
    assert_eq!(r.status(), 200);
    let body: Value = r.json().await.expect("complete JSON body");
    assert_eq!(body["eigenvalues"].as_array().unwrap().len(), 150);
    assert_eq!(p.wait_exit(Duration::from_secs(60)), Some(0));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn restart_serves_the_basis_from_disk_and_never_a_damaged_file() {
    let dir = tempdir("restart");
    let dir_s = dir.to_str().unwrap().to_owned();
    let mesh = cfm::mesh::synthetic::icosphere(3);

    let mut p = start(&["--cache-dir", &dir_s]);
    let id = p.upload(&mesh).await;
    let cold = p.spectrum(&id, 30).await;
    assert_eq!(cold["cache"], "miss");
    p.terminate();
    assert_eq!(p.wait_exit(Duration::from_secs(30)), Some(0));
    // One basis file, beside the `meshes` directory of the uploaded mesh.
    let files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| !p.ends_with("meshes"))
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    assert!(files[0].extension().unwrap() == "basis");

    // Restart with the start-up warm-up: the basis is loaded into memory by itself (the
    // tier-load counter moves with no request) and the first request is a memory hit.
    {
        let mut p = start(&["--cache-dir", &dir_s]);
        let t = Instant::now();
        while p.metric("cfm_basis_tier_loads_total").await < 1.0 {
            assert!(t.elapsed() < Duration::from_secs(30), "warm-up did not load the basis");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        assert_eq!(p.upload(&mesh).await, id);
        let warm = p.spectrum(&id, 30).await;
        assert_eq!(warm["cache"], "hit");
        assert_eq!(warm["eigenvalues"], cold["eigenvalues"]);
        assert_eq!(p.metric("cfm_basis_computed_total").await, 0.0);
        p.terminate();
        assert_eq!(p.wait_exit(Duration::from_secs(30)), Some(0));
    }

    // Restart without it: the same mesh's basis comes from disk on the first request, bit
    // for bit, for k and a prefix.
    let p = start(&["--cache-dir", &dir_s, "--warm-up", "false"]);
    assert_eq!(p.upload(&mesh).await, id);
    let warm = p.spectrum(&id, 30).await;
    assert_eq!(warm["cache"], "tier");
    assert_eq!(warm["eigenvalues"], cold["eigenvalues"]);
    let prefix = p.spectrum(&id, 10).await;
    assert_eq!(
        prefix["eigenvalues"].as_array().unwrap()[..],
        cold["eigenvalues"].as_array().unwrap()[..10]
    );
    drop(p);

    // A truncated entry (as a kill -9 of a non-atomic writer would leave) and a stray
    // temporary file (as a kill -9 during our write leaves) are never served.
    let bytes = std::fs::read(&files[0]).unwrap();
    std::fs::write(&files[0], &bytes[..bytes.len() - 100]).unwrap();
    std::fs::write(dir.join(".x.basis.1.0.tmp"), &bytes[..50]).unwrap();
    let p = start(&["--cache-dir", &dir_s]);
    assert!(!dir.join(".x.basis.1.0.tmp").exists(), "stale temporary file left behind");
    p.upload(&mesh).await;
    let again = p.spectrum(&id, 30).await;
    assert_eq!(again["cache"], "miss", "a damaged file must be recomputed");
    assert_eq!(again["eigenvalues"], cold["eigenvalues"]);
    // ... and replaced by a valid entry.
    assert_eq!(std::fs::read(&files[0]).unwrap(), bytes);
    drop(p);
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_during_writes_leaves_no_entry_that_is_used() {
    let dir = tempdir("kill9");
    let dir_s = dir.to_str().unwrap().to_owned();
    let (v, f) = cfm::mesh::synthetic::icosphere(4);
    let mesh = (v, f);
    // Kill the server at a spread of moments around the computation and the write.
    for delay_ms in [30u64, 120, 250, 400] {
        let mut p = start(&["--cache-dir", &dir_s, "--workers", "1", "--threads", "1"]);
        let id = p.upload(&mesh).await;
        let id_hex = id.clone();
        let base = p.base.clone();
        let client = p.client.clone();
        let req = tokio::spawn(async move {
            client
                .post(format!("{base}/spectrum"))
                .json(&json!({"mesh": id, "k": 120}))
                .send()
                .await
        });
        tokio::time::sleep(Duration::from_millis(delay_ms)).await;
        let _ = p.child.kill();
        let _ = p.child.wait();
        let _ = req.await;
        // Whatever is on disk now is either absent or a complete, verifiable entry.
        for e in std::fs::read_dir(&dir).unwrap().flatten() {
            let path = e.path();
            if path.extension().is_some_and(|x| x == "basis") {
                let bytes = std::fs::read(&path).unwrap();
                let decoded = cfm::spectral::store::decode(&bytes, &key_of(&id_hex));
                assert!(decoded.is_ok(), "after kill -9 at {delay_ms} ms: {decoded:?}");
            }
        }
    }
    // A fresh server answers correctly from whatever survived.
    let p = start(&["--cache-dir", &dir_s]);
    let id = p.upload(&mesh).await;
    let r = p.spectrum(&id, 120).await;
    let ev = r["eigenvalues"].as_array().unwrap();
    assert_eq!(ev.len(), 120);
    // Same eigenvalues as a direct computation.
    let tri =
        cfm::mesh::TriMesh::try_new(mesh.0.clone(), mesh.1.clone(), &Default::default()).unwrap();
    let lap = cfm::spectral::laplacian::Laplacian::new(&tri, &Default::default()).unwrap();
    let direct = cfm::spectral::eigenbasis(
        &lap,
        &cfm::spectral::EigenOptions { k: 120, ..Default::default() },
        None,
    )
    .unwrap();
    for (a, b) in ev.iter().zip(&direct.eigenvalues) {
        let a = a.as_f64().unwrap();
        assert!((a - b).abs() <= 1e-9 * b.abs().max(1.0), "{a} vs {b}");
    }
    assert!(r["cache"] == "tier" || r["cache"] == "miss" || r["cache"] == "hit");
    assert!(
        std::fs::read_dir(&dir).unwrap().flatten().all(|e| !e
            .path()
            .to_str()
            .unwrap()
            .ends_with(".tmp"))
    );
    drop(p);
    let _ = std::fs::remove_dir_all(&dir);
}
