use std::f64::consts::{PI, TAU};

use glam::DVec3;
use proptest::prelude::*;

use super::*;
use crate::mesh::check_closed;
use crate::mesh::trimesh::tests::{cuboid, merged};

/// A ring torus around +Z: major radius `big`, minor `small`, `nu`×`nv` quads.
pub(crate) fn torus(center: DVec3, big: f64, small: f64, nu: u32, nv: u32) -> Mesh {
    let mut verts = Vec::new();
    for i in 0..nu {
        let a = TAU * i as f64 / nu as f64;
        for j in 0..nv {
            let b = TAU * j as f64 / nv as f64;
            let r = big + small * b.cos();
            verts.push(center + DVec3::new(r * a.cos(), r * a.sin(), small * b.sin()));
        }
    }
    let id = |i: u32, j: u32| (i % nu) * nv + (j % nv);
    let mut faces = Vec::new();
    for i in 0..nu {
        for j in 0..nv {
            let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            faces.push([a, b, c]);
            faces.push([a, c, d]);
        }
    }
    Mesh::new(verts, faces).unwrap()
}

fn both(mesh: &Mesh, plane: Plane) -> (Mesh, Mesh) {
    match split(mesh, &plane, 7, snap_tolerance(mesh)).unwrap() {
        Split::Both { negative, positive } => (negative, positive),
        other => panic!("plane missed: {other:?}"),
    }
}

fn cap_area(m: &Mesh) -> f64 {
    m.area_where(|o| o == FaceOrigin::Cap(7))
}

fn assert_halves_ok(mesh: &Mesh, neg: &Mesh, pos: &Mesh) {
    check_closed(neg).unwrap();
    check_closed(pos).unwrap();
    // Snapping moves vertices by up to a millionth of the model size, which changes the
    // volume by far less than this.
    let v = mesh.signed_volume();
    let sum = neg.signed_volume() + pos.signed_volume();
    assert!(((sum - v) / v).abs() < 1e-6, "volume {v} vs {sum}");
    let surface = |m: &Mesh| m.area_where(|o| o == FaceOrigin::Surface);
    let a = mesh.area();
    assert!(((surface(neg) + surface(pos) - a) / a).abs() < 1e-6);
    assert!((cap_area(neg) - cap_area(pos)).abs() < 1e-9 * a);
}

#[test]
fn cube_cut_in_half() {
    let m = cuboid(DVec3::ZERO, DVec3::ONE);
    let (neg, pos) = both(&m, Plane::new(DVec3::splat(0.5), DVec3::Z).unwrap());
    assert_halves_ok(&m, &neg, &pos);
    assert!((neg.signed_volume() - 0.5).abs() < 1e-12);
    assert!((cap_area(&neg) - 1.0).abs() < 1e-12);
    // The negative half's cap faces +Z, the positive half's −Z.
    let f = neg
        .origins()
        .iter()
        .position(|&o| o == FaceOrigin::Cap(7))
        .unwrap();
    assert!(neg.face_cross(f).z > 0.0);
}

#[test]
fn cube_cut_through_a_diagonal_of_vertices() {
    // The plane x = y passes through four vertices and splits two faces' diagonals.
    let m = cuboid(DVec3::ZERO, DVec3::ONE);
    let (neg, pos) = both(
        &m,
        Plane::new(DVec3::ZERO, DVec3::new(1.0, -1.0, 0.0)).unwrap(),
    );
    assert_halves_ok(&m, &neg, &pos);
    assert!((cap_area(&neg) - 2f64.sqrt()).abs() < 1e-12);
}

#[test]
fn plane_on_a_face_is_a_miss() {
    let m = cuboid(DVec3::ZERO, DVec3::ONE);
    let s = split(&m, &Plane::new(DVec3::ZERO, DVec3::Z).unwrap(), 0, 1e-9).unwrap();
    assert!(matches!(s, Split::Positive));
    let s = split(&m, &Plane::new(DVec3::ONE, DVec3::Z).unwrap(), 0, 1e-9).unwrap();
    assert!(matches!(s, Split::Negative));
}

