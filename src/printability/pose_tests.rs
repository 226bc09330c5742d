use super::*;
use crate::mesh::{Mesh, cuboid};
use crate::printability::hull::hull_facets;
use crate::test_meshes::synthetic;
use glam::{DMat3, DQuat, DVec3};
use proptest::prelude::*;

/// A UV hemisphere of radius `r`, dome up, closed by a flat disc fan on z = 0.
fn hemisphere(r: f64, rings: usize, segments: usize) -> Mesh {
    let mut v = vec![DVec3::new(0.0, 0.0, r)];
    for k in 1..=rings {
        let theta = std::f64::consts::FRAC_PI_2 * k as f64 / rings as f64;
        // The equator ring gets z = 0 exactly, so the disc is exactly planar.
        let z = if k == rings { 0.0 } else { r * theta.cos() };
        for j in 0..segments {
            let phi = std::f64::consts::TAU * j as f64 / segments as f64;
            v.push(DVec3::new(
                r * theta.sin() * phi.cos(),
                r * theta.sin() * phi.sin(),
                z,
            ));
        }
    }
    let centre = v.len() as u32;
    v.push(DVec3::ZERO);
    let ring = |k: usize, j: usize| (1 + (k - 1) * segments + j % segments) as u32;
    let mut f = Vec::new();
    for j in 0..segments {
        f.push([0, ring(1, j), ring(1, j + 1)]);
        for k in 1..rings {
            let (a, b) = (ring(k, j), ring(k, j + 1));
            let (c, d) = (ring(k + 1, j), ring(k + 1, j + 1));
            f.push([a, c, d]);
            f.push([a, d, b]);
        }
        f.push([centre, ring(rings, j + 1), ring(rings, j)]);
    }
    Mesh::new(v, f).unwrap()
}

/// The shared icosphere (r 20, centre (0, 0, 20)), read once; `None` when skipped.
fn sphere() -> Option<&'static Mesh> {
    static SPHERE: std::sync::OnceLock<Option<Mesh>> = std::sync::OnceLock::new();
    SPHERE.get_or_init(|| synthetic("sphere")).as_ref()
}

fn rotated(mesh: &Mesh, rot: DMat3) -> Mesh {
    let mut m = mesh.clone();
    m.transform(rot, DVec3::ZERO);
    m
}

fn stable(mesh: &Mesh) -> Pose {
    best_pose(mesh, &PoseOptions::default()).unwrap()
}

fn unconstrained(mesh: &Mesh) -> Pose {
    best_pose(
        mesh,
        &PoseOptions::default().with_mode(PoseMode::Unconstrained),
    )
    .unwrap()
}

/// Every pose must be a proper rotation that takes `up` to +Z.
fn assert_pose_consistent(p: &Pose) {
    assert!(
        (p.up.length() - 1.0).abs() < 1e-12,
        "up {} is not unit",
        p.up
    );
    assert!(
        (p.rotation * p.up - DVec3::Z).length() < 1e-12,
        "rotation takes {} to {}",
        p.up,
        p.rotation * p.up
    );
    assert!((p.rotation.determinant() - 1.0).abs() < 1e-12);
    let should_be_identity = p.rotation.transpose() * p.rotation;
    assert!(should_be_identity.abs_diff_eq(DMat3::IDENTITY, 1e-12));
}

fn parallel(a: DVec3, b: DVec3) -> bool {
    a.normalize().cross(b.normalize()).length() < 1e-9
}

#[test]
fn hemisphere_volume_is_positive() {
    // Guards the test shape itself: the winding must be outward.
    assert!(hemisphere(20.0, 16, 64).signed_volume() > 0.0);
}

#[test]
fn rotation_to_z_is_exact_next_to_the_poles() {
    // glam's from_rotation_arc returns the identity once up · Z rounds to 1, i.e. for up
    // within 2e-8 rad of +Z (a facet normal a rounding error off an axis).
    for tilt in [0.0, 1e-12, 5e-10, 1e-8, 1e-4, 0.5] {
        for pole in [1.0, -1.0] {
            let up = DVec3::new(tilt, -0.5 * tilt, pole).normalize();
            let r = rotation_to_z(up);
            assert!((r * up - DVec3::Z).length() < 1e-15, "{up}: {}", r * up);
            assert!((r.determinant() - 1.0).abs() < 1e-12);
            assert!((r.transpose() * r).abs_diff_eq(DMat3::IDENTITY, 1e-12));
        }
    }
    assert_eq!(rotation_to_z(DVec3::Z), DMat3::IDENTITY);
}

