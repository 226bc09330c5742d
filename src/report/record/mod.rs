//! `assembly.json`: the machine-readable record of a result, as one set of types that
//! writes it and reads it back.
//!
//! A record is built whole from a finished decomposition ([`Record::new`]), gains its
//! [`Slicing`] section once the pieces are sliced, is written by [`Record::write`] and
//! read by [`Record::read`]. Pieces, cuts, steps and plates count from 1, as people do.
//! Figures are rounded when the record is built, so its text is stable across runs.

mod build;
mod connectors;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::search::Method;

pub use connectors::{ConnectorRecord, JointRecord, PinRecord, StepPins};

/// The file name of the record inside a result folder.
pub const RECORD_FILE: &str = "assembly.json";

/// What the record's `format` key says.
pub const FORMAT: &str = "cleave-assembly";

/// The record version this build writes and the newest it reads.
pub const VERSION: u32 = 1;

/// Why a record could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be read or written.
    #[error("cannot {what} {}: {source}", path.display())]
    Io {
        /// "read" or "write".
        what: &'static str,
        /// The record's path.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not JSON, or not a record of this shape.
    #[error("{} is not a cleave record: {source}", path.display())]
    Malformed {
        /// The record's path.
        path: PathBuf,
        /// Where and why parsing stopped.
        source: serde_json::Error,
    },
    /// The file says it is some other kind of document.
    #[error("{} is a {found:?} document, not a {FORMAT:?} record", path.display())]
    Format {
        /// The record's path.
        path: PathBuf,
        /// Its `format`.
        found: String,
    },
    /// A newer cleave wrote it.
    #[error(
        "{} is a version {found} record; this cleave reads up to version {VERSION} (update cleave)",
        path.display()
    )]
    Version {
        /// The record's path.
        path: PathBuf,
        /// Its `version`.
        found: u64,
    },
}

/// The whole record of one result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Record {
    /// The model that was cut.
    pub source: SourceRecord,
    /// The optimiser that searched.
    pub method: Method,
    /// The search's random seed.
    pub seed: u64,
    /// The settings the run used, so it can be repeated.
    pub settings: SettingsRecord,
    /// Fitness evaluations.
    pub evaluations: u64,
    /// Wall-clock time of the whole job (s, 3 decimals).
    pub wall_s: f64,
    /// The chosen cuts, in the model's frame.
    pub cuts: Vec<CutRecord>,
    /// The pieces, numbered from 1.
    pub pieces: Vec<PieceRecord>,
    /// The assembly order.
    pub steps: Vec<StepRecord>,
    /// The Pareto front the search kept, the chosen solution marked.
    pub pareto: Vec<ParetoPoint>,
    /// The connectors drilled into the joints (none in records from before them).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub connectors: Vec<ConnectorRecord>,
    /// The pins they take, one file per size.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub pins: Vec<PinRecord>,
    /// Every joint, with how many connectors it holds (0: glue only).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub joints: Vec<JointRecord>,
    /// The pictures of the whole model, relative to the result folder.
    pub pictures: PicturesRecord,
    /// Total overhang of the pieces (mm²).
    pub overhang_mm2: f64,
    /// Whether every piece keeps every constraint (size, fit, pose).
    pub feasible: bool,
    /// `1 − overhang / best-pose overhang of the uncut model` (0 when that is 0).
    pub reduction: f64,
    /// How slicing went, once the pieces were sliced.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slicing: Option<Slicing>,
}

/// The model that was cut.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SourceRecord {
    /// Its file name.
    pub file: String,
    /// Where it was when cut (absolute), so `cleave verify` can find it again; `None`
    /// for a model that was never a file, such as the bundled sample.
    pub path: Option<String>,
    /// Triangles of the full mesh.
    pub triangles: usize,
    /// Volume (mm³).
    pub volume_mm3: f64,
    /// Its overhang uncut.
    pub overhang_mm2: SourceOverhang,
    /// Triangles of the mesh the search evaluated.
    pub search_triangles: usize,
    /// Triangles of the coarser copy the search scouted on first, when it did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scout_triangles: Option<usize>,
    /// What repair did before the cut, when the file was not a closed solid; the
    /// volume above is the repaired model's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub repair: Option<crate::mesh::RepairReport>,
}

