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

use super::{GcodeStats, SliceError, SliceJob, Slicer, arrange, plate_mesh};
use crate::mesh::{Mesh, read_stl, write_stl};
use crate::printability::{PoseOptions, best_pose};

/// Clearance between pieces on a plate, and from the bed's edge, unless set (mm).
pub const DEFAULT_PLATE_GAP_MM: f64 = 6.0;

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
            plate_gap_mm: DEFAULT_PLATE_GAP_MM,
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
    /// Connector pins printed on it besides the pieces.
    pub pins: usize,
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
    /// The G-code to print the result, relative to it, in order: its plates, or each
    /// piece when there are no plates.
    pub fn prints(&self) -> Vec<String> {
        if self.plates.is_empty() {
            self.pieces.iter().map(|p| p.file.clone()).collect()
        } else {
            self.plates.iter().map(|p| p.file.clone()).collect()
        }
    }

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

impl SlicingError {
    /// Whether it failed because the disk (or quota) is full.
    pub fn is_out_of_space(&self) -> bool {
        matches!(self, SlicingError::Io { source, .. } if crate::atomic::is_out_of_space(source))
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SlicingError + '_ {
    move |source| SlicingError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Slices the pieces of the result in `dir` (`pieces`: their STL files relative to it,
/// in order) into `dir/gcode/`, with plates and the original as `options` ask; the
/// connector pins (`pins`: STL file of one pin, and how many) go onto the plates.
///
/// The slices run side by side, one per core: PrusaSlicer keeps about one core busy.
pub fn slice_result(
    dir: &Path,
    model: &str,
    pieces: &[String],
    pins: &[(String, usize)],
    original: Option<Original<'_>>,
    slicer: &Slicer,
    options: &SlicingOptions,
) -> Result<Sliced, SlicingError> {
    let start = Instant::now();
    let version = slicer.version().map_err(SlicingError::Slicer)?;
    let target = dir.join(GCODE_DIR);
    crate::atomic::remove_stale(&target, "partial");
    let tmp = crate::atomic::temporary_beside(&target, "partial");
    let scratch = tmp.join(".scratch");
    std::fs::create_dir_all(&scratch).map_err(io(&scratch))?;
    let outcome =
        plan(dir, &tmp, model, (pieces, pins), original, slicer, options).and_then(|plan| {
            let stats = run_tasks(&plan.tasks, slicer)?;
            assemble(plan, stats, version, slicer, &tmp, start)
        });
    let _ = std::fs::remove_dir_all(&scratch);
    let outcome = outcome.and_then(|sliced| {
        crate::atomic::replace_dir(&tmp, &target).map_err(io(&target))?;
        Ok(sliced)
    });
    if outcome.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    outcome
}

/// What one slice is for.
#[derive(Clone, Debug, PartialEq)]
enum What {
    /// Piece `i` (from 0), with or without support.
    Piece(usize, bool),
    /// Plate `k` (from 0) with these pieces.
    Plate(usize, Vec<usize>, usize),
    /// The uncut model in its best pose, or as given.
    Original { as_given: bool },
}

/// One slice to run.
struct Task {
    what: What,
    input: PathBuf,
    output: PathBuf,
    support: bool,
    oversize_bed: Option<DVec3>,
    /// Its own error's subject, for the message.
    file: String,
}

/// Every slice a result needs, and what to make of them.
struct Plan {
    pieces: Vec<String>,
    tasks: Vec<Task>,
    /// Plates of one piece: the piece's own G-code is copied (plate, piece).
    single_plates: Vec<(usize, usize)>,
    plate_count: usize,
    model: String,
}

/// Writes the STLs the slices need (plates, the posed original) and lists the slices.
fn plan(
    dir: &Path,
    tmp: &Path,
    model: &str,
    (pieces, pins): (&[String], &[(String, usize)]),
    original: Option<Original<'_>>,
    slicer: &Slicer,
    options: &SlicingOptions,
) -> Result<Plan, SlicingError> {
    let scratch = tmp.join(".scratch");
    let mut tasks = Vec::new();
    for (i, file) in pieces.iter().enumerate() {
        let name = gcode_name(file);
        for support in [false, true] {
            if support && !options.verify {
                continue;
            }
            tasks.push(Task {
                what: What::Piece(i, support),
                input: dir.join(file),
                output: if support {
                    scratch.join(format!("support-{name}"))
                } else {
                    tmp.join(&name)
                },
                support,
                oversize_bed: None,
                file: file.clone(),
            });
        }
    }
    let mut single_plates = Vec::new();
    let mut plate_count = 0;
    if options.plates && !pieces.is_empty() {
        let mut meshes = pieces
            .iter()
            .map(|f| read_stl(&dir.join(f)).map(|s| s.mesh))
            .collect::<Result<Vec<Mesh>, _>>()?;
        for (file, count) in pins {
            let pin = read_stl(&dir.join(file))?.mesh;
            meshes.extend(std::iter::repeat_n(pin, *count));
        }
        let refs: Vec<&Mesh> = meshes.iter().collect();
        let plates = arrange(&refs, slicer.bed(), options.plate_gap_mm);
        plate_count = plates.len();
        for (k, plate) in plates.iter().enumerate() {
            let (on, pins_on): (Vec<usize>, Vec<usize>) = plate
                .placements
                .iter()
                .map(|p| p.piece)
                .partition(|&i| i < pieces.len());
            if let ([only], []) = (&on[..], &pins_on[..]) {
                single_plates.push((k, *only));
                continue;
            }
            let stl = scratch.join(format!("{model}-plate-{}.stl", k + 1));
            let merged = plate_mesh(&refs, plate).ok_or_else(|| SlicingError::Io {
                path: stl.clone(),
                source: std::io::Error::other("the plate's pieces do not merge into one mesh"),
            })?;
            write_stl(&stl, &merged).map_err(io(&stl))?;
            tasks.push(Task {
                what: What::Plate(k, on, pins_on.len()),
                input: stl,
                output: tmp.join(plate_name(model, k)),
                support: false,
                oversize_bed: None,
                file: String::new(),
            });
        }
    }
    if let (true, Some(original)) = (options.verify, original) {
        let pose = best_pose(original.mesh, original.pose)?;
        for (as_given, rotation) in [(false, pose.rotation), (true, DMat3::IDENTITY)] {
            let tag = if as_given { "as-given" } else { "posed" };
            let stl = scratch.join(format!("{model}-original-{tag}.stl"));
            let oversize_bed = write_original(&stl, original.mesh, rotation, slicer)?;
            tasks.push(Task {
                what: What::Original { as_given },
                output: stl.with_extension("gcode"),
                input: stl,
                support: true,
                oversize_bed,
                file: String::new(),
            });
        }
    }
    Ok(Plan {
        pieces: pieces.to_vec(),
        tasks,
        single_plates,
        plate_count,
        model: model.to_owned(),
    })
}

/// Runs the slices, one per core (each slicer keeps about one busy), on threads of
/// their own: a slice mostly waits, and must not hold up the rayon pool a search in
/// another job is using. After a failure no new slice starts. The first failure in
/// the plan's order is reported, so the message does not depend on timing.
fn run_tasks(tasks: &[Task], slicer: &Slicer) -> Result<Vec<GcodeStats>, SlicingError> {
    use std::sync::Mutex;
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let results: Mutex<Vec<Option<Result<GcodeStats, SliceError>>>> =
        Mutex::new((0..tasks.len()).map(|_| None).collect());
    let workers = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(tasks.len());
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| {
                while !failed.load(Ordering::Relaxed) {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(t) = tasks.get(i) else { break };
                    let result = slicer.slice(&SliceJob {
                        input: &t.input,
                        output: &t.output,
                        support: t.support,
                        oversize_bed: t.oversize_bed,
                    });
                    if result.is_err() {
                        failed.store(true, Ordering::Relaxed);
                    }
                    if let Ok(mut r) = results.lock() {
                        r[i] = Some(result);
                    }
                }
            });
        }
    });
    let results = results.into_inner().unwrap_or_default();
    let mut stats = Vec::with_capacity(tasks.len());
    for (task, result) in tasks.iter().zip(results) {
        match result {
            Some(Ok(s)) => stats.push(s),
            Some(Err(source)) => return Err(failure(task, source)),
            // Never started: slices are taken in order, so a failure came before it
            // and is the one reported.
            None => {}
        }
    }
    Ok(stats)
}

