//! PLY reader on top of `ply-rs-bw` (ascii, binary little endian, binary big endian).
//!
//! Uses element `vertex` with scalar properties `x`, `y`, `z` (any scalar type) and element
//! `face` with an integer list property `vertex_indices` or `vertex_index` (any count and
//! index types). Every other element and property is read and discarded.
//!
//! Before the body is parsed, the header's element counts are checked against the limits
//! and against the number of body bytes (every element needs at least its fixed-size part
//! in binary, at least one byte in ascii), so a header claiming huge counts fails without
//! allocating or looping.

use std::io::{Cursor, ErrorKind};

use ply_rs_bw::parser::{ParseError, Parser, Reader};
use ply_rs_bw::ply::{
    ElementDef, Encoding, Header, Property, PropertyAccess, PropertyAccessResult, PropertyType,
    ScalarType,
};

use super::{Format, MeshError, MeshOptions, PolyMesh};

/// Names accepted for the face index list, in order of preference.
const FACE_LISTS: [&str; 2] = ["vertex_indices", "vertex_index"];

/// One vertex: only the coordinates are kept.
struct VertexRec([f64; 3]);

impl PropertyAccess for VertexRec {
    fn new() -> Self {
        VertexRec([0.0; 3])
    }
    fn set_property(&mut self, name: &str, property: Property) -> PropertyAccessResult {
        let axis = match name {
            "x" => 0,
            "y" => 1,
            "z" => 2,
            _ => return PropertyAccessResult::Ignored,
        };
        let value = match property {
            Property::Char(v) => f64::from(v),
            Property::UChar(v) => f64::from(v),
            Property::Short(v) => f64::from(v),
            Property::UShort(v) => f64::from(v),
            Property::Int(v) => f64::from(v),
            Property::UInt(v) => f64::from(v),
            Property::Float(v) => f64::from(v),
            Property::Double(v) => v,
            _ => return PropertyAccessResult::Ignored,
        };
        if let Some(c) = self.0.get_mut(axis) {
            *c = value;
        }
        PropertyAccessResult::Set
    }
}

/// One face: the raw index list (any integer type).
struct FaceRec(Option<Property>);

impl PropertyAccess for FaceRec {
    fn new() -> Self {
        FaceRec(None)
    }
    fn set_property(&mut self, name: &str, property: Property) -> PropertyAccessResult {
        if FACE_LISTS.contains(&name) {
            self.0 = Some(property);
            PropertyAccessResult::Set
        } else {
            PropertyAccessResult::Ignored
        }
    }
}

impl FaceRec {
    /// Appends the indices (as i64) to `out`; false when the property is missing or not an
    /// integer list.
    fn indices(&self, out: &mut Vec<i64>) -> bool {
        out.clear();
        match &self.0 {
            Some(Property::ListChar(v)) => out.extend(v.iter().map(|&i| i64::from(i))),
            Some(Property::ListUChar(v)) => out.extend(v.iter().map(|&i| i64::from(i))),
            Some(Property::ListShort(v)) => out.extend(v.iter().map(|&i| i64::from(i))),
            Some(Property::ListUShort(v)) => out.extend(v.iter().map(|&i| i64::from(i))),
            Some(Property::ListInt(v)) => out.extend(v.iter().map(|&i| i64::from(i))),
            Some(Property::ListUInt(v)) => out.extend(v.iter().map(|&i| i64::from(i))),
            _ => return false,
        }
        true
    }
}

/// Any other element: everything is ignored.
struct Skip;

impl PropertyAccess for Skip {
    fn new() -> Self {
        Skip
    }
}

fn scalar_size(t: &ScalarType) -> u64 {
    match t {
        ScalarType::Char | ScalarType::UChar => 1,
        ScalarType::Short | ScalarType::UShort => 2,
        ScalarType::Int | ScalarType::UInt | ScalarType::Float => 4,
        ScalarType::Double => 8,
    }
}

fn is_integer(t: &ScalarType) -> bool {
    !matches!(t, ScalarType::Float | ScalarType::Double)
}

