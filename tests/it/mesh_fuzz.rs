//! Robustness (fuzz / property) tests: `parse` must never panic, whatever the bytes.
//!
//! Four strategies: arbitrary bytes, mutated valid files (bit flips, truncations, inserted
//! tokens, deleted and duplicated ranges, numbers replaced by random ones), OFF headers with
//! random counts, and PLY headers with random counts, types and bodies. Every generated
//! input is parsed four times: with each format hint and with sniffing (`None`), with the
//! default options or small limits. Accepted meshes must pass `TriMesh::try_new` again.
//!
//! The number of cases per strategy comes from `CFM_FUZZ_CASES` (default 2000, so CI stays
//! fast; the PLY-header strategy feeds two inputs per case). Local run recorded when this
//! module was written: `CFM_FUZZ_CASES=200000 cargo test --test mesh_fuzz` = 1,000,000
//! generated inputs (200k arbitrary, 200k mutated, 200k OFF headers, 400k PLY headers),
//! 4,000,000 `parse` calls, about 20 s, no panic.

use cfm::mesh::{Format, MeshOptions, TriMesh, parse};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Number of accepted `parse` calls (shows the strategies reach the end of the parsers).
static ACCEPTED: AtomicUsize = AtomicUsize::new(0);

fn cases() -> u32 {
    std::env::var("CFM_FUZZ_CASES").ok().and_then(|s| s.parse().ok()).unwrap_or(2000)
}

fn small_opts() -> MeshOptions {
    MeshOptions { max_vertices: 64, max_faces: 64, max_bytes: 4096, ..MeshOptions::default() }
}

/// Parses with every hint; checks accepted meshes again.
fn feed(bytes: &[u8], small: bool) {
    let opts = if small { small_opts() } else { MeshOptions::default() };
    for hint in [None, Some(Format::Off), Some(Format::Ply), Some(Format::Obj)] {
        if let Ok(m) = parse(bytes, hint, &opts) {
            ACCEPTED.fetch_add(1, Ordering::Relaxed);
            let again = TriMesh::try_new(m.vertices().to_vec(), m.faces().to_vec(), &opts);
            assert_eq!(again.as_ref(), Ok(&m), "accepted mesh fails validation");
            let t = m.topology();
            assert_eq!(t.component_of_vertex.len(), m.n_vertices());
            let _ = m.content_hash();
        }
    }
}

/// Runs `cases()` cases; each case feeds `inputs_per_case` inputs to [`feed`].
fn run<S: Strategy>(name: &str, inputs_per_case: u32, strategy: S, test: impl Fn(S::Value)) {
    let n = cases();
    let mut runner =
        TestRunner::new(Config { cases: n, failure_persistence: None, ..Config::default() });
    let result = runner.run(&strategy, |v| {
        test(v);
        Ok(())
    });
    if let Err(e) = result {
        panic!("{name}: {e}");
    }
    let inputs = n * inputs_per_case;
    eprintln!(
        "{name}: {n} cases, {inputs} inputs, {} parse calls ({} accepted so far, all tests)",
        4 * inputs,
        ACCEPTED.load(Ordering::Relaxed)
    );
}

const SEEDS: &[&[u8]] = &[
    b"OFF\n4 4 6\n0 0 0\n1.5 0 0\n0 -2.25 0\n0 0 0.5\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n",
    b"COFF 5 2 0 # c\r\n0 0 0 1 1 1 1\r\n1 0 0 1 1 1 1\r\n1 1 0 1 1 1 1\r\n0 1 0 1 1 1 1\r\n\
      0.5 0.5 1e0 1 1 1 1\r\n4 0 1 2 3 255 0 0\r\n3 0 1 4 0.5 0.5 0.5\r\n",
    b"ply\nformat ascii 1.0\ncomment x\nelement vertex 3\nproperty float x\nproperty float y\n\
      property double z\nproperty uchar red\nelement face 1\nproperty list uchar int vertex_indices\n\
      end_header\n0 0 0 1\n1 0 0 2\n0 1 0 3\n3 0 1 2\n",
    b"# obj\no a\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvn 0 0 1\nvt 0 0\nf 1/1/1 2/1/1 3/1/1\n\
      g b\nf -4//1 -3//1 -1//1\nf 1 4 3\nf 2 3 4\n",
];

