//! Helpers shared by the integration tests.

use std::path::PathBuf;

/// The shared research-data folder: `$CFM_DATA_DIR`, by default `../shared/data` relative to
/// the crate root. Tests reach it through [`data_dir_or_skip`] / [`data_file_or_skip`].
fn data_dir() -> PathBuf {
    match std::env::var_os("CFM_DATA_DIR") {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data"),
    }
}

/// Whether `CFM_REQUIRE_DATA=1` is set (CI sets it when the data folder is present): then a
/// test that cannot find its data fails instead of skipping.
fn data_required() -> bool {
    std::env::var("CFM_REQUIRE_DATA").is_ok_and(|v| v == "1")
}

/// Skips (prints `SKIPPED <test>: <why>` and returns `None`), or panics under
/// `CFM_REQUIRE_DATA=1`.
fn skip<T>(test: &str, why: String) -> Option<T> {
    if data_required() {
        panic!("{test}: {why}, and CFM_REQUIRE_DATA=1 requires it");
    }
    println!("SKIPPED {test}: {why}");
    None
}

/// The research data folder for the data-dependent test `test`, or `None` after printing
/// `SKIPPED <test>: research data folder <path> not found (set CFM_DATA_DIR)` when it is
/// absent. Panics instead when `CFM_REQUIRE_DATA=1`.
pub fn data_dir_or_skip(test: &str) -> Option<PathBuf> {
    let dir = data_dir();
    if dir.is_dir() {
        Some(dir)
    } else {
        skip(test, format!("research data folder {} not found (set CFM_DATA_DIR)", dir.display()))
    }
}

/// The file `relative` of the research data folder for the test `test`, or `None` after
/// printing why it was skipped (no folder, or no such file in it). Panics instead when
/// `CFM_REQUIRE_DATA=1`.
pub fn data_file_or_skip(test: &str, relative: &str) -> Option<PathBuf> {
    let path = data_dir_or_skip(test)?.join(relative);
    if path.is_file() {
        Some(path)
    } else {
        skip(test, format!("{} not found in the research data folder", path.display()))
    }
}

pub mod cluster;
pub mod server;
