//! Feature tests of the OFF, PLY and OBJ readers.

use cfm::mesh::{Format, MeshError, MeshId, MeshOptions, TriMesh, parse, read};

fn opts() -> MeshOptions {
    MeshOptions::default()
}

fn ok(src: &[u8], f: Option<Format>) -> TriMesh {
    match parse(src, f, &opts()) {
        Ok(m) => m,
        Err(e) => panic!("{e}\n--- input ---\n{}", String::from_utf8_lossy(src)),
    }
}

/// The reference tetrahedron used for cross-format checks.
const TET_V: [[f64; 3]; 4] = [[0.0, 0.0, 0.0], [1.5, 0.0, 0.0], [0.0, -2.25, 0.0], [0.0, 0.0, 0.5]];
const TET_F: [[u32; 3]; 4] = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]];

fn tet() -> TriMesh {
    TriMesh::try_new(TET_V.to_vec(), TET_F.to_vec(), &opts()).expect("tet")
}

const TET_OFF: &str =
    "OFF\n4 4 6\n0 0 0\n1.5 0 0\n0 -2.25 0\n0 0 0.5\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n";

fn assert_tet(m: &TriMesh) {
    assert_eq!(m.vertices(), &TET_V);
    assert_eq!(m.faces(), &TET_F);
}

// ---------------------------------------------------------------- OFF

#[test]
fn off_plain() {
    assert_tet(&ok(TET_OFF.as_bytes(), Some(Format::Off)));
    assert_tet(&ok(TET_OFF.as_bytes(), None));
}

#[test]
fn off_header_variants_and_counts_on_header_line() {
    for kw in ["OFF", "COFF", "NOFF", "CNOFF"] {
        let body = TET_OFF.replacen("OFF\n4 4 6\n", "", 1);
        // Per-vertex colour / normal numbers after xyz are ignored.
        let body = body
            .lines()
            .map(|l| {
                if l.split_whitespace().count() == 3 {
                    format!("{l} 0.1 0.2 0.3 1")
                } else {
                    l.to_string()
                }
            })
            .collect::<Vec<_>>()
            .join("\n");
        let same_line = format!("{kw} 4 4 0\n{body}\n");
        assert_tet(&ok(same_line.as_bytes(), None));
        let next_line = format!("{kw}\n# counts follow\n\n4 4 0\n{body}\n");
        assert_tet(&ok(next_line.as_bytes(), None));
    }
}

#[test]
fn off_two_counts_and_edge_count() {
    let two = TET_OFF.replace("4 4 6", "4 4");
    assert_tet(&ok(two.as_bytes(), None));
    let zero = TET_OFF.replace("4 4 6", "4 4 0");
    assert_tet(&ok(zero.as_bytes(), None));
}

#[test]
fn off_comments_tabs_sci_trailing_spaces_crlf() {
    let src = "# leading comment\r\n\
               OFF # header comment\r\n\
               \t4\t4\t6  \r\n\
               # a comment between\r\n\
               \r\n\
               0 0 0   \r\n\
               1.5e0\t0.0E+00 -0e-3 # trailing comment\r\n\
               \t 0 -2.25 0\r\n\
               0.0 0.0 5E-1 \r\n\
               3 0 2 1 \r\n\
               3\t0 1 3\r\n\
               # between faces\r\n\
               3 0 3 2   \r\n\
               3 1 2 3";
    let m = ok(src.as_bytes(), None);
    assert_eq!(m.faces(), &TET_F);
    assert_eq!(m.vertices()[1], [1.5, 0.0, -0.0]);
    assert_eq!(m.content_hash(), tet().content_hash(), "-0.0 hashes as 0.0");
}

#[test]
fn off_scientific_notation_values() {
    let src = "OFF\n3 1 0\n1.5e-3 -2E+01 0\n1 0 0\n0 1 0.25e1\n3 0 1 2\n";
    let m = ok(src.as_bytes(), None);
    assert_eq!(m.vertices()[0], [1.5e-3, -20.0, 0.0]);
    assert_eq!(m.vertices()[2], [0.0, 1.0, 2.5]);
}

#[test]
fn off_polygons_and_face_colours() {
    // A cube of 6 quads, with int and float colours after the indices.
    let src = "OFF\n8 6 12\n\
        0 0 0\n1 0 0\n1 1 0\n0 1 0\n0 0 1\n1 0 1\n1 1 1\n0 1 1\n\
        4 0 3 2 1 255 0 0\n\
        4 4 5 6 7 0.5 0.5 0.5 1.0\n\
        4 0 1 5 4\n\
        4 1 2 6 5 1 2\n\
        4 2 3 7 6\n\
        4 3 0 4 7 0 0 0 255\n";
    let m = ok(src.as_bytes(), None);
    assert_eq!(m.n_faces(), 12);
    assert_eq!(&m.faces()[..2], &[[0, 3, 2], [0, 2, 1]]);
    let t = m.topology();
    assert_eq!((t.n_edges, t.n_boundary_edges, t.n_components), (18, 0, 1));
    assert!((m.total_area() - 6.0).abs() < 1e-12);
    // Pentagon fan.
    let src = "OFF\n5 1 0\n0 0 0\n2 0 0\n3 1 0\n1 2 0\n-1 1 0\n5 0 1 2 3 4\n";
    let m = ok(src.as_bytes(), None);
    assert_eq!(m.faces(), &[[0, 1, 2], [0, 2, 3], [0, 3, 4]]);
}

