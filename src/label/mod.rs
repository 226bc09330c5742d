//! Piece numbers engraved into a cut face, so the part in the user's hand says which
//! piece of the sheet it is.
//!
//! Which face: a cut face that does not rest on the bed and does not overhang (a recess
//! there prints like the face itself), else an overhanging one, else the bed face (the
//! recess then bridges, and the number is kept small). Among equals the roomiest wins.
//! The number is as large as the face allows, up to [`LabelOptions::max_height_mm`].

use glam::DVec3;

use crate::mesh::{EngraveError, FaceOrigin, FlatRegion, Mesh, engrave};

pub mod glyph;

/// How piece numbers are engraved.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LabelOptions {
    /// Depth of the recess (mm): about two layers, felt and seen but not weakening.
    pub depth_mm: f64,
    /// Smallest digit height still legible on a print (mm).
    pub min_height_mm: f64,
    /// Largest digit height (mm).
    pub max_height_mm: f64,
    /// Largest digit height in a face that rests on the bed (mm): there the recess is
    /// a bridge and counts as overhang, so it is kept small.
    pub max_bed_height_mm: f64,
    /// Clear space kept between the number and the face's edges (mm).
    pub margin_mm: f64,
    /// Material left behind the recess floor at least (mm).
    pub backing_mm: f64,
}

impl Default for LabelOptions {
    fn default() -> Self {
        LabelOptions {
            depth_mm: 0.4,
            min_height_mm: 4.0,
            max_height_mm: 12.0,
            max_bed_height_mm: 6.0,
            margin_mm: 1.5,
            backing_mm: 0.8,
        }
    }
}

/// A number engraved into a piece.
#[derive(Clone, Debug, PartialEq)]
pub struct Label {
    /// The text.
    pub text: String,
    /// The cap id ([`FaceOrigin::Cap`]) of the face that carries it.
    pub cut: u32,
    /// Digit height (mm).
    pub height_mm: f64,
    /// Recess depth (mm).
    pub depth_mm: f64,
    /// Volume the recess removed (mm³).
    pub recess_mm3: f64,
}

/// Why a piece got no number.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Unlabelled {
    /// The piece has no cut face (the model was not cut).
    #[error("the piece has no cut face")]
    NoCutFace,
    /// No cut face has a spot large enough for a legible number.
    #[error(
        "no cut face has room for a legible number ({needed_mm:.0} mm clear spot needed, largest {largest_mm:.1} mm)"
    )]
    TooSmall {
        /// Diameter of the clear spot needed (mm).
        needed_mm: f64,
        /// Diameter of the largest clear spot found (mm).
        largest_mm: f64,
    },
    /// Every face roomy enough was too thin behind, or the recess would not close.
    #[error("no cut face could take the number: {0}")]
    Refused(EngraveError),
}

/// Engraves `text` into one cut face of `placed` (a piece in its print pose, +Z up,
/// resting on z = 0); `bed_tolerance_mm` tells which faces rest on the bed.
pub fn engrave_label(
    placed: &Mesh,
    text: &str,
    bed_tolerance_mm: f64,
    options: &LabelOptions,
) -> Result<(Mesh, Label), Unlabelled> {
    let mut caps: Vec<u32> = placed
        .origins()
        .iter()
        .filter_map(|o| match o {
            FaceOrigin::Cap(c) => Some(*c),
            FaceOrigin::Surface | FaceOrigin::Hole(_) => None,
        })
        .collect();
    caps.sort_unstable();
    caps.dedup();
    if caps.is_empty() {
        return Err(Unlabelled::NoCutFace);
    }
    let low = placed.aabb().map_or(0.0, |b| b.min.z);
    let mut candidates: Vec<(u8, f64, u32, FlatRegion, DVec3)> = Vec::new();
    for cap in caps {
        let Some(region) = FlatRegion::of_cut(placed, cap) else {
            continue;
        };
        let Some(room) = region.roomiest(placed) else {
            continue;
        };
        let n = region.normal;
        let on_bed = n.z < -0.999
            && region.faces.iter().all(|&f| {
                placed
                    .triangle(f)
                    .iter()
                    .all(|p| p.z - low <= bed_tolerance_mm)
            });
        let class = if on_bed {
            2
        } else if n.z < -std::f64::consts::FRAC_1_SQRT_2 {
            1
        } else {
            0
        };
        candidates.push((class, room.radius, cap, region, room.centre));
    }
    candidates.sort_by(|a, b| a.0.cmp(&b.0).then(b.1.total_cmp(&a.1)));
    let width = glyph::text_width(text);
    let min_radius = fitting_radius(width, options.min_height_mm, options.margin_mm);
    let mut refused = None;
    for (class, radius, cap, region, centre) in &candidates {
        let max = if *class == 2 {
            options.max_bed_height_mm
        } else {
            options.max_height_mm
        };
        let height = fitting_height(width, *radius, options.margin_mm).min(max);
        if height < options.min_height_mm {
            continue;
        }
        let outlines = lay_out(text, *centre, region.normal, height);
        match engrave(
            placed,
            region,
            &outlines,
            options.depth_mm,
            options.backing_mm,
        ) {
            Ok(mesh) => {
                let recess_mm3 = placed.signed_volume() - mesh.signed_volume();
                let label = Label {
                    text: text.to_owned(),
                    cut: *cap,
                    height_mm: height,
                    depth_mm: options.depth_mm,
                    recess_mm3,
                };
                return Ok((mesh, label));
            }
            Err(e) => refused = Some(e),
        }
    }
    Err(match refused {
        Some(e) => Unlabelled::Refused(e),
        None => Unlabelled::TooSmall {
            needed_mm: 2.0 * min_radius,
            largest_mm: 2.0 * candidates.iter().map(|c| c.1).fold(0.0, f64::max),
        },
    })
}

