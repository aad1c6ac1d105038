//! Triangle meshes: import from bytes (OFF, PLY, OBJ), validation, topology, consistent outward
//! windings ([`orient`]), content hash, coarse proxies ([`simplify`]).
//!
//! # Conventions
//!
//! * Vertices are `[x, y, z]` in `f64`; faces are triangles of three 0-based vertex indices
//!   (`u32`), in the order given by the file. Vertex numbering of the input is never changed:
//!   ground truth given per vertex index stays valid. Windings are kept as the file has them,
//!   consistent or not; [`orient_outward`] derives consistent outward ones per component where
//!   an outward side is needed.
//! * Polygons with `n > 3` vertices `v0 .. v(n-1)` are fan-triangulated into
//!   `(v0, v_i, v_(i+1))` for `i = 1 .. n-2`, in order. Face numbers in errors refer to the
//!   faces of the input (before triangulation), counted from 0.
//! * A mesh is valid when it has at least one vertex and one face, all coordinates are finite,
//!   every face has three distinct in-range vertices, no two faces use the same vertex set,
//!   every vertex is used by a face, no face is degenerate (unless
//!   [`MeshOptions::allow_degenerate`]) and the size limits of [`MeshOptions`] hold.
//!   Several connected components, boundaries, non-manifold edges and vertices with equal
//!   coordinates are valid.

mod format;
mod hash;
mod obj;
mod off;
pub mod orient;
mod ply;
pub mod simplify;
pub mod synthetic;
mod text;
mod topology;

use std::io::Read;
use std::path::Path;

use thiserror::Error;

pub use format::Format;
pub use hash::MeshId;
pub use orient::{ConsistentOrientation, orient_outward};
pub use topology::Topology;

