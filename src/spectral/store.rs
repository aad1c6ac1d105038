//! A persistent, content-addressed store of eigenbases on disk.
//!
//! The service keeps eigenbases in memory; this store lets them survive a restart. Each entry
//! is one file named after its [`BasisKey`] (`<mesh hash>-<mass>-<mollify>.basis`), holding the
//! basis with the most pairs computed so far for that key (a request for fewer pairs reads its
//! prefix, as [`SpectralBasis::truncated`]).
//!
//! ## Crash safety
//! * Writes go to a temporary file in the same directory, which is flushed to disk and then
//!   renamed over the entry: a reader sees the old entry or the new one, never a mixture. A
//!   process killed mid-write leaves at most a `*.tmp` file, which is never read as an entry
//!   and is removed by [`BasisStore::open`].
//! * Every file ends with a BLAKE3 checksum of all bytes before it, and every length in its
//!   header is checked against the file size. A file that fails any check is reported as
//!   [`StoreError::Corrupt`] by [`BasisStore::read`]; [`BasisStore::get`] deletes it and
//!   answers "absent", so the caller recomputes and [`BasisStore::put`] replaces it. A corrupt
//!   file is never served.
//!
//! ## Byte cap
//! The store never holds more than its cap ([`BasisStore::open_with_cap`]): a write that would
//! exceed it first deletes the least recently used entries (recency: the last read or write,
//! kept across restarts in the files' modification times); an entry larger than the cap is
//! refused. Files are created readable and writable by their owner only (0600 on unix), and
//! a directory the store creates is private to its owner (0700).
//!
//! ## File format (version 1, all integers and floats little-endian)
//! ```text
//! magic  "CFMBASIS" (8 bytes) | version u32 | mesh id (32 bytes) | mass u8 | mollify u8
//! | reserved u16 | n u64 | k u64 | n_components u64
//! | solver name: len u32 + UTF-8 | sigma f64 | restarts u64 | operator_applications u64
//! | factor_nnz u64 | max_relative_residual f64 | orthonormality_error f64
//! | eigenvalues k×f64 | mass n×f64 | eigenvectors n·k×f64 (column-major)
//! | BLAKE3 of everything above (32 bytes)
//! ```
//! Stage timings are not stored (they describe the original computation, not the entry).

use std::collections::{BTreeMap, HashMap};
use std::fs;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, MutexGuard};
use std::time::{SystemTime, UNIX_EPOCH};

use faer::Mat;
use thiserror::Error;

use crate::mesh::MeshId;
use crate::spectral::laplacian::{BasisKey, MassKind};
use crate::spectral::{SolverReport, SpectralBasis};

const MAGIC: &[u8; 8] = b"CFMBASIS";
const VERSION: u32 = 1;
const CHECKSUM_LEN: usize = 32;

/// Errors of the store.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum StoreError {
    /// A file-system operation failed.
    #[error("{op} {path}: {source}")]
    Io {
        /// What was being done ("create", "write", "rename", ...).
        op: &'static str,
        /// The path involved.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// An entry failed verification.
    #[error("corrupt entry {path}: {reason}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// Which check failed.
        reason: String,
    },
    /// An entry larger than the whole cap: it is not written.
    #[error("an entry of {bytes} bytes is larger than the cap of {cap} bytes")]
    TooLarge {
        /// Size of the entry's file.
        bytes: u64,
        /// The cap.
        cap: u64,
    },
    /// The cap is taken by files that cannot be evicted (files counted with
    /// [`BasisStore::reserve_external`], writes in progress): nothing was written or claimed.
    #[error("no room for {bytes} bytes: {free} of the cap of {cap} bytes are free")]
    Full {
        /// Bytes asked for.
        bytes: u64,
        /// Bytes free under the cap once every entry is evicted.
        free: u64,
        /// The cap.
        cap: u64,
    },
}

/// What the bytes under the cap of a [`BasisStore`] are used for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DiskUsage {
    /// Entries (eigenbasis files) held.
    pub entries: usize,
    /// Bytes of those entries.
    pub entry_bytes: u64,
    /// Bytes of other files counted against the cap and never evicted
    /// ([`BasisStore::reserve_external`], [`BasisStore::adopt_external`]).
    pub external_bytes: u64,
    /// Bytes reserved by entry writes in progress.
    pub pending_bytes: u64,
    /// The cap, in bytes.
    pub cap: u64,
}

