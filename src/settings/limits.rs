//! The range of every numeric setting, one constant per limit.
//!
//! The TOML reader and the command line check a value against the same constant, and
//! the constant's `Display` is the wording of both refusals ("between 0 and 32"), so a
//! range is written down once. Each range says why its ends are where they are: a
//! value outside it is a mistake (a zero period panics a timer, a fraction above 1 is
//! no fraction), not a taste.

use std::fmt;

/// A whole-number setting's range, both ends included.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Count {
    /// The least value allowed.
    pub min: u64,
    /// The greatest value allowed.
    pub max: u64,
    /// What the number counts, after the numbers in messages ("" or " bytes").
    pub unit: &'static str,
}

impl Count {
    /// `min..=max`, counting nothing in particular.
    pub const fn new(min: u64, max: u64) -> Count {
        Count { min, max, unit: "" }
    }

    /// The same range counting `unit` (with its leading space: " bytes").
    pub const fn of(self, unit: &'static str) -> Count {
        Count { unit, ..self }
    }

    /// Whether `value` is in the range.
    pub fn contains(&self, value: u64) -> bool {
        (self.min..=self.max).contains(&value)
    }

    /// `value`, if it is in the range.
    pub fn check(&self, value: u64) -> Result<u64, OutOfRange> {
        if self.contains(value) {
            Ok(value)
        } else {
            Err(OutOfRange::of(self))
        }
    }
}

impl fmt::Display for Count {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "between {} and {}{}", self.min, self.max, self.unit)
    }
}

/// A real-number setting's range; each end is included or not. NaN and infinities are
/// in no range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Span {
    /// The lower end.
    pub min: f64,
    /// Whether `min` itself is allowed.
    pub min_included: bool,
    /// The upper end.
    pub max: f64,
    /// Whether `max` itself is allowed.
    pub max_included: bool,
    /// The unit, after the numbers in messages ("", " mm", " seconds").
    pub unit: &'static str,
}

impl Span {
    /// `[min, max]`.
    pub const fn closed(min: f64, max: f64) -> Span {
        Span {
            min,
            min_included: true,
            max,
            max_included: true,
            unit: "",
        }
    }

    /// `(min, max]`.
    pub const fn above(min: f64, max: f64) -> Span {
        Span {
            min_included: false,
            ..Span::closed(min, max)
        }
    }

    /// `[min, max)`.
    pub const fn below(min: f64, max: f64) -> Span {
        Span {
            max_included: false,
            ..Span::closed(min, max)
        }
    }

    /// `(min, max)`.
    pub const fn open(min: f64, max: f64) -> Span {
        Span {
            min_included: false,
            max_included: false,
            ..Span::closed(min, max)
        }
    }

    /// The same range in `unit` (with its leading space: " mm").
    pub const fn of(self, unit: &'static str) -> Span {
        Span { unit, ..self }
    }

    /// Whether `value` is in the range.
    pub fn contains(&self, value: f64) -> bool {
        let low = if self.min_included {
            value >= self.min
        } else {
            value > self.min
        };
        let high = if self.max_included {
            value <= self.max
        } else {
            value < self.max
        };
        value.is_finite() && low && high
    }

    /// `value`, if it is in the range.
    pub fn check(&self, value: f64) -> Result<f64, OutOfRange> {
        if self.contains(value) {
            Ok(value)
        } else {
            Err(OutOfRange::of(self))
        }
    }
}

impl fmt::Display for Span {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (min, max, unit) = (self.min, self.max, self.unit);
        match (self.min_included, self.max_included) {
            (true, true) => write!(f, "between {min} and {max}{unit}"),
            (false, false) => write!(f, "strictly between {min} and {max}{unit}"),
            (low, high) => {
                let open = if low { '[' } else { '(' };
                let close = if high { ']' } else { ')' };
                write!(f, "in {open}{min}, {max}{close}{unit}")
            }
        }
    }
}

/// A value outside its range; displays as "must be between 0 and 32", so the caller
/// puts the key or flag in front and the value given after.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("must be {expected}")]
pub struct OutOfRange {
    /// The range, in words ("between 0 and 32").
    pub expected: String,
}

impl OutOfRange {
    /// The refusal of a value outside `range`.
    pub fn of(range: &impl fmt::Display) -> OutOfRange {
        OutOfRange {
            expected: range.to_string(),
        }
    }
}

/// Jobs the daemon runs at once. Each search already keeps every core busy, so more
/// than one only helps on large machines; 64 is far beyond any that helps.
pub const WORKERS: Count = Count::new(1, 64);
/// Models `cleave decompose` works on at once: the same reasoning as [`WORKERS`].
pub const JOBS: Count = Count::new(1, 64);
/// How long a file must stay unchanged before the daemon takes it (s). 0 takes it at
/// first sight, for producers that rename finished files into the inbox; an hour is
/// already longer than any copy should pause.
pub const SETTLE_SECONDS: Span = Span::closed(0.0, 3600.0).of(" seconds");
/// Time between full rescans of the inbox (s). Below 0.1 s the rescan spins a core
/// (and a zero period panics the timer); above a day it is no safety net.
pub const RESCAN_SECONDS: Span = Span::closed(0.1, 86_400.0).of(" seconds");

/// Largest model file the daemon reads (MB). A printable model is rarely above a few
/// hundred MB; 64 GB is beyond any machine's memory for one job.
pub const MAX_INPUT_MB: Count = Count::new(1, 65_536).of(" MB");

