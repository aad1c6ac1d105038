//! The shared backend of several replicas (`cfm serve --nats URL`): NATS JetStream.
//!
//! One bucket or stream per kind of data, all named after `--nats-prefix` (`cfm` below):
//!
//! | name | JetStream kind | holds | key |
//! |---|---|---|---|
//! | `cfm-meshes` | object store | uploaded meshes (the checksummed format of the cache directory) | mesh id |
//! | `cfm-bases` | object store | eigenbases, the second cache tier ([`BasisTier`]) | the basis file name of `spectral::store` |
//! | `cfm-results` | object store | job results, written once | job id |
//! | `cfm-jobs` | key-value | job records (`jobs`) | job id |
//! | `cfm-owners` | key-value | the API-key owners of each mesh (a JSON list of labels) | mesh id |
//! | `cfm-work` | work-queue stream, subject `cfm.jobs` | one message per queued job | durable pull consumer `workers` |
//!
//! Every bucket and the stream are created at start if missing (creating one that exists with
//! the same settings is a no-op, so replicas starting together agree), with the byte caps, the
//! age limit and the replica count of [`NatsConfig`]. The connection is made in the
//! background and re-made whenever it drops: until the buckets are open, and while the server
//! is unreachable, [`Backend::unavailable`] says why (and `/readyz` answers 503 with it);
//! calls fail fast instead of waiting for a timeout, the in-memory caches keep answering.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Duration;

use async_nats::jetstream::{self, consumer, kv, object_store, stream};
use tokio::io::AsyncReadExt;

use super::cache::BasisTier;
use super::store::StoredMesh;
use crate::mesh::MeshId;
use crate::spectral::SpectralBasis;
use crate::spectral::laplacian::BasisKey;

/// Settings of the NATS backend (the `--nats*` and `--job-*` flags of `cfm serve`).
#[derive(Debug, Clone)]
pub struct NatsConfig {
    /// Server URL(s), comma-separated (`nats://host:4222`).
    pub url: String,
    /// Prefix of the buckets, the stream and its subject.
    pub prefix: String,
    /// Name of this replica in job records and in the server's connection list.
    pub replica: String,
    /// JetStream replicas of every bucket and of the stream (1, 3 or 5 in a cluster).
    pub replicas: usize,
    /// Age after which stored bases, results, job records and queued jobs expire (zero: never).
    /// Meshes do not expire.
    pub max_age: Duration,
    /// Byte caps of the mesh, basis and result buckets.
    pub mesh_bytes: i64,
    /// See `mesh_bytes`.
    pub basis_bytes: i64,
    /// See `mesh_bytes`.
    pub result_bytes: i64,
    /// Jobs this replica runs at once.
    pub job_workers: usize,
    /// Seconds a delivered job may go without an acknowledgement before the stream hands it to
    /// another worker; a running job extends it every third of it.
    pub ack_wait: Duration,
    /// Deliveries of one job at most (then it is recorded as failed).
    pub max_deliver: i64,
    /// Longest run of one job (then it is cancelled and recorded as failed).
    pub job_deadline: Duration,
    /// Results up to this many bytes are returned inside `GET /jobs/{id}`.
    pub inline_bytes: usize,
}

impl NatsConfig {
    /// Defaults for `url` (prefix `cfm`, one replica, 30 days, 4/16/4 GiB, 30 s acks).
    pub fn new(url: impl Into<String>) -> Self {
        Self {
            url: url.into(),
            prefix: "cfm".into(),
            replica: format!("cfm-{}", std::process::id()),
            replicas: 1,
            max_age: Duration::from_secs(30 * 86_400),
            mesh_bytes: 4 << 30,
            basis_bytes: 16 << 30,
            result_bytes: 4 << 30,
            job_workers: 1,
            ack_wait: Duration::from_secs(30),
            max_deliver: 5,
            job_deadline: Duration::from_secs(3600),
            inline_bytes: 1 << 20,
        }
    }
    fn name(&self, what: &str) -> String {
        format!("{}-{what}", self.prefix)
    }
    /// The subject of queued jobs.
    pub fn subject(&self) -> String {
        format!("{}.jobs", self.prefix)
    }
}

/// A failed call to the backend, in words a client may read (no addresses, no internals).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BackendError(pub String);

