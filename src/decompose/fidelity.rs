//! How finely the search sees the model: the mesh it searches on, and the mesh the
//! chosen solution is polished on.

use crate::mesh::{Mesh, simplify};

/// Default size of the search mesh (triangles): see [`Fidelity::Triangles`].
pub const DEFAULT_SEARCH_TRIANGLES: usize = 8_000;

/// The polish mesh is at most this many times the search mesh (80 k triangles by
/// default): the full mesh when it is no larger, a copy of that size otherwise, whose
/// polish would otherwise cost more than the search. The last mm² are in the full
/// mesh's own facets, which no copy has: on the full bunny (70 k), over three seeds,
/// the polish reached 102.6–103.9 mm² on the full mesh and 103.7–105.0 on a 64 k copy.
const POLISH_SCALE: usize = 10;

/// The search scouts on a copy of about this many triangles when the search mesh has
/// at least [`SCOUT_SCALE`] times as many, and refines what it found on the search
/// mesh (`search::refine`). Measured over three seeds: the six full models took
/// 1.7–7.4 s where the search at 8,000 triangles alone took 6.7–10.5 s, with results
/// as good; at 2,000 horse_10pct's second and third cuts were lost (its best with
/// ≤ 3 cuts 24.2 mm² instead of 13.4): a coarser copy smooths their features away.
const SCOUT_TRIANGLES: usize = 3_000;
/// See [`SCOUT_TRIANGLES`]: a smaller search mesh is searched as it is, since a copy
/// less than half its size would save little.
const SCOUT_SCALE: usize = 2;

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

/// Whether the search scouts on a coarser copy of a search mesh of `search_triangles`.
pub(super) fn scouts_on_copy(search_triangles: usize) -> bool {
    search_triangles >= SCOUT_SCALE * SCOUT_TRIANGLES
}

/// The vertex fraction of the copy the search scouts on, when it does.
pub(super) fn scout_fraction(model: &Mesh) -> f64 {
    fraction_for(model, SCOUT_TRIANGLES)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_meshes::synthetic_solid;

    #[test]
    fn only_a_search_mesh_twice_the_scout_size_is_scouted_on_a_copy() {
        let Some(torus) = synthetic_solid("torus") else {
            return;
        };
        let faces = torus.face_count() as f64;
        assert!(scouts_on_copy(8000), "an 8,000-triangle search scouts");
        let f = scout_fraction(&torus);
        assert!((f * faces - SCOUT_TRIANGLES as f64).abs() < 1.0, "{f}");
        assert!(!scouts_on_copy(2 * SCOUT_TRIANGLES - 1));
        let scouted = resample(&torus, f);
        assert!(scouted.simplified && scouted.closed);
        let n = scouted.mesh.face_count() as f64;
        assert!((0.8..=1.2).contains(&(n / SCOUT_TRIANGLES as f64)), "{n}");
    }

    #[test]
    fn the_polish_runs_on_the_full_mesh_up_to_its_scale() {
        let Some(torus) = synthetic_solid("torus") else {
            return;
        };
        let faces = torus.face_count();
        assert_eq!(polish_fraction(&torus, faces.div_ceil(POLISH_SCALE)), 1.0);
        assert!(polish_fraction(&torus, faces / POLISH_SCALE - 1) < 1.0);
    }
}
