use super::*;
use crate::mesh::{Mesh, cuboid};
use crate::test_meshes::{load, synthetic};
use glam::{DMat3, DQuat, DVec3};
use proptest::prelude::*;
use std::sync::OnceLock;

/// Two meshes as one (disjoint parts are fine for overhang).
fn union(a: &Mesh, b: &Mesh) -> Mesh {
    let mut v = a.vertices().to_vec();
    let n = v.len() as u32;
    v.extend_from_slice(b.vertices());
    let mut f = a.faces().to_vec();
    f.extend(b.faces().iter().map(|t| t.map(|i| i + n)));
    Mesh::new(v, f).unwrap()
}

fn rotated(mesh: &Mesh, rot: DMat3) -> Mesh {
    let mut m = mesh.clone();
    m.transform(rot, DVec3::ZERO);
    m
}

/// The rule written out face by face, straight from its definition: the oracle.
fn naive_overhang(mesh: &Mesh, up: DVec3, opts: &OverhangOptions) -> f64 {
    let up = up.normalize();
    let low = mesh
        .faces()
        .iter()
        .flatten()
        .map(|&i| mesh.vertices()[i as usize].dot(up))
        .fold(f64::INFINITY, f64::min);
    let mut sum = 0.0;
    for f in 0..mesh.face_count() {
        let c = mesh.face_cross(f);
        if c.length() == 0.0 {
            continue;
        }
        let n = c.normalize();
        let down = n.dot(up) < -opts.critical_angle_deg.to_radians().cos();
        let on_bed = mesh
            .triangle(f)
            .iter()
            .all(|p| p.dot(up) - low <= opts.bed_tolerance_mm);
        if down && !on_bed {
            sum += 0.5 * c.length();
        }
    }
    sum
}

fn area(mesh: &Mesh, up: DVec3) -> f64 {
    overhang_area(mesh, up, &OverhangOptions::default())
}

fn assert_close(got: f64, want: f64, tol: f64) {
    assert!((got - want).abs() <= tol, "got {got}, want {want} ± {tol}");
}

#[test]
fn box_on_the_bed_has_no_overhang_along_its_axes() {
    let m = cuboid(DVec3::ZERO, DVec3::new(10.0, 20.0, 30.0));
    for up in [
        DVec3::X,
        DVec3::Y,
        DVec3::Z,
        -DVec3::X,
        -DVec3::Y,
        -DVec3::Z,
    ] {
        assert_eq!(area(&m, up), 0.0, "up = {up}");
    }
}

#[test]
fn slightly_tilted_box_lifts_its_base_off_the_bed() {
    // Tilted by atan(0.1) ≈ 5.7°: the base now spans 1 mm of height, beyond the 0.2 mm
    // bed tolerance, and still faces down well within 45°.
    let m = cuboid(DVec3::ZERO, DVec3::splat(10.0));
    assert_close(area(&m, DVec3::new(0.1, 0.0, 1.0)), 100.0, 1e-9);
}

#[test]
fn floating_slab_overhangs_by_its_underside() {
    let post = cuboid(DVec3::ZERO, DVec3::splat(10.0));
    let slab = cuboid(DVec3::new(-10.0, -10.0, 20.0), DVec3::new(20.0, 20.0, 22.0));
    assert_close(area(&union(&post, &slab), DVec3::Z), 900.0, 1e-9);
    // Upside down the slab is the base, and the post's top floats 10 mm above it.
    assert_close(area(&union(&post, &slab), -DVec3::Z), 100.0, 1e-9);
}

#[test]
fn bed_tolerance_decides_what_rests_on_the_bed() {
    let base = cuboid(DVec3::ZERO, DVec3::splat(10.0));
    let near = cuboid(DVec3::new(20.0, 0.0, 0.15), DVec3::new(30.0, 10.0, 5.0));
    let far = cuboid(DVec3::new(20.0, 0.0, 0.25), DVec3::new(30.0, 10.0, 5.0));
    assert_eq!(area(&union(&base, &near), DVec3::Z), 0.0);
    assert_close(area(&union(&base, &far), DVec3::Z), 100.0, 1e-9);
    let strict = OverhangOptions::default().with_bed_tolerance_mm(0.1);
    assert_close(
        overhang_area(&union(&base, &near), DVec3::Z, &strict),
        100.0,
        1e-9,
    );
}