impl std::fmt::Display for BackendError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// The open buckets and the stream.
#[derive(Clone)]
pub(crate) struct Handles {
    pub meshes: object_store::ObjectStore,
    pub bases: object_store::ObjectStore,
    pub results: object_store::ObjectStore,
    pub jobs: kv::Store,
    pub owners: kv::Store,
    pub work: stream::Stream,
    pub consumer: consumer::PullConsumer,
}

/// The connection and the buckets (module docs). Share it behind an `Arc`.
pub struct Backend {
    /// The settings.
    pub config: NatsConfig,
    client: async_nats::Client,
    js: jetstream::Context,
    handles: OnceLock<Handles>,
    setup_error: Mutex<Option<String>>,
    errors: Mutex<BTreeMap<&'static str, u64>>,
    /// Reconnections so far.
    pub reconnects: AtomicU64,
    runtime: tokio::runtime::Handle,
}

impl std::fmt::Debug for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Backend")
            .field("prefix", &self.config.prefix)
            .field("ready", &self.handles.get().is_some())
            .finish()
    }
}

impl Backend {
    /// Starts connecting to `config.url` in the background and returns at once; the buckets
    /// are opened (created when missing) as soon as the server answers, retrying every second.
    /// Must be called inside a Tokio runtime. Fails only on an unusable URL.
    pub async fn start(config: NatsConfig) -> Result<Arc<Self>, String> {
        let events = Arc::new(OnceLock::<std::sync::Weak<Backend>>::new());
        let ev = events.clone();
        let client = async_nats::ConnectOptions::new()
            .name(&config.replica)
            .retry_on_initial_connect()
            .max_reconnects(None)
            .connection_timeout(Duration::from_secs(3))
            .request_timeout(Some(Duration::from_secs(10)))
            .reconnect_delay_callback(|attempt| {
                Duration::from_millis((250 * attempt as u64).min(2000))
            })
            .event_callback(move |event| {
                let ev = ev.clone();
                async move {
                    match event {
                        async_nats::Event::Connected => {
                            tracing::info!(target: "cfm::nats", "connected to NATS");
                            if let Some(b) = ev.get().and_then(|w| w.upgrade()) {
                                b.reconnects.fetch_add(1, Ordering::Relaxed);
                            }
                        }
                        async_nats::Event::Disconnected => {
                            tracing::warn!(target: "cfm::nats", "disconnected from NATS")
                        }
                        other => tracing::info!(target: "cfm::nats", event = %other, "NATS event"),
                    }
                }
            })
            .connect(config.url.as_str())
            .await
            .map_err(|e| format!("--nats {}: {e}", config.url))?;
        let js = jetstream::new(client.clone());
        let backend = Arc::new(Self {
            config,
            client,
            js,
            handles: OnceLock::new(),
            setup_error: Mutex::new(Some("connecting to NATS".into())),
            errors: Mutex::default(),
            reconnects: AtomicU64::new(0),
            runtime: tokio::runtime::Handle::current(),
        });
        let _ = events.set(Arc::downgrade(&backend));
        let b = backend.clone();
        tokio::spawn(async move {
            loop {
                match b.open().await {
                    Ok(h) => {
                        let _ = b.handles.set(h);
                        *b.setup_error.lock().unwrap_or_else(|e| e.into_inner()) = None;
                        tracing::info!(target: "cfm::nats", prefix = %b.config.prefix, "NATS buckets and stream ready");
                        break;
                    }
                    Err(e) => {
                        tracing::warn!(target: "cfm::nats", error = %e, "cannot open the NATS buckets yet");
                        *b.setup_error.lock().unwrap_or_else(|e| e.into_inner()) = Some(e);
                        tokio::time::sleep(Duration::from_secs(1)).await;
                    }
                }
            }
        });
        Ok(backend)
    }

