//! Lays pieces out together on printer beds ("plates") so several print in one go.
//!
//! Pieces arrive in their print pose (resting on z = 0, yaw already chosen), so the packer
//! only sees each piece's axis-aligned x/y bounding rectangle and may add a quarter turn.
//! Packing is a skyline bottom-left first-fit over the plates opened so far, with the
//! largest pieces first.

use glam::DVec3;

use crate::mesh::Mesh;

/// Where one piece goes on a plate.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Placement {
    /// Index of the piece in the slice given to [`arrange`].
    pub piece: usize,
    /// Quarter turns about +Z applied before moving (0 or 1).
    pub quarter_turns: u8,
    /// Offset added after turning (mm), z = 0: a vertex `v` lands at `turn(v) + offset`.
    ///
    /// It is the whole translation, not the footprint's corner: the placed footprint is
    /// `[turned_min + offset, turned_max + offset]`, where `turned_*` are the x/y
    /// corners of the piece's bounding box after the turn (about the origin).
    pub offset: DVec3,
}

/// One bed's worth of pieces.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Plate {
    /// The pieces on this plate, ordered by piece index.
    pub placements: Vec<Placement>,
    /// The footprint of everything on it (mm): min and max corners in x/y.
    pub extent: [[f64; 2]; 2],
}

/// An x/y rectangle as `[min, max]` corners.
type Rect = [[f64; 2]; 2];

/// How far (mm) a footprint may poke past the bed margins and still count as fitting.
///
/// A piece cut to exactly the usable width measures `max − min`, which rounding can
/// push a few ulps over; a nanometre is far below any printer's resolution.
const FIT_SLACK: f64 = 1e-9;

/// Arranges pieces into as few plates as a simple packer manages.
///
/// `bed` is the bed's x/y size (mm), the plate is laid out in [0, bed.x] × [0, bed.y];
/// `gap` is the clearance between pieces and from the bed edge (mm).
///
/// Pieces go largest first (longer footprint side, then shorter side, then index) onto the
/// first plate with room, at the spot whose top edge is lowest, turned a quarter if that
/// spot is lower. A piece that fits the bed with its margins in neither turn gets a plate of
/// its own, unturned and centred on the bed: such a piece may still fit diagonally, which
/// the pose search has checked. Plates are ordered by the smallest piece index they hold.
///
/// A negative or non-finite `gap` counts as 0; a bed side that is not finite counts as 0,
/// which makes every piece oversize.
pub fn arrange(pieces: &[&Mesh], bed: [f64; 2], gap: f64) -> Vec<Plate> {
    let gap = if gap.is_finite() { gap.max(0.0) } else { 0.0 };
    let bed = bed.map(|b| if b.is_finite() { b.max(0.0) } else { 0.0 });
    let feet: Vec<[Rect; 2]> = pieces
        .iter()
        .map(|m| [footprint(m, 0), footprint(m, 1)])
        .collect();

    let mut order: Vec<usize> = (0..pieces.len()).collect();
    let key = |i: usize| {
        let [w, h] = size(&feet[i][0]);
        (w.max(h), w.min(h))
    };
    order.sort_by(|&a, &b| {
        let (ka, kb) = (key(a), key(b));
        kb.0.total_cmp(&ka.0)
            .then(kb.1.total_cmp(&ka.1))
            .then(a.cmp(&b))
    });

    // Each rectangle is grown by `gap` on its right and top and the bed's usable area by
    // `gap` too: inflated rectangles that merely touch then keep `gap` between the real
    // ones, and the last one still ends `gap` short of the far edge.
    let (width, height) = (bed[0] - gap, bed[1] - gap);
    let mut sheets: Vec<Sheet> = Vec::new();
    for i in order {
        let found = sheets.iter().enumerate().find_map(|(s, sheet)| {
            let sky = sheet.sky.as_ref()?;
            best_spot(sky, &feet[i], gap).map(|spot| (s, spot))
        });
        let (s, spot) = match found {
            Some(hit) => hit,
            None => {
                let sky = Skyline::new(width, height);
                match best_spot(&sky, &feet[i], gap) {
                    Some(spot) => {
                        sheets.push(Sheet {
                            sky: Some(sky),
                            placements: Vec::new(),
                        });
                        (sheets.len() - 1, spot)
                    }
                    None => {
                        let [[x0, y0], [x1, y1]] = feet[i][0];
                        let offset =
                            DVec3::new(0.5 * (bed[0] - x0 - x1), 0.5 * (bed[1] - y0 - y1), 0.0);
                        sheets.push(Sheet {
                            sky: None,
                            placements: vec![Placement {
                                piece: i,
                                quarter_turns: 0,
                                offset,
                            }],
                        });
                        continue;
                    }
                }
            }
        };
        let sheet = &mut sheets[s];
        if let Some(sky) = sheet.sky.as_mut() {
            sky.insert(spot.x, spot.y, spot.w, spot.h);
        }
        let [lo, _] = feet[i][spot.quarter_turns as usize];
        sheet.placements.push(Placement {
            piece: i,
            quarter_turns: spot.quarter_turns,
            offset: DVec3::new(gap + spot.x - lo[0], gap + spot.y - lo[1], 0.0),
        });
    }

    let mut plates: Vec<Plate> = sheets
        .into_iter()
        .map(|sheet| {
            let mut placements = sheet.placements;
            placements.sort_by_key(|p| p.piece);
            let extent = placements
                .iter()
                .map(|p| placed(&feet[p.piece][p.quarter_turns as usize], p.offset))
                .reduce(|a, b| {
                    [
                        [a[0][0].min(b[0][0]), a[0][1].min(b[0][1])],
                        [a[1][0].max(b[1][0]), a[1][1].max(b[1][1])],
                    ]
                })
                .unwrap_or_default();
            Plate { placements, extent }
        })
        .collect();
    plates.sort_by_key(|p| p.placements.first().map_or(usize::MAX, |p| p.piece));
    plates
}

