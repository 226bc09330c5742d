//! How finely the search sees the model: the mesh it searches on, and the mesh the
//! chosen solution is polished on.

use crate::mesh::{Mesh, simplify};

/// Default size of the search mesh (triangles): see [`Fidelity::Triangles`].
pub const DEFAULT_SEARCH_TRIANGLES: usize = 8_000;

/// The polish mesh is at most this many times the search mesh: the full mesh when it
/// is no larger, a mid-resolution copy otherwise (a 100 k-triangle scan polished at
/// full resolution would cost more than the search).
const POLISH_SCALE: usize = 4;

/// How finely the search sees the model.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub enum Fidelity {
    /// Search a copy simplified to about this many triangles, and a model with fewer
    /// as given: the size at which the search ranks solutions as the full mesh does.
    Triangles(usize),
    /// Search a copy keeping this fraction of the vertices (1 = as given), whatever
    /// the model's size.
    Ratio(f64),
}

impl Default for Fidelity {
    fn default() -> Self {
        Fidelity::Triangles(DEFAULT_SEARCH_TRIANGLES)
    }
}

impl Fidelity {
    /// The fraction of `model`'s vertices the search mesh keeps (1 = the model itself).
    pub fn vertex_fraction(&self, model: &Mesh) -> f64 {
        match *self {
            Fidelity::Ratio(r) => r,
            Fidelity::Triangles(n) => fraction_for(model, n),
        }
    }
}

/// A mesh for the search or the polish: the model itself, or a closed simplified copy.
pub(super) struct Resampled {
    /// The mesh.
    pub mesh: Mesh,
    /// Whether it is a simplified copy (and so slightly smaller than the model).
    pub simplified: bool,
    /// Whether it is closed (a simplification that broke it fell back to the model).
    pub closed: bool,
}

/// `model` at `vertex_fraction` of its vertices (1 or more: the model itself).
pub(super) fn resample(model: &Mesh, vertex_fraction: f64) -> Resampled {
    if vertex_fraction >= 1.0 {
        return Resampled {
            mesh: model.clone(),
            simplified: false,
            closed: true,
        };
    }
    let s = simplify(model, vertex_fraction);
    Resampled {
        simplified: !s.fell_back && s.target_fraction < 1.0,
        mesh: s.mesh,
        closed: s.closed,
    }
}

/// The vertex fraction of the mesh the chosen solution is polished on: the full model
/// unless it is more than [`POLISH_SCALE`] times the search mesh.
pub(super) fn polish_fraction(model: &Mesh, search_triangles: usize) -> f64 {
    fraction_for(model, POLISH_SCALE * search_triangles.max(1))
}

/// The vertex fraction that leaves `model` with about `triangles` triangles (1 when it
/// has no more than that). A closed mesh has about twice as many faces as vertices,
/// so the face ratio is the vertex ratio.
fn fraction_for(model: &Mesh, triangles: usize) -> f64 {
    let faces = model.face_count();
    if faces <= triangles {
        1.0
    } else {
        triangles as f64 / faces as f64
    }
}
