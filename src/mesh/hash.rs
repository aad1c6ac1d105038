//! Content hash of a mesh (BLAKE3 over a canonical byte encoding).

use std::fmt;
use std::str::FromStr;

use super::{MeshError, TriMesh};

/// Domain tag hashed first; bump the version when the encoding changes.
const DOMAIN: &[u8] = b"cfm-mesh-v1";

/// Content id of a mesh: BLAKE3 of the canonical encoding (see [`TriMesh::content_hash`]).
/// Displays (and parses from) 64 lower-case hex digits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct MeshId(pub [u8; 32]);

impl MeshId {
    /// The 32 hash bytes.
    pub fn as_bytes(&self) -> &[u8; 32] {
        &self.0
    }

    /// 64 lower-case hex digits.
    pub fn to_hex(&self) -> String {
        self.to_string()
    }
}

impl fmt::Display for MeshId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for b in self.0 {
            write!(f, "{b:02x}")?;
        }
        Ok(())
    }
}

impl FromStr for MeshId {
    type Err = MeshError;

    /// Parses 64 hex digits (either case).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || MeshError::InvalidMeshId { found: s.chars().take(80).collect() };
        let bytes = s.as_bytes();
        if bytes.len() != 64 {
            return Err(bad());
        }
        let mut out = [0u8; 32];
        for (o, pair) in out.iter_mut().zip(bytes.chunks_exact(2)) {
            let digit = |c: u8| (c as char).to_digit(16).ok_or_else(bad);
            let (hi, lo) = match pair {
                [h, l] => (digit(*h)?, digit(*l)?),
                _ => return Err(bad()),
            };
            *o = (hi * 16 + lo) as u8;
        }
        Ok(MeshId(out))
    }
}

impl TriMesh {
    /// Content id: BLAKE3 of `b"cfm-mesh-v1"`, `n_vertices` and `n_faces` as u64 LE, every
    /// coordinate (x, y, z per vertex, in order) as f64 LE bits with `-0.0` written as
    /// `0.0`, then every face index (three per face, in order) as u32 LE.
    ///
    /// Equal numbers give equal ids whatever the file format they came from.
    pub fn content_hash(&self) -> MeshId {
        let mut h = blake3::Hasher::new();
        h.update(DOMAIN);
        h.update(&(self.n_vertices() as u64).to_le_bytes());
        h.update(&(self.n_faces() as u64).to_le_bytes());
        let mut buf: Vec<u8> = Vec::with_capacity(8192);
        for p in self.vertices() {
            for &c in p {
                let c = if c == 0.0 { 0.0f64 } else { c };
                buf.extend_from_slice(&c.to_le_bytes());
            }
            if buf.len() >= 8000 {
                h.update(&buf);
                buf.clear();
            }
        }
        for t in self.faces() {
            for &i in t {
                buf.extend_from_slice(&i.to_le_bytes());
            }
            if buf.len() >= 8000 {
                h.update(&buf);
                buf.clear();
            }
        }
        h.update(&buf);
        MeshId(*h.finalize().as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hex_round_trip() {
        let id = MeshId([0xab; 32]);
        let s = id.to_hex();
        assert_eq!(s.len(), 64);
        assert_eq!(s.parse::<MeshId>(), Ok(id));
        assert_eq!(s.to_uppercase().parse::<MeshId>(), Ok(id));
        assert!("abc".parse::<MeshId>().is_err());
        assert!("zz".repeat(32).parse::<MeshId>().is_err());
    }
}