impl DiskUsage {
    /// Bytes counted against the cap: entries, external files and writes in progress.
    pub fn used(&self) -> u64 {
        self.entry_bytes.saturating_add(self.external_bytes).saturating_add(self.pending_bytes)
    }
}

/// Size and recency of one entry.
#[derive(Debug, Clone, Copy)]
struct Slot {
    bytes: u64,
    tick: u64,
}

/// The in-process index of the entries: sizes and recency (a logical clock; larger is more
/// recent), plus the bytes counted against the cap that are not entries.
#[derive(Debug, Default)]
struct Index {
    cap: u64,
    slots: HashMap<BasisKey, Slot>,
    by_tick: BTreeMap<u64, BasisKey>,
    entry_bytes: u64,
    external: u64,
    pending: u64,
    clock: u64,
}

impl Index {
    fn used(&self) -> u64 {
        self.entry_bytes.saturating_add(self.external).saturating_add(self.pending)
    }
    /// Records (or replaces) the entry of `key` as the most recently used one.
    fn insert(&mut self, key: BasisKey, bytes: u64) {
        self.clock += 1;
        let tick = self.clock;
        if let Some(old) = self.slots.insert(key, Slot { bytes, tick }) {
            self.by_tick.remove(&old.tick);
            self.entry_bytes -= old.bytes;
        }
        self.by_tick.insert(tick, key);
        self.entry_bytes += bytes;
    }
    /// Marks the entry of `key` as the most recently used one; false if it is not indexed.
    fn touch(&mut self, key: &BasisKey) -> bool {
        let Some(slot) = self.slots.get_mut(key) else { return false };
        self.by_tick.remove(&slot.tick);
        self.clock += 1;
        slot.tick = self.clock;
        self.by_tick.insert(self.clock, *key);
        true
    }
    fn forget(&mut self, key: &BasisKey) {
        if let Some(old) = self.slots.remove(key) {
            self.by_tick.remove(&old.tick);
            self.entry_bytes -= old.bytes;
        }
    }
    /// The least recently used entry.
    fn oldest(&self) -> Option<BasisKey> {
        self.by_tick.values().next().copied()
    }
}

/// A directory of eigenbasis files (see the module docs) under a byte cap.
///
/// The store keeps an index of its entries' sizes and recency (the last [`get`](Self::get)
/// or [`put`](Self::put) of each), built from the file modification times at
/// [`open`](Self::open_with_cap): a read sets the file's modification time, so the order
/// survives a restart. A `put` that would take the directory past the cap first deletes the
/// least recently used entries; an entry larger than the whole cap is never written
/// ([`StoreError::TooLarge`]). Other files kept in the directory (the service's meshes) can
/// be counted against the same cap without ever being evicted
/// ([`reserve_external`](Self::reserve_external)). The index assumes that one process writes
/// the directory.
#[derive(Debug)]
pub struct BasisStore {
    dir: PathBuf,
    counter: AtomicU64,
    index: Mutex<Index>,
}

impl BasisStore {
    /// Opens (creating if needed) the store in `dir` without a byte cap, and removes leftover
    /// temporary files of interrupted writes. Same as [`open_with_cap`](Self::open_with_cap)
    /// with the cap `u64::MAX`.
    pub fn open(dir: impl Into<PathBuf>) -> Result<Self, StoreError> {
        Self::open_with_cap(dir, u64::MAX)
    }

    /// Opens (creating if needed, readable by its owner only) the store in `dir` with a cap of
    /// `cap` bytes, removes leftover temporary files of interrupted writes, indexes the
    /// entries present (oldest modification time = least recently used) and deletes the
    /// least recently used ones while they exceed the cap.
    pub fn open_with_cap(dir: impl Into<PathBuf>, cap: u64) -> Result<Self, StoreError> {
        let dir = dir.into();
        create_private_dir(&dir).map_err(|source| io("create", &dir, source))?;
        let entries = fs::read_dir(&dir).map_err(|source| io("list", &dir, source))?;
        let mut found: Vec<(SystemTime, String, BasisKey, u64)> = Vec::new();
        for entry in entries.flatten() {
            let path = entry.path();
            if path.extension().is_some_and(|e| e == "tmp") {
                let _ = fs::remove_file(&path);
                continue;
            }
            let Ok(name) = entry.file_name().into_string() else { continue };
            let Some(key) = key_of_name(&name) else { continue };
            let Ok(meta) = entry.metadata() else { continue };
            if meta.is_file() {
                found.push((meta.modified().unwrap_or(UNIX_EPOCH), name, key, meta.len()));
            }
        }
        found.sort_by(|a, b| (a.0, &a.1).cmp(&(b.0, &b.1)));
        let mut index = Index { cap, ..Index::default() };
        for (_, _, key, len) in found {
            index.insert(key, len);
        }
        let store = Self { dir, counter: AtomicU64::new(0), index: Mutex::new(index) };
        {
            let mut ix = store.lock();
            store.evict_for(&mut ix, 0);
        }
        Ok(store)
    }

