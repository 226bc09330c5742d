//! Owns the indexed triangle mesh: STL input and output, validation, plane split with
//! capping, connected components and simplification.
//!
//! Knows nothing of printing or of the search.

mod check;
mod components;
mod split;
mod trimesh;

pub use components::connected_components;
pub use split::{CapError, Pieces, Plane, Split, SplitError, snap_tolerance, split, split_pieces};
pub use check::{Topology, TopologyError, check_closed, topology};
pub use trimesh::{Aabb, FaceOrigin, InvalidMesh, Mesh};
