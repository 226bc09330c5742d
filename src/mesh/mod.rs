//! Owns the indexed triangle mesh: STL input and output, validation, plane split with
//! capping, connected components and simplification.
//!
//! Knows nothing of printing or of the search.

mod check;
mod trimesh;
// stl.rs and simplify.rs: being written (declare `mod stl;` / `mod simplify;` here with their `pub use`).

pub use check::{Topology, TopologyError, check_closed, topology};
pub use trimesh::{Aabb, FaceOrigin, InvalidMesh, Mesh};
