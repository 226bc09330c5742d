//! Dowel connectors: matching blind holes drilled into the two pieces of every joint,
//! and a separate pin for each pair of holes.
//!
//! Separate pins, not plugs fused to one piece, keep every cut face flat, so a cut face
//! can still be the face a piece prints on. The holes are shaped for the print pose of
//! the piece they are drilled into (see [`hole`]), and the clearances widen the holes,
//! never shrink the pins: a user calibrates one number for their printer.
//!
//! A joint is one island of a cut's section shared by two pieces. Connectors go where
//! both pieces have room: inside the island shrunk by the hole radius and the minimum
//! wall, with material behind the face for the hole plus a wall, away from the other
//! holes; spread by farthest-point choice over a grid of the island.

use glam::DVec3;
use rayon::prelude::*;

use crate::mesh::{EngraveError, FaceOrigin, FlatRegion, Mesh, Plane, sink};

pub mod hole;
pub mod pin;
mod place;
mod room;

pub use hole::{Hole, hole};
pub use pin::pin_mesh;
pub use room::joint_shortfall;

/// Which connectors to make.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ConnectorKind {
    /// Blind holes in both pieces and a separate pin.
    #[default]
    Dowel,
    /// None: the pieces are glued.
    None,
}

/// Settings of the connectors (`[connectors]` in `cleave.toml`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConnectorOptions {
    /// Which kind.
    pub kind: ConnectorKind,
    /// Pin diameter (mm); `None` scales it with the joint (0.15·√area, 3–10 mm).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub diameter_mm: Option<f64>,
    /// Radial clearance added to the holes (mm).
    pub clearance_mm: f64,
    /// Depth clearance added to the holes, in total over both (mm): a pin never
    /// bottoms out.
    pub depth_clearance_mm: f64,
    /// Least material between a hole and any surface of its piece (mm).
    pub min_wall_mm: f64,
    /// Most connectors in one joint.
    pub max_per_joint: u32,
}

impl Default for ConnectorOptions {
    fn default() -> Self {
        ConnectorOptions {
            kind: ConnectorKind::Dowel,
            diameter_mm: None,
            clearance_mm: 0.15,
            depth_clearance_mm: 0.3,
            // About four perimeters of a 0.4 mm nozzle.
            min_wall_mm: 1.6,
            max_per_joint: 8,
        }
    }
}

/// Smallest and largest automatic pin diameter (mm).
pub const AUTO_DIAMETER_MM: (f64, f64) = (3.0, 10.0);

impl ConnectorOptions {
    /// Whether connectors are made at all.
    pub fn enabled(&self) -> bool {
        self.kind == ConnectorKind::Dowel
    }

    /// The pin diameter for a joint of `area_mm2`: the set one, or 0.15·√area clamped
    /// to [`AUTO_DIAMETER_MM`] and rounded to half millimetres, so pins come in few sizes.
    pub fn diameter_for(&self, area_mm2: f64) -> f64 {
        self.diameter_mm.unwrap_or_else(|| {
            let d = (0.15 * area_mm2.max(0.0).sqrt()).clamp(AUTO_DIAMETER_MM.0, AUTO_DIAMETER_MM.1);
            (d * 2.0).round() / 2.0
        })
    }

    /// Radius of the clear disc a connector of `diameter_mm` needs on the face: hole
    /// and wall.
    pub fn footprint_radius(&self, diameter_mm: f64) -> f64 {
        0.5 * diameter_mm + self.clearance_mm + self.min_wall_mm
    }

    /// The smallest footprint any connector can have (the one a joint must hold).
    pub fn least_footprint_radius(&self) -> f64 {
        self.footprint_radius(self.diameter_mm.unwrap_or(AUTO_DIAMETER_MM.0))
    }
}

/// One connector: a pin in a hole in each of two pieces.
#[derive(Clone, Debug, PartialEq)]
pub struct Connector {
    /// The cut (index into the decomposition's cuts).
    pub cut: usize,
    /// The two pieces: `a` on the cut's negative side, `b` on its positive side.
    pub pieces: [usize; 2],
    /// Centre of the holes' openings, on the cut plane, in the model's frame.
    pub position: DVec3,
    /// Unit axis, from `a` into `b` (the cut's normal).
    pub axis: DVec3,
    /// Pin diameter (mm).
    pub diameter_mm: f64,
    /// How far the pin goes into `a` and into `b` (mm); each hole is deeper by half
    /// the depth clearance.
    pub depth_mm: [f64; 2],
    /// Radial clearance of the holes (mm).
    pub clearance_mm: f64,
    /// Which pin it takes (index into the pins).
    pub pin: usize,
}