#[test]
fn off_errors_name_input_face_of_polygon() {
    // Face 1 is a quad; face 2 (a triangle) duplicates the second fan triangle of face 1.
    let src = "OFF\n5 3 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n0 0 1\n4 0 1 2 3\n3 0 1 4\n3 3 2 0\n";
    let e = parse(src.as_bytes(), None, &opts()).unwrap_err();
    assert_eq!(e, MeshError::DuplicateFace { face: 2, first: 0 });
}

// ---------------------------------------------------------------- PLY

fn ply_ascii(count_t: &str, index_t: &str, list_name: &str, coord_t: &str) -> String {
    let mut s = format!(
        "ply\nformat ascii 1.0\ncomment made by hand\nelement vertex 4\n\
         property {coord_t} x\nproperty {coord_t} y\nproperty {coord_t} z\n\
         property uchar red\nproperty float confidence\n\
         element face 4\nproperty list {count_t} {index_t} {list_name}\nproperty uchar flags\n\
         element edge 1\nproperty int vertex1\nproperty int vertex2\nend_header\n"
    );
    for p in TET_V {
        s += &format!("{} {} {} 200 0.5\n", p[0], p[1], p[2]);
    }
    for f in TET_F {
        s += &format!("3 {} {} {} 7\n", f[0], f[1], f[2]);
    }
    s += "0 1\n";
    s
}

#[test]
fn ply_ascii_variants() {
    for (count_t, index_t) in [
        ("uchar", "int"),
        ("uchar", "uint"),
        ("int", "int"),
        ("uint", "uint"),
        ("uint8", "int32"),
        ("ushort", "ushort"),
    ] {
        for list in ["vertex_indices", "vertex_index"] {
            for coord in ["float", "double"] {
                let src = ply_ascii(count_t, index_t, list, coord);
                assert_tet(&ok(src.as_bytes(), None));
                assert_tet(&ok(src.as_bytes(), Some(Format::Ply)));
            }
        }
    }
}

#[derive(Clone, Copy)]
enum Endian {
    Little,
    Big,
}

/// Hand-written binary PLY of the tetrahedron with extra properties and an extra element.
fn ply_binary(endian: Endian, double: bool, count_t: &str, index_t: &str, list: &str) -> Vec<u8> {
    let enc = match endian {
        Endian::Little => "binary_little_endian",
        Endian::Big => "binary_big_endian",
    };
    let coord = if double { "double" } else { "float" };
    let header = format!(
        "ply\nformat {enc} 1.0\nelement vertex 4\nproperty {coord} x\nproperty {coord} y\n\
         property {coord} z\nproperty uchar red\nproperty short s\n\
         element face 4\nproperty uchar flags\nproperty list {count_t} {index_t} {list}\n\
         element material 1\nproperty float shine\nproperty list uchar uchar name\nend_header\n"
    );
    let mut b = header.into_bytes();
    macro_rules! put {
        ($v:expr) => {
            match endian {
                Endian::Little => b.extend_from_slice(&$v.to_le_bytes()),
                Endian::Big => b.extend_from_slice(&$v.to_be_bytes()),
            }
        };
    }
    let put_int = |b: &mut Vec<u8>, t: &str, v: u32| {
        let mut tmp: Vec<u8> = Vec::new();
        match (t, endian) {
            ("uchar" | "char", _) => tmp.push(v as u8),
            ("ushort" | "short", Endian::Little) => tmp.extend((v as u16).to_le_bytes()),
            ("ushort" | "short", Endian::Big) => tmp.extend((v as u16).to_be_bytes()),
            (_, Endian::Little) => tmp.extend(v.to_le_bytes()),
            (_, Endian::Big) => tmp.extend(v.to_be_bytes()),
        }
        b.extend(tmp);
    };
    for p in TET_V {
        for c in p {
            if double {
                put!(c);
            } else {
                put!(c as f32);
            }
        }
        b.push(9);
        put!(-3i16);
    }
    for f in TET_F {
        b.push(1);
        put_int(&mut b, count_t, 3);
        for i in f {
            put_int(&mut b, index_t, i);
        }
    }
    put!(0.25f32);
    b.extend([2, b'h', b'i']);
    b
}

#[test]
fn ply_binary_variants() {
    for endian in [Endian::Little, Endian::Big] {
        for double in [false, true] {
            for (count_t, index_t) in [
                ("uchar", "int"),
                ("uchar", "uint"),
                ("int", "int"),
                ("uint", "uint"),
                ("ushort", "uchar"),
            ] {
                for list in ["vertex_indices", "vertex_index"] {
                    let src = ply_binary(endian, double, count_t, index_t, list);
                    assert_tet(&ok(&src, None));
                }
            }
        }
    }
}

