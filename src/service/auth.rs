//! API keys and roles (`--api-keys FILE`, `CFM_API_KEYS`).
//!
//! The key file has one key per line, `ROLE KEY`, with `ROLE` one of `read`, `write`,
//! `admin`; blank lines and lines starting with `#` are skipped. Keys are 16 to 256 printable
//! ASCII characters without spaces, each listed once. On unix the server refuses a key file
//! that its group or others may read or write.
//!
//! Clients send `Authorization: Bearer KEY`. Without a key, or with an unknown one, the answer
//! is 401 (with `WWW-Authenticate: Bearer`); a key whose role is too low gets 403:
//!
//! | role | may |
//! |---|---|
//! | `read` | GET meshes, compute on stored meshes (`/spectrum`, `/fmap`, `/cfm`, `/pointmap`, `/match` with ids), `/metrics`, the OpenAPI document |
//! | `write` | also upload (`POST /meshes`, multipart `/match`) and delete the meshes it uploaded |
//! | `admin` | also delete any mesh |
//!
//! `/healthz` and `/readyz` stay open. Without a key file every client may do everything
//! (the server warns at start when it then listens beyond loopback).
//!
//! Only BLAKE3 hashes of the keys are kept; a presented key is hashed and compared with every
//! known hash in constant time (no early exit), and keys are never logged. A key's *owner
//! label* (`key-` and 16 hex digits of its hash) names it in the mesh store.

use std::path::Path;

use axum::extract::{Request, State};
use axum::http::{Method, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use super::AppState;
use super::metrics::Refusal;
use super::problem::Problem;

/// What a key may do, in increasing order of rights.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Role {
    /// Read and compute on stored meshes.
    Read,
    /// Also upload, and delete its own meshes.
    Write,
    /// Also delete any mesh.
    Admin,
}

impl Role {
    /// The role's name in the key file.
    pub fn name(self) -> &'static str {
        match self {
            Role::Read => "read",
            Role::Write => "write",
            Role::Admin => "admin",
        }
    }
}

#[derive(Clone)]
struct Entry {
    hash: blake3::Hash,
    role: Role,
    owner: String,
}

/// The known keys (hashed). Debug output shows only their number.
#[derive(Clone)]
pub struct KeyRing {
    entries: Vec<Entry>,
}

impl std::fmt::Debug for KeyRing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KeyRing").field("keys", &self.entries.len()).finish()
    }
}

/// Who sent a request (a request extension set by [`authorize`]).
#[derive(Debug, Clone)]
pub(crate) struct Caller {
    /// Its role (`Admin` when the server runs without keys).
    pub role: Role,
    /// Its owner label; `None` without keys.
    pub owner: Option<String>,
}

impl KeyRing {
    /// Parses the text of a key file; errors name the line (never the key).
    pub fn parse(text: &str) -> Result<Self, String> {
        let mut entries: Vec<Entry> = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let n = i + 1;
            let mut words = line.split_whitespace();
            let (Some(role), Some(key), None) = (words.next(), words.next(), words.next()) else {
                return Err(format!("line {n}: expected 'ROLE KEY'"));
            };
            let role = match role {
                "read" => Role::Read,
                "write" => Role::Write,
                "admin" => Role::Admin,
                _ => return Err(format!("line {n}: the role must be read, write or admin")),
            };
            if !(16..=256).contains(&key.len()) || !key.bytes().all(|b| b.is_ascii_graphic()) {
                return Err(format!(
                    "line {n}: a key must be 16 to 256 printable ASCII characters without spaces"
                ));
            }
            let hash = blake3::hash(key.as_bytes());
            if entries.iter().any(|e| e.hash == hash) {
                return Err(format!("line {n}: this key is already listed"));
            }
            let owner = format!("key-{}", &hash.to_hex()[..16]);
            entries.push(Entry { hash, role, owner });
        }
        if entries.is_empty() {
            return Err("the key file lists no key".into());
        }
        Ok(Self { entries })
    }

    /// Reads and parses a key file, refusing one that its group or others may read or write.
    pub fn from_file(path: &Path) -> Result<Self, String> {
        let meta = std::fs::metadata(path).map_err(|e| format!("{}: {e}", path.display()))?;
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = meta.permissions().mode();
            if mode & 0o077 != 0 {
                return Err(format!(
                    "{}: the key file may be read or written by others (mode {:o}); chmod 600 it",
                    path.display(),
                    mode & 0o777
                ));
            }
        }
        #[cfg(not(unix))]
        let _ = meta;
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        Self::parse(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Keys known.
    pub fn len(&self) -> usize {
        self.entries.len()
    }
    /// Whether no key is known (never true for a parsed file).
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The role and owner label of `key`, comparing its hash with every entry in constant
    /// time.
    fn lookup(&self, key: &str) -> Option<(Role, &str)> {
        let hash = blake3::hash(key.as_bytes());
        let mut found = None;
        for e in &self.entries {
            // blake3::Hash's equality is constant-time; every entry is compared.
            if e.hash == hash {
                found = Some((e.role, e.owner.as_str()));
            }
        }
        found
    }
}

