//! Wavefront OBJ reader (hand-written, line based).
//!
//! Only geometry is read: `v x y z [w | r g b]` (the first three numbers; `w` and colours are
//! ignored) and `f a b c ...` where each corner is `v`, `v/vt`, `v//vn` or `v/vt/vn`; only
//! the position index is used. Indices are 1-based, negative ones are relative to the
//! vertices defined so far (`-1` = the last one). All other records (`vt`, `vn`, `o`, `g`,
//! `s`, `usemtl`, `mtllib`, `l`, `p`, ...) are ignored, so several objects or groups are
//! merged into one mesh with the file's global vertex numbering.
//!
//! `tobj` is not used here on purpose: it renumbers the positions of every model in order
//! of first use and drops unused positions, which would silently change the vertex
//! numbering of the file (and hide unreferenced vertices).

use super::text::{Lines, parse_i64, parse_xyz};
use super::{Format, MeshError, MeshOptions, PolyMesh};

const F: Format = Format::Obj;

/// A face as read: the vertex indices (0-based, possibly still out of range) of every
/// corner are at `corners[start..start + len]`.
struct FaceRec {
    start: usize,
    len: usize,
}

/// Parses an OBJ file into polygons.
pub(crate) fn parse(bytes: &[u8], opts: &MeshOptions) -> Result<PolyMesh, MeshError> {
    let mut lines = Lines::new(bytes, F);
    let mut vertices: Vec<[f64; 3]> = Vec::new();
    // 0-based indices as i64: may still exceed the final vertex count.
    let mut corners: Vec<i64> = Vec::new();
    let mut faces: Vec<FaceRec> = Vec::new();
    let mut n_tris: u64 = 0;
    while let Some(r) = lines.next_line() {
        let (line, text) = r?;
        let mut toks = text.split_ascii_whitespace();
        match toks.next() {
            Some("v") => {
                let vertex = vertices.len();
                super::check_vertex_count(vertex as u64 + 1, opts)?;
                vertices.push(parse_xyz(&mut toks, F, line, vertex)?);
            }
            Some("f") => {
                let face = faces.len();
                let start = corners.len();
                for tok in toks {
                    let v = tok.split('/').next().unwrap_or(tok);
                    let i = parse_i64(v, F, line, "a vertex index")?;
                    let n = vertices.len();
                    let resolved = match i {
                        0 => return Err(MeshError::ObjZeroIndex { line, face }),
                        i if i > 0 => i - 1,
                        i => {
                            let r = (n as i64).saturating_add(i);
                            if r < 0 {
                                return Err(MeshError::FaceIndexOutOfRange {
                                    face,
                                    index: i,
                                    n_vertices: n,
                                });
                            }
                            r
                        }
                    };
                    corners.push(resolved);
                }
                let len = corners.len() - start;
                if len < 3 {
                    return Err(MeshError::FaceTooFewVertices { face, count: len });
                }
                n_tris += len as u64 - 2;
                super::check_face_count(n_tris, opts)?;
                faces.push(FaceRec { start, len });
            }
            _ => {}
        }
    }
    if vertices.is_empty() {
        return Err(MeshError::NoVertices);
    }
    if faces.is_empty() {
        return Err(MeshError::NoFaces);
    }
    let nv = vertices.len();
    let mut mesh = PolyMesh::with_capacity(vertices, usize::try_from(n_tris).unwrap_or(0));
    let mut idx: Vec<u32> = Vec::new();
    for (face, rec) in faces.iter().enumerate() {
        idx.clear();
        let cs = corners
            .get(rec.start..rec.start + rec.len)
            .ok_or(MeshError::FaceTooFewVertices { face, count: 0 })?;
        for &c in cs {
            match u32::try_from(c) {
                Ok(u) if (u as usize) < nv => idx.push(u),
                // Negative indices were resolved against the vertices defined so far and are
                // in range, so an out-of-range index was written as a positive one: c + 1.
                _ => {
                    return Err(MeshError::FaceIndexOutOfRange {
                        face,
                        index: c.saturating_add(1),
                        n_vertices: nv,
                    });
                }
            }
        }
        mesh.add_polygon(&idx, opts)?;
    }
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_indices_and_groups() {
        let src = b"o a\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\no b\nv 1 1 1\nf 2/1/1 4//2 3\n";
        let opts = MeshOptions::default();
        let m = parse(src, &opts).and_then(|p| p.finish(&opts)).expect("ok");
        assert_eq!(m.faces(), &[[0, 1, 2], [1, 3, 2]]);
    }
}