/// The pieces of one plate merged into one mesh (each turned and moved as placed), for the slicer.
///
/// Vertices, faces and face origins are concatenated in placement order; each face keeps its
/// [`FaceOrigin`](crate::mesh::FaceOrigin). The merged mesh's bounding box lies within
/// `plate.extent` when the plate came from [`arrange`] with the same pieces.
///
/// `None` if the plate does not belong to these pieces: a placement names a piece
/// outside `pieces`, an offset is not finite, or it holds 2³² vertices or more.
pub fn plate_mesh(pieces: &[&Mesh], plate: &Plate) -> Option<Mesh> {
    let placed: Option<Vec<&Mesh>> = plate
        .placements
        .iter()
        .map(|p| pieces.get(p.piece).copied())
        .collect();
    let placed = placed?;
    let vertex_count: usize = placed.iter().map(|m| m.vertices().len()).sum();
    let face_count: usize = placed.iter().map(|m| m.face_count()).sum();
    // Checked once here, so no `index + base` below can wrap.
    u32::try_from(vertex_count).ok()?;
    let mut vertices = Vec::with_capacity(vertex_count);
    let mut faces = Vec::with_capacity(face_count);
    let mut origins = Vec::with_capacity(face_count);
    for (p, m) in plate.placements.iter().zip(placed) {
        let base = vertices.len() as u32;
        vertices.extend(
            m.vertices()
                .iter()
                .map(|&v| turn(v, p.quarter_turns) + p.offset),
        );
        faces.extend(m.faces().iter().map(|f| f.map(|i| i + base)));
        origins.extend_from_slice(m.origins());
    }
    Mesh::with_origins(vertices, faces, origins).ok()
}

/// `v` turned `quarter_turns` × 90° counter-clockwise about +Z.
///
/// Swapping and negating coordinates is exact, unlike a matrix built from an angle, so
/// the placed vertices' bounding box equals the placed footprint to the bit.
fn turn(v: DVec3, quarter_turns: u8) -> DVec3 {
    match quarter_turns % 4 {
        0 => v,
        1 => DVec3::new(-v.y, v.x, v.z),
        2 => DVec3::new(-v.x, -v.y, v.z),
        _ => DVec3::new(v.y, -v.x, v.z),
    }
}

