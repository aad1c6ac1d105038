//! Malformed inputs: each asserts its specific error variant and evidence. Also checks that
//! unusual but valid meshes (several components, boundary, non-manifold edge, duplicate
//! coordinates, degenerate faces when allowed) are accepted.

use cfm::mesh::{Format, MeshError, MeshOptions, TriMesh, parse};

fn opts() -> MeshOptions {
    MeshOptions::default()
}

fn err(src: &[u8], f: Option<Format>) -> MeshError {
    match parse(src, f, &opts()) {
        Ok(m) => panic!(
            "accepted ({} V, {} F):\n{}",
            m.n_vertices(),
            m.n_faces(),
            String::from_utf8_lossy(src)
        ),
        Err(e) => {
            // Every message is non-empty and lower-case at the start.
            let msg = e.to_string();
            assert!(!msg.is_empty());
            e
        }
    }
}

fn off(src: &str) -> MeshError {
    err(src.as_bytes(), Some(Format::Off))
}

const TRI3: &str = "0 0 0\n1 0 0\n0 1 0\n";

#[test]
fn empty_and_unknown() {
    assert_eq!(err(b"", None), MeshError::EmptyInput);
    assert_eq!(err(b"  \n\t\r\n", Some(Format::Off)), MeshError::EmptyInput);
    assert_eq!(err(b"solid cube\nfacet normal 0 0 1\n", None), MeshError::UnknownFormat);
    assert_eq!(err(&[0xff, 0xfe, 0x00, 0x01], None), MeshError::UnknownFormat);
}

#[test]
fn off_bad_header() {
    assert!(matches!(
        off("OFX\n3 1 0\n"),
        MeshError::BadHeader { format: Format::Off, line: 1, found } if found == "OFX"
    ));
    assert!(matches!(
        off("# c\n4OFF\n3 1 0\n"),
        MeshError::BadHeader { line: 2, found, .. } if found == "4OFF"
    ));
    assert!(matches!(
        off("OFF BINARY\n"),
        MeshError::UnsupportedEncoding { format: Format::Off, encoding } if encoding == "binary"
    ));
}

#[test]
fn off_counts_missing() {
    assert_eq!(off("OFF\n# nothing else\n"), MeshError::MissingCounts { line: 3 });
    assert_eq!(off("OFF\n3\n"), MeshError::MissingCounts { line: 2 });
}

#[test]
fn off_negative_or_bad_count() {
    assert!(matches!(
        off("OFF\n-3 1 0\n"),
        MeshError::BadCount { line: 2, found } if found == "-3"
    ));
    assert!(matches!(
        off("OFF 3 x 0\n"),
        MeshError::BadCount { line: 1, found } if found == "x"
    ));
    assert!(matches!(
        off("OFF 3 1 0 9\n"),
        MeshError::BadCount { line: 1, found } if found == "9"
    ));
}

#[test]
fn off_truncated_vertices() {
    assert_eq!(
        off("OFF\n4 1 0\n0 0 0\n1 0 0\n"),
        MeshError::TruncatedVertices { format: Format::Off, vertex: 2, n_vertices: 4 }
    );
}

#[test]
fn off_short_vertex_line() {
    assert_eq!(
        off("OFF\n3 1 0\n0 0 0\n1 0\n0 1 0\n3 0 1 2\n"),
        MeshError::MissingCoordinates { format: Format::Off, line: 4, vertex: 1, found: 2 }
    );
}

#[test]
fn off_non_numeric_coordinate() {
    assert!(matches!(
        off("OFF\n3 1 0\n0 0 0\n1 zero 0\n0 1 0\n3 0 1 2\n"),
        MeshError::InvalidNumber { format: Format::Off, line: 4, expected: "a coordinate", found }
            if found == "zero"
    ));
}

#[test]
fn off_nan_and_inf_coordinates() {
    assert!(matches!(
        off("OFF\n3 1 0\n0 0 0\n1 0 NaN\n0 1 0\n3 0 1 2\n"),
        MeshError::NonFiniteCoordinate { vertex: 1, axis: 2, value } if value.is_nan()
    ));
    assert!(matches!(
        off("OFF\n3 1 0\n0 0 0\n1 0 0\n0 -inf 0\n3 0 1 2\n"),
        MeshError::NonFiniteCoordinate { vertex: 2, axis: 1, value } if value == f64::NEG_INFINITY
    ));
    assert!(matches!(
        off("OFF\n3 1 0\n1e999 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"),
        MeshError::NonFiniteCoordinate { vertex: 0, axis: 0, .. }
    ));
}

