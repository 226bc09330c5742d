//! Owns what a job hands the user: the piece STLs and `assembly.json`, written so the
//! result folder appears whole or not at all.
//!
//! Knows nothing of the search's internals: it reads a finished [`Decomposition`].

mod pictures;
mod project;
mod record;
mod render;
mod sheet;
mod steps;

use std::path::{Path, PathBuf};

pub use pictures::{
    PICTURE_SIZE, PictureOptions, Pictures, colour_hex, piece_colour, render_pictures,
};
pub use project::{project_file, write_project};
pub use record::{
    ConnectorRecord, CutRecord, FORMAT, Join, JointRecord, LabelRecord, OriginalRecord,
    ParetoPoint, PicturesRecord, PieceGcodeRecord, PieceRecord, PinRecord, PlateGcodeRecord,
    RECORD_FILE, Record, RecordError, RestsOn, SettingsRecord, SlicedRecord, Slicing,
    SourceOverhang, SourceRecord, StepPins, StepRecord, SupportRecord, VERSION,
};
pub use sheet::{assembly_html, duration_text};
pub use steps::{Step, assembly_steps};

use crate::decompose::{DecomposeConfig, Decomposition};
use crate::mesh::write_stl;
use crate::slicer::{Sliced, SlicingError};

/// Why a result could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The result folder exists and replacing it was not asked for.
    #[error("{} already exists (pass --force to replace it)", .0.display())]
    Exists(PathBuf),
    /// The record could not be read or written.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// A picture could not be drawn.
    #[error("cannot draw the assembly pictures: {0}")]
    Picture(String),
    /// A file or folder could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Io {
        /// What was being written.
        path: PathBuf,
        /// Why it failed.
        source: std::io::Error,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> ReportError + '_ {
    move |source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The picture of the whole model, relative to the result folder.
const MODEL_PICTURE: &str = "pictures/model.png";
/// The exploded view, relative to the result folder.
const EXPLODED_PICTURE: &str = "pictures/exploded.png";

/// The relative path of piece `i`'s picture (0-based) inside a result folder.
pub fn piece_picture(i: usize) -> String {
    format!("pictures/piece-{:02}.png", i + 1)
}

/// The relative path of piece `i` (0-based) inside a result folder.
pub fn piece_file(model: &str, i: usize) -> String {
    format!("pieces/{model}-{:02}.stl", i + 1)
}

/// The relative path of a pin size's STL inside a result folder.
pub fn pin_file(pin: &crate::connectors::PinSize) -> String {
    format!("{PINS_DIR}/{}", pin.file_name())
}

/// The folder of a result the pins go into.
pub const PINS_DIR: &str = "pins";

/// Writes `out/<model>/` with `pieces/<model>-NN.stl` and `assembly.json`.
///
/// Everything goes into a hidden sibling folder first, which is renamed into place
/// only when complete, so a crash or a full disk never leaves a half result. An
/// existing result is replaced only with `force` (and then only after the new one is
/// complete).
pub fn write_result(
    out: &Path,
    model: &str,
    source_file: &Path,
    d: &Decomposition,
    config: &DecomposeConfig,
    force: bool,
) -> Result<PathBuf, ReportError> {
    let target = out.join(model);
    if target.exists() && !force {
        return Err(ReportError::Exists(target));
    }
    std::fs::create_dir_all(out).map_err(io(out))?;
    crate::atomic::remove_stale(&target, "partial");
    let tmp = crate::atomic::temporary_beside(&target, "partial");
    let result = write_files(&tmp, model, source_file, d, config)
        .and_then(|()| crate::atomic::replace_dir(&tmp, &target).map_err(io(&target)));
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    result.map(|()| target)
}