#[test]
fn ply_polygons_fanned() {
    let src = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n\
               property float z\nelement face 1\nproperty list uchar int vertex_indices\n\
               end_header\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n";
    assert_eq!(ok(src.as_bytes(), None).faces(), &[[0, 1, 2], [0, 2, 3]]);
}

// ---------------------------------------------------------------- OBJ

#[test]
fn obj_features() {
    let src = "# exported\nmtllib tet.mtl\no first\nv 0 0 0\nv 1.5 0 0\nv 0 -2.25 0 1.0\n\
               vn 0 0 1\nvt 0.5 0.5\nv 0 0 0.5 0.1 0.2 0.3\ns off\nusemtl red\n\
               f 1/1/1 3/1/1 2/1/1\ng second\nf 1//1 2//1 4//1\n\
               o third\nf -4/1 -1/1 -2/1\nf 2 3 4\nl 1 2\n";
    assert_tet(&ok(src.as_bytes(), Some(Format::Obj)));
    assert_tet(&ok(src.as_bytes(), None));
}

#[test]
fn obj_quads_and_interleaved_vertices() {
    // Vertices defined between faces; negative indices relative to the vertices so far.
    let src = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf -4 -3 -2 -1\nv 0 0 1\nf 1 2 5\n";
    let m = ok(src.as_bytes(), None);
    assert_eq!(m.faces(), &[[0, 1, 2], [0, 2, 3], [0, 1, 4]]);
    let e = parse(b"v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\nf 1 3 4\n", None, &opts())
        .unwrap_err();
    assert_eq!(e, MeshError::DuplicateFace { face: 1, first: 0 });
}

// ---------------------------------------------------------------- cross-format

#[test]
fn same_mesh_same_hash_in_all_formats() {
    let reference = tet().content_hash();
    let obj = "v 0 0 0\nv 1.5 0 0\nv 0 -2.25 0\nv 0 0 0.5\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";
    let inputs: Vec<(&str, Vec<u8>)> = vec![
        ("off", TET_OFF.as_bytes().to_vec()),
        ("ply ascii", ply_ascii("uchar", "int", "vertex_indices", "float").into_bytes()),
        ("ply le float", ply_binary(Endian::Little, false, "uchar", "int", "vertex_indices")),
        ("ply be double", ply_binary(Endian::Big, true, "int", "uint", "vertex_index")),
        ("obj", obj.as_bytes().to_vec()),
    ];
    for (name, bytes) in inputs {
        let m = ok(&bytes, None);
        assert_eq!(m.content_hash(), reference, "{name}");
    }
    let hex = reference.to_hex();
    assert_eq!(hex.len(), 64);
    assert!(hex.bytes().all(|c| c.is_ascii_digit() || (b'a'..=b'f').contains(&c)));
    assert_eq!(hex.parse::<MeshId>(), Ok(reference));
    assert_eq!(format!("{reference}"), hex);
    // Any change of numbers changes the id.
    let moved = TET_OFF.replace("0 0 0.5", "0 0 0.5000001");
    assert_ne!(ok(moved.as_bytes(), None).content_hash(), reference);
    let flipped = TET_OFF.replace("3 1 2 3", "3 1 3 2");
    assert_ne!(ok(flipped.as_bytes(), None).content_hash(), reference);
}

#[test]
fn read_from_path_uses_extension_then_sniffing() {
    let dir = std::env::temp_dir().join(format!("cfm-mesh-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp dir");
    let off = dir.join("tet.off");
    std::fs::write(&off, TET_OFF).expect("write");
    assert_tet(&read(&off, None, &opts()).expect("read off"));
    let noext = dir.join("tet_no_extension");
    std::fs::write(&noext, TET_OFF).expect("write");
    assert_tet(&read(&noext, None, &opts()).expect("read sniffed"));
    let small = MeshOptions { max_bytes: 10, ..opts() };
    assert!(matches!(
        read(&off, None, &small),
        Err(MeshError::TooManyBytes { limit: 10, bytes }) if bytes == TET_OFF.len() as u64
    ));
    assert!(matches!(read(&dir.join("missing.off"), None, &opts()), Err(MeshError::Io { .. })));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn format_helpers() {
    assert_eq!("PLY".parse::<Format>(), Ok(Format::Ply));
    assert!(matches!(
        "stl".parse::<Format>(),
        Err(MeshError::UnknownFormatName { found }) if found == "stl"
    ));
    assert_eq!(Format::from_extension(".obj"), Some(Format::Obj));
    assert_eq!(Format::from_mime("model/obj"), Some(Format::Obj));
    assert_eq!(Format::from_mime("application/ply"), Some(Format::Ply));
    assert_eq!(Format::from_mime("text/plain"), None);
    assert_eq!(Format::sniff(TET_OFF.as_bytes()), Some(Format::Off));
}
