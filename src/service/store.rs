//! The mesh store: validated meshes under their content hash, weighted by bytes under a cap,
//! with the set of owners that uploaded each.
//!
//! Without a cache directory an evicted mesh is simply gone (a later request for its id is a
//! 404, and its owners' claims go with it). With one ([`MeshStore::persistent`]) every stored
//! mesh is also written to `DIR/meshes/` ([`files`]), its owners beside it: a mesh evicted from
//! memory, or known before a restart, is read back on its next use. Mesh files count against
//! the directory's byte cap like the eigenbases but are never evicted (bases go first); only a
//! removal deletes them, and an upload that the cap cannot hold is refused (507). A damaged
//! mesh file is deleted and the mesh treated as absent.

mod files;

pub(crate) use files::{decode_mesh, encode_mesh};

use std::collections::hash_map::Entry;
use std::collections::{BTreeSet, HashMap};
use std::sync::{Arc, Mutex, MutexGuard, Weak};

use serde::Serialize;
use utoipa::ToSchema;

use super::problem::Problem;
use crate::mesh::{Format, MeshId, TriMesh};
use crate::spectral::store::{BasisStore, DiskUsage, StoreError};

/// What `POST /meshes` and `GET /meshes/{id}` report about a stored mesh.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct MeshInfo {
    /// Content hash (64 hex digits): the mesh's id.
    pub id: String,
    /// Vertex count.
    pub n_vertices: usize,
    /// Triangle count (after fan triangulation of polygons).
    pub n_faces: usize,
    /// Total surface area, in the mesh's units squared.
    pub area: f64,
    /// Connected components.
    pub components: usize,
    /// Boundary edges (edges with one incident face).
    pub boundary_edges: usize,
    /// Edges with more than two incident faces.
    pub nonmanifold_edges: usize,
    /// Format the mesh was read from (`off`, `ply` or `obj`).
    pub format: String,
}

/// A stored mesh and its summary.
#[derive(Debug)]
pub struct StoredMesh {
    /// The validated mesh.
    pub mesh: Arc<TriMesh>,
    /// Its id.
    pub id: MeshId,
    /// Its summary.
    pub info: MeshInfo,
}

impl StoredMesh {
    /// Summarises `mesh` (computes its hash and topology; O(|F| log |F|)).
    pub fn new(mesh: TriMesh, format: Format) -> Self {
        let id = mesh.content_hash();
        let topo = mesh.topology();
        let info = MeshInfo {
            id: id.to_hex(),
            n_vertices: mesh.n_vertices(),
            n_faces: mesh.n_faces(),
            area: mesh.total_area(),
            components: topo.n_components,
            boundary_edges: topo.n_boundary_edges,
            nonmanifold_edges: topo.n_nonmanifold_edges,
            format: format.name().into(),
        };
        Self { mesh: Arc::new(mesh), id, info }
    }

    /// Bytes charged in the store.
    pub fn weight(&self) -> u32 {
        let b = 24 * self.mesh.n_vertices() + 12 * self.mesh.n_faces() + 256;
        b.min(u32::MAX as usize) as u32
    }
}

/// Who asks [`MeshStore::remove`] to remove a mesh.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Remover<'a> {
    /// Anyone (a server without API keys): the mesh is removed for everyone.
    Anyone,
    /// The owner with this label: its claim is removed, and the mesh with the last claim.
    Owner(&'a str),
    /// An administrator: the mesh is removed for every owner.
    Admin,
}

/// The outcome of [`MeshStore::remove`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Removal {
    /// The mesh (or the owner's claim on it) was removed.
    Removed,
    /// No such mesh.
    NotFound,
    /// The mesh exists but the label is not one of its owners; nothing changed.
    NotOwner,
}

/// What the store knows of one mesh besides its value.
#[derive(Debug, Default)]
struct Record {
    /// Owner labels.
    owners: BTreeSet<String>,
    /// Bytes of its files on disk (mesh and owners files).
    mesh_bytes: u64,
    owner_bytes: u64,
    /// Without a cache directory: the value the record belongs to (an evicted value drops its
    /// record, a later upload of the same content starts a new one).
    value: Weak<StoredMesh>,
}

