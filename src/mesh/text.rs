//! Line splitting shared by the text parsers (OFF, OBJ).

use super::{Format, MeshError};

/// Iterator over the lines of a byte buffer that yields `(line_number, content)`: the
/// content has its `#` comment, its `\r` and surrounding whitespace removed, and is checked
/// to be UTF-8. Lines that are empty after this are skipped.
pub(crate) struct Lines<'a> {
    rest: Option<&'a [u8]>,
    line: usize,
    format: Format,
}

impl<'a> Lines<'a> {
    pub(crate) fn new(bytes: &'a [u8], format: Format) -> Self {
        let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
        Self { rest: Some(bytes), line: 0, format }
    }

    /// Number of the last line returned (or of the last line of the file at the end).
    pub(crate) fn line(&self) -> usize {
        self.line
    }

    /// Next non-empty line, `None` at the end of the input.
    pub(crate) fn next_line(&mut self) -> Option<Result<(usize, &'a str), MeshError>> {
        loop {
            let rest = self.rest?;
            if rest.is_empty() {
                // Nothing after the final line end: no further line.
                self.rest = None;
                return None;
            }
            let (raw, next) = match rest.iter().position(|&b| b == b'\n') {
                Some(p) => (rest.get(..p).unwrap_or(rest), rest.get(p + 1..)),
                None => (rest, None),
            };
            self.rest = next;
            self.line += 1;
            let code = match raw.iter().position(|&b| b == b'#') {
                Some(p) => raw.get(..p).unwrap_or(raw),
                None => raw,
            };
            let text = match std::str::from_utf8(code) {
                Ok(t) => t.trim_ascii(),
                Err(_) => {
                    return Some(Err(MeshError::NotText { format: self.format, line: self.line }));
                }
            };
            if !text.is_empty() {
                return Some(Ok((self.line, text)));
            }
        }
    }
}

/// Shortens a token for an error message.
pub(crate) fn snippet(s: &str) -> String {
    s.chars().take(64).collect()
}

/// Parses a coordinate token.
pub(crate) fn parse_f64(
    tok: &str,
    format: Format,
    line: usize,
    expected: &'static str,
) -> Result<f64, MeshError> {
    tok.parse::<f64>().map_err(|_| MeshError::InvalidNumber {
        format,
        line,
        expected,
        found: snippet(tok),
    })
}

/// Parses an integer token (indices, counts).
pub(crate) fn parse_i64(
    tok: &str,
    format: Format,
    line: usize,
    expected: &'static str,
) -> Result<i64, MeshError> {
    tok.parse::<i64>().map_err(|_| MeshError::InvalidNumber {
        format,
        line,
        expected,
        found: snippet(tok),
    })
}

/// Reads the three coordinates of vertex `vertex` from the next tokens of line `line`.
pub(crate) fn parse_xyz<'a>(
    toks: &mut impl Iterator<Item = &'a str>,
    format: Format,
    line: usize,
    vertex: usize,
) -> Result<[f64; 3], MeshError> {
    let mut p = [0.0f64; 3];
    for (found, c) in p.iter_mut().enumerate() {
        let tok =
            toks.next().ok_or(MeshError::MissingCoordinates { format, line, vertex, found })?;
        *c = parse_f64(tok, format, line, "a coordinate")?;
    }
    Ok(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_skip_comments_and_blank() {
        let mut l = Lines::new(b"# a\r\n\r\n  x y # z\r\n\t\n last", Format::Off);
        assert_eq!(l.next_line(), Some(Ok((3, "x y"))));
        assert_eq!(l.next_line(), Some(Ok((5, "last"))));
        assert_eq!(l.next_line(), None);
        assert_eq!(l.line(), 5);
    }
}
