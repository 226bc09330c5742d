//! Owns what makes a piece printable: overhang area for a build direction, the best
//! stable print pose, and placement on the bed.
//!
//! Knows nothing of the search.

mod error;
mod fit;
mod hull;
mod overhang;
mod pose;
mod quickhull;

pub use error::PoseError;
pub(crate) use hull::HullSeed;
pub(crate) use overhang::Parts;
pub use overhang::{
    Overhang, OverhangEvaluator, OverhangOptions, overhang_area, overhanging_faces,
};
pub(crate) use pose::best_pose_on;
pub use pose::{Pose, PoseMode, PoseOptions, best_pose, place_on_bed};