#[test]
fn cube_rests_on_a_face() {
    let p = stable(&cuboid(DVec3::ZERO, DVec3::splat(10.0)));
    assert_pose_consistent(&p);
    assert_eq!(p.overhang_mm2, 0.0);
    assert!((p.contact_area_mm2 - 100.0).abs() < 1e-9);
    assert!(p.stable);
    assert!(
        [DVec3::X, DVec3::Y, DVec3::Z]
            .iter()
            .any(|a| parallel(p.up, *a))
    );
}

#[test]
fn flat_cap_is_one_merged_facet() {
    let segments = 64;
    let m = hemisphere(20.0, 16, segments);
    let hull = hull_facets(m.vertices()).unwrap();
    let down: Vec<_> = hull
        .facets
        .iter()
        .filter(|f| f.normal.dot(-DVec3::Z) > 0.999)
        .collect();
    assert_eq!(down.len(), 1, "the disc must come out as one facet");
    let polygon = 0.5 * segments as f64 * 400.0 * (std::f64::consts::TAU / segments as f64).sin();
    assert!((down[0].area - polygon).abs() < 1e-9 * polygon);
    assert_eq!(down[0].normal, -DVec3::Z);
    // The dome is curved: no other facet may have merged more than its own triangle's
    // worth of neighbours (the largest dome triangle is far below the disc).
    assert!(hull.facets[1..].iter().all(|f| f.area < 0.1 * polygon));
}

#[test]
fn hemisphere_rests_on_its_flat_face() {
    let m = hemisphere(20.0, 16, 64);
    let p = stable(&m);
    assert_pose_consistent(&p);
    assert_eq!(p.up, DVec3::Z);
    assert_eq!(p.overhang_mm2, 0.0);
    assert!(p.stable);
    let disc = 0.5 * 64.0 * 400.0 * (std::f64::consts::TAU / 64.0).sin();
    assert!((p.contact_area_mm2 - disc).abs() < 1e-9 * disc);
}

#[test]
fn t_shape_lies_flat_on_its_side() {
    // Both "upside down on the bar" (contact 600) and "on its side" (contact 1000) have
    // no overhang; the tie goes to the larger contact.
    let Some(m) = synthetic("t_shape") else {
        return;
    };
    let p = stable(&m);
    assert_pose_consistent(&p);
    assert!(p.overhang_mm2 < 1e-9, "{p:?}");
    assert!(parallel(p.up, DVec3::Y), "{p:?}");
    assert!((p.contact_area_mm2 - 1000.0).abs() < 1e-6, "{p:?}");
}

#[test]
fn open_box_prints_opening_up() {
    let Some(m) = synthetic("open_box") else {
        return;
    };
    let p = stable(&m);
    assert_pose_consistent(&p);
    assert!(p.overhang_mm2 < 1e-9, "{p:?}");
    assert!((p.up - -DVec3::Z).length() < 1e-9, "{p:?}");
    assert!((p.contact_area_mm2 - 1600.0).abs() < 1e-6, "{p:?}");
}

#[test]
fn arch_stands_with_its_tunnel_vertical() {
    let Some(m) = synthetic("arch") else { return };
    let p = stable(&m);
    assert_pose_consistent(&p);
    assert!(p.overhang_mm2 < 1e-9, "{p:?}");
    assert!(parallel(p.up, DVec3::Y), "{p:?}");
}

#[test]
fn ramps_have_a_pose_without_overhang() {
    let Some(m) = synthetic("ramps") else { return };
    let p = stable(&m);
    assert_pose_consistent(&p);
    assert!(p.overhang_mm2 < 1e-9, "{p:?}");
    assert!(p.stable);
}

#[test]
fn jack_needs_no_support_once_tilted() {
    // The hull facet across three arm ends has normal ∝ (±1, ±1, ±1): resting on it
    // tilts every face ≥ 45° from down, and the centre of mass lies over it. It touches
    // the bed only at three corners, so the bed contact is zero.
    let Some(jack) = synthetic("jack") else {
        return;
    };
    let p = stable(&jack);
    assert_pose_consistent(&p);
    assert!(p.overhang_mm2 < 1e-9, "{p:?}");
    assert!(p.stable);
    let q = unconstrained(&jack);
    assert_pose_consistent(&q);
    assert!(q.overhang_mm2 < 1e-9, "{q:?}");
}