/// Errors of mesh import and validation. Every variant names the offender.
///
/// Line numbers are 1-based; vertex and face numbers are 0-based and refer to the input
/// (faces before fan triangulation).
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum MeshError {
    /// The mesh has no vertices.
    #[error("mesh has no vertices")]
    NoVertices,
    /// The mesh has no faces.
    #[error("mesh has no faces")]
    NoFaces,
    /// A face refers to a vertex that does not exist.
    #[error("face {face} refers to vertex {index}, but the mesh has {n_vertices} vertices")]
    FaceIndexOutOfRange {
        /// Face number in the input (0-based, before triangulation).
        face: usize,
        /// The offending index as written (0-based for OFF and PLY, 1-based or negative
        /// (relative) for OBJ).
        index: i64,
        /// Number of vertices (for OBJ relative indices: vertices defined so far).
        n_vertices: usize,
    },
    /// The input is empty or contains only whitespace.
    #[error("input is empty")]
    EmptyInput,
    /// No format hint was given, the file extension is unknown and sniffing failed.
    #[error("unknown mesh format (not OFF, PLY or OBJ)")]
    UnknownFormat,
    /// A format name could not be parsed (see [`Format`]'s `FromStr`).
    #[error("unknown format name '{found}' (expected off, ply or obj)")]
    UnknownFormatName {
        /// The rejected name (at most 64 characters).
        found: String,
    },
    /// A mesh id could not be parsed from hex (see [`MeshId`]'s `FromStr`).
    #[error("invalid mesh id '{found}' (expected 64 hex digits)")]
    InvalidMeshId {
        /// The rejected text (at most 80 characters).
        found: String,
    },
    /// The file could not be read.
    #[error("cannot read {path}: {message}")]
    Io {
        /// Path as given.
        path: String,
        /// Operating-system message.
        message: String,
    },
    /// The input is larger than [`MeshOptions::max_bytes`].
    #[error("input has {bytes} bytes, more than the limit of {limit}")]
    TooManyBytes {
        /// Size of the input.
        bytes: u64,
        /// The limit.
        limit: usize,
    },
    /// The mesh has (or its header claims) more vertices than [`MeshOptions::max_vertices`]
    /// (or more than `u32::MAX`).
    #[error("mesh has {count} vertices, more than the limit of {limit}")]
    TooManyVertices {
        /// Vertex count (possibly as claimed by a header).
        count: u64,
        /// The limit.
        limit: usize,
    },
    /// The mesh has (or its header claims) more faces than [`MeshOptions::max_faces`].
    /// Counted after triangulation when known, else the number of input faces.
    #[error("mesh has at least {count} faces, more than the limit of {limit}")]
    TooManyFaces {
        /// Face count (possibly as claimed by a header).
        count: u64,
        /// The limit.
        limit: usize,
    },
    /// A line is not valid UTF-8 text (outside `#` comments).
    #[error("{format} line {line}: not valid utf-8 text")]
    NotText {
        /// Format being parsed.
        format: Format,
        /// Line number.
        line: usize,
    },
    /// The header is missing or malformed.
    #[error("{format} line {line}: bad header: {found}")]
    BadHeader {
        /// Format being parsed.
        format: Format,
        /// Line number.
        line: usize,
        /// What was found instead, or the header parser's message.
        found: String,
    },
    /// The file uses an encoding this reader does not support (binary OFF).
    #[error("{format}: unsupported encoding '{encoding}'")]
    UnsupportedEncoding {
        /// Format being parsed.
        format: Format,
        /// The encoding named by the file.
        encoding: String,
    },
    /// OFF: the vertex and face counts are missing.
    #[error("off line {line}: expected vertex, face and edge counts")]
    MissingCounts {
        /// Line number where the counts were expected.
        line: usize,
    },
    /// OFF: a count in the header is not a non-negative integer.
    #[error("off line {line}: expected a non-negative integer count, found '{found}'")]
    BadCount {
        /// Line number.
        line: usize,
        /// The offending token.
        found: String,
    },
    /// A token that should be a number is not one.
    #[error("{format} line {line}: expected {expected}, found '{found}'")]
    InvalidNumber {
        /// Format being parsed.
        format: Format,
        /// Line number.
        line: usize,
        /// What was expected, e.g. `"a coordinate"`, `"a vertex index"`.
        expected: &'static str,
        /// The offending token (at most 64 characters).
        found: String,
    },
    /// A vertex line has fewer than three coordinates.
    #[error("{format} line {line}: vertex {vertex} has {found} coordinates, expected 3")]
    MissingCoordinates {
        /// Format being parsed.
        format: Format,
        /// Line number.
        line: usize,
        /// Vertex number.
        vertex: usize,
        /// Number of coordinates found.
        found: usize,
    },
    /// The file ends before all vertices announced by the header were read.
    #[error("{format}: file ends at vertex {vertex} of {n_vertices}")]
    TruncatedVertices {
        /// Format being parsed.
        format: Format,
        /// First missing vertex.
        vertex: usize,
        /// Announced vertex count.
        n_vertices: usize,
    },
    /// The file ends before all faces announced by the header were read.
    #[error("{format}: file ends at face {face} of {n_faces}")]
    TruncatedFaces {
        /// Format being parsed.
        format: Format,
        /// First missing face.
        face: usize,
        /// Announced face count.
        n_faces: usize,
    },
    /// A face line announces more vertex indices than it holds.
    #[error("{format} line {line}: face {face} announces {expected} indices but has {found}")]
    ShortFace {
        /// Format being parsed.
        format: Format,
        /// Line number.
        line: usize,
        /// Face number.
        face: usize,
        /// Announced number of indices.
        expected: u64,
        /// Number of indices present.
        found: usize,
    },
    /// A face has fewer than three vertices.
    #[error("face {face} has {count} vertices, at least 3 are needed")]
    FaceTooFewVertices {
        /// Face number in the input.
        face: usize,
        /// Its number of vertices.
        count: usize,
    },
    /// OBJ: a face uses the index 0 (OBJ indices start at 1).
    #[error("obj line {line}: face {face} uses vertex index 0 (obj indices start at 1)")]
    ObjZeroIndex {
        /// Line number.
        line: usize,
        /// Face number.
        face: usize,
    },
    /// PLY: a required element is missing from the header.
    #[error("ply: header has no '{element}' element")]
    PlyMissingElement {
        /// Name of the element (`vertex`).
        element: &'static str,
    },
    /// PLY: a vertex coordinate property (`x`, `y` or `z`) is missing.
    #[error("ply: element 'vertex' has no property '{property}'")]
    PlyMissingProperty {
        /// Name of the missing property.
        property: &'static str,
    },
    /// PLY: there is no `face` element with a `vertex_indices` or `vertex_index` list.
    #[error("ply: no face element with a 'vertex_indices' or 'vertex_index' list")]
    PlyMissingFaceList,
    /// PLY: a property has an unusable type (list coordinate, scalar or float face indices).
    #[error("ply: property '{element}.{property}' has unsupported type {found}")]
    PlyUnsupportedType {
        /// Element name.
        element: String,
        /// Property name.
        property: String,
        /// The declared type, as text.
        found: String,
    },
    /// PLY: the body ends before all elements announced by the header were read.
    #[error(
        "ply: body ends inside element '{element}' ({count} announced, {body_bytes} body bytes)"
    )]
    PlyTruncated {
        /// Element being read.
        element: String,
        /// Announced number of such elements.
        count: u64,
        /// Size of the body (after `end_header`) in bytes.
        body_bytes: u64,
    },
    /// PLY: the body does not match the header (the PLY reader's message).
    #[error("ply: bad data in element '{element}'{}: {message}", line.map(|l| format!(" (line {l})")).unwrap_or_default())]
    PlyBadBody {
        /// Element being read.
        element: String,
        /// Line number for ascii bodies, when known.
        line: Option<usize>,
        /// Message of the PLY reader.
        message: String,
    },
    /// A coordinate is NaN or infinite.
    #[error("vertex {vertex} has non-finite coordinate {value} on axis {axis}")]
    NonFiniteCoordinate {
        /// Vertex number.
        vertex: usize,
        /// Axis (0 = x, 1 = y, 2 = z).
        axis: usize,
        /// The value.
        value: f64,
    },
    /// A face uses the same vertex more than once.
    #[error("face {face} uses vertex {vertex} more than once")]
    RepeatedVertex {
        /// Face number in the input.
        face: usize,
        /// The repeated vertex.
        vertex: u32,
    },
    /// Two faces use the same set of vertices (in any order).
    #[error("face {face} has the same vertices as face {first}")]
    DuplicateFace {
        /// The later face (input numbering).
        face: usize,
        /// The earlier face with the same vertices.
        first: usize,
    },
    /// Some vertices are used by no face. They are not dropped silently because that would
    /// renumber the following vertices.
    #[error("vertex {vertex} is used by no face ({count} unreferenced vertices in total)")]
    UnreferencedVertex {
        /// The first unreferenced vertex.
        vertex: usize,
        /// How many vertices are unreferenced.
        count: usize,
    },
    /// A face has (numerically) zero area: `area <= area_rel * l_max^2`.
    #[error("face {face} is degenerate (area {area})")]
    DegenerateFace {
        /// Face number in the input.
        face: usize,
        /// Its area (of the offending triangle, for fan-triangulated polygons).
        area: f64,
    },
    /// A face's edge lengths or area are not finite although its coordinates are: they
    /// overflow `f64` (coordinates too large: edges longer than about 1e77).
    #[error("face {face}: its area overflows (coordinates too large)")]
    FaceAreaOverflow {
        /// Face number in the input.
        face: usize,
    },
}