#[derive(Debug, Default)]
struct Index {
    records: HashMap<MeshId, Record>,
    /// Meshes claimed per owner label.
    by_owner: HashMap<String, usize>,
    /// Bytes of the mesh and owners files.
    disk_bytes: u64,
}

impl Index {
    fn claim(&mut self, id: MeshId, owner: Option<&str>) -> bool {
        let rec = self.records.entry(id).or_default();
        match owner {
            Some(o) if rec.owners.insert(o.to_owned()) => {
                *self.by_owner.entry(o.to_owned()).or_default() += 1;
                true
            }
            _ => false,
        }
    }
    fn unclaim(&mut self, owner: &str) {
        if let Some(n) = self.by_owner.get_mut(owner) {
            *n -= 1;
            if *n == 0 {
                self.by_owner.remove(owner);
            }
        }
    }
    /// Drops the record of `id` with its claims; returns it.
    fn drop_record(&mut self, id: &MeshId) -> Option<Record> {
        let rec = self.records.remove(id)?;
        for o in &rec.owners {
            self.unclaim(o);
        }
        self.disk_bytes -= rec.mesh_bytes + rec.owner_bytes;
        Some(rec)
    }
}

struct Inner {
    cache: moka::sync::Cache<MeshId, Arc<StoredMesh>>,
    index: Arc<Mutex<Index>>,
    files: Option<files::MeshFiles>,
}

/// The store. Cheap to clone (the clones share the entries).
///
/// Locking: the index lock is never held while the in-memory cache runs its maintenance
/// (insert, invalidate), whose eviction listener takes it.
#[derive(Clone)]
pub struct MeshStore {
    inner: Arc<Inner>,
}

impl std::fmt::Debug for MeshStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MeshStore")
            .field("entries", &self.inner.cache.entry_count())
            .field("persistent", &self.inner.files.is_some())
            .finish()
    }
}

/// Runs blocking file I/O from a handler: off the runtime's worker when possible.
fn blocking<T>(f: impl FnOnce() -> T) -> T {
    use tokio::runtime::{Handle, RuntimeFlavor};
    match Handle::try_current() {
        Ok(h) if h.runtime_flavor() == RuntimeFlavor::MultiThread => tokio::task::block_in_place(f),
        _ => f(),
    }
}

/// A failed write of a mesh file as a problem: 507 when the cap (or the disk) is full, else
/// 500 (logged with its path, which is not shown to the client).
fn persist_problem(e: StoreError) -> Problem {
    match e {
        StoreError::Full { bytes, .. } | StoreError::TooLarge { bytes, .. } => {
            Problem::insufficient_storage(format!(
                "the server's storage for meshes is full: this mesh needs {bytes} bytes on disk; \
                 delete stored meshes to make room"
            ))
        }
        StoreError::Io { ref source, .. }
            if matches!(
                source.kind(),
                std::io::ErrorKind::StorageFull | std::io::ErrorKind::QuotaExceeded
            ) =>
        {
            tracing::warn!(target: "cfm::store", error = %e, "cannot write mesh file");
            Problem::insufficient_storage("the server's disk is full; the mesh was not stored")
        }
        e => {
            tracing::error!(target: "cfm::store", error = %e, "cannot write mesh file");
            Problem::internal()
        }
    }
}

impl MeshStore {
    /// A store of at most `max_bytes` bytes of meshes, in memory only.
    pub(crate) fn new(max_bytes: u64) -> Self {
        let index = Arc::new(Mutex::new(Index::default()));
        let listener_index = index.clone();
        let cache = moka::sync::Cache::builder()
            .max_capacity(max_bytes)
            .weigher(|_k: &MeshId, v: &Arc<StoredMesh>| v.weight())
            .eviction_listener(move |id: Arc<MeshId>, v: Arc<StoredMesh>, cause| {
                if cause.was_evicted() {
                    let mut ix = listener_index.lock().unwrap_or_else(|e| e.into_inner());
                    let same =
                        ix.records.get(&*id).is_some_and(|r| r.value.as_ptr() == Arc::as_ptr(&v));
                    if same {
                        ix.drop_record(&id);
                    }
                }
            })
            .build();
        Self { inner: Arc::new(Inner { cache, index, files: None }) }
    }