#[test]
fn unconstrained_is_never_worse_than_stable() {
    for name in ["t_shape", "ramps", "arch", "open_box", "mushroom"] {
        let Some(m) = synthetic(name) else { return };
        let (s, u) = (stable(&m), unconstrained(&m));
        assert_pose_consistent(&u);
        assert!(
            u.overhang_mm2 <= s.overhang_mm2 + 1e-9,
            "{name}: {u:?} vs {s:?}"
        );
    }
}

#[test]
fn placement_rests_on_the_bed_centred() {
    for name in ["t_shape", "arch", "mushroom"] {
        let Some(m) = synthetic(name) else { return };
        let p = stable(&m);
        let (r, t) = place_on_bed(&m, &p);
        let mut placed = m.clone();
        placed.transform(r, t);
        let b = placed.aabb().unwrap();
        assert!(b.min.z.abs() < 1e-9, "{name}: {b:?}");
        assert!(
            b.center().x.abs() < 1e-9 && b.center().y.abs() < 1e-9,
            "{name}: {b:?}"
        );
        // In its placed frame the piece has the same overhang with up = +Z.
        let again = crate::printability::overhang_area(&placed, DVec3::Z, &Default::default());
        assert!((again - p.overhang_mm2).abs() < 1e-6, "{name}");
    }
}

