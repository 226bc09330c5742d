//! The assembly pictures: the whole model with its numbered pieces, the exploded view
//! with the cut planes, and each piece in its print pose on the bed with the overhang
//! that remains in red.

use glam::{DMat3, DVec2, DVec3};
use rayon::prelude::*;

use super::render::{Camera, Canvas, Rgb};
use crate::decompose::{Decomposition, Piece};
use crate::mesh::{Mesh, Plane};
use crate::printability::{OverhangOptions, overhanging_faces};

/// Width and height of every picture (pixels).
pub const PICTURE_SIZE: u32 = 800;

/// Piece colours (Tableau 10 without its reds and pinks: red means overhang).
const PALETTE: [Rgb; 8] = [
    [0x4e, 0x79, 0xa7],
    [0xf2, 0x8e, 0x2b],
    [0x76, 0xb7, 0xb2],
    [0x59, 0xa1, 0x4f],
    [0xed, 0xc9, 0x48],
    [0xb0, 0x7a, 0xa1],
    [0x9c, 0x75, 0x5f],
    [0xba, 0xb0, 0xac],
];
/// Faces that still need support.
const OVERHANG: Rgb = [0xd6, 0x27, 0x28];
const CUT_PLANE: Rgb = [0x55, 0x66, 0x88];
const BED: Rgb = [0xee, 0xee, 0xea];
const BED_LINES: Rgb = [0xcc, 0xcc, 0xc6];
const BED_EDGE: Rgb = [0x88, 0x88, 0x80];
/// How far apart the exploded view pushes the two sides of each cut, as a fraction of
/// the model's diagonal.
const EXPLODE: f64 = 0.12;

/// The colour piece `i` (0-based) has in every picture and on the sheet.
pub fn piece_colour(i: usize) -> Rgb {
    PALETTE[i % PALETTE.len()]
}

/// `#rrggbb`.
pub fn colour_hex(rgb: Rgb) -> String {
    format!("#{:02x}{:02x}{:02x}", rgb[0], rgb[1], rgb[2])
}

/// What the pictures show besides the decomposition.
#[derive(Clone, Copy, Debug)]
pub struct PictureOptions {
    /// Side of each picture (pixels).
    pub size: u32,
    /// The overhang rule, for the red faces.
    pub overhang: OverhangOptions,
    /// The printer's build volume (mm), drawn as the bed outline.
    pub bed: Option<DVec3>,
}

/// Every picture of a decomposition, as PNG bytes.
pub struct Pictures {
    /// The whole model, pieces coloured and numbered.
    pub model: Vec<u8>,
    /// The pieces pushed apart along their cuts, with the cut planes.
    pub exploded: Vec<u8>,
    /// Each piece in its print pose.
    pub pieces: Vec<Vec<u8>>,
}

/// Draws every picture of `d` (in parallel: they are independent).
pub fn render_pictures(d: &Decomposition, options: &PictureOptions) -> Result<Pictures, String> {
    let in_model: Vec<Mesh> = d.pieces.iter().map(in_model_frame).collect();
    let jobs: Vec<usize> = (0..d.pieces.len() + 2).collect();
    let mut pngs: Vec<Result<Vec<u8>, String>> = jobs
        .par_iter()
        .map(|&job| match job {
            // Models come with +Z up as designed: that is how people know them.
            0 => assembled(&in_model, &[], options.size, 0.0),
            1 => assembled(&in_model, &d.cuts, options.size, EXPLODE),
            i => on_bed(&d.pieces[i - 2], i - 2, options),
        })
        .collect();
    let pieces = pngs.split_off(2).into_iter().collect::<Result<_, _>>()?;
    let exploded = pngs.pop().unwrap_or(Ok(Vec::new()))?;
    let model = pngs.pop().unwrap_or(Ok(Vec::new()))?;
    Ok(Pictures {
        model,
        exploded,
        pieces,
    })
}

/// A piece moved back from its print pose to where it sits in the model.
fn in_model_frame(piece: &Piece) -> Mesh {
    let mut m = piece.placed.clone();
    let t = piece.to_model;
    m.transform(DMat3::from_mat4(t), t.w_axis.truncate());
    m
}

