//! Helpers shared by the integration tests.

use std::path::PathBuf;

/// The shared research-data folder: `$CFM_DATA_DIR`, by default `../shared/data` relative to
/// the crate root. Tests that need it print a skip reason and return when it is absent.
pub fn data_dir() -> PathBuf {
    match std::env::var_os("CFM_DATA_DIR") {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data"),
    }
}

pub mod server;
