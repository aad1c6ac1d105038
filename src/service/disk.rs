//! The persistent second cache tier: [`crate::spectral::store::BasisStore`] behind the in-memory
//! cache (`--cache-dir DIR` / `CFM_CACHE_DIR`).
//!
//! Loads and saves run on a compute worker (blocking file I/O is fine there). A corrupt or
//! truncated file is deleted by the store and reported as absent, so the basis is recomputed
//! and the file replaced; a failed write is logged and does not fail the request. The
//! directory is capped (`--cache-dir-bytes`): the least recently used bases are deleted to
//! make room, and a basis larger than what the cap leaves beside the stored meshes (which are
//! kept in `DIR/meshes/`, see `store`) is not written.

use crate::spectral::SpectralBasis;
use crate::spectral::laplacian::BasisKey;
use crate::spectral::store::{BasisStore, StoreError};

use super::cache::BasisTier;

impl BasisTier for BasisStore {
    fn load(&self, key: &BasisKey, k: usize) -> Option<SpectralBasis> {
        let path = self.path_of(key);
        let found = self.get(key, k);
        if found.is_none() && path.exists() {
            // Present but with fewer pairs than asked: recomputed and replaced by `save`.
            tracing::debug!(target: "cfm::cache", path = %path.display(), k, "disk entry too small");
        }
        found
    }

    fn keys(&self) -> Vec<(BasisKey, u64)> {
        BasisStore::keys(self)
    }

    fn save(&self, basis: &SpectralBasis) {
        match self.put(basis) {
            Ok(true) => {
                tracing::debug!(target: "cfm::cache", mesh = %basis.key.mesh, k = basis.k(), "basis written to disk")
            }
            Ok(false) => {}
            Err(e @ (StoreError::TooLarge { .. } | StoreError::Full { .. })) => {
                tracing::info!(target: "cfm::cache", mesh = %basis.key.mesh, k = basis.k(), reason = %e, "basis not written to disk")
            }
            Err(e) => {
                tracing::warn!(target: "cfm::cache", error = %e, "cannot write basis to disk")
            }
        }
    }
}