/// Seed of the search: any 64-bit value.
pub const SEED: Count = Count::new(0, u64::MAX);
/// Individuals per generation: NSGA-II needs a few to select from; beyond 10,000 a
/// generation takes minutes without searching better.
pub const POPULATION: Count = Count::new(4, 10_000);
/// Generations after the initial population: 0 keeps the initial one.
pub const GENERATIONS: Count = Count::new(0, 100_000);
/// Most cuts a solution may have: 0 leaves the model uncut; more than 32 pieces is no
/// longer a model to assemble.
pub const MAX_CUTS: Count = Count::new(0, 32);
/// Size of the search mesh (triangles): below a few hundred a mesh no longer has the
/// shape of the model; above ten million one evaluation takes seconds.
pub const SEARCH_TRIANGLES: Count = Count::new(200, 10_000_000);
/// Fraction of the vertices the search's mesh keeps: a fraction, and not nothing.
pub const SIMPLIFY: Span = Span::above(0.0, 1.0);
/// The critical overhang angle: at 0 nothing overhangs, at 90 everything facing down
/// does, neither of which is a rule.
pub const CRITICAL_ANGLE_DEG: Span = Span::open(0.0, 90.0).of(" degrees");
/// Height above the lowest point that still rests on the bed (mm): about one layer;
/// 10 mm would call a whole base "on the bed".
pub const BED_TOLERANCE_MM: Span = Span::closed(0.0, 10.0).of(" mm");
/// Smallest piece as a fraction of the model's volume: two pieces of half or more
/// cannot both exist.
pub const MIN_PIECE_FRACTION: Span = Span::below(0.0, 0.5);
/// Each side of the build volume (mm): positive, and no printer is 10 m wide.
pub const BUILD_VOLUME_MM: Span = Span::above(0.0, 10_000.0).of(" mm");
/// Fraction of the uncut model's best-pose overhang within which fewer cuts win: at 1
/// the uncut model always wins already.
pub const OVERHANG_TOLERANCE: Span = Span::closed(0.0, 1.0);

/// Pin diameter (mm): below 2 mm a printed pin breaks as it goes in; a 30 mm pin is a
/// shaft, not a dowel.
pub const CONNECTOR_DIAMETER_MM: Span = Span::closed(2.0, 30.0).of(" mm");
/// Radial clearance of a hole (mm): 0 is a press fit, 2 mm rattles on any printer.
pub const CONNECTOR_CLEARANCE_MM: Span = Span::closed(0.0, 2.0).of(" mm");
/// Depth clearance over both holes (mm).
pub const CONNECTOR_DEPTH_CLEARANCE_MM: Span = Span::closed(0.0, 10.0).of(" mm");
/// Wall kept around a hole (mm): below two perimeters of a fine nozzle it is no wall;
/// above 20 mm no joint holds a pin.
pub const CONNECTOR_MIN_WALL_MM: Span = Span::closed(0.2, 20.0).of(" mm");
/// Connectors in one joint: at least one, and 64 is more than any face holds.
pub const CONNECTOR_MAX_PER_JOINT: Count = Count::new(1, 64);

/// Serial baud rate: from the slowest rate in use to the fastest Linux sets.
pub const BAUD: Count = Count::new(300, 4_000_000);
/// Commands in flight at once: firmware queues hold a few dozen at most.
pub const WINDOW: Count = Count::new(1, 64);
/// The firmware's receive buffer (bytes): at least one command line fits.
pub const RX_BUFFER: Count = Count::new(16, 65_536).of(" bytes");
/// Seconds without an ok before the printer is probed (long moves have their own,
/// longer timeout): below 0.1 s a busy printer is probed continuously.
pub const OK_TIMEOUT_SECONDS: Span = Span::closed(0.1, 3600.0).of(" seconds");
/// How long a queue job's lease lasts (s): renewed at a third of it, so a second
/// leaves room for a slow database, and an hour is longer than any job's silence.
pub const LEASE_SECONDS: Span = Span::closed(1.0, 3600.0).of(" seconds");
/// Attempts at a queue job before it fails.
pub const MAX_ATTEMPTS: Count = Count::new(1, 100);
/// The largest upload through the HTTP API (MB), as for files in the inbox.
pub const MAX_UPLOAD_MB: Count = MAX_INPUT_MB;
/// Seconds one request to a print host may take: a host on the farm's network
/// answers in well under a second, and a minute covers a large upload.
pub const REQUEST_TIMEOUT_SECONDS: Span = Span::closed(0.5, 600.0).of(" seconds");
/// A slice taking longer is stopped (s): no slicer starts in less than a second, and
/// a slice longer than a day has hung.
pub const SLICER_TIMEOUT_SECONDS: Span = Span::closed(1.0, 86_400.0).of(" seconds");
/// Clearance between pieces on a plate (mm): a wider gap leaves no room on any bed.
pub const PLATE_GAP_MM: Span = Span::closed(0.0, 100.0).of(" mm");

/// Checks a build volume: three sides, each in [`BUILD_VOLUME_MM`].
pub fn check_build_volume(mm: [f64; 3]) -> Result<[f64; 3], OutOfRange> {
    if mm.iter().all(|&x| BUILD_VOLUME_MM.contains(x)) {
        Ok(mm)
    } else {
        Err(OutOfRange {
            expected: format!("three lengths, each {BUILD_VOLUME_MM}"),
        })
    }
}