    /// Creates (or opens) the buckets and the stream.
    async fn open(&self) -> Result<Handles, String> {
        let c = &self.config;
        if self.client.connection_state() != async_nats::connection::State::Connected {
            return Err("NATS is not reachable".into());
        }
        let objects = |name: String, bytes: i64, age: Duration| object_store::Config {
            bucket: name,
            max_bytes: bytes,
            max_age: age,
            num_replicas: c.replicas,
            storage: stream::StorageType::File,
            ..Default::default()
        };
        let meshes =
            self.object_store(objects(c.name("meshes"), c.mesh_bytes, Duration::ZERO)).await?;
        let bases = self.object_store(objects(c.name("bases"), c.basis_bytes, c.max_age)).await?;
        let results =
            self.object_store(objects(c.name("results"), c.result_bytes, c.max_age)).await?;
        let jobs = self.key_value(c.name("jobs"), c.max_age, c).await?;
        let owners = self.key_value(c.name("owners"), Duration::ZERO, c).await?;
        let work = self
            .js
            .get_or_create_stream(stream::Config {
                name: c.name("work"),
                subjects: vec![c.subject()],
                retention: stream::RetentionPolicy::WorkQueue,
                max_age: c.max_age,
                max_bytes: 1 << 30,
                num_replicas: c.replicas,
                storage: stream::StorageType::File,
                duplicate_window: Duration::from_secs(120),
                ..Default::default()
            })
            .await
            .map_err(|e| format!("stream {}: {e}", c.name("work")))?;
        let consumer = work
            .get_or_create_consumer(
                "workers",
                consumer::pull::Config {
                    durable_name: Some("workers".into()),
                    ack_policy: consumer::AckPolicy::Explicit,
                    ack_wait: c.ack_wait,
                    max_deliver: c.max_deliver,
                    max_ack_pending: -1,
                    ..Default::default()
                },
            )
            .await
            .map_err(|e| format!("consumer workers of {}: {e}", c.name("work")))?;
        Ok(Handles { meshes, bases, results, jobs, owners, work, consumer })
    }

    /// Opens the key-value bucket `name`, creating its stream when missing. The stream is made
    /// here with the settings the client library gives a key-value bucket (history 1): the
    /// library's own creation first asks for the account's details, whose answer from a NATS
    /// 2.9 server it cannot read.
    async fn key_value(
        &self,
        name: String,
        max_age: Duration,
        c: &NatsConfig,
    ) -> Result<kv::Store, String> {
        if let Ok(s) = self.js.get_key_value(&name).await {
            return Ok(s);
        }
        let created = self
            .js
            .get_or_create_stream(stream::Config {
                name: format!("KV_{name}"),
                subjects: vec![format!("$KV.{name}.>")],
                max_messages_per_subject: 1,
                max_bytes: 1 << 30,
                max_age,
                storage: stream::StorageType::File,
                allow_rollup: true,
                deny_delete: true,
                allow_direct: true,
                num_replicas: c.replicas,
                discard: stream::DiscardPolicy::New,
                ..Default::default()
            })
            .await;
        if let Err(e) = created {
            return Err(format!("key-value bucket {name}: {e}"));
        }
        self.js.get_key_value(&name).await.map_err(|e| format!("key-value bucket {name}: {e}"))
    }

    async fn object_store(
        &self,
        cfg: object_store::Config,
    ) -> Result<object_store::ObjectStore, String> {
        if let Ok(s) = self.js.get_object_store(&cfg.bucket).await {
            return Ok(s);
        }
        let name = cfg.bucket.clone();
        match self.js.create_object_store(cfg).await {
            Ok(s) => Ok(s),
            // Created by another replica meanwhile.
            Err(e) => {
                self.js.get_object_store(&name).await.map_err(|_| format!("bucket {name}: {e}"))
            }
        }
    }

    /// Why the backend cannot serve now (not connected, or the buckets not yet open); `None`
    /// when it can.
    pub fn unavailable(&self) -> Option<String> {
        if self.client.connection_state() != async_nats::connection::State::Connected {
            return Some("the shared store (NATS) is not reachable".into());
        }
        if self.handles.get().is_none() {
            let e = self.setup_error.lock().unwrap_or_else(|e| e.into_inner());
            return Some(format!(
                "the shared store (NATS) is not ready: {}",
                e.as_deref().unwrap_or("opening buckets")
            ));
        }
        None
    }

    /// The buckets, when the backend can serve.
    pub(crate) fn handles(&self) -> Result<&Handles, BackendError> {
        match self.unavailable() {
            Some(why) => Err(BackendError(why)),
            None => self.handles.get().ok_or_else(|| BackendError("not ready".into())),
        }
    }

    /// The JetStream context (publishing jobs).
    pub(crate) fn jetstream(&self) -> &jetstream::Context {
        &self.js
    }

