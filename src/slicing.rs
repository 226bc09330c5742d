//! Slicing a finished result: G-code for every piece and for plates of pieces printed
//! together, and the support material the decomposition saves, measured by the slicer
//! itself (the uncut model in its best stable pose with support against the pieces).
//!
//! The G-code goes into the result's `gcode/` folder, which appears whole or not at
//! all: a slicer that fails half-way leaves the result as it was.

use std::path::{Path, PathBuf};
use std::time::Instant;

use glam::{DMat3, DVec3};
use serde::Serialize;

use crate::mesh::{Mesh, read_stl, write_stl};
use crate::printability::{PoseOptions, best_pose};
use crate::slicer::{GcodeStats, SliceError, SliceJob, Slicer, arrange, plate_mesh};

/// The folder of a result the G-code goes into.
pub const GCODE_DIR: &str = "gcode";

/// What to slice besides each piece without support.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SlicingOptions {
    /// Arrange the pieces on as few beds as they fit and slice each bed (a plate).
    pub plates: bool,
    /// Measure the saving: the original with support, and each piece with support too.
    pub verify: bool,
    /// Clearance between pieces on a plate, and from the bed's edge (mm).
    pub plate_gap_mm: f64,
}

impl Default for SlicingOptions {
    fn default() -> Self {
        SlicingOptions {
            plates: true,
            verify: true,
            plate_gap_mm: 6.0,
        }
    }
}

/// The uncut model, to be sliced in its best stable pose with support.
#[derive(Clone, Copy, Debug)]
pub struct Original<'a> {
    /// The model as given.
    pub mesh: &'a Mesh,
    /// The rule its best pose is chosen by (the decomposition's).
    pub pose: &'a PoseOptions,
}

/// One piece's G-code.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PieceGcode {
    /// The G-code file, relative to the result folder.
    pub file: String,
    /// What it prints (without support).
    pub stats: GcodeStats,
    /// The same piece sliced with support, when verifying: how much it would get.
    pub with_support: Option<GcodeStats>,
}

/// One plate's G-code.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PlateGcode {
    /// The G-code file, relative to the result folder.
    pub file: String,
    /// The pieces on it (indices from 0).
    pub pieces: Vec<usize>,
    /// What it prints.
    pub stats: GcodeStats,
}

/// Everything slicing a result produced.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Sliced {
    /// The slicer's name and version.
    pub slicer: String,
    /// The profile used; `None` for the one cleave writes for the build volume.
    pub profile: Option<PathBuf>,
    /// Per piece, in order.
    pub pieces: Vec<PieceGcode>,
    /// The plates, when asked for.
    pub plates: Vec<PlateGcode>,
    /// The uncut model in its best stable pose sliced with support, when verifying.
    pub original: Option<GcodeStats>,
    /// The uncut model as given (+Z up, as designed) sliced with support, when verifying.
    pub original_as_given: Option<GcodeStats>,
    /// Wall-clock time of all the slicing (s).
    pub wall_s: f64,
}

/// The support material a decomposition saves, as the slicer counts it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SupportSaving {
    /// Support of the original in its best stable pose (cm³).
    pub support_before_cm3: f64,
    /// Support of the original as given, +Z up, as it was designed (cm³).
    pub support_as_given_cm3: Option<f64>,
    /// Support of the pieces, each sliced with support in its pose (cm³).
    pub support_after_cm3: f64,
    /// `before − after` (cm³).
    pub saving_cm3: f64,
    /// The saving as a share of the original's support (%; 0 when it needs none).
    pub saving_pct: f64,
    /// Filament of the original printed with support (cm³).
    pub filament_before_cm3: f64,
    /// Filament of the pieces printed without support (cm³).
    pub filament_after_cm3: f64,
    /// The slicer's estimate for the original with support (s).
    pub time_before_s: f64,
    /// The sum of its estimates for the pieces without support (s).
    pub time_after_s: f64,
}

impl Sliced {
    /// The saving, when the original and the pieces with support were sliced.
    pub fn saving(&self) -> Option<SupportSaving> {
        let original = self.original.as_ref()?;
        let with: Option<Vec<&GcodeStats>> = self
            .pieces
            .iter()
            .map(|p| p.with_support.as_ref())
            .collect();
        let with = with?;
        let before = original.support_cm3();
        let after: f64 = with.iter().map(|s| s.support_cm3()).sum();
        // Nothing to save is no saving, and support the pieces need beyond none is
        // not a share of anything.
        let saving_pct = if before > 0.0 {
            100.0 * (before - after) / before
        } else {
            0.0
        };
        Some(SupportSaving {
            support_before_cm3: before,
            support_as_given_cm3: self.original_as_given.as_ref().map(GcodeStats::support_cm3),
            support_after_cm3: after,
            saving_cm3: before - after,
            saving_pct,
            filament_before_cm3: original.filament_cm3(),
            filament_after_cm3: self.pieces.iter().map(|p| p.stats.filament_cm3()).sum(),
            time_before_s: original.time_s.unwrap_or(0.0),
            time_after_s: self
                .pieces
                .iter()
                .map(|p| p.stats.time_s.unwrap_or(0.0))
                .sum(),
        })
    }
}