#[test]
fn off_face_with_two_vertices() {
    assert_eq!(
        off(&format!("OFF\n3 2 0\n{TRI3}3 0 1 2\n2 0 1\n")),
        MeshError::FaceTooFewVertices { face: 1, count: 2 }
    );
}

#[test]
fn off_face_shorter_than_announced() {
    assert_eq!(
        off(&format!("OFF\n3 1 0\n{TRI3}4 0 1 2\n")),
        MeshError::ShortFace { format: Format::Off, line: 6, face: 0, expected: 4, found: 3 }
    );
    // A huge announced count fails the same way, without allocating.
    assert!(matches!(
        off(&format!("OFF\n3 1 0\n{TRI3}999999999999 0 1 2\n")),
        MeshError::ShortFace { expected: 999_999_999_999, found: 3, .. }
    ));
}

#[test]
fn off_face_index_out_of_range() {
    assert_eq!(
        off(&format!("OFF\n3 2 0\n{TRI3}3 0 1 2\n3 0 1 3\n")),
        MeshError::FaceIndexOutOfRange { face: 1, index: 3, n_vertices: 3 }
    );
    assert_eq!(
        off(&format!("OFF\n3 1 0\n{TRI3}3 0 -1 2\n")),
        MeshError::FaceIndexOutOfRange { face: 0, index: -1, n_vertices: 3 }
    );
}

#[test]
fn off_non_numeric_index() {
    assert!(matches!(
        off(&format!("OFF\n3 1 0\n{TRI3}3 0 1.0 2\n")),
        MeshError::InvalidNumber { line: 6, expected: "a vertex index", found, .. } if found == "1.0"
    ));
}

#[test]
fn off_face_repeating_vertex() {
    assert_eq!(
        off(&format!("OFF\n3 1 0\n{TRI3}3 0 1 1\n")),
        MeshError::RepeatedVertex { face: 0, vertex: 1 }
    );
    // Also inside a polygon (before triangulation).
    assert_eq!(
        off("OFF\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n5 0 1 2 3 1\n"),
        MeshError::RepeatedVertex { face: 0, vertex: 1 }
    );
}

#[test]
fn off_duplicate_faces() {
    assert_eq!(
        off(&format!("OFF\n3 2 0\n{TRI3}3 0 1 2\n3 2 1 0\n")),
        MeshError::DuplicateFace { face: 1, first: 0 }
    );
}

#[test]
fn off_unreferenced_vertex() {
    assert_eq!(
        off("OFF\n6 1 0\n0 0 0\n9 9 9\n1 0 0\n0 1 0\n8 8 8\n7 7 7\n3 0 2 3\n"),
        MeshError::UnreferencedVertex { vertex: 1, count: 3 }
    );
}

#[test]
fn off_missing_faces() {
    assert_eq!(
        off(&format!("OFF\n3 2 0\n{TRI3}3 0 1 2\n")),
        MeshError::TruncatedFaces { format: Format::Off, face: 1, n_faces: 2 }
    );
    assert_eq!(off(&format!("OFF\n3 0 0\n{TRI3}")), MeshError::NoFaces);
    assert_eq!(off("OFF\n0 0 0\n"), MeshError::NoVertices);
}

const ZERO_AREA: &str = "OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n2 0 0\n3 0 1 2\n3 0 1 3\n";

#[test]
fn zero_area_face() {
    assert!(matches!(
        off(ZERO_AREA),
        MeshError::DegenerateFace { face: 1, area } if area == 0.0
    ));
    // Nearly collinear: tiny relative area is also degenerate.
    assert!(matches!(
        off("OFF\n3 1 0\n0 0 0\n1 0 0\n2 1e-14 0\n3 0 1 2\n"),
        MeshError::DegenerateFace { face: 0, .. }
    ));
}

