//! Where the connectors of each joint go, and how deep.

use std::collections::HashMap;

use glam::{DVec2, DVec3};
use parry3d_f64::query::{PointQuery, Ray, RayCast};
use parry3d_f64::shape::TriMesh;
use rayon::prelude::*;

use super::hole::{Hole, hole};
use super::{
    AUTO_DIAMETER_MM, Connector, ConnectorOptions, Connectors, Joint, PinSize, segment_distance,
};
use crate::mesh::{FaceOrigin, FlatRegion, Mesh, Outline, Plane};

/// Grid points laid over an island to find room for connectors: enough that the
/// spacing is a small fraction of any pin that fits.
const GRID_POINTS: f64 = 3000.0;

/// Islands smaller than this (mm²) are slivers of rounding, not joints.
const MIN_JOINT_MM2: f64 = 1.0;

/// One more connector per this much joint area (mm²), up to the cap.
const AREA_PER_CONNECTOR_MM2: f64 = 1500.0;

/// Pin depths tried in each piece, in diameters: the deepest that fits wins.
const DEPTHS_IN_DIAMETERS: [f64; 5] = [1.5, 1.25, 1.0, 0.75, 0.5];

/// Shortest pin, in diameters: less is a peg that aligns nothing.
const MIN_PIN_IN_DIAMETERS: f64 = 2.0;

/// Candidate spots tried per joint before it is left with what it has.
const MAX_TRIES: usize = 128;

/// The plan: the connectors, and the holes to drill for them.
pub(super) struct Planned {
    pub(super) connectors: Connectors,
    pub(super) holes: Vec<PlannedHole>,
}

/// One hole, in one piece's face of one cut.
pub(super) struct PlannedHole {
    pub(super) piece: usize,
    pub(super) cut: usize,
    pub(super) hole: Hole,
}

/// A hole already planned, as a capsule: its axis segment and largest radius.
#[derive(Clone, Copy)]
struct Capsule {
    from: DVec3,
    to: DVec3,
    radius: f64,
}

impl Capsule {
    /// How far `p` is outside the capsule (negative inside).
    fn distance(&self, p: DVec3) -> f64 {
        segment_distance(p, self.from, self.to) - self.radius
    }
}

/// One side of a cut: an island of one piece's cap.
struct Island {
    piece: usize,
    outline: Outline,
    area_mm2: f64,
}

/// What placing the connectors of one decomposition needs, and what it has placed.
struct Planner<'a> {
    pieces: &'a [Mesh],
    ups: &'a [DVec3],
    options: &'a ConnectorOptions,
    critical_deg: f64,
    /// Per (piece, cut): the piece's surface without that cut's faces, for distances.
    surfaces: HashMap<(usize, usize), Option<TriMesh>>,
    /// Per piece: the holes planned in it so far.
    drilled: Vec<Vec<Capsule>>,
}

/// Plans the connectors of every joint of `pieces` (see [`super::add_connectors`]).
pub(super) fn plan(
    pieces: &[Mesh],
    ups: &[DVec3],
    cuts: &[Plane],
    options: &ConnectorOptions,
    critical_deg: f64,
) -> Planned {
    let mut planner = Planner {
        pieces,
        ups,
        options,
        critical_deg,
        surfaces: HashMap::new(),
        drilled: vec![Vec::new(); pieces.len()],
    };
    let mut connectors = Vec::new();
    let mut joints = Vec::new();
    let mut holes = Vec::new();
    for (cut, plane) in cuts.iter().enumerate() {
        let (mut neg, mut pos) = (Vec::new(), Vec::new());
        for (piece, mesh) in pieces.iter().enumerate() {
            for region in FlatRegion::islands_of_cut(mesh, cut as u32) {
                let island = Island {
                    piece,
                    outline: region.outline(mesh),
                    area_mm2: region.area(mesh),
                };
                // A piece on the negative side is capped facing along the normal.
                if region.normal.dot(plane.normal) > 0.0 {
                    neg.push(island);
                } else {
                    pos.push(island);
                }
            }
        }
        for a in &neg {
            for Shared {
                other,
                spots,
                area_mm2,
            } in shared_spots(a, &pos)
            {
                if area_mm2 < MIN_JOINT_MM2 {
                    continue;
                }
                let pieces = [a.piece, pos[other].piece];
                let placed = planner.joint(cut, plane.normal, pieces, spots, area_mm2);
                joints.push(Joint {
                    cut,
                    pieces,
                    area_mm2,
                    connectors: placed.len(),
                });
                for (connector, [in_a, in_b]) in placed {
                    holes.push(PlannedHole {
                        piece: pieces[0],
                        cut,
                        hole: in_a,
                    });
                    holes.push(PlannedHole {
                        piece: pieces[1],
                        cut,
                        hole: in_b,
                    });
                    connectors.push(connector);
                }
            }
        }
    }
    let pins = number_pins(&mut connectors);
    Planned {
        connectors: Connectors {
            connectors,
            pins,
            joints,
        },
        holes,
    }
}