/// The role a request needs: `write` to upload (`POST /meshes`, multipart `/match`) and to
/// delete, `read` for everything else.
fn needed(req: &Request) -> (Role, &'static str) {
    let path = req.uri().path();
    if req.method() == Method::DELETE {
        return (Role::Write, "delete meshes");
    }
    if req.method() == Method::POST && path == "/meshes" {
        return (Role::Write, "upload meshes");
    }
    if req.method() == Method::POST && path == "/match" {
        let multipart = req
            .headers()
            .get(header::CONTENT_TYPE)
            .and_then(|v| v.to_str().ok())
            .is_some_and(|ct| ct.trim_start().to_ascii_lowercase().starts_with("multipart/"));
        if multipart {
            return (Role::Write, "upload meshes to /match");
        }
    }
    (Role::Read, "use this route")
}

/// Authentication and the role check (module docs); the probes pass untouched.
pub(crate) async fn authorize(
    State(state): State<std::sync::Arc<AppState>>,
    mut req: Request,
    next: Next,
) -> Response {
    let path = req.uri().path();
    if path == "/healthz" || path == "/readyz" || super::routes::viewer::is_viewer_path(path) {
        return next.run(req).await;
    }
    let Some(keys) = &state.config.keys else {
        req.extensions_mut().insert(Caller { role: Role::Admin, owner: None });
        return next.run(req).await;
    };
    let presented = req
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split_once(' '))
        .filter(|(scheme, _)| scheme.eq_ignore_ascii_case("bearer"))
        .map(|(_, key)| key.trim());
    let Some(presented) = presented else {
        state.metrics.refuse(Refusal::Unauthorized);
        return Problem::unauthorized(
            "this server needs an API key: send Authorization: Bearer KEY",
        )
        .into_response();
    };
    let Some((role, owner)) = keys.lookup(presented) else {
        state.metrics.refuse(Refusal::Unauthorized);
        return Problem::unauthorized("the API key is not known to this server").into_response();
    };
    let (need, what) = needed(&req);
    if role < need {
        state.metrics.refuse(Refusal::Forbidden);
        return Problem::forbidden(format!(
            "a '{}' key may not {what}: that needs a '{}' key",
            role.name(),
            need.name()
        ))
        .into_response();
    }
    req.extensions_mut().insert(Caller { role, owner: Some(owner.to_owned()) });
    next.run(req).await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_files_parse_and_refuse_what_is_wrong() {
        let ring = KeyRing::parse(
            "# comment\nread  rrrrrrrrrrrrrrrr\n\nwrite wwwwwwwwwwwwwwww\nadmin aaaaaaaaaaaaaaaa\n",
        )
        .unwrap();
        assert_eq!(ring.len(), 3);
        assert_eq!(ring.lookup("rrrrrrrrrrrrrrrr").unwrap().0, Role::Read);
        assert_eq!(ring.lookup("wwwwwwwwwwwwwwww").unwrap().0, Role::Write);
        assert_eq!(ring.lookup("aaaaaaaaaaaaaaaa").unwrap().0, Role::Admin);
        assert!(ring.lookup("rrrrrrrrrrrrrrrx").is_none());
        let owner = ring.lookup("wwwwwwwwwwwwwwww").unwrap().1;
        assert!(owner.starts_with("key-") && owner.len() == 20 && !owner.contains("wwww"));
        for (text, needle) in [
            ("read short", "line 1: a key must be"),
            ("boss aaaaaaaaaaaaaaaa", "line 1: the role"),
            ("read aaaaaaaaaaaaaaaa extra", "line 1: expected"),
            ("read aaaaaaaaaaaaaaaa\nadmin aaaaaaaaaaaaaaaa", "line 2: this key is already"),
            ("# nothing\n", "no key"),
        ] {
            let e = KeyRing::parse(text).unwrap_err();
            assert!(e.contains(needle), "{text:?}: {e}");
            assert!(!e.contains("aaaaaaaaaaaaaaaa"), "the error shows the key: {e}");
        }
        assert!(!format!("{ring:?}").contains("rrrr"));
    }

    #[cfg(unix)]
    #[test]
    fn key_files_readable_by_others_are_refused() {
        use std::os::unix::fs::PermissionsExt;
        let dir = std::env::temp_dir().join(format!("cfm-keys-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("keys");
        std::fs::write(&path, "admin aaaaaaaaaaaaaaaa\n").unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = KeyRing::from_file(&path).unwrap_err();
        assert!(e.contains("chmod 600"), "{e}");
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
        assert_eq!(KeyRing::from_file(&path).unwrap().len(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