#[test]
fn degenerate_meshes_are_errors() {
    assert_eq!(
        best_pose(&Mesh::default(), &PoseOptions::default()),
        Err(PoseError::Empty)
    );
    let tri = Mesh::new(vec![DVec3::ZERO, DVec3::X, DVec3::Y], vec![[0, 1, 2]]).unwrap();
    assert_eq!(
        best_pose(&tri, &PoseOptions::default()),
        Err(PoseError::TooFewPoints { points: 3 })
    );
    let square = Mesh::new(
        vec![DVec3::ZERO, DVec3::X, DVec3::new(1.0, 1.0, 0.0), DVec3::Y],
        vec![[0, 1, 2], [0, 2, 3]],
    )
    .unwrap();
    assert!(matches!(
        best_pose(&square, &PoseOptions::default()),
        Err(PoseError::Flat { .. })
    ));
    let collinear = Mesh::new(
        (0..6).map(|i| DVec3::X * i as f64).collect(),
        vec![[0, 1, 2], [3, 4, 5]],
    )
    .unwrap();
    assert!(best_pose(&collinear, &PoseOptions::default()).is_err());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    #[test]
    fn hemisphere_finds_its_cap_in_any_orientation(
        axis in prop::array::uniform3(-1.0f64..1.0),
        angle in -3.2f64..3.2,
    ) {
        let axis = DVec3::from(axis);
        prop_assume!(axis.length() > 1e-3);
        let rot = DMat3::from_quat(DQuat::from_axis_angle(axis.normalize(), angle));
        let p = stable(&rotated(&hemisphere(20.0, 12, 48), rot));
        assert_pose_consistent(&p);
        prop_assert!(p.overhang_mm2 == 0.0, "{p:?}");
        prop_assert!((p.up - rot * DVec3::Z).length() < 1e-9, "{p:?}");
        prop_assert!(p.stable);
    }

    #[test]
    fn cut_faces_come_out_whole(n in prop::array::uniform3(-1.0f64..1.0)) {
        // A cut face is exactly planar and full of collinear points (where the plane
        // crosses edges), the inputs parry's quickhull triangulates worst: a box's cut face
        // used to split into two facets, a hemisphere's to come back dented to an inner
        // point, or with hull vertices 13 mm in front of a facet.
        let n = DVec3::from(n);
        prop_assume!(n.length() > 1e-3);
        let mut shapes = vec![
            ("box", cuboid(DVec3::ZERO, DVec3::new(10.0, 20.0, 30.0))),
            ("hemisphere", hemisphere(20.0, 12, 48)),
        ];
        shapes.extend(sphere().map(|m| ("sphere", m.clone())));
        for (name, mesh) in shapes {
            let plane = crate::mesh::Plane::new(mesh.aabb().unwrap().center(), n).unwrap();
            let snap = crate::mesh::snap_tolerance(&mesh);
            let crate::mesh::Split::Both { negative, positive } =
                crate::mesh::split(&mesh, &plane, 0, snap).unwrap()
            else {
                panic!("{name}: a plane through the centre must cut it");
            };
            for (half, out) in [(negative, plane.normal), (positive, -plane.normal)] {
                let cap: f64 = (0..half.face_count())
                    .filter(|&f| half.origins()[f] == crate::mesh::FaceOrigin::Cap(0))
                    .map(|f| 0.5 * half.face_cross(f).length())
                    .sum();
                let hull = hull_facets(half.vertices()).unwrap();
                let tol = crate::printability::hull::PLANE_TOL_REL * hull.diagonal;
                for facet in &hull.facets {
                    let front = half
                        .vertices()
                        .iter()
                        .map(|v| facet.normal.dot(*v) - facet.offset)
                        .fold(f64::NEG_INFINITY, f64::max);
                    prop_assert!(front <= tol, "{name}: a vertex {front} in front of {facet:?}");
                }
                let faces: Vec<f64> = hull
                    .facets
                    .iter()
                    .filter(|f| f.normal.dot(out) > 1.0 - 1e-9)
                    .map(|f| f.area)
                    .collect();
                // A corner in line with its neighbours to within the tolerance may be left
                // out of the polygon: at most a strip `tol` wide along its perimeter (< π·diagonal).
                prop_assert!(
                    faces.len() == 1 && (faces[0] - cap).abs() <= tol * 4.0 * hull.diagonal,
                    "{name}: cut face of {cap} mm² came out as {faces:?}"
                );
                let p = stable(&half);
                assert_pose_consistent(&p);
                prop_assert!(p.stable, "{name}: {p:?}");
                if name == "sphere" {
                    // Both halves of a sphere rest on the cut without overhang.
                    prop_assert!(p.overhang_mm2 == 0.0, "{p:?}");
                    prop_assert!((p.up + out).length() < 1e-9, "{p:?} vs {out}");
                }
            }
        }
    }

    #[test]
    fn random_hulls_get_a_consistent_stable_pose(
        pts in prop::collection::vec(prop::array::uniform3(-10.0f64..10.0), 8..40),
    ) {
        let pts: Vec<DVec3> = pts.into_iter().map(DVec3::from).collect();
        let Ok((v, f)) = parry3d_f64::transformation::try_convex_hull(&pts) else {
            return Ok(());
        };
        let m = Mesh::new(v, f).unwrap();
        prop_assume!(m.signed_volume() > 1.0);
        let p = stable(&m);
        assert_pose_consistent(&p);
        // A closed convex solid always has a facet under its centre of mass.
        prop_assert!(p.stable, "{p:?}");
        // The pose must rest on a facet that holds the centre of mass, and no facet
        // that clearly holds it may have less overhang (beyond the tie tolerance), by an
        // oracle that shares nothing with the pose search but the overhang rule.
        let (_, com) = m.volume_and_centroid();
        let diagonal = m.aabb().unwrap().diagonal();
        let facets = oracle_facets(&m, diagonal);
        let doubt = 1e-6 * diagonal;
        let overhang = |n: DVec3| crate::printability::overhang_area(&m, -n, &Default::default());
        let held: Vec<(f64, f64)> = facets
            .iter()
            .map(|(n, polygon)| (margin_in_polygon(*n, polygon, com), overhang(*n)))
            .collect();
        let least_clear = held
            .iter()
            .filter(|(margin, _)| *margin > doubt)
            .map(|&(_, o)| o)
            .fold(f64::INFINITY, f64::min);
        let least_possible = held
            .iter()
            .filter(|(margin, _)| *margin >= -doubt)
            .map(|&(_, o)| o)
            .fold(f64::INFINITY, f64::min);
        prop_assert!(p.overhang_mm2 <= least_clear + 1.0 + 1e-9, "{p:?} vs {least_clear}");
        prop_assert!(p.overhang_mm2 >= least_possible - 1e-9, "{p:?} vs {least_possible}");
        let resting = facets
            .iter()
            .position(|(n, _)| (*n + p.up).length() < 1e-6);
        prop_assert!(resting.is_some(), "{p:?} rests on no facet");
        let (margin, _) = held[resting.unwrap()];
        prop_assert!(margin >= -doubt, "{p:?}: the centre of mass is {margin} outside");
    }
}

