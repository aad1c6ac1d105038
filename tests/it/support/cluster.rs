//! A NATS server with JetStream and `cfm serve --nats` replicas as child processes, for the
//! tests of several replicas (tests/it/nats.rs).
//!
//! Each test starts its own `nats-server` on a free port with its own store directory, so
//! tests run in parallel without sharing buckets, and a test may stop and restart its server.
//! Without the `nats-server` program the tests skip with a printed reason, or fail under
//! `CFM_REQUIRE_NATS=1` (which .ci/run sets).
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use reqwest::StatusCode;
use serde_json::Value;

/// A free TCP port on 127.0.0.1 (bound and released; a race with another process is unlikely).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

fn nats_program() -> Option<PathBuf> {
    std::env::var_os("PATH")
        .into_iter()
        .flat_map(|p| std::env::split_paths(&p).collect::<Vec<_>>())
        .chain([PathBuf::from("/usr/sbin"), PathBuf::from("/usr/local/bin")])
        .map(|d| d.join("nats-server"))
        .find(|p| p.is_file())
}

/// A private NATS server (killed when dropped).
pub struct Nats {
    pub port: u16,
    dir: PathBuf,
    program: PathBuf,
    child: Option<Child>,
}

impl Nats {
    /// Starts a server with JetStream, or returns `None` after printing why the test `test`
    /// is skipped (no `nats-server`); panics instead under `CFM_REQUIRE_NATS=1`.
    pub fn start(test: &str) -> Option<Nats> {
        let Some(program) = nats_program() else {
            if std::env::var("CFM_REQUIRE_NATS").is_ok_and(|v| v == "1") {
                panic!("{test}: nats-server not found, and CFM_REQUIRE_NATS=1 requires it");
            }
            println!("SKIPPED {test}: nats-server not found (install Debian's nats-server)");
            return None;
        };
        let dir = std::env::temp_dir().join(format!(
            "cfm-it-nats-{test}-{}-{}",
            std::process::id(),
            free_port()
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut n = Nats { port: free_port(), dir, program, child: None };
        n.spawn();
        Some(n)
    }

    fn spawn(&mut self) {
        let log = std::fs::File::create(self.dir.join("nats.log")).unwrap();
        let child = Command::new(&self.program)
            .args(["-a", "127.0.0.1", "-p", &self.port.to_string(), "-js", "-sd"])
            .arg(self.dir.join("store"))
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .unwrap();
        self.child = Some(child);
        let until = Instant::now() + Duration::from_secs(10);
        while std::net::TcpStream::connect(("127.0.0.1", self.port)).is_err() {
            assert!(Instant::now() < until, "nats-server did not start on port {}", self.port);
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// A server that is not running yet: its port and directory are chosen, [`Nats::restart`]
    /// starts it (for a replica started before its NATS server).
    pub fn later(test: &str) -> Option<Nats> {
        let mut n = Self::start(test)?;
        n.kill();
        Some(n)
    }

    /// The URL to give `--nats`.
    pub fn url(&self) -> String {
        format!("nats://127.0.0.1:{}", self.port)
    }

    /// Kills the server (SIGKILL) and waits for it.
    pub fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// Starts the server again on the same port and store directory.
    pub fn restart(&mut self) {
        self.kill();
        self.spawn();
    }
}

impl Drop for Nats {
    fn drop(&mut self) {
        self.kill();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// A `cfm serve --nats` process (killed when dropped).
pub struct Replica {
    pub name: String,
    pub base: String,
    pub client: reqwest::Client,
    child: Option<Child>,
    log: PathBuf,
}

/// Small bucket caps, so that many test servers fit the machine's JetStream storage.
const CAPS: [&str; 6] = [
    "--nats-mesh-bytes",
    "268435456",
    "--nats-basis-bytes",
    "536870912",
    "--nats-result-bytes",
    "268435456",
];

impl Replica {
    /// Starts `cfm serve` on a free port against `nats` with `extra` flags and waits until it
    /// answers `/healthz` (not `/readyz`: the backend may be away on purpose).
    pub fn start(nats: &Nats, name: &str, extra: &[&str]) -> Replica {
        let port = free_port();
        let log =
            std::env::temp_dir().join(format!("cfm-it-{name}-{}-{port}.log", std::process::id()));
        let child = Command::new(env!("CARGO_BIN_EXE_cfm"))
            .args(["serve", "--addr", &format!("127.0.0.1:{port}"), "--nats", &nats.url()])
            .args(["--replica-name", name, "--workers", "1", "--log-format", "json"])
            .args(CAPS)
            .args(extra)
            .env("CFM_LOG", "info")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .unwrap();
        let r = Replica {
            name: name.into(),
            base: format!("http://127.0.0.1:{port}"),
            client: reqwest::Client::builder().timeout(Duration::from_secs(120)).build().unwrap(),
            child: Some(child),
            log,
        };
        let until = Instant::now() + Duration::from_secs(20);
        while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
            assert!(Instant::now() < until, "replica {name} did not start: {}", r.log_text());
            std::thread::sleep(Duration::from_millis(20));
        }
        r
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// The process's log so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Waits until `/readyz` answers 200.
    pub async fn ready(&self) {
        let until = Instant::now() + Duration::from_secs(30);
        loop {
            if let Ok(r) = self.client.get(self.url("/readyz")).send().await
                && r.status() == StatusCode::OK
            {
                return;
            }
            assert!(Instant::now() < until, "{} never became ready", self.name);
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    pub async fn get(&self, path: &str) -> reqwest::Response {
        self.client.get(self.url(path)).send().await.unwrap()
    }

    pub async fn post(&self, path: &str, body: &Value) -> reqwest::Response {
        self.client.post(self.url(path)).json(body).send().await.unwrap()
    }

    /// Uploads an OFF text; the mesh id.
    pub async fn upload(&self, off: &str) -> String {
        let r = self
            .client
            .post(self.url("/meshes?format=off"))
            .body(off.to_owned())
            .send()
            .await
            .unwrap();
        assert_eq!(
            r.status(),
            StatusCode::CREATED,
            "upload to {}: {}",
            self.name,
            r.text().await.unwrap()
        );
        r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_owned()
    }

    /// Submits a job; its id.
    pub async fn submit(&self, job: &Value) -> String {
        let r = self.post("/jobs", job).await;
        let status = r.status();
        let body: Value = r.json().await.unwrap();
        assert_eq!(status, StatusCode::ACCEPTED, "submit to {}: {body}", self.name);
        body["id"].as_str().unwrap().to_owned()
    }

    /// The job's record.
    pub async fn job(&self, id: &str) -> Value {
        let r = self.get(&format!("/jobs/{id}")).await;
        assert_eq!(r.status(), StatusCode::OK);
        r.json().await.unwrap()
    }

    /// Polls until the job has ended (done, failed or cancelled), at most `secs` seconds.
    pub async fn wait_job(&self, id: &str, secs: u64) -> Value {
        let until = Instant::now() + Duration::from_secs(secs);
        loop {
            if let Ok(r) = self.client.get(self.url(&format!("/jobs/{id}"))).send().await
                && r.status() == StatusCode::OK
            {
                let v: Value = r.json().await.unwrap();
                if matches!(v["state"].as_str(), Some("done" | "failed" | "cancelled")) {
                    return v;
                }
            }
            assert!(Instant::now() < until, "job {id} did not end within {secs} s");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    /// A result by id.
    pub async fn result(&self, id: &str) -> Value {
        let r = self.get(&format!("/results/{id}")).await;
        assert_eq!(r.status(), StatusCode::OK, "result {id}");
        r.json().await.unwrap()
    }

    /// Sends `signal` (`-KILL`, `-TERM`) to the process.
    pub fn signal(&self, signal: &str) {
        let pid = self.child.as_ref().expect("running").id().to_string();
        let ok = Command::new("kill").args([signal, &pid]).status().unwrap().success();
        assert!(ok, "kill {signal} {pid}");
    }

    /// Waits for the process to exit, at most `secs` seconds; its exit status.
    pub fn wait_exit(&mut self, secs: u64) -> std::process::ExitStatus {
        let until = Instant::now() + Duration::from_secs(secs);
        let c = self.child.as_mut().expect("running");
        loop {
            if let Some(s) = c.try_wait().unwrap() {
                self.child = None;
                return s;
            }
            assert!(Instant::now() < until, "{} did not exit within {secs} s", self.name);
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Replica {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
        let _ = std::fs::remove_file(&self.log);
    }
}