    fn lock(&self) -> MutexGuard<'_, Index> {
        self.index.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Deletes least recently used entries until `need` more bytes fit under the cap; false
    /// (deleting nothing) when they would not fit even without entries.
    fn evict_for(&self, ix: &mut Index, need: u64) -> bool {
        if need > 0 && ix.external.saturating_add(ix.pending).saturating_add(need) > ix.cap {
            return false;
        }
        while ix.used().saturating_add(need) > ix.cap {
            let Some(key) = ix.oldest() else { return false };
            ix.forget(&key);
            let _ = fs::remove_file(self.path_of(&key));
        }
        true
    }

    /// The keys of the entries present, most recently used first, with their file sizes
    /// (from the index; nothing is read or verified here).
    pub fn keys(&self) -> Vec<(BasisKey, u64)> {
        let ix = self.lock();
        ix.by_tick.values().rev().map(|k| (*k, ix.slots[k].bytes)).collect()
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The byte cap.
    pub fn cap(&self) -> u64 {
        self.lock().cap
    }

    /// The bytes counted against the cap, by use.
    pub fn usage(&self) -> DiskUsage {
        let ix = self.lock();
        DiskUsage {
            entries: ix.slots.len(),
            entry_bytes: ix.entry_bytes,
            external_bytes: ix.external,
            pending_bytes: ix.pending,
            cap: ix.cap,
        }
    }

    /// Claims `bytes` of the cap for a file kept beside the entries that must never be evicted
    /// (the service keeps its uploaded meshes so), deleting least recently used entries to make
    /// room. [`StoreError::Full`] (and nothing claimed) when the cap cannot hold them even
    /// without entries. Give the bytes back with [`release_external`](Self::release_external)
    /// when the file is deleted or its write fails.
    pub fn reserve_external(&self, bytes: u64) -> Result<(), StoreError> {
        let mut ix = self.lock();
        if !self.evict_for(&mut ix, bytes) {
            let free = ix.cap.saturating_sub(ix.used());
            return Err(StoreError::Full { bytes, free, cap: ix.cap });
        }
        ix.external += bytes;
        Ok(())
    }

    /// Counts `bytes` of files already on disk beside the entries (found at start-up) against
    /// the cap, deleting least recently used entries as far as needed. Never fails: when such
    /// files alone exceed the cap, the cap stays exceeded until they are released.
    pub fn adopt_external(&self, bytes: u64) {
        let mut ix = self.lock();
        ix.external = ix.external.saturating_add(bytes);
        self.evict_for(&mut ix, 0);
    }

    /// Gives back `bytes` claimed by [`reserve_external`](Self::reserve_external) or
    /// [`adopt_external`](Self::adopt_external).
    pub fn release_external(&self, bytes: u64) {
        let mut ix = self.lock();
        ix.external = ix.external.saturating_sub(bytes);
    }

    /// Path of the entry of `key`.
    pub fn path_of(&self, key: &BasisKey) -> PathBuf {
        self.dir.join(entry_name(key))
    }

    /// Reads and verifies the entry of `key`: `Ok(None)` if there is none, an error if it is
    /// unreadable or fails verification (the file is left in place). Does not count as a use
    /// for the eviction order.
    pub fn read(&self, key: &BasisKey) -> Result<Option<SpectralBasis>, StoreError> {
        Ok(self.read_file(key)?.map(|(b, _, _)| b))
    }

    /// [`read`](Self::read), also handing out the open file and its length.
    fn read_file(
        &self,
        key: &BasisKey,
    ) -> Result<Option<(SpectralBasis, fs::File, u64)>, StoreError> {
        let path = self.path_of(key);
        let file = match fs::File::open(&path) {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => return Err(io("open", &path, source)),
        };
        let len = file.metadata().map_err(|source| io("stat", &path, source))?.len();
        // A small buffer for the header fields; the large column reads bypass it.
        let src = std::io::BufReader::with_capacity(8 * 1024, &file);
        let b =
            decode_from(src, len, key).map_err(|reason| StoreError::Corrupt { path, reason })?;
        Ok(Some((b, file, len)))
    }

    /// The stored basis of `key` with at least `k` pairs, truncated to `k`. A corrupt entry
    /// is deleted and reported as absent (the caller recomputes and [`put`](Self::put)s).
    /// Also absent: an entry with fewer than `k` pairs. `k = 0` asks for every stored pair.
    /// A basis handed out makes its entry the most recently used one (and sets the file's
    /// modification time, which keeps the order across a restart).
    pub fn get(&self, key: &BasisKey, k: usize) -> Option<SpectralBasis> {
        match self.read_file(key) {
            Ok(Some((b, file, len))) if b.k() >= k => {
                let _ = file.set_modified(SystemTime::now());
                drop(file);
                {
                    let mut ix = self.lock();
                    if !ix.touch(key) {
                        // Written by someone else: index it and keep to the cap.
                        ix.insert(*key, len);
                        self.evict_for(&mut ix, 0);
                    }
                }
                Some(if k == 0 || b.k() == k { b } else { b.truncated(k) })
            }
            Ok(_) => None,
            Err(StoreError::Corrupt { path, .. }) => {
                let mut ix = self.lock();
                ix.forget(key);
                let _ = fs::remove_file(path);
                None
            }
            Err(_) => None,
        }
    }

    /// Stores `basis` under its key unless a valid entry with at least as many pairs exists,
    /// first deleting least recently used entries while the new one would not fit under the
    /// cap. Atomic: temporary file (readable by the owner only), `fsync`, rename (module
    /// docs). Returns whether it wrote; [`StoreError::TooLarge`] for an entry larger than the
    /// cap and [`StoreError::Full`] when the cap is taken by files that cannot be evicted.
    pub fn put(&self, basis: &SpectralBasis) -> Result<bool, StoreError> {
        if let Ok(Some(old)) = self.read(&basis.key)
            && old.k() >= basis.k()
        {
            return Ok(false);
        }
        let bytes = encode(basis);
        let size = bytes.len() as u64;
        {
            let mut ix = self.lock();
            if size > ix.cap {
                return Err(StoreError::TooLarge { bytes: size, cap: ix.cap });
            }
            if !self.evict_for(&mut ix, size) {
                let free = ix.cap.saturating_sub(ix.used());
                return Err(StoreError::Full { bytes: size, free, cap: ix.cap });
            }
            ix.pending += size;
        }
        let path = self.path_of(&basis.key);
        let tmp = self.temp_path(&path);
        let written = write_temp(&tmp, &bytes);
        let mut ix = self.lock();
        ix.pending -= size;
        // Renamed under the index lock: an eviction never deletes a file the index does not
        // describe.
        let result = written
            .and_then(|()| fs::rename(&tmp, &path).map_err(|source| io("rename", &tmp, source)));
        match result {
            Ok(()) => {
                ix.insert(basis.key, size);
                drop(ix);
                sync_dir(&self.dir);
                Ok(true)
            }
            Err(e) => {
                drop(ix);
                let _ = fs::remove_file(&tmp);
                Err(e)
            }
        }
    }

    /// A fresh temporary path beside `path` (`.<name>.<pid>.<n>.tmp`).
    fn temp_path(&self, path: &Path) -> PathBuf {
        let n = self.counter.fetch_add(1, Ordering::Relaxed);
        self.dir.join(format!(
            ".{}.{}.{}.tmp",
            path.file_name().and_then(|s| s.to_str()).unwrap_or("entry"),
            std::process::id(),
            n
        ))
    }

    /// Deletes the entry of `key` if present.
    pub fn remove(&self, key: &BasisKey) -> Result<(), StoreError> {
        let path = self.path_of(key);
        let mut ix = self.lock();
        ix.forget(key);
        match fs::remove_file(&path) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
            Err(source) => Err(io("remove", &path, source)),
        }
    }
}