#[test]
fn vertex_within_snap_goes_onto_the_plane() {
    // The top face is a millionth of the default snap distance below the plane: it
    // counts as lying in it, so the plane only touches the cube.
    let m = cuboid(DVec3::ZERO, DVec3::ONE);
    let near_top = Plane::new(DVec3::new(0.0, 0.0, 1.0 - 1e-12), DVec3::Z).unwrap();
    assert!(matches!(
        split(&m, &near_top, 0, snap_tolerance(&m)).unwrap(),
        Split::Negative
    ));
    // A plane just below a vertex row, inside the snap distance, moves the row onto it.
    let m = grid_box(4);
    let (neg, pos) = both(
        &m,
        Plane::new(DVec3::new(0.0, 0.0, 0.5 - 1e-9), DVec3::Z).unwrap(),
    );
    assert_halves_ok(&m, &neg, &pos);
    assert!(neg.vertices().iter().all(|v| v.z <= 0.5 - 1e-9));
    assert!((neg.signed_volume() - (0.5 - 1e-9)).abs() < 1e-12);
}

#[test]
fn torus_mid_plane_gives_annulus_with_hole() {
    let m = torus(DVec3::ZERO, 20.0, 6.0, 48, 24);
    let (neg, pos) = both(&m, Plane::new(DVec3::ZERO, DVec3::Z).unwrap());
    assert_halves_ok(&m, &neg, &pos);
    // The section is a polygonal annulus between the inner and outer rings.
    let ring = |r: f64| 0.5 * 48.0 * r * r * (TAU / 48.0).sin();
    assert!((cap_area(&neg) - (ring(26.0) - ring(14.0))).abs() < 1e-9);
    assert_eq!(connected_components(&neg).len(), 1);
}

#[test]
fn torus_cut_through_axis_gives_one_piece_per_side() {
    let m = torus(DVec3::ZERO, 20.0, 6.0, 48, 24);
    let (neg, pos) = both(
        &m,
        Plane::new(DVec3::ZERO, DVec3::new(1.0, 0.3, 0.0)).unwrap(),
    );
    assert_halves_ok(&m, &neg, &pos);
    assert_eq!(connected_components(&neg).len(), 1);
    assert_eq!(connected_components(&pos).len(), 1);
}

#[test]
fn two_rings_cut_across_give_two_pieces_per_side() {
    let m = merged(
        torus(DVec3::new(-30.0, 0.0, 0.0), 10.0, 3.0, 32, 12),
        torus(DVec3::new(30.0, 0.0, 0.0), 10.0, 3.0, 32, 12),
    );
    let pieces = split_pieces(&m, &Plane::new(DVec3::ZERO, DVec3::Y).unwrap(), 1, 1e-6).unwrap();
    assert_eq!(pieces.negative.len(), 2);
    assert_eq!(pieces.positive.len(), 2);
    for p in pieces.negative.iter().chain(&pieces.positive) {
        check_closed(p).unwrap();
        assert!(p.origins().contains(&FaceOrigin::Cap(1)));
    }
}

#[test]
fn island_inside_a_hole_is_capped() {
    // A small torus inside the hole of a big one: the mid-plane section is an annulus
    // with another annulus in its hole.
    let m = merged(
        torus(DVec3::ZERO, 20.0, 3.0, 64, 16),
        torus(DVec3::ZERO, 5.0, 2.0, 32, 16),
    );
    let (neg, pos) = both(&m, Plane::new(DVec3::ZERO, DVec3::Z).unwrap());
    assert_halves_ok(&m, &neg, &pos);
    let ring = |n: f64, r: f64| 0.5 * n * r * r * (TAU / n).sin();
    let expected = ring(64.0, 23.0) - ring(64.0, 17.0) + ring(32.0, 7.0) - ring(32.0, 3.0);
    assert!((cap_area(&neg) - expected).abs() < 1e-9);
    assert_eq!(connected_components(&neg).len(), 2);
}

