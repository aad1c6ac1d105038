//! Uploaded meshes in the cache directory: `DIR/meshes/<id>.mesh` (the mesh) and
//! `DIR/meshes/<id>.owners` (its owner labels, when it has any).
//!
//! Written like the eigenbasis files ([`crate::spectral::store`]): a temporary file readable
//! by the owner only (0600 on unix), `fsync`, rename; every file ends with a BLAKE3 checksum of
//! the bytes before it and is checked against its length before anything is allocated. The
//! bytes count against the cap of the directory's [`BasisStore`] as files it never evicts.
//!
//! Mesh file, version 1 (little-endian):
//! ```text
//! magic "CFM-MESH" | version u32 | mesh id (32 bytes) | format u8 (0 off, 1 ply, 2 obj)
//! | reserved 3 bytes | n_vertices u64 | n_faces u64 | vertices 3·n_vertices × f64 (x, y, z)
//! | faces 3·n_faces × u32 | BLAKE3 of everything above (32 bytes)
//! ```
//! Owners file, version 1: `magic "CFM-OWNR" | version u32 | mesh id | count u32 | count ×
//! (length u32 + UTF-8 label) | BLAKE3`.

use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::mesh::{Format, MeshId, MeshOptions, TriMesh};
use crate::spectral::store::{BasisStore, StoreError, create_private_dir, sync_dir, write_temp};

use super::StoredMesh;

const MESH_MAGIC: &[u8; 8] = b"CFM-MESH";
const OWNERS_MAGIC: &[u8; 8] = b"CFM-OWNR";
const VERSION: u32 = 1;
const CHECKSUM_LEN: usize = 32;
/// Bytes before the vertices of a mesh file.
const MESH_HEADER: usize = 8 + 4 + 32 + 4 + 8 + 8;

/// A mesh found on disk at start-up (its file is not read yet).
#[derive(Debug)]
pub(super) struct Found {
    /// The id in the file name.
    pub id: MeshId,
    /// Size of the mesh file.
    pub mesh_bytes: u64,
    /// Owner labels from the owners file (empty without one).
    pub owners: BTreeSet<String>,
    /// Size of the owners file (0 without one).
    pub owner_bytes: u64,
}

/// The `meshes` subdirectory of a cache directory.
#[derive(Debug)]
pub(super) struct MeshFiles {
    dir: PathBuf,
    /// The directory's byte cap and eigenbasis store.
    pub budget: Arc<BasisStore>,
    counter: AtomicU64,
}

impl MeshFiles {
    /// Opens (creating if needed) `meshes/` under the directory of `budget`, removes leftover
    /// temporary files and owners files without a mesh, and counts the files present against
    /// the cap. Returns the meshes found.
    pub fn open(budget: Arc<BasisStore>) -> Result<(Self, Vec<Found>), StoreError> {
        let dir = budget.dir().join("meshes");
        create_private_dir(&dir).map_err(|source| StoreError::Io {
            op: "create",
            path: dir.clone(),
            source,
        })?;
        let files = Self { dir, budget, counter: AtomicU64::new(0) };
        let entries = fs::read_dir(&files.dir).map_err(|source| StoreError::Io {
            op: "list",
            path: files.dir.clone(),
            source,
        })?;
        let mut meshes = Vec::new();
        let mut sidecars = Vec::new();
        for entry in entries.flatten() {
            let path = entry.path();
            let Ok(name) = entry.file_name().into_string() else { continue };
            if name.ends_with(".tmp") {
                let _ = fs::remove_file(&path);
                continue;
            }
            let Ok(meta) = entry.metadata() else { continue };
            if !meta.is_file() {
                continue;
            }
            if let Some(id) = name.strip_suffix(".mesh").and_then(|h| h.parse::<MeshId>().ok()) {
                meshes.push(Found {
                    id,
                    mesh_bytes: meta.len(),
                    owners: BTreeSet::new(),
                    owner_bytes: 0,
                });
            } else if let Some(id) =
                name.strip_suffix(".owners").and_then(|h| h.parse::<MeshId>().ok())
            {
                sidecars.push(id);
            }
        }
        for id in sidecars {
            let path = files.owners_path(&id);
            match meshes.iter_mut().find(|m| m.id == id) {
                Some(m) => match fs::read(&path)
                    .map_err(|e| e.to_string())
                    .and_then(|b| decode_owners(&b, &id).map(|o| (o, b.len() as u64)))
                {
                    Ok((owners, len)) => {
                        m.owners = owners;
                        m.owner_bytes = len;
                    }
                    Err(reason) => {
                        tracing::warn!(target: "cfm::store", mesh = %id, %reason, "owners file dropped");
                        let _ = fs::remove_file(&path);
                    }
                },
                None => {
                    let _ = fs::remove_file(&path);
                }
            }
        }
        let total: u64 = meshes.iter().map(|m| m.mesh_bytes + m.owner_bytes).sum();
        files.budget.adopt_external(total);
        Ok((files, meshes))
    }

