//! Triangle meshes: import from bytes (OFF, PLY, OBJ), validation, topology, content hash.
//!
//! STUB written by the lead so that other modules compile; the mesh helper owns this folder
//! and replaces the body while keeping the public signatures below.

use thiserror::Error;

/// Errors of mesh import and validation. Every variant names the offender.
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
        /// The offending index as written.
        index: i64,
        /// Number of vertices.
        n_vertices: usize,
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
    /// Validates and builds a mesh from vertex positions and triangles.
    pub fn try_new(
        vertices: Vec<[f64; 3]>,
        faces: Vec<[u32; 3]>,
        _opts: &MeshOptions,
    ) -> Result<Self, MeshError> {
        if vertices.is_empty() {
            return Err(MeshError::NoVertices);
        }
        if faces.is_empty() {
            return Err(MeshError::NoFaces);
        }
        let n = vertices.len();
        for (f, t) in faces.iter().enumerate() {
            for &i in t {
                if i as usize >= n {
                    return Err(MeshError::FaceIndexOutOfRange {
                        face: f,
                        index: i as i64,
                        n_vertices: n,
                    });
                }
            }
        }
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