/// Limits and policies applied while importing a mesh.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshOptions {
    /// Largest accepted vertex count.
    pub max_vertices: usize,
    /// Largest accepted face count (after triangulation).
    pub max_faces: usize,
    /// Largest accepted input size in bytes.
    pub max_bytes: usize,
    /// Accept zero-area faces (the operators then mollify) instead of rejecting them.
    pub allow_degenerate: bool,
    /// A face is degenerate when `area <= area_rel * l_max^2`.
    pub area_rel: f64,
}

impl Default for MeshOptions {
    fn default() -> Self {
        Self {
            max_vertices: 5_000_000,
            max_faces: 10_000_000,
            max_bytes: 1 << 30,
            allow_degenerate: false,
            area_rel: 1e-12,
        }
    }
}

/// A validated triangle mesh: every face is three distinct in-range vertex indices and every
/// vertex is referenced by a face. Coordinates are finite.
#[derive(Debug, Clone, PartialEq)]
pub struct TriMesh {
    vertices: Vec<[f64; 3]>,
    faces: Vec<[u32; 3]>,
}

impl TriMesh {
    /// Validates and builds a mesh from vertex positions and triangles (see the module
    /// documentation for the rules). Face numbers in errors are indices into `faces`.
    pub fn try_new(
        vertices: Vec<[f64; 3]>,
        faces: Vec<[u32; 3]>,
        opts: &MeshOptions,
    ) -> Result<Self, MeshError> {
        validate(&vertices, &faces, |t| t, opts)?;
        Ok(Self { vertices, faces })
    }
    /// Vertex positions, |V| entries.
    pub fn vertices(&self) -> &[[f64; 3]] {
        &self.vertices
    }
    /// Triangles, |F| entries of three 0-based vertex indices.
    pub fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }
    /// |V|.
    pub fn n_vertices(&self) -> usize {
        self.vertices.len()
    }
    /// |F|.
    pub fn n_faces(&self) -> usize {
        self.faces.len()
    }
}