/// Binary PLY seeds (little and big endian) of a single triangle.
fn binary_seed(little: bool) -> Vec<u8> {
    let enc = if little { "binary_little_endian" } else { "binary_big_endian" };
    let mut b = format!(
        "ply\nformat {enc} 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
         property float z\nelement face 1\nproperty list uchar uint vertex_index\n\
         element other 2\nproperty list ushort short junk\nend_header\n"
    )
    .into_bytes();
    let f32b = |v: f32| {
        if little { v.to_le_bytes() } else { v.to_be_bytes() }
    };
    for v in [0.0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0] {
        b.extend(f32b(v));
    }
    b.push(3);
    for i in [0u32, 1, 2] {
        b.extend(if little { i.to_le_bytes() } else { i.to_be_bytes() });
    }
    for _ in 0..2 {
        for v in [1u16, 7] {
            b.extend(if little { v.to_le_bytes() } else { v.to_be_bytes() });
        }
    }
    b
}

const TOKENS: &[&str] = &[
    "-1",
    "0",
    "3",
    "4294967295",
    "4294967296",
    "18446744073709551616",
    "999999999999",
    "1e999",
    "-1e-320",
    "nan",
    "inf",
    "#",
    "\n",
    "\r",
    "\r\n",
    " ",
    "\t",
    "/",
    "//",
    "OFF",
    "BINARY",
    "ply\n",
    "end_header\n",
    "element vertex 4294967295\n",
    "element face 2147483647\n",
    "property list uint uint vertex_indices\n",
    "property list int float vertex_indices\n",
    "property double x\n",
    "format binary_big_endian 1.0\n",
    "f ",
    "v ",
    "f 1 2 3\n",
    "\u{00e9}",
    "\u{0000}",
];

#[derive(Debug, Clone)]
enum Mutation {
    Flip(usize, u8),
    Truncate(usize),
    Insert(usize, usize),
    InsertNumber(usize, i64),
    Delete(usize, usize),
    Duplicate(usize, usize),
    SetByte(usize, u8),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), 0u8..8).prop_map(|(p, b)| Mutation::Flip(p, b)),
        any::<usize>().prop_map(Mutation::Truncate),
        (any::<usize>(), 0..TOKENS.len()).prop_map(|(p, t)| Mutation::Insert(p, t)),
        (any::<usize>(), any::<i64>()).prop_map(|(p, n)| Mutation::InsertNumber(p, n)),
        (any::<usize>(), 0usize..16).prop_map(|(p, n)| Mutation::Delete(p, n)),
        (any::<usize>(), 0usize..64).prop_map(|(p, n)| Mutation::Duplicate(p, n)),
        (any::<usize>(), any::<u8>()).prop_map(|(p, b)| Mutation::SetByte(p, b)),
    ]
}

fn apply(mut b: Vec<u8>, muts: &[Mutation]) -> Vec<u8> {
    for m in muts {
        let len = b.len();
        let at = |p: usize| if len == 0 { 0 } else { p % (len + 1) };
        match *m {
            Mutation::Flip(p, bit) => {
                if len > 0 {
                    b[p % len] ^= 1 << bit;
                }
            }
            Mutation::SetByte(p, v) => {
                if len > 0 {
                    b[p % len] = v;
                }
            }
            Mutation::Truncate(p) => b.truncate(at(p)),
            Mutation::Insert(p, t) => {
                let p = at(p);
                b.splice(p..p, TOKENS[t].bytes());
            }
            Mutation::InsertNumber(p, n) => {
                let p = at(p);
                b.splice(p..p, format!(" {n} ").into_bytes());
            }
            Mutation::Delete(p, n) => {
                let p = at(p);
                let e = (p + n).min(len);
                b.drain(p..e);
            }
            Mutation::Duplicate(p, n) => {
                let p = at(p);
                let e = (p + n).min(len);
                let piece = b[p..e].to_vec();
                b.splice(p..p, piece);
            }
        }
    }
    b
}

