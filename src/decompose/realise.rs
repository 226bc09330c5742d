//! A genome applied to the full mesh: pieces cut, posed, drilled for their connectors,
//! placed on the bed and numbered, and which pieces mate across which cut.

use glam::{DMat3, DMat4, DVec3};
use rayon::prelude::*;

use super::{DecomposeConfig, DecomposeError, Piece};
use crate::connectors::{Connectors, add_connectors};
use crate::label::engrave_label;
use crate::mesh::{FaceOrigin, Mesh, Plane};
use crate::printability::{Pose, best_pose, place_on_bed};
use crate::search::{CutGenome, Objective, cut_plane};
/// A genome applied to the full mesh: its effective cuts and its pieces, posed and
/// placed.
pub(super) struct Cut {
    pub(super) cuts: Vec<Plane>,
    pub(super) pieces: Vec<Piece>,
    pub(super) connectors: Connectors,
    pub(super) feasible: bool,
}

/// Cuts the full mesh (`full`'s) by `genome` and poses and places every piece.
pub(super) fn realise(
    full: &Objective,
    genome: &CutGenome,
    config: &DecomposeConfig,
) -> Result<Cut, DecomposeError> {
    let frame = *full.frame();
    let objective = full.config();
    let scored = full.score(genome)?;
    // Cap ids are genome positions; number the effective cuts 0, 1, … for people.
    let mut cut_number = vec![usize::MAX; genome.len()];
    let mut cuts = Vec::new();
    for (i, (gene, &effective)) in genome.iter().zip(&scored.effective).enumerate() {
        if effective {
            cut_number[i] = cuts.len();
            cuts.push(cut_plane(gene, &frame));
        }
    }
    let mates = mates(
        &scored.pieces.iter().map(|p| &p.mesh).collect::<Vec<_>>(),
        &cut_number,
    );
    let mut meshes = Vec::with_capacity(scored.pieces.len());
    let mut poses = Vec::with_capacity(scored.pieces.len());
    let mut volumes = Vec::with_capacity(scored.pieces.len());
    for (i, mut p) in scored.pieces.into_iter().enumerate() {
        // From here on a cap's id is its cut's index in `cuts`.
        p.mesh.map_origins(|o| match o {
            FaceOrigin::Cap(g) => {
                FaceOrigin::Cap(cut_number.get(g as usize).map_or(u32::MAX, |&c| c as u32))
            }
            other => other,
        });
        let pose: Pose = match p.pose {
            Some(pose) => pose,
            None => best_pose(&p.mesh, &objective.pose)
                .map_err(|source| DecomposeError::PiecePose { piece: i, source })?,
        };
        meshes.push(p.mesh);
        poses.push(pose);
        volumes.push(p.volume_mm3);
    }
    // The holes are shaped for the poses; they leave the hull (hence the pose) as it
    // was, but change the volume and may add a little overhang, so both are recounted.
    let ups: Vec<DVec3> = poses.iter().map(|p| p.up).collect();
    let overhang = objective.pose.overhang;
    let connectors = add_connectors(
        &mut meshes,
        &ups,
        &cuts,
        &config.connectors,
        overhang.critical_angle_deg,
    )?;
    // Each piece recounted and placed on its own thread.
    let pieces = meshes
        .into_par_iter()
        .zip(poses)
        .zip(volumes)
        .enumerate()
        .map(|(i, ((mesh, pose), volume))| {
            let drilled = connectors.connectors.iter().any(|c| c.pieces.contains(&i));
            let (volume_mm3, overhang_mm2) = if drilled {
                (
                    mesh.signed_volume(),
                    crate::printability::overhang_area(&mesh, pose.up, &overhang),
                )
            } else {
                (volume, pose.overhang_mm2)
            };
            let (rotation, translation) = place_on_bed(&mesh, &pose);
            let mut placed = mesh;
            placed.transform(rotation, translation);
            Piece {
                rests_on: resting_cut(&placed, overhang.bed_tolerance_mm),
                placed,
                to_model: inverse_rigid(rotation, translation),
                volume_mm3,
                overhang_mm2,
                up: pose.up,
                mates: mates[i].clone(),
                label: None,
                label_note: None,
            }
        })
        .collect();
    Ok(Cut {
        cuts,
        pieces,
        connectors,
        feasible: scored.fitness.is_feasible(),
    })
}