/// Why a result could not be sliced; each names what was being sliced.
#[derive(Debug, thiserror::Error)]
pub enum SlicingError {
    /// A piece.
    #[error("piece {piece} ({file}): {source}")]
    Piece {
        /// Its number (from 1).
        piece: usize,
        /// Its STL, relative to the result folder.
        file: String,
        /// Why.
        source: SliceError,
    },
    /// A plate.
    #[error("plate {plate} (pieces {pieces}): {source}")]
    Plate {
        /// Its number (from 1).
        plate: usize,
        /// Its pieces, numbered from 1.
        pieces: String,
        /// Why.
        source: SliceError,
    },
    /// The uncut original.
    #[error("the original model: {0}")]
    Original(SliceError),
    /// The slicer cannot even say what it is.
    #[error("{0}")]
    Slicer(SliceError),
    /// A piece's STL cannot be read back.
    #[error("{0}")]
    Stl(#[from] crate::mesh::StlError),
    /// The original has no pose.
    #[error("the original model cannot be posed: {0}")]
    Pose(#[from] crate::printability::PoseError),
    /// A file or folder of the result cannot be written.
    #[error("cannot write {}: {source}", path.display())]
    Io {
        /// What.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SlicingError + '_ {
    move |source| SlicingError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Slices the pieces of the result in `dir` (`pieces`: their STL files relative to it,
/// in order) into `dir/gcode/`, with plates and the original as `options` ask.
pub fn slice_result(
    dir: &Path,
    model: &str,
    pieces: &[String],
    original: Option<Original<'_>>,
    slicer: &Slicer,
    options: &SlicingOptions,
) -> Result<Sliced, SlicingError> {
    let start = Instant::now();
    let version = slicer.version().map_err(SlicingError::Slicer)?;
    let stamp = format!("{}-{}", std::process::id(), unique());
    let tmp = dir.join(format!(".{GCODE_DIR}.partial-{stamp}"));
    let scratch = tmp.join(".scratch");
    std::fs::create_dir_all(&scratch).map_err(io(&scratch))?;
    let outcome = (|| {
        let mut sliced = Sliced {
            slicer: version,
            profile: slicer.profile.clone(),
            pieces: Vec::with_capacity(pieces.len()),
            plates: Vec::new(),
            original: None,
            original_as_given: None,
            wall_s: 0.0,
        };
        for (i, file) in pieces.iter().enumerate() {
            let input = dir.join(file);
            let name = gcode_name(file);
            let piece_error = |source| SlicingError::Piece {
                piece: i + 1,
                file: file.clone(),
                source,
            };
            let stats = slicer
                .slice(&job(&input, &tmp.join(&name), false))
                .map_err(piece_error)?;
            let with_support = if options.verify {
                let out = scratch.join(format!("support-{name}"));
                let with = slicer
                    .slice(&job(&input, &out, true))
                    .map_err(piece_error)?;
                let _ = std::fs::remove_file(&out);
                Some(with)
            } else {
                None
            };
            sliced.pieces.push(PieceGcode {
                file: format!("{GCODE_DIR}/{name}"),
                stats,
                with_support,
            });
        }
        if options.plates && !pieces.is_empty() {
            sliced.plates =
                slice_plates(dir, &tmp, model, pieces, &sliced.pieces, slicer, options)?;
        }
        if let (true, Some(original)) = (options.verify, original) {
            let pose = best_pose(original.mesh, original.pose)?;
            let posed = slice_original(&scratch, model, original.mesh, pose.rotation, slicer)?;
            let given = slice_original(&scratch, model, original.mesh, DMat3::IDENTITY, slicer)?;
            sliced.original = Some(posed);
            sliced.original_as_given = Some(given);
        }
        Ok(sliced)
    })();
    let _ = std::fs::remove_dir_all(&scratch);
    let outcome = outcome.and_then(|mut sliced| {
        replace_dir(&tmp, &dir.join(GCODE_DIR))?;
        sliced.wall_s = start.elapsed().as_secs_f64();
        Ok(sliced)
    });
    if outcome.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    outcome
}

fn job<'a>(input: &'a Path, output: &'a Path, support: bool) -> SliceJob<'a> {
    SliceJob {
        input,
        output,
        support,
        oversize_bed: None,
    }
}

/// `pieces/bunny-01.stl` → `bunny-01.gcode`.
fn gcode_name(piece_file: &str) -> String {
    let stem = Path::new(piece_file)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| piece_file.to_owned());
    format!("{stem}.gcode")
}

/// Arranges the pieces on beds and slices each bed; a bed with one piece reuses that
/// piece's G-code.
fn slice_plates(
    dir: &Path,
    tmp: &Path,
    model: &str,
    files: &[String],
    pieces: &[PieceGcode],
    slicer: &Slicer,
    options: &SlicingOptions,
) -> Result<Vec<PlateGcode>, SlicingError> {
    let meshes = files
        .iter()
        .map(|f| read_stl(&dir.join(f)).map(|s| s.mesh))
        .collect::<Result<Vec<Mesh>, _>>()?;
    let refs: Vec<&Mesh> = meshes.iter().collect();
    let bed = [slicer.build_volume.x, slicer.build_volume.y];
    let mut out = Vec::new();
    for (k, plate) in arrange(&refs, bed, options.plate_gap_mm).iter().enumerate() {
        let name = format!("{model}-plate-{}.gcode", k + 1);
        let target = tmp.join(&name);
        let on_it: Vec<usize> = plate.placements.iter().map(|p| p.piece).collect();
        let stats = if let [only] = on_it[..] {
            let from = tmp.join(gcode_name(&files[only]));
            std::fs::copy(&from, &target).map_err(io(&target))?;
            pieces[only].stats.clone()
        } else {
            let stl = tmp
                .join(".scratch")
                .join(format!("{model}-plate-{}.stl", k + 1));
            write_stl(&stl, &plate_mesh(&refs, plate)).map_err(io(&stl))?;
            let stats =
                slicer
                    .slice(&job(&stl, &target, false))
                    .map_err(|source| SlicingError::Plate {
                        plate: k + 1,
                        pieces: on_it
                            .iter()
                            .map(|i| (i + 1).to_string())
                            .collect::<Vec<_>>()
                            .join(", "),
                        source,
                    })?;
            let _ = std::fs::remove_file(&stl);
            stats
        };
        out.push(PlateGcode {
            file: format!("{GCODE_DIR}/{name}"),
            pieces: on_it,
            stats,
        });
    }
    Ok(out)
}

/// Slices the uncut model turned by `rotation` with support: what printing it without
/// cleave would take.
fn slice_original(
    scratch: &Path,
    model: &str,
    mesh: &Mesh,
    rotation: DMat3,
    slicer: &Slicer,
) -> Result<GcodeStats, SlicingError> {
    let mut posed = mesh.clone();
    posed.transform(rotation, DVec3::ZERO);
    let Some(bounds) = posed.aabb() else {
        return Err(SlicingError::Pose(crate::printability::PoseError::Empty));
    };
    posed.translate(DVec3::new(
        -bounds.center().x,
        -bounds.center().y,
        -bounds.min.z,
    ));
    let stl = scratch.join(format!("{model}-original.stl"));
    write_stl(&stl, &posed).map_err(io(&stl))?;
    // Too big for the printer (often why it is being cut): measure it on a bed that
    // holds it, since only its support is wanted. Turned to fit, it may fit
    // diagonally, but a bed that holds it square is simpler and changes no support.
    let size = bounds.size();
    let fits = size.cmple(slicer.build_volume).all();
    let oversize_bed = (!fits).then(|| size + DVec3::splat(20.0));
    let out = scratch.join(format!("{model}-original.gcode"));
    let stats = slicer
        .slice(&SliceJob {
            input: &stl,
            output: &out,
            support: true,
            oversize_bed,
        })
        .map_err(SlicingError::Original)?;
    let _ = std::fs::remove_file(&out);
    let _ = std::fs::remove_file(&stl);
    Ok(stats)
}

/// Puts the complete folder `from` at `to`, replacing what was there only once `from`
/// is complete.
fn replace_dir(from: &Path, to: &Path) -> Result<(), SlicingError> {
    if to.exists() {
        let old = to.with_file_name(format!(
            ".{GCODE_DIR}.old-{}-{}",
            std::process::id(),
            unique()
        ));
        std::fs::rename(to, &old).map_err(io(to))?;
        std::fs::rename(from, to).map_err(io(to))?;
        let _ = std::fs::remove_dir_all(&old);
    } else {
        std::fs::rename(from, to).map_err(io(to))?;
    }
    Ok(())
}

/// A number no other call in this process has used (for temporary names).
fn unique() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static NEXT: AtomicU64 = AtomicU64::new(0);
    NEXT.fetch_add(1, Ordering::Relaxed)
}
