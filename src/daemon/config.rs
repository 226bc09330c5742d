//! The daemon's settings, read from one TOML file (`config/cleave.toml` documents every key).
//!
//! Every key is optional: a missing key takes the value `cleave decompose` uses, so an
//! empty file is a valid configuration. Unknown keys are errors, because a misspelt key
//! silently left at its default is the mistake nobody notices. [`Config::load`] reads,
//! parses and validates; each of its errors is one line naming the file, line, column
//! and key, so it can go straight into a log or onto a terminal.

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Duration;

use glam::DVec3;
use serde::{Deserialize, Serialize};
use toml::de::{DeTable, DeValue};

use crate::decompose::DecomposeConfig;
use crate::printability::{OverhangOptions, PoseOptions};
use crate::search::{Method, ObjectiveConfig, SearchConfig};

/// The daemon's folder unless the configuration names another.
pub const DEFAULT_ROOT: &str = "/var/lib/cleave";

/// The build volume unless the configuration names another (x, y, z in mm).
///
/// The library sets no limit by default; like `cleave decompose --build-volume`, the
/// daemon assumes a common 250 × 210 × 210 mm printer, so pieces come out printable.
pub const DEFAULT_BUILD_VOLUME_MM: [f64; 3] = [250.0, 210.0, 210.0];

/// Fewest individuals per generation: `cleave decompose` raises smaller values to this.
pub const MIN_POPULATION: usize = 4;

/// Most cuts a solution may have: `cleave decompose` lowers larger values to this.
pub const MAX_CUTS: usize = 32;

/// The daemon's settings (`cleave.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// The folder the daemon owns (inbox, work and results live under it).
    pub root: PathBuf,
    /// Jobs run at once (at least 1).
    pub workers: usize,
    /// A file is taken once its size and mtime have been unchanged this long (s).
    pub settle_seconds: f64,
    /// Time between full rescans of the inbox, for filesystems that drop events (s).
    pub rescan_seconds: f64,
    /// How each model is decomposed.
    pub search: SearchSettings,
    /// What is logged, and how.
    pub log: LogSettings,
    /// The printer `.gcode` files dropped into the inbox are streamed to (`[printer]`);
    /// without it they are refused.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub printer: Option<PrinterSettings>,
    /// The slicer every result is sliced with (`[slicer]`); without it results hold
    /// pieces only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub slicer: Option<SlicerSettings>,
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
        let options = crate::slicing::SlicingOptions::default();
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
    pub fn options(&self) -> crate::slicing::SlicingOptions {
        crate::slicing::SlicingOptions {
            plates: self.plates,
            verify: self.verify,
            plate_gap_mm: self.plate_gap_mm,
        }
    }
}

/// The serial printer of the print queue (`[printer]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PrinterSettings {
    /// Its serial device.
    pub port: PathBuf,
    /// Baud rate.
    pub baud: u32,
    /// Commands in flight at once (1 waits for each ok).
    pub window: usize,
    /// The firmware's receive buffer (bytes): a window never has more in flight.
    pub rx_buffer: usize,
    /// Seconds without an ok before the printer is probed again.
    pub ok_timeout_seconds: f64,
    /// Sent after a cancelled job (heaters off, …).
    pub end_script: Vec<String>,
    /// After each print, wait until the operator says the bed is clear
    /// (`cleave queue continue`, or a file named `bed-cleared` in the root).
    pub confirm_bed_clear: bool,
    /// Queue the plates sliced from every dropped model (needs `[slicer]`).
    pub auto_print: bool,
}

impl Default for PrinterSettings {
    fn default() -> Self {
        let host = crate::printer::HostConfig::default();
        PrinterSettings {
            port: PathBuf::from("/dev/ttyUSB0"),
            baud: 115_200,
            window: host.window,
            rx_buffer: host.rx_buffer,
            ok_timeout_seconds: host.ok_timeout.as_secs_f64(),
            end_script: host.end_script,
            confirm_bed_clear: true,
            auto_print: false,
        }
    }
}

