//! Connectors on real meshes: closed pieces, exact hole volumes, pins that sit in both
//! holes inside the model, walls kept, no overhang added, `--connectors none`.

use std::path::Path;

use cleave::connectors::{ConnectorKind, ConnectorOptions, hole};
use cleave::decompose::{DecomposeConfig, apply_genome};
use cleave::mesh::{FaceOrigin, Mesh, check_closed, into_solid, read_stl};
use cleave::search::CutGenome;
use glam::DMat4;
use parry3d_f64::query::PointQuery;
use parry3d_f64::shape::{TriMesh, TriMeshFlags};

use crate::util::{all_shared_stls, sample};

/// One cut across the middle (normal +Z).
const ONE_CUT: [[f64; 5]; 1] = [[0.5, 0.5, 0.5, 0.0, 0.0]];
/// Across the middle, then upright through one half (normal +X).
const TWO_CUTS: [[f64; 5]; 2] = [[0.5, 0.5, 0.45, 0.0, 0.0], [0.5, 0.5, 0.7, 0.0, 0.5]];

fn config(kind: ConnectorKind) -> DecomposeConfig {
    DecomposeConfig {
        label_pieces: false,
        connectors: ConnectorOptions {
            kind,
            ..ConnectorOptions::default()
        },
        ..DecomposeConfig::default()
    }
}

fn model(path: &Path) -> Mesh {
    into_solid(read_stl(path).unwrap().mesh).unwrap()
}

/// A piece back in the model's frame.
fn in_model(mesh: &Mesh, to_model: DMat4) -> Mesh {
    let mut m = mesh.clone();
    let (_, rotation, translation) = to_model.to_scale_rotation_translation();
    m.transform(glam::DMat3::from_quat(rotation), translation);
    m
}

fn solid(mesh: &Mesh) -> TriMesh {
    TriMesh::with_flags(
        mesh.vertices().to_vec(),
        mesh.faces().to_vec(),
        TriMeshFlags::ORIENTED,
    )
    .unwrap()
}