#[test]
fn tilted_slab_counts_its_underside_or_its_low_end() {
    // A 40×20×2 slab turned about Y. At 30° its underside (800) is within 45° of down;
    // at 50° the underside no longer counts but the low end face (20×2) does.
    let slab = cuboid(DVec3::new(-20.0, -10.0, -1.0), DVec3::new(20.0, 10.0, 1.0));
    for (deg, want) in [
        (30.0_f64, 800.0),
        (50.0, 40.0),
        (-30.0, 800.0),
        (-50.0, 40.0),
    ] {
        let m = rotated(&slab, DMat3::from_rotation_y(deg.to_radians()));
        assert_close(area(&m, DVec3::Z), want, 1e-9);
    }
}

#[test]
fn threshold_is_strict() {
    let m = union(
        &cuboid(DVec3::ZERO, DVec3::splat(10.0)),
        &cuboid(DVec3::new(0.0, 0.0, 20.0), DVec3::new(10.0, 10.0, 21.0)),
    );
    // θc = 0: only normals strictly within 0° of down count, i.e. none, even the floating
    // underside that points exactly down.
    let zero = OverhangOptions::default().with_critical_angle_deg(0.0);
    assert_eq!(overhang_area(&m, DVec3::Z, &zero), 0.0);
    // θc = 90: vertical faces (n·up = 0) stay out; only the floating underside counts.
    let ninety = OverhangOptions::default().with_critical_angle_deg(90.0);
    assert_close(overhang_area(&m, DVec3::Z, &ninety), 100.0, 1e-9);
}

/// A prism 2 mm long (x) over the right triangle (y, z) = (0, 0), (0, 3), (3, 3): its
/// underside, from the bed edge up to the top, faces exactly 45° from straight down.
///
/// The underside's cross products are (0, ±6, ∓6), whose unit normal rounds to exactly
/// −cos 45° in z (by division and by multiplication with the reciprocal alike), so the
/// face sits on the threshold itself, not a rounding error to either side.
fn prism_at_45() -> Mesh {
    let v = [
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 3.0],
        [0.0, 3.0, 3.0],
        [2.0, 0.0, 0.0],
        [2.0, 0.0, 3.0],
        [2.0, 3.0, 3.0],
    ];
    let f = [
        [0, 1, 2],
        [3, 5, 4],
        [0, 3, 4],
        [0, 4, 1],
        [1, 4, 5],
        [1, 5, 2],
        [0, 2, 5],
        [0, 5, 3],
    ];
    Mesh::new(v.map(DVec3::from).to_vec(), f.to_vec()).unwrap()
}

#[test]
fn a_face_exactly_at_the_critical_angle_does_not_overhang() {
    let m = prism_at_45();
    crate::mesh::check_closed(&m).unwrap();
    assert!(m.signed_volume() > 0.0);
    let underside = [6, 7];
    for f in underside {
        let n = m.face_cross(f) / m.face_cross(f).length();
        assert_eq!(
            n.z,
            -45f64.to_radians().cos(),
            "the test face is off the threshold"
        );
        assert_eq!(m.face_cross(f).normalize().z, n.z);
    }
    let at = |deg: f64| OverhangOptions::default().with_critical_angle_deg(deg);
    let flagged = |deg: f64| -> Vec<usize> {
        let flags = overhanging_faces(&m, DVec3::Z, &at(deg));
        (0..m.face_count()).filter(|&f| flags[f]).collect()
    };
    // Strictly within θc of down: exactly at it is not, for both ways of asking.
    assert_eq!(overhang_area(&m, DVec3::Z, &at(45.0)), 0.0);
    assert_eq!(flagged(45.0), Vec::<usize>::new());
    // A hair wider and the whole underside (3√2 × 2 mm) counts; a hair narrower, nothing.
    assert_close(
        overhang_area(&m, DVec3::Z, &at(45.0001)),
        6.0 * 2f64.sqrt(),
        1e-12,
    );
    assert_eq!(flagged(45.0001), underside);
    assert_eq!(overhang_area(&m, DVec3::Z, &at(44.9999)), 0.0);
    assert_eq!(flagged(44.9999), Vec::<usize>::new());
}