    /// Counts a failed call of kind `op` (for `/metrics`) and logs it; returns the error to
    /// show a client.
    pub(crate) fn failed(&self, op: &'static str, e: impl std::fmt::Display) -> BackendError {
        *self.errors.lock().unwrap_or_else(|e| e.into_inner()).entry(op).or_default() += 1;
        tracing::warn!(target: "cfm::nats", op, error = %e, "NATS call failed");
        BackendError(format!("the shared store (NATS) failed to {op}"))
    }

    /// Failed calls so far, by operation.
    pub fn error_counts(&self) -> BTreeMap<&'static str, u64> {
        self.errors.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// Reads the whole object `name` of `bucket`: `Ok(None)` when there is none.
    pub(crate) async fn read_object(
        &self,
        bucket: &object_store::ObjectStore,
        name: &str,
        op: &'static str,
    ) -> Result<Option<Vec<u8>>, BackendError> {
        let mut obj = match bucket.get(name).await {
            Ok(o) => o,
            Err(e) if e.kind() == object_store::GetErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(self.failed(op, e)),
        };
        let mut out = Vec::with_capacity(obj.info().size);
        obj.read_to_end(&mut out).await.map_err(|e| self.failed(op, e))?;
        Ok(Some(out))
    }

    /// Whether the object `name` exists in `bucket`.
    pub(crate) async fn has_object(
        &self,
        bucket: &object_store::ObjectStore,
        name: &str,
        op: &'static str,
    ) -> Result<bool, BackendError> {
        match bucket.info(name).await {
            Ok(i) => Ok(!i.deleted),
            Err(e) if e.kind() == object_store::InfoErrorKind::NotFound => Ok(false),
            Err(e) => Err(self.failed(op, e)),
        }
    }

    /// Writes `bytes` as the object `name` unless it exists already (content-addressed
    /// names: the first write wins, a later one would write the same content).
    pub(crate) async fn write_once(
        &self,
        bucket: &object_store::ObjectStore,
        name: &str,
        bytes: &[u8],
        op: &'static str,
    ) -> Result<(), BackendError> {
        if self.has_object(bucket, name, op).await? {
            return Ok(());
        }
        let mut src = bytes;
        bucket.put(name, &mut src).await.map_err(|e| self.failed(op, e))?;
        Ok(())
    }

    /// Stores the mesh `m` under its id (no-op when stored).
    pub(crate) async fn put_mesh(&self, m: &StoredMesh) -> Result<(), BackendError> {
        let h = self.handles()?;
        let bytes = super::store::encode_mesh(m);
        self.write_once(&h.meshes, &m.id.to_hex(), &bytes, "store a mesh").await
    }

    /// The mesh `id`, verified against its id, if stored. A damaged object is deleted and
    /// reported as absent.
    pub(crate) async fn get_mesh(&self, id: &MeshId) -> Result<Option<StoredMesh>, BackendError> {
        let h = self.handles()?;
        let name = id.to_hex();
        let Some(bytes) = self.read_object(&h.meshes, &name, "read a mesh").await? else {
            return Ok(None);
        };
        let id = *id;
        let decoded = tokio::task::spawn_blocking(move || super::store::decode_mesh(&bytes, &id))
            .await
            .map_err(|e| self.failed("read a mesh", e))?;
        match decoded {
            Ok(m) => Ok(Some(m)),
            Err(reason) => {
                tracing::warn!(target: "cfm::nats", mesh = %name, %reason, "damaged mesh object deleted");
                let _ = h.meshes.delete(&name).await;
                Ok(None)
            }
        }
    }

    /// Whether the mesh `id` is in the shared store.
    pub(crate) async fn has_mesh(&self, id: &MeshId) -> Result<bool, BackendError> {
        let h = self.handles()?;
        self.has_object(&h.meshes, &id.to_hex(), "read a mesh").await
    }

    /// Deletes the mesh `id` (absent: no-op).
    pub(crate) async fn delete_mesh(&self, id: &MeshId) -> Result<(), BackendError> {
        let h = self.handles()?;
        match h.meshes.delete(id.to_hex()).await {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == object_store::DeleteErrorKind::NotFound => Ok(()),
            Err(e) => Err(self.failed("delete a mesh", e)),
        }
    }

    /// Adds `owner` to the owners of the mesh `id` (compare-and-set, retried).
    pub(crate) async fn claim(&self, id: &MeshId, owner: &str) -> Result<(), BackendError> {
        self.change_owners(id, |o| o.insert(owner.to_owned())).await.map(|_| ())
    }