/// The x/y bounding rectangle of `mesh` after `quarter_turns`; an empty mesh has a
/// point footprint at the origin.
fn footprint(mesh: &Mesh, quarter_turns: u8) -> Rect {
    let Some(b) = mesh.aabb() else {
        return [[0.0; 2]; 2];
    };
    // Each turned coordinate is ± one original coordinate, so the turned box's corners
    // are the turned corners, sorted per axis.
    let (a, c) = (turn(b.min, quarter_turns), turn(b.max, quarter_turns));
    [[a.x.min(c.x), a.y.min(c.y)], [a.x.max(c.x), a.y.max(c.y)]]
}

fn size(r: &Rect) -> [f64; 2] {
    [r[1][0] - r[0][0], r[1][1] - r[0][1]]
}

/// `r` moved by the x/y part of `offset`, computed as [`plate_mesh`] moves vertices.
fn placed(r: &Rect, offset: DVec3) -> Rect {
    [
        [r[0][0] + offset.x, r[0][1] + offset.y],
        [r[1][0] + offset.x, r[1][1] + offset.y],
    ]
}

/// A plate being filled; `sky` is `None` for an oversize piece's plate, which takes nothing more.
struct Sheet {
    sky: Option<Skyline>,
    placements: Vec<Placement>,
}

/// Where the packer puts one inflated rectangle, in skyline coordinates (bed minus the
/// near margin).
#[derive(Clone, Copy, Debug)]
struct Spot {
    x: f64,
    y: f64,
    w: f64,
    h: f64,
    quarter_turns: u8,
}

/// The best spot for a piece with footprints `feet` (unturned, turned) grown by `gap`:
/// the lowest top edge, then the leftmost, then unturned.
fn best_spot(sky: &Skyline, feet: &[Rect; 2], gap: f64) -> Option<Spot> {
    let mut best: Option<Spot> = None;
    for quarter_turns in 0..2u8 {
        let [w, h] = size(&feet[quarter_turns as usize]).map(|s| s + gap);
        if quarter_turns == 1 && best.is_some_and(|b| b.w == w && b.h == h) {
            break; // a square footprint gains nothing from turning
        }
        if let Some((x, y)) = sky.find(w, h) {
            let better = best.is_none_or(|b| (y + h, x) < (b.y + b.h, b.x));
            if better {
                best = Some(Spot {
                    x,
                    y,
                    w,
                    h,
                    quarter_turns,
                });
            }
        }
    }
    best
}

/// The upper outline of what is already placed on a plate, as steps from left to right.
///
/// Nothing is placed below the outline later (that space is lost), which keeps the
/// search to one spot per step.
struct Skyline {
    width: f64,
    height: f64,
    /// Steps by increasing `x`; each runs to the next one's `x`, the last to `width`.
    steps: Vec<Step>,
}

#[derive(Clone, Copy, Debug)]
struct Step {
    x: f64,
    y: f64,
}

impl Skyline {
    fn new(width: f64, height: f64) -> Skyline {
        Skyline {
            width,
            height,
            steps: vec![Step { x: 0.0, y: 0.0 }],
        }
    }

    /// The lowest-topped, then leftmost, spot for a `w` × `h` rectangle with its left edge
    /// on a step, or `None` when it fits nowhere.
    fn find(&self, w: f64, h: f64) -> Option<(f64, f64)> {
        let mut best: Option<(f64, f64)> = None;
        for (i, s) in self.steps.iter().enumerate() {
            let right = s.x + w;
            if right > self.width + FIT_SLACK {
                break; // steps only move right
            }
            // Step edges come from the same sums as `right`, so exact comparison is
            // consistent: a rectangle ending where a step starts does not rest on it.
            let y = self.steps[i + 1..]
                .iter()
                .take_while(|t| t.x < right)
                .fold(s.y, |m, t| m.max(t.y));
            if y + h > self.height + FIT_SLACK {
                continue;
            }
            if best.is_none_or(|(_, by)| y < by) {
                best = Some((s.x, y));
            }
        }
        best
    }