/// A grid point of a joint and its clearance in both pieces' faces.
type Spot = (DVec3, f64);

/// The part of one island that another island (across the cut) shares.
struct Shared {
    /// The other island (index into the list given).
    other: usize,
    /// Its grid points.
    spots: Vec<Spot>,
    /// Area of the overlap (mm²).
    area_mm2: f64,
}

/// Grid points of island `a` that also lie on an island of `others`, grouped by that
/// island.
fn shared_spots(a: &Island, others: &[Island]) -> Vec<Shared> {
    let (lo, hi) = a.outline.bounds();
    if !lo.is_finite() || !hi.is_finite() || a.area_mm2 <= 0.0 {
        return Vec::new();
    }
    let step = (a.area_mm2 / GRID_POINTS).sqrt();
    let (nx, ny) = (
        ((hi.x - lo.x) / step).ceil() as usize,
        ((hi.y - lo.y) / step).ceil() as usize,
    );
    // The grid's rows in parallel (each point measures its distance to every edge of
    // both outlines, the bulk of planning a joint), gathered in grid order.
    let found: Vec<(usize, Spot)> = (0..nx)
        .into_par_iter()
        .flat_map_iter(|i| {
            (0..ny).filter_map(move |j| {
                let q = lo + DVec2::new((i as f64 + 0.5) * step, (j as f64 + 0.5) * step);
                let ca = a.outline.clearance(q);
                if ca <= 0.0 {
                    return None;
                }
                let p = a.outline.to_3d(q);
                others.iter().enumerate().find_map(|(k, b)| {
                    let cb = b.outline.clearance(b.outline.to_2d(p));
                    (cb > 0.0).then_some((k, (p, ca.min(cb))))
                })
            })
        })
        .collect();
    let mut groups: Vec<Shared> = Vec::new();
    for (k, spot) in found {
        match groups.iter_mut().find(|g| g.other == k) {
            Some(g) => {
                g.spots.push(spot);
                g.area_mm2 += step * step;
            }
            None => groups.push(Shared {
                other: k,
                spots: vec![spot],
                area_mm2: step * step,
            }),
        }
    }
    groups
}