/// The uncut model's overhang (mm²).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SourceOverhang {
    /// As given, +Z up.
    pub as_given: f64,
    /// In its best stable pose.
    pub best_pose: f64,
}

/// The settings of the run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SettingsRecord {
    /// Most cuts the search tried.
    pub max_cuts: usize,
    /// Whether CMA-ES started from the previous cut count's best.
    pub cmaes_seeded: bool,
    /// Population size.
    pub population: usize,
    /// Generations.
    pub generations: usize,
    /// The search mesh's target size (triangles), when the search chose its own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub search_triangles: Option<usize>,
    /// Fraction of the vertices the search's mesh kept, when given instead.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub simplify: Option<f64>,
    /// Faces steeper than this from the horizontal need no support (degrees).
    pub critical_angle_deg: f64,
    /// Faces this close to the bed rest on it (mm).
    pub bed_tolerance_mm: f64,
    /// Smallest piece, as a fraction of the model's volume.
    pub min_piece_fraction: f64,
    /// The printer's build volume (mm), if limited.
    pub build_volume_mm: Option<[f64; 3]>,
    /// How much more overhang a solution with fewer cuts may leave.
    pub overhang_tolerance: f64,
    /// Whether pieces get their number engraved.
    pub label_pieces: bool,
    /// The connector settings (absent in records from before connectors).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub connectors: Option<crate::connectors::ConnectorOptions>,
}

/// One cut plane, in the model's frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CutRecord {
    /// A point of the plane (mm).
    pub point: [f64; 3],
    /// Its unit normal.
    pub normal: [f64; 3],
}

/// One piece.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PieceRecord {
    /// Its number (from 1).
    pub id: usize,
    /// Its STL, relative to the result folder.
    pub file: String,
    /// Its colour in the pictures (`#rrggbb`).
    pub colour: String,
    /// Triangles.
    pub triangles: usize,
    /// Volume (mm³).
    pub volume_mm3: f64,
    /// Overhang left in its print pose (mm²).
    pub overhang_mm2: f64,
    /// Size as it prints (mm).
    pub size_mm: [f64; 3],
    /// Its build direction in the model's frame.
    pub up: [f64; 3],
    /// The angle between the model's up and the piece's (degrees).
    pub tilt_deg: f64,
    /// What it rests on as it prints.
    pub rests_on: RestsOn,
    /// Maps the placed piece back into the model's frame (4×4, row-major).
    pub to_model: [[f64; 4]; 4],
    /// The pieces it is glued to, and across which cut.
    pub mates: Vec<Join>,
    /// The number engraved into it.
    pub label: Option<LabelRecord>,
    /// Why it has no number, when numbers were asked for.
    pub label_note: Option<String>,
    /// Its picture in its print pose, relative to the result folder.
    pub picture: String,
}

/// A piece across a cut (both numbered from 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Join {
    /// The other piece.
    pub piece: usize,
    /// The cut between.
    pub cut: usize,
}

/// What a piece rests on as it prints: `"surface"` or `{"cut": N}`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(from = "RestsOnRepr", into = "RestsOnRepr")]
pub enum RestsOn {
    /// A face of the model's own surface.
    Surface,
    /// The face of cut N (from 1).
    Cut(usize),
}

#[derive(Clone, Copy, Serialize, Deserialize)]
#[serde(untagged)]
enum RestsOnRepr {
    Cut { cut: usize },
    Surface(SurfaceWord),
}

#[derive(Clone, Copy, Serialize, Deserialize)]
enum SurfaceWord {
    #[serde(rename = "surface")]
    Surface,
}

impl From<RestsOnRepr> for RestsOn {
    fn from(r: RestsOnRepr) -> Self {
        match r {
            RestsOnRepr::Cut { cut } => RestsOn::Cut(cut),
            RestsOnRepr::Surface(SurfaceWord::Surface) => RestsOn::Surface,
        }
    }
}