impl PrinterSettings {
    /// The protocol settings these describe.
    pub fn host_config(&self) -> crate::printer::HostConfig {
        crate::printer::HostConfig {
            window: self.window,
            rx_buffer: self.rx_buffer,
            ok_timeout: seconds(self.ok_timeout_seconds),
            end_script: self.end_script.clone(),
            ..crate::printer::HostConfig::default()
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
            search: SearchSettings::default(),
            log: LogSettings::default(),
            printer: None,
            slicer: None,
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
    /// Individuals per generation (NSGA-II; at least [`MIN_POPULATION`]).
    pub population: usize,
    /// Generations after the initial population (NSGA-II).
    pub generations: usize,
    /// Most cuts a solution may have (1 to [`MAX_CUTS`]).
    pub max_cuts: usize,
    /// CMA-ES as in the paper: each cut count started once at random.
    pub cmaes_paper: bool,
    /// Fraction of the vertices the search's mesh keeps, in (0, 1].
    pub simplify: f64,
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
            simplify: job.simplify,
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
    /// Reads, parses and validates a configuration file.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|error| ConfigError::Io {
            path: path.to_path_buf(),
            error,
        })?;
        Config::parse(&text, path)
    }

    /// Parses and validates configuration text; `path` only names the file in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Config, ConfigError> {
        let config: Config = toml::from_str(text).map_err(|e| from_toml(text, path, &e))?;
        config.validate().map_err(|e| e.located(text, path))?;
        Ok(config)
    }

    /// Checks that every value is in its key's range.
    ///
    /// Errors carry no location; [`Config::parse`] adds the file's.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let s = &self.search;
        check(
            !self.root.as_os_str().is_empty(),
            "root",
            "a folder",
            "\"\"",
        )?;
        check(self.workers >= 1, "workers", "at least 1", self.workers)?;
        check(
            positive(self.settle_seconds),
            "settle_seconds",
            "a positive number of seconds",
            self.settle_seconds,
        )?;
        check(
            positive(self.rescan_seconds),
            "rescan_seconds",
            "a positive number of seconds",
            self.rescan_seconds,
        )?;
        check(
            s.population >= MIN_POPULATION,
            "search.population",
            "at least 4",
            s.population,
        )?;
        check(
            (1..=MAX_CUTS).contains(&s.max_cuts),
            "search.max_cuts",
            "between 1 and 32",
            s.max_cuts,
        )?;
        check(
            s.simplify > 0.0 && s.simplify <= 1.0,
            "search.simplify",
            "in (0, 1]",
            s.simplify,
        )?;
        check(
            s.critical_angle_deg > 0.0 && s.critical_angle_deg < 90.0,
            "search.critical_angle_deg",
            "strictly between 0 and 90 degrees",
            s.critical_angle_deg,
        )?;
        check(
            non_negative(s.bed_tolerance_mm),
            "search.bed_tolerance_mm",
            "a non-negative length (mm)",
            s.bed_tolerance_mm,
        )?;
        check(
            (0.0..0.5).contains(&s.min_piece_fraction),
            "search.min_piece_fraction",
            "in [0, 0.5)",
            s.min_piece_fraction,
        )?;
        check(
            s.build_volume_mm.iter().all(|&x| positive(x)),
            "search.build_volume_mm",
            "three positive lengths (mm)",
            format_args!("{:?}", s.build_volume_mm),
        )?;
        check(
            non_negative(s.overhang_tolerance),
            "search.overhang_tolerance",
            "a non-negative fraction",
            s.overhang_tolerance,
        )?;
        if let Some(p) = &self.printer {
            check(
                !p.port.as_os_str().is_empty(),
                "printer.port",
                "a device path",
                "\"\"",
            )?;
            check(p.baud > 0, "printer.baud", "a positive baud rate", p.baud)?;
            check(p.window >= 1, "printer.window", "at least 1", p.window)?;
            check(
                p.rx_buffer >= 16,
                "printer.rx_buffer",
                "at least 16 bytes",
                p.rx_buffer,
            )?;
            check(
                positive(p.ok_timeout_seconds),
                "printer.ok_timeout_seconds",
                "a positive number of seconds",
                p.ok_timeout_seconds,
            )?;
            check(
                !p.auto_print || self.slicer.is_some(),
                "printer.auto_print",
                "false without a [slicer] section (only sliced plates can be printed)",
                p.auto_print,
            )?;
        }
        if let Some(sl) = &self.slicer {
            check(
                !sl.executable.as_os_str().is_empty(),
                "slicer.executable",
                "a program",
                "\"\"",
            )?;
            if let Err(e) = crate::slicer::check_arguments(&sl.arguments, sl.profile.is_some()) {
                return Err(ConfigError::OutOfRange {
                    at: None,
                    key: "slicer.arguments",
                    expected: "whole arguments, with {input} and {output} (and {config} with a profile)",
                    found: e.to_string(),
                });
            }
            check(
                positive(sl.timeout_seconds),
                "slicer.timeout_seconds",
                "a positive number of seconds",
                sl.timeout_seconds,
            )?;
            check(
                non_negative(sl.plate_gap_mm),
                "slicer.plate_gap_mm",
                "a non-negative length (mm)",
                sl.plate_gap_mm,
            )?;
            if let Some(profile) = &sl.profile {
                check(
                    profile.is_file(),
                    "slicer.profile",
                    "an existing PrusaSlicer .ini file",
                    profile.display(),
                )?;
            }
        }
        Ok(())
    }

    /// The settings of the job on a model file with these bytes.
    pub fn decompose_config(&self, input_bytes: &[u8]) -> DecomposeConfig {
        let s = &self.search;
        let defaults = DecomposeConfig::default();
        // Struct literals, not `..Default::default()`: a new field in a library config
        // fails to compile here until someone decides whether the daemon sets it. Only
        // the pose's tie rule and mode, which `cleave decompose` does not expose either,
        // stay the library's.
        DecomposeConfig {
            search: SearchConfig {
                method: s.method,
                seed: s.seed_for(input_bytes),
                max_cuts: s.max_cuts,
                population: s.population,
                generations: s.generations,
                cmaes_seeded: !s.cmaes_paper,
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
            },
            simplify: s.simplify,
            overhang_tolerance: s.overhang_tolerance,
            label_pieces: s.label_pieces,
            label: defaults.label,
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
}

/// A place in a configuration file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Location {
    /// The file.
    pub path: PathBuf,
    /// Line and column, both from 1 (columns count characters), when known.
    pub line_col: Option<(usize, usize)>,
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.path.display())?;
        if let Some((line, column)) = self.line_col {
            write!(f, ":{line}:{column}")?;
        }
        Ok(())
    }
}