/// The cut whose face carries most of a placed piece's bed contact, if a cut face does.
fn resting_cut(placed: &Mesh, bed_tolerance_mm: f64) -> Option<usize> {
    let low = placed.aabb()?.min.z;
    let mut area: Vec<(FaceOrigin, f64)> = Vec::new();
    for f in 0..placed.face_count() {
        let c = placed.face_cross(f);
        let flat_down = c.z < 0.0 && c.z * c.z >= 0.999 * c.length_squared();
        if flat_down
            && placed
                .triangle(f)
                .iter()
                .all(|p| p.z - low <= bed_tolerance_mm)
        {
            let origin = placed.origins()[f];
            match area.iter_mut().find(|(o, _)| *o == origin) {
                Some(entry) => entry.1 += c.length(),
                None => area.push((origin, c.length())),
            }
        }
    }
    let (origin, _) = area.into_iter().max_by(|a, b| a.1.total_cmp(&b.1))?;
    match origin {
        FaceOrigin::Cap(c) => Some(c as usize),
        FaceOrigin::Surface | FaceOrigin::Hole(_) => None,
    }
}

/// Engraves every piece's number into one of its cut faces and recounts what the
/// recesses change: volume, and overhang (a recess roof or a bridged bed recess).
pub(super) fn number_pieces(pieces: &mut [Piece], config: &DecomposeConfig) {
    let overhang = config.objective.pose.overhang;
    pieces.par_iter_mut().enumerate().for_each(|(i, piece)| {
        match engrave_label(
            &piece.placed,
            &(i + 1).to_string(),
            overhang.bed_tolerance_mm,
            &config.label,
        ) {
            Ok((mesh, label)) => {
                piece.volume_mm3 = mesh.signed_volume();
                piece.overhang_mm2 = crate::printability::overhang_area(&mesh, DVec3::Z, &overhang);
                piece.placed = mesh;
                piece.label = Some(label);
            }
            Err(why) => piece.label_note = Some(why.to_string()),
        }
    });
}

/// `p ↦ Rᵀ (p − t)`, the inverse of `p ↦ R p + t`, as a 4×4 matrix.
fn inverse_rigid(rotation: DMat3, translation: DVec3) -> DMat4 {
    let rt = rotation.transpose();
    DMat4::from_cols(
        rt.x_axis.extend(0.0),
        rt.y_axis.extend(0.0),
        rt.z_axis.extend(0.0),
        (-(rt * translation)).extend(1.0),
    )
}

/// For each piece, the pieces it shares a cut face with and the cut's number.
///
/// Both sides of a cut get the same section vertices, bit for bit, so two pieces mate
/// across cut `c` when their `Cap(c)` faces share a vertex position.
fn mates(pieces: &[&Mesh], cut_number: &[usize]) -> Vec<Vec<(usize, usize)>> {
    use std::collections::HashMap;
    let mut owners: HashMap<(u32, [u64; 3]), Vec<usize>> = HashMap::new();
    for (i, m) in pieces.iter().enumerate() {
        for (f, origin) in m.faces().iter().zip(m.origins()) {
            let FaceOrigin::Cap(c) = *origin else {
                continue;
            };
            for &v in f {
                let p = m.vertices()[v as usize].to_array().map(f64::to_bits);
                let list = owners.entry((c, p)).or_default();
                if list.last() != Some(&i) {
                    list.push(i);
                }
            }
        }
    }
    let mut out: Vec<Vec<(usize, usize)>> = vec![Vec::new(); pieces.len()];
    for ((c, _), list) in owners {
        let Some(&cut) = cut_number.get(c as usize) else {
            continue;
        };
        for &a in &list {
            for &b in &list {
                if a != b && !out[a].contains(&(b, cut)) {
                    out[a].push((b, cut));
                }
            }
        }
    }
    for m in &mut out {
        m.sort_unstable();
    }
    out
}