    /// A store of at most `max_bytes` bytes of meshes in memory that also keeps every mesh, with
    /// its owners, in the `meshes` subdirectory of `disk`'s directory, under `disk`'s cap
    /// (module docs). Indexes the meshes found there (they are read on first use).
    pub fn persistent(max_bytes: u64, disk: Arc<BasisStore>) -> Result<Self, StoreError> {
        let (files, found) = files::MeshFiles::open(disk)?;
        let mut index = Index::default();
        for f in found {
            for o in &f.owners {
                *index.by_owner.entry(o.clone()).or_default() += 1;
            }
            index.disk_bytes += f.mesh_bytes + f.owner_bytes;
            index.records.insert(
                f.id,
                Record {
                    owners: f.owners,
                    mesh_bytes: f.mesh_bytes,
                    owner_bytes: f.owner_bytes,
                    value: Weak::new(),
                },
            );
        }
        let cache = moka::sync::Cache::builder()
            .max_capacity(max_bytes)
            .weigher(|_k: &MeshId, v: &Arc<StoredMesh>| v.weight())
            .build();
        let index = Arc::new(Mutex::new(index));
        Ok(Self { inner: Arc::new(Inner { cache, index, files: Some(files) }) })
    }

    fn lock(&self) -> MutexGuard<'_, Index> {
        self.inner.index.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Whether meshes are also kept on disk.
    pub fn is_persistent(&self) -> bool {
        self.inner.files.is_some()
    }

    /// Stores `m` (or finds the stored mesh with its content) and adds `owner`, if given, to
    /// its owners; returns the stored mesh. With a cache directory the mesh file is written
    /// before this returns (blocking file I/O); the error is 507 `insufficient-storage` when
    /// the directory's cap cannot hold it next to the other meshes (or the disk is full), 500
    /// when the file cannot be written.
    pub(crate) fn insert(
        &self,
        m: Arc<StoredMesh>,
        owner: Option<&str>,
    ) -> Result<Arc<StoredMesh>, Problem> {
        let id = m.id;
        let Some(files) = &self.inner.files else {
            let cur = self.inner.cache.entry(id).or_insert_with(|| m).into_value();
            {
                let mut ix = self.lock();
                let rec = ix.records.entry(id).or_default();
                let stale = if rec.value.as_ptr() != Arc::as_ptr(&cur) {
                    // A new record, or one left by an evicted value of the same content.
                    rec.value = Arc::downgrade(&cur);
                    std::mem::take(&mut rec.owners)
                } else {
                    BTreeSet::new()
                };
                for o in &stale {
                    ix.unclaim(o);
                }
                ix.claim(id, owner);
            }
            self.inner.cache.run_pending_tasks();
            return Ok(cur);
        };
        let known = self.lock().records.contains_key(&id);
        if !known {
            let (tmp, size) = files.stage_mesh(&m).map_err(persist_problem)?;
            let mut ix = self.lock();
            let fresh = match ix.records.entry(id) {
                Entry::Occupied(_) => false,
                Entry::Vacant(v) => {
                    files.commit(&tmp, &files.mesh_path(&id), size).map_err(persist_problem)?;
                    v.insert(Record { mesh_bytes: size, ..Record::default() });
                    true
                }
            };
            if fresh {
                ix.disk_bytes += size;
            } else {
                drop(ix);
                files.discard(&tmp, size);
            }
        }
        {
            let mut ix = self.lock();
            // Deleted meanwhile: store it again from the start.
            if !ix.records.contains_key(&id) {
                drop(ix);
                return self.insert(m, owner);
            }
            if ix.claim(id, owner) {
                self.save_owners(&mut ix, &id);
            }
        }
        let cur = self.inner.cache.entry(id).or_insert_with(|| m).into_value();
        self.inner.cache.run_pending_tasks();
        Ok(cur)
    }