/// Creates `dir` and its missing parents; the ones created are accessible by the owner only
/// (mode 0700 on unix).
pub(crate) fn create_private_dir(dir: &Path) -> std::io::Result<()> {
    let mut b = fs::DirBuilder::new();
    b.recursive(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::DirBuilderExt;
        b.mode(0o700);
    }
    b.create(dir)
}

/// Writes `bytes` to the new file `tmp` (readable and writable by the owner only: mode 0600
/// on unix), sets its modification time to now and flushes it to disk. The caller renames it.
pub(crate) fn write_temp(tmp: &Path, bytes: &[u8]) -> Result<(), StoreError> {
    let mut opts = fs::OpenOptions::new();
    opts.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        opts.mode(0o600);
    }
    let result = (|| {
        let mut f = opts.open(tmp).map_err(|source| io("create", tmp, source))?;
        f.write_all(bytes).map_err(|source| io("write", tmp, source))?;
        // The clock of reads' recency marks, not the file system's coarser one.
        let _ = f.set_modified(SystemTime::now());
        f.sync_all().map_err(|source| io("sync", tmp, source))
    })();
    if result.is_err() {
        let _ = fs::remove_file(tmp);
    }
    result
}

/// Makes renames in `dir` durable (best effort).
pub(crate) fn sync_dir(dir: &Path) {
    if let Ok(d) = fs::File::open(dir) {
        let _ = d.sync_all();
    }
}