impl Planner<'_> {
    /// The connectors of one joint, each with its hole in `a` and in `b`.
    fn joint(
        &mut self,
        cut: usize,
        normal: DVec3,
        pieces: [usize; 2],
        mut spots: Vec<Spot>,
        area_mm2: f64,
    ) -> Vec<(Connector, [Hole; 2])> {
        // Both surfaces at once: each is a BVH over a whole piece, and the two holes of
        // every spot below are then searched at once too.
        let missing = pieces.map(|p| !self.surfaces.contains_key(&(p, cut)));
        let pieces_in = self.pieces;
        let build =
            |k: usize| missing[k].then(|| surface_without(&pieces_in[pieces[k]], cut as u32));
        let (a, b) = rayon::join(|| build(0), || build(1));
        for (k, surface) in [a, b].into_iter().enumerate() {
            if let Some(surface) = surface {
                self.surfaces.insert((pieces[k], cut), surface);
            }
        }
        // Roomiest first; the sort is stable, so ties keep grid order.
        spots.sort_by(|x, y| y.1.total_cmp(&x.1));
        let first = self.options.diameter_for(area_mm2);
        // An automatic size steps down a millimetre at a time where the joint is too
        // thin for the one its area asks for.
        let mut diameters = vec![first];
        if self.options.diameter_mm.is_none() {
            let mut d = first - 1.0;
            while d >= AUTO_DIAMETER_MM.0 - 1e-9 {
                diameters.push(d);
                d -= 1.0;
            }
        }
        for diameter in diameters {
            let placed = self.joint_with(cut, normal, pieces, &spots, area_mm2, diameter);
            if !placed.is_empty() {
                return placed;
            }
        }
        Vec::new()
    }

    /// [`Self::joint`] with pins of one diameter.
    fn joint_with(
        &mut self,
        cut: usize,
        normal: DVec3,
        pieces: [usize; 2],
        spots: &[Spot],
        area_mm2: f64,
        diameter: f64,
    ) -> Vec<(Connector, [Hole; 2])> {
        let o = self.options;
        let footprint = o.footprint_radius(diameter);
        let mut spots: Vec<Spot> = spots.iter().copied().filter(|s| s.1 >= footprint).collect();
        let wanted =
            (1 + (area_mm2 / AREA_PER_CONNECTOR_MM2) as usize).min(o.max_per_joint as usize);
        let spacing = diameter + 2.0 * o.clearance_mm + o.min_wall_mm;
        let mut placed: Vec<(Connector, [Hole; 2])> = Vec::new();
        for _ in 0..MAX_TRIES {
            if placed.len() >= wanted || spots.is_empty() {
                break;
            }
            // The roomiest spot first, then each time the one farthest from those taken.
            let (pick, gap) = if placed.is_empty() {
                (0, f64::INFINITY)
            } else {
                spots
                    .iter()
                    .enumerate()
                    .map(|(k, s)| {
                        let gap = placed
                            .iter()
                            .map(|(c, _)| c.position.distance(s.0))
                            .fold(f64::INFINITY, f64::min);
                        (k, gap)
                    })
                    .fold(
                        (0, f64::NEG_INFINITY),
                        |best, x| if x.1 > best.1 { x } else { best },
                    )
            };
            if gap < spacing {
                break;
            }
            let (at, _) = spots.remove(pick);
            let (in_a, in_b) = rayon::join(
                || self.deepest(pieces[0], cut, at, -normal, diameter),
                || self.deepest(pieces[1], cut, at, normal, diameter),
            );
            tracing::debug!(
                cut,
                ?pieces,
                diameter,
                %at,
                depth_a = ?in_a.as_ref().map(|x| x.0),
                depth_b = ?in_b.as_ref().map(|x| x.0),
                "connector spot"
            );
            let (Some((depth_a, hole_a)), Some((depth_b, hole_b))) = (in_a, in_b) else {
                // Its neighbours would most likely fail the same way (the wall thins
                // toward the rim): try elsewhere.
                spots.retain(|s| s.0.distance(at) > 0.5 * diameter);
                continue;
            };
            // Every pin of a joint gets the same length (see below): the shallowest
            // hole on each side sets it, and it must stay long enough to align.
            let least = |side: usize, own: f64| {
                placed
                    .iter()
                    .map(|(c, _)| c.depth_mm[side])
                    .fold(own, f64::min)
            };
            if least(0, depth_a) + least(1, depth_b) < MIN_PIN_IN_DIAMETERS * diameter {
                spots.retain(|s| s.0.distance(at) > 0.5 * diameter);
                continue;
            }
            for (piece, dir, h) in [(pieces[0], -normal, &hole_a), (pieces[1], normal, &hole_b)] {
                self.drilled[piece].push(Capsule {
                    from: at,
                    to: at + dir * h.reach_mm,
                    radius: h.max_radius_mm,
                });
            }
            placed.push((
                Connector {
                    cut,
                    pieces,
                    position: at,
                    axis: normal,
                    diameter_mm: diameter,
                    depth_mm: [depth_a, depth_b],
                    clearance_mm: o.clearance_mm,
                    pin: 0,
                },
                [hole_a, hole_b],
            ));
        }
        // One pin length per joint: every hole as deep as the shallowest on its side
        // (a shallower hole keeps every wall the deeper one kept).
        let least = |side: usize| {
            placed
                .iter()
                .map(|(c, _)| c.depth_mm[side])
                .fold(f64::INFINITY, f64::min)
        };
        let (least_a, least_b) = (least(0), least(1));
        let radius = 0.5 * diameter + o.clearance_mm;
        for (c, holes) in &mut placed {
            for (side, depth, dir) in [(0, least_a, -normal), (1, least_b, normal)] {
                if c.depth_mm[side] > depth {
                    c.depth_mm[side] = depth;
                    let up = self.ups[pieces[side]];
                    let wall_depth = depth + 0.5 * o.depth_clearance_mm;
                    holes[side] = hole(c.position, dir, radius, wall_depth, up, self.critical_deg);
                }
            }
        }
        placed
    }

    /// The deepest hole for a pin of `diameter` at `at` going along `dir` into `piece`
    /// that keeps the minimum wall: its pin depth and shape.
    fn deepest(
        &self,
        piece: usize,
        cut: usize,
        at: DVec3,
        dir: DVec3,
        diameter: f64,
    ) -> Option<(f64, Hole)> {
        let o = *self.options;
        let radius = 0.5 * diameter + o.clearance_mm;
        let up = self.ups[piece];
        let critical = self.critical_deg;
        DEPTHS_IN_DIAMETERS.iter().find_map(|&k| {
            let depth = k * diameter;
            let h = hole(
                at,
                dir,
                radius,
                depth + 0.5 * o.depth_clearance_mm,
                up,
                critical,
            );
            self.has_room(piece, cut, at, dir, &h).then_some((depth, h))
        })
    }

    /// Whether hole `h` (opening at `at`, along `dir`) has the minimum wall all round
    /// in `piece`: material along the axis past its end, every surface point and every
    /// hole planned before at least the wall away.
    ///
    /// `piece`'s surface for `cut` must have been built (see [`Self::joint`]).
    fn has_room(&self, piece: usize, cut: usize, at: DVec3, dir: DVec3, h: &Hole) -> bool {
        debug_assert!(
            self.surfaces.contains_key(&(piece, cut)),
            "surface not built"
        );
        let wall = self.options.min_wall_mm;
        let Some(Some(surface)) = self.surfaces.get(&(piece, cut)) else {
            return false;
        };
        let reach = h.reach_mm + wall;
        if surface
            .cast_local_ray(&Ray::new(at, dir), reach, false)
            .is_some()
        {
            return false;
        }
        // Rounding of the distances: far below any wall.
        let slack = 1e-9 * (1.0 + at.abs().max_element());
        h.samples.iter().all(|&s| {
            surface.distance_to_local_point(s, false) >= wall - slack
                && self.drilled[piece]
                    .iter()
                    .all(|c| c.distance(s) >= wall - slack)
        })
    }
}

