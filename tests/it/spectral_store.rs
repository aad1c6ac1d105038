//! The on-disk eigenbasis store: exact round trip, prefix reads, and that no damaged,
//! truncated, misplaced or half-written file is ever served.

use cfm::mesh::{MeshOptions, TriMesh};
use cfm::spectral::laplacian::{Laplacian, LaplacianOptions};
use cfm::spectral::store::{BasisStore, StoreError, decode, encode};
use cfm::spectral::{EigenOptions, SpectralBasis, eigenbasis};

fn basis(subdiv: u32, k: usize) -> SpectralBasis {
    let (v, f) = cfm::mesh::synthetic::icosphere(subdiv);
    let mesh = TriMesh::try_new(v, f, &MeshOptions::default()).unwrap();
    let lap = Laplacian::new(&mesh, &LaplacianOptions::default()).unwrap();
    eigenbasis(&lap, &EigenOptions { k, ..Default::default() }, None).unwrap()
}

fn tempdir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("cfm-store-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn assert_same(a: &SpectralBasis, b: &SpectralBasis) {
    assert_eq!(a.key, b.key);
    assert_eq!(a.n_components, b.n_components);
    assert_eq!(a.mass, b.mass);
    assert_eq!(a.eigenvalues.len(), b.eigenvalues.len());
    for (x, y) in a.eigenvalues.iter().zip(&b.eigenvalues) {
        assert_eq!(x.to_bits(), y.to_bits());
    }
    assert_eq!(a.eigenvectors.shape(), b.eigenvectors.shape());
    for j in 0..a.eigenvectors.ncols() {
        for i in 0..a.eigenvectors.nrows() {
            assert_eq!(a.eigenvectors[(i, j)].to_bits(), b.eigenvectors[(i, j)].to_bits());
        }
    }
    assert_eq!(a.report.solver, b.report.solver);
    assert_eq!(a.report.max_relative_residual, b.report.max_relative_residual);
}

#[test]
fn round_trip_is_bit_exact_and_prefixes_are_served() {
    let dir = tempdir("roundtrip");
    let store = BasisStore::open(&dir).unwrap();
    let b = basis(2, 12);
    assert!(store.get(&b.key, 12).is_none());
    assert!(store.put(&b).unwrap());
    let back = store.get(&b.key, 12).expect("stored entry");
    assert_same(&b, &back);
    // A smaller request gets the prefix; a larger one is a miss.
    assert_same(&b.truncated(5), &store.get(&b.key, 5).unwrap());
    assert!(store.get(&b.key, 13).is_none());
    // A smaller basis never replaces a larger entry; a larger one does.
    assert!(!store.put(&b.truncated(4)).unwrap());
    assert_eq!(store.get(&b.key, 1).unwrap().k(), 1);
    assert_eq!(store.read(&b.key).unwrap().unwrap().k(), 12);
    let bigger = basis(2, 20);
    assert!(store.put(&bigger).unwrap());
    assert_eq!(store.read(&b.key).unwrap().unwrap().k(), 20);
    // Reopening the directory (a restart) serves the same bytes.
    drop(store);
    let store = BasisStore::open(&dir).unwrap();
    assert_same(&bigger, &store.get(&b.key, 20).unwrap());
    store.remove(&b.key).unwrap();
    assert!(store.get(&b.key, 1).is_none());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn every_single_byte_corruption_and_truncation_is_rejected() {
    let b = basis(1, 6);
    let bytes = encode(&b);
    assert!(decode(&bytes, &b.key).is_ok());
    // Flip one bit at a spread of positions covering header, data and checksum.
    let step = (bytes.len() / 97).max(1);
    for pos in (0..bytes.len()).step_by(step).chain([bytes.len() - 1]) {
        let mut bad = bytes.clone();
        bad[pos] ^= 0x10;
        assert!(decode(&bad, &b.key).is_err(), "flip at {pos} accepted");
    }
    for len in [0, 7, 8, 40, bytes.len() / 2, bytes.len() - 33, bytes.len() - 1] {
        assert!(decode(&bytes[..len], &b.key).is_err(), "truncation to {len} accepted");
    }
    let mut longer = bytes.clone();
    longer.push(0);
    assert!(decode(&longer, &b.key).is_err());
}

#[test]
fn corrupt_and_misplaced_entries_are_dropped_never_served() {
    let dir = tempdir("corrupt");
    let store = BasisStore::open(&dir).unwrap();
    let b = basis(1, 6);
    store.put(&b).unwrap();
    let path = store.path_of(&b.key);
    // Truncate the entry as a crash of a non-atomic writer would.
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    assert!(matches!(store.read(&b.key), Err(StoreError::Corrupt { .. })));
    assert!(store.get(&b.key, 6).is_none());
    assert!(!path.exists(), "corrupt entry must be deleted");
    // Recomputed and replaced.
    assert!(store.put(&b).unwrap());
    assert_same(&b, &store.get(&b.key, 6).unwrap());

    // Another mesh's valid file copied under this key's name is rejected.
    let other = basis(2, 6);
    assert_ne!(other.key, b.key);
    std::fs::write(&path, encode(&other)).unwrap();
    assert!(store.get(&b.key, 6).is_none());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn leftover_temporary_files_are_ignored_and_cleaned() {
    let dir = tempdir("tmp");
    std::fs::create_dir_all(&dir).unwrap();
    let b = basis(1, 6);
    // A write killed before its rename leaves only a temporary file.
    let store = BasisStore::open(&dir).unwrap();
    let entry = store.path_of(&b.key);
    let tmp = dir.join(format!(".{}.999.0.tmp", entry.file_name().unwrap().to_str().unwrap()));
    std::fs::write(&tmp, &encode(&b)[..100]).unwrap();
    assert!(store.get(&b.key, 6).is_none());
    drop(store);
    let store = BasisStore::open(&dir).unwrap();
    assert!(!tmp.exists());
    assert!(store.get(&b.key, 6).is_none());
    let _ = std::fs::remove_dir_all(&dir);
}
