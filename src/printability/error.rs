//! Why a piece has no print pose.

use parry3d_f64::transformation::ConvexHullError;

/// Why no pose could be found: the input is not a solid.
#[derive(Debug, PartialEq, thiserror::Error)]
pub enum PoseError {
    /// The mesh has no faces with area.
    #[error("the mesh has no faces with area")]
    Empty,
    /// A solid needs at least four corners.
    #[error("the mesh uses only {points} vertices; a solid needs at least 4")]
    TooFewPoints {
        /// Vertices the faces use.
        points: usize,
    },
    /// All vertices lie in one plane (or on a line).
    #[error("the mesh is flat: its convex hull encloses {volume_mm3:e} mm³")]
    Flat {
        /// Volume of the convex hull.
        volume_mm3: f64,
    },
    /// parry could not build the convex hull.
    #[error("convex hull failed")]
    Hull(#[from] ConvexHullError),
}
