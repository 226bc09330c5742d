use std::f64::consts::PI;
use std::path::Path;

use cleave::mesh::{
    FaceOrigin, Mesh, Plane, check_closed, into_solid, read_stl, snap_tolerance, split_pieces,
};
use cleave::printability::{PoseOptions, best_pose};
use glam::DVec3;
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

use crate::util::{all_shared_stls, solid};

/// The genome's normal: `R_y(b·π) R_x(a·π) ẑ`.
fn genome_normal(a: f64, b: f64) -> DVec3 {
    let (sa, ca) = (a * PI).sin_cos();
    let (sb, cb) = (b * PI).sin_cos();
    DVec3::new(sb * ca, -sa, cb * ca)
}

/// Cuts `mesh` and checks every invariant a piece must keep; returns the piece count.
fn check_cut(mesh: &Mesh, plane: &Plane) -> Result<usize, String> {
    let pieces = split_pieces(mesh, plane, 1, snap_tolerance(mesh)).map_err(|e| e.to_string())?;
    let all: Vec<&Mesh> = pieces.negative.iter().chain(&pieces.positive).collect();
    let (mut volume, mut surface, mut cap_neg, mut cap_pos) = (0.0, 0.0, 0.0, 0.0);
    for (i, p) in all.iter().enumerate() {
        check_closed(p).map_err(|e| format!("piece {i}: {e}"))?;
        let v = p.signed_volume();
        if v <= 0.0 {
            return Err(format!("piece {i} has volume {v}"));
        }
        volume += v;
        surface += p.area_where(|o| o == FaceOrigin::Surface);
        let cap = p.area_where(|o| o == FaceOrigin::Cap(1));
        if i < pieces.negative.len() {
            cap_neg += cap
        } else {
            cap_pos += cap
        }
    }
    let (v0, a0) = (mesh.signed_volume(), mesh.area());
    if ((volume - v0) / v0).abs() > 1e-6 {
        return Err(format!("volumes add up to {volume}, not {v0}"));
    }
    // The halves keep every bit of surface; the pieces may lack the specks of a
    // self-intersecting surface (dropped by `solid_components`), never have more.
    let halves = match cleave::mesh::split(mesh, plane, 1, snap_tolerance(mesh))
        .map_err(|e| e.to_string())?
    {
        cleave::mesh::Split::Both { negative, positive } => {
            negative.area_where(|o| o == FaceOrigin::Surface)
                + positive.area_where(|o| o == FaceOrigin::Surface)
        }
        _ => a0,
    };
    if ((halves - a0) / a0).abs() > 1e-6 {
        return Err(format!(
            "surface areas of the halves add up to {halves}, not {a0}"
        ));
    }
    if surface > halves * (1.0 + 1e-9) || ((surface - a0) / a0).abs() > 1e-4 {
        return Err(format!(
            "surface areas of the pieces add up to {surface}, not {a0}"
        ));
    }
    // Specks of a self-intersecting surface are dropped from one side (see
    // `solid_components`), taking their sliver of cap along.
    if (cap_neg - cap_pos).abs() > 1e-5 * a0 {
        return Err(format!("caps differ: {cap_neg} vs {cap_pos}"));
    }
    Ok(all.len())
}

fn random_cuts(path: &Path, cases: u32) {
    let mesh = into_solid(read_stl(path).unwrap().mesh).unwrap();
    let b = mesh.aabb().unwrap();
    let mut runner = TestRunner::new(Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    });
    let strategy = (
        0.0..1.0f64,
        0.0..1.0f64,
        0.0..1.0f64,
        0.0..1.0f64,
        0.0..1.0f64,
    );
    runner
        .run(&strategy, |(x, y, z, a, bb)| {
            let p = b.min + b.size() * DVec3::new(x, y, z);
            let plane = Plane::new(p, genome_normal(a, bb)).unwrap();
            check_cut(&mesh, &plane).map_err(|e| {
                TestCaseError::fail(format!("{}: plane {plane:?}: {e}", path.display()))
            })?;
            Ok(())
        })
        .unwrap();
}

#[test]
fn random_planes_keep_pieces_closed_on_every_shared_mesh() {
    for path in all_shared_stls() {
        // Fewer cases on the full-resolution models keep the suite quick; the decimated
        // and synthetic ones get hundreds each.
        let big = std::fs::metadata(&path).unwrap().len() > 500_000;
        random_cuts(&path, if big { 60 } else { 300 });
    }
}