/// Radius of the disc a `width`-wide (per unit height) text of `height` needs, with
/// `margin` all round.
fn fitting_radius(width: f64, height: f64, margin: f64) -> f64 {
    (width * height / 2.0 + margin).hypot(height / 2.0 + margin)
}

/// The largest height whose text box, with `margin`, fits in a disc of `radius`: the
/// positive root of `(w·h/2 + m)² + (h/2 + m)² = r²`.
fn fitting_height(width: f64, radius: f64, margin: f64) -> f64 {
    let (a, b) = (width / 2.0, 0.5);
    let qa = a * a + b * b;
    let qb = 2.0 * margin * (a + b);
    let qc = 2.0 * margin * margin - radius * radius;
    let disc = qb * qb - 4.0 * qa * qc;
    if qc >= 0.0 || disc < 0.0 {
        return 0.0;
    }
    (-qb + disc.sqrt()) / (2.0 * qa)
}

/// The text's segments on the plane through `centre` with outward normal `n`, upright:
/// the text's up is the build direction where the face is steep enough to show one,
/// and it reads the right way round seen from outside.
fn lay_out(text: &str, centre: DVec3, n: DVec3, height: f64) -> Vec<Vec<DVec3>> {
    let level = |d: DVec3| (d - n * n.dot(d)).try_normalize();
    let up = if n.z.abs() < 0.99 {
        level(DVec3::Z)
    } else {
        None
    }
    .or_else(|| level(DVec3::Y))
    .unwrap_or_else(|| n.any_orthonormal_vector());
    // (right, up, n) right-handed: counter-clockwise glyphs stay counter-clockwise seen
    // from outside.
    let right = up.cross(n);
    let width = glyph::text_width(text);
    glyph::outline(text)
        .into_iter()
        .map(|poly| {
            poly.into_iter()
                .map(|q| {
                    centre + right * ((q.x - width / 2.0) * height) + up * ((q.y - 0.5) * height)
                })
                .collect()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{Plane, Split, check_closed, cuboid, split};
    use crate::printability::{OverhangOptions, overhang_area};

    /// A 60 × 40 × 30 box cut at x = 20: the part on the +x side, resting on z = 0 with
    /// its cut face (cut 3) standing upright, facing −x.
    fn upright_cut_face() -> Mesh {
        let cube = cuboid(DVec3::ZERO, DVec3::new(60.0, 40.0, 30.0));
        let plane = Plane {
            point: DVec3::new(20.0, 0.0, 0.0),
            normal: DVec3::X,
        };
        match split(&cube, &plane, 3, 1e-9).unwrap() {
            Split::Both { positive, .. } => positive,
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn the_height_found_fits_the_disc_exactly() {
        let w = glyph::text_width("12");
        let h = fitting_height(w, 10.0, 1.5);
        assert!((fitting_radius(w, h, 1.5) - 10.0).abs() < 1e-9);
        assert_eq!(fitting_height(w, 1.0, 1.5), 0.0);
    }

    #[test]
    fn a_number_on_an_upright_cut_face_keeps_the_piece_closed() {
        let piece = upright_cut_face();
        let (engraved, label) = engrave_label(&piece, "7", 0.2, &LabelOptions::default()).unwrap();
        check_closed(&engraved).unwrap();
        assert_eq!(label.cut, 3);
        assert_eq!(label.height_mm, LabelOptions::default().max_height_mm);
        let removed = piece.signed_volume() - engraved.signed_volume();
        assert!((removed - label.recess_mm3).abs() < 1e-9 && removed > 0.0);
        // A "7" is three segments, each a hexagon: the recess adds 3 × (6 walls × 2 +
        // 4 floor) faces, and the face itself is triangulated anew around the holes.
        assert!(engraved.face_count() > piece.face_count() + 3 * 16);
        // Its walls are upright, so the only new overhang is the roofs of the recess
        // (the walls facing down), a sliver of the recess depth.
        let opts = OverhangOptions::default();
        let added =
            overhang_area(&engraved, DVec3::Z, &opts) - overhang_area(&piece, DVec3::Z, &opts);
        assert!(
            added >= 0.0 && added < 3.0 * 0.4 * label.height_mm,
            "{added}"
        );
    }

    #[test]
    fn a_face_too_small_is_skipped_with_the_reason() {
        let cube = cuboid(DVec3::ZERO, DVec3::new(3.0, 3.0, 3.0));
        let plane = Plane {
            point: DVec3::new(1.5, 0.0, 0.0),
            normal: DVec3::X,
        };
        let Split::Both { positive, .. } = split(&cube, &plane, 0, 1e-9).unwrap() else {
            panic!()
        };
        let err = engrave_label(&positive, "1", 0.2, &LabelOptions::default()).unwrap_err();
        assert!(matches!(err, Unlabelled::TooSmall { .. }), "{err}");
        let uncut = cuboid(DVec3::ZERO, DVec3::ONE);
        assert_eq!(
            engrave_label(&uncut, "1", 0.2, &LabelOptions::default()).unwrap_err(),
            Unlabelled::NoCutFace
        );
    }
}