    /// Path of the mesh file of `id`.
    pub fn mesh_path(&self, id: &MeshId) -> PathBuf {
        self.dir.join(format!("{id}.mesh"))
    }

    /// Path of the owners file of `id`.
    pub fn owners_path(&self, id: &MeshId) -> PathBuf {
        self.dir.join(format!("{id}.owners"))
    }

    fn temp_path(&self, path: &Path) -> PathBuf {
        let n = self.counter.fetch_add(1, Ordering::Relaxed);
        self.dir.join(format!(
            ".{}.{}.{}.tmp",
            path.file_name().and_then(|s| s.to_str()).unwrap_or("mesh"),
            std::process::id(),
            n
        ))
    }

    /// Claims room under the cap and writes the mesh file of `m` to a temporary file; returns
    /// it and its size. The caller [`commit`](Self::commit)s or [`discard`](Self::discard)s it.
    pub fn stage_mesh(&self, m: &StoredMesh) -> Result<(PathBuf, u64), StoreError> {
        let bytes = encode_mesh(m);
        let size = bytes.len() as u64;
        self.budget.reserve_external(size)?;
        let tmp = self.temp_path(&self.mesh_path(&m.id));
        if let Err(e) = write_temp(&tmp, &bytes) {
            self.budget.release_external(size);
            return Err(e);
        }
        Ok((tmp, size))
    }

    /// Renames a staged file to `path`; on failure the file is deleted and its room released.
    pub fn commit(&self, tmp: &Path, path: &Path, size: u64) -> Result<(), StoreError> {
        match fs::rename(tmp, path) {
            Ok(()) => {
                sync_dir(&self.dir);
                Ok(())
            }
            Err(source) => {
                self.discard(tmp, size);
                Err(StoreError::Io { op: "rename", path: tmp.to_path_buf(), source })
            }
        }
    }

    /// Deletes a staged file and releases its room.
    pub fn discard(&self, tmp: &Path, size: u64) {
        let _ = fs::remove_file(tmp);
        self.budget.release_external(size);
    }

    /// Replaces the owners file of `id` by one holding `owners` (or deletes it when `owners`
    /// is empty); `old_bytes` is the size of the file it replaces. Returns the new size.
    pub fn write_owners(
        &self,
        id: &MeshId,
        owners: &BTreeSet<String>,
        old_bytes: u64,
    ) -> Result<u64, StoreError> {
        let path = self.owners_path(id);
        if owners.is_empty() {
            let _ = fs::remove_file(&path);
            self.budget.release_external(old_bytes);
            return Ok(0);
        }
        let bytes = encode_owners(id, owners);
        let size = bytes.len() as u64;
        self.budget.reserve_external(size)?;
        let tmp = self.temp_path(&path);
        if let Err(e) = write_temp(&tmp, &bytes) {
            self.budget.release_external(size);
            return Err(e);
        }
        self.commit(&tmp, &path, size)?;
        self.budget.release_external(old_bytes);
        Ok(size)
    }

    /// Deletes the files of `id` and releases `bytes` (their sizes).
    pub fn delete(&self, id: &MeshId, bytes: u64) {
        let _ = fs::remove_file(self.mesh_path(id));
        let _ = fs::remove_file(self.owners_path(id));
        self.budget.release_external(bytes);
    }

    /// Reads and verifies the mesh file of `id` (checksum, sizes, structure and content hash);
    /// the error says which check failed.
    pub fn load(&self, id: &MeshId) -> Result<StoredMesh, String> {
        let bytes = fs::read(self.mesh_path(id)).map_err(|e| format!("cannot read: {e}"))?;
        decode_mesh(&bytes, id)
    }
}

fn format_code(f: Format) -> u8 {
    match f {
        Format::Off => 0,
        Format::Ply => 1,
        Format::Obj => 2,
    }
}

fn format_of_code(c: u8) -> Option<Format> {
    match c {
        0 => Some(Format::Off),
        1 => Some(Format::Ply),
        2 => Some(Format::Obj),
        _ => None,
    }
}

/// The mesh file of `m` (module docs).
pub(crate) fn encode_mesh(m: &StoredMesh) -> Vec<u8> {
    let mesh = &m.mesh;
    let (nv, nf) = (mesh.n_vertices(), mesh.n_faces());
    let mut out = Vec::with_capacity(MESH_HEADER + 24 * nv + 12 * nf + CHECKSUM_LEN);
    out.extend_from_slice(MESH_MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(m.id.as_bytes());
    let format = m.info.format.parse::<Format>().unwrap_or(Format::Off);
    out.extend_from_slice(&[format_code(format), 0, 0, 0]);
    out.extend_from_slice(&(nv as u64).to_le_bytes());
    out.extend_from_slice(&(nf as u64).to_le_bytes());
    for p in mesh.vertices() {
        for x in p {
            out.extend_from_slice(&x.to_le_bytes());
        }
    }
    for t in mesh.faces() {
        for i in t {
            out.extend_from_slice(&i.to_le_bytes());
        }
    }
    let sum = blake3::hash(&out);
    out.extend_from_slice(sum.as_bytes());
    out
}

/// Splits `bytes` into its body and verifies the trailing checksum.
fn checked_body<'a>(bytes: &'a [u8], magic: &[u8; 8]) -> Result<&'a [u8], String> {
    if bytes.len() < 12 + CHECKSUM_LEN {
        return Err(format!("file of {} bytes is too short", bytes.len()));
    }
    let (body, sum) = bytes.split_at(bytes.len() - CHECKSUM_LEN);
    if blake3::hash(body).as_bytes() != sum {
        return Err("checksum mismatch".into());
    }
    if &body[..8] != magic {
        return Err("bad magic".into());
    }
    let version = u32::from_le_bytes([body[8], body[9], body[10], body[11]]);
    if version != VERSION {
        return Err(format!("version {version}, expected {VERSION}"));
    }
    Ok(&body[12..])
}