/// A slice's failure, naming what was being sliced.
fn failure(task: &Task, source: SliceError) -> SlicingError {
    match &task.what {
        What::Piece(i, _) => SlicingError::Piece {
            piece: i + 1,
            file: task.file.clone(),
            source,
        },
        What::Plate(k, on, _) => SlicingError::Plate {
            plate: k + 1,
            pieces: on
                .iter()
                .map(|i| (i + 1).to_string())
                .collect::<Vec<_>>()
                .join(", "),
            source,
        },
        What::Original { .. } => SlicingError::Original(source),
    }
}

/// Puts the slices' figures where they belong, and copies each one-piece plate.
fn assemble(
    plan: Plan,
    stats: Vec<GcodeStats>,
    version: String,
    slicer: &Slicer,
    tmp: &Path,
    start: Instant,
) -> Result<Sliced, SlicingError> {
    let mut without: Vec<Option<GcodeStats>> = vec![None; plan.pieces.len()];
    let mut with: Vec<Option<GcodeStats>> = vec![None; plan.pieces.len()];
    let mut plates: Vec<Option<PlateGcode>> = vec![None; plan.plate_count];
    let (mut original, mut original_as_given) = (None, None);
    for (task, s) in plan.tasks.into_iter().zip(stats) {
        match task.what {
            What::Piece(i, false) => without[i] = Some(s),
            What::Piece(i, true) => with[i] = Some(s),
            What::Plate(k, on, pins) => {
                plates[k] = Some(PlateGcode {
                    file: format!("{GCODE_DIR}/{}", plate_name(&plan.model, k)),
                    pieces: on,
                    pins,
                    stats: s,
                })
            }
            What::Original { as_given: false } => original = Some(s),
            What::Original { as_given: true } => original_as_given = Some(s),
        }
    }
    for &(k, only) in &plan.single_plates {
        let from = tmp.join(gcode_name(&plan.pieces[only]));
        let to = tmp.join(plate_name(&plan.model, k));
        // The same bytes: a link costs no space where the filesystem has links.
        std::fs::hard_link(&from, &to)
            .or_else(|_| std::fs::copy(&from, &to).map(|_| ()))
            .map_err(io(&to))?;
        plates[k] = Some(PlateGcode {
            file: format!("{GCODE_DIR}/{}", plate_name(&plan.model, k)),
            pieces: vec![only],
            pins: 0,
            stats: without[only].clone().unwrap_or_default(),
        });
    }
    let pieces = plan
        .pieces
        .iter()
        .enumerate()
        .map(|(i, file)| PieceGcode {
            file: format!("{GCODE_DIR}/{}", gcode_name(file)),
            stats: without[i].take().unwrap_or_default(),
            with_support: with[i].take(),
        })
        .collect();
    Ok(Sliced {
        slicer: version,
        profile: slicer.profile.clone(),
        pieces,
        plates: plates.into_iter().flatten().collect(),
        original,
        original_as_given,
        wall_s: start.elapsed().as_secs_f64(),
    })
}

/// `pieces/bunny-01.stl` → `bunny-01.gcode`.
fn gcode_name(piece_file: &str) -> String {
    let stem = Path::new(piece_file)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| piece_file.to_owned());
    format!("{stem}.gcode")
}

/// Plate `k` (from 0) → `bunny-plate-1.gcode`.
fn plate_name(model: &str, k: usize) -> String {
    format!("{model}-plate-{}.gcode", k + 1)
}

/// Writes the uncut model turned by `rotation`, resting on the bed, and returns the
/// larger bed it needs when it does not fit the printer.
fn write_original(
    stl: &Path,
    mesh: &Mesh,
    rotation: DMat3,
    slicer: &Slicer,
) -> Result<Option<DVec3>, SlicingError> {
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
    write_stl(stl, &posed).map_err(io(stl))?;
    // Too big for the printer (often why it is being cut): measure it on a bed that
    // holds it, since only its support is wanted. Turned to fit, it may fit
    // diagonally, but a bed that holds it square is simpler and changes no support.
    let size = bounds.size();
    let fits = size.cmple(slicer.build_volume).all();
    Ok((!fits).then(|| size + DVec3::splat(20.0)))
}
