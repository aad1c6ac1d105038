//! The mesh store: validated meshes under their content hash, weighted by bytes under a cap.
//! An evicted mesh is simply gone (a later request for its id is a 404).

use std::sync::Arc;

use serde::Serialize;
use utoipa::ToSchema;

use crate::mesh::{Format, MeshId, TriMesh};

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

/// The store. Cheap to clone (the clones share the entries).
#[derive(Clone)]
pub struct MeshStore {
    cache: moka::sync::Cache<MeshId, Arc<StoredMesh>>,
}

impl std::fmt::Debug for MeshStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MeshStore").field("entries", &self.cache.entry_count()).finish()
    }
}

impl MeshStore {
    /// A store of at most `max_bytes` bytes of meshes.
    pub(crate) fn new(max_bytes: u64) -> Self {
        let cache = moka::sync::Cache::builder()
            .max_capacity(max_bytes)
            .weigher(|_k: &MeshId, v: &Arc<StoredMesh>| v.weight())
            .build();
        Self { cache }
    }
    /// Stores `m` (replacing an equal mesh) and returns it.
    pub(crate) fn insert(&self, m: Arc<StoredMesh>) -> Arc<StoredMesh> {
        if let Some(old) = self.cache.get(&m.id) {
            return old;
        }
        self.cache.insert(m.id, m.clone());
        self.cache.run_pending_tasks();
        m
    }
    /// The mesh with id `id`, if stored.
    pub(crate) fn get(&self, id: &MeshId) -> Option<Arc<StoredMesh>> {
        self.cache.get(id)
    }
    /// Removes a mesh; true if it was stored.
    pub fn remove(&self, id: &MeshId) -> bool {
        let had = self.cache.remove(id).is_some();
        self.cache.run_pending_tasks();
        had
    }
    /// Bytes held.
    pub fn bytes(&self) -> u64 {
        self.cache.run_pending_tasks();
        self.cache.weighted_size()
    }
    /// Meshes held.
    pub fn entries(&self) -> u64 {
        self.cache.entry_count()
    }
}
