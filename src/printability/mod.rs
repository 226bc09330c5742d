//! Owns what makes a piece printable: overhang area for a build direction, the best
//! stable print pose, and placement on the bed.
//!
//! Knows nothing of the search.

mod error;
mod fit;
mod hull;
mod overhang;
mod pose;

pub use error::PoseError;
pub use overhang::{
    Overhang, OverhangEvaluator, OverhangOptions, overhang_area, overhanging_faces,
};
pub use pose::{Pose, PoseMode, PoseOptions, best_pose, place_on_bed};

#[cfg(test)]
pub(crate) mod test_meshes {
    //! Loads the shared test meshes for unit tests.

    use crate::mesh::{Mesh, read_stl};

    /// Reads `meshes/REL` from the shared folder, e.g. `decimated/bunny_10pct.stl`.
    pub(crate) fn load(rel: &str) -> Mesh {
        let path = format!("{}/../shared/meshes/{rel}", env!("CARGO_MANIFEST_DIR"));
        read_stl(path.as_ref())
            .unwrap_or_else(|e| panic!("test mesh {rel}: {e}"))
            .mesh
    }

    /// A synthetic shape from `synthetic/NAME.stl`.
    pub(crate) fn synthetic(name: &str) -> Mesh {
        load(&format!("synthetic/{name}.stl"))
    }
}