/// The file name of the entry of `key`: `<mesh hash>-<mass>-<mollify>.basis` (also the object
/// name of a basis in the NATS backend of the service).
pub fn entry_name(key: &BasisKey) -> String {
    let mass = match key.mass {
        MassKind::Lumped => "lumped",
        MassKind::Voronoi => "voronoi",
    };
    format!("{}-{}-{}.basis", key.mesh, mass, u8::from(key.mollify))
}

/// The key of an entry file name `<mesh hash>-<mass>-<mollify>.basis` ([`BasisStore::path_of`]).
fn key_of_name(name: &str) -> Option<BasisKey> {
    let stem = name.strip_suffix(".basis")?;
    let mut parts = stem.split('-');
    let mesh: MeshId = parts.next()?.parse().ok()?;
    let mass = match parts.next()? {
        "lumped" => MassKind::Lumped,
        "voronoi" => MassKind::Voronoi,
        _ => return None,
    };
    let mollify = match parts.next()? {
        "0" => false,
        "1" => true,
        _ => return None,
    };
    parts.next().is_none().then_some(BasisKey { mesh, mass, mollify })
}

fn io(op: &'static str, path: &Path, source: std::io::Error) -> StoreError {
    StoreError::Io { op, path: path.to_path_buf(), source }
}

/// Serialises `b` in the format of the module docs.
pub fn encode(b: &SpectralBasis) -> Vec<u8> {
    let n = b.eigenvectors.nrows();
    let k = b.k();
    let mut out = Vec::with_capacity(200 + 8 * (k + n + n * k));
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(b.key.mesh.as_bytes());
    out.push(match b.key.mass {
        MassKind::Lumped => 0,
        MassKind::Voronoi => 1,
    });
    out.push(u8::from(b.key.mollify));
    out.extend_from_slice(&0u16.to_le_bytes());
    for v in [n as u64, k as u64, b.n_components as u64] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    let r = &b.report;
    out.extend_from_slice(&(r.solver.len() as u32).to_le_bytes());
    out.extend_from_slice(r.solver.as_bytes());
    out.extend_from_slice(&r.sigma.to_le_bytes());
    for v in [r.restarts as u64, r.operator_applications as u64, r.factor_nnz as u64] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(&r.max_relative_residual.to_le_bytes());
    out.extend_from_slice(&r.orthonormality_error.to_le_bytes());
    for &x in &b.eigenvalues {
        out.extend_from_slice(&x.to_le_bytes());
    }
    for &x in &b.mass {
        out.extend_from_slice(&x.to_le_bytes());
    }
    for j in 0..k {
        for &x in b.eigenvectors.col_as_slice(j) {
            out.extend_from_slice(&x.to_le_bytes());
        }
    }
    let sum = blake3::hash(&out);
    out.extend_from_slice(sum.as_bytes());
    out
}

/// A little-endian reader that hashes every byte of the body as it goes and never reads
/// past the body (the bytes before the checksum).
struct Reader<R> {
    inner: R,
    hasher: blake3::Hasher,
    /// Body bytes not read yet.
    left: u64,
    /// Body bytes read so far (the offset named in errors).
    pos: u64,
}