/// Why a configuration cannot be used. Keys are dotted paths (`search.population`).
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read (the OS reason is in the message).
    #[error("{}: cannot read: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        error: std::io::Error,
    },
    /// The text is not TOML, or is wrong in a way no other variant describes.
    #[error("{at}: {message}")]
    Toml {
        /// Where.
        at: Location,
        /// What the TOML parser said.
        message: String,
    },
    /// A key the configuration does not have: a typo, or a key of another version.
    #[error("{at}: unknown key {} (expected {expected})", described(key))]
    UnknownKey {
        /// Where the key is.
        at: Location,
        /// The key.
        key: String,
        /// The keys its table has, as a phrase ("one of 'a', 'b'").
        expected: String,
    },
    /// A value of the wrong TOML type.
    #[error(
        "{at}: invalid type for {}: expected {expected}, found {found}",
        described(key)
    )]
    InvalidType {
        /// Where the value is.
        at: Location,
        /// Its key.
        key: String,
        /// The type the key takes ("an integer").
        expected: &'static str,
        /// The type it has ("a string").
        found: &'static str,
    },
    /// A value of the right type that the key does not take (an unknown method name).
    #[error("{at}: invalid value for {}: {message}", described(key))]
    InvalidValue {
        /// Where the value is.
        at: Location,
        /// Its key.
        key: String,
        /// What is wrong with it.
        message: String,
    },
    /// A value outside its key's range.
    #[error("{}{} must be {expected}, found {found}", prefix(at), described(key))]
    OutOfRange {
        /// Where the value is; `None` for a configuration not read from a file.
        at: Option<Location>,
        /// Its key.
        key: &'static str,
        /// The range ("in (0, 1]").
        expected: &'static str,
        /// The value given.
        found: String,
    },
}

impl ConfigError {
    /// Adds the value's place in `text` to a validation error.
    fn located(self, text: &str, path: &Path) -> ConfigError {
        match self {
            ConfigError::OutOfRange {
                at: None,
                key,
                expected,
                found,
            } => {
                let offset = DeTable::parse(text)
                    .ok()
                    .and_then(|doc| value_offset(doc.get_ref(), key));
                ConfigError::OutOfRange {
                    at: Some(Location {
                        path: path.to_path_buf(),
                        line_col: offset.map(|o| line_col(text, o)),
                    }),
                    key,
                    expected,
                    found,
                }
            }
            other => other,
        }
    }
}

/// `'population' in [search]`, or `'workers'` at the top level.
fn described(key: &str) -> String {
    match key.rsplit_once('.') {
        Some((table, name)) => format!("'{name}' in [{table}]"),
        None => format!("'{key}'"),
    }
}

fn prefix(at: &Option<Location>) -> String {
    at.as_ref().map_or_else(String::new, |at| format!("{at}: "))
}

fn check(
    ok: bool,
    key: &'static str,
    expected: &'static str,
    found: impl fmt::Display,
) -> Result<(), ConfigError> {
    if ok {
        return Ok(());
    }
    Err(ConfigError::OutOfRange {
        at: None,
        key,
        expected,
        found: found.to_string(),
    })
}