/// Smallest number of body bytes one element of `def` can occupy (at least 1).
fn min_element_bytes(def: &ElementDef, encoding: Encoding) -> u64 {
    let size = match encoding {
        Encoding::Ascii => 1,
        Encoding::BinaryBigEndian | Encoding::BinaryLittleEndian => def
            .properties
            .values()
            .map(|p| match &p.data_type {
                PropertyType::Scalar(t) => scalar_size(t),
                PropertyType::List(count, _) => scalar_size(count),
            })
            .sum(),
    };
    size.max(1)
}

/// The PLY name of a scalar type (`uchar`, `float`, ...).
fn scalar_name(t: &ScalarType) -> &'static str {
    match t {
        ScalarType::Char => "char",
        ScalarType::UChar => "uchar",
        ScalarType::Short => "short",
        ScalarType::UShort => "ushort",
        ScalarType::Int => "int",
        ScalarType::UInt => "uint",
        ScalarType::Float => "float",
        ScalarType::Double => "double",
    }
}

/// A property type as a PLY header writes it (`float`, `list uchar int`).
fn type_name(t: &PropertyType) -> String {
    match t {
        PropertyType::Scalar(s) => scalar_name(s).to_owned(),
        PropertyType::List(count, item) => {
            format!("list {} {}", scalar_name(count), scalar_name(item))
        }
    }
}

fn unsupported(element: &str, property: &str, t: &PropertyType) -> MeshError {
    MeshError::PlyUnsupportedType {
        element: element.to_owned(),
        property: property.to_owned(),
        found: type_name(t),
    }
}

/// The PLY reader's message in plain words: its first sentence, with the offending token
/// when it names one, never its internal (debug) description of the parse state.
fn plain_message(e: &ParseError) -> String {
    let text = e.to_string();
    // "Line 3: Couldn't parse line.\n\tString: '...'\n\tError: ..." (the line is reported apart).
    let text = match text.split_once(": ") {
        Some((head, rest)) if head.starts_with("Line ") => rest,
        _ => text.as_str(),
    };
    let first = text.lines().next().unwrap_or("").trim();
    let value = text
        .split("Value: '")
        .nth(1)
        .and_then(|v| v.split('\'').next())
        .map(|v| v.chars().take(64).collect::<String>());
    let summary = if first.starts_with("Expected magic number") {
        "expected the magic number 'ply' on the first line".to_owned()
    } else if first.starts_with("Couldn't parse line") {
        "the header line is not a PLY header line".to_owned()
    } else if first.starts_with("Property") && first.ends_with("found without preceding element.") {
        "a property line comes before any element line".to_owned()
    } else if first.starts_with("Found contradicting format definition") {
        "the header has two different format lines".to_owned()
    } else if first.starts_with("Expected element of type") {
        "the line has fewer values than the header declares".to_owned()
    } else if first.starts_with("Couldn't read element line")
        || first.starts_with("Couldn't parse element line")
        || first.starts_with("Parse error")
    {
        "the line does not match the header's properties".to_owned()
    } else if first.contains("is unsupported by the destination element") {
        "a property has a type this reader cannot use".to_owned()
    } else if first.contains('{') || first.contains('(') {
        "the PLY reader could not read it".to_owned()
    } else {
        first.trim_end_matches('.').to_owned()
    };
    match value {
        Some(v) => format!("{summary} ('{v}' is not a number of the declared type)"),
        None => summary,
    }
}