fn take<'a>(rest: &mut &'a [u8], n: usize, what: &str) -> Result<&'a [u8], String> {
    if rest.len() < n {
        return Err(format!("truncated: {what} needs {n} bytes, {} left", rest.len()));
    }
    let (head, tail) = rest.split_at(n);
    *rest = tail;
    Ok(head)
}

fn u64_of(b: &[u8]) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[..8]);
    u64::from_le_bytes(a)
}

fn u32_of(b: &[u8]) -> u32 {
    let mut a = [0u8; 4];
    a.copy_from_slice(&b[..4]);
    u32::from_le_bytes(a)
}

/// Parses and verifies a mesh file that must hold the mesh `id`.
pub(crate) fn decode_mesh(bytes: &[u8], id: &MeshId) -> Result<StoredMesh, String> {
    let mut rest = checked_body(bytes, MESH_MAGIC)?;
    if take(&mut rest, 32, "mesh id")? != id.as_bytes() {
        return Err("file belongs to another mesh".into());
    }
    let flags = take(&mut rest, 4, "format")?;
    let format = format_of_code(flags[0]).ok_or_else(|| format!("unknown format {}", flags[0]))?;
    let nv = u64_of(take(&mut rest, 8, "n_vertices")?);
    let nf = u64_of(take(&mut rest, 8, "n_faces")?);
    let need = nv.checked_mul(24).zip(nf.checked_mul(12)).and_then(|(a, b)| a.checked_add(b));
    if need != Some(rest.len() as u64) {
        return Err(format!("sizes {nv} vertices, {nf} faces do not fit {} bytes", rest.len()));
    }
    let (vb, fb) = rest.split_at(24 * nv as usize);
    let vertices: Vec<[f64; 3]> =
        vb.chunks_exact(24).map(|c| [0, 8, 16].map(|o| f64::from_bits(u64_of(&c[o..])))).collect();
    let faces: Vec<[u32; 3]> =
        fb.chunks_exact(12).map(|c| [0, 4, 8].map(|o| u32_of(&c[o..]))).collect();
    // The mesh was validated at upload; this only re-checks the structure (the area test
    // passed then and the checksum vouches for the same coordinates).
    let opts = MeshOptions {
        max_vertices: usize::MAX,
        max_faces: usize::MAX,
        max_bytes: usize::MAX,
        allow_degenerate: true,
        ..MeshOptions::default()
    };
    let mesh =
        TriMesh::try_new(vertices, faces, &opts).map_err(|e| format!("invalid mesh: {e}"))?;
    let stored = StoredMesh::new(mesh, format);
    if stored.id != *id {
        return Err("content hash differs from the file name".into());
    }
    Ok(stored)
}

/// The owners file of `id` (module docs).
pub(super) fn encode_owners(id: &MeshId, owners: &BTreeSet<String>) -> Vec<u8> {
    let mut out = Vec::new();
    out.extend_from_slice(OWNERS_MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(id.as_bytes());
    out.extend_from_slice(&(owners.len() as u32).to_le_bytes());
    for o in owners {
        out.extend_from_slice(&(o.len() as u32).to_le_bytes());
        out.extend_from_slice(o.as_bytes());
    }
    let sum = blake3::hash(&out);
    out.extend_from_slice(sum.as_bytes());
    out
}

/// Parses and verifies an owners file of the mesh `id`.
pub(super) fn decode_owners(bytes: &[u8], id: &MeshId) -> Result<BTreeSet<String>, String> {
    let mut rest = checked_body(bytes, OWNERS_MAGIC)?;
    if take(&mut rest, 32, "mesh id")? != id.as_bytes() {
        return Err("file belongs to another mesh".into());
    }
    let count = u32_of(take(&mut rest, 4, "count")?);
    let mut owners = BTreeSet::new();
    for _ in 0..count {
        let len = u32_of(take(&mut rest, 4, "label length")?) as usize;
        let label = take(&mut rest, len, "label")?;
        let label = std::str::from_utf8(label).map_err(|_| "label is not UTF-8".to_string())?;
        owners.insert(label.to_owned());
    }
    if !rest.is_empty() {
        return Err(format!("{} trailing bytes", rest.len()));
    }
    Ok(owners)
}
