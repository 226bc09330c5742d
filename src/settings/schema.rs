//! The settings' types and their defaults: what `cleave.toml` holds and what the
//! command line builds from its flags.

use std::path::PathBuf;
use std::time::Duration;

use glam::DVec3;
use serde::{Deserialize, Serialize};

use crate::connectors::ConnectorOptions;
use crate::decompose::{DEFAULT_SEARCH_TRIANGLES, DecomposeConfig, Fidelity};
use crate::printability::{OverhangOptions, PoseOptions};
use crate::search::{Method, ObjectiveConfig, SearchConfig};

pub use super::printers::{PrinterKind, PrinterSettings};

/// The daemon's folder unless the configuration names another.
pub const DEFAULT_ROOT: &str = "/var/lib/cleave";

/// The build volume unless the configuration names another (x, y, z in mm).
///
/// The library sets no limit by default; like `cleave decompose --build-volume`, the
/// daemon assumes a common 250 × 210 × 210 mm printer, so pieces come out printable.
pub const DEFAULT_BUILD_VOLUME_MM: [f64; 3] = [250.0, 210.0, 210.0];

/// The daemon's settings (`cleave.toml`). Each number's range is a constant in
/// [`crate::settings::limits`], named after its key.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// The folder the daemon owns (inbox, work and results live under it).
    pub root: PathBuf,
    /// Jobs run at once.
    pub workers: usize,
    /// A file is taken once its size and mtime have been unchanged this long (s).
    pub settle_seconds: f64,
    /// Time between full rescans of the inbox, for filesystems that drop events (s).
    pub rescan_seconds: f64,
    /// A larger model file fails at once, unread ([`limits::MAX_INPUT_MB`]; MB).
    pub max_input_mb: u64,
    /// Repair a model that is not a closed solid, as slicers do (false: refuse it).
    pub repair: bool,
    /// How each model is decomposed.
    pub search: SearchSettings,
    /// The connectors drilled into every joint (`[connectors]`).
    pub connectors: ConnectorOptions,
    /// What is logged, and how.
    pub log: LogSettings,
    /// The one printer of a farm of one (`[printer]`); the same keys as an entry of
    /// `printers`, which it cannot be combined with.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub printer: Option<PrinterSettings>,
    /// The farm's printers (`[[printers]]`): plates and dropped `.gcode` files go to the
    /// first idle one they fit. Without any printer, `.gcode` files are refused.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub printers: Vec<PrinterSettings>,
    /// The slicer every result is sliced with (`[slicer]`); without it results hold
    /// pieces only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub slicer: Option<SlicerSettings>,
    /// The status page and HTTP API (`[web]`); off without it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub web: Option<super::WebSettings>,
    /// The shared job queue (`[queue]`); without it the daemon works on its folders.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub queue: Option<super::QueueSettings>,
}

/// The slicer results are sliced with (`[slicer]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SlicerSettings {
    /// The program: a path, or a name looked up on `PATH`.
    pub executable: PathBuf,
    /// Its arguments; `{input}`, `{output}`, `{config}` and `{support}` stand for
    /// whole arguments (see [`crate::slicer`]).
    pub arguments: Vec<String>,
    /// A PrusaSlicer profile (`.ini`); without one cleave writes one for the build
    /// volume.
    pub profile: Option<PathBuf>,
    /// A slice taking longer is stopped and counts as failed (s).
    pub timeout_seconds: f64,
    /// Also arrange the pieces on as few beds as they fit, and slice each bed.
    pub plates: bool,
    /// Clearance between pieces on a plate and from the bed's edge (mm).
    pub plate_gap_mm: f64,
    /// Measure the support saved: slice the original with support, and the pieces
    /// with support too.
    pub verify: bool,
}

impl Default for SlicerSettings {
    fn default() -> Self {
        let slicer = crate::slicer::Slicer::default();
        let options = crate::slicer::SlicingOptions::default();
        SlicerSettings {
            executable: slicer.executable,
            arguments: slicer.arguments,
            profile: slicer.profile,
            timeout_seconds: slicer.timeout.as_secs_f64(),
            plates: options.plates,
            plate_gap_mm: options.plate_gap_mm,
            verify: options.verify,
        }
    }
}

impl SlicerSettings {
    /// The slicer these describe, for a printer of `build_volume_mm`.
    pub fn slicer(&self, build_volume_mm: [f64; 3]) -> crate::slicer::Slicer {
        crate::slicer::Slicer {
            executable: self.executable.clone(),
            arguments: self.arguments.clone(),
            profile: self.profile.clone(),
            timeout: seconds(self.timeout_seconds),
            build_volume: DVec3::from(build_volume_mm),
        }
    }

