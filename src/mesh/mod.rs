//! Owns the indexed triangle mesh: STL, OBJ and 3MF input, STL and 3MF output,
//! validation, repair, overlapping shells, plane split with capping, connected
//! components and simplification.
//!
//! Knows nothing of printing or of the search.

mod check;
mod components;
mod enclosed;
mod engrave;
mod obj;
mod overlap;
mod repair;
mod simplify;
mod split;
mod stl;
pub mod threemf;
mod trimesh;

pub use check::{NotSolid, Topology, TopologyError, check_closed, into_solid, topology};
pub(crate) use components::{Sets, is_connected};
pub use components::{connected_components, into_components, solid_components};
pub use engrave::{EngraveError, FlatRegion, Outline, Recess, Room, engrave, sink};
pub use obj::{ObjError, parse_obj};
pub use overlap::{Overlap, overlapping_shells};
pub use repair::{RepairReport, Unrepairable, repair};
pub use simplify::{Simplified, simplify};
pub use split::{CapError, Pieces, Plane, Split, SplitError, snap_tolerance, split, split_pieces};
pub(crate) use split::{TrackedHalf, split_tracked, split_whole};
pub use stl::{
    StlError, StlErrorKind, StlFile, StlFormat, parse_stl, read_stl, write_stl, write_stl_to,
};
pub use trimesh::{Aabb, FaceOrigin, InvalidMesh, Mesh};

/// Analytic shapes for unit tests across the crate.
#[cfg(test)]
pub(crate) use trimesh::tests::{cuboid, merged};