impl<R: Read> Reader<R> {
    /// Fills `buf` from the body; the error says what ran short and where.
    fn fill(&mut self, buf: &mut [u8], what: &str) -> Result<(), String> {
        let len = buf.len() as u64;
        if len > self.left {
            return Err(format!("truncated: {what} needs {len} bytes at offset {}", self.pos));
        }
        self.inner
            .read_exact(buf)
            .map_err(|e| format!("reading {what} at offset {}: {e}", self.pos))?;
        self.hasher.update(buf);
        self.left -= len;
        self.pos += len;
        Ok(())
    }
    fn bytes<const N: usize>(&mut self, what: &str) -> Result<[u8; N], String> {
        let mut b = [0u8; N];
        self.fill(&mut b, what)?;
        Ok(b)
    }
    fn u64(&mut self, what: &str) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.bytes::<8>(what)?))
    }
    fn f64(&mut self, what: &str) -> Result<f64, String> {
        Ok(f64::from_bits(self.u64(what)?))
    }
    /// Reads `out.len()` little-endian doubles straight into `out`.
    fn f64s_into(&mut self, out: &mut [f64], what: &str) -> Result<(), String> {
        self.fill(bytemuck::cast_slice_mut(out), what)?;
        if cfg!(target_endian = "big") {
            for x in out.iter_mut() {
                *x = f64::from_bits(u64::from_le(x.to_bits()));
            }
        }
        Ok(())
    }
}

/// Parses and verifies an entry held in memory; `key` must match the one stored. The error
/// says which check failed. Same checks as [`BasisStore::read`], which streams the file.
pub fn decode(bytes: &[u8], key: &BasisKey) -> Result<SpectralBasis, String> {
    decode_from(bytes, bytes.len() as u64, key)
}