#[test]
fn planes_exactly_through_vertices_keep_pieces_closed() {
    // CAD shapes put many vertices on one axis-aligned plane: the degenerate case.
    for path in all_shared_stls()
        .iter()
        .filter(|p| p.to_string_lossy().contains("synthetic"))
    {
        let mesh = into_solid(read_stl(path).unwrap().mesh).unwrap();
        for axis in 0..3 {
            let mut levels: Vec<f64> = mesh.vertices().iter().map(|v| v[axis]).collect();
            levels.sort_by(f64::total_cmp);
            levels.dedup();
            let step = levels.len().div_ceil(40).max(1);
            for &level in levels.iter().step_by(step) {
                let mut n = DVec3::ZERO;
                n[axis] = 1.0;
                let mut p = DVec3::ZERO;
                p[axis] = level;
                let plane = Plane::new(p, n).unwrap();
                if let Err(e) = check_cut(&mesh, &plane) {
                    panic!("{}: axis {axis} at {level}: {e}", path.display());
                }
            }
        }
    }
}

/// Best stable overhang of every piece of `mesh` cut by `plane`.
fn piece_overhangs(mesh: &Mesh, plane: Plane) -> Vec<f64> {
    let pieces = split_pieces(mesh, &plane, 1, snap_tolerance(mesh)).unwrap();
    pieces
        .negative
        .iter()
        .chain(&pieces.positive)
        .map(|p| best_pose(p, &PoseOptions::default()).unwrap().overhang_mm2)
        .collect()
}

#[test]
fn sphere_cut_through_centre_gives_hemispheres_printing_without_overhang() {
    let Some(m) = solid("synthetic/sphere.stl") else {
        return;
    };
    let o = piece_overhangs(
        &m,
        Plane::new(DVec3::new(0.0, 0.0, 20.0), DVec3::Z).unwrap(),
    );
    assert_eq!(o.len(), 2);
    assert!(o.iter().all(|&a| a < 1e-9), "{o:?}");
    // A tilted cut through the centre too: each hemisphere rests on its flat face.
    let n = DVec3::new(0.3, -0.5, 0.8);
    let o = piece_overhangs(&m, Plane::new(DVec3::new(0.0, 0.0, 20.0), n).unwrap());
    assert!(o.iter().all(|&a| a < 1e-9), "{o:?}");
}

#[test]
fn mushroom_cut_at_35_gives_stem_and_dome_without_overhang() {
    let Some(m) = solid("synthetic/mushroom.stl") else {
        return;
    };
    let o = piece_overhangs(
        &m,
        Plane::new(DVec3::new(0.0, 0.0, 35.0), DVec3::Z).unwrap(),
    );
    assert_eq!(o.len(), 2);
    assert!(o.iter().all(|&a| a < 1e-9), "{o:?}");
}

#[test]
fn torus_cut_in_its_mid_plane_gives_two_halves_without_overhang() {
    let Some(m) = solid("synthetic/torus.stl") else {
        return;
    };
    let o = piece_overhangs(&m, Plane::new(DVec3::new(0.0, 0.0, 6.0), DVec3::Z).unwrap());
    assert_eq!(o.len(), 2);
    assert!(o.iter().all(|&a| a < 1e-9), "{o:?}");
}

#[test]
fn t_shape_cut_under_the_bar_gives_pieces_without_overhang() {
    let Some(m) = solid("synthetic/t_shape.stl") else {
        return;
    };
    let o = piece_overhangs(
        &m,
        Plane::new(DVec3::new(0.0, 0.0, 38.0), DVec3::Z).unwrap(),
    );
    assert_eq!(o.len(), 2);
    assert!(o.iter().all(|&a| a < 1e-9), "{o:?}");
}

// Found by the random-plane test in CI: the horse's surface passes through itself
// near this plane, and the cut left a closed speck of -3e-5 mm³ as a "piece".
#[test]
fn cut_through_a_self_intersection_leaves_no_inverted_speck() {
    let Some(m) = solid("horse.stl") else { return };
    let plane = Plane::new(
        DVec3::new(-7.795631433265795, 31.548635624877974, 26.9484444220621),
        DVec3::new(
            -0.8846682320531571,
            -0.012288979655070488,
            0.46605911660966226,
        ),
    )
    .unwrap();
    check_cut(&m, &plane).unwrap();
}

/// Found by the random sweep in CI: an inverted pocket of the horse's surface is
/// dropped as a speck, taking 0.05 mm² of surface with it; the halves keep it all.
#[test]
fn a_dropped_speck_takes_only_its_own_surface() {
    let Some(m) = solid("horse.stl") else { return };
    let plane = Plane::new(
        DVec3::new(6.359141904479358, -46.073081952400365, 34.297787100533995),
        DVec3::new(-0.7848844680280183, -0.5416840061670904, 0.3008900286003953),
    )
    .unwrap();
    check_cut(&m, &plane).unwrap();
}