    /// Raises the outline over `[x, x + w)` to `y + h`.
    fn insert(&mut self, x: f64, y: f64, w: f64, h: f64) {
        if w <= 0.0 {
            return;
        }
        // Within `FIT_SLACK` a rectangle may end past the bed; the outline stops there.
        let right = (x + w).min(self.width);
        let mut steps = Vec::with_capacity(self.steps.len() + 2);
        steps.extend(self.steps.iter().filter(|s| s.x < x).copied());
        steps.push(Step { x, y: y + h });
        for (i, s) in self.steps.iter().enumerate() {
            let end = self.steps.get(i + 1).map_or(self.width, |n| n.x);
            if end > right {
                steps.push(Step {
                    x: s.x.max(right),
                    y: s.y,
                });
            }
        }
        steps.dedup_by(|next, prev| next.y == prev.y);
        self.steps = steps;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{FaceOrigin, cuboid};
    use proptest::prelude::*;

    /// Bed of a common printer (mm).
    const BED: [f64; 2] = [250.0, 210.0];
    /// Rounding slack for the checks; the packer's own slack is far smaller.
    const TOL: f64 = 1e-6;

    /// A `w` × `d` × 10 box standing on z = 0, centred at `(cx, cy)`.
    fn slab_at(w: f64, d: f64, cx: f64, cy: f64) -> Mesh {
        cuboid(
            DVec3::new(cx - w / 2.0, cy - d / 2.0, 0.0),
            DVec3::new(cx + w / 2.0, cy + d / 2.0, 10.0),
        )
    }

    fn slab(w: f64, d: f64) -> Mesh {
        slab_at(w, d, 0.0, 0.0)
    }

    /// The placed footprint of `p`, measured on the mesh `plate_mesh` builds for it alone.
    fn measured(pieces: &[&Mesh], p: &Placement) -> Rect {
        let one = Plate {
            placements: vec![*p],
            extent: [[0.0; 2]; 2],
        };
        let b = plate_mesh(pieces, &one).unwrap().aabb().unwrap();
        [[b.min.x, b.min.y], [b.max.x, b.max.y]]
    }

    fn within(inner: &Rect, outer: &Rect) -> bool {
        (0..2).all(|k| inner[0][k] >= outer[0][k] - TOL && inner[1][k] <= outer[1][k] + TOL)
    }

    fn apart(a: &Rect, b: &Rect, gap: f64) -> bool {
        (0..2).any(|k| a[1][k] + gap <= b[0][k] + TOL || b[1][k] + gap <= a[0][k] + TOL)
    }

    fn margins(bed: [f64; 2], gap: f64) -> Rect {
        [[gap, gap], [bed[0] - gap, bed[1] - gap]]
    }

    /// Every invariant `arrange` promises, checked on the meshes `plate_mesh` builds.
    fn check_plates(pieces: &[&Mesh], bed: [f64; 2], gap: f64, plates: &[Plate]) {
        let mut seen = vec![0; pieces.len()];
        for plate in plates {
            assert!(!plate.placements.is_empty());
            let feet: Vec<Rect> = plate
                .placements
                .iter()
                .map(|p| measured(pieces, p))
                .collect();
            for (p, f) in plate.placements.iter().zip(&feet) {
                seen[p.piece] += 1;
                assert!(p.quarter_turns <= 1);
                assert_eq!(p.offset.z, 0.0);
                assert!(within(f, &plate.extent), "{f:?} outside {:?}", plate.extent);
                if within(f, &margins(bed, gap)) {
                    continue;
                }
                // Only a piece too big for the bed either way may cross the margins.
                assert_eq!(plate.placements.len(), 1, "oversize piece shares a plate");
                assert_eq!(p.quarter_turns, 0);
                let [w, h] = size(f);
                let (uw, uh) = (bed[0] - 2.0 * gap, bed[1] - 2.0 * gap);
                assert!(
                    (w > uw || h > uh) && (h > uw || w > uh),
                    "{w}×{h} would fit"
                );
                let centre = [0.5 * (f[0][0] + f[1][0]), 0.5 * (f[0][1] + f[1][1])];
                assert!((centre[0] - bed[0] / 2.0).abs() < TOL);
                assert!((centre[1] - bed[1] / 2.0).abs() < TOL);
            }
            for (i, a) in feet.iter().enumerate() {
                for b in &feet[i + 1..] {
                    assert!(apart(a, b, gap), "{a:?} and {b:?} closer than {gap}");
                }
            }
            let union = feet
                .iter()
                .copied()
                .reduce(|a, b| {
                    [
                        [a[0][0].min(b[0][0]), a[0][1].min(b[0][1])],
                        [a[1][0].max(b[1][0]), a[1][1].max(b[1][1])],
                    ]
                })
                .unwrap();
            assert!(
                within(&plate.extent, &union),
                "extent larger than its pieces"
            );
        }
        assert!(seen.iter().all(|&n| n == 1), "pieces placed {seen:?} times");
        assert!(plates.len() <= pieces.len());
    }

    #[test]
    fn no_pieces_give_no_plates() {
        assert!(arrange(&[], BED, 5.0).is_empty());
    }

    #[test]
    fn four_small_boxes_share_one_plate() {
        let boxes: Vec<Mesh> = (0..4).map(|_| slab(50.0, 50.0)).collect();
        let pieces: Vec<&Mesh> = boxes.iter().collect();
        let plates = arrange(&pieces, BED, 5.0);
        check_plates(&pieces, BED, 5.0, &plates);
        assert_eq!(plates.len(), 1);
        assert_eq!(plates[0].placements.len(), 4);
    }

    #[test]
    fn boxes_that_cannot_share_go_on_separate_plates() {
        let boxes = [slab(150.0, 150.0), slab(150.0, 150.0)];
        let pieces: Vec<&Mesh> = boxes.iter().collect();
        let plates = arrange(&pieces, BED, 5.0);
        check_plates(&pieces, BED, 5.0, &plates);
        assert_eq!(plates.len(), 2);
        assert_eq!(plates[0].placements[0].piece, 0);
        assert_eq!(plates[1].placements[0].piece, 1);
    }

    #[test]
    fn a_fifth_box_overflows_onto_a_second_plate() {
        // 2 × 2 of these fill the 240 × 200 usable area; turned they fit only 2.
        let boxes: Vec<Mesh> = (0..5).map(|_| slab(100.0, 90.0)).collect();
        let pieces: Vec<&Mesh> = boxes.iter().collect();
        let plates = arrange(&pieces, BED, 5.0);
        check_plates(&pieces, BED, 5.0, &plates);
        let counts: Vec<usize> = plates.iter().map(|p| p.placements.len()).collect();
        assert_eq!(counts, [4, 1]);
    }

    #[test]
    fn bar_flush_with_the_margins_fits_unturned() {
        let bar = slab(240.0, 20.0);
        let plates = arrange(&[&bar], BED, 5.0);
        check_plates(&[&bar], BED, 5.0, &plates);
        assert_eq!(plates.len(), 1);
        assert_eq!(plates[0].placements[0].quarter_turns, 0);
        assert_eq!(plates[0].extent, [[5.0, 5.0], [245.0, 25.0]]);
    }

    #[test]
    fn bar_that_fits_only_turned_is_turned() {
        // 230 mm along y exceeds the 200 mm usable depth but not the 240 mm width.
        let bar = slab_at(20.0, 230.0, 3.0, -7.0);
        let plates = arrange(&[&bar], BED, 5.0);
        check_plates(&[&bar], BED, 5.0, &plates);
        assert_eq!(plates.len(), 1);
        let p = plates[0].placements[0];
        assert_eq!(p.quarter_turns, 1);
        assert!(within(&plates[0].extent, &margins(BED, 5.0)));
    }

    #[test]
    fn turning_lets_two_pieces_share_a_plate() {
        // Unturned, the 40 × 100 piece cannot stand beside or on the 100 × 60 one on a
        // 102 × 102 usable area; turned it lies on top, leaving exactly the gap.
        let bed = [106.0, 106.0];
        let wide = slab(100.0, 60.0);
        let tall = slab(40.0, 100.0);
        let pieces = [&wide, &tall];
        let plates = arrange(&pieces, bed, 2.0);
        check_plates(&pieces, bed, 2.0, &plates);
        assert_eq!(plates.len(), 1);
        let turns: Vec<u8> = plates[0]
            .placements
            .iter()
            .map(|p| p.quarter_turns)
            .collect();
        assert_eq!(turns, [0, 1]);
    }

    #[test]
    fn bar_longer_than_the_bed_gets_its_own_centred_plate() {
        let bar = slab_at(300.0, 10.0, 4.0, 2.0);
        let small = [slab(30.0, 30.0), slab(40.0, 20.0)];
        let pieces = [&small[0], &bar, &small[1]];
        let plates = arrange(&pieces, BED, 5.0);
        check_plates(&pieces, BED, 5.0, &plates);
        assert_eq!(plates.len(), 2);
        assert_eq!(plates[0].placements.len(), 2);
        let alone = &plates[1];
        assert_eq!(alone.placements.len(), 1);
        let p = alone.placements[0];
        assert_eq!((p.piece, p.quarter_turns), (1, 0));
        assert_eq!(p.offset, DVec3::new(121.0, 103.0, 0.0));
        assert_eq!(alone.extent, [[-25.0, 100.0], [275.0, 110.0]]);
    }

    #[test]
    fn merged_mesh_keeps_faces_volumes_origins_and_extent() {
        let mut capped = slab_at(20.0, 230.0, 3.0, -7.0); // will be turned
        capped.map_origins(|_| FaceOrigin::Cap(7));
        let boxes = [slab(60.0, 40.0), capped, slab_at(30.0, 30.0, -2.0, 5.0)];
        let pieces: Vec<&Mesh> = boxes.iter().collect();
        let plates = arrange(&pieces, BED, 5.0);
        check_plates(&pieces, BED, 5.0, &plates);
        assert_eq!(plates.len(), 1);
        let plate = &plates[0];
        assert_eq!(plate.placements[1].quarter_turns, 1);

        let merged = plate_mesh(&pieces, plate).unwrap();
        assert_eq!(merged.face_count(), 36);
        assert_eq!(merged.vertices().len(), 24);
        let volume: f64 = boxes.iter().map(Mesh::signed_volume).sum();
        assert!((merged.signed_volume() - volume).abs() < 1e-6 * volume);
        let caps: Vec<bool> = merged
            .origins()
            .iter()
            .map(|o| *o == FaceOrigin::Cap(7))
            .collect();
        assert_eq!(caps, [[false; 12], [true; 12], [false; 12]].concat());
        let b = merged.aabb().unwrap();
        let bounds = [[b.min.x, b.min.y], [b.max.x, b.max.y]];
        assert!(within(&bounds, &plate.extent));
        assert!(within(&plate.extent, &bounds));
        assert_eq!((b.min.z, b.max.z), (0.0, 10.0));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]

        #[test]
        fn random_boxes_are_placed_once_apart_and_inside(
            sizes in prop::collection::vec(
                (1.0..320.0f64, 1.0..240.0f64, -5.0..5.0f64, -5.0..5.0f64),
                0..14,
            ),
            bed_x in 100.0..320.0f64,
            bed_y in 100.0..320.0f64,
            gap in 0.0..10.0f64,
        ) {
            let bed = [bed_x, bed_y];
            let boxes: Vec<Mesh> = sizes
                .iter()
                .map(|&(w, d, cx, cy)| slab_at(w, d, cx, cy))
                .collect();
            let pieces: Vec<&Mesh> = boxes.iter().collect();
            let plates = arrange(&pieces, bed, gap);
            check_plates(&pieces, bed, gap, &plates);
            prop_assert_eq!(&plates, &arrange(&pieces, bed, gap));
        }
    }
}