/// The model with its pieces in place (`explode` = 0) or pushed apart along `cuts`.
fn assembled(pieces: &[Mesh], cuts: &[Plane], size: u32, explode: f64) -> Result<Vec<u8>, String> {
    let all = || pieces.iter().flat_map(|m| m.vertices().iter().copied());
    let diagonal = bounds(all()).map_or(1.0, |(lo, hi)| (hi - lo).length());
    let centroids: Vec<DVec3> = pieces.iter().map(|m| m.volume_and_centroid().1).collect();
    // Each piece moves away from every cut along the cut's normal, on its own side.
    let offsets: Vec<DVec3> = centroids
        .iter()
        .map(|&c| {
            cuts.iter()
                .map(|cut| {
                    let n = cut.normal.normalize_or(DVec3::Z);
                    n * (n.dot(c - cut.point).signum() * explode * diagonal)
                })
                .sum()
        })
        .collect();
    let moved: Vec<Mesh> = pieces
        .iter()
        .zip(&offsets)
        .map(|(m, &o)| {
            let mut m = m.clone();
            m.translate(o);
            m
        })
        .collect();
    let planes: Vec<Vec<DVec3>> = cuts
        .iter()
        .map(|c| plane_patch(c, pieces, diagonal))
        .collect();
    let frame = moved
        .iter()
        .flat_map(|m| m.vertices().iter().copied())
        .chain(planes.iter().flatten().copied());
    let camera = Camera::three_quarter(DVec3::Z, frame, size, 0.06);
    let mut canvas = Canvas::new(size);
    for (i, m) in moved.iter().enumerate() {
        canvas.draw_mesh(&camera, m, |_| piece_colour(i));
    }
    for patch in &planes {
        canvas.draw_glass(&camera, patch, CUT_PLANE, 0.28);
        canvas.draw_lines(&camera, patch, true, CUT_PLANE, 1.5);
    }
    let label = (size as f64 * 0.045).max(10.0);
    for (i, (c, o)) in centroids.iter().zip(&offsets).enumerate() {
        let at = camera.project(*c + *o).truncate();
        canvas.draw_number(at, &(i + 1).to_string(), label);
    }
    canvas.encode_png()
}