/// A tetrahedron wound outward.
fn tetra(p: [DVec3; 4]) -> Mesh {
    let mut m = Mesh::new(p.to_vec(), vec![[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]]).unwrap();
    if m.signed_volume() < 0.0 {
        m.flip_winding();
    }
    m
}

/// Two tetrahedra sharing only their apex at the origin (edges stay manifold), one
/// each side of x = 0.
fn apex_to_apex() -> Mesh {
    let d = |x, y, z| DVec3::new(x, y, z);
    let left = tetra([
        d(0., 0., 0.),
        d(-2., -1., -1.),
        d(-2., 1., -1.),
        d(-2., 0., 1.),
    ]);
    let right = tetra([
        d(0., 0., 0.),
        d(2., -1., -1.),
        d(2., 1., -1.),
        d(2., 0., 1.),
    ]);
    weld_exact(merged(left, right))
}

#[test]
fn section_touching_itself_at_a_vertex() {
    // The plane z = 0 through the apex cuts two triangles that touch at that vertex.
    let m = apex_to_apex();
    check_closed(&m).unwrap();
    assert_eq!(m.vertices().len(), 7);
    let (neg, pos) = both(&m, Plane::new(DVec3::ZERO, DVec3::Z).unwrap());
    assert_halves_ok(&m, &neg, &pos);
    // Each section triangle: base 1 (the edge at x = ±2 spans y ∈ [−0.5, 0.5]), height 2.
    assert!((cap_area(&neg) - 2.0).abs() < 1e-12);
}

#[test]
fn a_vertex_on_the_plane_leaves_the_pieces_to_be_told_apart() {
    // A mesh whose parts meet only at a vertex on the plane could leave a side in two
    // pieces whatever the section: `split_whole` does not answer for it. Here, the two
    // tetrahedra above, the halves still meet at the apex each keeps.
    let m = apex_to_apex();
    let through_apex = Plane::new(DVec3::ZERO, DVec3::Z).unwrap();
    let (halves, whole) = split_whole(&m, &through_apex, 7, snap_tolerance(&m)).unwrap();
    assert!(matches!(halves, Split::Both { .. }) && !whole);
    // Just above the apex the section is two triangles, two regions: not called whole,
    // though the parts below still meet at the apex.
    let above = Plane::new(DVec3::new(0.0, 0.0, 0.1), DVec3::Z).unwrap();
    let (halves, whole) = split_whole(&m, &above, 7, snap_tolerance(&m)).unwrap();
    let Split::Both { negative, .. } = halves else {
        panic!("the plane cuts both tetrahedra");
    };
    assert!(!whole);
    assert_eq!(connected_components(&negative).len(), 1);
}

#[test]
fn a_split_called_whole_has_one_piece_on_each_side() {
    let Some(arch) = crate::test_meshes::synthetic_solid("arch") else {
        return;
    };
    let torus = torus(DVec3::ZERO, 20.0, 6.0, 24, 12);
    let (mut whole_cuts, mut split_apart) = (0, 0);
    for m in [&arch, &torus] {
        let b = m.aabb().unwrap();
        for i in 0..400 {
            // Planes through points spread over the box, normals over the sphere.
            let t = |k: u32| ((i * k) % 97) as f64 / 97.0;
            let point = b.min + (b.max - b.min) * DVec3::new(t(31), t(57), t(73));
            let plane = Plane::new(point, unit(t(11), t(43))).unwrap();
            let (halves, whole) = split_whole(m, &plane, 7, snap_tolerance(m)).unwrap();
            let Split::Both { negative, positive } = halves else {
                continue;
            };
            let pieces = [&negative, &positive].map(|h| connected_components(h).len());
            if whole {
                assert_eq!(pieces, [1, 1], "plane {plane:?}");
                whole_cuts += 1;
            } else if pieces != [1, 1] {
                split_apart += 1;
            }
        }
    }
    // Both answers came up, and some of the cuts not called whole did part a side.
    assert!(
        whole_cuts > 100 && split_apart > 10,
        "{whole_cuts} {split_apart}"
    );
}