    /// Rewrites the owners file of `id` from its record (a failure is logged: the claims then
    /// hold until a restart).
    fn save_owners(&self, ix: &mut Index, id: &MeshId) {
        let Some(files) = &self.inner.files else { return };
        let Some(rec) = ix.records.get_mut(id) else { return };
        match files.write_owners(id, &rec.owners, rec.owner_bytes) {
            Ok(n) => {
                let old = std::mem::replace(&mut rec.owner_bytes, n);
                ix.disk_bytes = ix.disk_bytes - old + n;
            }
            Err(e) => {
                tracing::warn!(target: "cfm::store", mesh = %id, error = %e, "cannot write the owners file")
            }
        }
    }

    /// The mesh with id `id`, if stored: from memory, else (with a cache directory) read from
    /// its file, verified and kept in memory again. A damaged file is deleted and the mesh is
    /// then absent, with its owners.
    pub(crate) fn get(&self, id: &MeshId) -> Option<Arc<StoredMesh>> {
        if let Some(m) = self.inner.cache.get(id) {
            return Some(m);
        }
        let files = self.inner.files.as_ref()?;
        if !self.lock().records.contains_key(id) {
            return None;
        }
        match blocking(|| files.load(id)) {
            Ok(m) => {
                let m = self.inner.cache.entry(*id).or_insert_with(|| Arc::new(m)).into_value();
                if !self.lock().records.contains_key(id) {
                    // Removed while it was read.
                    self.inner.cache.invalidate(id);
                    return None;
                }
                self.inner.cache.run_pending_tasks();
                Some(m)
            }
            Err(reason) => {
                tracing::warn!(target: "cfm::store", mesh = %id, %reason, "damaged mesh file deleted");
                let mut ix = self.lock();
                if let Some(rec) = ix.drop_record(id) {
                    files.delete(id, rec.mesh_bytes + rec.owner_bytes);
                }
                None
            }
        }
    }

    /// Removes the mesh `id` as `by` may (see [`Remover`]): for `Anyone` and `Admin` the mesh
    /// goes, from memory and disk; for `Owner(label)` that owner's claim goes, and the mesh with
    /// the last claim ([`Removal::NotOwner`] and nothing changes when `label` holds none).
    pub fn remove(&self, id: &MeshId, by: Remover<'_>) -> Removal {
        let cached = self.inner.cache.contains_key(id);
        let mut ix = self.lock();
        if let Remover::Owner(label) = by {
            let Some(rec) = ix.records.get_mut(id) else {
                return if cached { Removal::NotOwner } else { Removal::NotFound };
            };
            if !rec.owners.remove(label) {
                return Removal::NotOwner;
            }
            let last = rec.owners.is_empty();
            ix.unclaim(label);
            if !last {
                self.save_owners(&mut ix, id);
                return Removal::Removed;
            }
        }
        let rec = ix.drop_record(id);
        if let (Some(files), Some(rec)) = (&self.inner.files, &rec) {
            files.delete(id, rec.mesh_bytes + rec.owner_bytes);
        }
        drop(ix);
        if rec.is_none() && !cached {
            return Removal::NotFound;
        }
        self.inner.cache.invalidate(id);
        self.inner.cache.run_pending_tasks();
        Removal::Removed
    }

    /// Whether the mesh `id` is stored (in memory or, with a cache directory, on disk).
    pub fn contains(&self, id: &MeshId) -> bool {
        self.inner.cache.contains_key(id) || self.lock().records.contains_key(id)
    }

    /// Whether `owner` holds a claim on the mesh `id`.
    pub fn is_owner(&self, id: &MeshId, owner: &str) -> bool {
        self.lock().records.get(id).is_some_and(|r| r.owners.contains(owner))
    }