    /// What is sliced besides the pieces.
    pub fn options(&self) -> crate::slicer::SlicingOptions {
        crate::slicer::SlicingOptions {
            plates: self.plates,
            verify: self.verify,
            plate_gap_mm: self.plate_gap_mm,
        }
    }
}

impl Default for Config {
    fn default() -> Self {
        Config {
            root: PathBuf::from(DEFAULT_ROOT),
            // One job at a time: a search already keeps every core busy.
            workers: 1,
            // Long enough for a copy in progress (even over SMB or NFS) to show a change.
            settle_seconds: 2.0,
            // Only a safety net: events find files at once where they work.
            rescan_seconds: 30.0,
            max_input_mb: crate::input::DEFAULT_MAX_INPUT_BYTES >> 20,
            repair: true,
            search: SearchSettings::default(),
            connectors: ConnectorOptions::default(),
            log: LogSettings::default(),
            printer: None,
            printers: Vec::new(),
            slicer: None,
            web: None,
            queue: None,
        }
    }
}

/// How each model is decomposed (`[search]`): the settings of `cleave decompose`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SearchSettings {
    /// The optimiser.
    pub method: Method,
    /// Seed of every random draw (see `seed_policy`).
    pub seed: u64,
    /// Whether the seed also depends on the model file.
    pub seed_policy: SeedPolicy,
    /// Individuals per generation (NSGA-II).
    pub population: usize,
    /// Generations after the initial population (NSGA-II).
    pub generations: usize,
    /// Most cuts a solution may have; 0 leaves the model uncut.
    pub max_cuts: usize,
    /// CMA-ES as in the paper: each cut count started once at random.
    pub cmaes_paper: bool,
    /// Search a copy of a larger model simplified to about this many triangles.
    pub search_triangles: usize,
    /// Instead, keep this fraction of the vertices, in (0, 1], whatever the size.
    pub simplify: Option<f64>,
    /// A face overhangs when its normal is within this angle of straight down (degrees).
    pub critical_angle_deg: f64,
    /// Faces this close to the lowest point rest on the bed (mm).
    pub bed_tolerance_mm: f64,
    /// Smallest piece, as a fraction of the model's volume, in [0, 0.5).
    pub min_piece_fraction: f64,
    /// The printer's build volume (x, y, z in mm); every piece must fit it.
    pub build_volume_mm: [f64; 3],
    /// Fewer cuts win when their overhang is within this fraction of the best.
    pub overhang_tolerance: f64,
    /// Engrave each piece's number into one of its cut faces.
    pub label_pieces: bool,
}

impl Default for SearchSettings {
    fn default() -> Self {
        let job = DecomposeConfig::default();
        let search = job.search;
        let overhang = job.objective.pose.overhang;
        SearchSettings {
            method: search.method,
            seed: search.seed,
            seed_policy: SeedPolicy::default(),
            population: search.population,
            generations: search.generations,
            max_cuts: search.max_cuts,
            cmaes_paper: !search.cmaes_seeded,
            search_triangles: DEFAULT_SEARCH_TRIANGLES,
            simplify: match job.fidelity {
                Fidelity::Ratio(r) => Some(r),
                Fidelity::Triangles(_) => None,
            },
            critical_angle_deg: overhang.critical_angle_deg,
            bed_tolerance_mm: overhang.bed_tolerance_mm,
            min_piece_fraction: job.objective.min_piece_fraction,
            build_volume_mm: DEFAULT_BUILD_VOLUME_MM,
            overhang_tolerance: job.overhang_tolerance,
            label_pieces: job.label_pieces,
        }
    }
}

impl SearchSettings {
    /// The settings of the job on a model file with these bytes (which only a
    /// content seed reads).
    pub fn decompose_config(&self, input_bytes: &[u8]) -> DecomposeConfig {
        let s = self;
        let defaults = DecomposeConfig::default();
        // Struct literals, not `..Default::default()`: a new field in a library config
        // fails to compile here until someone decides whether the daemon sets it. Only
        // the pose's tie rule and mode, which neither the file nor `cleave decompose`'s
        // search flags expose, stay the library's.
        DecomposeConfig {
            search: SearchConfig {
                method: s.method,
                seed: s.seed_for(input_bytes),
                max_cuts: s.max_cuts,
                population: s.population,
                generations: s.generations,
                cmaes_seeded: !s.cmaes_paper,
                // `decompose` sets it from the overhang tolerance.
                settled_mm2: 0.0,
            },
            objective: ObjectiveConfig {
                pose: PoseOptions {
                    overhang: OverhangOptions {
                        critical_angle_deg: s.critical_angle_deg,
                        bed_tolerance_mm: s.bed_tolerance_mm,
                    },
                    build_volume: Some(DVec3::from(s.build_volume_mm)),
                    ..defaults.objective.pose
                },
                min_piece_fraction: s.min_piece_fraction,
                // Follows `[connectors]`: set where the decomposition starts.
                joint_radius_mm: None,
            },
            fidelity: match s.simplify {
                Some(r) => Fidelity::Ratio(r),
                None => Fidelity::Triangles(s.search_triangles),
            },
            overhang_tolerance: s.overhang_tolerance,
            label_pieces: s.label_pieces,
            label: defaults.label,
            // `[connectors]` is its own table: `Config::decompose_config` sets them.
            connectors: defaults.connectors,
        }
    }