/// Finite and above zero (NaN fails every comparison, infinity is no time or length).
fn positive(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

fn non_negative(x: f64) -> bool {
    x.is_finite() && x >= 0.0
}

/// A validated config's seconds; anything else saturates rather than panics.
fn seconds(s: f64) -> Duration {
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
fn fnv1a64(parts: &[&[u8]]) -> u64 {
    const OFFSET_BASIS: u64 = 0xcbf2_9ce4_8422_2325;
    const PRIME: u64 = 0x0000_0100_0000_01b3;
    parts
        .iter()
        .flat_map(|p| p.iter())
        .fold(OFFSET_BASIS, |h, &b| (h ^ u64::from(b)).wrapping_mul(PRIME))
}

/// Turns a TOML or serde error into one naming the key, from the span the parser gave.
fn from_toml(text: &str, path: &Path, e: &toml::de::Error) -> ConfigError {
    let span = e.span();
    let at = Location {
        path: path.to_path_buf(),
        line_col: span.as_ref().map(|s| line_col(text, s.start)),
    };
    let spanned = span.and_then(|s| text.get(s)).unwrap_or("");
    let message = match one_line(e.message()) {
        // The parser's span is the key; its message does not say which.
        m if m == "duplicate key" && !spanned.is_empty() => format!("duplicate key '{spanned}'"),
        m => m,
    };
    // A syntax error leaves no document to find the key in.
    let found = e.span().and_then(|s| {
        let doc = DeTable::parse(text).ok()?;
        let mut steps = Vec::new();
        let found = find(doc.get_ref(), s.start, &mut steps)?;
        Some((steps, found))
    });
    let Some((steps, found)) = found else {
        return ConfigError::Toml { at, message };
    };
    let key_of = |steps: &[Step]| {
        steps
            .iter()
            .filter_map(|s| match s {
                Step::Key(k) => Some(k.as_str()),
                Step::Index(_) => None,
            })
            .collect::<Vec<_>>()
            .join(".")
    };
    let expected = match expected_type(&steps) {
        Expected::Type(t) => t,
        // `[[search]]`: serde reads the array as a struct's fields in order and
        // complains about whatever comes first; the real mistake is the array.
        Expected::TableNotArray(depth) => {
            return ConfigError::InvalidType {
                at,
                key: key_of(&steps[..depth]),
                expected: "a table",
                found: "an array",
            };
        }
    };
    let key = key_of(&steps);
    if message.starts_with("unknown field ") {
        let expected = match message.split_once(", expected ") {
            Some((_, list)) => list.replace('`', "'"),
            None => "no keys here".to_string(),
        };
        ConfigError::UnknownKey { at, key, expected }
    } else if message.starts_with("invalid type: ") && expected != with_article(found) {
        ConfigError::InvalidType {
            at,
            key,
            expected,
            found: found_article(found),
        }
    } else if message.starts_with("invalid type: ") {
        // An integer beyond what the key's Rust type holds.
        ConfigError::InvalidValue {
            at,
            key,
            message: format!("{spanned} is out of range"),
        }
    } else {
        let message = message.strip_prefix("invalid value: ").unwrap_or(&message);
        // serde names the Rust type; the reader wrote TOML.
        let message = message
            .replace("expected usize", "expected a non-negative integer")
            .replace("expected u64", "expected a non-negative integer")
            .replace('`', "'");
        ConfigError::InvalidValue { at, key, message }
    }
}

/// One step from a table into its values.
enum Step {
    Key(String),
    Index(usize),
}

/// Finds the key or value at byte `offset`; pushes the path to it and returns the
/// TOML type of the value found there.
fn find(table: &DeTable<'_>, offset: usize, steps: &mut Vec<Step>) -> Option<&'static str> {
    let within = |span: std::ops::Range<usize>| {
        // An empty span (at the end of the file) still marks its start.
        span.start <= offset && offset < span.end.max(span.start + 1)
    };
    for (key, value) in table.iter() {
        steps.push(Step::Key(key.get_ref().to_string()));
        if within(key.span()) {
            return Some(value.get_ref().type_str());
        }
        match value.get_ref() {
            // A `[table]`'s own span need not cover its body: always look inside.
            DeValue::Table(inner) => {
                if let Some(found) = find(inner, offset, steps) {
                    return Some(found);
                }
            }
            DeValue::Array(items) => {
                for (i, item) in items.iter().enumerate() {
                    steps.push(Step::Index(i));
                    if let DeValue::Table(inner) = item.get_ref()
                        && let Some(found) = find(inner, offset, steps)
                    {
                        return Some(found);
                    }
                    if within(item.span()) {
                        return Some(item.get_ref().type_str());
                    }
                    steps.pop();
                }
            }
            _ => {}
        }
        if within(value.span()) {
            return Some(value.get_ref().type_str());
        }
        steps.pop();
    }
    None
}

/// Byte offset of the value of dotted `key`, if the document sets it.
fn value_offset(table: &DeTable<'_>, key: &str) -> Option<usize> {
    let (head, rest) = match key.split_once('.') {
        Some((head, rest)) => (head, Some(rest)),
        None => (key, None),
    };
    let value = table.get(head)?;
    match (rest, value.get_ref()) {
        (None, _) => Some(value.span().start),
        (Some(rest), DeValue::Table(inner)) => value_offset(inner, rest),
        (Some(_), _) => None,
    }
}

/// What the default configuration has where a value was found.
enum Expected {
    /// A value of this type ("an integer").
    Type(&'static str),
    /// A table, where the document has an array: the first this many steps lead to it.
    TableNotArray(usize),
}

/// The TOML type the default configuration has at `steps`.
fn expected_type(steps: &[Step]) -> Expected {
    let Ok(mut value) = toml::Value::try_from(Config::default()) else {
        return Expected::Type("another type");
    };
    for (depth, step) in steps.iter().enumerate() {
        let next = match step {
            Step::Index(_) if value.is_table() => return Expected::TableNotArray(depth),
            Step::Key(k) => value.get(k.as_str()),
            Step::Index(i) => value.get(*i),
        };
        match next {
            Some(v) => value = v.clone(),
            None => return Expected::Type("another type"),
        }
    }
    Expected::Type(with_article(value.type_str()))
}

/// How a TOML type is named where a key expects it.
fn with_article(toml_type: &str) -> &'static str {
    match toml_type {
        // An integer is taken wherever a float is.
        "float" => "a number",
        other => found_article(other),
    }
}

/// How a TOML type is named where a value has it.
fn found_article(toml_type: &str) -> &'static str {
    match toml_type {
        "string" => "a string",
        "integer" => "an integer",
        "float" => "a float",
        "boolean" => "a boolean",
        "datetime" => "a date-time",
        "array" => "an array",
        "table" => "a table",
        _ => "another type",
    }
}

/// Line and column (from 1, columns in characters) of byte `offset` in `text`.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text.as_bytes()[..offset];
    let line_start = before
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |i| i + 1);
    let line = 1 + before.iter().filter(|&&b| b == b'\n').count();
    let column = text
        .get(line_start..offset)
        .map_or(offset - line_start, |s| s.chars().count());
    (line, column + 1)
}