/// Parses and verifies an entry of `total_len` bytes from `src`.
///
/// One pass: every body byte is hashed as it is read, and the eigenvectors are read straight
/// into the matrix's columns, so a warm start costs one copy out of the page cache plus the
/// hash (no staging buffer of the whole file). Every size in the header is checked against
/// `total_len` before anything is allocated; the checksum is compared at the end, and no
/// value is handed out unless it matches.
fn decode_from(
    mut src: impl Read,
    total_len: u64,
    key: &BasisKey,
) -> Result<SpectralBasis, String> {
    if total_len < (MAGIC.len() + CHECKSUM_LEN) as u64 {
        return Err(format!("file of {total_len} bytes is too short"));
    }
    let body_len = total_len - CHECKSUM_LEN as u64;
    let mut r = Reader { inner: &mut src, hasher: blake3::Hasher::new(), left: body_len, pos: 0 };
    if &r.bytes::<8>("magic")? != MAGIC {
        return Err("bad magic".into());
    }
    let version = u32::from_le_bytes(r.bytes::<4>("version")?);
    if version != VERSION {
        return Err(format!("version {version}, expected {VERSION}"));
    }
    let id = r.bytes::<32>("mesh id")?;
    let flags = r.bytes::<4>("flags")?;
    let mass = match flags[0] {
        0 => MassKind::Lumped,
        1 => MassKind::Voronoi,
        m => return Err(format!("unknown mass kind {m}")),
    };
    let stored = BasisKey { mesh: MeshId(id), mass, mollify: flags[1] != 0 };
    if stored != *key {
        return Err("entry belongs to another key".into());
    }
    let n = usize::try_from(r.u64("n")?).map_err(|_| "n overflows".to_string())?;
    let k = usize::try_from(r.u64("k")?).map_err(|_| "k overflows".to_string())?;
    let n_components = r.u64("n_components")? as usize;
    // Check the sizes against the file length before allocating anything.
    let need = n
        .checked_mul(k)
        .and_then(|nk| nk.checked_add(n))
        .and_then(|x| x.checked_add(k))
        .and_then(|x| x.checked_mul(8))
        .ok_or("sizes overflow")?;
    if need as u64 > r.left || k == 0 || n == 0 || k > n {
        return Err(format!("sizes n = {n}, k = {k} do not fit a file of {total_len} bytes"));
    }
    let name_len = u32::from_le_bytes(r.bytes::<4>("solver name length")?) as u64;
    if name_len > r.left {
        return Err(format!("truncated: solver name needs {name_len} bytes at offset {}", r.pos));
    }
    let mut name = vec![0u8; name_len as usize];
    r.fill(&mut name, "solver name")?;
    let solver = String::from_utf8(name).map_err(|_| "solver name is not UTF-8".to_string())?;
    let sigma = r.f64("sigma")?;
    let restarts = r.u64("restarts")? as usize;
    let operator_applications = r.u64("operator applications")? as usize;
    let factor_nnz = r.u64("factor nnz")? as usize;
    let max_relative_residual = r.f64("residual")?;
    let orthonormality_error = r.f64("orthonormality")?;
    if r.left != need as u64 {
        return Err(format!("{} bytes left for {need} bytes of values (n = {n}, k = {k})", r.left));
    }
    let mut eigenvalues = vec![0.0; k];
    r.f64s_into(&mut eigenvalues, "eigenvalues")?;
    let mut mass_diag = vec![0.0; n];
    r.f64s_into(&mut mass_diag, "mass")?;
    // The eigenvectors go straight into the matrix, column by column: this is most of the
    // file and the whole cost of a warm start.
    let mut eigenvectors = Mat::<f64>::zeros(n, k);
    for j in 0..k {
        r.f64s_into(eigenvectors.col_as_slice_mut(j), "eigenvectors")?;
    }
    let sum = r.hasher.finalize();
    let mut stored_sum = [0u8; CHECKSUM_LEN];
    src.read_exact(&mut stored_sum).map_err(|e| format!("reading the checksum: {e}"))?;
    if sum.as_bytes() != &stored_sum {
        return Err("checksum mismatch".into());
    }
    let mut extra = [0u8; 1];
    if src.read(&mut extra).map_err(|e| format!("reading past the checksum: {e}"))? != 0 {
        return Err("trailing bytes after the checksum".into());
    }
    let finite = eigenvalues
        .iter()
        .chain(&mass_diag)
        .chain((0..k).flat_map(|j| eigenvectors.col_as_slice(j)))
        .all(|x| x.is_finite());
    if !finite {
        return Err("non-finite value".into());
    }
    let report = SolverReport {
        solver,
        sigma,
        restarts,
        operator_applications,
        factor_nnz,
        max_relative_residual,
        orthonormality_error,
        ..Default::default()
    };
    Ok(SpectralBasis {
        key: stored,
        eigenvalues,
        eigenvectors,
        mass: mass_diag,
        n_components,
        report,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small well-formed basis of `n` vertices and `k` pairs for the mesh id `[tag; 32]`.
    fn fake(tag: u8, n: usize, k: usize) -> SpectralBasis {
        let key = BasisKey { mesh: MeshId([tag; 32]), mass: MassKind::Lumped, mollify: false };
        SpectralBasis {
            key,
            eigenvalues: (0..k).map(|i| i as f64).collect(),
            eigenvectors: Mat::from_fn(n, k, |i, j| (i * k + j) as f64 * 1e-3),
            mass: vec![1.0 / n as f64; n],
            n_components: 1,
            report: SolverReport { solver: "dense".into(), ..Default::default() },
        }
    }

    fn tempdir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("cfm-unit-store-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        d
    }

    /// Bytes of the regular files directly in `dir`.
    fn dir_bytes(dir: &Path) -> u64 {
        fs::read_dir(dir)
            .unwrap()
            .flatten()
            .filter_map(|e| e.metadata().ok())
            .filter(|m| m.is_file())
            .map(|m| m.len())
            .sum()
    }

    fn present(store: &BasisStore, b: &SpectralBasis) -> bool {
        store.path_of(&b.key).exists()
    }

    /// Distinct modification times even on coarse file-system clocks.
    fn pause() {
        std::thread::sleep(std::time::Duration::from_millis(15));
    }

    #[test]
    fn the_least_recently_used_entry_goes_first_and_a_read_refreshes() {
        let dir = tempdir("lru");
        let [a, b, c, d] = [1, 2, 3, 4].map(|t| fake(t, 40, 4));
        let size = encode(&a).len() as u64;
        let store = BasisStore::open_with_cap(&dir, 3 * size + size / 2).unwrap();
        for x in [&a, &b, &c] {
            assert!(store.put(x).unwrap());
            pause();
        }
        assert!(store.get(&a.key, 4).is_some());
        assert!(store.put(&d).unwrap());
        assert!(!present(&store, &b), "b was the least recently used");
        assert!(present(&store, &a) && present(&store, &c) && present(&store, &d));
        let order: Vec<BasisKey> = store.keys().into_iter().map(|(k, _)| k).collect();
        assert_eq!(order, [d.key, a.key, c.key]);
        // A read that misses (too few pairs) is not a use.
        assert!(store.get(&c.key, 5).is_none());
        assert!(store.put(&b).unwrap());
        assert!(!present(&store, &c));
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_cap_is_never_exceeded_after_puts() {
        let dir = tempdir("cap");
        let cap = 20_000;
        let store = BasisStore::open_with_cap(&dir, cap).unwrap();
        for i in 0..40u8 {
            let b = fake(i, 20 + 7 * (i as usize % 9), 1 + i as usize % 6);
            let wrote = store.put(&b).unwrap();
            assert!(wrote);
            let on_disk = dir_bytes(&dir);
            assert!(on_disk <= cap, "{on_disk} bytes on disk after put {i}, cap {cap}");
            let u = store.usage();
            assert_eq!(u.entry_bytes, on_disk);
            assert_eq!(u.pending_bytes, 0);
            assert!(present(&store, &b), "the entry just written is kept");
        }
        assert!(store.usage().entries > 3);
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn an_entry_larger_than_the_cap_is_not_written() {
        let dir = tempdir("large");
        let small = fake(1, 10, 2);
        let big = fake(2, 400, 20);
        let store = BasisStore::open_with_cap(&dir, 10_000).unwrap();
        assert!(store.put(&small).unwrap());
        let e = store.put(&big).unwrap_err();
        assert!(matches!(e, StoreError::TooLarge { cap: 10_000, .. }), "{e}");
        assert!(!present(&store, &big));
        assert!(present(&store, &small), "a refused entry evicts nothing");
        assert_eq!(fs::read_dir(&dir).unwrap().count(), 1, "no temporary file left");
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn recency_survives_a_reopen() {
        let dir = tempdir("reopen");
        let [a, b, c, d] = [1, 2, 3, 4].map(|t| fake(t, 40, 4));
        let size = encode(&a).len() as u64;
        let cap = 3 * size + size / 2;
        {
            let store = BasisStore::open_with_cap(&dir, cap).unwrap();
            for x in [&a, &b, &c] {
                store.put(x).unwrap();
                pause();
            }
            assert!(store.get(&a.key, 0).is_some());
            pause();
        }
        let store = BasisStore::open_with_cap(&dir, cap).unwrap();
        let order: Vec<BasisKey> = store.keys().into_iter().map(|(k, _)| k).collect();
        assert_eq!(order, [a.key, c.key, b.key]);
        store.put(&d).unwrap();
        assert!(!present(&store, &b));
        assert!(present(&store, &a));
        // A smaller cap at open evicts down to it, oldest first.
        drop(store);
        let store = BasisStore::open_with_cap(&dir, size + size / 2).unwrap();
        assert_eq!(store.keys().into_iter().map(|(k, _)| k).collect::<Vec<_>>(), [d.key]);
        assert!(dir_bytes(&dir) <= size + size / 2);
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn external_files_take_room_from_entries_and_are_never_evicted() {
        let dir = tempdir("external");
        let [a, b] = [1, 2].map(|t| fake(t, 40, 4));
        let size = encode(&a).len() as u64;
        let store = BasisStore::open_with_cap(&dir, 3 * size).unwrap();
        store.put(&a).unwrap();
        pause();
        store.put(&b).unwrap();
        store.reserve_external(size + 1).unwrap();
        assert!(!present(&store, &a) && present(&store, &b));
        assert!(matches!(store.reserve_external(2 * size), Err(StoreError::Full { .. })));
        assert!(present(&store, &b), "a refused claim evicts nothing it cannot use");
        store.reserve_external(size).unwrap();
        assert!(!present(&store, &b));
        assert!(matches!(store.put(&a), Err(StoreError::Full { .. })));
        store.release_external(2 * size + 1);
        assert!(store.put(&a).unwrap());
        store.adopt_external(3 * size);
        assert!(!present(&store, &a), "adopted files evict entries");
        assert_eq!(store.usage().used(), 3 * size);
        let _ = fs::remove_dir_all(&dir);
    }

    #[cfg(unix)]
    #[test]
    fn files_are_private_to_their_owner() {
        use std::os::unix::fs::PermissionsExt;
        let parent = tempdir("mode");
        let dir = parent.join("store");
        let store = BasisStore::open_with_cap(&dir, 1 << 20).unwrap();
        let b = fake(9, 30, 3);
        store.put(&b).unwrap();
        let mode = |p: &Path| fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&store.path_of(&b.key)), 0o600);
        assert_eq!(mode(&dir), 0o700);
        assert_eq!(mode(&parent), 0o700);
        let _ = fs::remove_dir_all(&parent);
    }
}