    /// Meshes `owner` holds a claim on (for a per-owner limit).
    pub fn owned_by(&self, owner: &str) -> usize {
        self.lock().by_owner.get(owner).copied().unwrap_or(0)
    }

    /// Bytes held in memory.
    pub fn bytes(&self) -> u64 {
        self.inner.cache.run_pending_tasks();
        self.inner.cache.weighted_size()
    }
    /// Meshes held in memory.
    pub fn entries(&self) -> u64 {
        self.inner.cache.entry_count()
    }
    /// Meshes kept on disk (0 without a cache directory).
    pub fn persisted(&self) -> usize {
        if self.is_persistent() { self.lock().records.len() } else { 0 }
    }
    /// Bytes of the mesh and owners files on disk.
    pub fn persisted_bytes(&self) -> u64 {
        self.lock().disk_bytes
    }
    /// The use of the cache directory's cap (eigenbases and meshes), with a cache directory.
    pub fn disk_usage(&self) -> Option<DiskUsage> {
        self.inner.files.as_ref().map(|f| f.budget.usage())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::MeshOptions;
    use crate::mesh::synthetic::icosphere;

    fn mesh(i: usize) -> Arc<StoredMesh> {
        let (v, f) = icosphere(1);
        let s = 1.0 + 0.01 * i as f64;
        let v = v.into_iter().map(|p| p.map(|x| x * s)).collect();
        Arc::new(StoredMesh::new(
            TriMesh::try_new(v, f, &MeshOptions::default()).unwrap(),
            Format::Ply,
        ))
    }

    fn tempdir(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("cfm-unit-meshes-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn persistent(dir: &std::path::Path, cap: u64) -> MeshStore {
        let disk = Arc::new(BasisStore::open_with_cap(dir, cap).unwrap());
        MeshStore::persistent(1 << 30, disk).unwrap()
    }

    /// The ownership rules, the same with and without a cache directory.
    fn check_owners(store: &MeshStore) {
        let (a, b) = (mesh(0), mesh(1));
        store.insert(a.clone(), Some("k1")).unwrap();
        store.insert(mesh(0), Some("k2")).unwrap();
        store.insert(b.clone(), Some("k1")).unwrap();
        store.insert(b.clone(), Some("k1")).unwrap();
        assert_eq!((store.owned_by("k1"), store.owned_by("k2"), store.owned_by("k3")), (2, 1, 0));
        assert_eq!(store.remove(&a.id, Remover::Owner("k3")), Removal::NotOwner);
        assert_eq!(store.remove(&a.id, Remover::Owner("k1")), Removal::Removed);
        assert!(store.get(&a.id).is_some(), "k2 still holds it");
        assert_eq!(store.remove(&a.id, Remover::Owner("k1")), Removal::NotOwner);
        assert_eq!(store.remove(&a.id, Remover::Owner("k2")), Removal::Removed);
        assert!(store.get(&a.id).is_none(), "the last claim removes the mesh");
        assert_eq!(store.remove(&a.id, Remover::Owner("k2")), Removal::NotFound);
        assert_eq!((store.owned_by("k1"), store.owned_by("k2")), (1, 0));
        // An administrator removes it for every owner; open mode for anyone.
        store.insert(a.clone(), Some("k2")).unwrap();
        assert_eq!(store.remove(&b.id, Remover::Admin), Removal::Removed);
        assert_eq!(store.owned_by("k1"), 0);
        assert_eq!(store.remove(&a.id, Remover::Anyone), Removal::Removed);
        assert_eq!(store.remove(&a.id, Remover::Anyone), Removal::NotFound);
        assert_eq!(store.owned_by("k2"), 0);
        // A mesh stored without an owner has none to remove it but anyone and admins.
        store.insert(a.clone(), None).unwrap();
        assert_eq!(store.remove(&a.id, Remover::Owner("k1")), Removal::NotOwner);
        assert_eq!(store.remove(&a.id, Remover::Admin), Removal::Removed);
    }

    #[test]
    fn owners_claim_and_release_in_memory() {
        check_owners(&MeshStore::new(1 << 30));
    }

    #[test]
    fn owners_claim_and_release_on_disk() {
        let dir = tempdir("owners");
        let store = persistent(&dir, 1 << 30);
        check_owners(&store);
        assert_eq!(store.persisted(), 0);
        assert_eq!(std::fs::read_dir(dir.join("meshes")).unwrap().count(), 0, "no file left");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn meshes_and_owners_survive_a_reopen() {
        let dir = tempdir("reopen");
        let (a, b) = (mesh(0), mesh(1));
        {
            let store = persistent(&dir, 1 << 30);
            store.insert(a.clone(), Some("k1")).unwrap();
            store.insert(a.clone(), Some("k2")).unwrap();
            store.insert(b.clone(), None).unwrap();
        }
        let store = persistent(&dir, 1 << 30);
        assert_eq!(store.persisted(), 2);
        assert_eq!((store.owned_by("k1"), store.owned_by("k2")), (1, 1));
        let got = store.get(&a.id).expect("read back from disk");
        assert_eq!(got.info, a.info);
        assert_eq!(got.info.format, "ply");
        assert_eq!(*got.mesh, *a.mesh);
        assert_eq!(store.remove(&a.id, Remover::Owner("k1")), Removal::Removed);
        drop(store);
        let store = persistent(&dir, 1 << 30);
        assert_eq!((store.owned_by("k1"), store.owned_by("k2")), (0, 1));
        assert_eq!(store.remove(&a.id, Remover::Owner("k2")), Removal::Removed);
        assert!(store.get(&a.id).is_none());
        assert!(store.get(&b.id).is_some());
        let usage = store.disk_usage().unwrap();
        assert_eq!(usage.external_bytes, store.persisted_bytes());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn an_upload_beyond_the_cap_is_refused_with_507() {
        let dir = tempdir("full");
        let one = files::encode_mesh(&mesh(0)).len() as u64;
        let store = persistent(&dir, 2 * one + one / 2);
        store.insert(mesh(0), None).unwrap();
        store.insert(mesh(1), None).unwrap();
        let p = store.insert(mesh(2), None).unwrap_err();
        assert_eq!(p.status, 507);
        assert!(!p.detail.contains('/'), "no path in {}", p.detail);
        assert!(store.get(&mesh(2).id).is_none());
        assert_eq!(store.remove(&mesh(0).id, Remover::Anyone), Removal::Removed);
        store.insert(mesh(2), None).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_mesh_evicted_from_memory_only_drops_its_claims() {
        let store = MeshStore::new(1);
        let a = mesh(0);
        store.insert(a.clone(), Some("k1")).unwrap();
        assert!(store.get(&a.id).is_none(), "too large for the store");
        assert_eq!(store.owned_by("k1"), 0);
        assert_eq!(store.remove(&a.id, Remover::Owner("k1")), Removal::NotFound);
    }

    #[test]
    fn mesh_files_round_trip_and_reject_damage() {
        let m = mesh(3);
        let bytes = files::encode_mesh(&m);
        let back = files::decode_mesh(&bytes, &m.id).unwrap();
        assert_eq!(back.info, m.info);
        for pos in (0..bytes.len()).step_by(37).chain([bytes.len() - 1]) {
            let mut bad = bytes.clone();
            bad[pos] ^= 0x08;
            assert!(files::decode_mesh(&bad, &m.id).is_err(), "flip at {pos} accepted");
        }
        for len in [0, 10, 60, bytes.len() / 2, bytes.len() - 1] {
            assert!(files::decode_mesh(&bytes[..len], &m.id).is_err(), "cut at {len} accepted");
        }
        assert!(files::decode_mesh(&bytes, &mesh(4).id).is_err(), "another mesh's id");
        let owners: BTreeSet<String> = ["a".to_string(), "bé".to_string()].into();
        let o = files::encode_owners(&m.id, &owners);
        assert_eq!(files::decode_owners(&o, &m.id).unwrap(), owners);
        assert!(files::decode_owners(&o[..o.len() - 1], &m.id).is_err());
    }
}