/// The faces of `mesh` other than cut `cut`'s cap, for distance and ray queries.
fn surface_without(mesh: &Mesh, cut: u32) -> Option<TriMesh> {
    let faces: Vec<[u32; 3]> = mesh
        .faces()
        .iter()
        .zip(mesh.origins())
        .filter(|(_, o)| **o != FaceOrigin::Cap(cut))
        .map(|(f, _)| *f)
        .collect();
    if faces.is_empty() {
        return None;
    }
    TriMesh::new(mesh.vertices().to_vec(), faces).ok()
}

/// Groups the connectors' pins by size (diameter, and length rounded down to 0.1 mm, so
/// a pin never eats into the depth clearance) and points each connector at its pin.
fn number_pins(connectors: &mut [Connector]) -> Vec<PinSize> {
    let key = |c: &Connector| {
        let length = c.depth_mm[0] + c.depth_mm[1];
        (
            (c.diameter_mm * 10.0).round() as i64,
            (length * 10.0 + 1e-9).floor() as i64,
        )
    };
    let mut keys: Vec<(i64, i64)> = connectors.iter().map(key).collect();
    keys.sort_unstable();
    keys.dedup();
    let mut pins: Vec<PinSize> = keys
        .iter()
        .map(|&(d, l)| PinSize {
            diameter_mm: d as f64 / 10.0,
            length_mm: l as f64 / 10.0,
            count: 0,
        })
        .collect();
    for c in connectors {
        let k = keys
            .binary_search(&key(c))
            .expect("every key was collected");
        c.pin = k;
        pins[k].count += 1;
    }
    pins
}