#[test]
fn a_face_rests_on_the_bed_only_with_all_three_corners() {
    // A tetrahedron whose bottom face A C B has A and B on the bed and C lifted by `lift`
    // (5.7° from straight down); the other faces are vertical or face up. The bottom
    // face is written with each corner in each position in turn, so a bed test that
    // looks at only some of the corners misses the lifted one in one of them.
    let (a, b, c, d) = (0u32, 1, 2, 3);
    for lift in [1.0, 0.15] {
        let v = vec![
            DVec3::ZERO,
            DVec3::new(10.0, 0.0, 0.0),
            DVec3::new(0.0, 10.0, lift),
            DVec3::new(0.0, 0.0, 10.0),
        ];
        let bottom = 0.5 * (v[2] - v[0]).cross(v[1] - v[0]).length();
        for bottom_face in [[a, c, b], [c, b, a], [b, a, c]] {
            let f = vec![bottom_face, [a, b, d], [a, d, c], [b, c, d]];
            let m = Mesh::new(v.clone(), f).unwrap();
            crate::mesh::check_closed(&m).unwrap();
            let o = OverhangEvaluator::new(&m, &OverhangOptions::default()).evaluate(DVec3::Z);
            let flags = overhanging_faces(&m, DVec3::Z, &OverhangOptions::default());
            if lift > 0.2 {
                assert_close(o.overhang_mm2, bottom, 1e-9);
                assert_eq!(o.bed_mm2, 0.0, "{bottom_face:?}");
                assert_eq!(flags, [true, false, false, false], "{bottom_face:?}");
            } else {
                // Lifted less than the bed tolerance: all three corners rest.
                assert_eq!(o.overhang_mm2, 0.0, "{bottom_face:?}");
                assert_close(o.bed_mm2, bottom, 1e-9);
                assert_eq!(flags, [false; 4], "{bottom_face:?}");
            }
        }
    }
}

#[test]
fn ramps_left_face_sits_at_63_4_degrees() {
    let Some(m) = synthetic("ramps") else { return };
    let left = 20.0 * 500f64.sqrt();
    let right = 20.0 * 2000f64.sqrt();
    assert_close(area(&m, DVec3::Z), right, 1e-3);
    let at = |deg| {
        overhang_area(
            &m,
            DVec3::Z,
            &OverhangOptions::default().with_critical_angle_deg(deg),
        )
    };
    assert_close(at(63.0), right, 1e-3);
    assert_close(at(64.0), right + left, 1e-3);
}

#[test]
fn synthetic_shapes_as_stored_match_the_sources_table() {
    // SOURCES.md excludes only faces exactly on the plate, i.e. a bed tolerance of 0
    // (checked independently: sphere and torus differ with 0.2 mm, see below).
    // Tolerances are half a unit in the table's last digit, plus float32 rounding.
    let exact = OverhangOptions::default().with_bed_tolerance_mm(0.0);
    for (name, want, tol) in [
        ("t_shape", 500.0, 1e-6),
        ("open_box", 1156.0, 1e-6),
        ("ramps", 894.427, 6e-4),
        ("jack", 1000.0, 1e-6),
        ("mushroom", 1176.2, 0.06),
        ("arch", 471.0, 0.06),
        ("sphere", 738.6, 0.06),
        ("torus", 1182.8, 0.06),
    ] {
        let Some(m) = synthetic(name) else { return };
        let got = overhang_area(&m, DVec3::Z, &exact);
        assert!(
            (got - want).abs() <= tol,
            "{name}: got {got}, want {want} ± {tol}"
        );
    }
}

#[test]
fn default_bed_tolerance_takes_in_the_lowest_band_of_round_shapes() {
    // With the default 0.2 mm the faces around the sphere's lowest vertex (next ring at
    // 0.048 and 0.062 mm) and the torus's two lowest bands (next ring at 0.051 mm) rest
    // on the bed. Only these two shapes change; the values come from an independent
    // script over the same files.
    for (name, want) in [
        ("sphere", 723.119),
        ("torus", 985.666),
        ("t_shape", 500.0),
        ("open_box", 1156.0),
        ("ramps", 894.427),
        ("jack", 1000.0),
        ("mushroom", 1176.206),
        ("arch", 471.050),
    ] {
        let Some(m) = synthetic(name) else { return };
        let got = area(&m, DVec3::Z);
        assert!((got - want).abs() <= 6e-4, "{name}: got {got}, want {want}");
    }
}

#[test]
fn evaluator_splits_downward_area_into_overhang_and_bed() {
    let Some(m) = synthetic("open_box") else {
        return;
    };
    let ev = OverhangEvaluator::new(&m, &OverhangOptions::default());
    let o = ev.evaluate(DVec3::Z);
    assert_close(o.overhang_mm2, 1156.0, 1e-6);
    assert_close(o.bed_mm2, 40.0 * 40.0 - 34.0 * 34.0, 1e-6);
    // A bound below the answer gives up; one above it changes nothing.
    assert_eq!(ev.evaluate_bounded(DVec3::Z, 0.0, 1000.0), None);
    assert_eq!(ev.evaluate_bounded(DVec3::Z, 0.0, 2000.0), Some(o));
}