/// A rectangle in the cut's plane covering where the cut meets material, a little
/// larger: the vertices the cut made lie on the plane.
fn plane_patch(cut: &Plane, pieces: &[Mesh], diagonal: f64) -> Vec<DVec3> {
    let n = cut.normal.normalize_or(DVec3::Z);
    let (u, v) = n.any_orthonormal_pair();
    let on_plane = pieces
        .iter()
        .flat_map(|m| m.vertices().iter().copied())
        .filter(|p| n.dot(*p - cut.point).abs() <= 1e-6 * diagonal)
        .map(|p| DVec2::new(u.dot(p - cut.point), v.dot(p - cut.point)));
    let (mut lo, mut hi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
    for q in on_plane {
        lo = lo.min(q);
        hi = hi.max(q);
    }
    if !lo.is_finite() {
        (lo, hi) = (DVec2::splat(-0.2 * diagonal), DVec2::splat(0.2 * diagonal));
    }
    let pad = (hi - lo) * 0.08 + DVec2::splat(0.01 * diagonal);
    let (lo, hi) = (lo - pad, hi + pad);
    [(lo.x, lo.y), (hi.x, lo.y), (hi.x, hi.y), (lo.x, hi.y)]
        .iter()
        .map(|&(a, b)| cut.point + u * a + v * b)
        .collect()
}

/// Piece `i` in its print pose on the bed, overhanging faces in red.
fn on_bed(piece: &Piece, i: usize, options: &PictureOptions) -> Result<Vec<u8>, String> {
    let mesh = &piece.placed;
    let red = overhanging_faces(mesh, DVec3::Z, &options.overhang);
    let (lo, hi) = bounds(mesh.vertices().iter().copied()).unwrap_or((DVec3::ZERO, DVec3::ONE));
    // Frame the piece, not the whole bed: small pieces stay legible.
    let corners = (0..8).map(|k| {
        DVec3::new(
            if k & 1 == 0 { lo.x } else { hi.x },
            if k & 2 == 0 { lo.y } else { hi.y },
            if k & 4 == 0 { lo.z } else { hi.z },
        )
    });
    // Connector holes in a darker shade of the piece, so they read as holes.
    let hole = {
        let [r, g, b] = piece_colour(i);
        [r / 2, g / 2, b / 2]
    };
    let colour = |f: usize| match (red[f], mesh.origins()[f]) {
        (true, _) => OVERHANG,
        (false, crate::mesh::FaceOrigin::Hole(_)) => hole,
        _ => piece_colour(i),
    };
    let has_overhang = red.iter().any(|&r| r);
    let mut camera = Camera::three_quarter(DVec3::Z, corners.clone(), options.size, 0.1);
    if has_overhang {
        // Up and left, clear of the inset in the bottom-right corner.
        camera = camera.reframed(0.8, DVec2::splat(-0.1 * options.size as f64));
    }
    let mut canvas = Canvas::new(options.size);
    draw_bed(&mut canvas, &camera, lo, hi, options.bed);
    canvas.draw_mesh(&camera, mesh, colour);
    // Overhang faces down, out of sight from above: an inset shows the piece from
    // below, the bed left out.
    if has_overhang {
        let size = options.size * 3 / 8;
        let below = Camera::looking(DVec3::Z, -35.0, corners, size, 0.08);
        let mut inset = Canvas::new(size);
        inset.draw_mesh(&below, mesh, colour);
        let at = (options.size - size - options.size / 40) as i32;
        canvas.draw_inset(&inset, (at, at));
    }
    let label = (options.size as f64 * 0.05).max(12.0);
    canvas.draw_number(DVec2::splat(label * 1.3), &(i + 1).to_string(), label);
    canvas.encode_png()
}

/// The bed under a piece spanning `lo..hi`: a plate with a grid, and the printer's
/// outline where it comes into view.
fn draw_bed(canvas: &mut Canvas, camera: &Camera, lo: DVec3, hi: DVec3, bed: Option<DVec3>) {
    let extent = (hi - lo).max_element().max(1.0);
    let step = match extent {
        e if e <= 60.0 => 10.0,
        e if e <= 150.0 => 20.0,
        _ => 50.0,
    };
    // The plate: the printer's bed, or an area around the piece without a printer.
    let (b0, b1) = match bed {
        Some(b) => (
            DVec2::new(-b.x / 2.0, -b.y / 2.0),
            DVec2::new(b.x / 2.0, b.y / 2.0),
        ),
        None => (
            lo.truncate() - DVec2::splat(extent),
            hi.truncate() + DVec2::splat(extent),
        ),
    };
    let corner = |x: f64, y: f64| DVec3::new(x, y, 0.0);
    let plate = [
        corner(b0.x, b0.y),
        corner(b1.x, b0.y),
        corner(b1.x, b1.y),
        corner(b0.x, b1.y),
    ];
    canvas.fill_polygon(camera, &plate, BED);
    let grid = |from: f64, to: f64| {
        let first = (from / step).ceil() as i64;
        let last = (to / step).floor() as i64;
        (first..=last).map(move |k| k as f64 * step)
    };
    for x in grid(b0.x, b1.x) {
        canvas.draw_lines(
            camera,
            &[corner(x, b0.y), corner(x, b1.y)],
            false,
            BED_LINES,
            1.0,
        );
    }
    for y in grid(b0.y, b1.y) {
        canvas.draw_lines(
            camera,
            &[corner(b0.x, y), corner(b1.x, y)],
            false,
            BED_LINES,
            1.0,
        );
    }
    canvas.draw_lines(camera, &plate, true, BED_EDGE, 2.0);
}

fn bounds(points: impl Iterator<Item = DVec3>) -> Option<(DVec3, DVec3)> {
    points.fold(None, |acc, p| match acc {
        None => Some((p, p)),
        Some((lo, hi)) => Some((lo.min(p), hi.max(p))),
    })
}