#[test]
fn arbitrary_bytes_never_panic() {
    run(
        "arbitrary bytes",
        1,
        (prop::collection::vec(any::<u8>(), 0..600), any::<bool>()),
        |(bytes, small)| feed(&bytes, small),
    );
}

#[test]
fn mutated_valid_files_never_panic() {
    let mut seeds: Vec<Vec<u8>> = SEEDS.iter().map(|s| s.to_vec()).collect();
    seeds.push(binary_seed(true));
    seeds.push(binary_seed(false));
    // The seeds themselves are valid.
    for s in &seeds {
        if let Err(e) = parse(s, None, &MeshOptions::default()) {
            panic!("seed rejected: {e}\n{}", String::from_utf8_lossy(s));
        }
    }
    let n_seeds = seeds.len();
    run(
        "mutated valid files",
        1,
        (0..n_seeds, prop::collection::vec(mutation(), 1..6), any::<bool>()),
        |(seed, muts, small)| feed(&apply(seeds[seed].clone(), &muts), small),
    );
}

#[test]
fn random_off_headers_never_panic() {
    let count = prop_oneof![
        Just("0".to_string()),
        (0u64..10).prop_map(|n| n.to_string()),
        any::<i64>().prop_map(|n| n.to_string()),
        any::<u64>().prop_map(|n| n.to_string()),
    ];
    let line = prop_oneof![
        "[0-9 ]{1,12}",
        "3( [0-9]{1,2}){3}",
        "[0-9]{1,2}( -?[0-9]{1,3}){0,6}",
        "[0-9.eE+-]{1,8} [0-9.eE+-]{1,8} [0-9.eE+-]{1,8}",
        "#.*",
    ];
    run(
        "random off headers",
        1,
        (
            prop::sample::select(vec!["OFF", "COFF", "NOFF", "CNOFF", "STOFF", "OFF\n"]),
            count.clone(),
            count.clone(),
            count,
            prop::collection::vec(line, 0..12),
            any::<bool>(),
        ),
        |(kw, a, b, c, lines, small)| {
            let src = format!("{kw} {a} {b} {c}\n{}", lines.join("\n"));
            feed(src.as_bytes(), small);
        },
    );
}

#[test]
fn random_ply_headers_never_panic() {
    let scalar = prop::sample::select(vec![
        "char", "uchar", "short", "ushort", "int", "uint", "float", "double",
    ]);
    let count = prop_oneof![(0u64..6), any::<u32>().prop_map(u64::from), any::<u64>(),];
    run(
        "random ply headers",
        2,
        (
            prop::sample::select(vec!["ascii", "binary_little_endian", "binary_big_endian"]),
            count.clone(),
            count,
            scalar.clone(),
            scalar.clone(),
            scalar,
            prop::sample::select(vec!["vertex_indices", "vertex_index", "other"]),
            prop::collection::vec(any::<u8>(), 0..200),
            any::<bool>(),
        ),
        |(enc, nv, nf, coord, count_t, index_t, list, body, small)| {
            let mut src = format!(
                "ply\nformat {enc} 1.0\nelement vertex {nv}\nproperty {coord} x\n\
                 property {coord} y\nproperty {coord} z\nelement face {nf}\n\
                 property list {count_t} {index_t} {list}\nend_header\n"
            )
            .into_bytes();
            src.extend_from_slice(&body);
            feed(&src, small);
            // Also with an ascii-looking body of small numbers.
            let text: String = body.iter().map(|b| format!("{} ", b % 5)).collect();
            src.truncate(src.len() - body.len());
            src.extend_from_slice(text.as_bytes());
            feed(&src, small);
        },
    );
}