/// Merges vertices with identical coordinates.
fn weld_exact(m: Mesh) -> Mesh {
    let (v, f, _) = m.into_parts();
    let mut out: Vec<DVec3> = Vec::new();
    let map: Vec<u32> = v
        .iter()
        .map(|p| match out.iter().position(|q| q == p) {
            Some(i) => i as u32,
            None => {
                out.push(*p);
                (out.len() - 1) as u32
            }
        })
        .collect();
    Mesh::new(out, f.iter().map(|t| t.map(|i| map[i as usize])).collect()).unwrap()
}

fn unit(a: f64, b: f64) -> DVec3 {
    // The genome's normal: R_y(b·π) R_x(a·π) ẑ.
    let (sa, ca) = (a * PI).sin_cos();
    let (sb, cb) = (b * PI).sin_cos();
    DVec3::new(sb * ca, -sa, cb * ca)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn random_planes_through_a_torus_give_closed_halves(
        px in -26.0..26.0f64, py in -26.0..26.0f64, pz in -6.0..6.0f64,
        a in 0.0..1.0f64, b in 0.0..1.0f64,
    ) {
        let m = torus(DVec3::ZERO, 20.0, 6.0, 24, 12);
        let plane = Plane::new(DVec3::new(px, py, pz), unit(a, b)).unwrap();
        match split(&m, &plane, 7, snap_tolerance(&m)).unwrap() {
            Split::Both { negative, positive } => assert_halves_ok(&m, &negative, &positive),
            Split::Negative | Split::Positive => {}
        }
    }

    #[test]
    fn axis_planes_through_cube_grid_vertices_give_closed_halves(
        k in 0u32..=8, axis in 0usize..3, tilt in 0u32..3,
    ) {
        // Planes through exact vertex rows of a subdivided box: the CAD case.
        let m = grid_box(4);
        let mut n = DVec3::ZERO;
        n[axis] = 1.0;
        n[(axis + 1) % 3] = tilt as f64;
        let mut p = DVec3::ZERO;
        p[axis] = k as f64 / 8.0;
        let plane = Plane::new(p, n).unwrap();
        match split(&m, &plane, 7, snap_tolerance(&m)).unwrap() {
            Split::Both { negative, positive } => assert_halves_ok(&m, &negative, &positive),
            Split::Negative | Split::Positive => {}
        }
    }
}

/// The unit cube with each face divided into `k`×`k` squares (many collinear points on
/// any axis-aligned section).
fn grid_box(k: u32) -> Mesh {
    let mut verts: Vec<DVec3> = Vec::new();
    let mut faces = Vec::new();
    let mut index = std::collections::HashMap::new();
    let mut vid = |p: [u32; 3], verts: &mut Vec<DVec3>| -> u32 {
        *index.entry(p).or_insert_with(|| {
            verts.push(DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64) / k as f64);
            verts.len() as u32 - 1
        })
    };
    for axis in 0..3 {
        for hi in [false, true] {
            for i in 0..k {
                for j in 0..k {
                    let corner = |di: u32, dj: u32| {
                        let mut p = [0; 3];
                        p[axis] = if hi { k } else { 0 };
                        p[(axis + 1) % 3] = i + di;
                        p[(axis + 2) % 3] = j + dj;
                        p
                    };
                    let q = [corner(0, 0), corner(1, 0), corner(1, 1), corner(0, 1)]
                        .map(|p| vid(p, &mut verts));
                    if hi {
                        faces.push([q[0], q[1], q[2]]);
                        faces.push([q[0], q[2], q[3]]);
                    } else {
                        faces.push([q[0], q[2], q[1]]);
                        faces.push([q[0], q[3], q[2]]);
                    }
                }
            }
        }
    }
    Mesh::new(verts, faces).unwrap()
}

#[test]
fn grid_box_is_a_closed_unit_cube() {
    let m = grid_box(4);
    check_closed(&m).unwrap();
    assert!((m.signed_volume() - 1.0).abs() < 1e-12);
}
