//! File formats and format detection (hint, extension, MIME type, content sniffing).

use std::fmt;
use std::str::FromStr;

use super::MeshError;

/// A mesh file format understood by [`parse`](super::parse) and [`read`](super::read).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Format {
    /// Object File Format (ASCII `OFF`, `COFF`, `NOFF`, `CNOFF`, `STOFF`, ...).
    Off,
    /// Stanford polygon format (ascii, binary little endian, binary big endian).
    Ply,
    /// Wavefront OBJ (only `v` and `f` records are used).
    Obj,
}

impl Format {
    /// Lower-case name of the format, also its usual file extension: `"off"`, `"ply"`, `"obj"`.
    pub fn name(self) -> &'static str {
        match self {
            Format::Off => "off",
            Format::Ply => "ply",
            Format::Obj => "obj",
        }
    }

    /// Format from a file extension, case-insensitive, with or without the leading dot
    /// (`"off"`, `".PLY"`, `"obj"`). Returns `None` for anything else.
    pub fn from_extension(ext: &str) -> Option<Format> {
        let ext = ext.strip_prefix('.').unwrap_or(ext);
        if ext.eq_ignore_ascii_case("off") {
            Some(Format::Off)
        } else if ext.eq_ignore_ascii_case("ply") {
            Some(Format::Ply)
        } else if ext.eq_ignore_ascii_case("obj") {
            Some(Format::Obj)
        } else {
            None
        }
    }

    /// Format from a MIME type, case-insensitive, parameters after `;` ignored.
    ///
    /// Recognised: `model/obj` (registered), `text/x-obj`, `application/x-tgif` (legacy OBJ);
    /// `model/ply`, `model/x-ply`, `application/ply`, `application/x-ply` (PLY);
    /// `model/off`, `model/x-off`, `application/off`, `application/x-off` (OFF).
    /// Generic types such as `text/plain` or `application/octet-stream` give `None`
    /// (sniff the content instead).
    pub fn from_mime(mime: &str) -> Option<Format> {
        let essence = mime.split(';').next().unwrap_or("").trim();
        let is = |s: &str| essence.eq_ignore_ascii_case(s);
        if is("model/obj") || is("text/x-obj") || is("application/x-tgif") {
            Some(Format::Obj)
        } else if is("model/ply")
            || is("model/x-ply")
            || is("application/ply")
            || is("application/x-ply")
        {
            Some(Format::Ply)
        } else if is("model/off")
            || is("model/x-off")
            || is("application/off")
            || is("application/x-off")
        {
            Some(Format::Off)
        } else {
            None
        }
    }

    /// Guesses the format from the first bytes of a file.
    ///
    /// * PLY: the file starts with the magic line `ply`.
    /// * OFF: the first token that is not a `#` comment is an OFF keyword
    ///   (`OFF`, `COFF`, `NOFF`, `CNOFF`, `STOFF`, ... ).
    /// * OBJ: the first non-comment line starts with an OBJ record keyword
    ///   (`v`, `vt`, `vn`, `f`, `o`, `g`, `s`, `mtllib`, `usemtl`).
    ///
    /// Only the first 4 KiB are examined. Returns `None` when nothing matches.
    pub fn sniff(bytes: &[u8]) -> Option<Format> {
        let head = bytes.get(..bytes.len().min(4096)).unwrap_or(bytes);
        let head = head.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(head);
        if let Some(rest) = head.strip_prefix(b"ply")
            && matches!(rest.first(), Some(b'\n' | b'\r'))
        {
            return Some(Format::Ply);
        }
        for raw in head.split(|&b| b == b'\n') {
            let code = match raw.iter().position(|&b| b == b'#') {
                Some(p) => raw.get(..p).unwrap_or(raw),
                None => raw,
            };
            let Ok(text) = std::str::from_utf8(code) else {
                return None;
            };
            let Some(first) = text.split_ascii_whitespace().next() else {
                continue;
            };
            if super::off::is_off_keyword(first) {
                return Some(Format::Off);
            }
            return match first {
                "v" | "vt" | "vn" | "vp" | "f" | "o" | "g" | "s" | "mtllib" | "usemtl" => {
                    Some(Format::Obj)
                }
                _ => None,
            };
        }
        None
    }
}

impl fmt::Display for Format {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Format {
    type Err = MeshError;

    /// Parses `"off"`, `"ply"` or `"obj"` (case-insensitive, leading dot allowed).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Format::from_extension(s.trim())
            .ok_or_else(|| MeshError::UnknownFormatName { found: s.chars().take(64).collect() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for f in [Format::Off, Format::Ply, Format::Obj] {
            assert_eq!(f.name().parse::<Format>(), Ok(f));
            assert_eq!(Format::from_extension(&f.name().to_uppercase()), Some(f));
        }
        assert!("stl".parse::<Format>().is_err());
    }

    #[test]
    fn mime() {
        assert_eq!(Format::from_mime("model/obj"), Some(Format::Obj));
        assert_eq!(Format::from_mime("Model/X-PLY; charset=x"), Some(Format::Ply));
        assert_eq!(Format::from_mime("text/plain"), None);
    }

    #[test]
    fn sniffing() {
        assert_eq!(Format::sniff(b"ply\nformat ascii 1.0\n"), Some(Format::Ply));
        assert_eq!(Format::sniff(b"ply\r\n"), Some(Format::Ply));
        assert_eq!(Format::sniff(b"# c\n\n  OFF 3 1 0\n"), Some(Format::Off));
        assert_eq!(Format::sniff(b"COFF\n"), Some(Format::Off));
        assert_eq!(Format::sniff(b"# blender\nv 0 0 0\n"), Some(Format::Obj));
        assert_eq!(Format::sniff(b"hello"), None);
        assert_eq!(Format::sniff(b""), None);
    }
}