impl From<RestsOn> for RestsOnRepr {
    fn from(r: RestsOn) -> Self {
        match r {
            RestsOn::Cut(cut) => RestsOnRepr::Cut { cut },
            RestsOn::Surface => RestsOnRepr::Surface(SurfaceWord::Surface),
        }
    }
}

/// The number engraved into a piece.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LabelRecord {
    /// The text.
    pub text: String,
    /// The cut (from 1) whose face carries it.
    pub cut: usize,
    /// Digit height (mm).
    pub height_mm: f64,
    /// Recess depth (mm).
    pub depth_mm: f64,
    /// Volume the recess removed (mm³).
    pub recess_mm3: f64,
}

/// One assembly step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Its number (from 1).
    pub step: usize,
    /// The piece added.
    pub piece: usize,
    /// The pieces already in place it is glued to; empty for the first.
    pub joins: Vec<Join>,
    /// The pins pressed into the pieces in place before this one joins them.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub pins: Vec<StepPins>,
}

/// One solution of the Pareto front.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParetoPoint {
    /// Its number of cuts.
    pub cuts: u32,
    /// Its overhang cut from the full mesh (mm²); version-1 records written before
    /// the front was re-scored hold the search mesh's figure here.
    pub overhang_mm2: f64,
    /// Its overhang on the mesh the search saw (mm²).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub search_overhang_mm2: Option<f64>,
    /// Whether it keeps every constraint (on the full mesh).
    pub feasible: bool,
    /// Whether it is the one this result cut.
    pub chosen: bool,
    /// Its genes, 5 per cut, for `cleave apply --from`.
    pub genome: Vec<f64>,
}

/// The pictures of the whole model, relative to the result folder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PicturesRecord {
    /// The model with its pieces in colour.
    pub model: String,
    /// The exploded view.
    pub exploded: String,
}

/// How slicing the pieces went.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "status", rename_all = "lowercase")]
pub enum Slicing {
    /// The G-code is there.
    Ok(SlicedRecord),
    /// The slicer failed; the pieces are still there to slice by hand.
    Failed {
        /// Why, in one line.
        reason: String,
    },
}

/// The `slicing` section after a successful slicing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SlicedRecord {
    /// The slicer and its version.
    pub slicer: String,
    /// The profile it sliced with, if one was given.
    pub profile: Option<String>,
    /// Time slicing took (s, 2 decimals).
    pub wall_s: f64,
    /// One G-code file per piece.
    pub pieces: Vec<PieceGcodeRecord>,
    /// One G-code file per plate.
    pub plates: Vec<PlateGcodeRecord>,
    /// The uncut model sliced with support in its best pose.
    pub original: Option<OriginalRecord>,
    /// What the cut saves.
    pub support: Option<SupportRecord>,
}

/// One piece's G-code.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PieceGcodeRecord {
    /// The piece (from 1).
    pub piece: usize,
    /// Its G-code, relative to the result folder.
    pub gcode: String,
    /// Filament (mm).
    pub filament_mm: f64,
    /// Filament (cm³).
    pub filament_cm3: f64,
    /// The slicer's time estimate (s).
    pub time_s: Option<f64>,
    /// The support it would need if sliced with support (cm³).
    pub support_cm3: Option<f64>,
}

/// One plate's G-code.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlateGcodeRecord {
    /// The plate (from 1).
    pub plate: usize,
    /// Its G-code, relative to the result folder.
    pub gcode: String,
    /// The pieces on it (from 1).
    pub pieces: Vec<usize>,
    /// Connector pins printed on it besides the pieces.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub pins: usize,
    /// Filament (mm).
    pub filament_mm: f64,
    /// Filament (cm³).
    pub filament_cm3: f64,
    /// The slicer's time estimate (s).
    pub time_s: Option<f64>,
}

/// The uncut model sliced with support.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OriginalRecord {
    /// Filament (mm).
    pub filament_mm: f64,
    /// Filament (cm³).
    pub filament_cm3: f64,
    /// The slicer's time estimate (s).
    pub time_s: Option<f64>,
    /// Its support (cm³).
    pub support_cm3: f64,
}