    /// Removes `owner` from the owners of the mesh `id`: whether it was one, and how many
    /// owners are left.
    pub(crate) async fn unclaim(
        &self,
        id: &MeshId,
        owner: &str,
    ) -> Result<(bool, usize), BackendError> {
        let mut was = false;
        let left = self
            .change_owners(id, |o| {
                was = o.remove(owner);
                was
            })
            .await?;
        Ok((was, left))
    }

    /// Forgets every owner of the mesh `id`.
    pub(crate) async fn drop_owners(&self, id: &MeshId) -> Result<(), BackendError> {
        let h = self.handles()?;
        h.owners.purge(id.to_hex()).await.map_err(|e| self.failed("delete mesh owners", e))
    }

    /// Applies `f` to the owner set of `id` (written when `f` returns true); the set's size after.
    async fn change_owners(
        &self,
        id: &MeshId,
        mut f: impl FnMut(&mut std::collections::BTreeSet<String>) -> bool,
    ) -> Result<usize, BackendError> {
        let h = self.handles()?;
        let key = id.to_hex();
        for _ in 0..20 {
            let entry =
                h.owners.entry(&key).await.map_err(|e| self.failed("read mesh owners", e))?;
            let (mut set, rev) = match &entry {
                Some(e) if e.operation == kv::Operation::Put => {
                    (serde_json::from_slice(&e.value).unwrap_or_default(), Some(e.revision))
                }
                Some(e) => (Default::default(), Some(e.revision)),
                None => (Default::default(), None),
            };
            if !f(&mut set) {
                return Ok(set.len());
            }
            let bytes: axum::body::Bytes = serde_json::to_vec(&set).unwrap_or_default().into();
            let done =
                match rev {
                    Some(r) => h.owners.update(&key, bytes, r).await.map(|_| ()).map_err(|e| {
                        (e.kind() == kv::UpdateErrorKind::WrongLastRevision, e.to_string())
                    }),
                    None => h.owners.create(&key, bytes).await.map(|_| ()).map_err(|e| {
                        (e.kind() == kv::CreateErrorKind::AlreadyExists, e.to_string())
                    }),
                };
            match done {
                Ok(()) => return Ok(set.len()),
                Err((true, _)) => continue,
                Err((false, e)) => return Err(self.failed("write mesh owners", e)),
            }
        }
        Err(BackendError("the owners of the mesh kept changing; try again".into()))
    }

    /// Publishes a subject on core NATS (no JetStream: best effort).
    pub(crate) async fn announce(&self, subject: String, payload: Vec<u8>) {
        if let Err(e) = self.client.publish(subject, payload.into()).await {
            self.failed("announce", e);
        }
    }

    /// Subscribes to a core NATS subject.
    pub(crate) async fn subscribe(
        &self,
        subject: String,
    ) -> Result<async_nats::Subscriber, BackendError> {
        self.client.subscribe(subject).await.map_err(|e| self.failed("subscribe", e))
    }
}

impl BasisTier for Backend {
    fn load(&self, key: &BasisKey, k: usize) -> Option<SpectralBasis> {
        let h = self.handles().ok()?;
        let name = crate::spectral::store::entry_name(key);
        let bytes = self
            .runtime
            .block_on(self.read_object(&h.bases, &name, "read a basis"))
            .ok()
            .flatten()?;
        match crate::spectral::store::decode(&bytes, key) {
            Ok(b) if k == 0 || b.k() >= k => Some(b),
            Ok(_) => None,
            Err(reason) => {
                tracing::warn!(target: "cfm::nats", basis = %name, %reason, "damaged basis object deleted");
                let _ = self.runtime.block_on(h.bases.delete(&name));
                None
            }
        }
    }

    fn save(&self, basis: &SpectralBasis) {
        let Ok(h) = self.handles() else { return };
        let name = crate::spectral::store::entry_name(&basis.key);
        let bytes = crate::spectral::store::encode(basis);
        let bigger = self.runtime.block_on(async {
            match h.bases.info(&name).await {
                // Replace a smaller basis of the same key; keep a larger one.
                Ok(i) if !i.deleted => i.size < bytes.len(),
                _ => true,
            }
        });
        if bigger {
            let mut src = bytes.as_slice();
            if let Err(e) = self.runtime.block_on(h.bases.put(name.as_str(), &mut src)) {
                self.failed("store a basis", e);
            }
        }
    }
}