/// Imports a mesh from the bytes of a file.
///
/// The format is `format` if given, else guessed with [`Format::sniff`]. The input is
/// rejected before parsing when it is longer than [`MeshOptions::max_bytes`]; header counts
/// are checked against the limits before anything is allocated for them.
pub fn parse(
    bytes: &[u8],
    format: Option<Format>,
    opts: &MeshOptions,
) -> Result<TriMesh, MeshError> {
    if bytes.len() > opts.max_bytes {
        return Err(MeshError::TooManyBytes { bytes: bytes.len() as u64, limit: opts.max_bytes });
    }
    if bytes.iter().all(u8::is_ascii_whitespace) {
        return Err(MeshError::EmptyInput);
    }
    let format = match format {
        Some(f) => f,
        None => Format::sniff(bytes).ok_or(MeshError::UnknownFormat)?,
    };
    let poly = match format {
        Format::Off => off::parse(bytes, opts)?,
        Format::Ply => ply::parse(bytes, opts)?,
        Format::Obj => obj::parse(bytes, opts)?,
    };
    poly.finish(opts)
}

/// Reads and imports a mesh file.
///
/// The format is `format` if given, else taken from the file extension
/// ([`Format::from_extension`]), else sniffed from the content. Files larger than
/// [`MeshOptions::max_bytes`] are rejected without being read.
pub fn read(path: &Path, format: Option<Format>, opts: &MeshOptions) -> Result<TriMesh, MeshError> {
    let io_err = |e: std::io::Error| MeshError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let file = std::fs::File::open(path).map_err(io_err)?;
    let len = file.metadata().map_err(io_err)?.len();
    if len > opts.max_bytes as u64 {
        return Err(MeshError::TooManyBytes { bytes: len, limit: opts.max_bytes });
    }
    let mut bytes = Vec::with_capacity(usize::try_from(len).unwrap_or(0).min(opts.max_bytes));
    // Read at most one byte past the limit so a growing file cannot exhaust memory.
    file.take(opts.max_bytes as u64 + 1).read_to_end(&mut bytes).map_err(io_err)?;
    let format = format
        .or_else(|| path.extension().and_then(|e| e.to_str()).and_then(Format::from_extension));
    parse(&bytes, format, opts)
}

/// Effective vertex limit: the option, and never more than `u32` indices can address.
pub(crate) fn vertex_limit(opts: &MeshOptions) -> usize {
    opts.max_vertices.min(u32::MAX as usize)
}

/// Checks a claimed or actual vertex count against the limits.
pub(crate) fn check_vertex_count(count: u64, opts: &MeshOptions) -> Result<(), MeshError> {
    let limit = vertex_limit(opts);
    if count > limit as u64 {
        return Err(MeshError::TooManyVertices { count, limit });
    }
    Ok(())
}

/// Checks a claimed or actual face count against the limits.
pub(crate) fn check_face_count(count: u64, opts: &MeshOptions) -> Result<(), MeshError> {
    let limit = opts.max_faces.min(u32::MAX as usize);
    if count > limit as u64 {
        return Err(MeshError::TooManyFaces { count, limit });
    }
    Ok(())
}