/// Writes a result's files (pieces, pictures, record, sheet) into the empty folder
/// `dir`, which the caller renames into place once complete.
pub fn write_files(
    dir: &Path,
    model: &str,
    source_file: &Path,
    d: &Decomposition,
    config: &DecomposeConfig,
) -> Result<(), ReportError> {
    // The pictures take longest and use every core only while there are pieces left
    // to draw: the files are written meanwhile.
    let (written, pictures) = rayon::join(
        || write_pieces(dir, model, d, config),
        || {
            render_pictures(
                d,
                &PictureOptions {
                    size: PICTURE_SIZE,
                    overhang: config.objective.pose.overhang,
                    bed: config.objective.pose.build_volume,
                },
            )
        },
    );
    written?;
    let pictures = pictures.map_err(ReportError::Picture)?;
    let folder = dir.join("pictures");
    std::fs::create_dir_all(&folder).map_err(io(&folder))?;
    let named = [
        (MODEL_PICTURE.to_owned(), &pictures.model),
        (EXPLODED_PICTURE.to_owned(), &pictures.exploded),
    ];
    let pieces = pictures
        .pieces
        .iter()
        .enumerate()
        .map(|(i, png)| (piece_picture(i), png));
    for (name, png) in named.into_iter().chain(pieces) {
        let path = dir.join(name);
        std::fs::write(&path, png).map_err(io(&path))?;
    }
    // The sheet is drawn from the record alone, so the two can never disagree.
    let record = Record::new(d, model, source_file, config);
    record.write(dir)?;
    let path = dir.join("assembly.html");
    std::fs::write(&path, assembly_html(&record)).map_err(io(&path))?;
    Ok(())
}

/// Writes the piece and pin STLs and the 3MF project of `d` into `dir`.
fn write_pieces(
    dir: &Path,
    model: &str,
    d: &Decomposition,
    config: &DecomposeConfig,
) -> Result<(), ReportError> {
    let pieces = dir.join("pieces");
    std::fs::create_dir_all(&pieces).map_err(io(&pieces))?;
    for (i, p) in d.pieces.iter().enumerate() {
        let path = dir.join(piece_file(model, i));
        write_stl(&path, &p.placed).map_err(io(&path))?;
    }
    if !d.connectors.pins.is_empty() {
        let folder = dir.join(PINS_DIR);
        std::fs::create_dir_all(&folder).map_err(io(&folder))?;
        for pin in &d.connectors.pins {
            let path = dir.join(pin_file(pin));
            write_stl(&path, &pin.mesh()).map_err(io(&path))?;
        }
    }
    let path = dir.join(project_file(model));
    // Without a printer's volume, the bed of a common printer lays the plates out.
    let bed = config
        .objective
        .pose
        .build_volume
        .map_or([250.0, 210.0], |v| [v.x, v.y]);
    write_project(&path, model, d, bed, crate::slicer::DEFAULT_PLATE_GAP_MM).map_err(io(&path))
}

/// Records in the result in `dir` how slicing it went, and draws the sheet again from
/// the new record; each file is replaced whole (the record first).
///
/// A failure where an earlier slicing succeeded and its `gcode/` is still there leaves
/// that record as it is, since it still describes the G-code: returns `false` then.
pub fn record_slicing(
    dir: &Path,
    outcome: Result<&Sliced, &SlicingError>,
) -> Result<bool, ReportError> {
    let mut record = Record::read(dir)?;
    let slicing = match outcome {
        Ok(sliced) => Slicing::from(sliced),
        Err(_)
            if matches!(record.slicing, Some(Slicing::Ok(_)))
                && dir.join(crate::slicer::GCODE_DIR).is_dir() =>
        {
            return Ok(false);
        }
        Err(e) => Slicing::failed(&e.to_string()),
    };
    record.slicing = Some(slicing);
    record.write(dir)?;
    replace_file(
        &dir.join("assembly.html"),
        assembly_html(&record).as_bytes(),
    )?;
    Ok(true)
}

fn replace_file(path: &Path, bytes: &[u8]) -> Result<(), ReportError> {
    crate::atomic::write_file(path, bytes).map_err(io(path))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::{PlateGcodeRecord, Record, Slicing};

    /// The bundled sample's record as `cleave verify` wrote it before records had a
    /// version.
    pub(crate) const SLICED_V0: &str = include_str!("../../tests/fixtures/assembly-v0-sliced.json");

    /// A real sliced record whose prints are plates with the given G-code files.
    pub(crate) fn sliced_record(plates: &[&str]) -> Record {
        let mut record = Record::parse(SLICED_V0, "fixture".as_ref()).unwrap();
        let Some(Slicing::Ok(s)) = &mut record.slicing else {
            panic!("the fixture was sliced");
        };
        s.plates = plates
            .iter()
            .enumerate()
            .map(|(k, gcode)| PlateGcodeRecord {
                plate: k + 1,
                gcode: (*gcode).to_owned(),
                pieces: vec![k + 1],
                pins: 0,
                filament_mm: 1000.0,
                filament_cm3: 2.4,
                time_s: Some(60.0),
            })
            .collect();
        record
    }
}
