//! What loading an STL file gives.

use crate::mesh::Mesh;

/// Which of the two STL encodings a file used.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum StlFormat {
    /// 50-byte little-endian records after an 84-byte prefix.
    Binary,
    /// `solid … facet normal … vertex … endsolid` text.
    Ascii,
}

/// A loaded STL file: the welded mesh and what loading it found.
#[derive(Clone, Debug)]
pub struct StlFile {
    /// The welded mesh, degenerate facets dropped.
    pub mesh: Mesh,
    /// The encoding the file used.
    pub format: StlFormat,
    /// Number of facets in the file, degenerate ones included.
    pub facets: usize,
    /// Facets dropped because two corners welded into one vertex.
    pub degenerate_dropped: usize,
}