/// Joins a multi-line parser message into one line.
fn one_line(message: &str) -> String {
    message
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("; ")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Config, ConfigError> {
        Config::parse(text, Path::new("cfg/cleave.toml"))
    }

    /// The one-line message of a text that must fail.
    fn error(text: &str) -> String {
        let e = parse(text).expect_err("the text should be rejected");
        let message = e.to_string();
        assert_eq!(message.lines().count(), 1, "not one line: {message:?}");
        message
    }

    #[test]
    fn empty_file_is_all_defaults() {
        assert_eq!(parse("").unwrap(), Config::default());
        assert_eq!(
            parse("# nothing\n\n[search]\n[log]\n").unwrap(),
            Config::default()
        );
    }

    #[test]
    fn defaults_are_the_code_defaults_and_valid() {
        let c = Config::default();
        c.validate().unwrap();
        assert_eq!(c.root, Path::new("/var/lib/cleave"));
        assert_eq!(c.workers, 1);
        assert_eq!(c.search.seed_policy, SeedPolicy::Fixed);
        assert!(!c.search.cmaes_paper);
        assert_eq!(c.search.build_volume_mm, [250.0, 210.0, 210.0]);
        assert_eq!(c.log.level, LogLevel::Info);
        assert_eq!(c.log.format, LogFormat::Auto);
        // The default config maps to the library's default job but for the build volume,
        // which the library leaves unlimited.
        let mut expected = DecomposeConfig::default();
        expected.objective.pose.build_volume = Some(DVec3::new(250.0, 210.0, 210.0));
        assert_eq!(c.decompose_config(b"any"), expected);
    }

    /// A commented-out `[name]` section of the example, uncommented (up to the next
    /// blank line).
    fn example_section(name: &str) -> String {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/cleave.toml");
        let text = std::fs::read_to_string(path).unwrap();
        let header = format!("# [{name}]");
        let section: String = text
            .lines()
            .skip_while(|l| *l != header)
            .take_while(|l| !l.is_empty())
            .filter_map(|l| l.strip_prefix("# ").or_else(|| (l == "#").then_some("")))
            .filter(|l| !l.starts_with('#'))
            .map(|l| format!("{l}\n"))
            .collect();
        assert!(section.starts_with(&header[2..]), "{section}");
        section
    }

    #[test]
    fn the_examples_printer_section_uncommented_is_the_default() {
        let section = example_section("printer");
        let c = parse(&section).unwrap_or_else(|e| panic!("{e}\n{section}"));
        assert_eq!(c.printer, Some(PrinterSettings::default()));
        let e = parse("[printer]\nwindow = 0\n").unwrap_err().to_string();
        assert!(
            e.contains("printer.window") || e.contains("'window'"),
            "{e}"
        );
        assert!(parse("[printer]\nspeed = 3\n").is_err());
        let e = parse("[printer]\nauto_print = true\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("auto_print") && e.contains("[slicer]"), "{e}");
        let both = parse("[printer]\nauto_print = true\n[slicer]\n").unwrap();
        assert!(both.printer.unwrap().auto_print);
    }

    #[test]
    fn the_examples_slicer_section_uncommented_is_the_default() {
        let section = example_section("slicer");
        let c = parse(&section).unwrap_or_else(|e| panic!("{e}\n{section}"));
        assert_eq!(c.slicer, Some(SlicerSettings::default()));
        for (text, needle) in [
            ("arguments = [\"-o\", \"{output}\"]", "lack {input}"),
            (
                "arguments = [\"{input}\", \"-o\", \"{output}\"]\nprofile = \"Cargo.toml\"",
                "lack {config}",
            ),
            (
                "arguments = [\"{input}\", \"--output={output}\", \"{support}\"]",
                "whole argument",
            ),
            (
                "arguments = [\"{inptu}\", \"{output}\", \"{support}\"]",
                "not a placeholder",
            ),
            ("timeout_seconds = 0", "timeout_seconds"),
            (
                "profile = \"/nonexistent/printer.ini\"",
                "existing PrusaSlicer .ini",
            ),
            ("executable = \"\"", "executable"),
        ] {
            let e = parse(&format!("[slicer]\n{text}\n"))
                .unwrap_err()
                .to_string();
            assert!(e.contains(needle) && e.contains(":2:"), "{text}: {e}");
        }
        assert!(parse("[slicer]\nshell = true\n").is_err());
    }

    #[test]
    fn example_file_documents_the_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/cleave.toml");
        let parsed = Config::load(&path).unwrap_or_else(|e| panic!("{e}"));
        assert!(parsed.root.is_absolute(), "{}", parsed.root.display());
        // `root` may show a deployment's path; every other key must be its default.
        let defaults = Config::default();
        assert_eq!(
            Config {
                root: defaults.root.clone(),
                ..parsed
            },
            defaults
        );
        // Every key is written out, none left to its default by omission.
        let text = std::fs::read_to_string(&path).unwrap();
        let doc: toml::Table = text.parse().unwrap();
        let full = toml::Table::try_from(Config::default()).unwrap();
        for (key, value) in &full {
            assert!(doc.contains_key(key), "the example lacks '{key}'");
            if let toml::Value::Table(table) = value {
                let section = doc[key].as_table().unwrap();
                for name in table.keys() {
                    assert!(section.contains_key(name), "the example lacks {key}.{name}");
                }
            }
        }
    }

    #[test]
    fn unknown_key_at_the_top_names_line_and_key() {
        let e = error("workers = 2\nwokers = 3\n");
        assert!(
            e.starts_with("cfg/cleave.toml:2:1: unknown key 'wokers'"),
            "{e}"
        );
        assert!(e.contains("'workers'") && e.contains("'search'"), "{e}");
    }

    #[test]
    fn unknown_key_in_a_section_names_line_key_and_section() {
        let e = error("[search]\nseed = 3\n\n populaton = 40\n");
        assert!(
            e.starts_with(
                "cfg/cleave.toml:4:2: unknown key 'populaton' in [search] (expected one of"
            ),
            "{e}"
        );
        assert!(e.contains("'population'"), "{e}");
        let e = error("[log]\nlevel = \"info\"\ncolour = true\n");
        assert!(
            e.starts_with("cfg/cleave.toml:3:1: unknown key 'colour' in [log]"),
            "{e}"
        );
        // A misspelt section is an unknown key at the top.
        let e = error("[serach]\nseed = 3\n");
        assert!(
            e.starts_with("cfg/cleave.toml:1:2: unknown key 'serach' ("),
            "{e}"
        );
    }

    #[test]
    fn wrong_type_names_key_line_and_both_types() {
        assert_eq!(
            error("root = \"/srv\"\nworkers = \"two\"\n"),
            "cfg/cleave.toml:2:11: invalid type for 'workers': expected an integer, found a string"
        );
        assert_eq!(
            error("[search]\nlabel_pieces = 1\n"),
            "cfg/cleave.toml:2:16: invalid type for 'label_pieces' in [search]: \
             expected a boolean, found an integer"
        );
        let e = error("[search]\nbuild_volume_mm = [250, \"x\", 210]\n");
        assert!(
            e.starts_with("cfg/cleave.toml:2:25: invalid type for 'build_volume_mm' in [search]"),
            "{e}"
        );
        assert!(e.ends_with("expected a number, found a string"), "{e}");
        assert_eq!(
            error("[search]\nseed = 1.5\n"),
            "cfg/cleave.toml:2:8: invalid type for 'seed' in [search]: \
             expected an integer, found a float"
        );
        // An array of tables where a table belongs is named as such.
        let e = error("[[search]]\nseed = 1\n");
        assert!(
            e.ends_with("invalid type for 'search': expected a table, found an array"),
            "{e}"
        );
        let e = error("search = 3\n");
        assert!(
            e.contains(":1:10: invalid type for 'search': expected a table"),
            "{e}"
        );
        // Integers are taken for floats.
        assert_eq!(parse("settle_seconds = 5\n").unwrap().settle_seconds, 5.0);
    }

    #[test]
    fn wrong_value_names_key_and_line() {
        let e = error("[search]\nmethod = \"annealing\"\n");
        assert!(
            e.starts_with("cfg/cleave.toml:2:10: invalid value for 'method' in [search]"),
            "{e}"
        );
        assert!(e.contains("'moga'") && e.contains("'cmaes'"), "{e}");
        let e = error("[log]\nlevel = \"loud\"\n");
        assert!(
            e.starts_with("cfg/cleave.toml:2:9: invalid value for 'level' in [log]"),
            "{e}"
        );
        let e = error("workers = -1\n");
        assert!(
            e.starts_with("cfg/cleave.toml:1:11: invalid value for 'workers'"),
            "{e}"
        );
        assert_eq!(
            error("workers = 99999999999999999999\n"),
            "cfg/cleave.toml:1:11: invalid value for 'workers': \
             99999999999999999999 is out of range"
        );
        let e = error("[search]\nbuild_volume_mm = [250, 210]\n");
        assert!(
            e.contains(":2:19: invalid value for 'build_volume_mm' in [search]"),
            "{e}"
        );
    }

    #[test]
    fn broken_toml_names_line_and_column() {
        let e = error("workers = 1\nseed = = 2\n");
        assert!(e.starts_with("cfg/cleave.toml:2:"), "{e}");
        assert_eq!(
            error("workers = 1\nworkers = 2\n"),
            "cfg/cleave.toml:2:1: duplicate key 'workers'"
        );
        assert_eq!(
            error("[search]\n[log]\n[search]\n"),
            "cfg/cleave.toml:3:2: duplicate key 'search'"
        );
    }

    #[test]
    fn every_range_is_checked_and_located() {
        let cases: &[(&str, &str, &str)] = &[
            ("root = \"\"", "'root'", "1:8"),
            (
                "workers = 0",
                "'workers' must be at least 1, found 0",
                "1:11",
            ),
            ("settle_seconds = 0", "'settle_seconds'", "1:18"),
            ("settle_seconds = -1.5", "'settle_seconds'", "1:18"),
            ("settle_seconds = nan", "'settle_seconds'", "1:18"),
            ("rescan_seconds = inf", "'rescan_seconds'", "1:18"),
            (
                "[search]\npopulation = 3",
                "'population' in [search]",
                "2:14",
            ),
            ("[search]\nmax_cuts = 0", "'max_cuts' in [search]", "2:12"),
            ("[search]\nmax_cuts = 33", "'max_cuts' in [search]", "2:12"),
            (
                "[search]\nsimplify = 0",
                "'simplify' in [search] must be in (0, 1]",
                "2:12",
            ),
            ("[search]\nsimplify = 1.5", "'simplify' in [search]", "2:12"),
            (
                "[search]\ncritical_angle_deg = 0",
                "'critical_angle_deg'",
                "2:22",
            ),
            (
                "[search]\ncritical_angle_deg = 90",
                "'critical_angle_deg'",
                "2:22",
            ),
            (
                "[search]\nbed_tolerance_mm = -0.1",
                "'bed_tolerance_mm'",
                "2:20",
            ),
            (
                "[search]\nmin_piece_fraction = 0.5",
                "'min_piece_fraction'",
                "2:22",
            ),
            (
                "[search]\nmin_piece_fraction = -0.1",
                "'min_piece_fraction'",
                "2:22",
            ),
            (
                "[search]\nbuild_volume_mm = [250, 0, 210]",
                "'build_volume_mm'",
                "2:19",
            ),
            (
                "[search]\noverhang_tolerance = -1",
                "'overhang_tolerance'",
                "2:22",
            ),
            // Dotted keys and inline tables are located too.
            ("search.simplify = 2", "'simplify' in [search]", "1:19"),
            (
                "search = { max_cuts = 99 }",
                "'max_cuts' in [search]",
                "1:23",
            ),
        ];
        for (text, what, at) in cases {
            let e = error(text);
            assert!(
                e.starts_with(&format!("cfg/cleave.toml:{at}: ")),
                "{text}: {e}"
            );
            assert!(e.contains(what) && e.contains(" must be "), "{text}: {e}");
        }
        // The edges of each range are allowed.
        let edges = "workers = 64\n[search]\npopulation = 4\nmax_cuts = 32\nsimplify = 1\n\
                     bed_tolerance_mm = 0\nmin_piece_fraction = 0\noverhang_tolerance = 0\n\
                     generations = 0\n";
        parse(edges).unwrap();
    }

    #[test]
    fn validate_without_a_file_has_no_location() {
        let mut c = Config::default();
        c.search.simplify = 0.0;
        let e = c.validate().unwrap_err();
        assert_eq!(
            e.to_string(),
            "'simplify' in [search] must be in (0, 1], found 0"
        );
    }

    #[test]
    fn io_errors_name_the_file() {
        let e = Config::load(Path::new("/nonexistent/cleave.toml")).unwrap_err();
        assert!(matches!(e, ConfigError::Io { .. }));
        let message = e.to_string();
        assert!(
            message.starts_with("/nonexistent/cleave.toml: cannot read: "),
            "{message}"
        );
        assert_eq!(message.lines().count(), 1);
    }

    #[test]
    fn fnv_is_the_published_fnv1a64() {
        // Test vectors of the FNV reference (draft-eastlake-fnv).
        assert_eq!(fnv1a64(&[]), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(&[b"a"]), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(&[b"foo", b"bar"]), fnv1a64(&[b"foobar"]));
        assert_eq!(fnv1a64(&[b"foobar"]), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn content_seed_is_stable_and_differs_between_inputs() {
        let mut s = SearchSettings {
            seed_policy: SeedPolicy::Content,
            seed: 7,
            ..SearchSettings::default()
        };
        let a = s.seed_for(b"solid a\nendsolid a\n");
        assert_eq!(a, s.seed_for(b"solid a\nendsolid a\n"));
        // Pinned: a change here changes every content-seeded job's result.
        assert_eq!(a, 0x5fcc_674c_e001_25c7);
        assert_ne!(a, s.seed_for(b"solid b\nendsolid b\n"));
        assert_ne!(a, s.seed_for(b""));
        s.seed = 8;
        assert_ne!(
            a,
            s.seed_for(b"solid a\nendsolid a\n"),
            "the seed takes part"
        );
        s.seed_policy = SeedPolicy::Fixed;
        assert_eq!(s.seed_for(b"solid a\nendsolid a\n"), 8);
        let c = Config {
            search: SearchSettings {
                seed_policy: SeedPolicy::Content,
                seed: 7,
                ..SearchSettings::default()
            },
            ..Config::default()
        };
        assert_eq!(c.decompose_config(b"solid a\nendsolid a\n").search.seed, a);
    }

    #[test]
    fn decompose_config_maps_every_key() {
        let text = "
            [search]
            method = \"cmaes\"
            seed = 99
            seed_policy = \"fixed\"
            population = 12
            generations = 7
            max_cuts = 3
            cmaes_paper = true
            simplify = 0.5
            critical_angle_deg = 30
            bed_tolerance_mm = 0.3
            min_piece_fraction = 0.1
            build_volume_mm = [180, 180, 100]
            overhang_tolerance = 0.2
            label_pieces = false
        ";
        let c = parse(text).unwrap();
        let defaults = DecomposeConfig::default();
        let expected = DecomposeConfig {
            search: SearchConfig {
                method: Method::Cmaes,
                seed: 99,
                max_cuts: 3,
                population: 12,
                generations: 7,
                cmaes_seeded: false,
            },
            objective: ObjectiveConfig {
                pose: PoseOptions {
                    overhang: OverhangOptions {
                        critical_angle_deg: 30.0,
                        bed_tolerance_mm: 0.3,
                    },
                    build_volume: Some(DVec3::new(180.0, 180.0, 100.0)),
                    ..defaults.objective.pose
                },
                min_piece_fraction: 0.1,
            },
            simplify: 0.5,
            overhang_tolerance: 0.2,
            label_pieces: false,
            label: defaults.label,
        };
        assert_eq!(c.decompose_config(b"model"), expected);
        // Every key of [search] was set away from its default above.
        let set: toml::Table = text.parse().unwrap();
        let all = toml::Table::try_from(SearchSettings::default()).unwrap();
        for (key, default) in &all {
            let given = set["search"].get(key);
            assert!(given.is_some(), "the test does not set '{key}'");
            if key != "seed_policy" {
                assert_ne!(given, Some(default), "'{key}' is set to its default");
            }
        }
    }

    #[test]
    fn the_daemon_keys_parse() {
        let c = parse(
            "root = \"/srv/cleave\"\nworkers = 3\nsettle_seconds = 0.5\nrescan_seconds = 600\n\
             [log]\nlevel = \"debug\"\nformat = \"plain\"\n",
        )
        .unwrap();
        assert_eq!(c.root, Path::new("/srv/cleave"));
        assert_eq!(c.workers, 3);
        assert_eq!(c.settle(), Duration::from_millis(500));
        assert_eq!(c.rescan(), Duration::from_secs(600));
        assert_eq!(c.log.level, LogLevel::Debug);
        assert_eq!(tracing::Level::from(c.log.level), tracing::Level::DEBUG);
        assert_eq!(c.log.format, LogFormat::Plain);
    }

    #[test]
    fn columns_count_characters() {
        assert_eq!(line_col("", 0), (1, 1));
        assert_eq!(line_col("ab\ncd", 3), (2, 1));
        assert_eq!(line_col("ab\ncd", 4), (2, 2));
        assert_eq!(line_col("# é\nx", 5), (2, 1));
        assert_eq!(line_col("é = 1", 2), (1, 2));
        assert_eq!(line_col("é = 1", 3), (1, 3));
        assert_eq!(line_col("ab", 99), (1, 3));
    }
}