/// Capacity to reserve for `claimed` items when each needs at least `min_bytes` bytes of
/// an input of `len` bytes: never more than the input can hold.
pub(crate) fn capped_capacity(claimed: usize, len: usize, min_bytes: usize) -> usize {
    claimed.min(len / min_bytes.max(1) + 1)
}

/// A mesh under construction from polygons: fan-triangulates and remembers the input face of
/// every triangle, so that errors name input faces.
#[derive(Debug, Default)]
pub(crate) struct PolyMesh {
    pub(crate) vertices: Vec<[f64; 3]>,
    tris: Vec<[u32; 3]>,
    /// Input face of every triangle; only kept (`mapped`) once a polygon was seen, before
    /// that triangle `t` is input face `t`.
    tri_face: Vec<u32>,
    mapped: bool,
    n_input_faces: usize,
    scratch: Vec<u32>,
}

impl PolyMesh {
    /// New builder, with room for `faces` triangles.
    pub(crate) fn with_capacity(vertices: Vec<[f64; 3]>, faces: usize) -> Self {
        Self { vertices, tris: Vec::with_capacity(faces), ..Self::default() }
    }

    /// Adds input face number `self.n_input_faces` with vertex indices `idx` (already
    /// checked to be in range by the caller).
    pub(crate) fn add_polygon(&mut self, idx: &[u32], opts: &MeshOptions) -> Result<(), MeshError> {
        let face = self.n_input_faces;
        let n = idx.len();
        if n < 3 {
            return Err(MeshError::FaceTooFewVertices { face, count: n });
        }
        if let Some(vertex) = self.repeated(idx) {
            return Err(MeshError::RepeatedVertex { face, vertex });
        }
        let new_total = self.tris.len() as u64 + (n as u64 - 2);
        check_face_count(new_total, opts)?;
        if n > 3 && !self.mapped {
            // First polygon: materialise the identity map for the triangles so far.
            self.tri_face = (0..self.tris.len() as u32).collect();
            self.mapped = true;
        }
        let (&v0, rest) =
            idx.split_first().ok_or(MeshError::FaceTooFewVertices { face, count: n })?;
        for w in rest.windows(2) {
            if let [a, b] = *w {
                self.tris.push([v0, a, b]);
                if self.mapped {
                    self.tri_face.push(face as u32);
                }
            }
        }
        self.n_input_faces += 1;
        Ok(())
    }

    /// Number of input faces added so far.
    pub(crate) fn n_input_faces(&self) -> usize {
        self.n_input_faces
    }

    /// A vertex that occurs twice in `idx`, if any.
    fn repeated(&mut self, idx: &[u32]) -> Option<u32> {
        if idx.len() <= 8 {
            for (i, &a) in idx.iter().enumerate() {
                if idx.iter().take(i).any(|&b| b == a) {
                    return Some(a);
                }
            }
            return None;
        }
        self.scratch.clear();
        self.scratch.extend_from_slice(idx);
        self.scratch.sort_unstable();
        self.scratch.windows(2).find_map(|w| match *w {
            [a, b] if a == b => Some(a),
            _ => None,
        })
    }

    /// Validates and returns the mesh.
    pub(crate) fn finish(self, opts: &MeshOptions) -> Result<TriMesh, MeshError> {
        let map = &self.tri_face;
        validate(&self.vertices, &self.tris, |t| map.get(t).map_or(t, |&f| f as usize), opts)?;
        Ok(TriMesh { vertices: self.vertices, faces: self.tris })
    }
}

