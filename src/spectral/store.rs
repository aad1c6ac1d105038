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

use std::fs;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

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
}

/// A directory of eigenbasis files (see the module docs).
#[derive(Debug)]
pub struct BasisStore {
    dir: PathBuf,
    counter: AtomicU64,
}

impl BasisStore {
    /// Opens (creating if needed) the store in `dir` and removes leftover temporary files of
    /// interrupted writes.
    pub fn open(dir: impl Into<PathBuf>) -> Result<Self, StoreError> {
        let dir = dir.into();
        fs::create_dir_all(&dir).map_err(|source| io("create", &dir, source))?;
        let entries = fs::read_dir(&dir).map_err(|source| io("list", &dir, source))?;
        for entry in entries.flatten() {
            let path = entry.path();
            if path.extension().is_some_and(|e| e == "tmp") {
                let _ = fs::remove_file(&path);
            }
        }
        Ok(Self { dir, counter: AtomicU64::new(0) })
    }

    /// The keys of the entries present, most recently written first, with their file sizes.
    /// Files whose names are not entry names are skipped (nothing is read or verified here).
    pub fn keys(&self) -> Vec<(BasisKey, u64)> {
        let Ok(entries) = fs::read_dir(&self.dir) else { return Vec::new() };
        let mut found: Vec<(BasisKey, u64, std::time::SystemTime)> = entries
            .flatten()
            .filter_map(|e| {
                let name = e.file_name().into_string().ok()?;
                let key = key_of_name(&name)?;
                let meta = e.metadata().ok()?;
                Some((key, meta.len(), meta.modified().unwrap_or(std::time::UNIX_EPOCH)))
            })
            .collect();
        found.sort_by_key(|e| std::cmp::Reverse(e.2));
        found.into_iter().map(|(k, len, _)| (k, len)).collect()
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Path of the entry of `key`.
    pub fn path_of(&self, key: &BasisKey) -> PathBuf {
        let mass = match key.mass {
            MassKind::Lumped => "lumped",
            MassKind::Voronoi => "voronoi",
        };
        self.dir.join(format!("{}-{}-{}.basis", key.mesh, mass, u8::from(key.mollify)))
    }

    /// Reads and verifies the entry of `key`: `Ok(None)` if there is none, an error if it is
    /// unreadable or fails verification (the file is left in place).
    pub fn read(&self, key: &BasisKey) -> Result<Option<SpectralBasis>, StoreError> {
        let path = self.path_of(key);
        let file = match fs::File::open(&path) {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => return Err(io("open", &path, source)),
        };
        let len = file.metadata().map_err(|source| io("stat", &path, source))?.len();
        // A small buffer for the header fields; the large column reads bypass it.
        let src = std::io::BufReader::with_capacity(8 * 1024, file);
        decode_from(src, len, key).map(Some).map_err(|reason| StoreError::Corrupt { path, reason })
    }

    /// The stored basis of `key` with at least `k` pairs, truncated to `k`. A corrupt entry
    /// is deleted and reported as absent (the caller recomputes and [`put`](Self::put)s).
    /// Also absent: an entry with fewer than `k` pairs. `k = 0` asks for every stored pair.
    pub fn get(&self, key: &BasisKey, k: usize) -> Option<SpectralBasis> {
        match self.read(key) {
            Ok(Some(b)) if b.k() >= k => {
                Some(if k == 0 || b.k() == k { b } else { b.truncated(k) })
            }
            Ok(_) => None,
            Err(StoreError::Corrupt { path, .. }) => {
                let _ = fs::remove_file(path);
                None
            }
            Err(_) => None,
        }
    }

    /// Stores `basis` under its key unless a valid entry with at least as many pairs exists.
    /// Atomic: temporary file, `fsync`, rename (module docs). Returns whether it wrote.
    pub fn put(&self, basis: &SpectralBasis) -> Result<bool, StoreError> {
        if let Ok(Some(old)) = self.read(&basis.key) {
            if old.k() >= basis.k() {
                return Ok(false);
            }
        }
        let path = self.path_of(&basis.key);
        let n = self.counter.fetch_add(1, Ordering::Relaxed);
        let tmp = self.dir.join(format!(
            ".{}.{}.{}.tmp",
            path.file_name().and_then(|s| s.to_str()).unwrap_or("entry"),
            std::process::id(),
            n
        ));
        let bytes = encode(basis);
        let result = (|| {
            let mut f = fs::File::create(&tmp).map_err(|source| io("create", &tmp, source))?;
            f.write_all(&bytes).map_err(|source| io("write", &tmp, source))?;
            f.sync_all().map_err(|source| io("sync", &tmp, source))?;
            drop(f);
            fs::rename(&tmp, &path).map_err(|source| io("rename", &tmp, source))?;
            // Make the rename itself durable.
            if let Ok(d) = fs::File::open(&self.dir) {
                let _ = d.sync_all();
            }
            Ok(true)
        })();
        if result.is_err() {
            let _ = fs::remove_file(&tmp);
        }
        result
    }

    /// Deletes the entry of `key` if present.
    pub fn remove(&self, key: &BasisKey) -> Result<(), StoreError> {
        let path = self.path_of(key);
        match fs::remove_file(&path) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
            Err(source) => Err(io("remove", &path, source)),
        }
    }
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