/// One size of pin, and how many of it the model needs.
#[derive(Clone, Debug, PartialEq)]
pub struct PinSize {
    /// Diameter across the corners (mm).
    pub diameter_mm: f64,
    /// Length (mm).
    pub length_mm: f64,
    /// How many.
    pub count: usize,
}

impl PinSize {
    /// The file it is written to, e.g. `pin-5.0x15.0mm-x4.stl`.
    pub fn file_name(&self) -> String {
        format!(
            "pin-{:.1}x{:.1}mm-x{}.stl",
            self.diameter_mm, self.length_mm, self.count
        )
    }

    /// The pin, lying on a flat side on z = 0.
    pub fn mesh(&self) -> Mesh {
        pin_mesh(self.diameter_mm, self.length_mm)
    }
}

/// One joint: an island of a cut's section that two pieces share.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// The cut.
    pub cut: usize,
    /// The pieces, as in [`Connector::pieces`].
    pub pieces: [usize; 2],
    /// Area of the shared island (mm²).
    pub area_mm2: f64,
    /// Connectors placed in it; 0 means the joint can only be glued.
    pub connectors: usize,
}

/// The connectors of a decomposition.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Connectors {
    /// Every connector.
    pub connectors: Vec<Connector>,
    /// The pin sizes they take.
    pub pins: Vec<PinSize>,
    /// Every joint, with or without connectors.
    pub joints: Vec<Joint>,
}

/// Why the holes could not be drilled.
#[derive(Debug, thiserror::Error)]
#[error("drilling the connector holes of cut {cut} into piece {piece} failed: {source}")]
pub struct DrillError {
    /// The piece (from 0).
    pub piece: usize,
    /// The cut.
    pub cut: usize,
    /// Why.
    pub source: EngraveError,
}

/// Distance from `p` to the segment `a`–`b`.
fn segment_distance(p: DVec3, a: DVec3, b: DVec3) -> f64 {
    let ab = b - a;
    p.distance(nearest_on_segment(p, a, ab, ab.length_squared()))
}

/// The point of the segment from `a` along `ab` (of squared length `length_squared`)
/// nearest `p`.
fn nearest_on_segment(p: DVec3, a: DVec3, ab: DVec3, length_squared: f64) -> DVec3 {
    let t = ((p - a).dot(ab) / length_squared.max(f64::MIN_POSITIVE)).clamp(0.0, 1.0);
    a + ab * t
}

/// Places connectors in every joint of `pieces` (closed meshes in the model's frame,
/// their cap faces tagged by cut index into `cuts`) and drills their holes; `ups` are
/// the pieces' build directions, `critical_deg` the overhang rule's angle.
pub fn add_connectors(
    pieces: &mut [Mesh],
    ups: &[DVec3],
    cuts: &[Plane],
    options: &ConnectorOptions,
    critical_deg: f64,
) -> Result<Connectors, DrillError> {
    if !options.enabled() || cuts.is_empty() {
        return Ok(Connectors::default());
    }
    let planned = place::plan(pieces, ups, cuts, options, critical_deg);
    // Each piece drilled on its own thread; the first failure in piece order is the
    // one reported, as one after the other would.
    let drilled: Vec<Result<(), DrillError>> = pieces
        .par_iter_mut()
        .enumerate()
        .map(|(piece, mesh)| {
            for cut in 0..cuts.len() {
                let recesses: Vec<_> = planned
                    .holes
                    .iter()
                    .filter(|h| h.piece == piece && h.cut == cut)
                    .map(|h| h.hole.recess.clone())
                    .collect();
                if recesses.is_empty() {
                    continue;
                }
                let region = FlatRegion::of_cut(mesh, cut as u32).ok_or(DrillError {
                    piece,
                    cut,
                    source: EngraveError::OutsideRegion,
                })?;
                *mesh = sink(mesh, &region, &recesses, FaceOrigin::Hole(cut as u32))
                    .map_err(|source| DrillError { piece, cut, source })?;
            }
            Ok(())
        })
        .collect();
    drilled.into_iter().collect::<Result<(), _>>()?;
    Ok(planned.connectors)
}