#[test]
fn degenerate_inputs_do_not_panic() {
    let empty = Mesh::default();
    assert_eq!(area(&empty, DVec3::Z), 0.0);
    let m = cuboid(DVec3::ZERO, DVec3::ONE);
    assert_eq!(area(&m, DVec3::ZERO), 0.0);
    // A face with all three corners on one point has no normal and no area.
    let v = vec![DVec3::ZERO; 3];
    let m = Mesh::new(v, vec![[0, 1, 2]]).unwrap();
    assert_eq!(area(&m, DVec3::Z), 0.0);
}

#[test]
fn evaluator_matches_naive_loop_on_bunny() {
    let Some(m) = load("decimated/bunny_10pct.stl") else {
        return;
    };
    let opts = OverhangOptions::default();
    let ev = OverhangEvaluator::new(&m, &opts);
    for k in 0..200 {
        let up = fibonacci(k, 200);
        assert_close(ev.area(up), naive_overhang(&m, up, &opts), 1e-9);
    }
}

fn fibonacci(k: usize, n: usize) -> DVec3 {
    let z = 1.0 - (2.0 * k as f64 + 1.0) / n as f64;
    let r = (1.0 - z * z).sqrt();
    let phi = k as f64 * std::f64::consts::PI * (3.0 - 5f64.sqrt());
    DVec3::new(r * phi.cos(), r * phi.sin(), z)
}

/// Six synthetic shapes, read once; `None` when the shared meshes are skipped.
fn shapes() -> Option<&'static [Mesh]> {
    static SHAPES: OnceLock<Option<Vec<Mesh>>> = OnceLock::new();
    SHAPES
        .get_or_init(|| {
            ["t_shape", "ramps", "jack", "arch", "mushroom", "open_box"]
                .iter()
                .map(|n| synthetic(n))
                .collect()
        })
        .as_deref()
}

fn unit(v: [f64; 3]) -> Option<DVec3> {
    let v = DVec3::from(v);
    (v.length() > 1e-3).then(|| v.normalize())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn overhang_is_invariant_under_rotation_about_up(
        shape in 0usize..6,
        up in prop::array::uniform3(-1.0f64..1.0),
        angle in -3.2f64..3.2,
    ) {
        let Some(up) = unit(up) else { return Ok(()) };
        let Some(shapes) = shapes() else { return Ok(()) };
        let m = &shapes[shape];
        let spun = rotated(m, DMat3::from_axis_angle(up, angle));
        let (a, b) = (area(m, up), area(&spun, up));
        prop_assert!((a - b).abs() <= 1e-6 * (1.0 + a), "{a} vs {b}");
    }

    #[test]
    fn overhang_follows_the_mesh_when_up_turns_with_it(
        shape in 0usize..6,
        up in prop::array::uniform3(-1.0f64..1.0),
        axis in prop::array::uniform3(-1.0f64..1.0),
        angle in -3.2f64..3.2,
    ) {
        let (Some(up), Some(axis)) = (unit(up), unit(axis)) else { return Ok(()) };
        let Some(shapes) = shapes() else { return Ok(()) };
        let m = &shapes[shape];
        let rot = DMat3::from_quat(DQuat::from_axis_angle(axis, angle));
        let (a, b) = (area(m, up), area(&rotated(m, rot), rot * up));
        prop_assert!((a - b).abs() <= 1e-6 * (1.0 + a), "{a} vs {b}");
    }

    #[test]
    fn evaluator_matches_naive_loop(
        shape in 0usize..6,
        up in prop::array::uniform3(-1.0f64..1.0),
        crit in 1.0f64..89.0,
        tol in 0.0f64..2.0,
    ) {
        let Some(up) = unit(up) else { return Ok(()) };
        let Some(shapes) = shapes() else { return Ok(()) };
        let m = &shapes[shape];
        let opts = OverhangOptions { critical_angle_deg: crit, bed_tolerance_mm: tol };
        let fast = OverhangEvaluator::new(m, &opts).area(up);
        prop_assert!((fast - naive_overhang(m, up, &opts)).abs() <= 1e-9);
    }
}

#[test]
fn the_faces_flagged_one_by_one_add_up_to_the_evaluators_area() {
    let Some(mesh) = load("decimated/bunny_10pct.stl") else {
        return;
    };
    let opts = OverhangOptions::default();
    let evaluator = OverhangEvaluator::new(&mesh, &opts);
    for up in [DVec3::Z, DVec3::new(0.3, -0.5, 0.8), -DVec3::X] {
        let flagged = overhanging_faces(&mesh, up, &opts);
        let sum: f64 = (0..mesh.face_count())
            .filter(|&f| flagged[f])
            .map(|f| 0.5 * mesh.face_cross(f).length())
            .sum();
        let want = evaluator.area(up);
        assert!(
            (sum - want).abs() <= 1e-9 * want.max(1.0),
            "{sum} vs {want}"
        );
    }
}
