//! ASCII OFF reader (hand-written, line based).
//!
//! Accepted layout:
//!
//! ```text
//! OFF                      # or COFF, NOFF, CNOFF, STOFF, ... ; counts may follow here
//! n_vertices n_faces [n_edges]   # third count ignored (0 or the edge count)
//! x y z [extra numbers ignored: colour, normal, texture]   # one vertex per line
//! n i0 i1 ... i(n-1) [extra numbers ignored: face colour]  # one face per line, n >= 3
//! ```
//!
//! `#` starts a comment (whole line or trailing); blank lines, tabs, surrounding whitespace
//! and CRLF line ends are allowed; numbers may use scientific notation. Binary OFF is
//! rejected with [`MeshError::UnsupportedEncoding`].

use super::text::{Lines, parse_i64, parse_xyz, snippet};
use super::{Format, MeshError, MeshOptions, PolyMesh};

const F: Format = Format::Off;

/// True for the OFF header keywords of 3D meshes: `[ST][C][N]OFF` (the final `OFF` in either
/// case). `4OFF` and `nOFF` (other dimensions) are not accepted.
pub(crate) fn is_off_keyword(tok: &str) -> bool {
    let t = tok.strip_prefix("ST").unwrap_or(tok);
    let t = t.strip_prefix('C').unwrap_or(t);
    let t = t.strip_prefix('N').unwrap_or(t);
    t.eq_ignore_ascii_case("OFF")
}

/// Parses the counts `n_vertices n_faces [n_edges]` from `toks`.
fn parse_counts<'a>(
    line: usize,
    mut toks: impl Iterator<Item = &'a str>,
) -> Result<(u64, u64), MeshError> {
    let count = |tok: &str| {
        tok.parse::<u64>().map_err(|_| MeshError::BadCount { line, found: snippet(tok) })
    };
    let nv = toks.next().ok_or(MeshError::MissingCounts { line })?;
    let nf = toks.next().ok_or(MeshError::MissingCounts { line })?;
    let (nv, nf) = (count(nv)?, count(nf)?);
    if let Some(edges) = toks.next() {
        // The edge count is ignored but must be an integer.
        if edges.parse::<i64>().is_err() {
            return Err(MeshError::BadCount { line, found: snippet(edges) });
        }
    }
    if let Some(extra) = toks.next() {
        return Err(MeshError::BadCount { line, found: snippet(extra) });
    }
    Ok((nv, nf))
}

/// Parses an OFF file into polygons.
pub(crate) fn parse(bytes: &[u8], opts: &MeshOptions) -> Result<PolyMesh, MeshError> {
    let mut lines = Lines::new(bytes, F);
    let (hline, header) = match lines.next_line() {
        Some(r) => r?,
        None => {
            return Err(MeshError::BadHeader {
                format: F,
                line: lines.line().max(1),
                found: "end of file".into(),
            });
        }
    };
    let mut toks = header.split_ascii_whitespace();
    let keyword = toks.next().unwrap_or("");
    if !is_off_keyword(keyword) {
        return Err(MeshError::BadHeader { format: F, line: hline, found: snippet(keyword) });
    }
    let mut rest = toks.peekable();
    let (nv, nf) = match rest.peek() {
        Some(t) if t.eq_ignore_ascii_case("binary") => {
            return Err(MeshError::UnsupportedEncoding { format: F, encoding: "binary".into() });
        }
        Some(_) => parse_counts(hline, rest)?,
        None => match lines.next_line() {
            Some(r) => {
                let (cline, text) = r?;
                parse_counts(cline, text.split_ascii_whitespace())?
            }
            None => {
                return Err(MeshError::MissingCounts { line: lines.line() + 1 });
            }
        },
    };
    super::check_vertex_count(nv, opts)?;
    super::check_face_count(nf, opts)?;
    if nv == 0 {
        return Err(MeshError::NoVertices);
    }
    if nf == 0 {
        return Err(MeshError::NoFaces);
    }
    // Both counts are within the limits, hence fit in usize.
    let nv = usize::try_from(nv).unwrap_or(usize::MAX);
    let nf = usize::try_from(nf).unwrap_or(usize::MAX);

    let mut vertices = Vec::with_capacity(super::capped_capacity(nv, bytes.len(), 6));
    for vertex in 0..nv {
        let (line, text) = match lines.next_line() {
            Some(r) => r?,
            None => {
                return Err(MeshError::TruncatedVertices { format: F, vertex, n_vertices: nv });
            }
        };
        let mut toks = text.split_ascii_whitespace();
        vertices.push(parse_xyz(&mut toks, F, line, vertex)?);
    }

    let mut mesh = PolyMesh::with_capacity(vertices, super::capped_capacity(nf, bytes.len(), 8));
    let mut idx: Vec<u32> = Vec::new();
    for face in 0..nf {
        let (line, text) = match lines.next_line() {
            Some(r) => r?,
            None => {
                return Err(MeshError::TruncatedFaces { format: F, face, n_faces: nf });
            }
        };
        let mut toks = text.split_ascii_whitespace();
        let n_tok = toks.next().unwrap_or("");
        let n = parse_i64(n_tok, F, line, "a face vertex count")?;
        if n < 3 {
            return Err(MeshError::FaceTooFewVertices {
                face,
                count: usize::try_from(n).unwrap_or(0),
            });
        }
        idx.clear();
        let n = n as u64;
        let mut found = 0usize;
        while (found as u64) < n {
            let tok = toks.next().ok_or(MeshError::ShortFace {
                format: F,
                line,
                face,
                expected: n,
                found,
            })?;
            let i = parse_i64(tok, F, line, "a vertex index")?;
            match u32::try_from(i) {
                Ok(u) if (u as usize) < nv => idx.push(u),
                _ => {
                    return Err(MeshError::FaceIndexOutOfRange { face, index: i, n_vertices: nv });
                }
            }
            found += 1;
        }
        // Anything after the n indices (a face colour) is ignored.
        mesh.add_polygon(&idx, opts)?;
    }
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keywords() {
        for k in ["OFF", "COFF", "NOFF", "CNOFF", "STOFF", "STCNOFF", "off"] {
            assert!(is_off_keyword(k), "{k}");
        }
        for k in ["4OFF", "nOFF", "OF", "OFFF", "", "ply"] {
            assert!(!is_off_keyword(k), "{k}");
        }
    }

    #[test]
    fn quad_is_fanned() {
        let src = b"OFF\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3 255 0 0\n";
        let m = parse(src, &MeshOptions::default())
            .and_then(|p| p.finish(&MeshOptions::default()))
            .expect("valid");
        assert_eq!(m.faces(), &[[0, 1, 2], [0, 2, 3]]);
    }
}