    /// The seed a job on a model file with these bytes runs with.
    pub fn seed_for(&self, input_bytes: &[u8]) -> u64 {
        match self.seed_policy {
            SeedPolicy::Fixed => self.seed,
            SeedPolicy::Content => fnv1a64(&[&self.seed.to_le_bytes(), input_bytes]),
        }
    }
}

/// Where a job's seed comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SeedPolicy {
    /// Every job uses `seed`.
    #[default]
    Fixed,
    /// A hash of the model file's bytes and `seed`: the same file always gives the
    /// same result, and different files explore differently.
    Content,
}

/// What is logged, and how (`[log]`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LogSettings {
    /// The least severe messages written.
    pub level: LogLevel,
    /// How lines look.
    pub format: LogFormat,
}

/// The least severe log messages written.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LogLevel {
    /// Only failures.
    Error,
    /// Failures and things that look wrong.
    Warn,
    /// Plus the daemon's ordinary news (jobs taken and finished).
    #[default]
    Info,
    /// Plus detail for finding out why a job went the way it did.
    Debug,
    /// Everything.
    Trace,
}

impl From<LogLevel> for tracing::Level {
    fn from(level: LogLevel) -> Self {
        match level {
            LogLevel::Error => tracing::Level::ERROR,
            LogLevel::Warn => tracing::Level::WARN,
            LogLevel::Info => tracing::Level::INFO,
            LogLevel::Debug => tracing::Level::DEBUG,
            LogLevel::Trace => tracing::Level::TRACE,
        }
    }
}

/// How log lines look.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LogFormat {
    /// Human on a terminal, plain lines otherwise (journald, files).
    #[default]
    Auto,
    /// Coloured and aligned for a person at a terminal.
    Human,
    /// Plain lines without colour, for journald and log files.
    Plain,
}

impl Config {
    /// The settings of the job on a model file with these bytes.
    pub fn decompose_config(&self, input_bytes: &[u8]) -> DecomposeConfig {
        DecomposeConfig {
            connectors: self.connectors,
            ..self.search.decompose_config(input_bytes)
        }
    }

    /// How long a file must stay unchanged before it is taken.
    pub fn settle(&self) -> Duration {
        seconds(self.settle_seconds)
    }

    /// Time between full rescans of the inbox.
    pub fn rescan(&self) -> Duration {
        seconds(self.rescan_seconds)
    }

    /// Whether a model that is not a closed solid is repaired.
    pub fn repair_mode(&self) -> crate::input::Repair {
        if self.repair {
            crate::input::Repair::Allowed
        } else {
            crate::input::Repair::Refused
        }
    }

    /// The largest model file read (bytes).
    pub fn max_input_bytes(&self) -> u64 {
        self.max_input_mb.saturating_mul(1 << 20)
    }
}

/// A validated config's seconds; anything else saturates rather than panics.
pub(super) fn seconds(s: f64) -> Duration {
    Duration::try_from_secs_f64(s).unwrap_or(if s > 0.0 {
        Duration::MAX
    } else {
        Duration::ZERO
    })
}

/// FNV-1a, 64-bit, over the parts in order.
///
/// Fixed by its definition, unlike std's per-process randomised hasher, so a content
/// seed is the same on every machine and in every version. Changing it changes the
/// result of every job run with `seed_policy = "content"`.
pub(super) fn fnv1a64(parts: &[&[u8]]) -> u64 {
    const OFFSET_BASIS: u64 = 0xcbf2_9ce4_8422_2325;
    const PRIME: u64 = 0x0000_0100_0000_01b3;
    parts
        .iter()
        .flat_map(|p| p.iter())
        .fold(OFFSET_BASIS, |h, &b| (h ^ u64::from(b)).wrapping_mul(PRIME))
}