/// The support material the cut saves, as the slicer counts it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SupportRecord {
    /// Support of the uncut model in its best pose (cm³).
    pub support_before_cm3: f64,
    /// Support of the uncut model as designed, +Z up (cm³).
    pub support_as_given_cm3: Option<f64>,
    /// Support of the pieces, each with support in its pose (cm³).
    pub support_after_cm3: f64,
    /// `before − after` (cm³).
    pub saving_cm3: f64,
    /// The saving as a share of the uncut model's support (%).
    pub saving_pct: f64,
    /// Filament of the uncut model with support (cm³).
    pub filament_before_cm3: f64,
    /// Filament of the pieces without support (cm³).
    pub filament_after_cm3: f64,
    /// Time estimate of the uncut model with support (s).
    pub time_before_s: f64,
    /// Sum of the pieces' estimates (s).
    pub time_after_s: f64,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// What says which document and version a file is; both absent before version 1.
#[derive(Deserialize)]
struct Header {
    format: Option<String>,
    version: Option<u64>,
}

/// The record as written: the format and version first.
#[derive(Serialize)]
struct Tagged<'a> {
    format: &'static str,
    version: u32,
    #[serde(flatten)]
    record: &'a Record,
}

impl Record {
    /// The record in the result folder `dir`.
    pub fn read(dir: &Path) -> Result<Record, RecordError> {
        Record::read_file(&dir.join(RECORD_FILE))
    }

    /// The record in the file `path`.
    pub fn read_file(path: &Path) -> Result<Record, RecordError> {
        let text = std::fs::read_to_string(path).map_err(|source| RecordError::Io {
            what: "read",
            path: path.to_path_buf(),
            source,
        })?;
        Record::parse(&text, path)
    }

    /// A record from its text; `path` only names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Record, RecordError> {
        let malformed = |source| RecordError::Malformed {
            path: path.to_path_buf(),
            source,
        };
        let header: Header = serde_json::from_str(text).map_err(malformed)?;
        // A record from before version 1 has neither key and reads as version 1.
        if let Some(found) = header.format.filter(|f| f != FORMAT) {
            return Err(RecordError::Format {
                path: path.to_path_buf(),
                found,
            });
        }
        if let Some(found) = header.version.filter(|&v| v > u64::from(VERSION)) {
            return Err(RecordError::Version {
                path: path.to_path_buf(),
                found,
            });
        }
        serde_json::from_str(text).map_err(malformed)
    }

    /// The record's text as written: pretty JSON, `format` and `version` first.
    pub fn to_json(&self) -> String {
        let tagged = Tagged {
            format: FORMAT,
            version: VERSION,
            record: self,
        };
        // Plain data with string keys: serialising it cannot fail.
        serde_json::to_string_pretty(&tagged).unwrap_or_default() + "\n"
    }

    /// Writes the record into the result folder `dir`, replacing any earlier one whole.
    pub fn write(&self, dir: &Path) -> Result<(), RecordError> {
        let path = dir.join(RECORD_FILE);
        crate::atomic::write_file(&path, self.to_json().as_bytes()).map_err(|source| {
            RecordError::Io {
                what: "write",
                path,
                source,
            }
        })
    }

    /// The G-code files to print, relative to the result folder, in order: the plates,
    /// else the pieces; none when the result was not sliced or slicing failed.
    pub fn prints(&self) -> Vec<&str> {
        let Some(Slicing::Ok(s)) = &self.slicing else {
            return Vec::new();
        };
        if s.plates.is_empty() {
            s.pieces.iter().map(|p| p.gcode.as_str()).collect()
        } else {
            s.plates.iter().map(|p| p.gcode.as_str()).collect()
        }
    }

    /// The pins' STL files, relative to the result folder, with how many of each.
    pub fn pin_files(&self) -> Vec<(String, usize)> {
        self.pins
            .iter()
            .map(|p| (p.file.clone(), p.count))
            .collect()
    }

    /// The pieces' STL files, relative to the result folder, in order.
    pub fn piece_files(&self) -> Vec<&str> {
        self.pieces.iter().map(|p| p.file.as_str()).collect()
    }
}

#[cfg(test)]
mod tests;
