//! STL input and output: binary or ASCII in (vertices welded), binary out.
//!
//! The format is told apart here; `binary` and `ascii` read the two encodings, `weld`
//! turns their facets into an indexed mesh, `write` writes binary files, `error` says
//! why bytes are no STL.

use std::fs;
use std::path::Path;

mod ascii;
mod binary;
mod error;
mod file;
mod weld;
mod write;

pub use error::{StlError, StlErrorKind};
pub use file::{StlFile, StlFormat};
pub use write::{write_stl, write_stl_to};

use ascii::{ascii_start, parse_ascii};
use binary::{HEADER_BYTES, PREFIX_BYTES, RECORD_BYTES, parse_binary};

/// Reads and parses an STL file, welding coincident vertices.
pub fn read_stl(path: &Path) -> Result<StlFile, StlError> {
    let with_path = |kind| StlError {
        path: path.to_owned(),
        kind,
    };
    let bytes = fs::read(path).map_err(|e| with_path(StlErrorKind::Io(e)))?;
    parse_stl(&bytes).map_err(with_path)
}

/// Parses binary or ASCII STL bytes, welding coincident vertices.
///
/// The format is told by size, not by a leading "solid": many CAD exporters write
/// binary files whose header starts with "solid", and stl_io 0.11 takes those for ASCII.
/// That is why binary records are decoded here and only ASCII goes through stl_io.
pub fn parse_stl(bytes: &[u8]) -> Result<StlFile, StlErrorKind> {
    if bytes.is_empty() {
        return Err(StlErrorKind::Empty);
    }
    let declared = (bytes.len() >= PREFIX_BYTES)
        .then(|| u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]));
    let expected_bytes = declared.map(|n| PREFIX_BYTES as u64 + RECORD_BYTES as u64 * n as u64);
    // Trailing bytes after the records (padding some exporters add) are accepted. ASCII
    // text cannot pass this test below 7 GB: its count bytes are ≥ 0x09 each, n ≥ 1.5e8.
    if let (Some(n), Some(e)) = (declared, expected_bytes)
        && bytes.len() as u64 >= e
    {
        return parse_binary(bytes, n);
    }
    let truncated = || StlErrorKind::Truncated {
        declared: declared.unwrap_or(0),
        expected_bytes: expected_bytes.unwrap_or(0),
        actual_bytes: bytes.len() as u64,
    };
    if let Some((start, skipped_lines)) = ascii_start(bytes) {
        // Text never holds NUL, while the count of a binary file below 16 M triangles has
        // a zero high byte: such a file is a cut-off binary one with a "solid" header.
        if bytes.len() >= PREFIX_BYTES && bytes[HEADER_BYTES..PREFIX_BYTES].contains(&0) {
            return Err(truncated());
        }
        return parse_ascii(&bytes[start..], skipped_lines);
    }
    if bytes.len() < PREFIX_BYTES {
        return Err(StlErrorKind::TooShort { bytes: bytes.len() });
    }
    // A text prefix (an OBJ, a note) would give an absurd count: say what it is instead.
    if bytes[..PREFIX_BYTES]
        .iter()
        .all(|&b| b.is_ascii_graphic() || b.is_ascii_whitespace())
    {
        return Err(StlErrorKind::NotStl);
    }
    Err(truncated())
}

#[cfg(test)]
mod tests;
