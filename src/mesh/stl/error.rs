//! Why bytes are not a usable STL file.

use std::io;
use std::path::PathBuf;

/// An STL file that could not be loaded, with the path it came from.
#[derive(Debug, thiserror::Error)]
#[error("{}: {kind}", .path.display())]
pub struct StlError {
    /// The file that was read.
    pub path: PathBuf,
    /// What went wrong.
    pub kind: StlErrorKind,
}

/// Why bytes are not a usable STL file.
#[derive(Debug, thiserror::Error)]
pub enum StlErrorKind {
    /// The file could not be read (the OS reason is in the message).
    #[error("cannot read the file: {0}")]
    Io(io::Error),
    /// The file has no bytes at all.
    #[error("the file is empty")]
    Empty,
    /// Fewer bytes than the 84 of a binary STL prefix, and not ASCII STL.
    #[error("{bytes} bytes is too short for an STL file (binary STL needs at least 84)")]
    TooShort {
        /// Size of the file.
        bytes: usize,
    },
    /// A binary STL whose header promises more triangles than the file holds.
    #[error(
        "truncated binary STL: header says {declared} triangles ({expected_bytes} bytes) \
         but the file has {actual_bytes} bytes"
    )]
    Truncated {
        /// Triangle count from the header.
        declared: u32,
        /// File size that count implies.
        expected_bytes: u64,
        /// Actual file size.
        actual_bytes: u64,
    },
    /// Neither binary STL (size does not fit) nor ASCII STL (no leading `solid`).
    #[error("not an STL file: it neither starts with \"solid\" nor has the size of a binary STL")]
    NotStl,
    /// Malformed text inside an ASCII STL.
    #[error("bad ASCII STL{}: {reason}", at_line(*.line))]
    Ascii {
        /// 1-based line of the problem, when known.
        line: Option<usize>,
        /// What was wrong there.
        reason: String,
    },
    /// A facet corner has a NaN or infinite coordinate.
    #[error("facet {} (counting from 1) has a NaN or infinite coordinate", .facet + 1)]
    NonFinite {
        /// 0-based index of the facet in the file.
        facet: usize,
    },
    /// No facets, or none left once degenerate ones are dropped.
    #[error("{}", no_facets(*.degenerate))]
    NoFacets {
        /// How many degenerate facets were dropped (0: the file had none at all).
        degenerate: usize,
    },
    /// More distinct vertices than a `u32` index can address.
    #[error("{vertices} distinct vertices: more than a mesh can index")]
    TooLarge {
        /// Distinct vertices reached when indexing overflowed.
        vertices: usize,
    },
}

fn at_line(line: Option<usize>) -> String {
    line.map(|l| format!(" at line {l}")).unwrap_or_default()
}

fn no_facets(degenerate: usize) -> String {
    if degenerate == 0 {
        "the file has no facets".to_owned()
    } else {
        format!("all {degenerate} facets are degenerate (two corners at the same point)")
    }
}