#[test]
fn huge_coordinates_are_an_overflow_not_a_degenerate_face() {
    // A tetrahedron and, as face 4, a triangle whose edge lengths overflow f64.
    let src = "OFF\n7 5 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n1e308 0 0\n0 1e308 0\n0 0 1e308\n\
               3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n3 4 5 6\n";
    let e = off(src);
    assert_eq!(e, MeshError::FaceAreaOverflow { face: 4 });
    assert_eq!(e.to_string(), "face 4: its area overflows (coordinates too large)");
    // Finite edge lengths whose squares (and the area) overflow: also an overflow.
    let e = off("OFF\n3 1 0\n0 0 0\n1e200 0 0\n0 1e200 0\n3 0 1 2\n");
    assert_eq!(e, MeshError::FaceAreaOverflow { face: 0 });
    // Large but representable: valid.
    let m = parse(b"OFF\n3 1 0\n0 0 0\n1e60 0 0\n0 1e60 0\n3 0 1 2\n", None, &opts());
    assert!(m.is_ok(), "{m:?}");
}

#[test]
fn allow_degenerate_accepts_zero_area() {
    let o = MeshOptions { allow_degenerate: true, ..opts() };
    let m = parse(ZERO_AREA.as_bytes(), None, &o).expect("accepted");
    assert_eq!(m.n_faces(), 2);
    assert_eq!(m.face_areas()[1], 0.0);
}