/// Checks every promise of the connectors of `genome` on `mesh`; returns
/// (joints, connectors). `every_joint`: each joint of 3 cm² or more must hold one (true
/// of the six models; a thin-walled synthetic shape may only be glued).
fn check(name: &str, mesh: &Mesh, genome: &[[f64; 5]], every_joint: bool) -> (usize, usize) {
    let genome: CutGenome = genome.to_vec();
    let with = apply_genome(mesh, &genome, &config(ConnectorKind::Dowel)).unwrap();
    let without = apply_genome(mesh, &genome, &config(ConnectorKind::None)).unwrap();
    assert!(
        without.connectors.connectors.is_empty(),
        "{name}: none asked"
    );
    assert_eq!(with.pieces.len(), without.pieces.len());
    let options = ConnectorOptions::default();
    let critical = DecomposeConfig::default()
        .objective
        .pose
        .overhang
        .critical_angle_deg;
    let original = solid(mesh);
    let in_frame: Vec<Mesh> = with
        .pieces
        .iter()
        .map(|p| in_model(&p.placed, p.to_model))
        .collect();
    let solids: Vec<TriMesh> = in_frame.iter().map(solid).collect();
    let mut removed = vec![0.0; with.pieces.len()];
    for (k, c) in with.connectors.connectors.iter().enumerate() {
        let tag = format!(
            "{name}: connector {k} (cut {}, pieces {:?})",
            c.cut, c.pieces
        );
        let radius = 0.5 * c.diameter_mm + c.clearance_mm;
        for (side, dir) in [(0, -c.axis), (1, c.axis)] {
            let piece = c.pieces[side];
            let wall_depth = c.depth_mm[side] + 0.5 * options.depth_clearance_mm;
            let h = hole(
                c.position,
                dir,
                radius,
                wall_depth,
                with.pieces[piece].up,
                critical,
            );
            // Its volume: a prism over the profile, and a pyramid to a roof's apex.
            let ring = &h.recess.outline;
            let area: f64 = (1..ring.len() - 1)
                .map(|i| 0.5 * (ring[i] - ring[0]).cross(ring[i + 1] - ring[0]).length())
                .sum();
            let end = c.position + dir * wall_depth;
            let roof = h
                .recess
                .apex
                .map_or(0.0, |a| (a - end).dot(dir) * area / 3.0);
            removed[piece] += area * wall_depth + roof;
            // The wall: every point of the hole's surface at least min_wall from every
            // other surface of its piece.
            let piece_mesh = &in_frame[piece];
            let others: Vec<[u32; 3]> = piece_mesh
                .faces()
                .iter()
                .zip(piece_mesh.origins())
                .filter(|(_, o)| {
                    !matches!(o, FaceOrigin::Hole(_)) && **o != FaceOrigin::Cap(c.cut as u32)
                })
                .map(|(f, _)| *f)
                .collect();
            let surface = TriMesh::new(piece_mesh.vertices().to_vec(), others).unwrap();
            for s in &h.samples {
                let d = surface.distance_to_local_point(*s, false);
                assert!(
                    d >= options.min_wall_mm - 1e-6,
                    "{tag}: wall {d:.3} mm in piece {piece}"
                );
            }
        }
        // The pin, at its place: inside the model, outside every piece, with the
        // clearance free around it.
        let (u, v) = (
            c.axis.any_orthonormal_vector(),
            c.axis.cross(c.axis.any_orthonormal_vector()),
        );
        let [da, db] = c.depth_mm;
        for t in [-da + 0.2, -0.5 * da, -0.2, 0.2, 0.5 * db, db - 0.2] {
            for rr in [
                0.0,
                0.5 * c.diameter_mm,
                0.5 * c.diameter_mm + 0.5 * c.clearance_mm,
            ] {
                for j in 0..12 {
                    let a = std::f64::consts::TAU * j as f64 / 12.0;
                    let p = c.position + c.axis * t + (u * a.cos() + v * a.sin()) * rr;
                    assert!(
                        original.contains_local_point(p),
                        "{tag}: pin point {p} outside the model"
                    );
                    for (i, s) in solids.iter().enumerate() {
                        assert!(
                            !s.contains_local_point(p),
                            "{tag}: pin point {p} inside piece {i}"
                        );
                    }
                }
            }
        }
    }
    let mut per_piece = vec![0usize; with.pieces.len()];
    for c in &with.connectors.connectors {
        per_piece[c.pieces[0]] += 1;
        per_piece[c.pieces[1]] += 1;
    }
    for (i, (p, q)) in with.pieces.iter().zip(&without.pieces).enumerate() {
        check_closed(&p.placed).unwrap_or_else(|e| panic!("{name}: piece {i}: {e}"));
        let want = q.volume_mm3 - removed[i];
        assert!(
            (p.volume_mm3 - want).abs() <= 1e-6 * q.volume_mm3,
            "{name}: piece {i} volume {} vs {want}",
            p.volume_mm3
        );
        let added = p.overhang_mm2 - q.overhang_mm2;
        assert!(
            added <= 1.0 * per_piece[i] as f64 + 1e-9,
            "{name}: piece {i}: {added:.3} mm² of overhang for {} connectors",
            per_piece[i]
        );
    }
    for j in &with.connectors.joints {
        assert!(
            !every_joint || j.area_mm2 < 300.0 || j.connectors > 0,
            "{name}: a joint of {:.0} mm² (cut {}, pieces {:?}) has no connector",
            j.area_mm2,
            j.cut,
            j.pieces
        );
    }
    assert_eq!(
        with.connectors.pins.iter().map(|p| p.count).sum::<usize>(),
        with.connectors.connectors.len()
    );
    (
        with.connectors.joints.len(),
        with.connectors.connectors.len(),
    )
}

#[test]
fn the_sample_gets_connectors_that_keep_every_promise() {
    let mesh = model(&sample());
    let (joints, connectors) = check("sample", &mesh, &ONE_CUT, true);
    assert!(
        joints >= 1 && connectors >= 1,
        "{joints} joints, {connectors} connectors"
    );
    let (joints, connectors) = check("sample, two cuts", &mesh, &TWO_CUTS, true);
    assert!(
        joints >= 2 && connectors >= 2,
        "{joints} joints, {connectors} connectors"
    );
}

#[test]
fn every_shared_model_gets_connectors_that_keep_every_promise() {
    for path in all_shared_stls() {
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let mesh = model(&path);
        let genome: &[[f64; 5]] = if name.contains("_10pct") {
            &TWO_CUTS
        } else {
            &ONE_CUT
        };
        let synthetic = path.parent().is_some_and(|p| p.ends_with("synthetic"));
        let (joints, connectors) = check(&name, &mesh, genome, !synthetic);
        eprintln!("{name}: {joints} joints, {connectors} connectors");
    }
}
