//! The result as a 3MF project: every piece and pin in its print pose, laid out on
//! plates as cleave's plate layout does, for a user to slice with their own profile.

use std::io::{BufWriter, Write};
use std::path::Path;

use glam::{DMat3, DVec3};

use crate::decompose::Decomposition;
use crate::mesh::Mesh;
use crate::mesh::threemf::{Placed, write_3mf};
use crate::slicer::arrange;

/// The project's name inside a result folder.
pub fn project_file(model: &str) -> String {
    format!("{model}.3mf")
}

/// How far apart (mm) plates after the first lie, beyond the bed's width: slicers with
/// one bed show the first plate on it and the others in a row to its right.
const PLATE_SPACING_MM: f64 = 20.0;

/// Writes the project of `d` to `path`: objects named like the piece files
/// (`<model>-01`) and the pins (`pin-5.0x15.0mm-1`), on plates of `bed` (x/y, mm)
/// with `gap` between pieces.
pub fn write_project(
    path: &Path,
    model: &str,
    d: &Decomposition,
    bed: [f64; 2],
    gap: f64,
) -> std::io::Result<()> {
    let pins: Vec<(String, Mesh)> = d
        .connectors
        .pins
        .iter()
        .flat_map(|pin| {
            let mesh = pin.mesh();
            (1..=pin.count).map(move |k| {
                let name = format!("pin-{:.1}x{:.1}mm-{k}", pin.diameter_mm, pin.length_mm);
                (name, mesh.clone())
            })
        })
        .collect();
    let mut meshes: Vec<&Mesh> = d.pieces.iter().map(|p| &p.placed).collect();
    let mut names: Vec<String> = (0..d.pieces.len())
        .map(|i| format!("{model}-{:02}", i + 1))
        .collect();
    for (name, mesh) in &pins {
        meshes.push(mesh);
        names.push(name.clone());
    }
    let plates = arrange(&meshes, bed, gap);
    let quarter = DMat3::from_cols(DVec3::Y, -DVec3::X, DVec3::Z);
    // In the pieces' order, so that a slicer lists them as the sheet numbers them.
    let mut placed: Vec<Option<Placed<'_>>> = vec![None; meshes.len()];
    for (k, plate) in plates.iter().enumerate() {
        let shift = DVec3::X * (k as f64 * (bed[0] + PLATE_SPACING_MM));
        for p in &plate.placements {
            placed[p.piece] = Some(Placed {
                name: &names[p.piece],
                mesh: meshes[p.piece],
                rotation: if p.quarter_turns % 2 == 1 {
                    quarter
                } else {
                    DMat3::IDENTITY
                },
                translation: p.offset + shift,
            });
        }
    }
    let objects: Vec<Placed<'_>> = placed.into_iter().flatten().collect();
    let mut file = BufWriter::new(std::fs::File::create(path)?);
    write_3mf(&mut file, &objects)?;
    file.flush()?;
    file.into_inner().map_err(|e| e.into_error())?.sync_all()
}