/// Checks the header: coordinates, face list, counts against limits and body size.
fn check_header(header: &Header, body_bytes: u64, opts: &MeshOptions) -> Result<(), MeshError> {
    let vertex =
        header.elements.get("vertex").ok_or(MeshError::PlyMissingElement { element: "vertex" })?;
    for property in ["x", "y", "z"] {
        match vertex.properties.get(property) {
            None => return Err(MeshError::PlyMissingProperty { property }),
            Some(p) => {
                if let PropertyType::List(..) = p.data_type {
                    return Err(unsupported("vertex", property, &p.data_type));
                }
            }
        }
    }
    let face = header.elements.get("face").ok_or(MeshError::PlyMissingFaceList)?;
    let list = FACE_LISTS
        .iter()
        .find_map(|n| face.properties.get(*n))
        .ok_or(MeshError::PlyMissingFaceList)?;
    match &list.data_type {
        PropertyType::List(count, index) if is_integer(count) && is_integer(index) => {}
        t => return Err(unsupported("face", &list.name, t)),
    }
    super::check_vertex_count(vertex.count as u64, opts)?;
    super::check_face_count(face.count as u64, opts)?;
    let slack = u64::from(header.encoding == Encoding::Ascii);
    let mut needed: u64 = 0;
    for def in header.elements.values() {
        needed = needed.saturating_add(
            (def.count as u64).saturating_mul(min_element_bytes(def, header.encoding)),
        );
        if needed > body_bytes.saturating_add(slack) {
            return Err(MeshError::PlyTruncated {
                element: def.name.clone(),
                count: def.count as u64,
                body_bytes,
            });
        }
    }
    Ok(())
}

fn body_error(e: &ParseError, def: &ElementDef, body_bytes: u64) -> MeshError {
    if e.kind() == ErrorKind::UnexpectedEof {
        MeshError::PlyTruncated { element: def.name.clone(), count: def.count as u64, body_bytes }
    } else {
        MeshError::PlyBadBody {
            element: def.name.clone(),
            line: e.line(),
            message: plain_message(e),
        }
    }
}

/// Parses a PLY file into polygons.
pub(crate) fn parse(bytes: &[u8], opts: &MeshOptions) -> Result<PolyMesh, MeshError> {
    let mut reader = Reader::new(Cursor::new(bytes));
    let header =
        Parser::<Skip>::new().read_header(&mut reader).map_err(|e| MeshError::BadHeader {
            format: Format::Ply,
            line: e.line().unwrap_or_else(|| reader.line()).max(1),
            found: plain_message(&e),
        })?;
    let body_start = reader.get_ref().position();
    let body_bytes = (bytes.len() as u64).saturating_sub(body_start);
    check_header(&header, body_bytes, opts)?;

    let mut vertices: Vec<VertexRec> = Vec::new();
    let mut faces: Vec<FaceRec> = Vec::new();
    for def in header.elements.values() {
        let err = |e: ParseError| body_error(&e, def, body_bytes);
        match def.name.as_str() {
            "vertex" => {
                vertices = Parser::<VertexRec>::new()
                    .read_payload_for_element(&mut reader, def, &header)
                    .map_err(err)?;
            }
            "face" => {
                faces = Parser::<FaceRec>::new()
                    .read_payload_for_element(&mut reader, def, &header)
                    .map_err(err)?;
            }
            _ => {
                Parser::<Skip>::new()
                    .read_payload_for_element(&mut reader, def, &header)
                    .map_err(err)?;
            }
        }
    }

    let vertices: Vec<[f64; 3]> = vertices.into_iter().map(|v| v.0).collect();
    let nv = vertices.len();
    if nv == 0 {
        return Err(MeshError::NoVertices);
    }
    if faces.is_empty() {
        return Err(MeshError::NoFaces);
    }
    let mut mesh = PolyMesh::with_capacity(vertices, faces.len());
    let mut raw: Vec<i64> = Vec::new();
    let mut idx: Vec<u32> = Vec::new();
    for (face, rec) in faces.iter().enumerate() {
        if !rec.indices(&mut raw) {
            return Err(MeshError::FaceTooFewVertices { face, count: 0 });
        }
        idx.clear();
        for &i in &raw {
            match u32::try_from(i) {
                Ok(u) if (u as usize) < nv => idx.push(u),
                _ => {
                    return Err(MeshError::FaceIndexOutOfRange { face, index: i, n_vertices: nv });
                }
            }
        }
        mesh.add_polygon(&idx, opts)?;
    }
    debug_assert_eq!(mesh.n_input_faces(), faces.len());
    Ok(mesh)
}