/// The faces of the convex solid `m` (whose triangles all lie on its hull), each as its
/// outward unit normal and its corners: every vertex within 1e-7 of `diagonal` of the
/// plane of some triangle, gathered straight from the mesh without `hull_facets`.
fn oracle_facets(m: &Mesh, diagonal: f64) -> Vec<(DVec3, Vec<DVec3>)> {
    let tol = 1e-7 * diagonal;
    let mut planes: Vec<(DVec3, f64)> = Vec::new();
    for f in 0..m.face_count() {
        let c = m.face_cross(f);
        // Slivers have no trustworthy normal; their plane is also a bigger triangle's.
        if c.length() <= 1e-9 * diagonal * diagonal {
            continue;
        }
        let n = c.normalize();
        let d = n.dot(m.triangle(f)[0]);
        if !planes
            .iter()
            .any(|(q, e)| (n - *q).length() < 1e-6 && (d - e).abs() <= tol)
        {
            planes.push((n, d));
        }
    }
    planes
        .into_iter()
        .map(|(n, d)| {
            let corners = m
                .vertices()
                .iter()
                .copied()
                .filter(|v| (n.dot(*v) - d).abs() <= tol)
                .collect();
            (n, corners)
        })
        .collect()
}

/// Signed distance from `p`, projected along `n`, to the nearest edge of the convex hull
/// of `corners` (which lie in a plane with normal `n`): positive inside. The hull is
/// found by gift wrapping, the containment by the plain edge-by-edge test.
fn margin_in_polygon(n: DVec3, corners: &[DVec3], p: DVec3) -> f64 {
    let (u, v) = n.any_orthonormal_pair();
    let flat = |q: DVec3| glam::DVec2::new(q.dot(u), q.dot(v));
    let pts: Vec<glam::DVec2> = corners.iter().map(|&q| flat(q)).collect();
    if pts.len() < 3 {
        return f64::NEG_INFINITY;
    }
    // Gift wrapping, counter-clockwise in (u, v): from the leftmost point, each next
    // corner is the one with every other point on its left.
    let start = (0..pts.len())
        .min_by(|&a, &b| {
            pts[a]
                .x
                .total_cmp(&pts[b].x)
                .then(pts[a].y.total_cmp(&pts[b].y))
        })
        .unwrap();
    let mut hull = vec![start];
    loop {
        let here = pts[*hull.last().unwrap()];
        let mut next = (start + 1) % pts.len();
        for (k, &q) in pts.iter().enumerate() {
            let turn = (pts[next] - here).perp_dot(q - here);
            let farther = (q - here).length() > (pts[next] - here).length();
            if turn < 0.0 || (turn == 0.0 && farther) {
                next = k;
            }
        }
        if next == start || hull.len() > pts.len() {
            break;
        }
        hull.push(next);
    }
    let q = flat(p);
    (0..hull.len())
        .map(|k| {
            let (a, b) = (pts[hull[k]], pts[hull[(k + 1) % hull.len()]]);
            (b - a).perp_dot(q - a) / (b - a).length()
        })
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn no_stable_facet_falls_back_to_the_nearest_plane() {
    // A centre of mass outside the hull (what an open mesh can produce) lies over no
    // facet; the search must still answer, and say the pose is not stable.
    let m = cuboid(DVec3::ZERO, DVec3::splat(10.0));
    let eval = OverhangEvaluator::new(&m, &OverhangOptions::default());
    let hull = hull_facets(eval.vertices()).unwrap();
    let search = Search {
        eval: &eval,
        hull: &hull,
        com: DVec3::splat(50.0),
        tie: 1.0,
        bed_tolerance: 0.2,
        build: None,
    };
    let p = search.stable();
    assert_pose_consistent(&p);
    assert!(!p.stable);
    // The +X, +Y and +Z faces are the nearest planes (40 mm); it rests on one of them.
    assert!([DVec3::X, DVec3::Y, DVec3::Z].contains(&-p.up), "{p:?}");
}

/// The stable pose of `mesh` as if its centre of mass were at `com`.
fn stable_with_com(mesh: &Mesh, com: DVec3) -> Pose {
    let eval = OverhangEvaluator::new(mesh, &OverhangOptions::default());
    let hull = hull_facets(eval.vertices()).unwrap();
    Search {
        eval: &eval,
        hull: &hull,
        com,
        tie: 1.0,
        bed_tolerance: 0.2,
        build: None,
    }
    .stable()
}

#[test]
fn a_centre_of_mass_exactly_over_an_edge_is_not_stable() {
    // A 20 × 10 × 5 box with its centre of mass put on the middle of its x = 20 face:
    // exactly over an edge of the four faces that meet there (the 200 mm² bottom and
    // top, the 100 mm² sides) and over the middle of the two 50 mm² ends. Every pose
    // has no overhang, so the largest contact would win; only the ends hold it.
    let slab = cuboid(DVec3::ZERO, DVec3::new(20.0, 10.0, 5.0));
    let p = stable_with_com(&slab, DVec3::new(20.0, 5.0, 2.5));
    assert_pose_consistent(&p);
    assert!(p.stable, "{p:?}");
    assert!(
        parallel(p.up, DVec3::X),
        "rests on a face it would tip off: {p:?}"
    );
    assert!((p.contact_area_mm2 - 50.0).abs() < 1e-9, "{p:?}");
    // A micrometre inside the edge is stable (far beyond the rounding margin): the
    // bottom wins on its contact.
    let p = stable_with_com(&slab, DVec3::new(20.0 - 1e-3, 5.0, 2.5));
    assert!(p.stable && parallel(p.up, DVec3::Z), "{p:?}");
    assert!((p.contact_area_mm2 - 200.0).abs() < 1e-9, "{p:?}");
}

/// A lollipop on a small square foot: the convex hull of a ball of radius 10 centred
/// at (10, 0, 30) and the foot's corners (±2, ±2, 0). Its sides are at most 34° from
/// vertical, so standing on the foot nothing overhangs, but its centre of mass lies
/// far beyond the foot's x = 2 edge.
fn leaning_lollipop() -> Mesh {
    let n = 400;
    let mut points: Vec<DVec3> = (0..n)
        .map(|k| {
            let z = 1.0 - (2.0 * k as f64 + 1.0) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let phi = k as f64 * std::f64::consts::PI * (3.0 - 5f64.sqrt());
            DVec3::new(10.0, 0.0, 30.0) + 10.0 * DVec3::new(r * phi.cos(), r * phi.sin(), z)
        })
        .collect();
    points.extend(
        [(-2.0, -2.0), (2.0, -2.0), (2.0, 2.0), (-2.0, 2.0)].map(|(x, y)| DVec3::new(x, y, 0.0)),
    );
    let (v, f) = parry3d_f64::transformation::try_convex_hull(&points).unwrap();
    Mesh::new(v, f).unwrap()
}

#[test]
fn a_top_heavy_piece_does_not_stand_on_its_foot() {
    let m = leaning_lollipop();
    assert!(m.signed_volume() > 0.0);
    // The premise: on its foot it needs no support, and it would fall over.
    let foot = crate::printability::overhang_area(&m, DVec3::Z, &OverhangOptions::default());
    assert_eq!(foot, 0.0);
    let (_, com) = m.volume_and_centroid();
    assert!(com.x > 2.0 + 1.0, "{com}");
    let p = stable(&m);
    assert_pose_consistent(&p);
    assert!(p.stable, "{p:?}");
    assert!(!parallel(p.up, DVec3::Z), "stands on its foot: {p:?}");
    // Every pose that holds costs support beyond the tie tolerance, so the foot would
    // win on overhang alone: balance is what rules it out.
    assert!(p.overhang_mm2 > 1.0, "{p:?}");
    // Without balance the foot is the answer, and the pose says it is not stable.
    let q = unconstrained(&m);
    assert_eq!(q.overhang_mm2, 0.0, "{q:?}");
    assert!(!q.stable, "{q:?}");
}

fn fitting(mesh: &Mesh, build: DVec3) -> Pose {
    best_pose(mesh, &PoseOptions::default().with_build_volume(Some(build))).unwrap()
}

/// Extents of `mesh` placed on the bed in `pose`.
fn placed_size(mesh: &Mesh, pose: &Pose) -> DVec3 {
    let (r, t) = place_on_bed(mesh, pose);
    let mut m = mesh.clone();
    m.transform(r, t);
    m.aabb().unwrap().size()
}

#[test]
fn a_bar_longer_than_the_bed_is_turned_diagonally() {
    // 300 × 10 × 10 mm fits a 250 × 210 bed only turned by about 40°.
    let bar = cuboid(DVec3::ZERO, DVec3::new(300.0, 10.0, 10.0));
    let build = DVec3::new(250.0, 210.0, 210.0);
    let p = fitting(&bar, build);
    assert_eq!(p.oversize, 0.0);
    assert_eq!(p.overhang_mm2, 0.0);
    let size = placed_size(&bar, &p);
    assert!(
        size.x <= build.x + 1e-9 && size.y <= build.y + 1e-9 && size.z <= build.z + 1e-9,
        "{size}"
    );
    assert!((p.rotation.determinant() - 1.0).abs() < 1e-12);
    assert!((p.rotation * p.up - DVec3::Z).length() < 1e-12);
}

#[test]
fn a_column_too_tall_to_stand_is_laid_down() {
    // Standing (the best pose without a limit ties with lying; both have no overhang)
    // it is 300 mm tall: too tall for 210.
    let column = cuboid(DVec3::ZERO, DVec3::new(20.0, 30.0, 300.0));
    let p = fitting(&column, DVec3::new(250.0, 210.0, 210.0));
    assert_eq!(p.oversize, 0.0);
    assert!(p.up.z.abs() < 1e-12, "still standing: {:?}", p.up);
    assert!(placed_size(&column, &p).z <= 210.0 + 1e-9);
}

#[test]
fn a_piece_that_fits_no_way_reports_how_far_off_it_is() {
    let slab = cuboid(DVec3::ZERO, DVec3::new(400.0, 400.0, 10.0));
    let p = fitting(&slab, DVec3::new(250.0, 210.0, 210.0));
    // Flat on the bed its footprint is 400 × 400 against 250 × 210: 400/210 − 1.
    assert!(
        (p.oversize - (400.0 / 210.0 - 1.0)).abs() < 1e-6,
        "{}",
        p.oversize
    );
    // Without a limit nothing is oversize.
    assert_eq!(stable(&slab).oversize, 0.0);
}

/// Poses of every piece of `mesh` cut by the planes `cuts` in turn (a BSP of depth
/// `cuts.len()`), each piece as the split leaves it.
fn poses_of_pieces(mesh: &Mesh, cuts: &[crate::mesh::Plane]) -> Vec<Pose> {
    use crate::mesh::{snap_tolerance, split_pieces};
    let snap = snap_tolerance(mesh);
    let mut cells = vec![mesh.clone()];
    for (c, plane) in cuts.iter().enumerate() {
        cells = cells
            .iter()
            .flat_map(|cell| {
                let pieces = split_pieces(cell, plane, c as u32, snap).unwrap();
                pieces.negative.into_iter().chain(pieces.positive)
            })
            .collect();
    }
    let opts = PoseOptions::default();
    cells.iter().map(|p| best_pose(p, &opts).unwrap()).collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// Leaving the vertices enclosed by their neighbours out of the hulls changes no
    /// pose of any piece, through two levels of cuts: a mark the split kept wrongly
    /// (a vertex whose neighbours the cut took) would drop a real hull corner.
    #[test]
    fn marking_enclosed_vertices_changes_no_pose(
        genes in proptest::collection::vec(0.0..1.0f64, 6),
    ) {
        let Some(model) = crate::test_meshes::load("decimated/bunny_10pct.stl") else {
            return Ok(());
        };
        let b = model.aabb().unwrap();
        let plane = |g: &[f64]| {
            let (theta, phi) = (g[0] * std::f64::consts::PI, g[1] * std::f64::consts::TAU);
            let n = DVec3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos());
            // Through the middle half of the box, so that both sides hold material.
            let at = b.min + b.size() * (0.25 + 0.5 * g[2]);
            crate::mesh::Plane::new(at, n).unwrap()
        };
        let cuts = [plane(&genes[..3]), plane(&genes[3..])];
        let marked = model.clone().with_enclosed_vertices();
        prop_assert!(marked.enclosed_vertices().unwrap().iter().any(|&e| e));
        let plain = poses_of_pieces(&model, &cuts);
        let lean = poses_of_pieces(&marked, &cuts);
        prop_assert_eq!(plain.len(), lean.len());
        for (p, q) in plain.iter().zip(&lean) {
            prop_assert!((p.overhang_mm2 - q.overhang_mm2).abs() <= 1e-9, "{p:?} vs {q:?}");
            prop_assert!(p.up.distance(q.up) <= 1e-9, "{p:?} vs {q:?}");
            prop_assert_eq!(p.stable, q.stable);
        }
    }
}