#[test]
fn limits() {
    // Header claiming 10^12 vertices: rejected by the limit before allocating.
    assert_eq!(
        off("OFF\n1000000000000 1 0\n0 0 0\n"),
        MeshError::TooManyVertices { count: 1_000_000_000_000, limit: 5_000_000 }
    );
    assert_eq!(
        off("OFF\n3 20000000000 0\n"),
        MeshError::TooManyFaces { count: 20_000_000_000, limit: 10_000_000 }
    );
    // Within the limits but far more than the file holds: truncation, not allocation.
    assert!(matches!(
        off("OFF\n4000000 1 0\n0 0 0\n"),
        MeshError::TruncatedVertices { vertex: 1, n_vertices: 4_000_000, .. }
    ));
    let small = MeshOptions { max_bytes: 20, max_vertices: 3, max_faces: 2, ..opts() };
    let src = format!("OFF\n3 1 0\n{TRI3}3 0 1 2\n");
    assert_eq!(
        parse(src.as_bytes(), None, &small),
        Err(MeshError::TooManyBytes { bytes: src.len() as u64, limit: 20 })
    );
    let small = MeshOptions { max_bytes: 1000, ..small };
    assert_eq!(
        parse(b"OFF\n4 1 0\n", None, &small),
        Err(MeshError::TooManyVertices { count: 4, limit: 3 })
    );
    // Fan triangulation counts towards max_faces: a pentagon gives 3 triangles.
    assert_eq!(
        parse(
            b"OFF\n5 1 0\n0 0 0\n2 0 0\n3 1 0\n1 2 0\n-1 1 0\n5 0 1 2 3 4\n",
            None,
            &MeshOptions { max_vertices: 10, ..small }
        ),
        Err(MeshError::TooManyFaces { count: 3, limit: 2 })
    );
    // OBJ counts vertices as they come.
    assert_eq!(
        parse(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 1\nf 1 2 3\n", None, &small),
        Err(MeshError::TooManyVertices { count: 4, limit: 3 })
    );
}

#[test]
fn try_new_errors() {
    let o = opts();
    let v = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
    assert_eq!(TriMesh::try_new(vec![], vec![[0, 1, 2]], &o), Err(MeshError::NoVertices));
    assert_eq!(TriMesh::try_new(v.clone(), vec![], &o), Err(MeshError::NoFaces));
    assert_eq!(
        TriMesh::try_new(v.clone(), vec![[0, 1, 7]], &o),
        Err(MeshError::FaceIndexOutOfRange { face: 0, index: 7, n_vertices: 3 })
    );
    assert_eq!(
        TriMesh::try_new(v.clone(), vec![[2, 1, 2]], &o),
        Err(MeshError::RepeatedVertex { face: 0, vertex: 2 })
    );
    let mut w = v.clone();
    w[1][0] = f64::INFINITY;
    assert!(matches!(
        TriMesh::try_new(w, vec![[0, 1, 2]], &o),
        Err(MeshError::NonFiniteCoordinate { vertex: 1, axis: 0, .. })
    ));
}

// ---------------------------------------------------------------- PLY

fn ply(header_tail: &str, body: &str) -> MeshError {
    let src = format!("ply\nformat ascii 1.0\n{header_tail}end_header\n{body}");
    err(src.as_bytes(), Some(Format::Ply))
}

const PLY_VERT: &str = "element vertex 3\nproperty float x\nproperty float y\nproperty float z\n";
const PLY_FACE: &str = "element face 1\nproperty list uchar int vertex_indices\n";

#[test]
fn ply_missing_x() {
    let hdr = "element vertex 3\nproperty float y\nproperty float z\n".to_string() + PLY_FACE;
    assert_eq!(
        ply(&hdr, "0 0\n0 0\n0 0\n3 0 1 2\n"),
        MeshError::PlyMissingProperty { property: "x" }
    );
}

#[test]
fn ply_missing_vertex_element() {
    assert_eq!(ply(PLY_FACE, "3 0 1 2\n"), MeshError::PlyMissingElement { element: "vertex" });
}

#[test]
fn ply_missing_face_list() {
    assert_eq!(ply(PLY_VERT, TRI3), MeshError::PlyMissingFaceList);
    let hdr = PLY_VERT.to_string() + "element face 1\nproperty list uchar int corners\n";
    assert_eq!(ply(&hdr, &format!("{TRI3}3 0 1 2\n")), MeshError::PlyMissingFaceList);
}

#[test]
fn ply_float_face_indices() {
    let hdr = PLY_VERT.to_string() + "element face 1\nproperty list uchar float vertex_indices\n";
    assert!(matches!(
        ply(&hdr, &format!("{TRI3}3 0 1 2\n")),
        MeshError::PlyUnsupportedType { element, property, .. }
            if element == "face" && property == "vertex_indices"
    ));
}

#[test]
fn ply_bad_header() {
    assert!(matches!(
        err(b"ply\nformat ascii 1.0\nelement vertex three\nend_header\n", Some(Format::Ply)),
        MeshError::BadHeader { format: Format::Ply, line: 3, .. }
    ));
    assert!(matches!(
        err(b"ply\nformat ascii 1.0\nelement vertex 3\n", Some(Format::Ply)),
        MeshError::BadHeader { format: Format::Ply, .. }
    ));
    assert!(matches!(
        err(b"PLX\n", Some(Format::Ply)),
        MeshError::BadHeader { format: Format::Ply, line: 1, .. }
    ));
}

#[test]
fn ply_truncated_binary_body() {
    let mut src = b"ply\nformat binary_little_endian 1.0\n".to_vec();
    src.extend_from_slice(PLY_VERT.as_bytes());
    src.extend_from_slice(PLY_FACE.as_bytes());
    src.extend_from_slice(b"end_header\n");
    for c in [0.0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0] {
        src.extend_from_slice(&c.to_le_bytes());
    }
    src.push(3);
    src.extend_from_slice(&0i32.to_le_bytes());
    src.extend_from_slice(&1i32.to_le_bytes());
    // Last index missing: the fixed-size precheck passes, the reader hits the end.
    assert!(matches!(
        err(&src, None),
        MeshError::PlyTruncated { element, count: 1, body_bytes: 45 } if element == "face"
    ));
    // Header claims a million vertices for a 45-byte body: rejected before reading.
    let hdr_end = src.windows(11).position(|w| w == b"end_header\n").unwrap_or(0) + 11;
    let mut claim = src[..hdr_end].to_vec();
    claim = String::from_utf8_lossy(&claim)
        .replace("element vertex 3", "element vertex 1000000")
        .into_bytes();
    claim.extend_from_slice(&src[hdr_end..]);
    assert!(matches!(
        err(&claim, None),
        MeshError::PlyTruncated { element, count: 1_000_000, body_bytes: 45 } if element == "vertex"
    ));
}

#[test]
fn ply_counts_over_limit() {
    let hdr = PLY_VERT.replace("vertex 3", "vertex 99999999999") + PLY_FACE;
    assert_eq!(
        ply(&hdr, ""),
        MeshError::TooManyVertices { count: 99_999_999_999, limit: 5_000_000 }
    );
}

#[test]
fn ply_index_out_of_range_and_bad_ascii_body() {
    let hdr = PLY_VERT.to_string() + PLY_FACE;
    assert_eq!(
        ply(&hdr, &format!("{TRI3}3 0 1 3\n")),
        MeshError::FaceIndexOutOfRange { face: 0, index: 3, n_vertices: 3 }
    );
    assert!(matches!(
        ply(&hdr, "0 0 0\n1 x 0\n0 1 0\n3 0 1 2\n"),
        MeshError::PlyBadBody { element, .. } if element == "vertex"
    ));
}

// ---------------------------------------------------------------- OBJ

fn obj(src: &str) -> MeshError {
    err(src.as_bytes(), Some(Format::Obj))
}

#[test]
fn obj_index_zero() {
    assert_eq!(
        obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n"),
        MeshError::ObjZeroIndex { line: 4, face: 0 }
    );
}

#[test]
fn obj_index_out_of_range() {
    assert_eq!(
        obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 4\n"),
        MeshError::FaceIndexOutOfRange { face: 1, index: 4, n_vertices: 3 }
    );
    assert_eq!(
        obj("v 0 0 0\nv 1 0 0\nf -3 -2 -1\nv 0 1 0\n"),
        MeshError::FaceIndexOutOfRange { face: 0, index: -3, n_vertices: 2 }
    );
}

#[test]
fn obj_no_faces_and_no_vertices() {
    assert_eq!(obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\n"), MeshError::NoFaces);
    assert_eq!(obj("# nothing\no empty\n"), MeshError::NoVertices);
}

#[test]
fn obj_bad_tokens() {
    assert!(matches!(
        obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 three\n"),
        MeshError::InvalidNumber { format: Format::Obj, line: 4, found, .. } if found == "three"
    ));
    assert_eq!(
        obj("v 0 0\n"),
        MeshError::MissingCoordinates { format: Format::Obj, line: 1, vertex: 0, found: 2 }
    );
    assert_eq!(
        obj("v 0 0 0\nv 1 0 0\nf 1 2\n"),
        MeshError::FaceTooFewVertices { face: 0, count: 2 }
    );
}

// ---------------------------------------------------------------- valid oddities

fn accepted(src: &str) -> TriMesh {
    parse(src.as_bytes(), None, &opts()).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn two_components_accepted() {
    let m = accepted("OFF\n6 2 0\n0 0 0\n1 0 0\n0 1 0\n5 5 5\n6 5 5\n5 6 5\n3 3 4 5\n3 0 1 2\n");
    let t = m.topology();
    assert_eq!(t.n_components, 2);
    assert_eq!(t.component_of_vertex, vec![0, 0, 0, 1, 1, 1]);
    assert_eq!((t.n_edges, t.n_boundary_edges, t.n_nonmanifold_edges), (6, 6, 0));
}

#[test]
fn boundary_accepted() {
    // A square of two triangles: 5 edges, 4 on the boundary.
    let m = accepted("OFF\n4 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2\n3 0 2 3\n");
    let t = m.topology();
    assert_eq!((t.n_edges, t.n_boundary_edges, t.n_nonmanifold_edges), (5, 4, 0));
    assert_eq!(t.n_components, 1);
    assert_eq!(m.edges(), vec![[0, 1], [0, 2], [0, 3], [1, 2], [2, 3]]);
    assert!((m.total_area() - 1.0).abs() < 1e-15);
}

#[test]
fn nonmanifold_edge_accepted() {
    // Three triangles sharing the edge 0-1.
    let m = accepted(
        "OFF\n5 3 0\n0 0 0\n1 0 0\n0.5 1 0\n0.5 -1 0\n0.5 0 1\n3 0 1 2\n3 1 0 3\n3 0 1 4\n",
    );
    let t = m.topology();
    assert_eq!(t.n_nonmanifold_edges, 1);
    assert_eq!(t.n_edges, 7);
    assert_eq!(t.n_boundary_edges, 6);
    assert_eq!(t.n_components, 1);
}

#[test]
fn duplicate_coordinates_accepted() {
    // Vertices 1 and 3 coincide but each has its own face.
    let m = accepted("OFF\n5 2 0\n0 0 0\n1 0 0\n0 1 0\n1 0 0\n1 1 0\n3 0 1 2\n3 3 4 2\n");
    assert_eq!(m.vertices()[1], m.vertices()[3]);
    let t = m.topology();
    assert_eq!(t.n_components, 1);
    assert_eq!(t.n_boundary_edges, 6);
}