/// Full validation. `face_of(t)` maps a triangle number to the input face number.
fn validate(
    vertices: &[[f64; 3]],
    faces: &[[u32; 3]],
    face_of: impl Fn(usize) -> usize,
    opts: &MeshOptions,
) -> Result<(), MeshError> {
    if vertices.is_empty() {
        return Err(MeshError::NoVertices);
    }
    if faces.is_empty() {
        return Err(MeshError::NoFaces);
    }
    check_vertex_count(vertices.len() as u64, opts)?;
    check_face_count(faces.len() as u64, opts)?;
    let n = vertices.len();
    for (vertex, p) in vertices.iter().enumerate() {
        for (axis, &value) in p.iter().enumerate() {
            if !value.is_finite() {
                return Err(MeshError::NonFiniteCoordinate { vertex, axis, value });
            }
        }
    }
    let mut used = vec![false; n];
    for (t, tri) in faces.iter().enumerate() {
        for &i in tri {
            match used.get_mut(i as usize) {
                Some(u) => *u = true,
                None => {
                    return Err(MeshError::FaceIndexOutOfRange {
                        face: face_of(t),
                        index: i64::from(i),
                        n_vertices: n,
                    });
                }
            }
        }
        let [a, b, c] = *tri;
        if a == b || a == c {
            return Err(MeshError::RepeatedVertex { face: face_of(t), vertex: a });
        }
        if b == c {
            return Err(MeshError::RepeatedVertex { face: face_of(t), vertex: b });
        }
    }
    check_duplicates(faces, &face_of)?;
    let unreferenced = used.iter().filter(|&&u| !u).count();
    if let Some(vertex) = used.iter().position(|&u| !u) {
        return Err(MeshError::UnreferencedVertex { vertex, count: unreferenced });
    }
    if !opts.allow_degenerate {
        for (t, tri) in faces.iter().enumerate() {
            let (area, l_max) = topology::triangle_area(vertices, tri);
            // The coordinates are finite (checked above): a non-finite result is an overflow.
            if !area.is_finite()
                || !l_max.is_finite()
                || !(opts.area_rel * l_max * l_max).is_finite()
            {
                return Err(MeshError::FaceAreaOverflow { face: face_of(t) });
            }
            if area <= opts.area_rel * l_max * l_max {
                return Err(MeshError::DegenerateFace { face: face_of(t), area });
            }
        }
    }
    Ok(())
}

/// Rejects two triangles with the same vertex set; reports the earliest later face.
fn check_duplicates(
    faces: &[[u32; 3]],
    face_of: &impl Fn(usize) -> usize,
) -> Result<(), MeshError> {
    let mut keyed: Vec<([u32; 3], u32)> = faces
        .iter()
        .enumerate()
        .map(|(t, tri)| {
            let mut k = *tri;
            k.sort_unstable();
            (k, t as u32)
        })
        .collect();
    keyed.sort_unstable();
    let mut best: Option<(u32, u32)> = None;
    for w in keyed.windows(2) {
        if let [(ka, ta), (kb, tb)] = *w {
            // Within a run of equal keys the triangle numbers ascend; the first pair of a
            // run holds its two smallest numbers.
            if ka == kb && best.is_none_or(|(_, later)| tb < later) {
                best = Some((ta, tb));
            }
        }
    }
    if let Some((first, later)) = best {
        return Err(MeshError::DuplicateFace {
            face: face_of(later as usize),
            first: face_of(first as usize),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tet() -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
        (
            vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        )
    }

    #[test]
    fn tet_is_valid() {
        let (v, f) = tet();
        let m = TriMesh::try_new(v, f, &MeshOptions::default()).expect("valid");
        assert_eq!(m.n_vertices(), 4);
        assert_eq!(m.n_faces(), 4);
    }

    #[test]
    fn duplicate_reports_earliest_later_face() {
        let (v, mut f) = tet();
        f.push([3, 2, 1]);
        f.push([2, 0, 3]);
        let e = TriMesh::try_new(v, f, &MeshOptions::default());
        assert_eq!(e, Err(MeshError::DuplicateFace { face: 4, first: 3 }));
    }

    #[test]
    fn polygon_faces_map_to_input() {
        let v = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
            [2.0, 0.0, 0.0],
        ];
        let opts = MeshOptions::default();
        let mut p = PolyMesh::with_capacity(v, 4);
        p.add_polygon(&[0, 1, 2, 3], &opts).expect("quad");
        p.add_polygon(&[1, 4, 4], &opts).expect_err("repeat");
        p.add_polygon(&[1, 4, 2], &opts).expect("tri");
        p.add_polygon(&[2, 1, 4], &opts).expect("dup");
        assert_eq!(p.finish(&opts), Err(MeshError::DuplicateFace { face: 2, first: 1 }));
    }
}
